"""Colliders and placements shared by the solver runners of ``simulate``."""

from __future__ import annotations

from typing import Any

import numpy as np

from cp4d_graph.scene import shapes as SH
from cp4d_graph.scene.geometry import rotation_matrix
from nodes.shapes import shape_from_params


def place(points: np.ndarray, initial: dict[str, Any]) -> np.ndarray:
    """Local-frame points -> world at t = 0 (orientation, then position)."""
    R = rotation_matrix(initial["orientation"])
    return points @ R.T + np.asarray(initial["position"], dtype=float)


def shape_sdf(shape: SH.Shape, spacing: float):
    """(phi, origin, spacing) of a shape in its local frame, from solvers.colliders."""
    from solvers import colliders as C

    if isinstance(shape, SH.Sphere):
        return C.sdf_sphere(shape.radius, spacing)
    if isinstance(shape, SH.Box):
        return C.sdf_box(shape.half_extents(), spacing)
    if isinstance(shape, SH.Cylinder):
        return C.sdf_cylinder(shape.radius, shape.height, spacing)
    if isinstance(shape, SH.Capsule):
        return C.sdf_capsule(shape.radius, shape.height, spacing)
    if isinstance(shape, SH.MeshShape):
        return C.sdf_mesh(shape.mesh, spacing)
    return C.sdf_box(shape.half_extents(), spacing)  # splats: their bounding box


def sdf_spacing(shape: SH.Shape, fine: float | None = None) -> float:
    """Sample spacing of a collider SDF: 1/40 of the shape's largest extent (or ``fine``).

    Not the smallest extent: a thin wall would then need millions of samples, and
    trilinear interpolation of a box's distance is exact along a face normal anyway."""
    s = 2.0 * float(np.max(shape.half_extents())) / 40.0
    return min(s, fine) if fine else s


def static_colliders(objects, geometry, initial, materials, ground, fine: float | None = None):
    """The ground plane and every static object as a posed SDF (a ``Colliders``)."""
    from solvers.colliders import BoundaryCondition, Colliders

    c = Colliders()
    if ground is not None:
        c.add_plane(
            (0.0, ground["height"], 0.0),
            (0.0, 1.0, 0.0),
            friction=ground["friction"],
            restitution=ground["restitution"],
            condition=BoundaryCondition.SEPARATE,
            name="ground",
        )
    for name in objects:
        if geometry[name]["solver"] != "static":
            continue
        shape = shape_from_params(geometry[name]["shape"])
        phi, origin, h = shape_sdf(shape, sdf_spacing(shape, fine))
        m = materials[name]
        c.add_sdf(
            phi,
            origin,
            h,
            friction=m["friction"],
            restitution=m["restitution"],
            condition=BoundaryCondition.SEPARATE,
            position=tuple(initial[name]["position"]),
            orientation=tuple(initial[name]["orientation"]),
            name=name,
        )
    return c


def world_bounds(objects, geometry, initial) -> tuple[np.ndarray, np.ndarray]:
    """Union of the objects' world AABBs at t = 0."""
    from cp4d_graph.scene.geometry import world_aabb
    from cp4d_graph.scene.schema import SceneObject, StaticMaterial

    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for n in objects:
        g = geometry[n]
        if g["shape"] is None:
            p = np.asarray(initial[n]["position"])
            lo, hi = np.minimum(lo, p), np.maximum(hi, p)
            continue
        o = SceneObject(
            name=n,
            shape=shape_from_params(g["shape"]),
            material=StaticMaterial(),
            position=tuple(initial[n]["position"]),
            orientation=tuple(initial[n]["orientation"]),
        )
        a, b = world_aabb(o)
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    return lo, hi
