"""Lockstep two-way coupling of the rigid world and the MPM grid.

One-way coupling (rigid poses drive MPM colliders) lets a heavy ball sink through a
jelly: the rigid solver never feels the jelly.  Here both solvers advance by the same
substep dt = min(MPM's stable dt, the rigid anti-tunnelling dt, what is left of the
frame), and every substep

1. the bodies' current poses are written into the MPM colliders (moving SDFs),
2. MPM's grid update resolves the material against them and reports the impulse it
   applied to each collider (``MPMSimulator.substep`` returns it per collider),
3. that impulse (and its angular part about the body's centre of mass) is applied to
   the body, then the rigid world advances by dt.

So momentum flows both ways and the jelly holds the ball up.
"""

from __future__ import annotations

import math
import time

import numpy as np

from cp4d_graph import progress
from nodes import runs
from solvers.errors import SimulationError


def run_lockstep(world, sim, colliders, field_idx, rigid_names, mpm_names, n_frames: int, fps: int):
    """Advance rigid + MPM together; returns (rigid Run, MPM Run, PoseTrack of the bodies)."""
    from cp4d_graph.scene.geometry import rotation_matrix
    from solvers.colliders import PoseTrack

    t0 = time.perf_counter()
    frame_dt = 1.0 / fps
    nb = len(rigid_names)
    n_planes = colliders.n_planes
    mass = np.array([b.mass.mass for b in world.bodies])
    inertia = [np.asarray(b.mass.inertia) for b in world.bodies]
    T = n_frames
    pos = np.zeros((T, nb, 3))
    quat = np.zeros((T, nb, 4))
    vel = np.zeros((T, nb, 3))
    omg = np.zeros((T, nb, 3))
    r_sub = np.zeros(T, dtype=np.int64)
    r_pen = np.zeros(T)
    track_t, track_p = [0.0], [world.poses().copy()]

    def record_rigid(f):
        s = world.state()
        pos[f], quat[f], vel[f], omg[f] = s[:, 0:3], s[:, 3:7], s[:, 7:10], s[:, 10:13]

    def push_poses():
        for j, k in enumerate(field_idx):
            row = world.poses()[j]
            colliders.set_pose(k, row[0:3], row[3:7], row[7:10], row[10:13])

    record_rigid(0)
    push_poses()
    store = runs.new_store()
    runs.mpm_frame(
        sim, sim.x, sim.v, sim.F, {**sim.diagnostics(), "substeps": 0, "max_cfl": 0.0}, store
    )
    budget = sim.preset.max_substeps
    for f in range(1, T):
        remaining = frame_dt
        n_sub = 0
        max_cfl = 0.0
        pen = 0.0
        while remaining > 1e-12 * frame_dt:
            dt = min(sim.stable_dt(), world.choose_substep(frame_dt), remaining)
            n_left = math.ceil(remaining / dt - 1e-9)
            dt = remaining / n_left  # no sliver substep at the end of the frame
            if n_sub >= budget:
                raise SimulationError(
                    f"coupled rigid-MPM substep budget {budget:,}/frame exceeded ({n_left:,} more needed at "
                    f"dt {dt:.3g} s): lower the stiffness or speeds, or raise settings.mpm.substep_budget",
                    solver="rigid+mpm", frame=f, substep=n_sub,
                )  # fmt: skip
            vmax = float(np.sqrt((sim.v.astype(np.float64) ** 2).sum(axis=1).max()))
            max_cfl = max(max_cfl, vmax * dt / sim.domain.dx)
            imp = sim.substep(dt)
            for j, k in enumerate(field_idx):
                J = imp[n_planes + k]
                if np.any(J):
                    world.apply_impulse(j, J[0:3], angular_impulse=J[3:6])
            pen = max(pen, float(world.substep(dt)))
            push_poses()
            track_t.append(track_t[-1] + dt)
            track_p.append(world.poses().copy())
            remaining -= dt
            n_sub += 1
        sim.frame += 1
        record_rigid(f)
        r_sub[f], r_pen[f] = n_sub, pen
        progress.report(f, T - 1, int(r_sub[: f + 1].sum()))
        runs.mpm_frame(
            sim,
            sim.x,
            sim.v,
            sim.F,
            {**sim.diagnostics(), "substeps": n_sub, "max_cfl": max_cfl},
            store,
        )
    wall = time.perf_counter() - t0
    ke = 0.5 * mass[None, :] * np.einsum("tki,tki->tk", vel, vel)
    for j in range(nb):
        for t in range(T):
            R = rotation_matrix(quat[t, j])
            ke[t, j] += 0.5 * omg[t, j] @ (R @ inertia[j] @ R.T) @ omg[t, j]
    r_run = runs.Run("rigid", list(rigid_names), pos, vel, mass, ke, orientation=quat, angular_velocity=omg,
                     substeps=r_sub, extra={"rigid_max_penetration": r_pen}, wall_time=wall)  # fmt: skip
    m_run = runs.mpm_run_from_store(sim, mpm_names, store, wall)
    m_run.substeps = r_sub.copy()
    track = PoseTrack(np.asarray(track_t), np.stack(track_p))
    return r_run, m_run, track
