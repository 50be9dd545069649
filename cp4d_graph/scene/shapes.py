"""Object shapes of a scene file, each a small class with the same few methods.

Every shape lives in its own local frame (centred on its centroid, y up for the axial
shapes) and answers: its local half-extents, its volume, and which local points lie
inside it.  Those are all the spine needs before the solvers run (overlap checks,
domain sizing, particle counts); the solvers get their own SDFs from
``solvers.colliders``.  Conventions (documented in docs/spine.md):

- ``box.extents`` are full edge lengths (x, y, z);
- ``cylinder`` and ``capsule`` have their axis along local y; ``cylinder.height`` is its
  full height, ``capsule.height`` the length of the cylindrical part between the centres
  of its two hemispherical caps (trimesh's convention), so its total height is
  ``height + 2 radius``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, ClassVar

import numpy as np


@dataclass(frozen=True)
class Sphere:
    radius: float
    kind: ClassVar[str] = "sphere"

    def half_extents(self) -> np.ndarray:
        return np.full(3, self.radius)

    def volume(self) -> float:
        return 4.0 / 3.0 * np.pi * self.radius**3

    def inside(self, p: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij->i", p, p) < self.radius**2

    def params(self) -> dict[str, Any]:
        return {"radius": self.radius}


@dataclass(frozen=True)
class Box:
    extents: tuple[float, float, float]
    kind: ClassVar[str] = "box"

    def half_extents(self) -> np.ndarray:
        return 0.5 * np.asarray(self.extents, dtype=float)

    def volume(self) -> float:
        return float(np.prod(self.extents))

    def inside(self, p: np.ndarray) -> np.ndarray:
        return np.all(np.abs(p) < self.half_extents(), axis=1)

    def params(self) -> dict[str, Any]:
        return {"extents": list(self.extents)}


@dataclass(frozen=True)
class Cylinder:
    radius: float
    height: float
    kind: ClassVar[str] = "cylinder"

    def half_extents(self) -> np.ndarray:
        return np.array([self.radius, 0.5 * self.height, self.radius])

    def volume(self) -> float:
        return np.pi * self.radius**2 * self.height

    def inside(self, p: np.ndarray) -> np.ndarray:
        return (p[:, 0] ** 2 + p[:, 2] ** 2 < self.radius**2) & (
            np.abs(p[:, 1]) < 0.5 * self.height
        )

    def params(self) -> dict[str, Any]:
        return {"radius": self.radius, "height": self.height}


@dataclass(frozen=True)
class Capsule:
    radius: float
    height: float
    kind: ClassVar[str] = "capsule"

    def half_extents(self) -> np.ndarray:
        return np.array([self.radius, 0.5 * self.height + self.radius, self.radius])

    def volume(self) -> float:
        return np.pi * self.radius**2 * self.height + 4.0 / 3.0 * np.pi * self.radius**3

    def inside(self, p: np.ndarray) -> np.ndarray:
        y = np.clip(p[:, 1], -0.5 * self.height, 0.5 * self.height)
        d2 = p[:, 0] ** 2 + (p[:, 1] - y) ** 2 + p[:, 2] ** 2
        return d2 < self.radius**2

    def params(self) -> dict[str, Any]:
        return {"radius": self.radius, "height": self.height}


def _scale3(scale: float | tuple[float, float, float]) -> np.ndarray:
    return np.broadcast_to(np.asarray(scale, dtype=float), (3,)).copy()


@dataclass(frozen=True)
class MeshShape:
    """A mesh file (OBJ, GLB/GLTF, PLY, STL through trimesh), scaled, centred on its centroid."""

    path: str
    scale: float | tuple[float, float, float] = 1.0
    kind: ClassVar[str] = "mesh"

    @cached_property
    def mesh(self) -> Any:
        import trimesh

        m = trimesh.load(self.path, force="mesh")
        m.apply_scale(_scale3(self.scale))
        # Centre on the volume centroid when the mesh is closed, else on the bounds' centre.
        c = m.center_mass if m.is_watertight and m.volume > 0 else m.bounds.mean(axis=0)
        m.apply_translation(-np.asarray(c))
        return m

    def half_extents(self) -> np.ndarray:
        return np.max(np.abs(self.mesh.bounds), axis=0)

    def volume(self) -> float:
        m = self.mesh
        if m.is_watertight and m.volume > 0:
            return float(m.volume)
        return float(np.prod(m.bounds[1] - m.bounds[0]))

    def inside(self, p: np.ndarray) -> np.ndarray:
        m = self.mesh
        if m.is_watertight:
            return np.asarray(m.contains(p), dtype=bool)
        lo, hi = m.bounds
        return np.all((p > lo) & (p < hi), axis=1)

    def params(self) -> dict[str, Any]:
        s = self.scale if isinstance(self.scale, float) else list(self.scale)
        return {"path": self.path, "scale": s, "sha256": file_sha256(self.path)}


@dataclass(frozen=True)
class SplatShape:
    """A 3DGS PLY file of the object's Gaussians (centred on their mean)."""

    path: str
    scale: float = 1.0
    kind: ClassVar[str] = "splats"

    @cached_property
    def points(self) -> np.ndarray:
        p = read_ply_xyz(self.path) * self.scale
        return p - p.mean(axis=0)

    @cached_property
    def hull(self) -> Any:
        """The convex hull of the Gaussian centres (trimesh), the solid the Gaussians bound:
        a capture's Gaussians often cover only the surface, so the solid's mass and inertia
        come from this hull, not from sums over the Gaussians."""
        import trimesh

        return trimesh.convex.convex_hull(self.points)

    def half_extents(self) -> np.ndarray:
        return np.max(np.abs(self.points), axis=0)

    def volume(self) -> float:
        try:
            h = self.hull
        except Exception:  # qhull refuses coplanar or too few points
            h = None
        if h is not None and h.is_watertight and h.volume > 0:
            return float(h.volume)
        return float(np.prod(2.0 * self.half_extents()))  # flat or degenerate point set

    def inside(self, p: np.ndarray) -> np.ndarray:
        h = self.half_extents()
        return np.all(np.abs(p) < h, axis=1)

    def params(self) -> dict[str, Any]:
        return {"path": self.path, "scale": self.scale, "sha256": file_sha256(self.path)}


Shape = Sphere | Box | Cylinder | Capsule | MeshShape | SplatShape
SHAPE_KINDS = ("sphere", "box", "cylinder", "capsule", "mesh", "splats")


def scaled(shape: Shape, s: float) -> Shape:
    """The shape scaled by ``s`` about its model origin (a placement's S applied to the
    geometry, so the physics sees the object at its placed size).  Every shape is centred
    on its centroid, which scales with it, so the origin stays the centroid."""
    s = float(s)
    if s == 1.0:
        return shape
    if isinstance(shape, Sphere):
        return Sphere(shape.radius * s)
    if isinstance(shape, Box):
        return Box(tuple(e * s for e in shape.extents))
    if isinstance(shape, (Cylinder, Capsule)):
        return type(shape)(shape.radius * s, shape.height * s)
    if isinstance(shape, MeshShape):
        sc = shape.scale
        return MeshShape(shape.path, sc * s if isinstance(sc, float) else tuple(x * s for x in sc))
    if isinstance(shape, SplatShape):
        return SplatShape(shape.path, shape.scale * s)
    raise TypeError(f"scaled: unknown shape {shape!r}")


def read_ply_xyz(path: str | Path) -> np.ndarray:
    """The vertex positions of a PLY file (point cloud or 3DGS layout), via trimesh."""
    import trimesh

    obj = trimesh.load(str(path))
    v = np.asarray(getattr(obj, "vertices", np.zeros((0, 3))), dtype=float)
    if v.ndim != 2 or v.shape[0] == 0:
        raise ValueError(f"{path}: PLY file has no vertices")
    return v


_SHA_CACHE: dict[tuple[str, float, int], str] = {}


def file_sha256(path: str | Path) -> str:
    """Content hash of an asset, so a changed file changes the keys of the nodes that read it."""
    import hashlib

    p = Path(path)
    st = p.stat()
    k = (str(p.resolve()), st.st_mtime, st.st_size)
    if k not in _SHA_CACHE:
        _SHA_CACHE[k] = hashlib.sha256(p.read_bytes()).hexdigest()
    return _SHA_CACHE[k]
