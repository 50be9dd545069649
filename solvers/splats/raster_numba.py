"""Forward Gaussian-splat rasterizer in Numba: the renderer behind all video output.

Pipeline: project (parallel over Gaussians) -> depth sort -> tile binning -> composite
(parallel over tiles). Within a tile the loop runs over the tile's Gaussians front to back and,
for each, only over the pixels of its footprint; a tile stops as soon as every pixel in it has
terminated (transmittance would fall below 1e-4).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from solvers.errors import ConfigError
from solvers.splats.projection import (
    bin_gaussians,
    depth_order,
    footprint_bounds,
    project_scaled,
    scaled_rotations,
)

ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.99
T_MIN = 1e-4
TILE = 16


@njit(cache=True, nogil=True, parallel=True)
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

    Also returns ``n_used`` (n_tiles,): how many of each tile's Gaussians were processed before
    every pixel of the tile terminated (the differentiable rasterizer only revisits those).
    """
    ntx = (width + tile - 1) // tile
    nty = (height + tile - 1) // tile
    rgb = np.empty((height, width, 3))
    alpha = np.empty((height, width))
    dep = np.empty((height, width))
    npx = tile * tile
    n_used = np.zeros(ntx * nty, dtype=np.int64)
    for t in prange(ntx * nty):
        ty0 = (t // ntx) * tile
        tx0 = (t % ntx) * tile
        ty1 = min(ty0 + tile, height) - 1
        tx1 = min(tx0 + tile, width) - 1
        tw = tx1 - tx0 + 1
        n_live = (ty1 - ty0 + 1) * tw
        T = np.ones(npx)
        live = np.ones(npx, dtype=np.bool_)
        C = np.zeros((npx, 3))
        D = np.zeros(npx)
        stop = offsets[t + 1]
        for k in range(offsets[t], offsets[t + 1]):
            if n_live == 0:
                stop = k
                break
            g = ids[k]
            mu, mv = mean2d[g, 0], mean2d[g, 1]
            a, b, c = conic[g, 0], conic[g, 1], conic[g, 2]
            op = opacity[g]
            x0, x1, y0, y1 = footprint_bounds(mu, mv, radius[g], width, height)
            x0 = max(x0, tx0)
            x1 = min(x1, tx1)
            y0 = max(y0, ty0)
            y1 = min(y1, ty1)
            if op < ALPHA_MIN:
                continue
            # alpha >= 1/255 only inside the ellipse Q = a dx^2 + 2 b dx dy + c dy^2 <= K; each
            # row's pixel range is cut to it (with a margin: the exact test below still decides)
            K = 2.0 * math.log(op / ALPHA_MIN) * (1.0 + 1e-9) + 1e-9
            cr, cg, cb = color[g, 0], color[g, 1], color[g, 2]
            z = depth[g]
            for py in range(y0, y1 + 1):
                dy = py - mv
                disc = (b * dy) ** 2 - a * (c * dy * dy - K)
                if disc < 0.0:
                    continue
                sq = math.sqrt(disc)
                xa = max(x0, int(math.ceil(mu + (-b * dy - sq) / a)))
                xb = min(x1, int(math.floor(mu + (-b * dy + sq) / a)))
                row = (py - ty0) * tw - tx0
                for px in range(xa, xb + 1):
                    p = row + px
                    if not live[p]:
                        continue
                    dx = px - mu
                    power = -0.5 * (a * dx * dx + c * dy * dy) - b * dx * dy
                    if power > 0.0:
                        continue
                    al = min(ALPHA_MAX, op * math.exp(power))
                    if al < ALPHA_MIN:
                        continue
                    Tp = T[p]
                    test_T = Tp * (1.0 - al)
                    if test_T < T_MIN:
                        live[p] = False
                        n_live -= 1
                        continue
                    w = al * Tp
                    C[p, 0] += cr * w
                    C[p, 1] += cg * w
                    C[p, 2] += cb * w
                    D[p] += z * w
                    T[p] = test_T
        n_used[t] = stop - offsets[t]
        for py in range(ty0, ty1 + 1):
            for px in range(tx0, tx1 + 1):
                p = (py - ty0) * tw + (px - tx0)
                Tp = T[p]
                for ch in range(3):
                    rgb[py, px, ch] = C[p, ch] + Tp * background[py, px, ch]
                acc = 1.0 - Tp
                alpha[py, px] = acc
                dep[py, px] = D[p] / acc if acc > 1e-12 else 0.0
    return rgb, alpha, dep, n_used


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
