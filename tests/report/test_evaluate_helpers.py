"""evaluate's geometry helpers on a hand-built simulate/lift pair with a known answer."""

from __future__ import annotations

import numpy as np
import xarray as xr

from nodes.evaluate import free_frames, object_points, static_boxes, tracks

DT = 1 / 24


def _scene():
    """A ball (r = 0.05) thrown along +x at 1 m/s at y = 0.5 (no gravity in this track),
    towards a static wall whose face is at x = 0.5; a ground at y = 0."""
    T = 24
    t = np.arange(T) * DT
    com = np.zeros((T, 2, 3))
    com[:, 0] = np.c_[t * 1.0, np.full(T, 0.5), np.zeros(T)]
    com[:, 1] = [0.6, 0.5, 0.0]
    vel = np.zeros((T, 2, 3))
    vel[:, 0, 0] = 1.0
    q = np.tile([1.0, 0, 0, 0], (T, 2, 1))
    sim = xr.Dataset({"com": (("time", "object", "xyz"), com), "velocity": (("time", "object", "xyz"), vel),
                      "orientation": (("time", "object", "quat"), q),
                      "angular_velocity": (("time", "object", "xyz"), np.zeros((T, 2, 3))),
                      "solver": (("object",), np.array(["rigid", "static"])),
                      "body_com_offset": (("object", "xyz"), np.zeros((2, 3)))},
                     coords={"time": t, "object": ["ball", "wall"]})  # fmt: skip
    u = np.random.default_rng(0).normal(size=(200, 3))
    ball = 0.05 * u / np.linalg.norm(u, axis=1, keepdims=True)
    wall = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (-0.3, 0.3) for z in (-0.2, 0.2)])
    lift = xr.Dataset({"position": (("gaussian", "xyz"), np.concatenate([ball, wall])),
                       "gaussian_object": (("gaussian",), np.r_[np.zeros(200, int), np.ones(8, int)])})  # fmt: skip
    return sim, lift


def test_static_wall_ends_free_flight_where_the_ball_can_reach_it():
    sim, lift = _scene()
    lo, hi = static_boxes(sim, lift)[0]
    np.testing.assert_allclose(lo, [0.5, 0.2, -0.2])
    np.testing.assert_allclose(hi, [0.7, 0.8, 0.2])
    trs = tracks(sim, lift, 0.0)
    assert set(trs) == {"ball"}  # statics have no track
    np.testing.assert_allclose(trs["ball"].hi[10], object_points(sim, lift, 0, 10).max(axis=0))
    free = free_frames("ball", trs, np.zeros(3), static_boxes(sim, lift))
    # Free while the gap (0.5 - 0.05 - t) exceeds one frame's travel (1/24 m) + 1 cm.
    t = sim["time"].values
    expect = (0.45 - t) > 1.0 * DT + 0.01
    # (the leading free frames are what counts; this synthetic ball would pass the wall)
    k = int(np.argmin(expect))
    assert k == 10 and free[:k].all() and not free[k]
    # Without the wall the ball is free throughout (0.45 m above the ground).
    assert free_frames("ball", trs, np.zeros(3)).all()
