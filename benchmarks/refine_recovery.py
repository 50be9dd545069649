"""Stage II refinement: video-match recoveries at draft and standard (a table).

For each case a scene is simulated at the true parameter, its guidance video saved as the
target, and a copy started 2x (E) or +0.25 (restitution) off is refined against it:

    python benchmarks/refine_recovery.py [--presets draft standard]

Columns: iterations run, the refine node's wall time and its median per iteration (from
the artifact's provenance attrs), the recovered value and its error. Each iteration costs
1 + 2 * (parameters) simulations (+2 per parameter at the first, for the FD check).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nodes.refine.validation import BALL, JELLY, build, target_clip, video_match, write_scene  # noqa: E402

CASES = [
    ("elastic drop, E", JELLY, {"E": "2.0e4"}, {"E": "4.0e4"}, "jelly.E", 2.0e4, "E"),
    ("rigid bounce, restitution", BALL, {"e": "0.6"}, {"e": "0.85"}, "ball.restitution", 0.6, None),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["draft", "standard"])
    args = ap.parse_args()
    from cp4d_graph import open_scene

    rows = []
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        for preset in args.presets:
            for i, (label, tpl, truth_kw, start_kw, param, truth, theta) in enumerate(CASES):
                store = d / f"store_{preset}"
                truth_f = write_scene(d, tpl, f"t{i}_{preset}", preset=preset, **truth_kw)
                tgt = target_clip(d, truth_f, store)
                fit = write_scene(
                    d,
                    tpl,
                    f"f{i}_{preset}",
                    preset=preset,
                    refine=video_match(tgt, theta),
                    **start_kw,
                )
                r = build([fit], store)
                if not r.ok:
                    rows.append((preset, label, "failed", "", "", "", ""))
                    continue
                ref = open_scene(str(store), f"f{i}_{preset}")["refine"]
                prov = ref.attrs["cp4d"]
                per_it = prov["meta"]["wall_time_per_iteration_s"]
                v = float(ref["theta_refined"].sel(param=param))
                v0 = float(ref["theta_initial"].sel(param=param))
                rows.append((preset, label, ref.sizes["iteration"], f"{prov['wall_time_s']:.1f}",
                             f"{np.median(per_it):.2f}", f"{v0:.4g} -> {v:.4g} (truth {truth:.4g})",
                             f"{100 * abs(v / truth - 1):.1f}%"))  # fmt: skip
                print(rows[-1], flush=True)
    print("\n| preset | case | iterations | refine wall [s] | per iteration [s] | value | error |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(map(str, r)) + " |")


if __name__ == "__main__":
    main()
