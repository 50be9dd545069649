"""The speed/accuracy trade of the MPM presets, measured on the same scenes.

For each preset (draft / standard / high) it runs
  bar        a fixed-free elastic bar (L = 0.4 m, 0.2 x 0.2 m section, E = 1e3 Pa, nu = 0,
             rho = 10) in its first axial mode: error of the measured frequency against
             f1 = sqrt(E / rho) / (4 L);
  drop       an elastic cube (0.2 m, E = 1e5 Pa, nu = 0.3, rho = 1000) falling 0.2 s: error of
             its centre of mass against x0 + g t^2 / 2; then the same cube spinning freely
             (3 rad/s, zero gravity) for 0.8 s: the volume error, the time mean of
             sum(J V0) / sum(V0) - 1 against the exact dilatation of a spinning elastic body,
             rho omega^2 I_perp / (3 K V) = 0.024% (spin_dilatation);
and prints the errors with the wall time of both scenes, as a markdown table, and saves
a plot of error against wall time (benchmarks/mpm_tradeoff.png).

Run:  python benchmarks/mpm_tradeoff.py [--presets draft,standard,high] [--periods 1.25]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solvers.colliders import BoundaryCondition, Colliders  # noqa: E402
from solvers.mpm import PRESETS, Box, ElasticMaterial, MPMObject, MPMSimulator  # noqa: E402

G = 9.81


def bar_error(preset, periods: float, L=0.4, w=0.2, E=1e3, rho=10.0) -> tuple[float, float, int]:
    c = math.sqrt(E / rho)
    f1 = c / (4 * L)
    walls = Colliders()
    walls.add_plane((0, 0, 0), (1, 0, 0), condition=BoundaryCondition.STICKY, name="clamp")
    obj = MPMObject("bar", ElasticMaterial(E=E, nu=0.0, rho=rho), Box((0, 0, 0), (L, w, w)))
    fps = 40 * f1
    sim = MPMSimulator(
        [obj], preset=preset, colliders=walls, gravity=(0, 0, 0), fps=fps, duration=periods / f1
    )
    sim.plan()
    X = sim.x[:, 0].copy()
    sim.v[:, 0] = 0.005 * c * np.sin(np.pi * X / (2 * L))
    tip = X > L - sim.plan().dx
    t0 = time.perf_counter()
    u = []
    for _ in range(int(periods * 40)):
        sim.advance_frame()
        u.append((sim.x[tip, 0] - X[tip]).mean())
    wall = time.perf_counter() - t0
    u = np.array(u)
    t = (np.arange(len(u)) + 1) / fps
    s = np.sign(u)
    i = np.nonzero(s[:-1] * s[1:] < 0)[0]
    zc = t[i] - u[i] * (t[i + 1] - t[i]) / (u[i + 1] - u[i])
    f = 1.0 / (2 * np.mean(np.diff(zc)))
    return abs(f / f1 - 1), wall, len(sim.x)


def spin_dilatation(x, vol, omega: float, E: float, nu: float, rho: float) -> float:
    """The exact mean volumetric strain of a traction-free linear-elastic body spinning at
    omega in equilibrium, for any shape: integrating div(sigma) + rho b = 0 against x gives
    int sigma dV = int rho b x^T dV (virial theorem), with the centrifugal b = omega^2 r_perp,
    so int tr(sigma) dV = rho omega^2 I_perp and mean(J) - 1 = rho omega^2 I_perp / (3 K V),
    I_perp = sum vol |r_perp|^2 over the particles themselves (the discrete body)."""
    K = E / (3 * (1 - 2 * nu))
    r = x - (vol[:, None] * x).sum(0) / vol.sum()
    i_perp = (vol * (r[:, 0] ** 2 + r[:, 1] ** 2)).sum()
    return rho * omega**2 * i_perp / (3 * K * vol.sum())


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
    freely (omega = 3 rad/s about z, zero gravity) for 0.8 s: the volume error
    |<mean J> - 1 - eps|, with <.> the level that the last 0.4 s settles to (settled_mean:
    the cube starts unstressed, so it breathes about its equilibrium, decaying) and eps the exact equilibrium dilatation
    of a spinning elastic body (spin_dilatation: 0.024% here). Returns the free-fall error
    (m), the volume error, the fit's standard error of the settled level,
    eps, the wall time (s) and the particle count."""
    E, nu, rho = 1e5, 0.3, 1000.0
    obj = MPMObject("cube", ElasticMaterial(E=E, nu=nu, rho=rho), Box((0, 1.0, 0), (0.2, 1.2, 0.2)))
    sim = MPMSimulator([obj], preset=preset, fps=50, duration=0.2)
    sim.plan()
    m = sim.mass
    com0 = (m[:, None] * sim.x).sum(0) / m.sum()
    t0 = time.perf_counter()
    for _ in range(10):
        sim.advance_frame()
    com = (m[:, None] * sim.x).sum(0) / m.sum()
    ff = abs(com[1] - (com0[1] - 0.5 * G * sim.time**2))
    omega, fps, duration = 3.0, 250, 0.8
    spin = MPMSimulator([obj], preset=preset, fps=fps, duration=duration, gravity=(0, 0, 0))
    spin.plan()
    eps = spin_dilatation(spin.x.astype(np.float64), spin.vol0, omega, E, nu, rho)
    r = spin.x - spin.x.mean(axis=0)
    spin.v[:] = omega * np.stack([-r[:, 1], r[:, 0], np.zeros(len(r))], axis=1)
    spin.C[:] = np.array([[0, -omega, 0], [omega, 0, 0], [0, 0, 0]])
    n = int(round(fps * duration))
    dil, ts = [], []
    for k in range(n):
        spin.advance_frame()
        if k >= n // 2:  # about 13 breathing periods (about 30 ms each)
            J = np.linalg.det(spin.F.astype(np.float64))
            dil.append((spin.vol0 * J).sum() / spin.vol0.sum() - 1)
            ts.append(spin.time)
    wall = time.perf_counter() - t0
    t, dil = np.array(ts), np.array(dil)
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
