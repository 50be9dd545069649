"""World-frame geometry of scene objects at t = 0: rotations, bounds, overlap checks."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cp4d_graph.scene import shapes as SH


def rotation_matrix(q: Sequence[float]) -> np.ndarray:
    """3x3 rotation of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def world_aabb(obj) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned world bounds of an object's shape at t = 0 (conservative for meshes)."""
    R = rotation_matrix(obj.orientation)
    p = np.asarray(obj.position, dtype=float)
    shape = obj.shape
    if isinstance(shape, SH.MeshShape):
        v = shape.mesh.vertices @ R.T + p
        return v.min(axis=0), v.max(axis=0)
    if isinstance(shape, SH.SplatShape):
        v = shape.points @ R.T + p
        return v.min(axis=0), v.max(axis=0)
    if isinstance(shape, SH.Sphere):
        return p - shape.radius, p + shape.radius
    if isinstance(shape, SH.Cylinder | SH.Capsule):
        a = R[:, 1]  # the axis in world
        half = 0.5 * shape.height
        radial = shape.radius * (
            1.0 if isinstance(shape, SH.Capsule) else np.sqrt(np.clip(1 - a * a, 0, 1))
        )
        e = np.abs(a) * half + radial
        return p - e, p + e
    e = np.abs(R) @ shape.half_extents()
    return p - e, p + e


def local_samples(shape, n: int = 14) -> np.ndarray:
    """Points strictly inside a shape on a regular grid of n per axis of its bounds."""
    h = shape.half_extents()
    axes = [(np.arange(n) + 0.5) / n * 2 * hi - hi for hi in h]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return g[shape.inside(g)]


def _to_local(obj, pw: np.ndarray) -> np.ndarray:
    R = rotation_matrix(obj.orientation)
    return (pw - np.asarray(obj.position)) @ R


def _to_world(obj, pl: np.ndarray) -> np.ndarray:
    R = rotation_matrix(obj.orientation)
    return pl @ R.T + np.asarray(obj.position)


def check_initial_overlaps(objects: Sequence, ground_height: float | None) -> list[tuple[int, str]]:
    """(object index, message) for every object that starts below the ground or inside another.

    Static colliders may overlap one another and the ground (a ramp sunk into the floor);
    everything that moves must start free.  Detection samples a 14^3 grid inside each
    shape, so interpenetrations shallower than ~1/14 of the smaller object can pass.
    """
    out: list[tuple[int, str]] = []
    live = [(i, o) for i, o in enumerate(objects) if o.shape is not None]
    boxes = {i: world_aabb(o) for i, o in live}
    tol = 1e-6
    if ground_height is not None:
        for i, o in live:
            if o.material.kind == "static":
                continue
            low = boxes[i][0][1]
            if isinstance(o.shape, SH.MeshShape | SH.SplatShape):
                pts = o.shape.mesh.vertices if isinstance(o.shape, SH.MeshShape) else o.shape.points
                low = _to_world(o, pts)[:, 1].min()
            if low < ground_height - tol:
                out.append(
                    (i, f"object {o.name!r} starts {ground_height - low:.4g} m below the ground "
                        f"(lowest point y={low:.4g}, ground height {ground_height:g}); raise its position"),
                )  # fmt: skip
    samples = {i: local_samples(o.shape) for i, o in live}
    for a in range(len(live)):
        for b in range(a + 1, len(live)):
            (i, oi), (j, oj) = live[a], live[b]
            if oi.material.kind == "static" and oj.material.kind == "static":
                continue
            (lo1, hi1), (lo2, hi2) = boxes[i], boxes[j]
            if np.any(hi1 <= lo2 + tol) or np.any(hi2 <= lo1 + tol):
                continue
            hit = False
            for (x, ox), (_, oy) in (((i, oi), (j, oj)), ((j, oj), (i, oi))):
                pw = _to_world(ox, samples[x])
                if pw.size and np.any(oy.shape.inside(_to_local(oy, pw))):
                    hit = True
                    break
            if hit:
                out.append(
                    (j, f"objects {oi.name!r} and {oj.name!r} overlap at t = 0; "
                        "move one of them apart (solvers would start with interpenetration)"),
                )  # fmt: skip
    return out
