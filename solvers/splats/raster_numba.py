"""Forward Gaussian-splat rasterizer in Numba: the renderer behind all video output.

Pipeline: project (parallel over Gaussians) -> depth sort -> tile binning -> composite
(parallel over tiles; the loop lives in ``raster_diff.raster_forward``, shared with the
differentiable rasterizer). Within a tile the loop runs over the tile's Gaussians front to back and,
for each, only over the pixels of its footprint; a tile stops as soon as every pixel in it has
terminated (transmittance would fall below 1e-4).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from solvers.errors import ConfigError
from solvers.splats.projection import (
    bin_gaussians,
    depth_order,
    project_scaled,
    scaled_rotations,
)

ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.99
T_MIN = 1e-4
TILE = 16


def composite_tiles(
    mean2d,
    conic,
    depth,
    radius,
    opacity,
    color,
    offsets,
    ids,
    background,
    width: int,
    height: int,
    tile: int,
):
    """Front-to-back alpha compositing of every tile. ``background`` is (H, W, 3).

    Returns (rgb, alpha, depth, n_used); ``n_used`` (n_tiles,): how many of each tile's Gaussians
    were processed before every pixel of the tile terminated (the differentiable rasterizers only
    revisit those). The compositing loop is ``raster_diff.raster_forward``'s (one copy of it).
    """
    from solvers.splats.raster_diff import raster_forward

    C, Tn, D, _, n_used = raster_forward(
        mean2d, conic, depth, radius, opacity, color, offsets, ids, width, height, tile
    )
    rgb, alpha, dep = finish_image(C, Tn, D, background)
    return rgb, alpha, dep, n_used


@njit(cache=True, nogil=True, parallel=True)
def finish_image(C, Tn, D, background):
    """rgb = C + T_N background, alpha = 1 - T_N, depth = D / alpha (0 where alpha <= 1e-12)."""
    height, width = Tn.shape
    rgb = np.empty((height, width, 3))
    alpha = np.empty((height, width))
    dep = np.empty((height, width))
    for py in prange(height):
        for px in range(width):
            Tp = Tn[py, px]
            for ch in range(3):
                rgb[py, px, ch] = C[py, px, ch] + Tp * background[py, px, ch]
            acc = 1.0 - Tp
            alpha[py, px] = acc
            dep[py, px] = D[py, px] / acc if acc > 1e-12 else 0.0
    return rgb, alpha, dep


def rasterize(
    means: np.ndarray,
    scales: np.ndarray,
    quats: np.ndarray,
    opacities: np.ndarray,
    colors: np.ndarray,
    viewmat: np.ndarray,
    intr: np.ndarray,
    width: int,
    height: int,
    background=(0.0, 0.0, 0.0),
    near: float = 0.01,
    far: float = 1e4,
    tile: int = TILE,
    M: np.ndarray | None = None,
):
    """Render N Gaussians. Returns (rgb (H,W,3), alpha (H,W), depth (H,W), n_visible), float64.

    ``background`` is an RGB triple or an (H, W, 3) image. ``M`` (N, 3, 3), if given, is
    ``scaled_rotations(scales, quats)`` computed once for several views or frames (the result is
    bit-identical to computing it here). Inputs are assumed validated (finite,
    positive scales, non-zero quaternions): the graph layer checks them with names and indices.
    """
    f = np.float64
    means = np.ascontiguousarray(means, dtype=f)
    scales = np.ascontiguousarray(scales, dtype=f)
    quats = np.ascontiguousarray(quats, dtype=f)
    opacities = np.ascontiguousarray(opacities, dtype=f).reshape(-1)
    colors = np.ascontiguousarray(colors, dtype=f)
    viewmat = np.ascontiguousarray(viewmat, dtype=f)
    intr = np.ascontiguousarray(intr, dtype=f)
    width, height, tile = int(width), int(height), int(tile)
    check_inputs(means, scales, quats, opacities, colors)
    bg = background_image(background, width, height)
    if M is None:
        M = scaled_rotations(scales, quats)
    elif M.shape != (means.shape[0], 3, 3):
        raise ConfigError(f"rasterize: M has shape {M.shape}, expected ({means.shape[0]}, 3, 3)")
    mean2d, conic, depth, radius = project_scaled(
        means, np.ascontiguousarray(M, dtype=f), viewmat, intr, width, height, float(near),
        float(far),
    )  # fmt: skip
    order = depth_order(depth, radius)
    offsets, ids = bin_gaussians(mean2d, radius, order, width, height, tile)
    rgb, alpha, dep, _ = composite_tiles(
        mean2d, conic, depth, radius, opacities, colors, offsets, ids, bg, width, height, tile
    )
    return rgb, alpha, dep, int(order.shape[0])


def check_inputs(means, scales, quats, opacities, colors) -> None:
    """Cheap guards so bad values fail here, by name and index, not as garbage pixels."""
    n = means.shape[0]
    for name, arr, width in (("means", means, 3), ("scales", scales, 3), ("quats", quats, 4),
                             ("opacities", opacities, 1), ("colors", colors, 3)):  # fmt: skip
        if arr.shape[0] != n or (width > 1 and arr.shape[1:] != (width,)):
            raise ConfigError(f"rasterize: {name} has shape {arr.shape}, expected ({n}, {width})")
        bad = ~np.isfinite(arr.reshape(n, -1)).all(axis=1)
        if bad.any():
            raise ConfigError(
                f"rasterize: {name} is NaN/inf at gaussian index {int(np.flatnonzero(bad)[0])}"
            )
    if n and scales.min() <= 0:
        i = int(np.flatnonzero((scales <= 0).any(axis=1))[0])
        raise ConfigError(f"rasterize: scales must be > 0; gaussian index {i} has {scales[i]}")
    qn = (quats * quats).sum(axis=1)
    if n and qn.min() == 0:
        raise ConfigError(
            f"rasterize: quats is zero at gaussian index {int(np.flatnonzero(qn == 0)[0])}"
        )


def background_image(background, width: int, height: int) -> np.ndarray:
    """An (H, W, 3) float64 background from an RGB triple or an image of the right shape."""
    bg = np.asarray(background, dtype=np.float64)
    if bg.shape == (3,):
        return np.broadcast_to(bg, (height, width, 3)).copy()
    if bg.shape != (height, width, 3):
        raise ConfigError(
            f"background has shape {bg.shape}; give an RGB triple or an image of shape "
            f"({height}, {width}, 3) matching the camera"
        )
    return np.ascontiguousarray(bg)
