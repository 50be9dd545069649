"""Gaussians that follow the simulation (PhysGaussian-style kinematics).

Each Gaussian carries its rest covariance Sigma_0. Under the local deformation gradient F
its covariance is Sigma_t = F Sigma_0 F^T and its rotation is R from the polar
decomposition F = R S (for rotating the view-dependent colour).

When there are fewer simulation particles than Gaussians, ``GaussianFollower`` binds each
Gaussian to its k nearest particles at rest and moves it with their interpolated affine
motion: x_g = sum_i w_i (x_i + F_i (X_g - X_i)), F_g = sum_i w_i F_i.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..errors import ConfigError


def deform_covariances(F: np.ndarray, sigma0: np.ndarray) -> np.ndarray:
    """Sigma_t = F Sigma_0 F^T for stacks F (N, 3, 3), Sigma_0 (N, 3, 3)."""
    F = np.asarray(F, float)
    S = np.asarray(sigma0, float)
    return np.einsum("nij,njk,nlk->nil", F, S, F)


def polar_rotation(F: np.ndarray) -> np.ndarray:
    """R of the polar decomposition F = R S (det R = +1), stacked (N, 3, 3)."""
    U, _, Vt = np.linalg.svd(np.asarray(F, float))
    R = U @ Vt
    neg = np.linalg.det(R) < 0
    if np.any(neg):
        U[neg, :, 2] *= -1.0
        R = U @ Vt
    return R


class GaussianFollower:
    """Bind Gaussians (rest means X_g) to simulation particles (rest positions X_p)."""

    def __init__(self, gauss_means0: np.ndarray, particles_x0: np.ndarray, k: int = 8) -> None:
        X_g = np.asarray(gauss_means0, float)
        X_p = np.asarray(particles_x0, float)
        if (
            X_g.ndim != 2
            or X_g.shape[1] != 3
            or X_p.ndim != 2
            or X_p.shape[1] != 3
            or len(X_p) == 0
        ):
            raise ConfigError(
                f"GaussianFollower: means {X_g.shape} and particles {X_p.shape} must be (G, 3) and (N >= 1, 3)"
            )
        k = int(min(k, len(X_p)))
        dist, idx = cKDTree(X_p).query(X_g, k=k)
        dist = dist.reshape(len(X_g), k)
        idx = idx.reshape(len(X_g), k)
        h = np.maximum(dist[:, -1:], 1e-12)
        w = np.maximum(1.0 - (dist / (1.01 * h)) ** 2, 0.0) ** 2 + 1e-12  # smooth, compact
        self.weights = w / w.sum(axis=1, keepdims=True)
        self.index = idx
        self.offset = X_g[:, None, :] - X_p[idx]  # (G, k, 3)

    def follow(self, x: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Current (means (G, 3), F_g (G, 3, 3)) from particle positions x and F."""
        xi = np.asarray(x, float)[self.index]  # (G, k, 3)
        Fi = np.asarray(F, float)[self.index]  # (G, k, 3, 3)
        pos = xi + np.einsum("gkij,gkj->gki", Fi, self.offset)
        means = np.einsum("gk,gki->gi", self.weights, pos)
        Fg = np.einsum("gk,gkij->gij", self.weights, Fi)
        return means, Fg

    def covariances(
        self, x: np.ndarray, F: np.ndarray, sigma0: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(means, Sigma_t) of the Gaussians."""
        means, Fg = self.follow(x, F)
        return means, deform_covariances(Fg, sigma0)
