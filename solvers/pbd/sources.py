"""Where particles come from: fluid volumes (a box, a mesh, given points) and emitters."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from solvers.errors import ConfigError
from solvers.pbd.options import _finite, _vec3


def lattice_in_box(lo, hi, spacing: float) -> np.ndarray:
    """Cubic lattice points of `spacing` filling [lo, hi], half a spacing inside each face."""
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    n = np.floor((hi - lo) / spacing + 1e-9).astype(int)
    if np.any(n < 1):
        return np.zeros((0, 3))
    # centre the lattice in the box so the gap to each face is equal
    start = lo + 0.5 * ((hi - lo) - (n - 1) * spacing)
    axes = [start[d] + spacing * np.arange(n[d]) for d in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return np.ascontiguousarray(g)


@dataclass(frozen=True)
class FluidVolume:
    """An initial body of fluid. Build it with `box`, `mesh` or `points`."""

    kind: str
    lo: tuple[float, float, float] | None = None
    hi: tuple[float, float, float] | None = None
    mesh: object = None
    given: np.ndarray | None = None
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "fluid"

    @staticmethod
    def box(lo, hi, velocity=(0.0, 0.0, 0.0), name: str = "fluid") -> FluidVolume:
        lo = _vec3("FluidVolume.box", "lo", lo)
        hi = _vec3("FluidVolume.box", "hi", hi)
        if any(h <= l for l, h in zip(lo, hi)):
            raise ConfigError(
                f"FluidVolume.box {name!r}: hi must exceed lo on every axis, got lo={lo} hi={hi}"
            )
        return FluidVolume(
            "box", lo=lo, hi=hi, velocity=_vec3("FluidVolume", "velocity", velocity), name=name
        )

    @staticmethod
    def from_mesh(mesh, velocity=(0.0, 0.0, 0.0), name: str = "fluid") -> FluidVolume:
        """A watertight trimesh.Trimesh (or anything with .bounds and .contains)."""
        if not hasattr(mesh, "contains") or not hasattr(mesh, "bounds"):
            raise ConfigError(
                f"FluidVolume.from_mesh {name!r}: expected a trimesh.Trimesh, got {type(mesh).__name__}"
            )
        if getattr(mesh, "is_watertight", True) is False:
            raise ConfigError(
                f"FluidVolume.from_mesh {name!r}: the mesh is not watertight, so its inside is undefined;"
                " repair it (trimesh.repair.fill_holes) or use a box"
            )
        b = np.asarray(mesh.bounds, float)
        return FluidVolume(
            "mesh",
            lo=tuple(b[0]),
            hi=tuple(b[1]),
            mesh=mesh,
            velocity=_vec3("FluidVolume", "velocity", velocity),
            name=name,
        )

    @staticmethod
    def points(positions, velocity=(0.0, 0.0, 0.0), name: str = "fluid") -> FluidVolume:
        p = np.asarray(positions, float)
        if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
            raise ConfigError(
                f"FluidVolume.points {name!r}: positions must be finite (N, 3), got shape {p.shape}"
            )
        lo = tuple(p.min(0)) if len(p) else (0.0, 0.0, 0.0)
        hi = tuple(p.max(0)) if len(p) else (0.0, 0.0, 0.0)
        return FluidVolume(
            "points",
            lo=lo,
            hi=hi,
            given=p.copy(),
            velocity=_vec3("FluidVolume", "velocity", velocity),
            name=name,
        )

    def estimate_count(self, spacing: float) -> int:
        """An upper bound on len(sample(spacing)), computed without sampling."""
        if self.kind == "points":
            return len(self.given)
        n = np.floor((np.asarray(self.hi) - np.asarray(self.lo)) / spacing + 1e-9)
        return int(np.prod(np.maximum(n, 0)))

    def sample(self, spacing: float) -> np.ndarray:
        """Particle positions of this volume on a cubic lattice of `spacing`."""
        if self.kind == "points":
            return self.given.copy()
        pts = lattice_in_box(self.lo, self.hi, spacing)
        if self.kind == "mesh" and len(pts):
            pts = pts[np.asarray(self.mesh.contains(pts), bool)]
        return pts


@dataclass(frozen=True)
class Emitter:
    """A continuous source through a disk (a tap, pouring) or random drops in it (rain).

    center: disk centre (m); direction: the emission direction (normalised here);
    radius: disk radius (m); speed: emission speed (m/s) OR flow_rate: volume per second
    (m^3/s, a particle carries spacing^3 of fluid), give exactly one;
    start/stop: emission window (s); budget: the most particles it may emit;
    pattern: "lattice" emits whole disk layers (a steady jet), "random" seeded random
    positions in the disk (rain); rate for "random" comes from flow_rate or speed * disk area.
    """

    center: tuple[float, float, float]
    direction: tuple[float, float, float]
    radius: float
    speed: float | None = None
    flow_rate: float | None = None
    start: float = 0.0
    stop: float = math.inf
    budget: int = 100_000
    pattern: str = "lattice"
    seed: int = 0
    name: str = "emitter"

    def __post_init__(self) -> None:
        o = f"Emitter[{self.name}]"
        object.__setattr__(self, "center", _vec3(o, "center", self.center))
        d = np.array(_vec3(o, "direction", self.direction))
        n = float(np.linalg.norm(d))
        if n == 0:
            raise ConfigError(f"{o}.direction must be non-zero")
        object.__setattr__(self, "direction", tuple(float(c) for c in d / n))
        _finite(o, "radius", self.radius, lo=0.0, lo_open=True)
        if (self.speed is None) == (self.flow_rate is None):
            raise ConfigError(f"{o}: give exactly one of speed (m/s) or flow_rate (m^3/s)")
        if self.speed is not None:
            _finite(o, "speed", self.speed, lo=0.0, lo_open=True)
        if self.flow_rate is not None:
            _finite(o, "flow_rate", self.flow_rate, lo=0.0, lo_open=True)
        _finite(o, "start", self.start, lo=0.0)
        if not (self.stop > self.start):
            raise ConfigError(
                f"{o}.stop must be after start, got start={self.start} stop={self.stop}"
            )
        if int(self.budget) != self.budget or self.budget < 1:
            raise ConfigError(f"{o}.budget must be a positive integer, got {self.budget!r}")
        if self.pattern not in ("lattice", "random"):
            raise ConfigError(f"{o}.pattern must be 'lattice' or 'random', got {self.pattern!r}")


class EmitterState:
    """The running state of one emitter at a given particle spacing."""

    def __init__(self, em: Emitter, spacing: float) -> None:
        self.em = em
        self.d = spacing
        n = np.array(em.direction)
        a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = np.cross(n, a)
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        self.n, self.u, self.w = n, u, w
        k = int(math.floor(em.radius / spacing))
        ij = np.array([(i, j) for i in range(-k, k + 1) for j in range(-k, k + 1)], float).reshape(
            -1, 2
        )
        ij = ij[(ij**2).sum(1) * spacing**2 <= em.radius**2 + 1e-12]
        self.disk = ij  # lattice offsets of one layer, in spacing units
        self.m = len(ij)
        area = math.pi * em.radius**2
        if em.pattern == "lattice":
            if self.m == 0:
                raise ConfigError(
                    f"Emitter[{em.name}].radius {em.radius} is below one particle spacing {spacing};"
                    " enlarge it or use a finer preset"
                )
            layer_flow = self.m * spacing**2  # m^3 per metre of travel
            self.speed = em.speed if em.speed is not None else em.flow_rate / layer_flow
            self.rate = self.m * self.speed / spacing  # particles / s
        else:
            self.speed = em.speed if em.speed is not None else em.flow_rate / area
            q = em.flow_rate if em.flow_rate is not None else em.speed * area
            self.rate = q / spacing**3
        self.phase = (
            0.0  # travel since the last lattice layer (m), or fractional particles (random)
        )
        self.emitted = 0
        self.rng = np.random.default_rng(em.seed)

    @property
    def flow_rate(self) -> float:
        """Volume per second actually emitted (m^3/s)."""
        return self.rate * self.d**3

    def emit(self, t: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities of the particles born in [t, t + dt)."""
        em = self.em
        t0 = max(t, em.start)
        t1 = min(t + dt, em.stop)
        left = em.budget - self.emitted
        if t1 <= t0 or left <= 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        c = np.array(em.center)
        vel = self.speed * self.n
        if em.pattern == "lattice":
            self.phase += self.speed * (t1 - t0)
            layers = []
            while self.phase >= self.d:
                self.phase -= self.d
                # a layer born `phase` ago has travelled that far already
                layers.append(
                    c
                    + self.n * self.phase
                    + self.d * (self.disk[:, :1] * self.u + self.disk[:, 1:] * self.w)
                )
            pos = np.concatenate(layers) if layers else np.zeros((0, 3))
        else:
            self.phase += self.rate * (t1 - t0)
            k = int(self.phase)
            self.phase -= k
            rr = em.radius * np.sqrt(self.rng.random(k))
            th = 2 * math.pi * self.rng.random(k)
            back = self.speed * (t1 - t0) * self.rng.random(k)
            pos = (
                c
                + np.outer(rr * np.cos(th), self.u)
                + np.outer(rr * np.sin(th), self.w)
                + np.outer(back, self.n)
            )
        pos = pos[:left]
        self.emitted += len(pos)
        return pos, np.tile(vel, (len(pos), 1))
