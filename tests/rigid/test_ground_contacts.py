"""Contacts with static colliders: restitution, Coulomb friction, resting contact, sleeping."""

import math

import numpy as np
import pytest

from solvers.colliders import Colliders, sdf_box
from solvers.rigid import Body, World
from tests.rigid.rigid_helpers import G, apexes, ground


def test_bounce_heights_follow_e_squared():
    w = World(colliders=ground())
    w.add(Body.sphere(0.1, density=1000, restitution=0.8, position=(0, 1.1, 0)))
    run = w.run(3 * 240, 240)
    ap = apexes(run.position[:, 0, 1] - 0.1)
    assert ap[0] == pytest.approx(0.64, rel=0.02)
    assert ap[1] == pytest.approx(0.4096, rel=0.02)
    assert run.max_penetration.max() < 1e-3


def test_sliding_box_stops_at_v2_over_2_mu_g():
    w = World(colliders=ground(0.5))
    w.add(
        Body.box((0.1, 0.1, 0.1), mass=1.0, friction=0.5, position=(0, 0.1, 0), velocity=(2, 0, 0))
    )
    run = w.run(60, 60)
    assert run.position[-1, 0, 0] == pytest.approx(4 / (2 * 0.5 * G), rel=0.02)
    assert np.abs(run.velocity[-1, 0]).max() < 1e-3
    # stopping time v0 / (mu g) = 0.408 s
    t_stop = run.times[np.argmax(np.abs(run.velocity[:, 0, 0]) < 1e-3)]
    assert t_stop == pytest.approx(2 / (0.5 * G), abs=2 / 60)


def _incline(theta: float, mu: float, frames: int = 60):
    n = (-math.sin(theta), math.cos(theta), 0.0)
    c = Colliders()
    c.add_plane((0, 0, 0), n, friction=mu)
    w = World(colliders=c)
    q = (math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2))
    w.add(
        Body.box(
            (0.1, 0.1, 0.1),
            mass=1.0,
            friction=mu,
            position=np.array(n) * 0.1,
            orientation=q,
            can_sleep=False,
        )
    )
    run = w.run(frames, 60)
    downhill = -np.array([math.cos(theta), math.sin(theta), 0.0])
    return run, (run.position[:, 0] - run.position[0, 0]) @ downhill


def test_incline_holds_when_tan_below_mu():
    run, s = _incline(math.radians(20), 0.5)  # tan 20 = 0.36 < 0.5
    assert abs(s[-1]) < 1e-4
    assert np.abs(run.angular_velocity[-1, 0]).max() < 1e-3


def test_incline_slides_with_g_sin_minus_mu_cos():
    theta, mu = math.radians(35), 0.5  # tan 35 = 0.70 > 0.5
    run, s = _incline(theta, mu)
    a = G * (math.sin(theta) - mu * math.cos(theta))
    # from rest: s = a t^2 / 2; fit over the second half to skip the first contact substeps
    t = run.times
    fit = np.polyfit(t[30:], s[30:], 2)
    assert 2 * fit[0] == pytest.approx(a, rel=0.02)
    assert s[-1] == pytest.approx(0.5 * a * t[-1] ** 2, rel=0.02)


def test_resting_contact_penetration_below_1mm_after_2s_and_no_jitter():
    w = World(colliders=ground())
    w.add(Body.box((0.1, 0.1, 0.1), mass=1, position=(0, 0.12, 0), can_sleep=False))
    w.add(Body.sphere(0.1, mass=1, position=(1, 0.12, 0), can_sleep=False))
    w.add(Body.cylinder(0.1, 0.1, mass=1, position=(2, 0.07, 0), can_sleep=False))
    w.add(
        Body.capsule(
            0.05,
            0.2,
            mass=1,
            position=(3, 0.3, 0),
            orientation=(math.cos(0.7), 0, 0, math.sin(0.7)),
            can_sleep=False,
        )
    )
    w.add(Body.box((0.1, 0.1, 0.1), mass=1, position=(0, 0.33, 0), can_sleep=False))  # stacked
    run = w.run(120, 60)
    assert run.max_penetration[-30:].max() < 1e-3
    # resting heights: bottom of each body on the ground (or on the box below)
    y = run.position[-1, :, 1]
    np.testing.assert_allclose(y[:3], [0.1, 0.1, 0.05], atol=1e-3)
    assert y[3] == pytest.approx(0.05, abs=1e-3)  # the capsule lies down
    assert y[4] == pytest.approx(0.3, abs=1e-3)
    assert (
        np.abs(run.velocity[-30:]).max() < 1e-3 and np.abs(run.angular_velocity[-30:]).max() < 1e-2
    )
    assert (run.contact_count[-1] > 0).all()


def test_sleeping_bodies_sleep_and_wake_when_hit():
    w = World(colliders=ground())
    w.add(Body.box((0.1, 0.1, 0.1), mass=1, position=(0, 0.1, 0), name="rest"))
    w.add(Body.sphere(0.05, mass=1, position=(-2, 0.05, 0), friction=0.0, name="ball"))
    run = w.run(60, 60)
    assert run.sleeping[-1, 0]
    pos = run.position[-1, 0].copy()
    w.set_velocity("ball", velocity=(4, 0, 0))
    run = w.run(60, 60)
    assert not run.sleeping[30, 0] or run.position[-1, 0, 0] > pos[0] + 0.05
    assert run.position[-1, 0, 0] > pos[0] + 0.05  # pushed


def test_heightfield_and_sdf_colliders():
    c = Colliders()
    xs = np.arange(21) * 0.1
    heights = np.tile(0.2 * xs[:, None], (1, 21))  # a ramp rising along x (slope 0.2)
    c.add_heightfield((0.0, 0.0), 0.1, heights, friction=0.8, name="ramp")
    w = World(colliders=c)
    w.add(Body.box((0.05, 0.05, 0.05), mass=1, friction=0.8, position=(1.0, 0.3, 1.0)))
    run = w.run(120, 60)
    # the box rests on the ramp (tan = 0.2 < 0.8) at the ramp's height, tilted with it
    y_ramp = 0.2 * run.position[-1, 0, 0]
    assert run.position[-1, 0, 1] == pytest.approx(y_ramp + 0.05 * math.sqrt(1 + 0.04), abs=3e-3)
    assert np.abs(run.velocity[-1, 0]).max() < 1e-2
    c = Colliders()
    phi, origin, h = sdf_box((0.2, 0.05, 0.2), 0.02)
    c.add_sdf(phi, origin, h, friction=0.8, position=(5, 0.05, 0), name="block")
    w = World(colliders=c)
    w.add(Body.sphere(0.05, mass=1, position=(5, 0.3, 0)))
    run = w.run(120, 60)
    # the ball rests on the SDF block's top (y = 0.1)
    assert run.position[-1, 0, 1] == pytest.approx(0.15, abs=2e-3)


def test_sphere_rolls_down_an_incline_at_five_sevenths_g_sin():
    theta = math.radians(20)
    n = (-math.sin(theta), math.cos(theta), 0.0)
    c = Colliders()
    c.add_plane((0, 0, 0), n, friction=0.5)
    w = World(colliders=c)
    w.add(Body.sphere(0.1, mass=1.0, friction=0.5, position=np.array(n) * 0.1, can_sleep=False))
    run = w.run(60, 60)
    downhill = -np.array([math.cos(theta), math.sin(theta), 0.0])
    s = (run.position[:, 0] - run.position[0, 0]) @ downhill
    a = 5.0 / 7.0 * G * math.sin(theta)  # rolling without slipping (tan 20 < 3.5 mu)
    assert s[-1] == pytest.approx(0.5 * a * run.times[-1] ** 2, rel=0.01)
    # rolling: the contact point is at rest, v = w x r
    v = run.velocity[-1, 0]
    w_ = run.angular_velocity[-1, 0]
    np.testing.assert_allclose(v + np.cross(w_, -0.1 * np.array(n)), 0.0, atol=1e-3)


def test_tilted_box_lands_flat_and_particle_body_rests_on_ground():
    w = World(colliders=ground())
    q = (math.cos(0.3), math.sin(0.3) * 0.6, 0.0, math.sin(0.3) * 0.8)
    w.add(
        Body.box(
            (0.1, 0.05, 0.08),
            mass=1.0,
            position=(0, 0.4, 0),
            orientation=q,
            angular_velocity=(1, 2, 0),
        )
    )
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, size=(3000, 3)) * (0.1, 0.05, 0.1)  # a filled box of Gaussian centres
    w.add(Body.from_particles(pts, masses=np.full(3000, 1 / 3000), position=(1, 0.3, 0)))
    run = w.run(120, 60)
    assert run.max_penetration.max() < 1e-3
    up = run.orientation[-1, 0]
    # one of the box's axes ends vertical, and its COM sits at that half extent
    w_, x, y, z = up
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w_ * z), 2 * (x * z + w_ * y)],
            [2 * (x * y + w_ * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w_ * x)],
            [2 * (x * z - w_ * y), 2 * (y * z + w_ * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    k = int(np.argmax(np.abs(R[1])))
    assert abs(R[1, k]) > 0.999
    assert run.position[-1, 0, 1] == pytest.approx((0.1, 0.05, 0.08)[k], abs=1e-3)
    # the particle body's hull bottom is at y = min(pts) below its COM
    com_to_bottom = w.bodies[1].mass.com[1] - pts[:, 1].min()
    assert run.position[-1, 1, 1] == pytest.approx(com_to_bottom, abs=3e-3)
    assert np.abs(run.velocity[-1]).max() < 1e-2
