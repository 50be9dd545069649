"""The refined parameters theta and their unconstrained coordinates u.

Finite differences and Adam work in u, where every value is feasible and steps are
relative: log E, log rho, log friction; nu = 0.49 sigmoid(u) (below the incompressible
limit); restitution = sigmoid(u). A step h in u is a relative change of about h in E.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from solvers.errors import ConfigError

# field -> (kind of map, lower bound, upper bound) of the physical value
FIELDS: dict[str, tuple[str, float, float]] = {
    "E": ("log", 1.0e2, 1.0e10),
    "density": ("log", 1.0, 2.5e4),
    "friction": ("log", 1.0e-3, 5.0),
    "yield_stress": ("log", 1.0, 1.0e9),
    "viscosity": ("log", 1.0e-6, 1.0e3),
    "nu": ("logit", 0.0, 0.49),
    "restitution": ("logit", 0.0, 1.0),
}

# What Theta means per material kind when the scene asks for refinement without naming
# fields: the paper's {E, nu, rho} for the MPM kinds; a rigid body's trajectory does not
# depend on its density (mass cancels under gravity and contact), so restitution.
DEFAULT_FIELDS: dict[str, tuple[str, ...]] = {
    "elastic": ("E", "nu", "density"),
    "plastic": ("E", "nu", "density"),
    "granular": ("E", "nu", "density"),
    "snow": ("E", "nu", "density"),
    "rigid": ("restitution",),
    "fluid": ("viscosity",),
    "static": (),
}


def _sigmoid(u: float) -> float:
    return 1.0 / (1.0 + math.exp(-u)) if u >= 0 else math.exp(u) / (1.0 + math.exp(u))


@dataclass(frozen=True)
class ThetaParam:
    """One refined scalar: ``materials[object][field]``."""

    object: str
    field: str

    @property
    def label(self) -> str:
        return f"{self.object}.{self.field}"

    def to_u(self, value: float) -> float:
        kind, lo, hi = FIELDS[self.field]
        if kind == "log":
            return math.log(min(max(float(value), lo), hi))
        x = min(max(float(value) / hi, 1e-6), 1.0 - 1e-6)
        return math.log(x / (1.0 - x))

    def from_u(self, u: float) -> float:
        kind, lo, hi = FIELDS[self.field]
        if kind == "log":
            return float(min(max(math.exp(min(max(u, -700.0), 700.0)), lo), hi))
        return float(hi * _sigmoid(u))


def theta_params(objects, materials: dict, wanted) -> list[ThetaParam]:
    """The refined parameters: ``wanted`` is None (each object's kind defaults), a list of
    fields (for every dynamic object that has them) or a mapping object -> fields."""
    out: list[ThetaParam] = []
    for name in objects:
        m = materials[name]
        kind = m["kind"]
        if isinstance(wanted, dict):
            fields = tuple(wanted.get(name, ()))
        elif wanted is None:
            fields = DEFAULT_FIELDS.get(kind, ())
        else:
            fields = tuple(f for f in wanted if f in m)
        for f in fields:
            if f not in FIELDS:
                raise ConfigError(
                    f"refine.theta: {f!r} cannot be refined; refinable: {', '.join(FIELDS)}"
                )
            if f not in m or m[f] is None:
                raise ConfigError(
                    f"refine.theta: object {name!r} ({kind}) has no {f!r}; refine one of "
                    f"{', '.join(k for k in FIELDS if k in m)}"
                )
            out.append(ThetaParam(name, f))
    return out


def apply_theta(materials: dict, params: list[ThetaParam], u: np.ndarray) -> dict:
    """A copy of ``materials`` with the values of ``params`` set from ``u``."""
    out = {k: dict(v) for k, v in materials.items()}
    for p, ui in zip(params, u):
        out[p.object][p.field] = p.from_u(float(ui))
    return out
