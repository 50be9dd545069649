"""Central finite differences of a simulated, rendered video, and the chain rule.

The Numba solvers are not differentiable, and theta has a few dimensions per object, so
dV/dtheta_i is estimated by central differences, one pair of independent simulations per
parameter:  dV/du_i ~ (V(u + h_i e_i) - V(u - h_i e_i)) / (2 h_i), and
dL/du_i = <dL/dV, dV/du_i>.  The truncation error is O(h^2); it is checked against the
estimate at h / 2 (Richardson: the difference is ~3/4 of the error at h) and recorded.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np


def run_all(
    fn: Callable[[np.ndarray], Any], points: Sequence[np.ndarray], workers: int = 1
) -> list:
    """``fn`` at every point: on the Dask cluster running this node if there is one (the
    simulations are independent: the CPU counterpart of the paper's GPUs), else in a
    thread pool of ``workers`` (the solvers release the GIL), else in order."""
    try:
        from distributed import get_worker, worker_client

        get_worker()
    except (ImportError, ValueError):
        pass
    else:
        with worker_client() as client:
            return client.gather(client.map(fn, list(points), pure=False))
    if workers > 1 and len(points) > 1:
        with ThreadPoolExecutor(workers) as pool:
            return list(pool.map(fn, points))
    return [fn(p) for p in points]


def central_points(u: np.ndarray, h: np.ndarray) -> list[np.ndarray]:
    """[u + h_0 e_0, u - h_0 e_0, u + h_1 e_1, ...]."""
    pts = []
    for i in range(len(u)):
        e = np.zeros_like(u)
        e[i] = h[i]
        pts += [u + e, u - e]
    return pts


def central_derivatives(values: Sequence[np.ndarray], h: np.ndarray) -> list[np.ndarray]:
    """dV/du_i from the values at :func:`central_points`."""
    return [(values[2 * i] - values[2 * i + 1]) / (2.0 * h[i]) for i in range(len(h))]


def chain(dL_dV: np.ndarray, dV: Sequence[np.ndarray]) -> np.ndarray:
    """dL/du_i = <dL/dV, dV/du_i> (sums over every frame, pixel and channel)."""
    return np.array([float(np.sum(dL_dV * d)) for d in dV])


@dataclass
class FDCheck:
    """The FD estimate at h against h / 2, per parameter."""

    grad_h: np.ndarray
    grad_h2: np.ndarray

    @property
    def rel_error(self) -> np.ndarray:
        scale = np.maximum(np.abs(self.grad_h2), 1e-300)
        return np.abs(self.grad_h - self.grad_h2) / scale


def fd_gradient(
    f: Callable[[np.ndarray], float], u: np.ndarray, h: np.ndarray, workers: int = 1
) -> np.ndarray:
    """Central-difference gradient of a scalar function (used to check the machinery)."""
    vals = run_all(f, central_points(np.asarray(u, float), np.asarray(h, float)), workers)
    return np.array(central_derivatives([np.asarray(v, float) for v in vals], np.asarray(h)))


class Adam:
    """Adam (Kingma & Ba 2015) on a numpy vector, one learning rate per coordinate."""

    def __init__(self, lr: np.ndarray, betas=(0.9, 0.999), eps: float = 1e-8) -> None:
        self.lr = np.asarray(lr, float)
        self.b1, self.b2 = betas
        self.eps = eps
        self.m = np.zeros_like(self.lr)
        self.v = np.zeros_like(self.lr)
        self.t = 0

    def step(self, u: np.ndarray, g: np.ndarray) -> np.ndarray:
        self.t += 1
        self.m = self.b1 * self.m + (1 - self.b1) * g
        self.v = self.b2 * self.v + (1 - self.b2) * g * g
        mh = self.m / (1 - self.b1**self.t)
        vh = self.v / (1 - self.b2**self.t)
        return u - self.lr * mh / (np.sqrt(vh) + self.eps)
