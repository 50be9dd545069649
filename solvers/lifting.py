"""Stage I lifting numerics: pixels + depth -> 3D Gaussians (G_b, G_f), the RANSAC ground
plane, and the shape metrics (Chamfer after the best similarity). Arrays in, arrays out.

Cameras are passed as (K (3, 3), world_to_camera (4, 4), width, height); points are in
the world frame of that camera (y up) unless a name says camera frame.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from solvers.errors import ConfigError


def unproject(K: np.ndarray, V: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """World points (H, W, 3) of every pixel centre at camera-z ``depth`` (H, W)."""
    H, W = depth.shape
    j, i = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    z = depth.astype(np.float64)
    pc = np.stack([(j - K[0, 2]) / K[0, 0] * z, (i - K[1, 2]) / K[1, 1] * z, z], -1)
    return (pc - V[:3, 3]) @ V[:3, :3]


def _frames(t1: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) with columns (t1, n x t1, n) (t1 made orthogonal to n)."""
    t1 = t1 - (t1 * n).sum(-1, keepdims=True) * n
    t1 /= np.maximum(np.linalg.norm(t1, axis=-1, keepdims=True), 1e-12)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2, n], axis=-1)


def rotmat_to_quat(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations -> (N, 4) w, x, y, z (Shepperd's method, w >= 0)."""
    from cp4d_graph.splats.model import rotmat_to_quat as r2q

    return r2q(R)


def pixel_gaussians(
    rgb: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    V: np.ndarray,
    mask: np.ndarray | None = None,
    sigma_px: float = 0.35,
    jump: float = 0.05,
) -> dict[str, np.ndarray]:
    """One flat Gaussian per pixel (where ``mask``), at the pixel centre's 3D point.

    Its disc lies in the surface's tangent plane, estimated from the neighbouring pixels'
    points (the side whose depth jumps less than ``jump`` relatively; across a depth
    edge the disc faces the camera), with standard deviations ``sigma_px`` times the
    pixel's footprint along the image axes, so that it covers its pixel at the reference
    view and neighbouring discs overlap when seen from nearby views. Thickness 5%.
    """
    H, W = depth.shape
    P = unproject(K, V, depth)
    z = depth.astype(np.float64)

    def tangent(axis: int) -> np.ndarray:
        fwd = np.roll(P, -1, axis) - P
        bwd = P - np.roll(P, 1, axis)
        zf = np.abs(np.roll(z, -1, axis) - z) / z
        zb = np.abs(z - np.roll(z, 1, axis)) / z
        last = [slice(None)] * 2
        last[axis] = -1
        zf[tuple(last)] = np.inf
        first = [slice(None)] * 2
        first[axis] = 0
        zb[tuple(first)] = np.inf
        t = np.where((zf <= zb)[..., None], fwd, bwd)
        ok = np.minimum(zf, zb) < jump
        return t, ok

    tu, oku = tangent(1)
    tv, okv = tangent(0)
    R = V[:3, :3]
    cam_x, cam_y, cam_z = R[0], R[1], R[2]  # camera axes in world coordinates
    fu = z / K[0, 0]
    fv = z / K[1, 1]
    flat = ~(oku & okv)  # a depth edge: a disc facing the camera, one footprint across
    tu = np.where(flat[..., None], cam_x * fu[..., None], tu)
    tv = np.where(flat[..., None], cam_y * fv[..., None], tv)
    n = np.cross(tu, tv)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    n = np.where(((n @ cam_z) > 0)[..., None], -n, n)  # towards the camera
    sel = np.ones((H, W), bool) if mask is None else np.asarray(mask, bool)
    Rg = _frames(tu[sel], n[sel])
    su = np.linalg.norm(tu[sel], axis=-1)
    sv = np.abs((tv[sel] * Rg[:, :, 1]).sum(-1))
    sv = np.maximum(sv, 0.3 * su)  # grazing views: keep the disc from degenerating
    s = sigma_px * np.stack([su, sv, 0.05 * np.minimum(su, sv)], axis=1)
    return {
        "position": P[sel],
        "scale": np.maximum(s, 1e-6),
        "rotation": rotmat_to_quat(Rg),
        "opacity": np.full(int(sel.sum()), 0.99),
        "color": np.clip(rgb[sel].astype(np.float64), 0.0, 1.0),
        "pixel": np.argwhere(sel),
        "normal": n[sel],
        "edge": flat[sel],
    }


def ransac_plane(
    points: np.ndarray,
    up_prior: np.ndarray,
    threshold: float,
    *,
    iterations: int = 300,
    max_angle_deg: float = 35.0,
    seed: int = 0,
) -> tuple[np.ndarray, float, np.ndarray]:
    """The ground plane n . x = d (|n| = 1, n within ``max_angle_deg`` of ``up_prior``) with
    the most inliers (|n . x - d| < threshold), refined by least squares on them.

    Returns (n, d, inlier mask). Candidates tilted beyond the prior's cone are refused, so
    a wall never wins over the floor; of two horizontal planes (a table top and the floor)
    the one holding more of the points wins."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 3:
        raise ConfigError(f"ransac_plane: need at least 3 points, got {len(pts)}")
    up = np.asarray(up_prior, float) / np.linalg.norm(up_prior)
    cos_max = np.cos(np.radians(max_angle_deg))
    rng = np.random.default_rng(seed)
    best = (-1, None, None)
    idx = rng.integers(0, len(pts), size=(iterations, 3))
    for a, b, c in idx:
        n = np.cross(pts[b] - pts[a], pts[c] - pts[a])
        ln = np.linalg.norm(n)
        if ln < 1e-12:
            continue
        n /= ln
        if n @ up < 0:
            n = -n
        if n @ up < cos_max:
            continue
        d = n @ pts[a]
        count = int((np.abs(pts @ n - d) < threshold).sum())
        if count > best[0]:
            best = (count, n, d)
    if best[1] is None:
        raise ConfigError(
            "ransac_plane: no plane within "
            f"{max_angle_deg} deg of the camera's up direction; is there ground in the image?"
        )
    n, d = best[1], best[2]
    for _ in range(3):  # least-squares refinement on the inliers
        inl = np.abs(pts @ n - d) < threshold
        c = pts[inl].mean(axis=0)
        _, _, vt = np.linalg.svd(pts[inl] - c, full_matrices=False)
        n = vt[2] if vt[2] @ up > 0 else -vt[2]
        d = float(n @ c)
    return n, d, np.abs(pts @ n - d) < threshold


def align_up(n: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector n onto +y."""
    y = np.array([0.0, 1.0, 0.0])
    v = np.cross(n, y)
    c = float(n @ y)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def similarity_icp(src: np.ndarray, dst: np.ndarray, iterations: int = 30):
    """Similarity (s, R, t) with s R src + t close to dst by ICP (Umeyama per step), from
    the identity; both clouds are expected roughly pre-aligned (centred, same scale)."""
    tree = cKDTree(dst)
    s, R, t = 1.0, np.eye(3), np.zeros(3)
    for _ in range(iterations):
        cur = s * src @ R.T + t
        _, j = tree.query(cur)
        s, R, t = umeyama(src, dst[j])
    return s, R, t


def umeyama(a: np.ndarray, b: np.ndarray):
    """Least-squares similarity b ~ s R a + t (Umeyama 1991)."""
    ma, mb = a.mean(0), b.mean(0)
    A, B = a - ma, b - mb
    U, S, Vt = np.linalg.svd(B.T @ A / len(a))
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / max((A * A).sum() / len(a), 1e-300))
    return s, R, mb - s * R @ ma


def normalise(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(points centred on their bounding box, divided by the largest extent; centre; extent)."""
    lo, hi = points.min(0), points.max(0)
    c = 0.5 * (lo + hi)
    ext = float(np.max(hi - lo))
    return (points - c) / max(ext, 1e-12), c, ext


def chamfer_after_similarity(pred: np.ndarray, true: np.ndarray, iterations: int = 30) -> float:
    """Symmetric Chamfer distance (mean of the two mean nearest-neighbour distances) of the
    two clouds after each is normalised to unit extent and pred is aligned to true by a
    similarity ICP, in units of the true shape's largest extent."""
    p, _, _ = normalise(pred)
    q, _, _ = normalise(true)
    s, R, t = similarity_icp(p, q, iterations)
    p = s * p @ R.T + t
    d1, _ = cKDTree(q).query(p)
    d2, _ = cKDTree(p).query(q)
    return float(0.5 * (d1.mean() + d2.mean()))
