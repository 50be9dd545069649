"""How Numba's OpenMP wait policy changes solver speed, on a quiet and on a loaded machine.

cp4d sets ``OMP_WAIT_POLICY=PASSIVE`` on import of ``solvers`` unless the user has set it
(solvers/__init__.py). This study is the evidence for that default. For each policy it runs
the MPM anchor workload (benchmarks/mpm_speed.py: Taichi mpm3d at 64^3, 32,768 particles,
2 threads) in a fresh process per policy, first on the machine as it is, then with
``--hogs`` busy-loop processes competing for the cores (what a shared node, or
``cp4d build --workers N`` with more workers than cores, looks like).

Policies (libgomp, which Numba's ``omp`` threading layer uses here):
  passive     OMP_WAIT_POLICY=PASSIVE: a thread that waits at a barrier sleeps at once.
  spin-N      GOMP_SPINCOUNT=N (3k, 10k, 30k): spins N rounds (about N / 100 us), then sleeps.
  default     libgomp's own default, GOMP_SPINCOUNT=300000 (about 3 ms), set explicitly so
              that cp4d's passive default stays away.
  active      OMP_WAIT_POLICY=ACTIVE: spins until the work arrives.

Run:  python benchmarks/omp_wait_policy.py [--steps 300] [--reps 3] [--hogs 2]
Prints a markdown table (M particle-substeps/s, and each policy against passive).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

POLICIES = {
    "passive": {"OMP_WAIT_POLICY": "PASSIVE"},
    "spin-3k": {"GOMP_SPINCOUNT": "3000"},
    "spin-10k": {"GOMP_SPINCOUNT": "10000"},
    "spin-30k": {"GOMP_SPINCOUNT": "30000"},
    # libgomp's own default when neither variable is set (GOMP_SPINCOUNT keeps cp4d's
    # default away, see solvers/__init__.py)
    "default": {"GOMP_SPINCOUNT": "300000"},
    "active": {"OMP_WAIT_POLICY": "ACTIVE"},
}

CHILD_MPM = """
import json, sys
sys.path.insert(0, {bench!r})
import numba
numba.set_num_threads(2)
from mpm_speed import run_cp4d
r = run_cp4d("anchor", 64, {steps}, {reps}, 2e-4)
print(json.dumps(dict(rate=r["median_particle_substeps_per_s"], digest=r["digest"])))
"""


def child(code: str, env_extra: dict[str, str]) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    env.update(env_extra)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False
    )
    if out.returncode:
        raise RuntimeError(f"child failed ({env_extra}):\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def start_hogs(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--steps", type=int, default=300, help="MPM substeps per repetition")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--hogs", type=int, default=2, help="busy processes in the loaded runs")
    ap.add_argument("--policies", default=",".join(POLICIES))
    args = ap.parse_args()
    code = CHILD_MPM.format(bench=str(ROOT / "benchmarks"), steps=args.steps, reps=args.reps)
    names = args.policies.split(",")
    results: dict[tuple[str, str], float] = {}
    digests = set()
    for load in ("as is", f"+{args.hogs} hogs"):
        hogs = start_hogs(args.hogs) if load != "as is" else []
        try:
            time.sleep(0.5 if hogs else 0.0)
            for name in names:
                la = os.getloadavg()[0]
                r = child(code, POLICIES[name])
                digests.add(r["digest"])
                results[(load, name)] = r["rate"]
                print(
                    f"{load:>10} {name:>9}: {r['rate'] / 1e6:6.2f} M/s (load {la:.1f}) {r['digest']}",
                    flush=True,
                )
        finally:
            for h in hogs:
                h.kill()
    print()
    print("| load | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for load in ("as is", f"+{args.hogs} hogs"):
        base = results[(load, "passive")] if "passive" in names else None
        cells = []
        for name in names:
            r = results[(load, name)]
            cells.append(f"{r / 1e6:.2f}" + (f" ({r / base:.2f}x)" if base else ""))
        print(f"| {load} | " + " | ".join(cells) + " |")
    print(f"\nMPM anchor, M particle-substeps/s, 2 Numba threads; results identical across "
          f"policies: {len(digests) == 1}")  # fmt: skip


if __name__ == "__main__":
    main()
