"""Validation scenes shared by the tests and benchmarks/pbd_speed.py.

hydrostatic_column: a column of water at rest in a closed box (density error, drift).
dam_break: Martin & Moyce (1952), a square column of height a collapsing along a tank floor.
"""

from __future__ import annotations

import math

import numpy as np

from solvers.pbd.options import Domain, FluidMaterial, get_preset
from solvers.pbd.solver import PBFSolver
from solvers.pbd.sources import FluidVolume

# Martin & Moyce (1952), a = 2.25 in: (T = t sqrt(2 g / a), Z = z / a)
MARTIN_MOYCE_225 = np.array([(0.832, 1.217), (1.219, 1.474), (1.997, 2.292), (2.547, 2.995)])


def hydrostatic_column(
    preset: str = "standard",
    *,
    cells=(8, 16, 8),
    seconds: float = 2.0,
    fps: float = 30.0,
    **overrides,
) -> dict:
    """A column of cells[0] x cells[1] x cells[2] particles at the preset's radius, at rest in
    a closed box twice its height. Returns the density error (mean over frames after the
    first 0.25 s, and the max), the centre-of-mass drift over the run and the final state."""
    p = get_preset(preset, **overrides)
    d = p.spacing
    size = np.array(cells, float) * d
    s = PBFSolver(
        [FluidVolume.box((0, 0, 0), tuple(size))],
        preset=p,
        domain=Domain((0, 0, 0), (size[0], 2 * size[1], size[2])),
        name="column",
    )
    n_frames = int(round(seconds * fps)) + 1
    com0 = None
    errs, errmax = [], 0.0
    for fr in s.frames(n_frames, fps):
        if com0 is None:
            com0 = fr.positions.mean(0)
        if fr.time >= 0.25:
            errs.append(fr.diagnostics.density_error_mean)
            errmax = max(errmax, fr.diagnostics.density_error_max)
    com = fr.positions.mean(0)
    return dict(
        err_mean=float(np.mean(errs)),
        err_max=errmax,
        drift=float(np.linalg.norm(com - com0)),
        n=s.n_particles,
        final=fr,
        solver=s,
    )


def dam_break(
    preset: str = "standard",
    *,
    n_across: int = 20,
    depth_layers: int = 4,
    a: float = 2.25 * 0.0254,
    g: float = 9.81,
    T_end: float = 2.6,
    fps: float = 400.0,
    **overrides,
) -> dict:
    """Martin & Moyce's dam break in a slab `depth_layers` particles deep (free-slip side walls).

    The preset's iterations and substep policy are used with the particle radius set so that
    the column is n_across particles wide. Two surge-front measures, both + r (the particle's
    own extent): `front` = the largest x of any particle, `bulk` = the 99.5th percentile of x
    (the leading edge of the continuous fluid, without the few leading droplets).
    """
    d = a / n_across
    r = d / 2
    p = get_preset(preset, particle_radius=r, **overrides)
    depth = depth_layers * d
    s = PBFSolver(
        [FluidVolume.box((0, 0, 0), (a, a, depth))],
        material=FluidMaterial(),
        preset=p,
        domain=Domain((0, 0, 0), (5 * a, 2 * a, depth)),
        gravity=(0, -g, 0),
        name="dam",
    )
    scale = math.sqrt(2 * g / a)
    n_frames = int(T_end / scale * fps) + 2
    T, front, bulk = [], [], []
    for fr in s.frames(n_frames, fps):
        x = fr.positions[:, 0]
        T.append(fr.time * scale)
        front.append((x.max() + r) / a)
        bulk.append((np.percentile(x, 99.5) + r) / a)
    T = np.array(T)
    ref = MARTIN_MOYCE_225
    zf = np.interp(ref[:, 0], T, front)
    zb = np.interp(ref[:, 0], T, bulk)
    ef = (zf - ref[:, 1]) / ref[:, 1]
    eb = (zb - ref[:, 1]) / ref[:, 1]
    return dict(
        T=T,
        front=np.array(front),
        bulk=np.array(bulk),
        err_front=ef,
        err_bulk=eb,
        max_err_front=float(np.abs(ef).max()),
        max_err_bulk=float(np.abs(eb).max()),
        n=s.n_particles,
        solver=s,
    )
