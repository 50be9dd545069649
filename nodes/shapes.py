"""Rebuild scene shapes from the parameter mapping (nodes read params, not Scene objects)."""

from __future__ import annotations

from typing import Any

from cp4d_graph.scene import shapes as SH


def shape_from_params(p: dict[str, Any]) -> SH.Shape:
    """The shape object of ``geometry.<obj>.shape`` (paths there are already absolute)."""
    kind = p["kind"]
    if kind == "sphere":
        return SH.Sphere(p["radius"])
    if kind == "box":
        return SH.Box(tuple(p["extents"]))
    if kind == "cylinder":
        return SH.Cylinder(p["radius"], p["height"])
    if kind == "capsule":
        return SH.Capsule(p["radius"], p["height"])
    if kind == "mesh":
        s = p["scale"]
        return SH.MeshShape(p["path"], tuple(s) if isinstance(s, list) else s)
    if kind == "splats":
        return SH.SplatShape(p["path"], p["scale"])
    raise ValueError(f"unknown shape kind {kind!r}")


def primitive_size(shape: SH.Shape):
    """``size`` argument of ``cp4d_graph.splats.primitive_mesh`` for an analytic shape."""
    if isinstance(shape, SH.Sphere):
        return shape.radius
    if isinstance(shape, SH.Box):
        return tuple(shape.extents)
    return (shape.radius, shape.height)
