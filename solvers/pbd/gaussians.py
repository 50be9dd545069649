"""Fluid particles as Gaussians for the splat renderer."""

from __future__ import annotations

import numpy as np

from solvers.errors import ConfigError


def fluid_gaussians(
    positions: np.ndarray,
    rho: np.ndarray,
    rho0: float,
    spacing: float,
    *,
    mode: str = "density",
    opacity: float = 0.9,
) -> dict[str, np.ndarray]:
    """means (N,3), scales (N,3) as standard deviations in m, rotations (N,4) wxyz, opacities (N,).

    A Gaussian of sigma = 0.75 spacing overlaps its neighbours (at one spacing the density of
    two neighbours sums to a near-flat profile), so a bulk of fluid renders as a continuum.
    In "density" mode thin regions (rho < rho0: the free surface, spray) get larger, fainter
    Gaussians so isolated droplets fade instead of reading as beads.
    """
    if mode not in ("preset", "density"):
        raise ConfigError(f"gaussians mode must be 'preset' or 'density', got {mode!r}")
    if not 0.0 < opacity <= 1.0:
        raise ConfigError(f"gaussians opacity must be in (0, 1], got {opacity!r}")
    n = len(positions)
    sigma = np.full(n, 0.75 * spacing)
    alpha = np.full(n, float(opacity))
    if mode == "density" and n:
        ratio = np.clip(rho / rho0, 0.05, 1.0)
        sigma = sigma * ratio ** (-1.0 / 3.0)
        sigma = np.minimum(sigma, 1.5 * spacing)
        alpha = opacity * np.clip(ratio, 0.1, 1.0) ** 1.5
    rot = np.zeros((n, 4))
    rot[:, 0] = 1.0
    return {
        "means": np.asarray(positions, float).copy(),
        "scales": np.repeat(sigma[:, None], 3, axis=1),
        "rotations": rot,
        "opacities": alpha,
    }
