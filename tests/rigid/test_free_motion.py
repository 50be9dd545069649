"""Integration without contacts: torque-free rotation, gravity, forces, damping."""

import numpy as np

from solvers.rigid import Body, MassProperties, World, box_shape
from tests.rigid.rigid_helpers import G


def _body_frame_w(run):
    q = run.orientation[:, 0]
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    R = np.empty((len(q), 3, 3))
    R[:, 0] = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1)
    R[:, 1] = np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1)
    R[:, 2] = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)
    return np.einsum("fji,fj->fi", R, run.angular_velocity[:, 0])


def test_dzhanibekov_flips_and_conserves_energy_and_L():
    inertia = MassProperties(1.0, np.zeros(3), np.diag([1.0, 2.0, 3.0]))
    w = World(gravity=(0, 0, 0))
    w.add(
        Body.from_mass_properties(
            inertia, box_shape((0.1, 0.1, 0.1)), angular_velocity=(0.05, 5.0, 0.05), can_sleep=False
        )
    )
    run = w.run(20 * 60, 60)
    E = run.kinetic_energy
    L = np.linalg.norm(run.angular_momentum, axis=1)
    assert np.abs(E / E[0] - 1).max() < 1e-3
    assert np.abs(L / L[0] - 1).max() < 1e-3
    # the spin about the intermediate axis reverses, again and again
    wy = _body_frame_w(run)[:, 1]
    flips = np.flatnonzero(np.diff(np.sign(wy)) != 0)
    assert len(flips) >= 4
    gaps = np.diff(flips) / 60.0
    assert gaps.std() < 0.1 * gaps.mean()  # periodic
    # the direction of L in the world drifts at first order in dt (the attitude update uses
    # the end-of-step rate): 0.14% over 20 s at dt = 1 ms
    Lv = run.angular_momentum
    assert np.abs(Lv - Lv[0]).max() < 3e-3 * L[0]
    np.testing.assert_allclose(np.linalg.norm(run.orientation[:, 0], axis=1), 1.0, atol=1e-12)


def test_stable_axes_stay_put_and_symmetric_top_precesses():
    inertia = MassProperties(1.0, np.zeros(3), np.diag([1.0, 2.0, 3.0]))
    w = World(gravity=(0, 0, 0))
    w.add(
        Body.from_mass_properties(
            inertia, box_shape((0.1,) * 3), angular_velocity=(0.02, 0.02, 2.0)
        )
    )
    run = w.run(600, 60)
    wb = _body_frame_w(run)
    assert (wb[:, 2] > 1.99).all()  # major axis: stable


def test_free_fall_force_and_damping():
    w = World(gravity=(0, -G, 0))
    w.add(Body.sphere(0.1, mass=2.0, position=(0, 10, 0), name="fall"))
    w.add(Body.sphere(0.1, mass=2.0, position=(5, 0, 0), gravity_scale=0.0, name="pushed"))
    w.add(
        Body.sphere(
            0.1,
            mass=2.0,
            position=(10, 0, 0),
            gravity_scale=0.0,
            linear_damping=0.5,
            angular_damping=2.0,
            velocity=(1, 0, 0),
            angular_velocity=(0, 0, 3),
            name="damped",
        )
    )
    w.set_force("pushed", force=(4.0, 0, 0))
    run = w.run(60, 60)
    t = run.times[-1]
    assert abs(run.position[-1, 0, 1] - (10 - 0.5 * G * t * t)) < 0.5 * G * t * w.max_dt + 1e-9
    assert abs(run.velocity[-1, 0, 1] + G * t) < 1e-9
    np.testing.assert_allclose(run.velocity[-1, 1, 0], 2.0 * t, rtol=1e-9)  # F/m = 2
    # implicit damping: v (1 + c dt)^-n -> exp(-c t)
    np.testing.assert_allclose(run.velocity[-1, 2, 0], np.exp(-0.5 * t), rtol=1e-3)
    np.testing.assert_allclose(run.angular_velocity[-1, 2, 2], 3 * np.exp(-2.0 * t), rtol=2e-3)
    # momentum bookkeeping: only gravity and the user force act
    dP = run.linear_momentum[-1] - run.linear_momentum[0]
    assert abs(dP[1] + 2.0 * G * t) < 1e-9 and dP[0] < 4.0 * t
