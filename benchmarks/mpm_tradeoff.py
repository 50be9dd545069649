"""The speed/accuracy trade of the MPM presets, measured on the same scenes.

For each preset (draft / standard / high) it runs
  bar        a fixed-free elastic bar (L = 0.4 m, 0.2 x 0.2 m section, E = 1e3 Pa, nu = 0,
             rho = 10) in its first axial mode: error of the measured frequency against
             f1 = sqrt(E / rho) / (4 L);
  drop       an elastic cube (0.2 m, E = 1e5 Pa, nu = 0.3, rho = 1000) falling 0.2 s: error of
             its centre of mass against x0 + g t^2 / 2; then the same cube spinning freely
             (3 rad/s, zero gravity) for 0.8 s: the volume error, the time mean of
             sum(J V0) / sum(V0) - 1 against the exact dilatation of a spinning elastic body,
             rho omega^2 I_perp / (3 K V) = 0.024% (solvers.mpm.validation.spin_dilatation);
and prints the errors with the wall time of both scenes, as a markdown table, and saves
a plot of error against wall time (benchmarks/mpm_tradeoff.png).

Run:  python benchmarks/mpm_tradeoff.py [--presets draft,standard,high] [--periods 1.25]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solvers.mpm import PRESETS, Box, ElasticMaterial, MPMObject, MPMSimulator  # noqa: E402
from solvers.mpm.validation import bar_frequency, spinning_cube  # noqa: E402

G = 9.81


def bar_error(preset, periods: float) -> tuple[float, float, int]:
    """The bar (L = 0.4 m, 0.2 x 0.2 m section): |f / f1 - 1|, wall time, particles."""
    r = bar_frequency(preset, L=0.4, width=0.2, E=1e3, rho=10.0, periods=periods)
    return abs(r["f"] / r["f1"] - 1), r["wall"], r["n_particles"]


def settled_mean(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """The level that a decaying oscillation y(t) settles to, and its standard error: a
    least-squares fit of y = m + exp(-g t) (a cos(w t) + b sin(w t)), started from the
    crossings of the plain mean. A plain time mean is off by up to amplitude / (pi N) over
    N and a fraction periods, and even a whole-period mean is biased by the decay."""
    from scipy.optimize import curve_fit

    t = t - t[0]
    m0 = float(y.mean())
    up = np.nonzero((y[:-1] < m0) & (y[1:] >= m0))[0]
    w0 = 2 * np.pi / np.mean(np.diff(t[up])) if len(up) >= 3 else 2 * np.pi / (t[-1] / 4)

    def model(t, m, g, w, a, b):
        e = np.exp(-g * t)
        return m + e * (a * np.cos(w * t) + b * np.sin(w * t))

    amp = float(np.std(y)) * np.sqrt(2)
    try:
        p, cov = curve_fit(model, t, y, p0=(m0, 1.0, w0, amp, amp), maxfev=20000)
    except RuntimeError:  # no clean oscillation: the plain mean and its sampling error
        return m0, float(np.std(y) / np.sqrt(len(y)))
    return float(p[0]), float(np.sqrt(cov[0, 0]))


def drop_errors(preset) -> tuple[float, float, float, float, float, int]:
    """Free fall of a cube for 0.2 s (centre-of-mass error), then the same cube spinning
    freely (validation.spinning_cube: omega = 3 rad/s about z, zero gravity, 0.8 s): the
    volume error |<mean J> - 1 - eps|, with <.> the level that the last 0.4 s settles to
    (settled_mean: the cube starts unstressed, so it breathes about its equilibrium,
    decaying) and eps the exact equilibrium dilatation (validation.spin_dilatation: 0.024%
    here). Returns the free-fall error (m), the volume error, the fit's standard error of
    the settled level, eps, the wall time (s) and the particle count."""
    mat = ElasticMaterial(E=1e5, nu=0.3, rho=1000.0)
    obj = MPMObject("cube", mat, Box((0, 1.0, 0), (0.2, 1.2, 0.2)))
    sim = MPMSimulator([obj], preset=preset, fps=50, duration=0.2)
    sim.plan()
    m = sim.mass
    com0 = (m[:, None] * sim.x).sum(0) / m.sum()
    t0 = time.perf_counter()
    for _ in range(10):
        sim.advance_frame()
    com = (m[:, None] * sim.x).sum(0) / m.sum()
    ff = abs(com[1] - (com0[1] - 0.5 * G * sim.time**2))
    spin = spinning_cube(preset, mat, omega=3.0, fps=250, duration=0.8)
    wall = time.perf_counter() - t0
    t, dil, eps = spin["t"], spin["dilatation"], spin["exact"]
    mean, spread = settled_mean(t, dil)
    return ff, abs(mean - eps), spread, eps, wall, len(sim.x)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--presets", default="draft,standard,high")
    ap.add_argument("--periods", type=float, default=1.25)
    ap.add_argument("--plot", default=str(ROOT / "benchmarks" / "mpm_tradeoff.png"))
    args = ap.parse_args()
    rows = []
    for name in args.presets.split(","):
        p = PRESETS[name]
        fe, wb, nb = bar_error(p, args.periods)
        ff, drift, spread, eps, wd, nd = drop_errors(p)
        rows.append((name, fe, ff, drift, wb + wd, nb, nd, spread, eps))
        print(f"{name}: bar {100 * fe:.2f}%  free fall {ff * 1e3:.3f} mm  volume error {drift:.2e} ({100 * drift / eps:.2f}% of {100 * eps:.4f}%; fit +-{spread:.1e})  "
              f"wall {wb + wd:.1f} s", flush=True)  # fmt: skip
    print()
    print(
        "| preset | cells across | cfl / wave cfl | bar f1 error | free-fall error (0.2 s) | volume error (spinning cube) | wall time (both scenes) | particles (bar / drop) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, fe, ff, drift, wall, nb, nd, spread, eps in rows:
        p = PRESETS[name]
        print(f"| {name} | {p.cells_across} | {p.cfl} / {p.wave_cfl} | {100 * fe:.2f}% | {ff * 1e3:.3f} mm | "
              f"{drift:.1e} ({100 * drift / eps:.2f}% of the dilatation; fit +-{spread:.0e}) | {wall:.1f} s | {nb:,} / {nd:,} |")  # fmt: skip
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.5))
        walls = [r[4] for r in rows]
        for k, label in (
            (1, "bar frequency error"),
            (2, "free-fall error / 0.2 m"),
            (3, "volume error (fraction of volume)"),
        ):
            vals = [r[k] / (0.2 if k == 2 else 1.0) for r in rows]
            ax.loglog(walls, vals, "o-", label=label)
            for r, v in zip(rows, vals):
                ax.annotate(r[0], (r[4], v), fontsize=7)
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel("relative error")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"\nplot: {args.plot}")
    except ImportError:
        print("matplotlib not installed: no plot")


if __name__ == "__main__":
    main()
