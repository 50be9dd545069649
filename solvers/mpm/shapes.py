"""Where an object's particles come from: primitives, a mesh volume, Gaussians, or given points.

Every shape answers ``bounds()`` (lo, hi), ``min_extent()`` (sets dx with the preset) and
``fill(spacing) -> (x (N, 3), vol (N,))``: particles on a regular lattice of the given
spacing, cell-centred, each carrying the volume spacing^3 (or the given volumes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy import ndimage

from ..errors import ConfigError


def _lattice(lo: np.ndarray, hi: np.ndarray, spacing: float) -> np.ndarray:
    n = np.maximum(np.floor((hi - lo) / spacing + 1e-9).astype(int), 0)
    if np.any(n == 0):
        return np.zeros((0, 3))
    axes = [
        lo[a] + (0.5 + np.arange(n[a])) * spacing + 0.5 * ((hi[a] - lo[a]) - n[a] * spacing)
        for a in range(3)
    ]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)


@dataclass(frozen=True)
class Box:
    lo: tuple
    hi: tuple

    def bounds(self):
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        if np.any(hi <= lo):
            raise ConfigError(f"Box: hi={tuple(hi)} must exceed lo={tuple(lo)} on every axis")
        return lo, hi

    def min_extent(self) -> float:
        lo, hi = self.bounds()
        return float(np.min(hi - lo))

    def fill(self, spacing: float):
        lo, hi = self.bounds()
        x = _lattice(lo, hi, spacing)
        return x, np.full(len(x), spacing**3)


@dataclass(frozen=True)
class Sphere:
    center: tuple
    radius: float

    def bounds(self):
        if not self.radius > 0:
            raise ConfigError(f"Sphere: radius={self.radius!r} must be > 0")
        c = np.asarray(self.center, float)
        return c - self.radius, c + self.radius

    def min_extent(self) -> float:
        return 2.0 * float(self.radius)

    def fill(self, spacing: float):
        lo, hi = self.bounds()
        x = _lattice(lo, hi, spacing)
        x = x[np.sum((x - np.asarray(self.center, float)) ** 2, axis=1) <= self.radius**2]
        return x, np.full(len(x), spacing**3)


@dataclass(frozen=True)
class Cylinder:
    """Axis along y: center of the base disc's middle, radius, height."""

    center: tuple
    radius: float
    height: float

    def bounds(self):
        if not (self.radius > 0 and self.height > 0):
            raise ConfigError(
                f"Cylinder: radius={self.radius!r} and height={self.height!r} must be > 0"
            )
        c = np.asarray(self.center, float)
        r, h = self.radius, self.height
        return c - np.array([r, 0.5 * h, r]), c + np.array([r, 0.5 * h, r])

    def min_extent(self) -> float:
        return float(min(2 * self.radius, self.height))

    def fill(self, spacing: float):
        lo, hi = self.bounds()
        x = _lattice(lo, hi, spacing)
        c = np.asarray(self.center, float)
        x = x[(x[:, 0] - c[0]) ** 2 + (x[:, 2] - c[2]) ** 2 <= self.radius**2]
        return x, np.full(len(x), spacing**3)


@dataclass(frozen=True)
class MeshShape:
    """The volume of a closed (watertight) trimesh mesh."""

    mesh: object

    def bounds(self):
        b = np.asarray(self.mesh.bounds, float)
        return b[0], b[1]

    def min_extent(self) -> float:
        lo, hi = self.bounds()
        return float(np.min(hi - lo))

    def fill(self, spacing: float):
        if not getattr(self.mesh, "is_watertight", True):
            raise ConfigError(
                "MeshShape: the mesh is not watertight, so its inside is undefined "
                "(repair it, e.g. trimesh.repair.fill_holes, or use GaussianShape)"
            )
        lo, hi = self.bounds()
        x = _lattice(lo, hi, spacing)
        if len(x):
            x = x[self.mesh.contains(x)]
        return x, np.full(len(x), spacing**3)


@njit(cache=True, nogil=True)
def _splat_density(means, inv_covs, opac, radii, origin, spacing, dens):
    nx, ny, nz = dens.shape
    for g in range(means.shape[0]):
        r = radii[g]
        lo0 = max(int(math.floor((means[g, 0] - r - origin[0]) / spacing)), 0)
        lo1 = max(int(math.floor((means[g, 1] - r - origin[1]) / spacing)), 0)
        lo2 = max(int(math.floor((means[g, 2] - r - origin[2]) / spacing)), 0)
        hi0 = min(int(math.ceil((means[g, 0] + r - origin[0]) / spacing)), nx - 1)
        hi1 = min(int(math.ceil((means[g, 1] + r - origin[1]) / spacing)), ny - 1)
        hi2 = min(int(math.ceil((means[g, 2] + r - origin[2]) / spacing)), nz - 1)
        A = inv_covs[g]
        for i in range(lo0, hi0 + 1):
            d0 = origin[0] + (i + 0.5) * spacing - means[g, 0]
            for j in range(lo1, hi1 + 1):
                d1 = origin[1] + (j + 0.5) * spacing - means[g, 1]
                for k in range(lo2, hi2 + 1):
                    d2 = origin[2] + (k + 0.5) * spacing - means[g, 2]
                    q = (
                        A[0, 0] * d0 * d0
                        + A[1, 1] * d1 * d1
                        + A[2, 2] * d2 * d2
                        + 2.0 * (A[0, 1] * d0 * d1 + A[0, 2] * d0 * d2 + A[1, 2] * d1 * d2)
                    )
                    if q < 18.0:  # 6 sigma^2
                        dens[i, j, k] += opac[g] * math.exp(-0.5 * q)


@dataclass(frozen=True)
class GaussianShape:
    """Interior filling from 3D Gaussians (means (G, 3), covariances (G, 3, 3), opacities (G,)).

    The opacity-weighted density is splatted on the particle lattice, thresholded, and the
    enclosed voids are filled (a splat object is a shell of Gaussians). Each Gaussian's
    kernel radius is min(3 sigma_max, max_radius_cells * spacing), and covariances are
    regularised by (min_sigma_cells * spacing)^2, so degenerate or huge Gaussians cost at
    most (2 max_radius_cells + 1)^3 cells each: filling cannot hang.
    """

    means: np.ndarray
    covariances: np.ndarray
    opacities: np.ndarray | None = None
    threshold: float = 0.5
    max_radius_cells: int = 4
    min_sigma_cells: float = 0.25
    fill_voids: bool = True
    extra: dict = field(default_factory=dict)

    def _arrays(self):
        m = np.asarray(self.means, float)
        c = np.asarray(self.covariances, float)
        if m.ndim != 2 or m.shape[1] != 3 or c.shape != (len(m), 3, 3):
            raise ConfigError(
                f"GaussianShape: means {m.shape} must be (G, 3) and covariances {c.shape} (G, 3, 3)"
            )
        if len(m) == 0:
            raise ConfigError("GaussianShape: no Gaussians")
        if not (np.all(np.isfinite(m)) and np.all(np.isfinite(c))):
            raise ConfigError("GaussianShape: means/covariances contain NaN or inf")
        o = (
            np.ones(len(m))
            if self.opacities is None
            else np.asarray(self.opacities, float).reshape(-1)
        )
        return m, c, o

    def bounds(self):
        m, _, _ = self._arrays()
        return m.min(axis=0), m.max(axis=0)

    def min_extent(self) -> float:
        lo, hi = self.bounds()
        return float(np.min(hi - lo))

    def density_grid(self, spacing: float):
        m, c, o = self._arrays()
        lo, hi = self.bounds()
        pad = self.max_radius_cells * spacing
        origin = lo - pad
        shape = np.ceil((hi - lo + 2 * pad) / spacing).astype(int) + 1
        cs = 0.5 * (c + np.transpose(c, (0, 2, 1)))
        cs = cs + np.eye(3) * (self.min_sigma_cells * spacing) ** 2
        inv = np.linalg.inv(cs)
        sig_max = np.sqrt(np.linalg.eigvalsh(cs)[:, -1])
        radii = np.minimum(3.0 * sig_max, self.max_radius_cells * spacing)
        dens = np.zeros(tuple(shape))
        _splat_density(m, inv, o, radii, origin, spacing, dens)
        return dens, origin

    def fill(self, spacing: float):
        dens, origin = self.density_grid(spacing)
        occ = dens > self.threshold
        if self.fill_voids:
            occ = ndimage.binary_fill_holes(occ)
        idx = np.argwhere(occ)
        x = origin + (idx + 0.5) * spacing
        return x, np.full(len(x), spacing**3)


@dataclass(frozen=True)
class ParticleShape:
    """Particles given directly (x (N, 3), optional volumes (N,); default spacing^3)."""

    x: np.ndarray
    volumes: np.ndarray | None = None
    extent: float | None = None

    def bounds(self):
        x = np.asarray(self.x, float)
        if x.ndim != 2 or x.shape[1] != 3 or len(x) == 0:
            raise ConfigError(f"ParticleShape: x has shape {x.shape}, expected (N >= 1, 3)")
        return x.min(axis=0), x.max(axis=0)

    def min_extent(self) -> float:
        if self.extent is not None:
            return float(self.extent)
        lo, hi = self.bounds()
        e = np.max(hi - lo)
        if e <= 0:
            raise ConfigError("ParticleShape: a single point has no extent; pass extent= (m)")
        return float(np.min(np.where(hi - lo > 0, hi - lo, e)))

    def fill(self, spacing: float):
        x = np.asarray(self.x, float).copy()
        vol = (
            np.full(len(x), spacing**3)
            if self.volumes is None
            else np.asarray(self.volumes, float).copy()
        )
        return x, vol
