"""Numba kernels of Position Based Fluids (Macklin & Mueller 2013) on a uniform grid.

One substep reads as five visible phases (see `solver.PBFSolver.substep`):
predict (forces) -> bin + neighbour lists -> `iterations` x (lambda, delta, project) ->
velocity update (bounce, XSPH, vorticity, surface tension).

Everything here works on arrays sorted by grid cell (the counting sort in `bin_particles`
reorders them every substep), so neighbour loops walk contiguous memory. The neighbour
search is linear in N: a counting sort over the cells and a 3x3x3 cell scan per particle.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

POLY6 = 315.0 / (64.0 * math.pi)
# fast-math without nnan/ninf: NaN checks stay valid; only reassociation and contraction
FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}
SPIKY_GRAD = 45.0 / math.pi


@njit(cache=True, nogil=True, inline="always")
def poly6(r2: float, h: float) -> float:
    h2 = h * h
    if r2 >= h2:
        return 0.0
    x = (h2 - r2) / (h2 * h)
    return POLY6 * x * x * x


@njit(cache=True, nogil=True, inline="always")
def spiky_grad_coeff(r: float, h: float) -> float:
    """|grad W| for the spiky kernel (the gradient is -coeff * r_hat, r_hat from j to i)."""
    if r >= h:
        return 0.0
    x = (h - r) / (h * h * h)
    return SPIKY_GRAD * x * x


@njit(cache=True, nogil=True, inline="always")
def pair_dir(idi: int, idj: int, comp: int) -> float:
    """A fixed antisymmetric unit-ish direction for coincident particles (r ~ 0).

    The spiky gradient keeps a finite magnitude at r -> 0 but has no direction there;
    a hash of the two particle ids gives one, so particles stacked at one point separate
    deterministically and the pair forces stay equal and opposite.
    """
    a = min(idi, idj)
    b = max(idi, idj)
    s = 1.0 if idi < idj else -1.0
    hsh = (a * 73856093) ^ (b * 19349663) ^ ((comp + 1) * 83492791)
    hsh = (hsh ^ (hsh >> 13)) * 1274126177
    u = ((hsh & 0xFFFF) / 65535.0) * 2.0 - 1.0
    return s * u


# ----------------------------------------------------------------------------------------
# Neighbour search: counting sort by cell, then a 3x3x3 scan into fixed-capacity lists.
# ----------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def cell_of(x, lo, inv_cell, dims, cell):
    n = x.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    for i in range(n):
        ix = int((x[i, 0] - lo[0]) * inv_cell)
        iy = int((x[i, 1] - lo[1]) * inv_cell)
        iz = int((x[i, 2] - lo[2]) * inv_cell)
        ix = min(max(ix, 0), nx - 1)
        iy = min(max(iy, 0), ny - 1)
        iz = min(max(iz, 0), nz - 1)
        cell[i] = (ix * ny + iy) * nz + iz


@njit(cache=True, nogil=True)
def bbox(x):
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for i in range(x.shape[0]):
        for d in range(3):
            lo[d] = min(lo[d], x[i, d])
            hi[d] = max(hi[d], x[i, d])
    return lo, hi


@njit(cache=True, nogil=True)
def counting_sort(cell, n_cells, cell_start, order):
    """cell_start[c]..cell_start[c+1] is the range of cell c in `order` (stable)."""
    n = cell.shape[0]
    cell_start[: n_cells + 1] = 0
    for i in range(n):
        cell_start[cell[i] + 1] += 1
    for c in range(n_cells):
        cell_start[c + 1] += cell_start[c]
    cursor = cell_start[:n_cells].copy()
    for i in range(n):
        c = cell[i]
        order[cursor[c]] = i
        cursor[c] += 1


@njit(cache=True, nogil=True, parallel=True)
def gather_state(order, x, xs, v, ids, x_o, xs_o, v_o, ids_o):
    """Reorder the particle state by `order` into the *_o buffers (one parallel region)."""
    for k in prange(order.shape[0]):
        i = order[k]
        for d in range(3):
            x_o[k, d] = x[i, d]
            xs_o[k, d] = xs[i, d]
            v_o[k, d] = v[i, d]
        ids_o[k] = ids[i]


@njit(cache=True, nogil=True, parallel=True, fastmath=FAST)
def build_neighbours(x, lo, inv_cell, dims, cell_start, h, reach, nbr, nbr_count):
    """Neighbours within h into nbr[i, :cap]; returns the largest count (may exceed cap).

    x must be sorted by cell; `reach` cells are scanned on each side (cell size h / reach),
    so the candidates fill a (2 reach + 1)^3 block of cells. If the largest count exceeds the
    capacity the caller grows `nbr` and calls again, so no neighbour is ever dropped.
    """
    n = x.shape[0]
    cap = nbr.shape[1]
    nx, ny, nz = dims[0], dims[1], dims[2]
    h2 = h * h
    worst = np.zeros(n, dtype=np.int64)
    for i in prange(n):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        ix = min(max(int((xi - lo[0]) * inv_cell), 0), nx - 1)
        iy = min(max(int((yi - lo[1]) * inv_cell), 0), ny - 1)
        iz = min(max(int((zi - lo[2]) * inv_cell), 0), nz - 1)
        z0 = max(iz - reach, 0)
        z1 = min(iz + reach, nz - 1)
        cnt = 0
        for ax in range(max(ix - reach, 0), min(ix + reach + 1, nx)):
            for ay in range(max(iy - reach, 0), min(iy + reach + 1, ny)):
                base = (ax * ny + ay) * nz
                # the cells along z are contiguous in the sorted order
                for j in range(cell_start[base + z0], cell_start[base + z1 + 1]):
                    dx = xi - x[j, 0]
                    dy = yi - x[j, 1]
                    dz = zi - x[j, 2]
                    if dx * dx + dy * dy + dz * dz < h2 and j != i:
                        if cnt < cap:
                            nbr[i, cnt] = j
                        cnt += 1
        nbr_count[i] = min(cnt, cap)
        worst[i] = cnt
    return worst.max() if n > 0 else 0


@njit(cache=True, nogil=True, inline="always")
def wall_sample(tab, phi, h):
    """Linear interpolation of a table sampled at phi = h * k / (len - 1), zero beyond h."""
    if phi >= h:
        return 0.0
    if phi < 0.0:
        phi = 0.0
    m = tab.shape[0] - 1
    u = phi / h * m
    k = min(int(u), m - 1)
    f = u - k
    return tab[k] * (1.0 - f) + tab[k + 1] * f


@njit(cache=True, nogil=True)
def wall_terms(i, xi, yi, zi, lo, hi, walls, tab, dtab, h, cphi, cn):
    """Density of the solid walls seen by a particle and its gradient (rho units, rho / m).

    A wall is modelled as the rest lattice continued beyond it (`tab`), so a particle of
    the rest lattice next to a wall sees rho0 instead of a kernel deficit; walls[k] = 0
    switches face k (x-, x+, y-, y+, z-, z+) off. Colliders count the same way through the
    particle's distance cphi[i] to the nearest one and its normal cn[i] (empty = none).
    """
    dens = 0.0
    gx = 0.0
    gy = 0.0
    gz = 0.0
    p = (xi, yi, zi)
    for d in range(3):
        if walls[2 * d] != 0:
            phi = p[d] - lo[d]
            if phi < h:
                dens += wall_sample(tab, phi, h)
                g = wall_sample(dtab, phi, h)
                if d == 0:
                    gx += g
                elif d == 1:
                    gy += g
                else:
                    gz += g
        if walls[2 * d + 1] != 0:
            phi = hi[d] - p[d]
            if phi < h:
                dens += wall_sample(tab, phi, h)
                g = -wall_sample(dtab, phi, h)
                if d == 0:
                    gx += g
                elif d == 1:
                    gy += g
                else:
                    gz += g
    if cphi.shape[0] > 0:
        phi = cphi[i]
        if phi < h:
            dens += wall_sample(tab, phi, h)
            g = wall_sample(dtab, phi, h)
            gx += g * cn[i, 0]
            gy += g * cn[i, 1]
            gz += g * cn[i, 2]
    return dens, gx, gy, gz


# ----------------------------------------------------------------------------------------
# Density constraint: C_i = rho_i / rho0 - 1 (unilateral: only compression is corrected).
# ----------------------------------------------------------------------------------------


@njit(cache=True, nogil=True, parallel=True, fastmath=FAST)
def compute_lambda(
    x, ids, nbr, nbr_count, h, mass, rho0, eps, lam, rho, lo, hi, walls, tab, dtab, cphi, cn
):
    """lambda_i = -C_i / (sum_k |grad_k C_i|^2 + eps); also stores rho_i (walls included)."""
    n = x.shape[0]
    h2 = h * h
    k6 = mass * POLY6 / (h2 * h2 * h2 * h2 * h)  # m * poly6 = k6 * (h^2 - r^2)^3
    ks = mass / rho0 * SPIKY_GRAD / (h2 * h2 * h2)  # (m / rho0) |grad W| = ks * (h - r)^2
    w0 = k6 * h2 * h2 * h2
    inv_rho0 = 1.0 / rho0
    rcoin = 1e-9 * h
    for i in prange(n):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        dens = w0
        gx = 0.0
        gy = 0.0
        gz = 0.0
        sum_g2 = 0.0
        for k in range(nbr_count[i]):
            j = nbr[i, k]
            dx = xi - x[j, 0]
            dy = yi - x[j, 1]
            dz = zi - x[j, 2]
            r2 = dx * dx + dy * dy + dz * dz
            if r2 >= h2:
                continue
            t = h2 - r2
            dens += k6 * t * t * t
            r = math.sqrt(r2)
            u = h - r
            c = ks * u * u
            sum_g2 += c * c
            if r > rcoin:
                c /= r
                # grad_i C_i = -sum_j c r_hat_ij; grad_j C_i = +c r_hat_ij
                gx -= c * dx
                gy -= c * dy
                gz -= c * dz
            else:
                gx -= c * pair_dir(ids[i], ids[j], 0)
                gy -= c * pair_dir(ids[i], ids[j], 1)
                gz -= c * pair_dir(ids[i], ids[j], 2)
        wd, wx, wy, wz = wall_terms(i, xi, yi, zi, lo, hi, walls, tab, dtab, h, cphi, cn)
        dens += wd
        gx += wx * inv_rho0
        gy += wy * inv_rho0
        gz += wz * inv_rho0
        rho[i] = dens
        C = dens * inv_rho0 - 1.0
        if C < 0.0:
            C = 0.0
        lam[i] = -C / (sum_g2 + gx * gx + gy * gy + gz * gz + eps)


@njit(cache=True, nogil=True, parallel=True, fastmath=FAST)
def compute_delta(
    x,
    ids,
    nbr,
    nbr_count,
    lam,
    h,
    mass,
    rho0,
    k_corr,
    n_corr,
    w_dq,
    x_out,
    lo,
    hi,
    walls,
    tab,
    dtab,
    cphi,
    cn,
    clo,
    chi,
):
    """x_out_i = clamp(x_i + dp_i) with dp_i = (m/rho0) sum_j (lambda_i + lambda_j + s_corr) grad W_ij
    + lambda_i grad_i C_wall (Jacobi: every dp_i reads the same x, so x_out is another buffer)."""
    n = x.shape[0]
    h2 = h * h
    ks = mass / rho0 * SPIKY_GRAD / (h2 * h2 * h2)
    k6 = POLY6 / (h2 * h2 * h2 * h2 * h) / w_dq  # poly6 / W(dq) = k6 * (h^2 - r^2)^3
    inv_rho0 = 1.0 / rho0
    rcoin = 1e-9 * h
    for i in prange(n):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        li = lam[i]
        sx = 0.0
        sy = 0.0
        sz = 0.0
        for k in range(nbr_count[i]):
            j = nbr[i, k]
            dx = xi - x[j, 0]
            dy = yi - x[j, 1]
            dz = zi - x[j, 2]
            r2 = dx * dx + dy * dy + dz * dz
            if r2 >= h2:
                continue
            s = li + lam[j]
            if k_corr != 0.0:
                t = h2 - r2
                q = k6 * t * t * t
                if n_corr == 4:
                    q2 = q * q
                    s -= k_corr * q2 * q2
                else:
                    s -= k_corr * q**n_corr
            r = math.sqrt(r2)
            u = h - r
            c = s * ks * u * u
            if r > rcoin:
                c /= r
                sx -= c * dx
                sy -= c * dy
                sz -= c * dz
            else:
                sx -= c * pair_dir(ids[i], ids[j], 0)
                sy -= c * pair_dir(ids[i], ids[j], 1)
                sz -= c * pair_dir(ids[i], ids[j], 2)
        if li != 0.0:
            _, wx, wy, wz = wall_terms(i, xi, yi, zi, lo, hi, walls, tab, dtab, h, cphi, cn)
            sx += li * wx * inv_rho0
            sy += li * wy * inv_rho0
            sz += li * wz * inv_rho0
        x_out[i, 0] = min(max(xi + sx, clo[0]), chi[0])
        x_out[i, 1] = min(max(yi + sy, clo[1]), chi[1])
        x_out[i, 2] = min(max(zi + sz, clo[2]), chi[2])


@njit(cache=True, nogil=True, parallel=True)
def density_only(x, nbr, nbr_count, h, mass, rho, lo, hi, walls, tab, dtab, cphi, cn):
    n = x.shape[0]
    w0 = poly6(0.0, h)
    for i in prange(n):
        wd, _, _, _ = wall_terms(
            i, x[i, 0], x[i, 1], x[i, 2], lo, hi, walls, tab, dtab, h, cphi, cn
        )
        dens = mass * w0 + wd
        for k in range(nbr_count[i]):
            j = nbr[i, k]
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] - x[j, 2]
            dens += mass * poly6(dx * dx + dy * dy + dz * dz, h)
        rho[i] = dens


@njit(cache=True, nogil=True)
def wall_table(spacing, h, mass, m):
    """rho of the rest lattice continued beyond a wall, for a particle phi in [0, h] from it.

    Ghost layers sit at r = spacing / 2, r + spacing, ... behind the wall plane (the
    continuation of a lattice whose first layer is r in front of it); returns the table and
    its derivative d rho / d phi.
    """
    tab = np.zeros(m + 1)
    r = 0.5 * spacing
    k = int(h / spacing) + 2
    for s in range(m + 1):
        phi = h * s / m
        acc = 0.0
        for a in range(-k, k + 1):
            for b in range(-k, k + 1):
                for c in range(0, k + 1):
                    dz = phi + r + c * spacing
                    r2 = (a * spacing) ** 2 + (b * spacing) ** 2 + dz * dz
                    acc += poly6(r2, h)
        tab[s] = mass * acc
    dtab = np.zeros(m + 1)
    for s in range(m + 1):
        s0 = max(s - 1, 0)
        s1 = min(s + 1, m)
        dtab[s] = (tab[s1] - tab[s0]) / (h * (s1 - s0) / m)
    return tab, dtab


# ----------------------------------------------------------------------------------------
# Forces (explicit, before the projection) and the velocity update after it.
# ----------------------------------------------------------------------------------------


@njit(cache=True, nogil=True, parallel=True)
def predict(
    x,
    v,
    xs,
    dt,
    g,
    cohesion,
    com,
    turb_alpha,
    turb_omega,
    flow,
    noise,
    use_noise,
    lo,
    hi,
    v_max,
):
    """v += dt * a (gravity + cohesion + turbulence + flow + noise); x* = x + dt v.

    Returns the number of particles whose speed was clamped to v_max.
    """
    n = x.shape[0]
    clamped = np.zeros(n, dtype=np.int64)
    for i in prange(n):
        ax = g[0] + flow[0]
        ay = g[1] + flow[1]
        az = g[2] + flow[2]
        if cohesion != 0.0:
            cx = com[0] - x[i, 0]
            cy = com[1] - x[i, 1]
            cz = com[2] - x[i, 2]
            dist = math.sqrt(cx * cx + cy * cy + cz * cz)
            ax += cohesion * cx * dist
            ay += cohesion * cy * dist
            az += cohesion * cz * dist
        if turb_alpha != 0.0:
            ax += turb_alpha * math.sin(turb_omega[1] * x[i, 1])
            ay += turb_alpha * math.cos(turb_omega[2] * x[i, 2])
            az += turb_alpha * math.sin(turb_omega[0] * x[i, 0])
        if use_noise:
            ax += noise[i, 0]
            ay += noise[i, 1]
            az += noise[i, 2]
        vx = v[i, 0] + dt * ax
        vy = v[i, 1] + dt * ay
        vz = v[i, 2] + dt * az
        sp2 = vx * vx + vy * vy + vz * vz
        if sp2 > v_max * v_max:
            s = v_max / math.sqrt(sp2)
            vx *= s
            vy *= s
            vz *= s
            clamped[i] = 1
        v[i, 0] = vx
        v[i, 1] = vy
        v[i, 2] = vz
        p = (x[i, 0] + dt * vx, x[i, 1] + dt * vy, x[i, 2] + dt * vz)
        for d in range(3):
            q = p[d]
            if q < lo[d]:
                q = lo[d]
            elif q > hi[d]:
                q = hi[d]
            xs[i, d] = q
    return clamped.sum()


@njit(cache=True, nogil=True, parallel=True)
def update_velocity(x, xs, v_pred, v, dt, lo, hi, mu_bounce):
    """v = (x* - x) / dt; at a domain wall the normal velocity is reflected by -mu_bounce."""
    n = x.shape[0]
    inv_dt = 1.0 / dt
    for i in prange(n):
        for d in range(3):
            vd = (xs[i, d] - x[i, d]) * inv_dt
            vp = v_pred[i, d]
            if xs[i, d] <= lo[d] and vp < 0.0:
                vd = -mu_bounce * vp
            elif xs[i, d] >= hi[d] and vp > 0.0:
                vd = -mu_bounce * vp
            v[i, d] = vd


@njit(cache=True, nogil=True, parallel=True)
def post_solve(
    x,
    v,
    nbr,
    nbr_count,
    h,
    mass,
    rho0,
    rho,
    xsph_c,
    vort_eps,
    surf_alpha,
    r_particle,
    dt,
    omega,
    v_out,
):
    """XSPH viscosity, vorticity confinement and the paper's surface tension, on velocities.

    v_out_i = v_i + c sum_j (m/rho_j)(v_j - v_i) W_ij + dt * (f_vort + f_surface).
    `omega` is scratch (n, 3) for the vorticity.
    """
    n = x.shape[0]
    fac = mass / rho0
    if vort_eps != 0.0:
        for i in prange(n):
            wx = 0.0
            wy = 0.0
            wz = 0.0
            for k in range(nbr_count[i]):
                j = nbr[i, k]
                dx = x[i, 0] - x[j, 0]
                dy = x[i, 1] - x[j, 1]
                dz = x[i, 2] - x[j, 2]
                r = math.sqrt(dx * dx + dy * dy + dz * dz)
                if r <= 1e-12:
                    continue
                c = -fac * spiky_grad_coeff(r, h) / r  # grad_i W = c * (x_i - x_j)
                gx, gy, gz = c * dx, c * dy, c * dz
                ux = v[j, 0] - v[i, 0]
                uy = v[j, 1] - v[i, 1]
                uz = v[j, 2] - v[i, 2]
                # omega_i = sum_j v_ij x grad_j W_ij, grad_j = -grad_i
                wx -= uy * gz - uz * gy
                wy -= uz * gx - ux * gz
                wz -= ux * gy - uy * gx
            omega[i, 0] = wx
            omega[i, 1] = wy
            omega[i, 2] = wz
    for i in prange(n):
        ax = 0.0
        ay = 0.0
        az = 0.0
        ex = 0.0
        ey = 0.0
        ez = 0.0
        wsum = 0.0
        lx = 0.0
        ly = 0.0
        lz = 0.0
        xv0 = 0.0
        xv1 = 0.0
        xv2 = 0.0
        for k in range(nbr_count[i]):
            j = nbr[i, k]
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] - x[j, 2]
            r2 = dx * dx + dy * dy + dz * dz
            r = math.sqrt(r2)
            if xsph_c != 0.0:
                w = mass / rho[j] * poly6(r2, h)
                xv0 += w * (v[j, 0] - v[i, 0])
                xv1 += w * (v[j, 1] - v[i, 1])
                xv2 += w * (v[j, 2] - v[i, 2])
            if vort_eps != 0.0 and r > 1e-12:
                # eta = grad |omega|, approximated with the SPH gradient
                om = math.sqrt(omega[j, 0] ** 2 + omega[j, 1] ** 2 + omega[j, 2] ** 2)
                c = -fac * spiky_grad_coeff(r, h) / r
                ex += om * c * dx
                ey += om * c * dy
                ez += om * c * dz
            if surf_alpha != 0.0:
                # the paper's neighbour weight w_ij = 1 / (1 + |x_i - x_j| / r_particle)
                wij = 1.0 / (1.0 + r / r_particle)
                wsum += wij
                lx += wij * x[j, 0]
                ly += wij * x[j, 1]
                lz += wij * x[j, 2]
        if vort_eps != 0.0:
            en = math.sqrt(ex * ex + ey * ey + ez * ez)
            if en > 1e-12:
                nx_, ny_, nz_ = ex / en, ey / en, ez / en
                wx, wy, wz = omega[i, 0], omega[i, 1], omega[i, 2]
                ax += vort_eps * (ny_ * wz - nz_ * wy)
                ay += vort_eps * (nz_ * wx - nx_ * wz)
                az += vort_eps * (nx_ * wy - ny_ * wx)
        if surf_alpha != 0.0 and wsum > 0.0:
            ax += surf_alpha * (lx / wsum - x[i, 0])
            ay += surf_alpha * (ly / wsum - x[i, 1])
            az += surf_alpha * (lz / wsum - x[i, 2])
        v_out[i, 0] = v[i, 0] + xsph_c * xv0 + dt * ax
        v_out[i, 1] = v[i, 1] + xsph_c * xv1 + dt * ay
        v_out[i, 2] = v[i, 2] + xsph_c * xv2 + dt * az


@njit(cache=True, nogil=True)
def first_bad(x, v):
    """Index of the first particle with a non-finite position or velocity, or -1."""
    for i in range(x.shape[0]):
        for d in range(3):
            if not (math.isfinite(x[i, d]) and math.isfinite(v[i, d])):
                return i
    return -1


@njit(cache=True, nogil=True)
def first_outside(x, lo, hi, tol):
    for i in range(x.shape[0]):
        for d in range(3):
            if x[i, d] < lo[d] - tol or x[i, d] > hi[d] + tol:
                return i
    return -1


@njit(cache=True, nogil=True)
def max_speed(v):
    m = 0.0
    for i in range(v.shape[0]):
        s = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
        if s > m:
            m = s
    return math.sqrt(m)
