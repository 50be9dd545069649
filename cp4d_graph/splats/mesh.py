"""Meshes (through trimesh) and primitive shapes -> Gaussians; interior samples for simulation."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import xarray as xr

from cp4d_graph.splats.model import make_splats, rotmat_to_quat
from solvers.errors import ConfigError
from solvers.splats.sampling import sample_triangles, triangle_areas, winding_numbers

MESH_SUFFIXES = (".obj", ".glb", ".gltf", ".ply", ".stl", ".off")


def load_mesh(path):
    """Load OBJ, GLB/GLTF, PLY or STL as one trimesh.Trimesh (scenes are merged, textures kept)."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"load_mesh: {path} does not exist")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ConfigError(f"load_mesh: {path.name}: unsupported suffix; use one of {MESH_SUFFIXES}")
    try:
        loaded = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many types on corrupt files
        raise ConfigError(f"load_mesh: cannot read {path}: {exc}") from exc
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            raise ConfigError(f"load_mesh: {path} contains no triangle mesh")
        loaded = geoms[0] if len(geoms) == 1 else trimesh.util.concatenate(geoms)
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ConfigError(f"load_mesh: {path} has no faces (a point cloud? use read_point_cloud)")
    _check_area(loaded, str(path))
    return loaded


def _check_area(mesh, label: str) -> np.ndarray:
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if not np.isfinite(v).all():
        i = int(np.flatnonzero(~np.isfinite(v).all(axis=1))[0])
        raise ConfigError(f"{label}: vertex {i} has NaN or inf coordinates {v[i]}")
    areas = triangle_areas(v, np.asarray(mesh.faces))
    if not areas.sum() > 0:
        raise ConfigError(
            f"{label}: the mesh has zero surface area ({len(areas)} degenerate faces)"
        )
    return areas


def _surface_colors(mesh, face: np.ndarray, bary: np.ndarray) -> np.ndarray | None:
    """Colour at each sample from the texture or the vertex/face colours; None if the mesh has none."""
    vis = mesh.visual
    kind = getattr(vis, "kind", None)
    if kind == "texture" and getattr(vis, "uv", None) is not None:
        image = getattr(getattr(vis, "material", None), "baseColorTexture", None)
        image = (
            image if image is not None else getattr(getattr(vis, "material", None), "image", None)
        )
        if image is not None:
            tex = np.asarray(image.convert("RGB"), dtype=np.float64) / 255.0
            uv = np.einsum("nk,nkd->nd", bary, np.asarray(vis.uv)[mesh.faces[face]])
            h, w = tex.shape[:2]
            # OBJ/GLTF uv: v = 0 at the bottom of the image; wrap (repeat) outside [0, 1]
            col = np.clip(((uv[:, 0] % 1.0) * w).astype(int), 0, w - 1)
            row = np.clip(((1.0 - uv[:, 1] % 1.0) * h).astype(int), 0, h - 1)
            return tex[row, col]
        vis = vis.to_color()
        kind = vis.kind
    if kind == "vertex":
        vc = np.asarray(vis.vertex_colors, dtype=np.float64)[:, :3] / 255.0
        return np.einsum("nk,nkd->nd", bary, vc[mesh.faces[face]])
    if kind == "face":
        return np.asarray(vis.face_colors, dtype=np.float64)[face, :3] / 255.0
    return None


def _frames_from_normals(normals: np.ndarray) -> np.ndarray:
    """Rotations whose local z axis is the normal: columns (t1, t2, n)."""
    n = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    t1 = np.cross(helper, n)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2, n], axis=2)


def sample_surface(mesh, n: int, seed: int = 0):
    """Area-weighted surface samples: (points (n,3), normals (n,3), colors (n,3) or None, area)."""
    if int(n) != n or n < 1:
        raise ConfigError(f"sample_surface: n must be a positive integer, got {n}")
    areas = _check_area(mesh, "sample_surface")
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces)
    pts, face, bary = sample_triangles(v, f, int(n), np.random.default_rng(seed))
    fn = np.cross(v[f[face, 1]] - v[f[face, 0]], v[f[face, 2]] - v[f[face, 0]])
    normals = fn / np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    return pts, normals, _surface_colors(mesh, face, bary), float(areas.sum())


def splats_from_mesh(
    mesh,
    n: int = 20_000,
    *,
    color=None,
    opacity: float = 0.95,
    thickness: float = 0.1,
    seed: int = 0,
    name: str = "mesh",
) -> xr.Dataset:
    """Surface Gaussians: flat discs tangent to the surface, sized so that n of them cover it.

    Colour: ``color`` (RGB triple, or "random" for a per-Gaussian random colour) overrides; else the
    texture or vertex colours; else grey. Each disc has standard deviation 0.6 sqrt(A/n) in the
    tangent plane and ``thickness`` times that along the normal.
    """
    pts, normals, cols, area = sample_surface(mesh, n, seed)
    rng = np.random.default_rng(seed + 1)
    if isinstance(color, str):
        if color != "random":
            raise ConfigError(f"{name}: color must be an RGB triple or 'random', got {color!r}")
        cols = rng.uniform(0.05, 0.95, (len(pts), 3))
    elif color is not None:
        cols = np.broadcast_to(np.asarray(color, dtype=np.float64), (len(pts), 3))
    elif cols is None:
        cols = np.full((len(pts), 3), 0.7)
    s = 0.6 * np.sqrt(area / len(pts))
    scale = np.tile([s, s, max(thickness, 1e-3) * s], (len(pts), 1))
    q = rotmat_to_quat(_frames_from_normals(normals))
    return make_splats(pts, scale, q, np.full(len(pts), opacity), np.clip(cols, 0, 1), name=name)


def sample_volume(
    mesh,
    spacing: float,
    *,
    method: str = "grid",
    seed: int = 0,
    label: str = "mesh",
) -> np.ndarray:
    """Interior points for simulation, one per spacing^3 of volume on average.

    ``method="grid"``: the centres of a regular lattice with that spacing (what MPM wants);
    ``"random"``: uniform random points at the same density. Watertight meshes use the
    winding-number inside test; other meshes fall back to trimesh voxel filling (with a warning),
    which is only as accurate as the voxel size.
    """
    if not spacing > 0:
        raise ConfigError(f"sample_volume: spacing must be > 0 metres, got {spacing}")
    if method not in ("grid", "random"):
        raise ConfigError(f"sample_volume: method must be 'grid' or 'random', got {method!r}")
    _check_area(mesh, label)
    lo, hi = np.asarray(mesh.bounds, dtype=np.float64)
    n_cells = np.ceil((hi - lo) / spacing).astype(int)
    if np.prod(n_cells.astype(float)) > 5e7:
        raise ConfigError(
            f"sample_volume: {label}: spacing {spacing} gives {np.prod(n_cells.astype(float)):.3g} "
            "candidate points; increase spacing"
        )
    if method == "grid":
        axes = [lo[k] + spacing * (np.arange(n_cells[k]) + 0.5) + 0.5 * ((hi - lo)[k] - spacing * n_cells[k])
                for k in range(3)]  # fmt: skip
        cand = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    else:
        n = int(np.random.default_rng(seed).poisson(np.prod(hi - lo) / spacing**3))
        cand = np.random.default_rng(seed + 1).uniform(lo, hi, (n, 3))
    if mesh.is_watertight:
        w = winding_numbers(
            cand, np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
        )
        return cand[np.abs(w) > 0.5]
    warnings.warn(
        f"sample_volume: {label} is not watertight; using voxel filling at pitch {spacing} "
        "(interior accuracy is one voxel)",
        stacklevel=2,
    )
    return cand[_voxel_inside(mesh, spacing, cand)]


def _voxel_inside(mesh, pitch: float, points: np.ndarray) -> np.ndarray:
    """Inside test by voxel filling: the surface voxels are closed by one voxel of dilation (so
    holes up to about two voxels wide are sealed), filled, and eroded back."""
    import trimesh
    from scipy import ndimage

    surf = mesh.voxelized(pitch=pitch)
    shell = np.pad(surf.matrix, 2)
    closed = ndimage.binary_dilation(shell, iterations=1)
    filled = ndimage.binary_erosion(ndimage.binary_fill_holes(closed), iterations=1) | shell
    T = surf.transform.copy()
    T[:3, 3] -= 2 * pitch * np.diag(T)[:3] / np.abs(np.diag(T)[:3])
    grid = trimesh.voxel.VoxelGrid(filled, transform=T)
    return grid.is_filled(points)


def primitive_mesh(kind: str, size, *, sections: int = 48):
    """A y-up primitive centred at the origin.

    sphere: size = radius; box: size = (x, y, z) extents; cylinder and capsule: size = (radius,
    height) along y (for the capsule, the height of the cylindrical part).
    """
    import trimesh

    size = np.atleast_1d(np.asarray(size, dtype=np.float64))
    if not (np.isfinite(size).all() and (size > 0).all()):
        raise ConfigError(f"primitive {kind!r}: size must be positive, got {size}")
    z_to_y = trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=3, radius=float(size[0]))
    if kind == "box":
        ext = np.broadcast_to(size, (3,))
        return trimesh.creation.box(extents=ext)
    if kind in ("cylinder", "capsule"):
        if size.shape != (2,):
            raise ConfigError(f"primitive {kind!r}: size must be (radius, height), got {size}")
        r, h = size
        make = trimesh.creation.cylinder if kind == "cylinder" else trimesh.creation.capsule
        m = (
            make(radius=r, height=h, sections=sections)
            if kind == "cylinder"
            else make(height=h, radius=r, count=[sections, sections])
        )
        m.apply_transform(z_to_y)
        return m
    raise ConfigError(f"unknown primitive {kind!r}; choose sphere, box, cylinder or capsule")


def primitive_splats(
    kind: str, size, n: int = 5_000, *, color=(0.7, 0.7, 0.7), seed: int = 0, **kw
):
    """Surface Gaussians of a primitive (see ``primitive_mesh`` for ``size``)."""
    return splats_from_mesh(primitive_mesh(kind, size), n, color=color, seed=seed, name=kind, **kw)
