"""A thrown fluid blob flies freely: the scene's PBD walls (nodes.runs.fluid_domain) cover
its flight, so it keeps its horizontal momentum until it touches something, and its splash
on landing, so no particle ends held by a wall that is not in the scene.

physbench's ``fluid_milk_splash`` (issue 15): the walls were the scene's t = 0 bounds
grown by 5 cm, so a blob thrown at (2.5, 2.0) m/s met the side wall within frame 1 and its
x velocity reversed."""

import numpy as np

from nodes.runs import ballistic_sweep, fluid_domain
from solvers.pbd import Domain, FluidVolume, PBFSolver

G = np.array([0.0, -9.81, 0.0])
V0 = np.array([2.5, 2.0, 0.0])  # the plan's throw without a target (nodes/plan/layout.py)
HALF = 0.08  # a 16 cm blob, as the plan sizes "a blob of milk"
START = np.array([-0.8, 0.4 + HALF, 0.0])


def _scene(duration):
    objects = ["milk"]
    geometry = {"milk": {"solver": "pbd", "shape": {"kind": "box", "extents": [2 * HALF] * 3}}}
    initial = {"milk": {"position": START.tolist(), "orientation": [1.0, 0.0, 0.0, 0.0],
                        "velocity": V0.tolist(), "angular_velocity": [0.0, 0.0, 0.0]}}  # fmt: skip
    return fluid_domain(objects, geometry, initial, {"milk": {}}, {"height": 0.0}, G, duration)


def test_ballistic_sweep_holds_the_apex_and_the_end():
    lo, hi = ballistic_sweep(-np.ones(3), np.ones(3), V0, G, 1.0)
    apex = V0[1] ** 2 / (2 * 9.81)  # reached at t = 0.204 s < T
    np.testing.assert_allclose(hi, [1 + 2.5, 1 + apex, 1])
    np.testing.assert_allclose(lo, [-1, -1 + 2.0 - 0.5 * 9.81, -1])


def test_thrown_blob_flies_freely_and_its_splash_meets_no_wall():
    fps, duration = 24, 0.85
    n_frames = int(round(duration * fps)) + 1
    lo, hi = _scene(duration)
    # The walls hold the whole flight (the blob lands at x = +0.64 m) and the ground is the floor.
    assert lo[1] == 0.0 and lo[0] < START[0] - HALF and hi[0] > START[0] + V0[0] * duration
    assert hi[1] > START[1] + HALF + V0[1] ** 2 / (2 * 9.81)
    blob = FluidVolume.box(tuple(START - HALF), tuple(START + HALF), velocity=tuple(V0))
    s = PBFSolver([blob], preset="draft", domain=Domain(tuple(lo), tuple(hi)))
    flying, landed = 0, False
    for f in s.frames(n_frames, fps):
        # free flight: every particle above the floor by more than the kernel radius
        landed = landed or f.positions[:, 1].min() <= s.preset.h
        if landed:
            continue
        v = f.velocities.mean(axis=0)
        np.testing.assert_allclose(v[0], V0[0], rtol=0.02, err_msg=f"frame {f.index}")
        np.testing.assert_allclose(
            v[1], V0[1] + G[1] * f.time, atol=0.05, err_msg=f"frame {f.index}"
        )
        flying += 1
    assert flying >= 10 and landed  # about 0.5 s of flight at 24 fps, then the splash
    x = f.positions
    assert np.ptp(x[:, 2]) > 4 * HALF  # it splashed: spread sideways to over twice its width
    # no particle held by a wall that is not in the scene (metrics' out_of_bounds_particles)
    g = 0.5 * s.preset.spacing
    for a in (0, 2):
        assert x[:, a].min() > lo[a] + g and x[:, a].max() < hi[a] - g
    assert x[:, 1].max() < hi[1] - g


def test_a_resting_puddle_keeps_its_walls_and_a_dropped_blob_gets_its_splash_room():
    objects = ["water"]
    geometry = {"water": {"solver": "pbd", "shape": {"kind": "box", "extents": [0.3, 0.03, 0.3]}}}
    initial = {"water": {"position": [0.0, 0.015, 0.0], "orientation": [1.0, 0.0, 0.0, 0.0],
                         "velocity": [0.0, 0.0, 0.0], "angular_velocity": [0.0, 0.0, 0.0]}}  # fmt: skip
    lo, hi = fluid_domain(objects, geometry, initial, {}, {"height": 0.0}, G, 0.85)
    np.testing.assert_allclose(hi - lo, [0.3 + 0.15, 0.03 + 0.075, 0.3 + 0.15])  # t = 0 + pad
    initial["water"]["position"] = [0.0, 0.055, 0.0]  # left 4 cm up (place): still at rest
    lo, hi = fluid_domain(objects, geometry, initial, {}, {"height": 0.0}, G, 0.85)
    np.testing.assert_allclose(hi[[0, 2]] - lo[[0, 2]], [0.3 + 0.15, 0.3 + 0.15])
    # a 20 cm blob dropped from 0.25 m: it lands at t = 0.226 s, then may run at 3 m/s
    geometry["water"]["shape"]["extents"] = [0.2, 0.2, 0.2]
    initial["water"]["position"] = [0.0, 0.35, 0.0]
    lo, hi = fluid_domain(objects, geometry, initial, {}, {"height": 0.0}, G, 0.626)
    t_land = np.sqrt(2 * 0.25 / 9.81)
    reach = np.sqrt(2 * 9.81 * 0.45) * (0.626 - t_land)
    assert hi[0] > 0.1 + reach and lo[2] < -0.1 - reach


def test_an_emitters_nozzle_gets_its_jets_sweep_but_no_splash_room():
    objects = ["juice"]
    geometry = {"juice": {"solver": "pbd", "shape": None}}
    initial = {"juice": {"position": [0.0, 0.5, 0.0], "orientation": [1.0, 0.0, 0.0, 0.0],
                         "velocity": [0.0, 0.0, 0.0], "angular_velocity": [0.0, 0.0, 0.0]}}  # fmt: skip
    em = {"juice": {"emitter": {"velocity": [0.0, -1.0, 0.0]}}}
    lo, hi = fluid_domain(objects, geometry, initial, em, {"height": 0.0}, G, 1.2)
    assert lo[1] == 0.0 and hi[0] - lo[0] < 0.5  # the jet's sweep down to the floor + pad
