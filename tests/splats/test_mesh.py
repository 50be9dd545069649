"""Meshes -> Gaussians: area weighting, colours, interior sampling, primitives, bad meshes."""

import numpy as np
import pytest
import trimesh
from scipy import stats

from cp4d_graph.splats import (
    load_mesh,
    primitive_mesh,
    primitive_splats,
    sample_surface,
    sample_volume,
    splats_from_mesh,
)
from solvers.errors import ConfigError
from solvers.splats.sampling import winding_numbers


def two_unequal_triangles():
    # areas 0.5 and 0.005: 100 to 1
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [5.1, 0, 0], [5, 0.1, 0]], float)
    return trimesh.Trimesh(v, [[0, 1, 2], [3, 4, 5]], process=False)


def test_surface_sampling_is_area_weighted():
    mesh = two_unequal_triangles()
    n = 20_000
    pts, normals, _, area = sample_surface(mesh, n, seed=1)
    on_small = int((pts[:, 0] >= 4.99).sum())
    p_small = 0.005 / 0.505
    # two-sided binomial test: the count on the small face matches its area fraction
    assert stats.binomtest(on_small, n, p_small).pvalue > 1e-3
    assert area == pytest.approx(0.505)
    # uniform within a face: x+y of samples on the big face is distributed with density 2t on [0,1]
    big = pts[pts[:, 0] < 4.99]
    assert stats.kstest(big[:, 0] + big[:, 1], lambda t: np.clip(t, 0, 1) ** 2).pvalue > 1e-3
    np.testing.assert_allclose(np.abs(normals[:, 2]), 1.0)


def test_volume_samples_of_a_sphere_are_inside_and_scale_with_volume():
    counts = {}
    for r in (0.3, 0.6):
        mesh = primitive_mesh("sphere", r)
        for method in ("grid", "random"):
            pts = sample_volume(mesh, spacing=0.05, method=method, seed=2)
            assert np.all(np.linalg.norm(pts, axis=1) <= r + 1e-9)
            counts[r, method] = len(pts)
    vol = lambda r: primitive_mesh("sphere", r).volume  # noqa: E731  (the polyhedron's volume)
    for method in ("grid", "random"):
        assert counts[0.6, method] / counts[0.3, method] == pytest.approx(
            vol(0.6) / vol(0.3), rel=0.05
        )
        assert counts[0.6, method] == pytest.approx(vol(0.6) / 0.05**3, rel=0.05)


def test_winding_number_inside_test():
    mesh = primitive_mesh("box", (1.0, 2.0, 0.5))
    pts = np.array([[0, 0, 0], [0.49, 0.99, 0.24], [0.51, 0, 0], [0, 0, 0.3], [3, 3, 3]], float)
    w = winding_numbers(pts, np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64))
    np.testing.assert_allclose(w, [1, 1, 0, 0, 0], atol=1e-9)


def test_non_watertight_mesh_falls_back_to_voxels_with_a_warning():
    mesh = primitive_mesh("box", 1.0).subdivide().subdivide().subdivide()  # faces 1/8 m wide
    open_box = trimesh.Trimesh(mesh.vertices, mesh.faces[:-1], process=False)  # one small hole
    assert not open_box.is_watertight
    with pytest.warns(UserWarning, match="not watertight"):
        pts = sample_volume(open_box, spacing=0.1)
    assert len(pts) == pytest.approx(1000, rel=0.15)
    assert np.all(np.abs(pts) <= 0.5 + 0.1)  # within one voxel of the surface


def test_colours_from_vertex_colours_and_texture(tmp_path):
    mesh = two_unequal_triangles()
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.array(
        [[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 255, 255]] * 2, np.uint8))  # fmt: skip
    ds = splats_from_mesh(mesh, 3000, seed=0)
    pts, col = ds.position.values, ds.color.values
    big = pts[:, 0] < 4.99
    # barycentric interpolation: red weight = 1 - x - y on the big face
    np.testing.assert_allclose(col[big, 0], 1 - pts[big, 0] - pts[big, 1], atol=1e-6)
    # a texture: left half of the image black, right half white, uv = (x, y)
    from PIL import Image

    img = np.zeros((8, 8, 3), np.uint8)
    img[:, 4:] = 255
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    quad = trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)
    quad.visual = trimesh.visual.TextureVisuals(uv=v[:, :2], image=Image.fromarray(img))
    path = tmp_path / "quad.glb"
    quad.export(path)
    loaded = load_mesh(path)
    ds = splats_from_mesh(loaded, 2000, seed=1)
    x, c = ds.position.values[:, 0], ds.color.values[:, 0]
    assert np.all(c[x < 0.45] < 0.01) and np.all(c[x > 0.55] > 0.99)


def test_primitives_and_gaussian_orientation():
    for kind, size, area in [("sphere", 0.5, 4 * np.pi * 0.25), ("box", (1, 2, 3), 22.0),
                             ("cylinder", (0.2, 1.0), 2 * np.pi * 0.2 * 1.2),
                             ("capsule", (0.2, 1.0), 2 * np.pi * 0.2 * 1.0 + 4 * np.pi * 0.04)]:  # fmt: skip
        mesh = primitive_mesh(kind, size)
        assert mesh.area == pytest.approx(area, rel=0.02)
        assert mesh.is_watertight
        ds = primitive_splats(kind, size, n=500, color=(0.2, 0.4, 0.6))
        assert ds.sizes["gaussian"] == 500
        np.testing.assert_allclose(ds.color.values, np.tile([0.2, 0.4, 0.6], (500, 1)))
    # cylinder and capsule axes along y (world up)
    ext = primitive_mesh("cylinder", (0.2, 1.0)).extents
    np.testing.assert_allclose(ext, [0.4, 1.0, 0.4], atol=1e-3)
    # discs: local z axis is the surface normal (radial for a sphere)
    from cp4d_graph.splats.model import quat_to_rotmat

    ds = primitive_splats("sphere", 1.0, n=200)
    nz = quat_to_rotmat(ds.rotation.values)[:, :, 2]
    radial = ds.position.values / np.linalg.norm(ds.position.values, axis=1, keepdims=True)
    assert np.all(np.abs(np.sum(nz * radial, axis=1)) > 0.99)
    assert np.all(ds.scale.values[:, 2] < ds.scale.values[:, 0])


def test_bad_meshes(tmp_path):
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(ConfigError, match="zero surface area"):
        splats_from_mesh(flat, 10)
    p = tmp_path / "flat.stl"
    flat.export(p)
    with pytest.raises(ConfigError, match="flat.stl"):
        load_mesh(p)
    with pytest.raises(ConfigError, match="does not exist"):
        load_mesh(tmp_path / "nope.obj")
    with pytest.raises(ConfigError, match="unknown primitive"):
        primitive_mesh("torus", 1.0)
