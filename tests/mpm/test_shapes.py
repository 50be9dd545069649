"""Particle filling from primitives, a mesh volume and Gaussians (bounded cost)."""

import time

import numpy as np
import pytest
import trimesh

from solvers.errors import ConfigError
from solvers.mpm import Box, Cylinder, GaussianShape, MeshShape, Sphere


def test_primitive_fills_match_their_volumes():
    h = 0.01
    x, vol = Box((0, 0, 0), (0.1, 0.2, 0.3)).fill(h)
    assert len(x) == 10 * 20 * 30 and vol.sum() == pytest.approx(0.006)
    x, vol = Sphere((0, 0, 0), 0.1).fill(h)
    assert vol.sum() == pytest.approx(4 / 3 * np.pi * 0.1**3, rel=0.03)
    x, vol = Cylinder((0, 0, 0), 0.1, 0.2).fill(h)
    assert vol.sum() == pytest.approx(np.pi * 0.01 * 0.2, rel=0.03)


def test_mesh_volume_fill():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    x, vol = MeshShape(mesh).fill(0.01)
    assert vol.sum() == pytest.approx(mesh.volume, rel=0.04)
    assert np.all(np.linalg.norm(x, axis=1) <= 0.1)
    broken = trimesh.Trimesh(mesh.vertices, mesh.faces[:-10], process=False)
    with pytest.raises(ConfigError, match="not watertight"):
        MeshShape(broken).fill(0.01)


def test_gaussian_shell_is_filled_inside():
    """A splat object is a shell: density-threshold filling plus void filling gives the solid."""
    rng = np.random.default_rng(0)
    d = rng.normal(size=(3000, 3))
    means = 0.1 * d / np.linalg.norm(d, axis=1, keepdims=True)
    covs = np.broadcast_to(np.eye(3) * 0.006**2, (3000, 3, 3))
    x, vol = GaussianShape(means, covs, np.ones(3000), threshold=0.5).fill(0.005)
    r = np.linalg.norm(x, axis=1)
    assert r.min() < 0.01  # the centre is filled
    assert r.max() <= 0.1 + 3 * 0.006 + 0.005  # nothing beyond the shell's 3 sigma
    assert 4 / 3 * np.pi * 0.1**3 <= vol.sum() <= 4 / 3 * np.pi * (0.1 + 3 * 0.006) ** 3


def test_degenerate_gaussians_cannot_hang_filling():
    means = np.zeros((4, 3))
    covs = np.stack([np.zeros((3, 3)), np.eye(3) * 1e6, np.diag([1e6, 0.0, 0.0]), np.eye(3) * 1e-4])
    t0 = time.perf_counter()
    shape = GaussianShape(means, covs, np.ones(4), threshold=0.1, max_radius_cells=4)
    dens, origin = shape.density_grid(0.01)
    assert time.perf_counter() - t0 < 10.0
    # the huge Gaussians' footprints are capped at max_radius_cells around the mean
    assert dens.shape[0] <= 2 * 4 + 2 and np.all(np.isfinite(dens))
    with pytest.raises(ConfigError, match="NaN"):
        GaussianShape(np.full((1, 3), np.nan), np.eye(3)[None]).fill(0.01)
