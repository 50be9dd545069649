"""Mass, centre of mass and inertia tensor of a rigid body.

Three sources, which must agree for the same solid (tests/rigid/test_mass.py):
  * particles or Gaussians, as in the paper: I = sum_i m_i (|r_i|^2 1 - r_i r_i^T);
  * exact volume integrals of a watertight mesh (trimesh);
  * closed forms for the primitives.
The inertia is about the centre of mass, in the model frame's axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from solvers.errors import ConfigError


@dataclass(frozen=True)
class MassProperties:
    """mass (kg), com (3,) in the model frame, inertia (3, 3) about the com (kg m^2)."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    def __post_init__(self) -> None:
        com = np.asarray(self.com, dtype=np.float64).reshape(3)
        inertia = np.asarray(self.inertia, dtype=np.float64).reshape(3, 3)
        if not (np.isfinite(self.mass) and self.mass > 0):
            raise ConfigError(f"mass must be finite and > 0, got {self.mass}")
        if not (np.isfinite(com).all() and np.isfinite(inertia).all()):
            raise ConfigError("com and inertia must be finite")
        if not np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-12 * abs(inertia).max()):
            raise ConfigError(f"inertia must be symmetric, got {inertia.tolist()}")
        ev = np.linalg.eigvalsh(inertia)
        tol = 1e-9 * max(ev.max(), 1e-300)
        # principal moments of a real body obey the triangle inequality
        if ev.min() <= 0 or ev[0] + ev[1] < ev[2] - tol:
            raise ConfigError(
                f"inertia {inertia.tolist()} is not that of a physical body "
                f"(principal moments {ev.tolist()} must be > 0 and satisfy I1 + I2 >= I3)"
            )
        object.__setattr__(self, "mass", float(self.mass))
        object.__setattr__(self, "com", com)
        object.__setattr__(self, "inertia", 0.5 * (inertia + inertia.T))

    def scaled_to_mass(self, mass: float) -> MassProperties:
        s = mass / self.mass
        return MassProperties(mass, self.com, self.inertia * s)


def _density_or_mass(volume: float, density: float | None, mass: float | None) -> float:
    if (density is None) == (mass is None):
        raise ConfigError("give exactly one of density (kg/m^3) or mass (kg)")
    if mass is not None:
        if not (np.isfinite(mass) and mass > 0):
            raise ConfigError(f"mass must be > 0, got {mass}")
        return float(mass)
    if not (np.isfinite(density) and density > 0):
        raise ConfigError(f"density must be > 0, got {density}")
    return float(density) * volume


def mass_from_particles(points, masses) -> MassProperties:
    """The paper's particle sums: com = sum m r / M, I = sum m (|r|^2 1 - r r^T)."""
    return MassProperties(*_particle_sums(points, masses))


def _particle_sums(points, masses):
    x = np.asarray(points, dtype=np.float64)
    m = np.broadcast_to(np.asarray(masses, dtype=np.float64), x.shape[:1])
    if x.ndim != 2 or x.shape[1] != 3 or x.shape[0] < 1:
        raise ConfigError(f"points must be (P, 3), got shape {x.shape}")
    if not (np.isfinite(x).all() and np.isfinite(m).all() and (m >= 0).all() and m.sum() > 0):
        raise ConfigError("particle positions must be finite and masses >= 0 with a positive sum")
    M = float(m.sum())
    com = (m[:, None] * x).sum(0) / M
    r = x - com
    r2 = (r * r).sum(1)
    inertia = np.eye(3) * float((m * r2).sum()) - np.einsum("p,pi,pj->ij", m, r, r)
    return M, com, inertia


def mass_from_gaussians(means, covariances, masses) -> MassProperties:
    """Particle sums plus each Gaussian's own spread: a Gaussian of covariance Sigma has
    second moment m Sigma about its mean, so it adds m (tr(Sigma) 1 - Sigma)."""
    M, com, inertia = _particle_sums(means, masses)
    cov = np.asarray(covariances, dtype=np.float64)
    x = np.asarray(means, dtype=np.float64)
    if cov.shape != (x.shape[0], 3, 3):
        raise ConfigError(f"covariances must be (P, 3, 3), got {cov.shape}")
    m = np.broadcast_to(np.asarray(masses, dtype=np.float64), x.shape[:1])
    tr = np.trace(cov, axis1=1, axis2=2)
    own = np.eye(3) * float((m * tr).sum()) - np.einsum("p,pij->ij", m, cov)
    return MassProperties(M, com, inertia + own)


def gaussian_covariances(scales, rotations) -> np.ndarray:
    """Covariances R diag(s^2) R^T of 3D Gaussian splats from scales (P, 3) and unit
    quaternions (P, 4, wxyz), the usual splat parameters."""
    s = np.asarray(scales, dtype=np.float64)
    q = np.asarray(rotations, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != 3 or q.shape != (s.shape[0], 4):
        raise ConfigError(
            f"scales must be (P, 3) and rotations (P, 4); got {s.shape} and {q.shape}"
        )
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    R = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        1,
    )
    return np.einsum("pij,pj,pkj->pik", R, s * s, R)


def mass_from_mesh(mesh, density: float | None = None, mass: float | None = None) -> MassProperties:
    """Exact volume integrals of a watertight trimesh.Trimesh (trimesh.mass_properties)."""
    if not getattr(mesh, "is_watertight", False):
        raise ConfigError(
            "mesh is not watertight, so its volume is undefined; repair it "
            "(trimesh.repair.fill_holes) or give particles instead"
        )
    vol = float(mesh.volume)
    if not vol > 0:
        raise ConfigError(f"mesh volume is {vol}; fix the face winding (mesh.fix_normals())")
    M = _density_or_mass(vol, density, mass)
    props = mesh.mass_properties  # unit density
    return MassProperties(M, props["center_mass"], np.asarray(props["inertia"]) * (M / vol))


def mass_sphere(r: float, density=None, mass=None) -> MassProperties:
    M = _density_or_mass(4.0 / 3.0 * math.pi * r**3, density, mass)
    return MassProperties(M, np.zeros(3), np.eye(3) * 0.4 * M * r * r)


def mass_box(half, density=None, mass=None) -> MassProperties:
    hx, hy, hz = (float(v) for v in half)
    M = _density_or_mass(8.0 * hx * hy * hz, density, mass)
    d = M / 3.0 * np.array([hy * hy + hz * hz, hx * hx + hz * hz, hx * hx + hy * hy])
    return MassProperties(M, np.zeros(3), np.diag(d))


def mass_cylinder(r: float, height: float, density=None, mass=None) -> MassProperties:
    M = _density_or_mass(math.pi * r * r * height, density, mass)
    ix = M * (3 * r * r + height * height) / 12.0
    return MassProperties(M, np.zeros(3), np.diag([ix, 0.5 * M * r * r, ix]))


def mass_capsule(r: float, height: float, density=None, mass=None) -> MassProperties:
    vc = math.pi * r * r * height
    vs = 4.0 / 3.0 * math.pi * r**3
    M = _density_or_mass(vc + vs, density, mass)
    mc = M * vc / (vc + vs)
    ms = M * vs / (vc + vs)
    iy = mc * r * r / 2 + ms * 0.4 * r * r
    ix = mc * (height * height / 12 + r * r / 4) + ms * (
        0.4 * r * r + height * height / 4 + 3 * height * r / 8
    )
    return MassProperties(M, np.zeros(3), np.diag([ix, iy, ix]))


def agreement(a: MassProperties, b: MassProperties) -> dict[str, float]:
    """Relative differences: mass, com (over the inertia's length scale), inertia (Frobenius)."""
    scale = math.sqrt(np.trace(a.inertia) / a.mass)
    return {
        "mass": abs(a.mass - b.mass) / a.mass,
        "com": float(np.linalg.norm(a.com - b.com)) / scale,
        "inertia": float(np.linalg.norm(a.inertia - b.inertia) / np.linalg.norm(a.inertia)),
    }
