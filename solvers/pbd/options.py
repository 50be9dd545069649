"""Validated options of the PBD fluid solver: material, effects, presets, domain.

Each option class checks its own fields in `__post_init__` and raises `ConfigError` naming
the field, the value and what would fix it. Every effect of the paper is off (zero) unless
a scene asks for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from solvers.errors import ConfigError


def _finite(
    owner: str,
    name: str,
    value: float,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{owner}.{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ConfigError(f"{owner}.{name} must be finite, got {value!r}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        cmp = ">" if lo_open else ">="
        raise ConfigError(f"{owner}.{name} must be {cmp} {lo}, got {v}")
    if hi is not None and v > hi:
        raise ConfigError(f"{owner}.{name} must be <= {hi}, got {v}")
    return v


def _vec3(owner: str, name: str, value) -> tuple[float, float, float]:
    a = np.asarray(value, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ConfigError(f"{owner}.{name} must be 3 finite numbers, got {value!r}")
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class FluidMaterial:
    """The fluid itself.

    rest_density: rho_0 in kg/m^3 (water: 1000).
    viscosity: XSPH viscosity coefficient c (dimensionless, 0..1; Macklin & Mueller use 0.01).
    vorticity: vorticity-confinement strength epsilon (m/s per (1/s) of vorticity; 0 = off).
    mu_bounce: domain-wall bounce: the normal velocity is reflected as -mu_bounce * v_n (0..1).
    tensile_k: s_corr strength, as the fraction of a unit density error that a neighbour at
        distance delta_q produces (0 = off); tensile_n and tensile_dq (fraction of h) as in the paper.
    """

    rest_density: float = 1000.0
    viscosity: float = 0.01
    vorticity: float = 0.0
    mu_bounce: float = 0.0
    tensile_k: float = 0.05
    tensile_n: int = 4
    tensile_dq: float = 0.2

    def __post_init__(self) -> None:
        o = "FluidMaterial"
        _finite(o, "rest_density", self.rest_density, lo=0.0, lo_open=True)
        _finite(o, "viscosity", self.viscosity, lo=0.0, hi=1.0)
        _finite(o, "vorticity", self.vorticity, lo=0.0)
        _finite(o, "mu_bounce", self.mu_bounce, lo=0.0, hi=1.0)
        _finite(o, "tensile_k", self.tensile_k, lo=0.0, hi=1.0)
        if int(self.tensile_n) != self.tensile_n or not 1 <= self.tensile_n <= 8:
            raise ConfigError(
                f"FluidMaterial.tensile_n must be an integer in 1..8, got {self.tensile_n!r}"
            )
        _finite(o, "tensile_dq", self.tensile_dq, lo=0.0, hi=0.9, lo_open=True)


@dataclass(frozen=True)
class FluidEffects:
    """The paper's extra forces (accelerations, per unit mass). All zero = off by default.

    cohesion: alpha_cohesion in 1/(m s^2): a_i = alpha (x_c - x_i) |x_c - x_i|, x_c = centre of mass.
    surface_tension: alpha_surface in 1/s^2: a_i = alpha (x_local - x_i), x_local the w_ij-weighted
        centre of the neighbours within the kernel radius, w_ij = 1 / (1 + r_ij / r_particle).
    turbulence: alpha_turbulence in m/s^2: a_i = alpha (sin w_y y, cos w_z z, sin w_x x),
        with turbulence_omega = (w_x, w_y, w_z) in rad/m.
    flow: alpha_flow in m/s^2 along flow_direction (normalised here).
    noise: alpha_noise in m/s^2: a_i = alpha N(0, I), drawn per substep from noise_seed.
    """

    cohesion: float = 0.0
    surface_tension: float = 0.0
    turbulence: float = 0.0
    turbulence_omega: tuple[float, float, float] = (2 * math.pi, 2 * math.pi, 2 * math.pi)
    flow: float = 0.0
    flow_direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    noise: float = 0.0
    noise_seed: int = 0

    def __post_init__(self) -> None:
        o = "FluidEffects"
        _finite(o, "cohesion", self.cohesion, lo=0.0)
        _finite(o, "surface_tension", self.surface_tension, lo=0.0)
        _finite(o, "turbulence", self.turbulence, lo=0.0)
        object.__setattr__(
            self, "turbulence_omega", _vec3(o, "turbulence_omega", self.turbulence_omega)
        )
        _finite(o, "flow", self.flow, lo=0.0)
        d = np.array(_vec3(o, "flow_direction", self.flow_direction))
        nrm = float(np.linalg.norm(d))
        if self.flow > 0 and nrm == 0.0:
            raise ConfigError("FluidEffects.flow_direction must be non-zero when flow > 0")
        if nrm > 0:
            object.__setattr__(self, "flow_direction", tuple(float(c) for c in d / nrm))
        _finite(o, "noise", self.noise, lo=0.0)
        if int(self.noise_seed) != self.noise_seed or self.noise_seed < 0:
            raise ConfigError(
                f"FluidEffects.noise_seed must be a non-negative integer, got {self.noise_seed!r}"
            )

    @property
    def active(self) -> list[str]:
        """Names of the effects a scene asked for."""
        return [
            n
            for n in ("cohesion", "surface_tension", "turbulence", "flow", "noise")
            if getattr(self, n) > 0
        ]


@dataclass(frozen=True)
class Preset:
    """Speed/accuracy trade: resolution, solver iterations and the substep policy.

    particle_radius: r in m; the rest lattice spacing is 2r and the kernel radius
        h = h_factor * r (the paper's r_search = 3 r; 4 r = two spacings is Macklin & Mueller's).
    iterations: density-constraint iterations per substep.
    max_dt: the largest substep in s; the substeps per frame are the larger of frame_dt / max_dt
        and the CFL count, capped at max_substeps.
    cfl: the largest travel per substep, as a fraction of the particle spacing 2r.
    relaxation: the constraint-force-mixing epsilon, as a fraction of the rest lattice's
        sum of |grad C|^2 (smaller = stiffer per iteration).
    max_particles: the particle budget; plan() refuses scenes beyond it.
    """

    name: str
    particle_radius: float
    iterations: int
    max_dt: float
    max_substeps: int
    cfl: float = 0.4
    h_factor: float = 4.0
    relaxation: float = 0.1
    max_particles: int = 2_000_000
    max_cells: int = 64_000_000

    def __post_init__(self) -> None:
        o = f"Preset[{self.name}]"
        _finite(o, "particle_radius", self.particle_radius, lo=0.0, lo_open=True)
        if int(self.iterations) != self.iterations or not 1 <= self.iterations <= 1000:
            raise ConfigError(
                f"{o}.iterations must be an integer in 1..1000, got {self.iterations!r}"
            )
        _finite(o, "max_dt", self.max_dt, lo=0.0, lo_open=True)
        if int(self.max_substeps) != self.max_substeps or self.max_substeps < 1:
            raise ConfigError(
                f"{o}.max_substeps must be a positive integer, got {self.max_substeps!r}"
            )
        _finite(o, "cfl", self.cfl, lo=0.0, hi=2.0, lo_open=True)
        _finite(o, "h_factor", self.h_factor, lo=2.5, hi=8.0)
        _finite(o, "relaxation", self.relaxation, lo=0.0, hi=10.0)
        if self.max_particles < 1:
            raise ConfigError(f"{o}.max_particles must be >= 1, got {self.max_particles!r}")

    @property
    def spacing(self) -> float:
        return 2.0 * self.particle_radius

    @property
    def h(self) -> float:
        return self.h_factor * self.particle_radius

    def with_(self, **changes) -> Preset:
        """A copy with some fields changed (validated again)."""
        d = {f: getattr(self, f) for f in self.__dataclass_fields__}
        d.update(changes)
        return Preset(**d)


PRESETS: dict[str, Preset] = {
    "draft": Preset(
        "draft",
        particle_radius=0.02,
        iterations=2,
        max_dt=1 / 60,
        max_substeps=16,
        h_factor=3.0,
        max_particles=200_000,
    ),
    "standard": Preset(
        "standard",
        particle_radius=0.01,
        iterations=4,
        max_dt=1 / 240,
        max_substeps=128,
        relaxation=0.01,
        max_particles=1_000_000,
    ),
    "high": Preset(
        "high",
        particle_radius=0.005,
        iterations=8,
        max_dt=1 / 480,
        max_substeps=512,
        relaxation=0.01,
        max_particles=4_000_000,
    ),
}


def get_preset(preset: str | Preset, **overrides) -> Preset:
    """A preset by name (draft, standard, high) or instance, with optional field overrides."""
    if isinstance(preset, Preset):
        p = preset
    else:
        if preset not in PRESETS:
            raise ConfigError(
                f"preset must be one of {sorted(PRESETS)} or a Preset, got {preset!r}"
            )
        p = PRESETS[preset]
    overrides = {k: v for k, v in overrides.items() if v is not None}
    return p.with_(**overrides) if overrides else p


@dataclass(frozen=True)
class Domain:
    """An axis-aligned box the fluid may not leave (particles are clamped into it)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self) -> None:
        lo = _vec3("Domain", "lo", self.lo)
        hi = _vec3("Domain", "hi", self.hi)
        if any(h <= l for l, h in zip(lo, hi)):
            raise ConfigError(f"Domain.hi must exceed Domain.lo on every axis, got lo={lo} hi={hi}")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def intersect(self, other: Domain) -> Domain:
        lo = tuple(max(a, b) for a, b in zip(self.lo, other.lo))
        hi = tuple(min(a, b) for a, b in zip(self.hi, other.hi))
        return Domain(lo, hi)


@dataclass
class Diagnostics:
    """Per-frame numbers a caller can log or store."""

    frame: int
    time: float
    n_particles: int
    substeps: int
    iterations: int
    density_error_mean: float
    density_error_max: float
    max_speed: float
    speed_clamped: int = 0
    emitted: int = 0
    neighbours_mean: float = 0.0
    extra: dict = field(default_factory=dict)
