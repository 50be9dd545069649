"""Cameras: intrinsics, look-at, trajectories, bad poses."""

import numpy as np
import pytest

from cp4d_graph.splats import Camera, arc, dolly, look_at, orbit, trajectory
from solvers.errors import ConfigError


def test_from_fov_and_intrinsics():
    cam = Camera.from_fov(90.0, 200, 100)
    assert cam.fy == pytest.approx(50.0) and cam.fx == pytest.approx(50.0)
    assert (cam.cx, cam.cy) == (99.5, 49.5)
    # a point at the top edge of the vertical field of view lands on the image's top border
    uv, z = cam.project(np.array([[0.0, -1.0, 1.0]]))
    assert uv[0, 1] == pytest.approx(-0.5)
    K = np.array([[300.0, 0, 160], [0, 310.0, 120], [0, 0, 1]])
    cam2 = Camera.from_intrinsics(K, 320, 240)
    np.testing.assert_allclose(cam2.K, K)
    pts = np.random.default_rng(0).uniform(-1, 1, (20, 3)) + [0, 0, 3]
    uv, z = cam2.project(pts)
    np.testing.assert_allclose(cam2.unproject(uv, z), pts, atol=1e-12)


def test_look_at_axes_follow_opencv():
    V = look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0))
    cam = Camera.from_fov(60, 64, 64, V)
    uv, z = cam.project(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float))
    assert z[0] == pytest.approx(5)
    assert uv[0] == pytest.approx([31.5, 31.5])
    assert uv[1, 0] > 31.5  # world +x is image right (seen from +z)
    assert uv[2, 1] < 31.5  # world +y (up) is image up (smaller row)
    np.testing.assert_allclose(cam.position, [0, 0, 5])
    with pytest.raises(ConfigError, match="coincide"):
        look_at((1, 1, 1), (1, 1, 1))
    with pytest.raises(ConfigError, match="parallel"):
        look_at((0, 5, 0), (0, 0, 0), up=(0, 1, 0))


def test_trajectories():
    base = Camera.from_fov(50, 32, 32)
    target = np.array([0.0, 0.5, 0.0])
    left = orbit(base, target, 2.0, 8, direction="left")
    right = trajectory("orbit-right", base, target, 2.0, 8)
    for cams in (left, right):
        for c in cams:
            assert np.linalg.norm(c.position - target) == pytest.approx(2.0)
            uv, _ = c.project(target[None])
            np.testing.assert_allclose(uv[0], [15.5, 15.5], atol=1e-9)  # always centred
    # left moves toward the camera's own left (-x seen from +z), right toward +x
    assert left[1].position[0] < 0 < right[1].position[0]
    np.testing.assert_allclose(left[0].position, [0, 0.5, 2.0], atol=1e-12)
    high = trajectory("off-axis-orbit", base, target, 2.0, 4, elevation_deg=30)
    assert all(c.position[1] == pytest.approx(0.5 + 1.0) for c in high)
    a = arc(base, target, 2.0, 5, degrees=60)
    az = [np.degrees(np.arctan2(c.position[0], c.position[2])) for c in a]
    np.testing.assert_allclose(az, [-30, -15, 0, 15, 30], atol=1e-9)
    d = dolly(base, target, 3, start_distance=4.0, end_distance=1.0)
    np.testing.assert_allclose([np.linalg.norm(c.position - target) for c in d], [4, 2.5, 1])
    with pytest.raises(ConfigError, match="unknown kind"):
        trajectory("spiral", base, target, 1.0, 3)


def test_bad_cameras():
    with pytest.raises(ConfigError, match="fx"):
        Camera(0.0, 1.0, 0, 0, 10, 10)
    with pytest.raises(ConfigError, match="rotation"):
        Camera(1.0, 1.0, 0, 0, 10, 10, np.diag([1, 1, -1, 1.0]))
    with pytest.raises(ConfigError, match="near"):
        Camera(1.0, 1.0, 0, 0, 10, 10, near=0)
