"""PBD fluid speed: solvers.pbd against Taichi's CPU backend, plus the preset speed/accuracy table.

Speed: the workload of /work/shared/anchors/taichi_pbf3d.py (pbf2d's structure in 3D): a cubic
lattice of side^3 particles, spacing 0.5 h with h = 1.1, in a 30 x 30 x 20 box, dt = 1/60,
5 solver iterations per step, s_corr k = 0.001 (in lambda units), dq = 0.3 h, relaxation
0.1 x the lattice sum |grad C|^2, no viscosity/vorticity; the neighbour search runs once per
step and is included. Metric: particle-iterations/s = N * 5 * steps / wall time. Both engines
run in subprocesses of this script, alternating, so they share the machine's load; the
median of the reps is reported. Taichi is the optional [bench] extra.

    python benchmarks/pbd_speed.py                       # speed (20k and ~100k) + preset table
    python benchmarks/pbd_speed.py --only speed --sides 27 --threads 2
    python benchmarks/pbd_speed.py --only presets
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ANCHOR = (
    Path(os.environ.get("CP4D_ANCHORS", ROOT.parent.parent / "shared" / "anchors"))
    / "taichi_pbf3d.py"
)
if not ANCHOR.exists():
    ANCHOR = Path("/work/shared/anchors/taichi_pbf3d.py")


def box_for(side: int) -> tuple[float, float, float]:
    """The anchor's 30 x 30 x 20 box, made taller where the side^3 block would not fit."""
    top = side * 0.55 + 0.5 + 0.2
    return (30.0, 30.0, 20.0) if top < 20.0 else (30.0, 30.0, 30.0)


def worker(side: int, steps: int, reps: int) -> dict:
    """Run the anchor workload with solvers.pbd (called in a subprocess)."""
    sys.path.insert(0, str(ROOT))
    import numba

    from solvers.pbd import (
        Domain,
        FluidMaterial,
        FluidVolume,
        PBFSolver,
        get_preset,
        lattice_constants,
    )

    h = 1.1
    sp = 0.5 * h
    g = np.arange(side) * sp + 0.5
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    p0 = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    _, S = lattice_constants(sp, h, 1.0)
    mat = FluidMaterial(rest_density=1.0, viscosity=0.0, tensile_k=0.001 * S, tensile_dq=0.3)
    preset = get_preset(
        "standard", particle_radius=sp / 2, iterations=5, max_dt=1 / 60, cfl=2.0, relaxation=0.1
    )

    def make():
        s = PBFSolver(
            [FluidVolume.points(p0)],
            material=mat,
            preset=preset,
            domain=Domain((0, 0, 0), box_for(side)),
            gravity=(0, -9.8, 0),
        )
        s.plan(2, 60)
        s._allocate()
        return s

    s = make()
    t0 = time.perf_counter()
    s.substep(1 / 60)
    jit = time.perf_counter() - t0
    for _ in range(10):
        s.substep(1 / 60)
    times = []
    for _ in range(reps):
        s = make()
        t0 = time.perf_counter()
        for _ in range(steps):
            s.substep(1 / 60)
        times.append(time.perf_counter() - t0)
    n = s.n_particles
    _, _, rho = s.density_error()
    med = statistics.median(times)
    return dict(
        engine="cp4d-pbd (numba)",
        threads=numba.get_num_threads(),
        n_particles=n,
        iters=5,
        steps=steps,
        jit_first_step_s=round(jit, 3),
        rep_times_s=[round(t, 4) for t in times],
        median_particle_iters_per_s=n * 5 * steps / med,
        mean_neighbors_end=float(s.nbr_count[:n].mean()),
        mean_density_end=float(rho.mean()),
        mean_y_end=float(s.positions[:, 1].mean()),
        finite=bool(np.isfinite(s.positions).all()),
    )


def run_ours(side: int, threads: int, steps: int, reps: int) -> dict:
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
    out = subprocess.run(
        [sys.executable, __file__, "--worker", str(side), str(steps), str(reps)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_taichi(side: int, threads: int, steps: int, reps: int) -> dict | None:
    try:
        import taichi  # noqa: F401
    except ImportError:
        return None
    script = ANCHOR
    if box_for(side) != (30.0, 30.0, 20.0):
        # the anchor's box is 30 x 30 x 20; a 46^3 block needs a taller one, so run a copy with
        # only that line changed (the kernels are untouched)
        src = ANCHOR.read_text()
        line = "boundary = (30.0, 30.0, 20.0)"
        if line not in src:
            raise RuntimeError(f"{ANCHOR} changed: cannot find {line!r}")
        script = Path(tempfile.mkdtemp()) / "taichi_pbf3d_box.py"
        script.write_text(src.replace(line, f"boundary = {box_for(side)}"))
    out = subprocess.run(
        [
            sys.executable,
            str(script),
            "--side",
            str(side),
            "--threads",
            str(threads),
            "--steps",
            str(steps),
            "--reps",
            str(reps),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def speed(sides, threads_list, steps, reps, rounds) -> list[dict]:
    rows = []
    for side in sides:
        st = steps if side <= 30 else max(10, steps // 4)
        for threads in threads_list:
            ours, theirs = [], []
            for r in range(rounds):  # alternate the order so both see the same load
                pair = (run_ours, run_taichi) if r % 2 == 0 else (run_taichi, run_ours)
                for f in pair:
                    res = f(side, threads, st, reps)
                    if res is not None:
                        (ours if f is run_ours else theirs).append(res)
            o = statistics.median(x["median_particle_iters_per_s"] for x in ours)
            t = (
                statistics.median(x["median_particle_iters_per_s"] for x in theirs)
                if theirs
                else float("nan")
            )
            rows.append(
                dict(
                    n=ours[0]["n_particles"],
                    threads=threads,
                    steps=st,
                    ours=o,
                    taichi=t,
                    ratio=o / t,
                    ours_nb=ours[0]["mean_neighbors_end"],
                    taichi_nb=theirs[0]["mean_neighbors_end"] if theirs else float("nan"),
                    ours_rho=ours[0]["mean_density_end"],
                    taichi_rho=theirs[0]["mean_density_end"] if theirs else float("nan"),
                )
            )
            print(json.dumps(rows[-1]), flush=True)
    print(
        "\n| particles | threads | steps/rep | cp4d-pbd (M p-it/s) | Taichi 1.7 CPU (M p-it/s) | ratio |"
        " neighbours (ours / Taichi) | mean rho/rho0 (ours / Taichi) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['n']:,} | {r['threads']} | {r['steps']} | {r['ours'] / 1e6:.2f} | {r['taichi'] / 1e6:.2f} |"
            f" **{r['ratio']:.2f}x** | {r['ours_nb']:.1f} / {r['taichi_nb']:.1f} | {r['ours_rho']:.3f} /"
            f" {r['taichi_rho']:.3f} |"
        )
    return rows


def presets_table() -> None:
    """Density error (hydrostatic column) and dam-break error against wall time, per preset."""
    sys.path.insert(0, str(ROOT))
    from solvers.pbd import PRESETS
    from solvers.pbd.validation import dam_break, hydrostatic_column

    print(
        "\n| preset | iterations | max substep | h | column: mean / max density error | column: COM drift (mm) |"
        " column wall (s) | dam break: particles | dam break: max error vs Martin & Moyce (front, bulk) |"
        " dam break wall (s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, p in PRESETS.items():
        t0 = time.perf_counter()
        col = hydrostatic_column(name)
        tc = time.perf_counter() - t0
        # the dam break scales the preset's radius to the column: draft 10, standard 20, high 40 across
        across = {"draft": 10, "standard": 20, "high": 40}[name]
        t0 = time.perf_counter()
        db = dam_break(name, n_across=across)
        td = time.perf_counter() - t0
        print(
            f"| {name} | {p.iterations} | 1/{round(1 / p.max_dt)} s | {p.h_factor:g} r |"
            f" {100 * col['err_mean']:.2f}% / {100 * col['err_max']:.1f}% | {1000 * col['drift']:.1f} |"
            f" {tc:.1f} | {db['n']} | {100 * db['max_err_front']:.1f}%, {100 * db['max_err_bulk']:.1f}% |"
            f" {td:.1f} |",
            flush=True,
        )


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        print(json.dumps(worker(int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))))
        return
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--only", choices=["speed", "presets"], default=None)
    ap.add_argument(
        "--sides", default="27,46", help="lattice sides: 27 -> 19,683, 46 -> 97,336 particles"
    )
    ap.add_argument("--threads", default="2", help="comma-separated thread counts")
    ap.add_argument(
        "--steps", type=int, default=100, help="steps per rep at ~20k (a quarter at ~100k)"
    )
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument(
        "--rounds", type=int, default=2, help="alternating subprocess rounds per engine"
    )
    a = ap.parse_args()
    if a.only in (None, "speed"):
        speed(
            [int(s) for s in a.sides.split(",")],
            [int(t) for t in a.threads.split(",")],
            a.steps,
            a.reps,
            a.rounds,
        )
    if a.only in (None, "presets"):
        presets_table()


if __name__ == "__main__":
    main()
