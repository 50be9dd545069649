"""Rebuild scene shapes from the parameter mapping (nodes read params, not Scene objects)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cp4d_graph.scene import shapes as SH


def asset_path(asset: dict[str, Any], root: str | Path) -> str:
    """The absolute path of an asset mapping ``{path, sha256, ...}``: its path is keyed
    relative to the scene file (cp4d_graph/scene/params.py) and resolved under ``root``
    (``ctx.scene_dir``); the key's sha256 pins the bytes wherever the checkout lies."""
    return str(Path(root) / asset["path"])


def with_asset_paths(geometry: dict[str, Any], root: str | Path) -> dict[str, Any]:
    """A copy of ``geometry`` whose mesh and splat shapes carry absolute paths."""
    out = {}
    for name, g in geometry.items():
        shape = g.get("shape")
        if isinstance(shape, dict) and "path" in shape:
            g = {**g, "shape": {**shape, "path": asset_path(shape, root)}}
        out[name] = g
    return out


def shape_from_params(p: dict[str, Any]) -> SH.Shape:
    """The shape object of ``geometry.<obj>.shape`` (asset paths made absolute first by
    :func:`with_asset_paths`)."""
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
