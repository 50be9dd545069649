"""The object template library of Stage I: y-up shapes that the procedural generator
inserts into images and that ``lift_foreground`` fits to a silhouette.

Every template is a list of closed parts (trimesh meshes) in a canonical frame: y up,
the bounding box centred at the origin, scaled to the requested extents ``dims`` (x, y, z).
Composite templates (the duck) are unions of overlapping parts; surface samples that fall
inside another part are dropped, so the samples lie on the union's outer surface only.
Arrays in, arrays out; no graph imports.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from solvers.errors import ConfigError

TEMPLATES = (
    "sphere",
    "box",
    "cube",
    "cylinder",
    "capsule",
    "cone",
    "torus",
    "duck",
    "bottle",
    "bowl",
    "mug",
)

# Natural proportions (x, y, z extents relative to the largest) used when a plan gives only
# a size: a bottle is tall, a bowl is wide, a torus flat.
PROPORTIONS = {
    "sphere": (1.0, 1.0, 1.0),
    "box": (1.0, 0.8, 0.9),
    "cube": (1.0, 1.0, 1.0),
    "cylinder": (0.7, 1.0, 0.7),
    "capsule": (0.5, 1.0, 0.5),
    "cone": (0.8, 1.0, 0.8),
    "torus": (1.0, 0.35, 1.0),
    "duck": (0.75, 0.85, 1.0),
    "bottle": (0.38, 1.0, 0.38),
    "bowl": (1.0, 0.45, 1.0),
    "mug": (1.0, 0.9, 0.75),
}


def _ellipsoid(center, radii):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    m.apply_scale(radii)
    m.apply_translation(center)
    return m


def _revolve(profile: Sequence[Sequence[float]]):
    """A solid of revolution about y from a (radius, y) profile (trimesh revolves about z)."""
    import trimesh

    m = trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=48)
    m.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    return m


def template_parts(kind: str) -> list:
    """The unnormalised parts of a template (any size; ``template_mesh`` normalises them)."""
    import trimesh

    z_to_y = trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])
    if kind == "sphere":
        return [trimesh.creation.icosphere(subdivisions=3, radius=1.0)]
    if kind in ("box", "cube"):
        return [trimesh.creation.box(extents=(1.0, 1.0, 1.0))]
    if kind == "cylinder":
        m = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=48)
        m.apply_transform(z_to_y)
        return [m]
    if kind == "capsule":
        m = trimesh.creation.capsule(height=1.0, radius=0.5, count=[32, 32])
        m.apply_transform(z_to_y)
        return [m]
    if kind == "cone":
        m = trimesh.creation.cone(radius=1.0, height=1.6, sections=48)
        m.apply_transform(z_to_y)
        return [m]
    if kind == "torus":
        m = trimesh.creation.torus(major_radius=1.0, minor_radius=0.4, major_sections=48,
                                   minor_sections=24)  # fmt: skip
        m.apply_transform(z_to_y)
        return [m]
    if kind == "duck":  # body, head, beak: a rubber-duck-like blob facing +z
        return [
            _ellipsoid((0.0, 0.0, 0.0), (0.75, 0.55, 1.0)),
            _ellipsoid((0.0, 0.7, 0.45), (0.42, 0.42, 0.42)),
            _ellipsoid((0.0, 0.62, 0.95), (0.2, 0.09, 0.22)),
        ]
    if kind == "bottle":
        return [_revolve([(0, 0), (0.38, 0), (0.4, 0.05), (0.4, 0.6), (0.3, 0.72),
                          (0.13, 0.82), (0.13, 1.0), (0.0, 1.0)])]  # fmt: skip
    if kind == "bowl":  # a thick hemispherical shell, open at the top
        outer = [(np.sin(a), 1.0 - np.cos(a)) for a in np.linspace(0.0, np.pi / 2, 12)]
        inner = [(0.85 * np.sin(a), 1.0 - 0.85 * np.cos(a)) for a in np.linspace(np.pi / 2, 0, 12)]
        prof = [(0.0, 0.0)] + outer[1:] + inner + [(0.0, 0.15)]
        return [_revolve(prof)]
    if kind == "mug":
        body = trimesh.creation.cylinder(radius=0.5, height=1.0, sections=48)
        body.apply_transform(z_to_y)
        handle = trimesh.creation.torus(major_radius=0.25, minor_radius=0.07,
                                        major_sections=32, minor_sections=12)  # fmt: skip
        handle.apply_translation((0.55, 0.0, 0.0))  # torus axis z: a ring in the x-y plane
        return [body, handle]
    raise ConfigError(
        f"unknown object template {kind!r}; choose one of {', '.join(TEMPLATES)} "
        "(plan.objects.<name>.template)"
    )


def template_dims(kind: str, size_m: float | None = None, dims_m=None) -> np.ndarray:
    """Extents (x, y, z) in metres: ``dims_m`` if given, else ``size_m`` times the natural
    proportions of the template."""
    if dims_m is not None:
        d = np.asarray(dims_m, dtype=np.float64)
        if d.shape != (3,) or not (np.isfinite(d).all() and (d > 0).all()):
            raise ConfigError(f"template {kind!r}: dims_m must be 3 positive numbers, got {dims_m}")
        return d
    if size_m is None or not (np.isfinite(size_m) and size_m > 0):
        raise ConfigError(f"template {kind!r}: size_m must be a positive number, got {size_m}")
    if kind not in PROPORTIONS:
        template_parts(kind)  # raises the unknown-template error
    return float(size_m) * np.asarray(PROPORTIONS[kind])


def template_mesh(kind: str, dims) -> list:
    """The parts of template ``kind`` scaled so that their union's bounding box has extents
    ``dims`` (x, y, z) and is centred at the origin."""
    parts = template_parts(kind)
    lo = np.min([p.bounds[0] for p in parts], axis=0)
    hi = np.max([p.bounds[1] for p in parts], axis=0)
    s = np.asarray(dims, dtype=np.float64) / (hi - lo)
    c = 0.5 * (lo + hi)
    out = []
    for p in parts:
        q = p.copy()
        q.apply_translation(-c)
        q.apply_scale(1.0)  # keep trimesh caches coherent before the anisotropic scale
        T = np.diag([s[0], s[1], s[2], 1.0])
        q.apply_transform(T)
        out.append(q)
    return out


def sample_template(kind: str, dims, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, float]:
    """Area-weighted samples of the template's outer surface: (points (m, 3), smooth normals
    (m, 3), total outer area in m^2). m <= n: samples inside another part are dropped."""
    import trimesh

    parts = template_mesh(kind, dims)
    areas = np.array([p.area for p in parts])
    counts = np.maximum(np.round(n * areas / areas.sum()).astype(int), 1)
    rng = np.random.default_rng(seed)
    pts, nrm = [], []
    for i, (p, k) in enumerate(zip(parts, counts)):
        x, face = trimesh.sample.sample_surface(p, int(k), seed=int(rng.integers(2**31)))
        tri = p.triangles[face]
        bary = trimesh.triangles.points_to_barycentric(tri, x)
        vn = p.vertex_normals[p.faces[face]]
        nn = np.einsum("ij,ijk->ik", bary, vn)
        nn /= np.maximum(np.linalg.norm(nn, axis=1, keepdims=True), 1e-12)
        keep = np.ones(len(x), bool)
        for j, other in enumerate(parts):
            if j != i:
                keep &= ~other.contains(x)
        pts.append(x[keep])
        nrm.append(nn[keep])
    pts_a, nrm_a = np.concatenate(pts), np.concatenate(nrm)
    kept = len(pts_a) / max(int(counts.sum()), 1)
    return pts_a, nrm_a, float(areas.sum() * kept)
