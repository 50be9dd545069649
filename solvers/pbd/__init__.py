"""PBD fluid solver (Position Based Fluids, Macklin & Mueller 2013) with the CP4D paper's effects.

Arrays in, arrays out; no graph imports. The API (see docs/pbd.md)::

    from solvers.pbd import PBFSolver, FluidVolume, Emitter, FluidMaterial, FluidEffects, Domain
    s = PBFSolver([FluidVolume.box((0, 0, 0), (0.2, 0.4, 0.2))], material=FluidMaterial(),
                  effects=FluidEffects(cohesion=2.0), preset="standard",
                  domain=Domain((0, 0, 0), (1, 1, 1)))
    plan = s.plan(n_frames=60, fps=30)      # raises InfeasibleSceneError before any work
    for fr in s.frames(60, 30):             # fr.positions, fr.velocities (id order), fr.diagnostics
        ...
    g = s.gaussians()                      # means / scales / rotations / opacities for rendering
"""

import os

# Numba's OpenMP workers spin between parallel regions by default. On a shared machine
# (2 cores, several processes) that spinning starves the threads doing the work: the 20k
# benchmark measured 0.41x Taichi with the default and 1.31x with passive waiting, in the
# same run (docs/pbd.md). A user's own setting wins; it only acts if set before Numba
# starts its thread pool.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from solvers.pbd.options import (  # noqa: E402
    PRESETS,
    Diagnostics,
    Domain,
    FluidEffects,
    FluidMaterial,
    Preset,
    get_preset,
)
from solvers.pbd.solver import Frame, PBFSolver, Plan, RunResult, lattice_constants  # noqa: E402
from solvers.pbd.sources import Emitter, FluidVolume, lattice_in_box  # noqa: E402

__all__ = [
    "PRESETS",
    "Diagnostics",
    "Domain",
    "Emitter",
    "FluidEffects",
    "FluidMaterial",
    "FluidVolume",
    "Frame",
    "PBFSolver",
    "Plan",
    "Preset",
    "RunResult",
    "get_preset",
    "lattice_constants",
    "lattice_in_box",
]
