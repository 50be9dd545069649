"""Numba helpers of the spine nodes (imported only where used, so that loading the
pipeline does not import numba)."""

from __future__ import annotations

import numpy as np
from numba import njit

from solvers.colliders import query


@njit(cache=True, nogil=True)
def deepest(points, planes, fields, data, poses):
    """Deepest penetration (max -phi) of finite points into any collider."""
    worst = 0.0
    for i in range(points.shape[0]):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            continue
        phi = query(x, y, z, planes, fields, data, poses)[0]
        if -phi > worst:
            worst = -phi
    return worst
