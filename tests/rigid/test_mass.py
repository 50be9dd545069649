"""Mass properties: the paper's particle sums, Gaussians, exact mesh integrals and closed forms agree."""

import numpy as np
import pytest
import trimesh

from solvers.errors import ConfigError
from solvers.rigid import (
    Body,
    MassProperties,
    agreement,
    mass_box,
    mass_capsule,
    mass_cylinder,
    mass_from_gaussians,
    mass_from_mesh,
    mass_from_particles,
    mass_sphere,
)


def _lattice_in(mesh, spacing):
    lo, hi = mesh.bounds
    axes = [np.arange(lo[a] + spacing / 2, hi[a], spacing) for a in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return pts[mesh.contains(pts)]


def test_particles_agree_with_exact_mesh_integrals():
    # an off-centre, rotated box: the COM and the off-diagonal terms are exercised
    mesh = trimesh.creation.box((0.4, 0.2, 0.1))
    T = trimesh.transformations.rotation_matrix(0.5, (1, 2, 3))
    T[:3, 3] = (0.3, -0.1, 0.2)
    mesh.apply_transform(T)
    exact = mass_from_mesh(mesh, density=500.0)
    pts = _lattice_in(mesh, 0.01)
    part = mass_from_particles(pts, np.full(len(pts), 500.0 * 1e-6))
    err = agreement(exact, part)
    assert err["mass"] < 0.03 and err["com"] < 0.01 and err["inertia"] < 0.05, err
    # same normalised inertia (shape), independent of the voxel volume error
    err = agreement(exact, part.scaled_to_mass(exact.mass))
    assert err["inertia"] < 0.02, err


def test_primitives_match_trimesh():
    cases = [
        (mass_box((0.2, 0.1, 0.05), density=1000.0), trimesh.creation.box((0.4, 0.2, 0.1))),
        (mass_sphere(0.1, density=1000.0), trimesh.creation.icosphere(5, 0.1)),
        (
            mass_cylinder(0.1, 0.3, density=1000.0),
            _y_axis(trimesh.creation.cylinder(0.1, 0.3, sections=256)),
        ),
        (
            mass_capsule(0.05, 0.2, density=1000.0),
            _y_axis(trimesh.creation.capsule(0.2, 0.05, count=[64, 64])),
        ),
    ]
    for closed, mesh in cases:
        err = agreement(closed, mass_from_mesh(mesh, density=1000.0))
        assert max(err.values()) < 5e-3, err


def _y_axis(mesh):
    # trimesh builds cylinders and capsules along z; ours are along y
    mesh.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, (1, 0, 0)))
    return mesh


def test_gaussian_own_spread_adds_its_second_moment():
    cov = np.diag([0.01, 0.04, 0.09])
    mp = mass_from_gaussians(np.zeros((1, 3)), cov[None], [2.0])
    # one Gaussian at the origin: I = m (tr(S) 1 - S)
    np.testing.assert_allclose(mp.inertia, 2.0 * (np.trace(cov) * np.eye(3) - cov))
    # many tiny Gaussians reduce to the particle sums
    pts = np.random.default_rng(0).normal(size=(500, 3))
    a = mass_from_gaussians(pts, np.zeros((500, 3, 3)), np.ones(500))
    b = mass_from_particles(pts, np.ones(500))
    np.testing.assert_allclose(a.inertia, b.inertia)


def test_body_from_particles_and_from_mesh_agree():
    mesh = trimesh.creation.box((0.2, 0.2, 0.2))
    pts = _lattice_in(mesh, 0.02)
    a = Body.from_particles(pts, masses=np.full(len(pts), 8.0 / len(pts)))
    b = Body.from_mesh(mesh, mass=8.0)
    c = Body.box((0.1, 0.1, 0.1), mass=8.0)
    assert agreement(b.mass, c.mass)["inertia"] < 1e-9
    assert agreement(b.mass, a.mass)["inertia"] < 0.25  # 10 voxels a side: (1 - 1/n^2) bias
    assert a.shape.kind_name == "grid" and b.shape.kind_name == "grid"


def test_bad_inputs_name_the_problem():
    with pytest.raises(ConfigError, match="watertight"):
        mass_from_mesh(
            trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0]], faces=[[0, 1, 2]]),
            density=1.0,
        )
    with pytest.raises(ConfigError, match="exactly one of density"):
        mass_sphere(0.1)
    with pytest.raises(ConfigError, match="not that of a physical body"):
        MassProperties(1.0, np.zeros(3), np.diag([1.0, 1.0, 3.0]))
    with pytest.raises(ConfigError, match="restitution"):
        Body.sphere(0.1, mass=1.0, restitution=1.5)
    with pytest.raises(ConfigError, match="static_friction"):
        Body.sphere(0.1, mass=1.0, friction=0.5, static_friction=0.3)
    with pytest.raises(ConfigError, match="degenerate|not that of a physical body"):
        Body.from_particles(np.c_[np.arange(5.0), np.zeros(5), np.zeros(5)], masses=np.ones(5))


def test_gaussian_covariances_from_scales_and_rotations():
    from solvers.rigid import gaussian_covariances

    s = np.array([[0.1, 0.2, 0.3]])
    q = np.array([[np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]])  # 90 deg about z: x <-> y
    cov = gaussian_covariances(s, q)[0]
    np.testing.assert_allclose(cov, np.diag([0.04, 0.01, 0.09]), atol=1e-15)


def test_from_splats_filled_agrees_with_hull_and_shell_does_not():
    rng = np.random.default_rng(2)
    half = np.array([0.2, 0.1, 0.05])
    filled = rng.uniform(-1, 1, size=(4000, 3)) * half
    sc = np.full((4000, 3), 1e-4)
    rot = np.tile([1.0, 0, 0, 0], (4000, 1))
    a = Body.from_splats(filled, sc, rot, density=1000.0)
    b = Body.from_splats(filled, sc, rot, density=1000.0, inertia_from="hull")
    assert agreement(b.mass, a.mass)["inertia"] < 0.06  # 4000 random samples: a few % noise
    exact = mass_box(half, density=1000.0)
    assert agreement(exact, b.mass)["mass"] < 0.03  # the hull of the samples is a little smaller
    # splats on the surface only: the particle sums give a shell, the hull a solid
    shell = filled.copy()
    axis = np.abs(shell / half).argmax(1)
    shell[np.arange(4000), axis] = np.sign(shell[np.arange(4000), axis]) * half[axis]
    s = Body.from_splats(shell, sc, rot, density=1000.0)
    assert agreement(exact, s.mass)["inertia"] > 0.2
    with pytest.raises(ConfigError, match="inertia_from"):
        Body.from_splats(filled, sc, rot, density=1000.0, inertia_from="box")
