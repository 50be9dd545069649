"""Errors shared by every solver.

Solvers know nothing of the graph, but the graph must be able to tell a user *which*
object, frame and particle went wrong and what to change, so every solver raises one
of these instead of returning NaNs or crashing inside a kernel.
"""

from __future__ import annotations


class SolverError(Exception):
    """Base class of all solver errors."""


class ConfigError(SolverError, ValueError):
    """A parameter is invalid (names the object, the field, the value and the fix)."""


class InfeasibleSceneError(SolverError):
    """The scene cannot run within the preset's budget; raised before any work is done."""


class SimulationError(SolverError):
    """Numerical trouble detected during a run (NaN/inf, a particle leaving the domain...).

    The location is kept as attributes so callers can record it in a scene index.
    """

    def __init__(
        self,
        message: str,
        *,
        solver: str | None = None,
        frame: int | None = None,
        substep: int | None = None,
        object: str | None = None,
        particle: int | None = None,
        body: str | None = None,
    ) -> None:
        where = []
        for label, value in (
            ("solver", solver),
            ("frame", frame),
            ("substep", substep),
            ("object", object),
            ("body", body),
            ("particle", particle),
        ):
            if value is not None:
                where.append(f"{label}={value!r}" if isinstance(value, str) else f"{label}={value}")
        super().__init__(f"{message} ({', '.join(where)})" if where else message)
        self.solver = solver
        self.frame = frame
        self.substep = substep
        self.object = object
        self.particle = particle
        self.body = body
