"""The engine's example pipeline: 2-D heat diffusion, checked against its analytic solution.

Real numeric work at a small size, so that the engine can be exercised end to end
before the physics lands: five nodes (grid -> initial -> simulate -> metrics, render)
that read dotted scene parameters, derive randomness from their key, run a Numba
kernel (releasing the GIL), check stability and NaNs, and write a video side file.

On the square [0, L]^2 with u = 0 on the boundary, the mode
u0 = A sin(m pi x / L) sin(n pi y / L) decays as exp(-alpha k^2 t) with
k^2 = (m^2 + n^2) (pi / L)^2; ``metrics`` reports the error against that solution.
"""

from __future__ import annotations

import math

import imageio.v2 as imageio
import numpy as np
import xarray as xr
from numba import njit

from cp4d_graph import Artifact, NodeContext, Pipeline, node, param
from solvers.errors import ConfigError, SimulationError


@njit(cache=True, nogil=True)
def _ftcs(u: np.ndarray, r: float, steps: int) -> None:
    """``steps`` explicit (FTCS) steps in place, Dirichlet u = 0 on the boundary.

    r = alpha dt / h^2 (stable for r <= 1/4).
    """
    nx, ny = u.shape
    v = u.copy()
    for _ in range(steps):
        for i in range(1, nx - 1):
            for j in range(1, ny - 1):
                v[i, j] = u[i, j] + r * (
                    u[i + 1, j] + u[i - 1, j] + u[i, j + 1] + u[i, j - 1] - 4.0 * u[i, j]
                )
        for i in range(1, nx - 1):
            for j in range(1, ny - 1):
                u[i, j] = v[i, j]


@node("grid", version="1", params={"n": "grid.n", "length": param("grid.length", default=1.0)})
def grid(ctx: NodeContext, *, n: int, length: float) -> xr.Dataset:
    """A uniform n x n grid on [0, L]^2 (boundary points included)."""
    if not isinstance(n, int) or n < 5:
        raise ConfigError(f"scene {ctx.scene!r}: grid.n must be an integer >= 5, got {n!r}")
    if not length > 0:
        raise ConfigError(f"scene {ctx.scene!r}: grid.length must be > 0, got {length!r}")
    c = np.linspace(0.0, float(length), n)
    return xr.Dataset(
        coords={"x": ("x", c, {"units": "m"}), "y": ("y", c, {"units": "m"})},
        attrs={"spacing_m": float(c[1] - c[0]), "length_m": float(length)},
    )


@node(
    "initial",
    version="1",
    params={
        "modes": "heat.modes",
        "amplitude": param("heat.amplitude", default=1.0),
        "noise": param("init.noise", default=0.0),
    },
    inputs=["grid"],
)
def initial(
    ctx: NodeContext, grid: xr.Dataset, *, modes, amplitude: float, noise: float
) -> xr.Dataset:
    """One sine mode plus seeded Gaussian noise (noise comes from ctx.rng: reproducible)."""
    m, k = (int(v) for v in modes)
    L = grid.attrs["length_m"]
    x, y = grid.x.values, grid.y.values
    u = amplitude * np.outer(np.sin(m * math.pi * x / L), np.sin(k * math.pi * y / L))
    if noise:
        u = u + noise * ctx.rng().standard_normal(u.shape)
    u[0, :] = u[-1, :] = u[:, 0] = u[:, -1] = 0.0
    return xr.Dataset({"u0": (("x", "y"), u, {"units": "K"})}, coords=grid.coords)


@node(
    "simulate",
    version="1",
    params={
        "alpha": "heat.alpha",
        "t_end": "heat.t_end",
        "frames": param("heat.frames", default=20),
        "dt": param("heat.dt", default="auto"),
    },
    inputs=["grid", "initial"],
)
def simulate(ctx: NodeContext, grid: xr.Dataset, initial: xr.Dataset, *, alpha, t_end, frames, dt):
    """Explicit diffusion; refuses an unstable dt and reports NaNs with the frame."""
    h = grid.attrs["spacing_m"]
    dt_max = h * h / (4.0 * alpha)
    if dt == "auto":
        dt = 0.9 * dt_max
    elif not 0 < dt <= dt_max:
        raise ConfigError(
            f"scene {ctx.scene!r}: heat.dt = {dt} s exceeds the stability limit "
            f"h^2/(4 alpha) = {dt_max:.3g} s; lower heat.dt, use 'auto', or coarsen grid.n"
        )
    steps_per_frame = max(1, math.ceil(t_end / frames / dt))
    dt = t_end / frames / steps_per_frame
    r = alpha * dt / (h * h)
    u = np.array(initial.u0.values, dtype=np.float64)
    out = np.empty((frames + 1,) + u.shape)
    out[0] = u
    for f in range(1, frames + 1):
        _ftcs(u, r, steps_per_frame)
        if not np.isfinite(u).all():
            raise SimulationError("non-finite temperature", solver="ftcs", frame=f, object="plate")
        out[f] = u
    t = np.linspace(0.0, t_end, frames + 1)
    return Artifact(
        xr.Dataset(
            {"u": (("t", "x", "y"), out, {"units": "K"})},
            coords={"t": ("t", t, {"units": "s"}), **grid.coords},
            attrs={"alpha_m2_per_s": float(alpha)},
        ),
        meta={"dt_s": dt, "steps": steps_per_frame * frames, "r": r},
    )


@node(
    "metrics",
    version="1",
    params={"modes": "heat.modes", "amplitude": param("heat.amplitude", default=1.0)},
    inputs=["grid", "simulate"],
)
def metrics(
    ctx: NodeContext, grid: xr.Dataset, simulate: xr.Dataset, *, modes, amplitude
) -> xr.Dataset:
    """Relative L2 error against the analytic mode decay, and the fitted decay rate."""
    m, k = (int(v) for v in modes)
    L = grid.attrs["length_m"]
    alpha = simulate.attrs["alpha_m2_per_s"]
    x, y, t = grid.x.values, grid.y.values, simulate.t.values
    shape = np.outer(np.sin(m * math.pi * x / L), np.sin(k * math.pi * y / L))
    rate = alpha * (m * m + k * k) * (math.pi / L) ** 2
    exact = amplitude * np.exp(-rate * t)[:, None, None] * shape
    u = simulate.u.values
    err = np.sqrt(((u - exact) ** 2).sum(axis=(1, 2)) / (exact**2).sum(axis=(1, 2)))
    proj = (u * shape).sum(axis=(1, 2)) / (shape * shape).sum()
    fitted = -np.polyfit(t, np.log(np.abs(proj)), 1)[0]
    return xr.Dataset(
        {
            "rel_l2_error": ("t", err, {"units": "1"}),
            "mode_amplitude": ("t", proj, {"units": "K"}),
            "decay_rate": ((), fitted, {"units": "1/s"}),
            "decay_rate_exact": ((), rate, {"units": "1/s"}),
        },
        coords={"t": simulate.t},
    )


@node("render", version="1", params={"fps": param("render.fps", default=10)}, inputs=["simulate"])
def render(ctx: NodeContext, simulate: xr.Dataset, *, fps: int) -> Artifact:
    """An mp4 of the temperature field (side file) and its first frame as a thumbnail."""
    u = simulate.u.values
    lo, hi = float(u.min()), float(u.max())
    frames = np.round(255.0 * (u - lo) / max(hi - lo, 1e-30)).astype(np.uint8)
    pad = [(0, 0), (0, (-u.shape[1]) % 16), (0, (-u.shape[2]) % 16)]
    frames = np.pad(frames, pad)
    writer = imageio.get_writer(
        ctx.file("heat.mp4"),
        fps=fps,
        codec="libx264",
        macro_block_size=16,
        ffmpeg_params=["-threads", "1", "-fflags", "+bitexact", "-flags", "+bitexact"],
        output_params=["-map_metadata", "-1"],
    )
    with writer:
        for f in frames:
            writer.append_data(np.repeat(f[:, :, None], 3, axis=2))
    return Artifact(
        {"thumbnail": (("x", "y"), frames[0, : u.shape[1], : u.shape[2]], {"units": "gray level"})},
        meta={"fps": fps, "frames": int(u.shape[0]), "value_range_K": [lo, hi]},
        files=["heat.mp4"],
    )


PIPELINE = Pipeline("examples", [grid, initial, simulate, metrics, render], doc=__doc__ or "")
