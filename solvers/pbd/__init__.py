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

from solvers.pbd.options import (
    PRESETS,
    Diagnostics,
    Domain,
    FluidEffects,
    FluidMaterial,
    Preset,
    get_preset,
)
from solvers.pbd.solver import Frame, PBFSolver, Plan, RunResult, lattice_constants
from solvers.pbd.sources import Emitter, FluidVolume, lattice_in_box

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
