"""The static background G_b as Gaussians: a textured ground plane and a sky dome.

Procedural textures are deterministic functions of world (x, z) (hashed value noise, no
random state), so the same scene gives bit-identical Gaussians anywhere.  A user 3DGS PLY
replaces both (its ``ground_height`` is then only the collider's).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # xarray is imported where used: `cp4d` startup stays light
    import xarray as xr

TEXTURES = ("checker", "wood", "grass", "concrete", "sand", "tiles", "plain")


def splat_dataset(
    position: np.ndarray,
    scale: np.ndarray,
    rotation: np.ndarray,
    opacity: np.ndarray,
    color: np.ndarray,
) -> xr.Dataset:
    """A splat dataset in the data model of docs/splats.md (float64, named dims)."""
    import xarray as xr

    ds = xr.Dataset(
        {
            "position": (("gaussian", "xyz"), np.asarray(position, dtype=np.float64)),
            "scale": (("gaussian", "xyz"), np.asarray(scale, dtype=np.float64)),
            "rotation": (("gaussian", "quat"), np.asarray(rotation, dtype=np.float64)),
            "opacity": (("gaussian",), np.asarray(opacity, dtype=np.float64)),
            "color": (("gaussian", "rgb"), np.clip(np.asarray(color, dtype=np.float64), 0.0, 1.0)),
        },
        coords={"xyz": ["x", "y", "z"], "quat": ["w", "x", "y", "z"], "rgb": ["r", "g", "b"]},
    )
    ds["position"].attrs["units"] = "m"
    ds["scale"].attrs["units"] = "m"
    return ds


def _hash01(ix: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    """A deterministic pseudo-random value in [0, 1) per integer lattice point."""
    h = (ix.astype(np.int64) * 73856093) ^ (iz.astype(np.int64) * 19349663) ^ (seed * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF).astype(np.float64) / float(0x1000000)


def value_noise(x: np.ndarray, z: np.ndarray, freq: float, seed: int = 0) -> np.ndarray:
    """Smooth value noise in [0, 1) with features of size 1/freq (bilinear, smoothstep)."""
    u, v = x * freq, z * freq
    i0, j0 = np.floor(u), np.floor(v)
    fu, fv = u - i0, v - j0
    fu, fv = fu * fu * (3 - 2 * fu), fv * fv * (3 - 2 * fv)
    a, b = _hash01(i0, j0, seed), _hash01(i0 + 1, j0, seed)
    c, d = _hash01(i0, j0 + 1, seed), _hash01(i0 + 1, j0 + 1, seed)
    return (a * (1 - fu) + b * fu) * (1 - fv) + (c * (1 - fu) + d * fu) * fv


def texture_color(name: str, x: np.ndarray, z: np.ndarray, base: Sequence[float]) -> np.ndarray:
    """RGB of a procedural ground texture at world (x, z); ``base`` tints it."""
    base = np.asarray(base, dtype=np.float64)
    n1 = value_noise(x, z, 3.0, 1)
    n2 = value_noise(x, z, 12.0, 2)
    if name == "checker":
        k = (np.floor(x / 0.5) + np.floor(z / 0.5)) % 2
        shade = np.where(k == 0, 1.0, 0.6)[:, None]
        return base * shade
    if name == "wood":
        plank = np.floor(x / 0.18)
        grain = np.sin((z + 0.4 * value_noise(x, z, 1.5, 3) + 0.7 * plank) * 40.0)
        tone = 0.75 + 0.1 * grain + 0.15 * _hash01(plank, np.zeros_like(plank), 4)
        gap = (np.abs(x / 0.18 - np.round(x / 0.18)) < 0.04)[:, None]
        wood = np.array([0.62, 0.42, 0.24]) * tone[:, None]
        return np.where(gap, wood * 0.45, wood)
    if name == "grass":
        g = 0.55 + 0.3 * n1 + 0.15 * n2
        return np.array([0.22, 0.5, 0.16]) * g[:, None]
    if name == "concrete":
        g = 0.8 + 0.1 * n1 + 0.1 * n2
        return np.array([0.6, 0.6, 0.58]) * g[:, None]
    if name == "sand":
        ripple = 0.05 * np.sin(z * 25.0 + 3.0 * n1)
        g = 0.85 + 0.1 * n2 + ripple
        return np.array([0.86, 0.76, 0.55]) * g[:, None]
    if name == "tiles":
        fx, fz = (x / 0.3) % 1.0, (z / 0.3) % 1.0
        grout = ((fx < 0.05) | (fz < 0.05))[:, None]
        tile = base * (0.9 + 0.1 * _hash01(np.floor(x / 0.3), np.floor(z / 0.3), 5))[:, None]
        return np.where(grout, base * 0.4, tile)
    if name == "plain":
        return np.broadcast_to(base, (x.size, 3)).copy()
    raise ValueError(f"unknown ground texture {name!r}; one of {', '.join(TEXTURES)}")


def ground_splats(
    height: float,
    center_xz: Sequence[float],
    size: float,
    n_per_axis: int,
    texture: str,
    color: Sequence[float],
) -> xr.Dataset:
    """A square of flat Gaussians (side ``size``, ``n_per_axis``^2 of them) at y = height.

    Each Gaussian is a disc of std 0.6 spacing in-plane (neighbours overlap, so the plane
    is closed) and 1/200 of that thick, lying a half-thickness below the surface so that the
    rendered ground coincides with the collider plane.
    """
    h = size / n_per_axis
    t = (np.arange(n_per_axis) + 0.5) * h - 0.5 * size
    gx, gz = np.meshgrid(t + center_xz[0], t + center_xz[1], indexing="ij")
    x, z = gx.ravel(), gz.ravel()
    n = x.size
    thick = 0.003 * h
    pos = np.stack([x, np.full(n, height - thick), z], axis=1)
    scale = np.tile([0.6 * h, thick, 0.6 * h], (n, 1))
    rot = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return splat_dataset(pos, scale, rot, np.full(n, 0.99), texture_color(texture, x, z, color))


def sky_splats(
    center: Sequence[float],
    radius: float,
    n: int,
    zenith: Sequence[float],
    horizon: Sequence[float],
    floor_y: float | None = None,
) -> xr.Dataset:
    """A dome of Gaussians (Fibonacci points on a sphere of ``radius``) coloured from the
    horizon colour to the zenith colour by elevation; points below ``floor_y`` (hidden by
    the ground) are dropped."""
    k = np.arange(n) + 0.5
    yy = 1.0 - 2.0 * k / n
    rr = np.sqrt(1.0 - yy * yy)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    d = np.stack([rr * np.cos(phi), yy, rr * np.sin(phi)], axis=1)
    pos = np.asarray(center, dtype=float) + radius * d
    keep = pos[:, 1] > (floor_y - 0.05 * radius if floor_y is not None else -np.inf)
    d, pos = d[keep], pos[keep]
    spacing = radius * np.sqrt(4 * np.pi / n)
    # Thin along the radial direction: rotate local y onto the radius.
    rot = _quat_from_y(d)
    m = len(pos)
    scale = np.tile([0.8 * spacing, 0.02 * spacing, 0.8 * spacing], (m, 1))
    s = np.clip(d[:, 1], 0.0, 1.0) ** 0.6
    col = (1 - s)[:, None] * np.asarray(horizon) + s[:, None] * np.asarray(zenith)
    return splat_dataset(pos, scale, rot, np.full(m, 0.99), col)


def _quat_from_y(d: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) rotating +y onto each unit vector of ``d``."""
    y = np.array([0.0, 1.0, 0.0])
    axis = np.cross(np.broadcast_to(y, d.shape), d)
    w = 1.0 + d @ y
    q = np.concatenate([w[:, None], axis], axis=1)
    flip = w < 1e-9  # d = -y: any axis perpendicular to y
    q[flip] = [0.0, 1.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def concat(parts: Sequence[xr.Dataset]) -> xr.Dataset:
    """Concatenate splat datasets along ``gaussian`` (SH not carried)."""
    parts = [p for p in parts if p.sizes.get("gaussian", 0)]
    if not parts:
        return splat_dataset(
            np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0), np.zeros((0, 3))
        )
    keys = ("position", "scale", "rotation", "opacity", "color")
    return splat_dataset(*[np.concatenate([p[k].values for p in parts]) for k in keys])
