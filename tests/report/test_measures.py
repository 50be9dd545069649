"""Each evaluate measure against a constructed case with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from nodes import measures as M

G = np.array([0.0, -9.81, 0.0])
DT = 1 / 24


def _flight(v0=(1.0, 2.0, 0.0), x0=(0.0, 1.0, 0.0), n=24):
    t = np.arange(n) * DT
    v = np.asarray(v0) + t[:, None] * G
    x = np.asarray(x0) + t[:, None] * np.asarray(v0) + 0.5 * t[:, None] ** 2 * G
    return t, x, v


def test_free_fall_has_zero_velocity_error_and_zero_jerk():
    t, x, v = _flight()
    free = np.ones(len(t), dtype=bool)
    assert M.free_flight_velocity_error(v, t, G, free) < 1e-12
    assert M.jerk_rms(x, DT) < 1e-6
    # A wrong gravity (the Moon's) is detected: |dg| t / (|v0| + |g| t).
    bad = M.free_flight_velocity_error(v, t, G / 6, free)
    T = t[-1]
    expect = (
        np.linalg.norm(G - G / 6)
        * T
        / (np.linalg.norm([1.0, 2.0, 0.0]) + np.linalg.norm(G / 6) * T)
    )
    assert bad == pytest.approx(expect, rel=1e-9)
    # Only the leading free frames count; fewer than 2 give NaN.
    free[1:] = False
    assert np.isnan(M.free_flight_velocity_error(v, t, G, free))


def test_jerk_of_a_kink_is_seen():
    t, x, _ = _flight()
    x2 = x.copy()
    x2[12:, 1] += 0.01  # a 1 cm jump
    assert M.jerk_rms(x2, DT) > 1.0


def test_energy_gain_detects_a_synthetic_gain_and_ignores_loss():
    e = np.linspace(10.0, 8.0, 20)
    assert M.energy_gain(e, 10.0) == 0.0
    e2 = e.copy()
    e2[10] = 10.5  # +0.5 J over E(0) = 10 J
    assert M.energy_gain(e2, 10.0) == pytest.approx(0.05)
    assert M.exchanged_energy(np.array([0.0, 3.0]), np.array([5.0, 1.0])) == pytest.approx(7.0)


def test_ground_penetration_and_volume_change():
    assert M.ground_penetration(np.array([0.2, 0.01, -0.003, 0.05]), 0.0) == pytest.approx(0.003)
    assert M.ground_penetration(np.array([0.2]), None) == 0.0
    J = np.ones((5, 100))
    J[2] = 0.9  # compressed by 10 % at t = 2, back at the end
    mx, fin = M.volume_change(J)
    assert mx == pytest.approx(0.1) and fin == 0.0


def _lattice(n, s):
    o = (np.arange(n) - (n - 1) / 2) * s
    return np.stack(np.meshgrid(o, o, o, indexing="ij"), -1).reshape(-1, 3)


def test_fluid_density_zero_at_rest_and_known_under_compression():
    s, rho0 = 0.04, 1000.0
    h = 2 * s
    x = _lattice(9, s)
    mean, mx = M.fluid_density_error(x, s, h, rho0, interior=32)
    assert (
        mean < 1e-9 and mx < 1e-9
    )  # the rest lattice is exactly rho0 (a surface deficit is no error)
    # Compressed by 5 % along each axis: the interior density is the lattice sum at 0.95 s.
    c = 0.95
    m = M.lattice_mass(s, h, rho0)
    k = 4
    o = np.arange(-k, k + 1) * s * c
    X, Y, Z = np.meshgrid(o, o, o, indexing="ij")
    rho = m * M._poly6((X**2 + Y**2 + Z**2).ravel(), h).sum()
    mean, mx = M.fluid_density_error(x * c, s, h, rho0, interior=32)
    assert mx == pytest.approx(rho / rho0 - 1, rel=1e-9)
    assert 0.1 < mx < 0.3


def _render_pair(second_pose):
    from cp4d_graph.splats import Camera, look_at, render
    from nodes import background as B

    rng = np.random.default_rng(0)
    n = 3000
    # An opaque textured floor patch and a box-shaped cluster: a proper 3D scene.
    pos = np.concatenate([np.c_[rng.uniform(-0.5, 0.5, n), np.zeros(n), rng.uniform(-0.5, 0.5, n)],
                          rng.uniform(-0.1, 0.1, (n, 3)) + [0, 0.15, 0]])  # fmt: skip
    m = len(pos)
    col = np.clip(0.5 + 0.4 * np.sin(pos * 9.0), 0, 1)
    splats = B.splat_dataset(pos, np.full((m, 3), 0.012), np.tile([1.0, 0, 0, 0], (m, 1)),
                             np.full(m, 0.99), col)  # fmt: skip
    ref = Camera.from_fov(45, 96, 96, look_at([0, 0.6, 1.2], [0, 0.1, 0]))
    other = ref.with_pose(look_at(second_pose, [0, 0.1, 0]))
    out = []
    for cam in (ref, other):
        r = render(splats, cam, background=(1, 1, 1))
        out.append(M.View(r.rgb, r.depth, r.alpha, cam))
    return out


def test_reprojection_is_zero_for_the_same_camera_and_small_for_an_orbit():
    a, b = _render_pair([0, 0.6, 1.2])
    err, cov = M.reprojection_error(a, b)
    assert err == 0.0 and cov == 1.0
    a, b = _render_pair([0.5, 0.6, 1.09])  # 25 degrees about the target
    err, cov = M.reprojection_error(a, b)
    assert cov > 0.5 and err < 0.05
    # A colour shift of 0.1 in the other view is measured as 0.1 more error (in [0, 1]).
    shifted = M.View(np.clip(b.rgb - 0.1, 0, 1), b.depth, b.alpha, b.camera)
    err2, _ = M.reprojection_error(a, shifted)
    assert err2 == pytest.approx(err + 0.1, abs=0.02)


def test_flicker_of_static_background_with_known_noise():
    T, H, W = 6, 16, 16
    depth = np.full((T, H, W), 2.0)
    alpha = np.ones((T, H, W))
    rgb = np.full((T, H, W, 3), 0.5)
    for t in range(T):  # a moving object over columns 0..3
        depth[t, :, :4] = 1.0 + 0.1 * t
        rgb[t, :, :4] = 0.1 * t
    mask = M.static_mask(depth, alpha)
    assert mask[:, 4:].all() and not mask[:, :4].any()
    assert M.flicker(rgb, mask) == 0.0
    rgb[1::2, :, 4:] += 0.02  # alternating +-0.02 flicker in the static region
    assert M.flicker(rgb, mask) == pytest.approx(0.02)


def _track(x, v, half=0.05, w=None, ground=0.0):
    return M.Track(x, v, x - half, x + half, DT, ground, w)


def test_adherence_verbs_on_constructed_tracks():
    t, x, v = _flight(v0=(0, 0, 0), x0=(0, 1.0, 0))
    fall = _track(x, v)
    assert M.adherence("falls", fall)[0] == 1.0
    assert M.adherence("bounces", fall)[0] == 0.0
    # A bounce: mirror the fall after the lowest point.
    k = 12
    xb = x.copy()
    vb = v.copy()
    xb[k:, 1] = (
        x[k, 1]
        + (x[k, 1] - x[2 * k - np.arange(k, len(t)), 1]) * 0
        + (x[k - (np.arange(k, len(t)) - k), 1] - x[k, 1])
    )
    vb[k:, 1] = -v[k - (np.arange(k, len(t)) - k), 1]
    assert M.adherence("bounced", _track(xb, vb))[0] == 1.0
    # Rolling: v = 1 m/s along x, w r = v about -z; sliding the same track without spin.
    n = 24
    xr = np.c_[np.arange(n) * DT, np.full(n, 0.05), np.zeros(n)]
    vr = np.tile([1.0, 0, 0], (n, 1))
    wr = np.tile([0, 0, -1.0 / 0.05], (n, 1))
    assert M.adherence("rolls", _track(xr, vr, w=wr))[0] == 1.0
    assert M.adherence("rolls", _track(xr, vr, w=np.zeros((n, 3))))[0] == 0.0
    assert M.adherence("slides", _track(xr, vr, w=np.zeros((n, 3))))[0] == 1.0
    still = _track(np.tile([0, 0.05, 0], (n, 1)), np.zeros((n, 3)))
    assert M.adherence("rests", still)[0] == 1.0 and M.adherence("slides", still)[0] == 0.0
    assert np.isnan(M.adherence("sings", still)[0])
    # Spreading: the horizontal extent doubles.
    lo = np.tile([-0.1, 0, -0.1], (n, 1)) * np.linspace(1, 2, n)[:, None]
    spread = M.Track(still.com, still.velocity, lo, -lo + [0, 0.1, 0], DT, 0.0)
    assert M.adherence("spreads", spread)[0] == 1.0
    # Collision: two boxes that meet.
    a = _track(xr, vr)
    b = _track(xr[::-1] * [1, 1, 1], -vr)
    assert M.adherence("collides", a, {"b": b})[0] == 1.0
    far = _track(xr + [0, 0, 1.0], vr)
    assert M.adherence("collides", a, {"far": far})[0] == 0.0


def test_adherence_starts_when_an_emitted_object_exists():
    n = 24
    lo = np.full((n, 3), np.nan)
    hi = np.full((n, 3), np.nan)
    com = np.full((n, 3), np.nan)
    for t in range(6, n):  # emitted at frame 6, then falls and spreads
        w = 0.02 * (1 + (t - 6))
        com[t] = [0, 0.5 - 0.02 * (t - 6), 0]
        lo[t], hi[t] = com[t] - [w, 0.02, w], com[t] + [w, 0.02, w]
    tr = M.Track(com, np.zeros((n, 3)), lo, hi, DT, 0.0)
    assert M.adherence("flows", tr)[0] == 1.0
