"""Per-example, per-preset cost of the scene spine; prints a table.

For each example scene and preset, in a fresh store and a fresh process:
- wall time of every stage (lift, simulate, compose, render, metrics) as the engine
  recorded it, and the process's peak resident memory;
- the rerun time of ``cp4d run`` on the fully cached store, process start included
  (target: under 2 s).

    python benchmarks/scenes.py                       # all examples, draft and standard
    python benchmarks/scenes.py --presets draft,standard,high --scenes bounce jelly_drop
    python benchmarks/scenes.py --duration 0.5        # cap every scene's duration (quick look)

Timings are noisy on a shared machine: compare rows of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("lift", "simulate", "compose", "render", "metrics")

_CHILD = r"""
import json, resource, sys, time, warnings
warnings.filterwarnings("ignore")
from pathlib import Path
from cp4d_graph import build, open_scene
from nodes.pipeline import PIPELINE
path, store, overrides = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
scene = PIPELINE.load_scene(Path(path).resolve(), {}, overrides)
t = time.perf_counter()
rep = build(PIPELINE, [scene], store, progress=False)
wall = time.perf_counter() - t
out = {"ok": rep.ok, "wall": wall, "peak": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}
if rep.ok:
    arts = open_scene(store, scene.name, verify=False)
    out["stages"] = {k: arts[k].attrs["cp4d"]["wall_time_s"] for k in arts}
    out["valid"] = bool(arts["metrics"]["valid"])
    out["substeps"] = {k: int(arts["metrics"][k]) for k in arts["metrics"].data_vars if k.startswith("substeps_")}
else:
    out["error"] = {s: r.get("error") for s, r in rep.records.items()}
print("RESULT " + json.dumps(out, default=str))
"""


def child(args: list[str]) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run(
        [sys.executable, "-c", _CHILD, *args], capture_output=True, text=True, env=env, cwd=ROOT
    )
    for line in p.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    return {"ok": False, "error": p.stderr[-2000:]}


def rerun_seconds(path: Path, store: str, overrides: dict) -> float:
    """A rebuild of the cached scene in a fresh process, as ``cp4d run`` does it (import the
    pipeline, validate the scene file, resolve every key, find every artifact committed)."""
    code = ("import sys, json, warnings; warnings.filterwarnings('ignore'); from pathlib import Path;"
            "from cp4d_graph import build; from nodes.pipeline import PIPELINE;"
            "s = PIPELINE.load_scene(Path(sys.argv[1]).resolve(), {}, json.loads(sys.argv[3]));"
            "r = build(PIPELINE, [s], sys.argv[2], progress=False); sys.exit(10 + r.executed if r.executed else 0)")  # fmt: skip
    cmd = [sys.executable, "-c", code, str(path), store, json.dumps(overrides)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    dt = time.perf_counter() - t
    return dt if p.returncode == 0 else float("nan")  # nan: something was recomputed or failed


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--presets", default="draft,standard")
    ap.add_argument("--scenes", nargs="*", help="example names (default: all)")
    ap.add_argument("--duration", type=float, default=None, help="cap each scene's duration (s)")
    args = ap.parse_args()
    files = sorted(p for p in (ROOT / "examples").glob("*.yaml") if p.name != "dataset.yaml")
    if args.scenes:
        files = [f for f in files if f.stem in args.scenes]
    rows = []
    head = (
        f"{'scene':18s} {'preset':9s}"
        + "".join(f"{s:>9s}" for s in STAGES)
        + f"{'total':>9s}{'peak MB':>9s}{'rerun s':>9s}  valid substeps"
    )
    print(head)
    print("-" * len(head))
    for f in files:
        for preset in args.presets.split(","):
            over: dict = {"preset": preset}
            if args.duration is not None:
                over["duration"] = args.duration
            with tempfile.TemporaryDirectory() as tmp:
                store = str(Path(tmp) / "store")
                r = child([str(f), store, json.dumps(over)])
                if not r.get("ok"):
                    print(
                        f"{f.stem:18s} {preset:9s} FAILED: {json.dumps(r.get('error'), default=str)[:300]}"
                    )
                    continue
                rerun = rerun_seconds(f, store, over)
            st = r["stages"]
            line = (f"{f.stem:18s} {preset:9s}" + "".join(f"{st.get(s, float('nan')):9.2f}" for s in STAGES)
                    + f"{r['wall']:9.2f}{r['peak'] / 2**20:9.0f}{rerun:9.2f}  {r['valid']!s:5s} {r['substeps']}")  # fmt: skip
            print(line, flush=True)
            rows.append(line)


if __name__ == "__main__":
    main()
