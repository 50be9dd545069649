"""Mesh sampling kernels: area-weighted surface samples and a winding-number inside test."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def sample_triangles(vertices: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator):
    """n points uniform over the surface: a face with probability area/total, then uniform in it.

    Returns (points (n, 3), face index (n,), barycentric weights (n, 3)).
    """
    areas = triangle_areas(vertices, faces)
    cdf = np.cumsum(areas)
    face = np.searchsorted(cdf, rng.uniform(0.0, cdf[-1], n), side="right")
    face = np.minimum(face, len(faces) - 1)
    r1 = np.sqrt(rng.uniform(0.0, 1.0, n))
    r2 = rng.uniform(0.0, 1.0, n)
    bary = np.stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2], axis=1)
    tri = vertices[faces[face]]  # (n, 3, 3)
    return np.einsum("nk,nkd->nd", bary, tri), face, bary


@njit(cache=True, nogil=True, parallel=True)
def winding_numbers(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Generalised winding number of each point (1 inside a closed outward-oriented mesh, 0 out).

    Sum of the signed solid angles of the triangles (Van Oosterom & Strackee), over 4 pi.
    """
    n = points.shape[0]
    out = np.empty(n)
    for i in prange(n):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        total = 0.0
        for f in range(faces.shape[0]):
            a0 = vertices[faces[f, 0], 0] - px
            a1 = vertices[faces[f, 0], 1] - py
            a2 = vertices[faces[f, 0], 2] - pz
            b0 = vertices[faces[f, 1], 0] - px
            b1 = vertices[faces[f, 1], 1] - py
            b2 = vertices[faces[f, 1], 2] - pz
            c0 = vertices[faces[f, 2], 0] - px
            c1 = vertices[faces[f, 2], 1] - py
            c2 = vertices[faces[f, 2], 2] - pz
            la = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
            lb = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
            lc = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            det = a0 * (b1 * c2 - b2 * c1) - a1 * (b0 * c2 - b2 * c0) + a2 * (b0 * c1 - b1 * c0)
            den = (
                la * lb * lc
                + (a0 * b0 + a1 * b1 + a2 * b2) * lc
                + (b0 * c0 + b1 * c1 + b2 * c2) * la
                + (c0 * a0 + c1 * a1 + c2 * a2) * lb
            )
            total += 2.0 * math.atan2(det, den)
        out[i] = total / (4.0 * math.pi)
    return out
