"""Ground / walls with sticky, slip and separate-with-Coulomb-friction; heightfield, SDF and
moving colliders; boundary impulses."""

import numpy as np
import pytest

from solvers.colliders import BoundaryCondition, Colliders, PoseTrack, sdf_sphere
from solvers.mpm import PRESETS, Box, ElasticMaterial, MPMObject, MPMSimulator

G = 9.81
TINY = PRESETS["draft"].with_(name="tiny", cells_across=4)
JELLY = ElasticMaterial(E=2e4, nu=0.3, rho=1000)


def _slide(condition, friction, t_end=0.1, v0=1.0):
    c = Colliders()
    c.add_plane((0, 0, 0), (0, 1, 0), friction=friction, condition=condition, name="ground")
    # resting on the ground (one cell of contact layer below it is solid)
    obj = MPMObject("block", JELLY, Box((0, 0.0, 0), (0.1, 0.05, 0.1)), (v0, 0, 0))
    sim = MPMSimulator([obj], preset=TINY, colliders=c, fps=100, duration=t_end)
    sim.plan()
    sim.run()
    return sim.v[:, 0].mean(), sim


def test_slip_ground_keeps_tangential_velocity():
    vx, _ = _slide(BoundaryCondition.SLIP, 0.0)
    assert vx == pytest.approx(1.0, abs=0.02)


def test_sticky_ground_stops_the_block():
    """The contact layer is held (the soft block above it rocks over it)."""
    vx, sim = _slide(BoundaryCondition.STICKY, 0.0)
    dx = sim.plan().dx
    bottom = sim.x[:, 1] < 0.25 * dx
    assert bottom.sum() > 0
    assert np.abs(sim.v[bottom, 0]).mean() < 0.1
    assert vx < 0.9  # and the whole block is slowed


def test_separate_with_coulomb_friction_decelerates_at_mu_g():
    mu, t = 0.5, 0.1
    vx, sim = _slide(BoundaryCondition.SEPARATE, mu, t_end=t)
    expected = 1.0 - mu * G * t  # 0.51 m/s
    assert vx == pytest.approx(expected, abs=0.1)
    # frictionless separate is slip-like
    vx0, _ = _slide(BoundaryCondition.SEPARATE, 0.0, t_end=t)
    assert vx0 == pytest.approx(1.0, abs=0.02)


def test_separate_lets_go_but_sticky_holds():
    for cond, leaves in ((BoundaryCondition.SEPARATE, True), (BoundaryCondition.STICKY, False)):
        c = Colliders()
        c.add_plane((0, 0, 0), (0, 1, 0), condition=cond, name="ground")
        obj = MPMObject("block", JELLY, Box((0, 0.0, 0), (0.1, 0.05, 0.1)), (0, 1.0, 0))
        sim = MPMSimulator(
            [obj], preset=TINY, colliders=c, fps=100, duration=0.05, gravity=(0, 0, 0)
        )
        sim.run()
        assert (sim.x[:, 1].min() > 0.02) == leaves


def test_box_walls_contain_a_fast_block():
    c = Colliders()
    c.add_box_walls((0, 0, 0), (0.4, 0.4, 0.4), condition=BoundaryCondition.SEPARATE, name="wall")
    obj = MPMObject("block", JELLY, Box((0.1, 0.1, 0.1), (0.2, 0.2, 0.2)), (5.0, 0, 0))
    sim = MPMSimulator([obj], preset=TINY, colliders=c, fps=60, duration=0.2)
    sim.run()
    dx = sim.plan().dx
    assert sim.x[:, 0].max() < 0.4 + dx and sim.x.min() > -dx
    assert sim.v[:, 0].mean() < 1.0  # it hit the wall


def test_heightfield_and_sdf_static_colliders():
    # a tilted heightfield y = 0.2 x: the block lands on it and stays above it
    xs = np.linspace(-0.5, 0.5, 21)
    h = 0.2 * xs[:, None] + 0.0 * xs[None, :]
    c = Colliders()
    c.add_heightfield((-0.5, -0.5), 0.05, h, friction=0.3, name="terrain")
    obj = MPMObject("block", JELLY, Box((-0.05, 0.05, -0.05), (0.05, 0.15, 0.05)))
    sim = MPMSimulator(
        [obj],
        preset=TINY,
        colliders=c,
        fps=60,
        duration=0.3,
        bounds=((-0.5, -0.2, -0.5), (0.5, 0.5, 0.5)),
    )
    sim.run()
    dx = sim.plan().dx
    assert np.all(sim.x[:, 1] > 0.2 * sim.x[:, 0] - dx)
    assert sim.x[:, 1].min() < 0.05  # it fell onto it
    # a static SDF sphere under the block
    phi, origin, spacing = sdf_sphere(0.1, 0.01)
    c = Colliders()
    c.add_sdf(phi, origin, spacing, position=(0, 0, 0), name="rock")
    obj = MPMObject("block", JELLY, Box((-0.05, 0.12, -0.05), (0.05, 0.2, 0.05)))
    sim = MPMSimulator([obj], preset=TINY, colliders=c, fps=60, duration=0.2)
    sim.run()
    r = np.linalg.norm(sim.x, axis=1)
    assert r.min() > 0.1 - sim.plan().dx
    assert sim.x[:, 1].min() < 0.12  # it fell onto it


def test_moving_rigid_collider_pushes_and_impulse_balances_momentum():
    """One-way coupling: a sphere driven by a PoseTrack pushes a free-floating block; the
    impulse the grid reports on the sphere is minus the momentum the block gained."""
    phi, origin, spacing = sdf_sphere(0.05, 0.01)
    c = Colliders()
    k = c.add_sdf(
        phi, origin, spacing, position=(-0.12, 0.05, 0.05), velocity=(1.0, 0, 0), name="ball"
    )
    T = 0.1
    times = np.array([0.0, T])
    poses = np.zeros((2, 1, 13))
    poses[:, 0, 3] = 1.0
    poses[:, 0, 7] = 1.0
    poses[0, 0, 0:3] = (-0.12, 0.05, 0.05)
    poses[1, 0, 0:3] = (-0.12 + T, 0.05, 0.05)
    obj = MPMObject("block", JELLY, Box((0, 0, 0), (0.1, 0.1, 0.1)))
    sim = MPMSimulator(
        [obj], preset=TINY, colliders=c, gravity=(0, 0, 0), fps=100, duration=T,
        pose_track=PoseTrack(times, poses), moving=[k],
    )  # fmt: skip
    sim.plan()
    p0 = sim.diagnostics()["momentum"]
    total = np.zeros(6)
    for out in sim.frames():
        total += out.diagnostics["collider_impulses"][c.names.index("ball")]
    p = sim.diagnostics()["momentum"]
    assert p[0] > 0.05 * sim.mass.sum()  # pushed along +x
    # impulse on the ball = -(momentum gained by the block)
    assert np.allclose(total[:3], -(p - p0), atol=1e-9 * max(1.0, abs(p[0])) + 1e-12)
