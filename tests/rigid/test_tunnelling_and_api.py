"""Anti-tunnelling substeps, error reporting, lockstep coupling and the PoseTrack hook."""

import math

import numpy as np
import pytest

from solvers.colliders import PoseTrack
from solvers.errors import ConfigError, SimulationError
from solvers.rigid import Body, World
from tests.rigid.rigid_helpers import ground


def test_50_m_s_impact_on_the_ground_stays_outside():
    w = World(colliders=ground())
    w.add(Body.sphere(0.05, density=1000, position=(0, 0.5, 0), velocity=(0, -50, 0)))
    # a 1 mm plate, slightly tilted, falling flat at 50 m/s
    w.add(
        Body.box(
            (0.2, 0.0005, 0.2),
            density=2000,
            position=(1, 0.5, 0),
            velocity=(0, -50, 0),
            orientation=(math.cos(0.1), math.sin(0.1), 0, 0),
        )
    )
    run = w.run(30, 60)
    assert run.position[:, 0, 1].min() > 0.05 - 1e-3
    assert run.position[-1, 1, 1] > 0.0
    assert run.max_penetration.max() < 1e-3
    assert run.substeps[1] > 1000  # the substep was cut for the 1 mm plate


def test_50_m_s_ball_does_not_pass_a_1mm_plate():
    w = World(gravity=(0, 0, 0))
    w.add(Body.box((0.2, 0.0005, 0.2), mass=1, fixed=True, name="plate"))
    w.add(
        Body.sphere(0.02, mass=0.01, restitution=0.3, position=(0.05, 0.5, 0), velocity=(0, -50, 0))
    )
    run = w.run(6, 60)
    assert run.position[:, 1, 1].min() > 0.0005 + 0.02 - 1e-3
    assert run.velocity[-1, 1, 1] == pytest.approx(15.0, rel=1e-6)  # e = 0.3


def test_nan_stops_the_run_with_frame_and_body():
    w = World(colliders=ground())
    w.add(Body.sphere(0.1, mass=1, position=(0, 1, 0), name="good"))
    w.add(Body.sphere(0.1, mass=1, position=(2, 1, 0), name="bad"))
    w.run(3, 60)
    w.ext[1, 0] = np.nan  # a corrupted force (set_force refuses non-finite input)
    with pytest.raises(SimulationError) as err:
        w.run(5, 60)
    assert err.value.body == "bad" and err.value.frame == 1
    with pytest.raises(ConfigError, match="finite"):
        w.set_force("bad", force=(np.inf, 0, 0))


def test_substep_budget_is_reported():
    w = World(colliders=ground(), max_substeps_per_frame=100)
    w.add(
        Body.box((0.1, 0.001, 0.1), mass=1, position=(0, 1, 0), velocity=(0, -30, 0), name="thin")
    )
    with pytest.raises(SimulationError, match="max_substeps_per_frame") as err:
        w.run(2, 60)
    assert err.value.body == "thin"


def test_pose_track_matches_frames_and_samples_between_substeps():
    w = World(colliders=ground())
    w.add(Body.box((0.1, 0.1, 0.1), mass=1, position=(0, 0.5, 0), angular_velocity=(1, 2, 0)))
    run = w.run(20, 60, record_track=True)
    track = run.track
    assert isinstance(track, PoseTrack) and track.n_bodies == 1
    assert len(track.times) == 1 + run.substeps.sum()
    for f in (0, 7, 20):
        np.testing.assert_allclose(
            track.sample(run.times[f])[0, 0:3], run.position[f, 0], atol=1e-12
        )
    mid = track.sample(0.5 * (track.times[5] + track.times[6]))
    np.testing.assert_allclose(mid[0, 0:3], 0.5 * (track.poses[5, 0, 0:3] + track.poses[6, 0, 0:3]))
    # the same run without the track gives the same frames
    w2 = World(colliders=ground())
    w2.add(Body.box((0.1, 0.1, 0.1), mass=1, position=(0, 0.5, 0), angular_velocity=(1, 2, 0)))
    np.testing.assert_allclose(w2.run(20, 60).position, run.position, atol=1e-12)


def test_lockstep_substeps_and_external_impulses():
    w = World(gravity=(0, 0, 0))
    w.add(Body.box((0.1, 0.2, 0.3), mass=2.0, name="b"))
    dt = w.choose_substep(1 / 60)
    for _ in range(10):
        w.substep(dt)
    # an impulse J at a point r off the COM: dv = J / m, dL = r x J
    L0 = w.diagnostics()["angular"].copy()
    w.apply_impulse("b", (0, 0, 1.0), point=(0.1, 0, 0))
    np.testing.assert_allclose(w.state()[0, 7:10], [0, 0, 0.5])
    dL = w.diagnostics()["angular"] - L0
    np.testing.assert_allclose(dL, np.cross([0.1, 0, 0], [0, 0, 1.0]), atol=1e-12)
    t0 = w.time
    for _ in range(5):
        w.substep(dt)
    np.testing.assert_allclose(w.state()[0, 2], 0.5 * (w.time - t0), rtol=1e-12)
    poses = w.poses()
    assert poses.shape == (1, 13)
    np.testing.assert_allclose(np.linalg.norm(poses[0, 3:7]), 1.0)


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="max_dt"):
        World(max_dt=0)
    w = World()
    with pytest.raises(ConfigError, match="no bodies"):
        w.run(1, 60)
    w.add(Body.sphere(0.1, mass=1))
    with pytest.raises(ConfigError, match="no rigid body named"):
        w.apply_impulse("nope", (1, 0, 0))
    with pytest.raises(ConfigError, match="fps"):
        w.run(1, 0)
    with pytest.raises(ConfigError, match="orientation"):
        Body.sphere(0.1, mass=1, orientation=(0, 0, 0, 0))


def test_export_colliders_poses_the_bodies_sdfs_from_the_track():
    from solvers.colliders import Colliders, query

    w = World(colliders=ground())
    w.add(
        Body.box(
            (0.1, 0.05, 0.2), mass=1, position=(0, 0.5, 0), angular_velocity=(0, 3, 0), name="box"
        )
    )
    w.add(Body.sphere(0.1, mass=1, position=(1, 0.5, 0), name="ball"))
    run = w.run(30, 60, record_track=True)
    c = Colliders()
    idx = w.export_colliders(c, spacing=0.01, friction=0.3)
    assert c.names == ["rigid:box", "rigid:ball"]
    t = 0.5 * (run.times[10] + run.times[11])
    pose = run.track.sample(t)
    c.set_poses(idx, pose)
    a = c.pack()
    # a point 15 cm above the ball's centre is 5 cm outside its surface (r = 0.1)
    p = pose[1, 0:3] + np.array([0, 0.15, 0])
    phi, nx, ny, nz, vx, vy, vz, mu, e, cond, k = query(*p, a.planes, a.fields, a.data, a.poses)
    assert k == 1 and phi == pytest.approx(0.05, abs=2e-3) and ny == pytest.approx(1.0, abs=1e-2)
    assert vy == pytest.approx(pose[1, 8], abs=1e-9)  # the surface moves with the body
    # the box's top face (half height 5 cm) turns with the body: 6 cm above the COM is 1 cm out
    p = pose[0, 0:3] + np.array([0, 0.06, 0])
    phi = query(*p, a.planes, a.fields, a.data, a.poses)[0]
    assert phi == pytest.approx(0.01, abs=2e-3)


def test_contact_buffer_overflow_regrows_and_replays_the_frame():
    def world():
        w = World(colliders=ground())
        for i in range(4):
            w.add(Body.box((0.1, 0.1, 0.1), mass=1, position=(0.3 * i, 0.1 + 0.05 * i, 0)))
        return w

    ref = world().run(30, 60)
    w = world()
    w._pack()
    w._capacity = 0
    w._ensure_capacity(3)  # far too small: every frame with contacts overflows at first
    run = w.run(30, 60)
    assert w._capacity > 3
    # equal up to the solver tolerance: a replayed frame starts without warm-start impulses
    np.testing.assert_allclose(run.position, ref.position, atol=1e-6)
    np.testing.assert_allclose(run.max_penetration, ref.max_penetration, atol=1e-6)


def test_adding_a_body_to_a_running_world_keeps_the_others_state():
    w = World(colliders=ground())
    w.add(Body.sphere(0.1, mass=1, position=(0, 1, 0), name="a"))
    w.set_force("a", force=(1.0, 0, 0))
    w.run(10, 60)
    s = w.state()[0].copy()
    w.add(Body.sphere(0.1, mass=1, position=(3, 1, 0), name="b"))
    np.testing.assert_array_equal(w.state()[0], s)
    np.testing.assert_array_equal(w.ext[0, :3], [1.0, 0, 0])
    run = w.run(10, 60)
    assert run.position.shape == (11, 2, 3) and run.velocity[-1, 0, 0] > s[7]
