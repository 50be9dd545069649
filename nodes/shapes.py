"""Rebuild scene shapes from the parameter mapping (nodes read params, not Scene objects)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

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


def surface_normals(shape: SH.Shape, p: np.ndarray) -> np.ndarray:
    """Outward unit normals (N, 3) of a local-frame shape at points on or inside it: the
    analytic normal of the nearest surface of a primitive, the nearest face's normal of a
    mesh, the nearest facet's of a splat set's convex hull.  Particles inside an MPM object
    get the normal of the surface nearest them (what their Gaussian shows if it surfaces)."""
    p = np.asarray(p, dtype=np.float64)
    if isinstance(p, np.ndarray) and len(p) == 0:
        return np.zeros((0, 3))
    if isinstance(shape, SH.Sphere):
        n = p.copy()
    elif isinstance(shape, SH.Box):
        h = shape.half_extents()
        k = np.argmax(np.abs(p) - h[None, :], axis=1)
        n = np.zeros_like(p)
        n[np.arange(len(p)), k] = np.where(p[np.arange(len(p)), k] < 0, -1.0, 1.0)
    elif isinstance(shape, SH.Cylinder):
        radial = np.linalg.norm(p[:, [0, 2]], axis=1)
        cap = np.abs(p[:, 1]) - 0.5 * shape.height > radial - shape.radius
        n = np.where(cap[:, None], np.stack([0 * radial, np.sign(p[:, 1]), 0 * radial], 1),
                     np.stack([p[:, 0], 0 * radial, p[:, 2]], 1))  # fmt: skip
    elif isinstance(shape, SH.Capsule):
        q = np.zeros_like(p)
        q[:, 1] = np.clip(p[:, 1], -0.5 * shape.height, 0.5 * shape.height)
        n = p - q
    elif isinstance(shape, SH.MeshShape):
        import trimesh

        _, _, tri = trimesh.proximity.closest_point(shape.mesh, p)
        n = np.asarray(shape.mesh.face_normals)[tri]
    else:  # splats: the convex hull's facet of largest signed distance (the nearest, inside)
        hull = shape.hull
        fn = np.asarray(hull.face_normals)
        off = np.einsum("ij,ij->i", fn, np.asarray(hull.triangles_center))
        n = fn[np.argmax(p @ fn.T - off[None, :], axis=1)]
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(length > 1e-12, n / np.maximum(length, 1e-300), [0.0, 1.0, 0.0])
    return n


def mesh_occlusion(mesh, p: np.ndarray, normal: np.ndarray, n_dirs: int = 12) -> np.ndarray:
    """Ambient occlusion (N,) in [0, 1] (1 = open sky) of surface points of a mesh, by ray
    casts (trimesh) in ``n_dirs`` cosine-distributed directions about each normal: the
    inside of a bowl sees its own walls, a convex shape sees nothing of itself."""
    if len(p) == 0 or getattr(mesh, "is_convex", False):
        return np.ones(len(p))
    from cp4d_graph.splats.mesh import _frames_from_normals

    k = np.arange(n_dirs) + 0.5
    r = np.sqrt(k / n_dirs)  # cosine-weighted: uniform on the disc, lifted to the hemisphere
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1.0 - r * r)], axis=1)
    frames = _frames_from_normals(normal)  # columns t1, t2, n
    dirs = np.einsum("nij,kj->nki", frames, local).reshape(-1, 3)
    eps = 1e-4 * float(np.linalg.norm(mesh.extents))
    origins = np.repeat(p + eps * normal, n_dirs, axis=0)
    hit = mesh.ray.intersects_any(origins, dirs)
    return 1.0 - hit.reshape(len(p), n_dirs).mean(axis=1)
