"""Wall time per stage and validity share of a built physbench store (prints tables).

    cp4d build datasets/physbench/scenes.yaml --store S      # first: build (timed by you)
    python benchmarks/physbench_timing.py --store S          # then: this summary

Per stage, the wall time each artifact took when it was computed (its provenance attrs;
cache hits keep the time of the build that made them), summed over the built scenes and
per category (from datasets/physbench/expected.yaml), and the share of scenes whose
``evaluate.valid_all`` holds.  Timings on a shared machine include its load: say so.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import yaml

from cp4d_graph import open_scene
from cp4d_graph.index import read_index, scenes
from cp4d_graph.store import ArtifactStore

EXPECTED = Path(__file__).resolve().parents[1] / "datasets" / "physbench" / "expected.yaml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", required=True)
    args = ap.parse_args()
    store = ArtifactStore(args.store)
    tags = yaml.safe_load(EXPECTED.read_text())
    per_stage: dict[str, float] = {}
    per_cat: dict[str, list[float]] = {}
    valid, n, failed = 0, 0, []
    for name in scenes(store):
        rec = read_index(store, name)
        if rec is None or name not in tags:
            continue
        n += 1
        if rec["status"] != "ok":
            failed.append(name)
        arts = open_scene(store, name, verify=False)
        total = 0.0
        for stage, ds in arts.items():
            w = float((ds.attrs.get("cp4d") or {}).get("wall_time_s") or 0.0)
            per_stage[stage] = per_stage.get(stage, 0.0) + w
            total += w
        per_cat.setdefault(tags[name]["category"], []).append(total)
        valid += bool("evaluate" in arts and arts["evaluate"]["valid_all"].values)
    print(f"{n} physbench scene(s) in {store.url}; {len(failed)} failed {failed}")
    print("\n| stage | wall time summed over scenes (s) |\n|---|---|")
    for s, w in per_stage.items():
        print(f"| {s} | {w:.1f} |")
    print(f"| total | {sum(per_stage.values()):.1f} |")
    print("\n| category | scenes | mean wall time per scene (s) | max (s) |\n|---|---|---|---|")
    for c, ws in sorted(per_cat.items()):
        print(f"| {c} | {len(ws)} | {sum(ws) / len(ws):.1f} | {max(ws):.1f} |")
    print(
        f"\npass every validity check (evaluate.valid_all): {valid}/{n} = {valid / max(n, 1):.0%}"
    )


if __name__ == "__main__":
    main()
