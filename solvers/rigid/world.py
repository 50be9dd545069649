"""The rigid world: packs bodies into arrays, picks substeps, runs frames, reports per frame."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from solvers.colliders import ColliderArrays, Colliders, PoseTrack
from solvers.errors import ConfigError, SimulationError
from solvers.rigid import kernels as k
from solvers.rigid.bodies import Body
from solvers.rigid.sdf import GRID


@dataclass(frozen=True)
class RigidRun:
    """Per-frame output of World.run; index 0 is the state before the first frame.

    position (F+1, N, 3) COM in the world, orientation (F+1, N, 4) wxyz, velocity and
    angular_velocity (F+1, N, 3) world frame, contact_count (F+1, N) contacts pushing on
    each body at the frame's last substep, sleeping (F+1, N); diagnostics over the dynamic
    bodies: kinetic_energy, potential_energy (F+1,), linear_momentum, angular_momentum
    (F+1, 3, about the world origin), max_penetration (F+1,) the deepest contact seen in
    the frame's substeps, substeps (F+1,) used per frame. track: every substep's poses
    (only with record_track=True).
    """

    times: np.ndarray
    names: list[str]
    position: np.ndarray
    orientation: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    contact_count: np.ndarray
    sleeping: np.ndarray
    kinetic_energy: np.ndarray
    potential_energy: np.ndarray
    linear_momentum: np.ndarray
    angular_momentum: np.ndarray
    max_penetration: np.ndarray
    substeps: np.ndarray
    track: PoseTrack | None = None

    @property
    def total_energy(self) -> np.ndarray:
        return self.kinetic_energy + self.potential_energy


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


class World:
    """Bodies, static colliders and solver settings.

    max_dt: the largest substep (s). travel_fraction: no point may move more than this
    fraction of the thinnest body per substep (together with speculative contacts, this is
    what keeps thin plates and fast impacts from tunnelling). iterations: the most
    sequential-impulse sweeps per substep; the sweeps stop early once no impulse changes a
    contact velocity by more than tolerance (m/s). shock_propagation: end each solve with a
    bottom-up sweep over supporting contacts with the lower body frozen (stable stacks at
    mass ratios of 1:1000; side impacts are not touched). max_support_ratio: in a supporting
    (near-vertical, resting) contact between two bodies the lower one answers as if it were
    at most this many times lighter than the upper one; this trades the exact split of a
    heavy-on-light stack's support force (the motion is unchanged: both stay at rest) for
    convergence. Set it to inf for true masses everywhere. skin: contact distance (m); keep it below gaps that must stay open
    (Newton's cradle). slop/beta: penetration allowed before, and the rate of, the
    push-out. bounce_threshold: approach speed (m/s) below which restitution is not applied
    (default max(0.05, 2 |g| max_dt)). stick_speed: tangential speed below which the static
    friction coefficient applies. sleep_*: a body in contact, slower than sleep_linear (m/s)
    and sleep_angular (rad/s) for sleep_time (s), sleeps (skipped) until hit or pushed.
    """

    def __init__(
        self,
        colliders: Colliders | ColliderArrays | None = None,
        gravity=(0.0, -9.81, 0.0),
        max_dt: float = 1.0 / 1000.0,
        travel_fraction: float = 0.5,
        iterations: int = 60,
        tolerance: float = 1e-5,
        shock_propagation: bool = True,
        max_support_ratio: float = 10.0,
        skin: float = 1e-4,
        slop: float = 2e-4,
        beta: float = 0.2,
        max_push_speed: float = 1.0,
        bounce_threshold: float | None = None,
        stick_speed: float = 1e-2,
        sleep_linear: float = 0.02,
        sleep_angular: float = 0.05,
        sleep_time: float = 0.5,
        max_substeps_per_frame: int = 20000,
    ) -> None:
        g = np.asarray(gravity, dtype=np.float64).reshape(-1)
        if g.shape != (3,) or not np.isfinite(g).all():
            raise ConfigError(f"gravity must be 3 finite numbers, got {gravity!r}")
        for name, v in (("max_dt", max_dt), ("travel_fraction", travel_fraction), ("skin", skin)):
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"World {name} must be > 0, got {v}")
        if not (isinstance(iterations, int | np.integer) and iterations >= 1):
            raise ConfigError(f"World iterations must be an int >= 1, got {iterations!r}")
        if not (0 < beta <= 1):
            raise ConfigError(f"World beta must be in (0, 1], got {beta}")
        self.gravity = g
        self.max_dt = float(max_dt)
        self.travel_fraction = float(travel_fraction)
        self.max_substeps_per_frame = int(max_substeps_per_frame)
        if bounce_threshold is None:
            bounce_threshold = max(0.05, 2.0 * float(np.linalg.norm(g)) * self.max_dt)
        self.prm = np.zeros(k.NPRM)
        self.prm[k.P_SKIN] = skin
        self.prm[k.P_SLOP] = slop
        self.prm[k.P_BETA] = beta
        self.prm[k.P_VBOUNCE] = bounce_threshold
        self.prm[k.P_VSTICK] = stick_speed
        self.prm[k.P_SLEEPV] = sleep_linear
        self.prm[k.P_SLEEPW] = sleep_angular
        self.prm[k.P_SLEEPT] = sleep_time
        self.prm[k.P_ITERS] = iterations
        self.prm[k.P_TOL] = tolerance
        self.prm[k.P_SHOCK] = float(shock_propagation)
        self.prm[k.P_RATIO] = max_support_ratio
        self.prm[k.P_MAXPUSH] = max_push_speed
        if colliders is None:
            colliders = Colliders()
        self.colliders = colliders
        self.bodies: list[Body] = []
        self.names: list[str] = []
        self.time = 0.0
        self._packed = False
        self._capacity = 0
        self._frame = 0

    # -- building -------------------------------------------------------------------------
    def add(self, body: Body) -> int:
        """Add a body (its initial state is the Body's); returns its index."""
        if not isinstance(body, Body):
            raise ConfigError(f"World.add takes a Body, got {type(body).__name__}")
        name = body.name
        if name in self.names or name == "body":
            name = f"{name}{len(self.bodies)}"
        if self._packed:
            self._unpack_state()
        self.bodies.append(body.with_state(name=name))
        self.names.append(name)
        self._packed = False
        return len(self.bodies) - 1

    def _unpack_state(self) -> None:
        """Write the live state back into the Body records (before repacking)."""
        for i, b in enumerate(self.bodies):
            s = self.S[i]
            self.bodies[i] = b.with_state(
                position=s[0:3].copy(),
                orientation=s[3:7].copy(),
                velocity=s[7:10].copy(),
                angular_velocity=s[10:13].copy(),
            )

    def _pack(self) -> None:
        if self._packed:
            return
        if not self.bodies:
            raise ConfigError("the rigid world has no bodies; add some with World.add(Body...)")
        N = len(self.bodies)
        S = np.zeros((N, 13))
        F = np.zeros((N, k.NF))
        K = np.zeros((N, 5), dtype=np.int64)
        Ib = np.zeros((N, 3, 3))
        Ibinv = np.zeros((N, 3, 3))
        parts, rads, poff = [], [], [0]
        gmeta = np.zeros((N, 8))
        gdata = [np.zeros(8)]
        goff = 8
        for i, b in enumerate(self.bodies):
            S[i] = np.concatenate([b.position, b.orientation, b.velocity, b.angular_velocity])
            F[i, k.F_INVM] = 0.0 if b.fixed else 1.0 / b.mass.mass
            F[i, k.F_E] = b.restitution
            F[i, k.F_MUS] = b.static_friction
            F[i, k.F_MUD] = b.friction
            F[i, k.F_LD] = b.linear_damping
            F[i, k.F_AD] = b.angular_damping
            F[i, k.F_GS] = b.gravity_scale
            F[i, k.F_RB] = b.shape.bound_radius
            F[i, k.F_S0 : k.F_S0 + 4] = b.shape.params
            n_static = len(b.shape.particles) if b.shape.n_static is None else b.shape.n_static
            n_plane = n_static if b.shape.n_plane is None else min(b.shape.n_plane, n_static)
            K[i] = (b.shape.kind, int(b.can_sleep), int(b.fixed), n_static, n_plane)
            Ib[i] = b.mass.inertia
            if not b.fixed:
                Ibinv[i] = np.linalg.inv(b.mass.inertia)
            parts.append(b.shape.particles)
            rads.append(b.shape.radii)
            poff.append(poff[-1] + len(b.shape.particles))
            if b.shape.kind == GRID:
                phi, origin, h = b.shape.grid
                gmeta[i] = (*origin, h, *phi.shape, goff)
                gdata.append(np.ascontiguousarray(phi, dtype=np.float64).ravel())
                goff += phi.size
        self.S, self.F, self.K, self.Ib, self.Ibinv = S, F, K, Ib, Ibinv
        old = (
            getattr(self, "ext", None),
            getattr(self, "sleep", None),
            getattr(self, "sleep_t", None),
        )
        self.ext = np.zeros((N, 6))
        self.sleep = np.zeros(N, dtype=np.int64)
        self.sleep_t = np.zeros(N)
        if old[0] is not None:  # bodies added to a running world keep their forces and sleep
            n = len(old[0])
            self.ext[:n], self.sleep[:n], self.sleep_t[:n] = old
        self.poff = np.asarray(poff, dtype=np.int64)
        self.ppos = np.ascontiguousarray(np.concatenate(parts), dtype=np.float64)
        self.prad = np.ascontiguousarray(np.concatenate(rads), dtype=np.float64)
        self.gmeta = gmeta
        self.gdata = np.concatenate(gdata)
        self.R = np.zeros((N, 3, 3))
        self.Iw = np.zeros((N, 3, 3))
        self.im = np.zeros(N)
        self.ncount = np.zeros(N, dtype=np.int64)
        self.mass = np.array([0.0 if b.fixed else b.mass.mass for b in self.bodies])
        self.thickness = min(b.shape.thickness for b in self.bodies)
        self.prm[k.P_NPART] = len(self.ppos)
        self._capacity = 0
        self._ensure_capacity(4 * len(self.ppos) + 64)
        self._packed = True

    def _ensure_capacity(self, c: int) -> None:
        if c > self._capacity:
            self._capacity = c
            self.ci = np.zeros((c, 3), dtype=np.int64)
            self.cf = np.zeros((c, k.NCF))
            self.pkey = np.zeros(c, dtype=np.int64)
            self.pimp = np.zeros((c, 3))
            self.warm = np.zeros(2)  # the previous contacts are dropped with the old buffers

    def _carrs(self) -> ColliderArrays:
        c = self.colliders
        return c.pack() if isinstance(c, Colliders) else c

    # -- substeps ---------------------------------------------------------------------------
    def choose_substeps(self, frame_dt: float) -> tuple[int, float]:
        """(n, dt) for a frame: dt <= max_dt, and no point travels more than
        travel_fraction * (thinnest body) per substep, gravity's gain over the frame included."""
        self._pack()
        n, i = k.substeps_for_frame(
            frame_dt, self.max_dt, self._limit(), self.gravity, self.S, self.F, self.K, self.sleep
        )
        if n > self.max_substeps_per_frame:
            self._budget_error(n, i)
        return n, frame_dt / n

    def _limit(self) -> float:
        return self.travel_fraction * self.thickness

    def _budget_error(self, n: int, i: int):
        v = float(np.linalg.norm(self.S[i, 7:10]))
        raise SimulationError(
            f"{n} substeps would be needed this frame to keep a {self.thickness:.3g} m thick body "
            f"from tunnelling at {v:.3g} m/s (max_substeps_per_frame={self.max_substeps_per_frame}); "
            "raise max_substeps_per_frame or travel_fraction, or slow the body",
            solver="rigid",
            frame=self._frame,
            body=self.names[i],
        )

    def choose_substep(self, frame_dt: float) -> float:
        return self.choose_substeps(frame_dt)[1]

    def _advance(self, n: int, dt: float, record: bool):
        self._pack()
        c = self._carrs()
        N = len(self.bodies)
        track = np.zeros((n if record else 1, N, 13))
        out = np.zeros(5)
        while True:
            saved = (self.S.copy(), self.sleep.copy(), self.sleep_t.copy(), self.warm.copy())
            k.advance(
                n,
                dt,
                *self._kernel_arrays(c),
                track,
                record,
                out,
            )
            if out[0] != k.STATUS_OVERFLOW:
                break
            self.S[:], self.sleep[:], self.sleep_t[:], _ = saved
            self._ensure_capacity(2 * self._capacity)
        if out[0] == k.STATUS_NAN:
            i = int(out[1])
            raise SimulationError(
                "rigid body state became NaN/inf (check forces, masses and inertia of this body)",
                solver="rigid",
                frame=self._frame,
                substep=int(out[2]),
                body=self.names[i],
            )
        return track, float(out[4])

    def substep(self, dt: float) -> float:
        """Advance one substep of dt (for lockstep coupling); returns the max penetration."""
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigError(f"substep dt must be > 0, got {dt}")
        _, pen = self._advance(1, float(dt), False)
        self.time += dt
        return pen

    # -- external actions --------------------------------------------------------------------
    def _index(self, i) -> int:
        if isinstance(i, str):
            if i not in self.names:
                raise ConfigError(f"no rigid body named {i!r}; bodies: {self.names}")
            return self.names.index(i)
        if not 0 <= int(i) < len(self.bodies):
            raise ConfigError(f"body index {i} out of range (0..{len(self.bodies) - 1})")
        return int(i)

    def _wake(self, i: int) -> None:
        self.sleep[i] = 0
        self.sleep_t[i] = 0.0

    def apply_impulse(self, body, impulse, point=None, angular_impulse=None) -> None:
        """Apply a world-frame impulse (N s) at a world point (default: the COM), plus an
        optional angular impulse (N m s). Wakes the body."""
        self._pack()
        i = self._index(body)
        J = np.asarray(impulse, dtype=np.float64).reshape(3)
        if self.K[i, k.K_FIXED]:
            return
        R = _quat_matrix(self.S[i, 3:7])
        Iinv = R @ self.Ibinv[i] @ R.T
        L = (
            np.zeros(3)
            if angular_impulse is None
            else np.asarray(angular_impulse, dtype=np.float64).reshape(3)
        )
        if point is not None:
            L = L + np.cross(np.asarray(point, dtype=np.float64) - self.S[i, 0:3], J)
        if not (np.isfinite(J).all() and np.isfinite(L).all()):
            raise ConfigError(f"body {self.names[i]!r}: impulse must be finite")
        self.S[i, 7:10] += J * self.F[i, k.F_INVM]
        self.S[i, 10:13] += Iinv @ L
        self._wake(i)

    def set_force(self, body, force=(0, 0, 0), torque=(0, 0, 0)) -> None:
        """A world-frame force (N, at the COM) and torque (N m), held until changed."""
        self._pack()
        i = self._index(body)
        f = np.concatenate(
            [np.asarray(force, float).reshape(3), np.asarray(torque, float).reshape(3)]
        )
        if not np.isfinite(f).all():
            raise ConfigError(f"body {self.names[i]!r}: force and torque must be finite")
        self.ext[i] = f
        if np.any(f != 0):
            self._wake(i)

    def set_velocity(self, body, velocity=None, angular_velocity=None) -> None:
        self._pack()
        i = self._index(body)
        if velocity is not None:
            self.S[i, 7:10] = velocity
        if angular_velocity is not None:
            self.S[i, 10:13] = angular_velocity
        self._wake(i)

    def state(self) -> np.ndarray:
        """(N, 13) rows p (COM), q (wxyz), v, w (world): the PoseTrack / Colliders.set_pose layout."""
        self._pack()
        return self.S.copy()

    poses = state

    def _kernel_arrays(self, c: ColliderArrays) -> tuple:
        """The world state and colliders in the order both frame kernels take them."""
        return (
            self.gravity, self.prm, self.S, self.F, self.K, self.Ib, self.Ibinv, self.ext,
            self.sleep, self.sleep_t, self.poff, self.ppos, self.prad, self.gmeta, self.gdata,
            c.planes, c.fields, c.data, c.poses, self.R, self.Iw, self.im, self.ci, self.cf,
            self.ncount, self.pkey, self.pimp, self.warm,
        )  # fmt: skip

    def export_colliders(self, colliders: Colliders, spacing: float, **material) -> list[int]:
        """Add every body's SDF to `colliders` (for MPM/PBD one-way coupling), posed at the
        current state; returns the field indices, in body order, for Colliders.set_poses
        with rows of World.state() or of PoseTrack.sample(t). material: friction,
        restitution, condition, as Colliders.add_sdf takes them."""
        from solvers.rigid.bodies import body_sdf_grid

        self._pack()
        idx = []
        for i, b in enumerate(self.bodies):
            phi, origin, h = body_sdf_grid(b, spacing)
            s = self.S[i]
            idx.append(
                colliders.add_sdf(
                    phi,
                    origin,
                    h,
                    position=s[0:3],
                    orientation=s[3:7],
                    velocity=s[7:10],
                    angular_velocity=s[10:13],
                    name=f"rigid:{self.names[i]}",
                    **material,
                )
            )
        return idx

    # -- diagnostics ---------------------------------------------------------------------------
    def diagnostics(self, states: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Energies and momenta of the dynamic bodies for states (..., N, 13) (default: now).

        kinetic (translational + rotational), potential (gravity, per body's gravity_scale),
        linear momentum and angular momentum about the world origin."""
        self._pack()
        S = self.S if states is None else states
        flat = np.ascontiguousarray(S.reshape(-1, S.shape[-2], 13))
        T = flat.shape[0]
        ke, pe, lin, ang = np.zeros(T), np.zeros(T), np.zeros((T, 3)), np.zeros((T, 3))
        k.diagnostics(
            flat, self.mass, self.Ib, self.F[:, k.F_GS].copy(), self.gravity, ke, pe, lin, ang
        )
        lead = S.shape[:-2]
        return {
            "kinetic": ke.reshape(lead),
            "potential": pe.reshape(lead),
            "linear": lin.reshape(lead + (3,)),
            "angular": ang.reshape(lead + (3,)),
        }

    # -- frames -------------------------------------------------------------------------------
    def run(
        self,
        n_frames: int,
        fps: float,
        record_track: bool = False,
        on_frame: Callable[[int, int, int], None] | None = None,
    ) -> RigidRun:
        """Simulate n_frames frames at fps; frame 0 of the result is the current state.

        Without record_track every frame runs inside one Numba call; with it, each frame's
        substep poses are kept and returned as a PoseTrack (one Python call per frame).
        ``on_frame(done, n_frames, substeps so far)`` is called after each frame (then
        the Numba call returns once per frame, so that a progress bar can move)."""
        if not (isinstance(n_frames, int | np.integer) and n_frames >= 0):
            raise ConfigError(f"n_frames must be an int >= 0, got {n_frames!r}")
        if not (np.isfinite(fps) and fps > 0):
            raise ConfigError(f"fps must be > 0, got {fps}")
        self._pack()
        N = len(self.bodies)
        F1 = n_frames + 1
        states = np.zeros((F1, N, 13))
        counts = np.zeros((F1, N), dtype=np.int64)
        sleeping = np.zeros((F1, N), dtype=np.bool_)
        pen = np.zeros(F1)
        nsub = np.zeros(F1, dtype=np.int64)
        states[0] = self.S
        counts[0] = self.ncount
        sleeping[0] = self.sleep != 0
        frame_dt = 1.0 / float(fps)
        t0 = self.time
        track = None
        if record_track:
            track_t = [np.array([t0])]
            track_p = [self.S[None].copy()]
            for f in range(1, F1):
                self._frame = f
                n, dt = self.choose_substeps(frame_dt)
                poses, pen[f] = self._advance(n, dt, True)
                self.time = t0 + f * frame_dt
                tt = track_t[-1][-1] + dt * np.arange(1, n + 1)
                tt[-1] = self.time
                track_t.append(tt)
                track_p.append(poses)
                states[f], counts[f], sleeping[f], nsub[f] = self.S, self.ncount, self.sleep != 0, n
                if on_frame is not None:
                    on_frame(f, n_frames, int(nsub[: f + 1].sum()))
            track = PoseTrack(np.concatenate(track_t), np.concatenate(track_p))
        else:
            c = self._carrs()
            status = np.zeros(5)
            f = 0
            while f < n_frames:
                end = n_frames if on_frame is None else f + 1
                k.run_frames(
                    f,
                    end,
                    frame_dt,
                    self.max_dt,
                    self._limit(),
                    self.max_substeps_per_frame,
                    *self._kernel_arrays(c),
                    states,
                    counts,
                    sleeping,
                    pen,
                    nsub,
                    status,
                )
                code = int(status[0])
                f_done = int(status[1]) if code == k.STATUS_OK else int(status[1]) - 1
                self.time = t0 + f_done * frame_dt
                self._frame = int(status[1])
                if code == k.STATUS_OK:
                    if end == n_frames:
                        break
                    f = end
                    on_frame(f, n_frames, int(nsub[: f + 1].sum()))
                    continue
                if code == k.STATUS_OVERFLOW:
                    self._ensure_capacity(2 * self._capacity)
                    f = f_done
                    continue
                if code == k.STATUS_BUDGET:
                    self._budget_error(int(status[4]), int(status[2]))
                raise SimulationError(
                    "rigid body state became NaN/inf (check forces, masses and inertia of this body)",
                    solver="rigid",
                    frame=int(status[1]),
                    substep=int(status[3]),
                    body=self.names[int(status[2])],
                )
            self.time = t0 + n_frames * frame_dt
        d = self.diagnostics(states)
        return RigidRun(
            times=t0 + frame_dt * np.arange(F1),
            names=list(self.names),
            position=states[..., 0:3].copy(),
            orientation=states[..., 3:7].copy(),
            velocity=states[..., 7:10].copy(),
            angular_velocity=states[..., 10:13].copy(),
            contact_count=counts.astype(np.int32),
            sleeping=sleeping,
            kinetic_energy=d["kinetic"],
            potential_energy=d["potential"],
            linear_momentum=d["linear"],
            angular_momentum=d["angular"],
            max_penetration=pen,
            substeps=nsub,
            track=track,
        )
