"""Body-body contacts: exchange of momentum, chains, stacks and large mass ratios."""

import math

import numpy as np
import pytest

from solvers.rigid import Body, World
from tests.rigid.rigid_helpers import body_up, ground


def test_head_on_equal_masses_exchange_velocities():
    w = World(gravity=(0, 0, 0))
    w.add(Body.sphere(0.1, mass=1, restitution=1.0, position=(-0.5, 0, 0), velocity=(1, 0, 0)))
    w.add(Body.sphere(0.1, mass=1, restitution=1.0, position=(0.5, 0, 0), velocity=(-0.5, 0, 0)))
    run = w.run(90, 60)
    np.testing.assert_allclose(run.velocity[-1, :, 0], [-0.5, 1.0], atol=1e-9)
    assert run.kinetic_energy[-1] == pytest.approx(run.kinetic_energy[0], rel=1e-9)


def test_boxes_head_on_and_unequal_masses():
    # e = 1 with masses 1 and 3: v1' = (m1 - m2)/(m1 + m2) v = -v/2, v2' = 2 m1/(m1 + m2) v = v/2
    w = World(gravity=(0, 0, 0))
    w.add(
        Body.box(
            (0.1, 0.1, 0.1), mass=1, restitution=1.0, position=(-0.5, 0, 0), velocity=(2, 0, 0)
        )
    )
    w.add(Body.box((0.1, 0.1, 0.1), mass=3, restitution=1.0, position=(0.5, 0, 0)))
    run = w.run(60, 60)
    np.testing.assert_allclose(run.velocity[-1, :, 0], [-1.0, 1.0], atol=1e-6)
    assert np.abs(run.angular_velocity[-1]).max() < 1e-6


def test_newtons_cradle_passes_the_momentum_through():
    w = World(gravity=(0, 0, 0))
    r, gap = 0.05, 1e-3  # balls hung with a 1 mm gap (a real cradle's balls barely touch)
    for i in range(5):
        x = i * (2 * r + gap) - (0.2 if i == 0 else 0.0)
        w.add(
            Body.sphere(
                r,
                mass=0.1,
                restitution=1.0,
                position=(x, 0, 0),
                velocity=(1.0 if i == 0 else 0, 0, 0),
            )
        )
    run = w.run(60, 60)
    np.testing.assert_allclose(run.velocity[-1, :, 0], [0, 0, 0, 0, 1.0], atol=1e-9)
    np.testing.assert_allclose(run.linear_momentum[:, 0], 0.1, rtol=1e-12)


def test_shuffleboard_conserves_momentum_without_friction():
    w = World(colliders=ground(friction=0.0))
    kw = dict(mass=0.3, friction=0.0, restitution=0.5, can_sleep=False)
    w.add(Body.cylinder(0.05, 0.02, position=(-0.6, 0.01, 0.01), velocity=(3, 0, 0), **kw))
    for x, z in [(0, 0), (0.15, 0.06), (0.12, -0.07), (0.3, 0.0)]:
        w.add(Body.cylinder(0.05, 0.02, position=(x, 0.01, z), **kw))
    run = w.run(60, 60)
    P = run.linear_momentum[:, [0, 2]]
    assert np.abs(P - P[0]).max() / np.linalg.norm(P[0]) < 1e-6
    moved = np.linalg.norm(run.position[-1] - run.position[0], axis=1)
    assert (moved > 0.05).all()  # the strike reached every puck
    assert run.max_penetration.max() < 1e-3
    # e = 0.5 loses energy, never gains it
    assert run.kinetic_energy[-1] < run.kinetic_energy[0]


def test_domino_chain_falls_in_order():
    w = World(colliders=ground(0.6))
    for i in range(10):
        w.add(Body.box((0.01, 0.1, 0.04), density=600, friction=0.4, position=(i * 0.1, 0.1, 0)))
    w.apply_impulse(0, (0.02, 0, 0), point=(0, 0.19, 0))
    run = w.run(240, 60)
    tilt = np.degrees(np.arccos(np.clip(body_up(run.orientation)[..., 1], -1, 1)))
    fallen = tilt > 30
    assert fallen[-1].all()
    t_fall = np.argmax(fallen, axis=0)
    assert (np.diff(t_fall) > 0).all()  # in order, one after the other
    assert run.max_penetration.max() < 1e-3


@pytest.mark.parametrize("top,bottom", [(1000.0, 1.0), (1.0, 1000.0)])
def test_mass_ratio_1_to_1000_stack_is_stable(top, bottom):
    w = World(colliders=ground())
    w.add(Body.box((0.1, 0.1, 0.1), mass=bottom, position=(0, 0.1, 0), can_sleep=False))
    w.add(Body.box((0.1, 0.1, 0.1), mass=top, position=(0.0, 0.3, 0), can_sleep=False))
    run = w.run(120, 60)
    np.testing.assert_allclose(run.position[-1, :, 1], [0.1, 0.3], atol=1e-3)
    assert run.max_penetration.max() < 1e-3
    assert (
        np.abs(run.velocity[-30:]).max() < 1e-2 and np.abs(run.angular_velocity[-30:]).max() < 1e-1
    )


def test_mass_ratio_1_to_1000_impact_conserves_momentum():
    w = World(gravity=(0, 0, 0))
    w.add(Body.sphere(0.05, mass=1.0, restitution=0.5, position=(-0.5, 0, 0), velocity=(10, 0, 0)))
    w.add(Body.box((0.3, 0.3, 0.3), mass=1000.0, restitution=0.5, position=(0.5, 0, 0)))
    run = w.run(30, 60)
    # 1D impact with e = 0.5: v1' = (m1 - e m2) v / (m1 + m2)
    v1 = (1 - 0.5 * 1000) * 10 / 1001
    v2 = (1 + 0.5) * 1 * 10 / 1001
    np.testing.assert_allclose(run.velocity[-1, :, 0], [v1, v2], rtol=1e-6)


def test_sphere_rests_on_a_fixed_mesh_body_grid_sdf():
    import trimesh

    w = World(colliders=ground())
    mesh = trimesh.creation.box((0.6, 0.1, 0.6))
    w.add(Body.from_mesh(mesh, density=500.0, position=(0, 0.05, 0), fixed=True))
    w.add(Body.sphere(0.05, mass=0.1, position=(0.1, 0.2, 0.0)))
    run = w.run(60, 60)
    assert run.position[-1, 1, 1] == pytest.approx(0.15, abs=3e-3)  # on the mesh's top face
    assert math.isclose(run.position[-1, 1, 0], 0.1, abs_tol=1e-3)


def test_grid_sdf_bodies_stack_on_each_other():
    import trimesh

    w = World(colliders=ground())
    mesh = trimesh.creation.box((0.2, 0.1, 0.2))
    w.add(Body.from_mesh(mesh, density=500.0, position=(0, 0.05, 0)))
    w.add(Body.from_mesh(mesh, density=500.0, position=(0.03, 0.16, 0.02)))
    w.add(Body.box((0.05, 0.05, 0.05), density=500.0, position=(0.0, 0.27, 0.0)))
    run = w.run(90, 60)
    np.testing.assert_allclose(run.position[-1, :, 1], [0.05, 0.15, 0.25], atol=3e-3)
    assert np.abs(run.velocity[-1]).max() < 1e-2
