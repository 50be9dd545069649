"""The PBF solver object: plan, allocate, step (substep / frame), report.

Arrays in, arrays out: positions and velocities are float64 (N, 3) numpy arrays in particle-id
order (ids are given at birth: the initial volumes first, then emitted particles in order).
Internally particles are re-sorted by grid cell every substep; `ids` maps them back.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from solvers.errors import ConfigError, InfeasibleSceneError, SimulationError
from solvers.pbd import kernels as K
from solvers.pbd.options import Diagnostics, Domain, FluidEffects, FluidMaterial, Preset, get_preset
from solvers.pbd.sources import Emitter, EmitterState, FluidVolume

# grid cells are h / CELL_REACH wide: a 5x5x5 scan of h/2 cells tests ~40% fewer candidates
# than a 3x3x3 scan of h cells
CELL_REACH = 2


@dataclass(frozen=True)
class Plan:
    """What a run will allocate and do, decided before any work."""

    n_initial: int
    n_max: int
    domain: Domain
    grid_dims: tuple[int, int, int]
    spacing: float
    h: float
    mass: float
    substeps_per_frame: int
    iterations: int
    memory_bytes: int

    @property
    def empty(self) -> bool:
        return self.n_max == 0


@dataclass
class Frame:
    """One output frame: arrays in particle-id order plus diagnostics."""

    index: int
    time: float
    positions: np.ndarray
    velocities: np.ndarray
    diagnostics: Diagnostics


@dataclass
class RunResult:
    """All frames of a run. positions[f] has diagnostics[f].n_particles rows (emitters grow it)."""

    positions: list[np.ndarray]
    velocities: list[np.ndarray]
    diagnostics: list[Diagnostics]
    fps: float

    def padded(self) -> tuple[np.ndarray, np.ndarray]:
        """(F, N_max, 3) arrays, NaN where a particle is not born yet."""
        n = max((len(p) for p in self.positions), default=0)
        P = np.full((len(self.positions), n, 3), np.nan)
        V = np.full_like(P, np.nan)
        for f, (p, v) in enumerate(zip(self.positions, self.velocities)):
            P[f, : len(p)] = p
            V[f, : len(v)] = v
        return P, V


def lattice_constants(spacing: float, h: float, rho0: float) -> tuple[float, float]:
    """Particle mass giving rho0 on the rest lattice, and that lattice's sum |grad_j C|^2."""
    k = int(math.ceil(h / spacing)) + 1
    o = np.arange(-k, k + 1) * spacing
    X, Y, Z = np.meshgrid(o, o, o, indexing="ij")
    r2 = (X**2 + Y**2 + Z**2).ravel()
    r2 = r2[r2 < h * h]
    w = np.array([K.poly6(float(q), h) for q in r2])
    mass = rho0 / w.sum()
    r = np.sqrt(r2[r2 > 0])
    g = np.array([K.spiky_grad_coeff(float(q), h) for q in r]) * mass / rho0
    return float(mass), float((g**2).sum())


class PBFSolver:
    """Position Based Fluids with the CP4D paper's extra effects.

    Construct (nothing is allocated), `plan(n_frames, fps)` (validates, raises
    InfeasibleSceneError), then `run`, `frames` or `substep`. See docs/pbd.md.
    """

    def __init__(
        self,
        volumes: Sequence[FluidVolume] = (),
        emitters: Sequence[Emitter] = (),
        material: FluidMaterial | None = None,
        effects: FluidEffects | None = None,
        preset: str | Preset = "standard",
        *,
        particle_radius: float | None = None,
        iterations: int | None = None,
        domain: Domain | None = None,
        colliders=None,
        pose_track=None,
        pose_fields: Sequence[int] | None = None,
        gravity=(0.0, -9.81, 0.0),
        overspeed: str = "clamp",
        name: str = "fluid",
    ) -> None:
        self.volumes = list(volumes)
        self.emitters = list(emitters)
        for v in self.volumes:
            if not isinstance(v, FluidVolume):
                raise ConfigError(
                    f"PBFSolver {name!r}: volumes must be FluidVolume, got {type(v).__name__}"
                )
        for e in self.emitters:
            if not isinstance(e, Emitter):
                raise ConfigError(
                    f"PBFSolver {name!r}: emitters must be Emitter, got {type(e).__name__}"
                )
        self.material = material or FluidMaterial()
        self.effects = effects or FluidEffects()
        self.preset = get_preset(preset, particle_radius=particle_radius, iterations=iterations)
        self.user_domain = domain
        self.colliders = colliders
        self.pose_track = pose_track
        self.pose_fields = pose_fields
        if pose_track is not None and colliders is None:
            raise ConfigError(
                f"PBFSolver {name!r}: a pose_track needs the colliders it moves (colliders=...)"
            )
        g = np.asarray(gravity, float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ConfigError(
                f"PBFSolver {name!r}: gravity must be 3 finite numbers, got {gravity!r}"
            )
        self.gravity = g
        if overspeed not in ("clamp", "error"):
            raise ConfigError(
                f"PBFSolver {name!r}: overspeed must be 'clamp' or 'error', got {overspeed!r}"
            )
        self.overspeed = overspeed
        self.name = name
        self._plan: Plan | None = None
        self._allocated = False
        self.t = 0.0
        self.frame_index = 0
        self.speed_clamped_total = 0

    # ------------------------------------------------------------------ planning
    def _initial_points(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.preset.spacing
        ps, vs = [], []
        for vol in self.volumes:
            p = vol.sample(d)
            if len(p) == 0:
                raise ConfigError(
                    f"FluidVolume {vol.name!r} holds no particle at spacing {d:g} m (preset {self.preset.name},"
                    f" particle_radius {self.preset.particle_radius:g}); enlarge it or use a finer preset"
                )
            ps.append(p)
            vs.append(np.tile(np.array(vol.velocity), (len(p), 1)))
        if not ps:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return np.concatenate(ps), np.concatenate(vs)

    def _reach_domain(self, p0: np.ndarray, v0: np.ndarray, duration: float, states) -> Domain:
        """The region the fluid can reach in `duration`, intersected with the user's domain."""
        pts = [p0] if len(p0) else []
        speeds = [float(np.linalg.norm(v0, axis=1).max())] if len(v0) else [0.0]
        for s in states:
            pts.append(np.array([s.em.center]))
            speeds.append(s.speed)
        allp = np.concatenate(pts)
        lo, hi = allp.min(0), allp.max(0)
        for st in states:
            lo = np.minimum(lo, np.array(st.em.center) - st.em.radius)
            hi = np.maximum(hi, np.array(st.em.center) + st.em.radius)
        g = float(np.linalg.norm(self.gravity))
        push = self.effects.flow + self.effects.turbulence + 3.0 * self.effects.noise
        # the drop available to gravity: down to the domain's far side along g (or free fall)
        if self.user_domain is not None and g > 0:
            ghat = self.gravity / g
            corners = (
                np.array(np.meshgrid(*zip(self.user_domain.lo, self.user_domain.hi)))
                .reshape(3, -1)
                .T
            )
            drop = max(0.0, float((corners @ ghat).max() - (allp @ ghat).min()))
        else:
            drop = math.inf
        v0 = max(speeds)
        T = duration
        # a particle can never outrun free motion (v0 T + a T^2 / 2), nor, inside a closed domain,
        # the speed of a full drop plus what the pushing effects add (energy bound)
        free = v0 * T + 0.5 * (g + push) * T * T
        bounded = (
            (v0 + math.sqrt(2.0 * g * drop) + push * T) * T if math.isfinite(drop) else math.inf
        )
        reach = min(free, bounded)
        pad = 2.0 * self.preset.h
        reach = reach + pad
        dom = Domain(tuple(lo - reach), tuple(hi + reach))
        if self.user_domain is not None:
            try:
                dom = dom.intersect(self.user_domain)
            except ConfigError:
                raise InfeasibleSceneError(
                    f"PBFSolver {self.name!r}: the fluid lies outside the domain {self.user_domain}"
                ) from None
        return dom

    def plan(self, n_frames: int, fps: float) -> Plan:
        """Validate the scene and size everything; raises InfeasibleSceneError before running."""
        if self._allocated:
            raise ConfigError(
                f"PBFSolver {self.name!r} already runs (t={self.t:g} s); plan() sizes a fresh run, so"
                " build a new PBFSolver for another one"
            )
        if int(n_frames) != n_frames or n_frames < 1:
            raise ConfigError(f"n_frames must be a positive integer, got {n_frames!r}")
        if not (fps > 0 and math.isfinite(fps)):
            raise ConfigError(f"fps must be positive, got {fps!r}")
        pr = self.preset
        d, h = pr.spacing, pr.h
        duration = (n_frames - 1) / fps
        est = sum(v.estimate_count(d) for v in self.volumes)
        if est > pr.max_particles:
            raise InfeasibleSceneError(
                f"PBFSolver {self.name!r}: the fluid volumes hold up to {est} particles at spacing {d:g} m,"
                f" beyond preset {pr.name!r}'s budget of {pr.max_particles}; use a coarser preset or a larger"
                " particle_radius"
            )
        p0, v0 = self._initial_points()
        states = [EmitterState(e, d) for e in self.emitters]
        n_emit = 0
        for s in states:
            window = max(0.0, min(s.em.stop, duration) - s.em.start)
            n_emit += int(min(s.em.budget, math.ceil(s.rate * window) + s.m + 1))
        n_max = len(p0) + n_emit
        self._p0, self._v0, self._states = p0, v0, states
        if n_max == 0:
            plan = Plan(
                0, 0, Domain((0, 0, 0), (1, 1, 1)), (0, 0, 0), d, h, 0.0, 0, pr.iterations, 0
            )
            self._plan = plan
            return plan
        if n_max > pr.max_particles:
            raise InfeasibleSceneError(
                f"PBFSolver {self.name!r}: {n_max} particles exceed preset {pr.name!r}'s budget of"
                f" {pr.max_particles}; use a coarser preset, a larger particle_radius or smaller emitter budgets"
            )
        dom = self._reach_domain(p0, v0, duration, states)
        lo, hi = np.array(dom.lo), np.array(dom.hi)
        if np.any(hi - lo < 2 * pr.particle_radius):
            raise InfeasibleSceneError(
                f"PBFSolver {self.name!r}: the domain {dom} is thinner than one particle"
            )
        if len(p0):
            inside = np.all(
                (p0 >= lo + pr.particle_radius - 1e-9) & (p0 <= hi - pr.particle_radius + 1e-9),
                axis=1,
            )
            if not inside.all():
                bad = int(np.flatnonzero(~inside)[0])
                raise InfeasibleSceneError(
                    f"PBFSolver {self.name!r}: initial particle {bad} at {p0[bad]} lies outside the domain {dom};"
                    " enlarge the domain or move the fluid volume"
                )
        dims = tuple(int(max(1, math.ceil(float(e) / (h / CELL_REACH)))) for e in (hi - lo))
        n_cells = dims[0] * dims[1] * dims[2]
        if n_cells > pr.max_cells:
            raise InfeasibleSceneError(
                f"PBFSolver {self.name!r}: the reachable region {dom} needs {n_cells} grid cells (limit"
                f" {pr.max_cells}); give a tighter Domain or a coarser preset"
            )
        frame_dt = 1.0 / fps
        n_sub = max(1, math.ceil(frame_dt / pr.max_dt - 1e-9))
        v_lim = self._v_limit(frame_dt / min(pr.max_substeps, max(n_sub, 1)))
        fastest = max(
            [float(np.linalg.norm(v0, axis=1).max()) if len(v0) else 0.0]
            + [s.speed for s in states]
        )
        if self.overspeed == "error":
            v_lim_best = self._v_limit(frame_dt / pr.max_substeps)
            if fastest > v_lim_best:
                raise InfeasibleSceneError(
                    f"PBFSolver {self.name!r}: a source injects {fastest:g} m/s but preset {pr.name!r} resolves at most"
                    f" {v_lim_best:.3g} m/s at {fps:g} fps ({pr.max_substeps} substeps); raise max_substeps, lower"
                    " the speed, or pass overspeed='clamp'"
                )
        del v_lim
        mass, _ = lattice_constants(d, h, self.material.rest_density)
        per_particle = 8 * 3 * 6 + 8 * 4 + 4 * 2 + 4 * 48
        mem = n_max * per_particle + 8 * (n_cells + 1) * 2
        plan = Plan(len(p0), n_max, dom, dims, d, h, mass, n_sub, pr.iterations, int(mem))
        self._plan = plan
        self._p0, self._v0, self._states = p0, v0, states
        return plan

    def _v_limit(self, dt: float) -> float:
        """The fastest a particle may move: two spacings per substep (beyond, it tunnels)."""
        return 2.0 * self.preset.spacing / dt

    # ------------------------------------------------------------------ allocation
    def _allocate(self) -> None:
        plan = self._plan
        if plan is None:
            raise ConfigError(f"PBFSolver {self.name!r}: call plan(n_frames, fps) before stepping")
        if self._allocated or plan.empty:
            return
        cap = plan.n_max
        f8 = np.float64
        self.x = np.zeros((cap, 3), f8)
        self.xs = np.zeros((cap, 3), f8)
        self.v = np.zeros((cap, 3), f8)
        self.v2 = np.zeros((cap, 3), f8)
        self.b1 = np.zeros((cap, 3), f8)
        self.b2 = np.zeros((cap, 3), f8)
        self.b3 = np.zeros((cap, 3), f8)
        self.ids = np.zeros(cap, np.int64)
        self.ids_b = np.zeros(cap, np.int64)
        self.lam = np.zeros(cap, f8)
        self.rho = np.zeros(cap, f8)
        self.cell = np.zeros(cap, np.int64)
        self.order = np.zeros(cap, np.int64)
        self.nbr = np.zeros((cap, 48), np.int32)
        self.nbr_count = np.zeros(cap, np.int32)
        self.omega = np.zeros((cap, 3), f8) if self.material.vorticity > 0 else np.zeros((1, 3), f8)
        dims = plan.grid_dims
        self.n_cells = 0
        self.cell_start = np.zeros(1, np.int64)
        self.dims = np.array(dims, np.int64)
        self.lo = np.array(plan.domain.lo, f8)
        self.hi = np.array(plan.domain.hi, f8)
        r = self.preset.particle_radius
        self.lo_c = self.lo + r
        self.hi_c = self.hi - r
        self.inv_cell = CELL_REACH / plan.h
        n0 = plan.n_initial
        self.x[:n0] = self._p0
        self.v[:n0] = self._v0
        self.ids[:n0] = np.arange(n0)
        self.n = n0
        self.next_id = n0
        self.mass, S = lattice_constants(plan.spacing, plan.h, self.material.rest_density)
        self.eps = self.preset.relaxation * S
        self.k_corr = self.material.tensile_k / S
        self.w_dq = K.poly6((self.material.tensile_dq * plan.h) ** 2, plan.h)
        self.wall_tab, self.wall_dtab = K.wall_table(plan.spacing, plan.h, self.mass, 64)
        # a face of the planned domain is a solid wall only where it is the user's domain face
        self.walls = np.zeros(6, np.int64)
        if self.user_domain is not None:
            for d in range(3):
                self.walls[2 * d] = self.lo[d] == self.user_domain.lo[d]
                self.walls[2 * d + 1] = self.hi[d] == self.user_domain.hi[d]
        self.noise_rng = np.random.default_rng(self.effects.noise_seed)
        self._allocated = True
        self._have_neighbours = False
        self._contact = None
        self._no_contact = (np.zeros(0), np.zeros((0, 3)))
        if self.colliders is not None and not getattr(self.colliders, "is_empty", False):
            from solvers.pbd import contact

            self._contact = contact.ColliderContact(
                self.colliders, r, self.pose_track, self.pose_fields, self.lo_c, self.hi_c, cap
            )

    # ------------------------------------------------------------------ stepping
    @property
    def _wall_args(self):
        if self._contact is not None:
            m = self.n
            cphi, cn = self._contact.phi[:m], self._contact.n[:m]
        else:
            cphi, cn = self._no_contact
        return (self.lo, self.hi, self.walls, self.wall_tab, self.wall_dtab, cphi, cn)

    @property
    def n_particles(self) -> int:
        return self.n if self._allocated else 0

    def _emit(self, dt: float) -> int:
        born = 0
        for s in self._states:
            p, v = s.emit(self.t, dt)
            k = len(p)
            if k == 0:
                continue
            if self.n + k > len(self.x):
                raise SimulationError(
                    "emitter overflow beyond the planned capacity",
                    solver="pbd",
                    frame=self.frame_index,
                    object=self.name,
                )
            sl = slice(self.n, self.n + k)
            self.x[sl] = np.clip(p, self.lo_c, self.hi_c)
            self.v[sl] = v
            self.ids[sl] = np.arange(self.next_id, self.next_id + k)
            self.next_id += k
            self.n += k
            born += k
        return born

    def _neighbours(self, n: int) -> None:
        """Bin x* into cells, reorder every particle array by cell, build neighbour lists."""
        # the grid covers the particles' bounding box now (never more than the planned domain)
        glo, ghi = K.bbox(self.xs[:n])
        self.glo = glo
        self.gdims = np.floor((ghi - glo) * self.inv_cell).astype(np.int64) + 1
        self.n_cells = int(np.prod(self.gdims))
        if self.n_cells + 1 > len(self.cell_start):
            self.cell_start = np.zeros(int(self.n_cells * 1.5) + 1, np.int64)
        K.cell_of(self.xs[:n], self.glo, self.inv_cell, self.gdims, self.cell[:n])
        K.counting_sort(self.cell[:n], self.n_cells, self.cell_start, self.order[:n])
        K.gather_state(
            self.order[:n],
            self.x[:n],
            self.xs[:n],
            self.v[:n],
            self.ids[:n],
            self.b1[:n],
            self.b2[:n],
            self.b3[:n],
            self.ids_b[:n],
        )
        self.x, self.b1 = self.b1, self.x
        self.xs, self.b2 = self.b2, self.xs
        self.v, self.b3 = self.b3, self.v
        self.ids, self.ids_b = self.ids_b, self.ids
        while True:
            worst = K.build_neighbours(
                self.xs[:n],
                self.glo,
                self.inv_cell,
                self.gdims,
                self.cell_start,
                self._plan.h,
                CELL_REACH,
                self.nbr[:n],
                self.nbr_count[:n],
            )
            if worst <= self.nbr.shape[1]:
                break
            # never drop a neighbour: grow the lists and search again
            self.nbr = np.zeros((len(self.x), int(worst * 1.25) + 8), np.int32)
        self._have_neighbours = True

    def substep(self, dt: float, *, frame_v_limit: float | None = None) -> int:
        """Advance one substep of dt seconds (for lockstep with another solver).

        Returns the number of particles whose speed was clamped in this substep.
        """
        if not self._allocated:
            self._allocate()
        if self._plan.empty:
            self.t += dt
            return 0
        self._emit(dt)
        n = self.n
        if n == 0:
            self.t += dt
            return 0
        fx, mat, pr = self.effects, self.material, self.preset
        com = self.x[:n].mean(axis=0) if fx.cohesion > 0 else np.zeros(3)
        if fx.noise > 0:
            noise = fx.noise * self.noise_rng.standard_normal((n, 3))
        else:
            noise = np.zeros((1, 3))
        flow = fx.flow * np.array(fx.flow_direction)
        v_lim = frame_v_limit if frame_v_limit is not None else self._v_limit(dt)
        clamped = K.predict(
            self.x[:n],
            self.v[:n],
            self.xs[:n],
            dt,
            self.gravity,
            fx.cohesion,
            com,
            fx.turbulence,
            np.array(fx.turbulence_omega),
            flow,
            noise,
            fx.noise > 0,
            self.lo_c,
            self.hi_c,
            v_lim,
        )
        if clamped and self.overspeed == "error":
            i = int(np.flatnonzero(np.linalg.norm(self.v[:n], axis=1) >= v_lim * (1 - 1e-12))[0])
            raise SimulationError(
                f"a particle exceeds the resolvable speed {v_lim:.3g} m/s",
                solver="pbd",
                frame=self.frame_index,
                object=self.name,
                particle=int(self.ids[i]),
            )
        self.speed_clamped_total += int(clamped)
        if self._contact is not None:
            self._contact.set_time(self.t + dt)
            self._contact.project(self.xs[:n])
        self._neighbours(n)
        if self._contact is not None:
            # the per-particle collider distances follow the new (cell-sorted) order
            self._contact.project(self.xs[:n])
        h = self._plan.h
        for _ in range(pr.iterations):
            K.compute_lambda(
                self.xs[:n],
                self.ids[:n],
                self.nbr,
                self.nbr_count,
                h,
                self.mass,
                mat.rest_density,
                self.eps,
                self.lam,
                self.rho,
                *self._wall_args,
            )
            K.compute_delta(
                self.xs[:n],
                self.ids[:n],
                self.nbr,
                self.nbr_count,
                self.lam,
                h,
                self.mass,
                mat.rest_density,
                self.k_corr,
                mat.tensile_n,
                self.w_dq,
                self.b1[:n],
                *self._wall_args,
                self.lo_c,
                self.hi_c,
            )
            self.xs, self.b1 = self.b1, self.xs
            if self._contact is not None:
                self._contact.project(self.xs[:n])
        K.update_velocity(
            self.x[:n],
            self.xs[:n],
            self.v[:n],
            self.v2[:n],
            dt,
            self.lo_c,
            self.hi_c,
            mat.mu_bounce,
        )
        if self._contact is not None:
            self._contact.respond(self.xs[:n], self.v2[:n], self.v[:n])
        if mat.viscosity > 0 or mat.vorticity > 0 or fx.surface_tension > 0:
            K.density_only(
                self.xs[:n], self.nbr, self.nbr_count, h, self.mass, self.rho, *self._wall_args
            )
            K.post_solve(
                self.xs[:n],
                self.v2[:n],
                self.nbr,
                self.nbr_count,
                h,
                self.mass,
                mat.rest_density,
                self.rho,
                mat.viscosity,
                mat.vorticity,
                fx.surface_tension,
                pr.particle_radius,
                dt,
                self.omega,
                self.v[:n],
            )
        else:
            self.v[:n] = self.v2[:n]
        self.x, self.xs = self.xs, self.x
        self.t += dt
        bad = K.first_bad(self.x[:n], self.v[:n])
        if bad >= 0:
            raise SimulationError(
                "non-finite position or velocity",
                solver="pbd",
                frame=self.frame_index,
                object=self.name,
                particle=int(self.ids[bad]),
            )
        out = K.first_outside(self.x[:n], self.lo, self.hi, 1e-9)
        if out >= 0:
            raise SimulationError(
                f"particle left the domain {self._plan.domain}",
                solver="pbd",
                frame=self.frame_index,
                object=self.name,
                particle=int(self.ids[out]),
            )
        return int(clamped)

    def substeps_for(self, frame_dt: float) -> int:
        """Substeps for the next frame: max(frame_dt / max_dt, CFL count), capped by the preset."""
        pr = self.preset
        n_dt = max(1, math.ceil(frame_dt / pr.max_dt - 1e-9))
        if not self._allocated or self.n == 0:
            vmax = 0.0
        else:
            vmax = K.max_speed(self.v[: self.n])
        vmax = max(
            [vmax]
            + [
                s.speed
                for s in self._states
                if s.em.start <= self.t + frame_dt and s.em.stop > self.t
            ]
        )
        acc = float(np.linalg.norm(self.gravity)) + self.effects.flow + self.effects.turbulence
        u = vmax + acc * frame_dt
        n_cfl = math.ceil(frame_dt * u / (pr.cfl * pr.spacing) - 1e-9)
        return int(min(pr.max_substeps, max(n_dt, n_cfl, 1)))

    def step_frame(self, frame_dt: float) -> Diagnostics:
        """Advance one frame with automatically chosen substeps."""
        if not self._allocated:
            self._allocate()
        n_sub = self.substeps_for(frame_dt)
        dt = frame_dt / n_sub
        n_before = self.n_particles
        clamped = 0
        for _ in range(n_sub):
            clamped += self.substep(dt)
        self.frame_index += 1
        if clamped:
            warnings.warn(
                f"PBD {self.name!r} frame {self.frame_index}: {clamped} particle-substeps clamped to "
                f"{self._v_limit(dt):.3g} m/s (preset {self.preset.name!r} allows {self.preset.max_substeps}"
                " substeps per frame)",
                RuntimeWarning,
                stacklevel=2,
            )
        d = self.diagnostics(substeps=n_sub)
        d.speed_clamped = clamped
        d.emitted = self.n_particles - n_before
        return d

    # ------------------------------------------------------------------ output
    def density_error(self) -> tuple[float, float, np.ndarray]:
        """(mean, max) of the compression error max(rho_i / rho0 - 1, 0), and rho in id order."""
        n = self.n_particles
        if n == 0:
            return 0.0, 0.0, np.zeros(0)
        if not self._have_neighbours:
            self.xs[:n] = self.x[:n]
            self._neighbours(n)
        K.density_only(
            self.x[:n],
            self.nbr,
            self.nbr_count,
            self._plan.h,
            self.mass,
            self.rho,
            *self._wall_args,
        )
        err = np.maximum(self.rho[:n] / self.material.rest_density - 1.0, 0.0)
        rho = np.empty(n)
        rho[self.ids[:n]] = self.rho[:n]
        return float(err.mean()), float(err.max()), rho

    def diagnostics(self, substeps: int = 0) -> Diagnostics:
        n = self.n_particles
        em, ex, _ = self.density_error()
        return Diagnostics(
            frame=self.frame_index,
            time=self.t,
            n_particles=n,
            substeps=substeps,
            iterations=self.preset.iterations,
            density_error_mean=em,
            density_error_max=ex,
            max_speed=float(K.max_speed(self.v[:n])) if n else 0.0,
            neighbours_mean=float(self.nbr_count[:n].mean()) if n else 0.0,
        )

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) positions in particle-id order (a copy)."""
        n = self.n_particles
        out = np.empty((n, 3))
        if n:
            out[self.ids[:n]] = self.x[:n]
        return out

    @property
    def velocities(self) -> np.ndarray:
        n = self.n_particles
        out = np.empty((n, 3))
        if n:
            out[self.ids[:n]] = self.v[:n]
        return out

    def frames(self, n_frames: int, fps: float) -> Iterator[Frame]:
        """Frame 0 is the initial state (t=0); frame k is t = k / fps."""
        self.plan(n_frames, fps)  # refuses a solver that already ran
        self._allocate()
        yield Frame(0, self.t, self.positions, self.velocities, self.diagnostics())
        for _ in range(n_frames - 1):
            d = self.step_frame(1.0 / fps)
            yield Frame(self.frame_index, self.t, self.positions, self.velocities, d)

    def run(self, n_frames: int, fps: float) -> RunResult:
        P, V, D = [], [], []
        for f in self.frames(n_frames, fps):
            P.append(f.positions)
            V.append(f.velocities)
            D.append(f.diagnostics)
        return RunResult(P, V, D, fps)

    def gaussians(self, mode: str = "density", opacity: float = 0.9) -> dict[str, np.ndarray]:
        """Per-particle Gaussian parameters for rendering (id order).

        mode="preset": every particle gets sigma = 0.75 * spacing (neighbours overlap, so the
        surface reads as a continuum) and the given opacity.
        mode="density": sigma grows as (rho0 / rho)^(1/3) where the fluid is thin and opacity
        falls with the local density, so spray fades instead of showing beads.
        """
        from solvers.pbd.gaussians import fluid_gaussians

        n = self.n_particles
        _, _, rho = self.density_error()
        return fluid_gaussians(
            self.positions,
            rho if n else np.zeros(0),
            self.material.rest_density,
            self.preset.spacing,
            mode=mode,
            opacity=opacity,
        )
