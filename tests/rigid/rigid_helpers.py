"""Shared helpers for the rigid-solver tests (scenes are y-up, SI units)."""

from __future__ import annotations

import numpy as np

from solvers.colliders import Colliders

G = 9.81


def ground(friction: float = 0.5, restitution: float = 0.0, normal=(0.0, 1.0, 0.0)) -> Colliders:
    c = Colliders()
    c.add_plane((0.0, 0.0, 0.0), normal, friction=friction, restitution=restitution, name="ground")
    return c


def apexes(y: np.ndarray, floor: float = 0.02) -> list[float]:
    """Local maxima of a height series after the first contact."""
    first = next(i for i in range(1, len(y) - 1) if y[i] <= y[i - 1] and y[i] < y[i + 1])
    return [
        float(y[i])
        for i in range(max(first, 1), len(y) - 1)
        if y[i] >= y[i - 1] and y[i] > y[i + 1] and y[i] > floor
    ]


def body_up(q: np.ndarray) -> np.ndarray:
    """The body's model y axis in the world for quaternions (..., 4) wxyz."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], -1)
