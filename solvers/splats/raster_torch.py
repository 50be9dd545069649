"""Differentiable Gaussian-splat rasterizer in PyTorch (the same math as the Numba forward).

- ``rasterize_torch``: tiled. Which Gaussians touch which tile, in which order, and where each
  tile's compositing terminates are discrete decisions: they are taken once by the Numba kernels
  on detached values (so both rasterizers see identical lists), then every tile is composited
  with differentiable torch ops. The largest tensor is (pixels of one tile) x (Gaussians of that
  tile that were reached before termination); never N x H x W. ``checkpoint=True`` also drops
  each tile's intermediates after the forward and recomputes them in the backward, bounding
  memory by one tile.
- ``similarity_transform`` / ``apply_object_transforms``: per-object x' = S R(q) x + P applied
  before projection, so gradients reach S, P (and q) -- what composition and SDS optimise.
- ``rasterize_dense_torch``: the plain vectorised rasterizer (all pixels x a chunk of Gaussians,
  no tiles), the way splats are usually rendered on a CPU with torch; the benchmark baseline.

This is the only splats module that imports torch.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.checkpoint import checkpoint as _checkpoint

from solvers.splats.projection import (
    LOWPASS,
    SIGMA_CUT,
    bin_gaussians,
    clamp_limits,
    depth_order,
    project_gaussians,
)
from solvers.splats.raster_numba import (
    ALPHA_MAX,
    ALPHA_MIN,
    T_MIN,
    TILE,
    background_image,
    check_inputs,
    composite_tiles,
)


def quat_to_rotmat_torch(q: torch.Tensor) -> torch.Tensor:
    """(N, 4) w,x,y,z (normalised here) -> (N, 3, 3)."""
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)  # fmt: skip


def quat_multiply_torch(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )


def similarity_transform(means, scales, quats, S, P, q=None):
    """x' = S R(q) x + P, scale' = S scale, rotation' = q ⊗ rotation (one object).

    S is a positive scalar tensor, P (3,), q (4,) w,x,y,z or None for no rotation.
    """
    if q is not None:
        R = quat_to_rotmat_torch(q[None])[0]
        means = means @ R.T
        quats = quat_multiply_torch(q[None] / q.norm(), quats)
    return S * means + P, S * scales, quats


def apply_object_transforms(means, scales, quats, object_ids, S, P, q=None):
    """Per-object similarity transforms: Gaussian i gets (S, P, q)[object_ids[i]].

    ``object_ids`` (N,) int; -1 marks Gaussians left unchanged (the background). S (K,), P (K, 3),
    q (K, 4) or None.
    """
    ids = torch.as_tensor(object_ids, dtype=torch.long)
    K = S.shape[0]
    idx = torch.where(ids < 0, torch.full_like(ids, K), ids)
    one = torch.ones(1, dtype=S.dtype)
    S_all = torch.cat([S, one])[idx]
    P_all = torch.cat([P, torch.zeros(1, 3, dtype=P.dtype)])[idx]
    if q is not None:
        q_all = torch.cat(
            [q / q.norm(dim=1, keepdim=True), torch.tensor([[1.0, 0, 0, 0]], dtype=q.dtype)]
        )[idx]
        R = quat_to_rotmat_torch(q_all)
        means = torch.einsum("nij,nj->ni", R, means)
        quats = quat_multiply_torch(q_all, quats)
    return S_all[:, None] * means + P_all, S_all[:, None] * scales, quats


def project_torch(means, scales, quats, viewmat, intr, width: int, height: int):
    """EWA projection: (mean2d (N,2), conic (N,3), depth (N,), cov2d (N,3) = (a, b, c))."""
    Wm = viewmat[:3, :3]
    t = means @ Wm.T + viewmat[:3, 3]
    tx, ty, tz = t.unbind(-1)
    fx, fy, cx, cy = (float(v) for v in intr)
    lo_x, hi_x, lo_y, hi_y = clamp_limits(np.asarray(intr, dtype=np.float64), width, height)
    ux = (tx / tz).clamp(lo_x, hi_x)
    uy = (ty / tz).clamp(lo_y, hi_y)
    zero = torch.zeros_like(tz)
    J = torch.stack(
        [
            torch.stack([fx / tz, zero, -fx * ux / tz], -1),
            torch.stack([zero, fy / tz, -fy * uy / tz], -1),
        ],
        dim=-2,
    )
    M = quat_to_rotmat_torch(quats) * scales[:, None, :]
    TM = (J @ Wm) @ M
    a = (TM[:, 0] ** 2).sum(-1) + LOWPASS
    b = (TM[:, 0] * TM[:, 1]).sum(-1)
    c = (TM[:, 1] ** 2).sum(-1) + LOWPASS
    det = a * c - b * b
    conic = torch.stack([c / det, -b / det, a / det], -1)
    mean2d = torch.stack([fx * tx / tz + cx, fy * ty / tz + cy], -1)
    return mean2d, conic, tz, torch.stack([a, b, c], -1)


def _as_tensor(x, like: torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(x, dtype=like.dtype)


def _tile_composite(px, py, bg, mean2d, conic, depth, opac, color, foot):
    """Composite one tile: pixels (P,) against its K Gaussians in front-to-back order."""
    dx = px[:, None] - mean2d[None, :, 0]
    dy = py[:, None] - mean2d[None, :, 1]
    power = (
        -0.5 * (conic[None, :, 0] * dx * dx + conic[None, :, 2] * dy * dy)
        - conic[None, :, 1] * dx * dy
    )
    alpha = torch.clamp(opac[None, :] * torch.exp(power), max=ALPHA_MAX)
    keep = foot & (power <= 0) & (alpha >= ALPHA_MIN)
    alpha = torch.where(keep, alpha, torch.zeros_like(alpha))
    one_minus = 1.0 - alpha
    T_incl = torch.cumprod(one_minus, dim=1)
    alive = (T_incl >= T_MIN).detach()
    T_excl = torch.cat([torch.ones_like(T_incl[:, :1]), T_incl[:, :-1]], dim=1)
    w = torch.where(alive, alpha * T_excl, torch.zeros_like(alpha))
    T_final = torch.where(alive, one_minus, torch.ones_like(one_minus)).prod(dim=1)
    rgb = w @ color + T_final[:, None] * bg
    return rgb, T_final, w @ depth


def rasterize_torch(
    means: torch.Tensor,
    scales: torch.Tensor,
    quats: torch.Tensor,
    opacities: torch.Tensor,
    colors: torch.Tensor,
    viewmat,
    intr,
    width: int,
    height: int,
    background=(0.0, 0.0, 0.0),
    near: float = 0.01,
    far: float = 1e4,
    tile: int = TILE,
    checkpoint: bool = False,
    stats: dict | None = None,
):
    """Differentiable render: (rgb (H,W,3), alpha (H,W), depth (H,W)) with autograd to all inputs.

    ``background`` is an RGB triple, an (H, W, 3) array or tensor (gradients flow into a tensor).
    ``stats``, if given, receives ``max_tile_elements`` (the largest pixels x Gaussians block)
    and ``n_visible``.
    """
    dt = means.dtype
    viewmat_t = _as_tensor(np.asarray(viewmat, dtype=np.float64), means)
    intr = np.asarray(intr, dtype=np.float64)
    width, height, tile = int(width), int(height), int(tile)
    mean2d, conic, depth, _ = project_torch(means, scales, quats, viewmat_t, intr, width, height)

    # discrete decisions, on detached values, by the same kernels as the Numba forward
    f64 = lambda x: np.ascontiguousarray(x.detach().cpu().numpy(), dtype=np.float64)  # noqa: E731
    check_inputs(f64(means), f64(scales), f64(quats), f64(opacities).reshape(-1), f64(colors))
    m2, cn, dp, radius = project_gaussians(
        f64(means), f64(scales), f64(quats), np.asarray(viewmat, np.float64), intr, width, height,
        float(near), float(far),
    )  # fmt: skip
    order = depth_order(dp, radius)
    offsets, ids = bin_gaussians(m2, radius, order, width, height, tile)
    bg_np = background_image(
        background.detach().cpu().numpy() if torch.is_tensor(background) else background,
        width,
        height,
    )
    _, _, _, n_used = composite_tiles(
        m2,
        cn,
        dp,
        radius,
        f64(opacities).reshape(-1),
        f64(colors),
        offsets,
        ids,
        bg_np,
        width,
        height,
        tile,
    )
    if torch.is_tensor(background):
        bg = background.to(dt)
        bg = bg.reshape(1, 1, 3).expand(height, width, 3) if bg.ndim == 1 else bg
    else:
        bg = torch.as_tensor(bg_np, dtype=dt)
    bg = bg.reshape(-1, 3)
    opacities = opacities.reshape(-1)

    ntx = (width + tile - 1) // tile
    nty = (height + tile - 1) // tile
    rgb_parts, T_parts, D_parts, pix_parts = [], [], [], []
    max_elems = 0
    for t in range(ntx * nty):
        y0, x0 = (t // ntx) * tile, (t % ntx) * tile
        ys = np.arange(y0, min(y0 + tile, height))
        xs = np.arange(x0, min(x0 + tile, width))
        gy, gx = np.meshgrid(ys, xs, indexing="ij")
        pix = (gy * width + gx).reshape(-1)
        pix_parts.append(pix)
        s = offsets[t]
        g = ids[s : s + n_used[t]]
        bg_t = bg[torch.from_numpy(pix)]
        if len(g) == 0:
            rgb_parts.append(bg_t)
            T_parts.append(torch.ones(len(pix), dtype=dt))
            D_parts.append(torch.zeros(len(pix), dtype=dt))
            continue
        max_elems = max(max_elems, len(pix) * len(g))
        # the footprint test, taken on the detached centres exactly as the Numba kernel does
        r = radius[g]
        foot = (np.abs(gx.reshape(-1, 1) - m2[g, 0]) <= r) & (
            np.abs(gy.reshape(-1, 1) - m2[g, 1]) <= r
        )
        gi = torch.from_numpy(g)
        args = (
            torch.as_tensor(gx.reshape(-1), dtype=dt), torch.as_tensor(gy.reshape(-1), dtype=dt), bg_t,
            mean2d[gi], conic[gi], depth[gi], opacities[gi], colors[gi], torch.from_numpy(foot),
        )  # fmt: skip
        out = (
            _checkpoint(_tile_composite, *args, use_reentrant=False)
            if checkpoint
            else _tile_composite(*args)
        )
        rgb_parts.append(out[0])
        T_parts.append(out[1])
        D_parts.append(out[2])
    inv = torch.from_numpy(np.argsort(np.concatenate(pix_parts)))
    rgb = torch.cat(rgb_parts)[inv].reshape(height, width, 3)
    T = torch.cat(T_parts)[inv].reshape(height, width)
    D = torch.cat(D_parts)[inv].reshape(height, width)
    acc = 1.0 - T
    dep = torch.where(acc > 1e-12, D / acc.clamp_min(1e-12), torch.zeros_like(D))
    if stats is not None:
        stats["max_tile_elements"] = max_elems
        stats["n_visible"] = int(order.shape[0])
    return rgb, acc, dep


def rasterize_dense_torch(
    means, scales, quats, opacities, colors, viewmat, intr, width: int, height: int,
    background=(0.0, 0.0, 0.0), near: float = 0.01, far: float = 1e4, chunk: int = 256,
):  # fmt: skip
    """Plain vectorised rasterizer: the same math, every pixel against chunks of Gaussians.

    No tiles and no Numba: culling, the footprint radius and the depth order are computed with
    torch ops. Memory is (chunk x H x W) per step.
    """
    dt = means.dtype
    viewmat_t = _as_tensor(np.asarray(viewmat, dtype=np.float64), means)
    mean2d, conic, depth, cov = project_torch(means, scales, quats, viewmat_t, intr, width, height)
    with torch.no_grad():
        a, b, c = cov.unbind(-1)
        det = a * c - b * b
        mid = 0.5 * (a + c)
        lam = mid + torch.sqrt(torch.clamp(mid * mid - det, min=0.1))
        radius = torch.ceil(SIGMA_CUT * torch.sqrt(lam))
        mu, mv = mean2d[:, 0], mean2d[:, 1]
        vis = (depth > near) & (depth <= far) & (det > 0)
        vis &= (
            (mu + radius >= 0)
            & (mu - radius <= width - 1)
            & (mv + radius >= 0)
            & (mv - radius <= height - 1)
        )
        idx = torch.nonzero(vis).reshape(-1)
        idx = idx[torch.argsort(depth[idx], stable=True)]
    gy, gx = torch.meshgrid(
        torch.arange(height, dtype=dt), torch.arange(width, dtype=dt), indexing="ij"
    )
    px, py = gx.reshape(-1), gy.reshape(-1)
    bg = torch.as_tensor(background_image(background, width, height), dtype=dt).reshape(-1, 3)
    T = torch.ones(width * height, dtype=dt)
    dead = torch.zeros(width * height, dtype=torch.bool)
    C = torch.zeros(width * height, 3, dtype=dt)
    D = torch.zeros(width * height, dtype=dt)
    opacities = opacities.reshape(-1)
    for s in range(0, len(idx), chunk):
        g = idx[s : s + chunk]
        dx = px[None, :] - mean2d[g, 0:1]
        dy = py[None, :] - mean2d[g, 1:2]
        cn = conic[g]
        power = -0.5 * (cn[:, 0:1] * dx * dx + cn[:, 2:3] * dy * dy) - cn[:, 1:2] * dx * dy
        alpha = torch.clamp(opacities[g, None] * torch.exp(power), max=ALPHA_MAX)
        r = radius[g, None]
        keep = (
            (dx.abs() <= r) & (dy.abs() <= r) & (power <= 0) & (alpha >= ALPHA_MIN) & ~dead[None, :]
        )
        alpha = torch.where(keep, alpha, torch.zeros_like(alpha))
        T_incl = T[None, :] * torch.cumprod(1.0 - alpha, dim=0)
        alive = (T_incl >= T_MIN).detach()
        T_excl = torch.cat([T[None, :], T_incl[:-1]], dim=0)
        w = torch.where(alive, alpha * T_excl, torch.zeros_like(alpha))
        C = C + w.T @ colors[g]
        D = D + w.T @ depth[g]
        T = T * torch.where(alive, 1.0 - alpha, torch.ones_like(alpha)).prod(dim=0)
        dead = dead | ~alive[-1]
    rgb = (C + T[:, None] * bg).reshape(height, width, 3)
    acc = (1.0 - T).reshape(height, width)
    D = D.reshape(height, width)
    dep = torch.where(acc > 1e-12, D / acc.clamp_min(1e-12), torch.zeros_like(D))
    return rgb, acc, dep
