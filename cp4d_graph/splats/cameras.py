"""Pinhole cameras (OpenCV intrinsics + world-to-camera extrinsic) and video trajectories.

Camera frame: x right, y down, z forward (OpenCV). World frame: right-handed, y up, metres.
Pixel (row i, column j) has its centre at image coordinates (u, v) = (j, i).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from solvers.errors import ConfigError


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """4x4 world-to-camera matrix of a camera at ``eye`` looking at ``target`` (OpenCV axes).

    The image's up direction is ``up`` projected onto the image plane (camera y points down).
    """
    eye = np.asarray(eye, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64)
    for label, v in (("eye", eye), ("target", target), ("up", up)):
        if v.shape != (3,) or not np.isfinite(v).all():
            raise ConfigError(f"look_at: {label} must be 3 finite numbers, got {v}")
    fwd = target - eye
    dist = np.linalg.norm(fwd)
    if dist < 1e-12:
        raise ConfigError(f"look_at: eye and target coincide at {eye}; the camera looks at nothing")
    z = fwd / dist
    x = np.cross(z, up)  # camera right = forward x up (with y down)
    nx = np.linalg.norm(x)
    if nx < 1e-9 * max(np.linalg.norm(up), 1e-300):
        raise ConfigError(
            f"look_at: up {up} is parallel to the view direction {z}; pick another up vector"
        )
    x /= nx
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world coordinates
    V = np.eye(4)
    V[:3, :3] = R
    V[:3, 3] = -R @ eye
    return V


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: OpenCV intrinsics and a 4x4 world-to-camera matrix."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    world_to_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    near: float = 0.01
    far: float = 1e4

    def __post_init__(self) -> None:
        V = np.asarray(self.world_to_camera, dtype=np.float64)
        object.__setattr__(self, "world_to_camera", V)
        if V.shape != (4, 4) or not np.isfinite(V).all():
            raise ConfigError(f"Camera: world_to_camera must be a finite 4x4 matrix, got {V.shape}")
        R = V[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ConfigError("Camera: the rotation part of world_to_camera is not a rotation")
        for label in ("fx", "fy"):
            v = getattr(self, label)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"Camera: {label} must be > 0 pixels, got {v}")
        for label in ("width", "height"):
            v = getattr(self, label)
            if int(v) != v or v < 1:
                raise ConfigError(f"Camera: {label} must be a positive integer, got {v}")
        if not (0 < self.near < self.far):
            raise ConfigError(f"Camera: need 0 < near < far, got near={self.near}, far={self.far}")

    @classmethod
    def from_fov(
        cls,
        fov_y_deg: float,
        width: int,
        height: int,
        world_to_camera=None,
        fov_x_deg: float | None = None,
        **kw,
    ) -> Camera:
        """Vertical field of view in degrees (horizontal too if given, else square pixels)."""
        if not (0 < fov_y_deg < 180):
            raise ConfigError(f"Camera.from_fov: fov_y_deg must be in (0, 180), got {fov_y_deg}")
        fy = 0.5 * height / math.tan(math.radians(fov_y_deg) / 2)
        fx = fy if fov_x_deg is None else 0.5 * width / math.tan(math.radians(fov_x_deg) / 2)
        V = np.eye(4) if world_to_camera is None else world_to_camera
        return cls(fx, fy, (width - 1) / 2, (height - 1) / 2, width, height, V, **kw)

    @classmethod
    def from_intrinsics(cls, K, width: int, height: int, world_to_camera=None, **kw) -> Camera:
        """From a 3x3 intrinsic matrix K (or a tuple fx, fy, cx, cy)."""
        K = np.asarray(K, dtype=np.float64)
        fx, fy, cx, cy = (K[0, 0], K[1, 1], K[0, 2], K[1, 2]) if K.shape == (3, 3) else K
        V = np.eye(4) if world_to_camera is None else world_to_camera
        return cls(float(fx), float(fy), float(cx), float(cy), width, height, V, **kw)

    @property
    def intrinsics(self) -> np.ndarray:
        return np.array([self.fx, self.fy, self.cx, self.cy])

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def position(self) -> np.ndarray:
        """Camera centre in world coordinates."""
        R = self.world_to_camera[:3, :3]
        return -R.T @ self.world_to_camera[:3, 3]

    def with_pose(self, world_to_camera) -> Camera:
        return replace(self, world_to_camera=np.asarray(world_to_camera, dtype=np.float64))

    def project(self, points) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) -> (uv (N, 2) pixel coordinates, depth (N,) camera z)."""
        p = np.asarray(points, dtype=np.float64)
        pc = p @ self.world_to_camera[:3, :3].T + self.world_to_camera[:3, 3]
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([self.fx * pc[:, 0] / z + self.cx, self.fy * pc[:, 1] / z + self.cy], 1)
        return uv, z

    def unproject(self, uv, depth) -> np.ndarray:
        """Pixel coordinates (N, 2) and camera-z depth (N,) -> world points (N, 3)."""
        uv = np.asarray(uv, dtype=np.float64)
        z = np.asarray(depth, dtype=np.float64)
        pc = np.stack(
            [(uv[:, 0] - self.cx) / self.fx * z, (uv[:, 1] - self.cy) / self.fy * z, z], 1
        )
        R = self.world_to_camera[:3, :3]
        return (pc - self.world_to_camera[:3, 3]) @ R

    def as_arrays(self) -> dict:
        """The arrays the kernels take."""
        return {
            "viewmat": self.world_to_camera,
            "intr": self.intrinsics,
            "width": int(self.width),
            "height": int(self.height),
            "near": float(self.near),
            "far": float(self.far),
        }


# --- trajectories ----------------------------------------------------------------------------


def _on_sphere(target, radius, azimuth_deg, elevation_deg) -> np.ndarray:
    """Point at ``radius`` from ``target``; azimuth 0 is +z (in front of a y-up scene), elevation up."""
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    offset = radius * np.array([math.cos(e) * math.sin(a), math.sin(e), math.cos(e) * math.cos(a)])
    return np.asarray(target, dtype=np.float64) + offset


def _check_frames(n_frames: int) -> None:
    if int(n_frames) != n_frames or n_frames < 1:
        raise ConfigError(f"trajectory: n_frames must be a positive integer, got {n_frames}")


def orbit(
    camera: Camera,
    target,
    radius: float,
    n_frames: int,
    *,
    direction: str = "left",
    elevation_deg: float = 0.0,
    degrees: float = 360.0,
    start_azimuth_deg: float = 0.0,
    up=(0.0, 1.0, 0.0),
) -> list[Camera]:
    """Cameras on a circle around ``target`` (y-up), looking at it. ``camera`` gives intrinsics.

    "left" moves the camera to its left (clockwise seen from above), "right" the other way.
    With ``degrees < 360`` the last frame ends exactly at the end angle.
    """
    _check_frames(n_frames)
    if direction not in ("left", "right"):
        raise ConfigError(f"orbit: direction must be 'left' or 'right', got {direction!r}")
    if not radius > 0:
        raise ConfigError(f"orbit: radius must be > 0, got {radius}")
    sign = -1.0 if direction == "left" else 1.0
    full = abs(degrees - 360.0) < 1e-9
    steps = n_frames if full else max(n_frames - 1, 1)
    out = []
    for k in range(n_frames):
        az = start_azimuth_deg + sign * degrees * k / steps
        eye = _on_sphere(target, radius, az, elevation_deg)
        out.append(camera.with_pose(look_at(eye, target, up)))
    return out


def off_axis_orbit(
    camera: Camera, target, radius: float, n_frames: int, *, elevation_deg=30.0, **kw
):
    """An orbit from above (or below) the horizontal plane through ``target``."""
    return orbit(camera, target, radius, n_frames, elevation_deg=elevation_deg, **kw)


def arc(camera: Camera, target, radius: float, n_frames: int, *, degrees=60.0, **kw):
    """A partial orbit centred on the start azimuth, sweeping ``degrees`` from left to right."""
    start = kw.pop("start_azimuth_deg", 0.0) - degrees / 2
    return orbit(
        camera, target, radius, n_frames, direction="right", degrees=degrees,
        start_azimuth_deg=start, **kw,
    )  # fmt: skip


def dolly(
    camera: Camera,
    target,
    n_frames: int,
    *,
    start_distance: float,
    end_distance: float,
    azimuth_deg: float = 0.0,
    elevation_deg: float = 0.0,
    up=(0.0, 1.0, 0.0),
) -> list[Camera]:
    """Cameras moving along the view axis from ``start_distance`` to ``end_distance``."""
    _check_frames(n_frames)
    if not (start_distance > 0 and end_distance > 0):
        raise ConfigError(f"dolly: distances must be > 0, got {start_distance} -> {end_distance}")
    out = []
    for k in range(n_frames):
        f = k / max(n_frames - 1, 1)
        d = start_distance + f * (end_distance - start_distance)
        eye = _on_sphere(target, d, azimuth_deg, elevation_deg)
        out.append(camera.with_pose(look_at(eye, target, up)))
    return out


TRAJECTORIES = ("orbit-left", "orbit-right", "arc", "dolly", "off-axis-orbit")


def trajectory(
    kind: str, camera: Camera, target, radius: float, n_frames: int, **kw
) -> list[Camera]:
    """Dispatch by name: one of TRAJECTORIES. For "dolly", ``radius`` is the start distance and
    ``end_distance`` defaults to half of it."""
    if kind == "orbit-left":
        return orbit(camera, target, radius, n_frames, direction="left", **kw)
    if kind == "orbit-right":
        return orbit(camera, target, radius, n_frames, direction="right", **kw)
    if kind == "arc":
        return arc(camera, target, radius, n_frames, **kw)
    if kind == "off-axis-orbit":
        return off_axis_orbit(camera, target, radius, n_frames, **kw)
    if kind == "dolly":
        kw.setdefault("end_distance", radius / 2)
        return dolly(camera, target, n_frames, start_distance=radius, **kw)
    raise ConfigError(f"trajectory: unknown kind {kind!r}; choose one of {TRAJECTORIES}")
