"""Taichi CPU reference for the fixed-corotated jelly of benchmarks/mpm_speed.py.

The same workload as ../shared/anchors/taichi_mpm3d.py (a 0.25^3 lattice cube at 2
particles per cell per axis in a 64^3 unit-cube grid, sticky-normal bound=3 box, gravity
9.8, float32) but with a fixed-corotated elastic solid: F_E = (I + dt C) F_E, the Kirchhoff
stress 2 mu (F - R) F^T + lam (J - 1) J I with R from ti.polar_decompose. Variants:
stock (atomic P2G) and --serial-p2g (plain load/store, single-threaded scatter).

Run:  python benchmarks/mpm_taichi_jelly.py [--n-grid 64] [--steps 200] [--reps 3] [--serial-p2g]
Prints one JSON line (median particle-substeps/s and a checksum).
"""

import argparse
import json
import statistics
import time

import numpy as np

ap = argparse.ArgumentParser()
ap.add_argument("--n-grid", type=int, default=64)
ap.add_argument("--threads", type=int, default=0)
ap.add_argument("--steps", type=int, default=200)
ap.add_argument("--reps", type=int, default=3)
ap.add_argument("--E", type=float, default=1e4)
ap.add_argument("--nu", type=float, default=0.3)
ap.add_argument("--rho", type=float, default=1000.0)
ap.add_argument("--dt", type=float, default=2e-4)
ap.add_argument("--serial-p2g", action="store_true")
args = ap.parse_args()

import taichi as ti  # noqa: E402

kw = dict(arch=ti.cpu, default_fp=ti.f32)
if args.threads:
    kw["cpu_max_num_threads"] = args.threads
ti.init(**kw)

n_grid = args.n_grid
dx = 1.0 / n_grid
inv_dx = float(n_grid)
dt = args.dt
p_vol = (dx * 0.5) ** 3
p_mass = p_vol * args.rho
mu0 = args.E / (2 * (1 + args.nu))
lam0 = args.E * args.nu / ((1 + args.nu) * (1 - 2 * args.nu))
gravity = 9.8
bound = 3
SERIAL = args.serial_p2g


def make_particles(n_grid):
    dx = 1.0 / n_grid
    nc = n_grid // 4
    lo = np.array([0.375, 0.45, 0.375])
    g = (np.arange(2 * nc) + 0.5) * (0.5 * dx)
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    return (np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1) + lo).astype(np.float32)


pos0 = make_particles(n_grid)
n = pos0.shape[0]
x = ti.Vector.field(3, float, n)
v = ti.Vector.field(3, float, n)
C = ti.Matrix.field(3, 3, float, n)
F = ti.Matrix.field(3, 3, float, n)
grid_v = ti.Vector.field(3, float, (n_grid,) * 3)
grid_m = ti.field(float, (n_grid,) * 3)


@ti.kernel
def substep():
    for I in ti.grouped(grid_m):
        grid_v[I] = ti.zero(grid_v[I])
        grid_m[I] = 0
    if ti.static(SERIAL):
        ti.loop_config(serialize=True)
    else:
        ti.loop_config(block_dim=n_grid)
    for p in x:
        Xp = x[p] / dx
        base = int(Xp - 0.5)
        fx = Xp - base
        w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1) ** 2, 0.5 * (fx - 0.5) ** 2]
        R, _S = ti.polar_decompose(F[p])
        J = F[p].determinant()
        tau = 2 * mu0 * (F[p] - R) @ F[p].transpose() + ti.Matrix.identity(float, 3) * lam0 * J * (
            J - 1
        )
        affine = -dt * p_vol * 4 * inv_dx * inv_dx * tau + p_mass * C[p]
        for offset in ti.static(ti.grouped(ti.ndrange(3, 3, 3))):
            dpos = (offset - fx) * dx
            weight = w[offset[0]][0] * w[offset[1]][1] * w[offset[2]][2]
            if ti.static(SERIAL):
                grid_v[base + offset] = grid_v[base + offset] + weight * (
                    p_mass * v[p] + affine @ dpos
                )
                grid_m[base + offset] = grid_m[base + offset] + weight * p_mass
            else:
                grid_v[base + offset] += weight * (p_mass * v[p] + affine @ dpos)
                grid_m[base + offset] += weight * p_mass
    for I in ti.grouped(grid_m):
        if grid_m[I] > 0:
            grid_v[I] /= grid_m[I]
        grid_v[I][1] -= dt * gravity
        cond = (I < bound) & (grid_v[I] < 0) | (I > n_grid - bound) & (grid_v[I] > 0)
        grid_v[I] = ti.select(cond, 0, grid_v[I])
    ti.loop_config(block_dim=n_grid)
    for p in x:
        Xp = x[p] / dx
        base = int(Xp - 0.5)
        fx = Xp - base
        w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1) ** 2, 0.5 * (fx - 0.5) ** 2]
        new_v = ti.zero(v[p])
        new_C = ti.zero(C[p])
        for offset in ti.static(ti.grouped(ti.ndrange(3, 3, 3))):
            dpos = (offset - fx) * dx
            weight = w[offset[0]][0] * w[offset[1]][1] * w[offset[2]][2]
            g_v = grid_v[base + offset]
            new_v += weight * g_v
            new_C += 4 * weight * g_v.outer_product(dpos) / dx**2
        v[p] = new_v
        x[p] += dt * v[p]
        F[p] = (ti.Matrix.identity(float, 3) + dt * new_C) @ F[p]
        C[p] = new_C


def reset():
    x.from_numpy(pos0)
    v.fill(0)
    C.fill(0)
    F.from_numpy(np.broadcast_to(np.eye(3, dtype=np.float32), (n, 3, 3)).copy())


reset()
t0 = time.perf_counter()
substep()
ti.sync()
jit = time.perf_counter() - t0
for _ in range(20):
    substep()
ti.sync()
times = []
for _ in range(args.reps):
    reset()
    ti.sync()
    t0 = time.perf_counter()
    for _ in range(args.steps):
        substep()
    ti.sync()
    times.append(time.perf_counter() - t0)
xs, vs = x.to_numpy(), v.to_numpy()
med = statistics.median(times)
print(
    json.dumps(
        dict(
            engine="taichi-jelly",
            serial_p2g=SERIAL,
            n_particles=n,
            steps=args.steps,
            threads=ti.lang.impl.current_cfg().cpu_max_num_threads,
            jit_first_call_s=round(jit, 3),
            rep_times_s=[round(t, 4) for t in times],
            median_particle_substeps_per_s=n * args.steps / med,
            checksum_mean_y=float(xs[:, 1].mean()),
            checksum_mean_speed=float(np.linalg.norm(vs, axis=1).mean()),
        )
    )
)
