"""Constitutive models and return mappings, as Numba functions with one shared signature.

Every elastic model is ``kirchhoff(F, U, sig, V, mu, lam) -> tau`` (the Kirchhoff stress
tau = P F^T, a 3x3 array) and ``energy(F, U, sig, V, mu, lam) -> psi`` (energy density per
reference volume), so models are swappable by id. Every return mapping takes the trial
elastic F (already decomposed) and the plastic state and returns the projected F_E and the
new plastic state. The SVD is computed once per particle and shared by all of them.

Ids (columns of the material table built in ``materials.py``):
  elastic:    FIXED_COROTATED=0, NEO_HOOKEAN=1, STVK_HENCKY=2, J_FLUID=3
  plasticity: NONE=0, VON_MISES=1, DRUCKER_PRAGER=2, SNOW=3
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .svd import svd3_analytic

FIXED_COROTATED = 0
NEO_HOOKEAN = 1
STVK_HENCKY = 2
J_FLUID = 3

PLASTIC_NONE = 0
VON_MISES = 1
DRUCKER_PRAGER = 2
SNOW = 3

# Material table columns (float64 array (n_materials, N_COLUMNS)).
COL_ELASTIC = 0
COL_PLASTIC = 1
COL_MU = 2
COL_LAM = 3
COL_RHO = 4
COL_YIELD = 5
COL_HARDENING = 6
COL_DP_ALPHA = 7
COL_COHESION_STRAIN = 8
COL_THETA_C = 9
COL_THETA_S = 10
COL_XI = 11
COL_BULK = 12
N_COLUMNS = 13

# Singular values are kept above this in logarithms (Hencky, Drucker-Prager, Neo-Hookean's
# log J): an inverted or crushed particle then gets a large restoring stress, not a NaN.
SIG_FLOOR = 1e-6
# The snow hardening factor h = exp(xi (1 - J_p)) is clamped to [exp(-HARDEN_EXP_MAX),
# HARDEN_MAX], a physics choice: Stomakhin et al. 2013 leave h unbounded, Hu et al. 2018
# (MLS-MPM, Taichi's mpm99 snow) clamp it to [0.1, 5]. Unbounded, the most compacted
# particle of a snowball (J_p ~ 0.6 after the impact, h ~ 54) set the wave bound of every
# particle: 7.4x fresh snow's wave speed, 2.36x the substeps of the capped run (docs/mpm.md,
# issue 18). 10, not 5: at 5 the brittle theta_s = 2.5e-3 snow no longer powders (55 vs 230
# fragments, tests/mpm/test_granular_snow.py); 10 keeps every snow test's assertion. The wave
# bound (kernels.max_wave_speed2) sees the clamped h, as the stress does: CFL safety unchanged.
HARDEN_EXP_MAX = 10.0
HARDEN_MAX = 10.0
HARDEN_LOG_MAX = math.log(HARDEN_MAX)


@njit(cache=True, nogil=True)
def _sym_eig3(A, Q, w):
    """Eigen-decomposition of a symmetric 3x3 A by cyclic Jacobi (A is overwritten).

    Deterministic (fixed sweep order, stops when the off-diagonal vanishes in float64).
    Q receives the eigenvectors in columns, w the eigenvalues.
    """
    for i in range(3):
        for j in range(3):
            Q[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(12):
        off = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
        scale = A[0, 0] * A[0, 0] + A[1, 1] * A[1, 1] + A[2, 2] * A[2, 2]
        if off <= 1e-26 * scale:
            break
        for pq in range(3):
            if pq == 0:
                p, q = 0, 1
            elif pq == 1:
                p, q = 0, 2
            else:
                p, q = 1, 2
            apq = A[p, q]
            if apq == 0.0:
                continue
            theta = (A[q, q] - A[p, p]) / (2.0 * apq)
            t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
            if theta < 0.0:
                t = -t
            c = 1.0 / math.sqrt(t * t + 1.0)
            s = t * c
            for k in range(3):
                akp = A[k, p]
                akq = A[k, q]
                A[k, p] = c * akp - s * akq
                A[k, q] = s * akp + c * akq
            for k in range(3):
                apk = A[p, k]
                aqk = A[q, k]
                A[p, k] = c * apk - s * aqk
                A[q, k] = s * apk + c * aqk
            for k in range(3):
                qkp = Q[k, p]
                qkq = Q[k, q]
                Q[k, p] = c * qkp - s * qkq
                Q[k, q] = s * qkp + c * qkq
    for i in range(3):
        w[i] = A[i, i]


def svd_workspace() -> np.ndarray:
    """Scratch for svd3 (allocate once per thread / chunk, not per particle)."""
    return np.empty((3, 3, 3))


@njit(cache=True, nogil=True)
def svd3_jacobi(F, U, sig, V, work):
    """Rotation-variant SVD F = U diag(sig) V^T with det U = det V = +1, by cyclic Jacobi
    on F^T F (the solver's SVD until issue 18; kept as the reference that svd3 is tested
    and benchmarked against).

    sig is sorted descending; sig[2] carries the sign of det F (an inverted element has
    sig[2] < 0), as MPM return mappings expect. work: svd_workspace() scratch.
    """
    A = work[0]
    Q = work[1]
    fv = work[2]
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += F[k, i] * F[k, j]
            A[i, j] = s
    _sym_eig3(A, Q, sig)
    # sort eigenpairs descending
    o0, o1, o2 = 0, 1, 2
    if sig[o1] > sig[o0]:
        o0, o1 = o1, o0
    if sig[o2] > sig[o0]:
        o0, o2 = o2, o0
    if sig[o2] > sig[o1]:
        o1, o2 = o2, o1
    for i in range(3):
        V[i, 0] = Q[i, o0]
        V[i, 1] = Q[i, o1]
        V[i, 2] = Q[i, o2]
    # det V = +1
    detV = (
        V[0, 0] * (V[1, 1] * V[2, 2] - V[1, 2] * V[2, 1])
        - V[0, 1] * (V[1, 0] * V[2, 2] - V[1, 2] * V[2, 0])
        + V[0, 2] * (V[1, 0] * V[2, 1] - V[1, 1] * V[2, 0])
    )
    if detV < 0.0:
        for i in range(3):
            V[i, 2] = -V[i, 2]
    # u_j = F v_j / |F v_j| for j = 0, 1 (Gram-Schmidt), u_2 = u_0 x u_1
    for j in range(3):
        for i in range(3):
            fv[i, j] = F[i, 0] * V[0, j] + F[i, 1] * V[1, j] + F[i, 2] * V[2, j]
    n0 = math.sqrt(fv[0, 0] ** 2 + fv[1, 0] ** 2 + fv[2, 0] ** 2)
    if n0 > 1e-300:
        for i in range(3):
            U[i, 0] = fv[i, 0] / n0
    else:
        U[0, 0], U[1, 0], U[2, 0] = 1.0, 0.0, 0.0
    d = U[0, 0] * fv[0, 1] + U[1, 0] * fv[1, 1] + U[2, 0] * fv[2, 1]
    u1x = fv[0, 1] - d * U[0, 0]
    u1y = fv[1, 1] - d * U[1, 0]
    u1z = fv[2, 1] - d * U[2, 0]
    n1 = math.sqrt(u1x * u1x + u1y * u1y + u1z * u1z)
    if n1 <= 1e-12 * max(n0, 1e-300):
        # rank <= 1: any unit vector orthogonal to u0
        ax, ay, az = U[0, 0], U[1, 0], U[2, 0]
        if abs(ax) < 0.9:
            u1x, u1y, u1z = 0.0 - ax * ax, -ay * ax, -az * ax
            u1x += 1.0
        else:
            u1x, u1y, u1z = -ax * ay, 1.0 - ay * ay, -az * ay
        n1 = math.sqrt(u1x * u1x + u1y * u1y + u1z * u1z)
    U[0, 1], U[1, 1], U[2, 1] = u1x / n1, u1y / n1, u1z / n1
    U[0, 2] = U[1, 0] * U[2, 1] - U[2, 0] * U[1, 1]
    U[1, 2] = U[2, 0] * U[0, 1] - U[0, 0] * U[2, 1]
    U[2, 2] = U[0, 0] * U[1, 1] - U[1, 0] * U[0, 1]
    sig[0] = n0
    sig[1] = U[0, 1] * fv[0, 1] + U[1, 1] * fv[1, 1] + U[2, 1] * fv[2, 1]
    sig[2] = U[0, 2] * fv[0, 2] + U[1, 2] * fv[1, 2] + U[2, 2] * fv[2, 2]


# The solver's SVD: the closed-form one (solvers/mpm/svd.py), about 1.8x faster than
# svd3_jacobi in a micro-benchmark (327 vs 591 ns, CPU time, loaded machine) and as accurate
# (2e-15 against numpy; tests/mpm/test_svd.py). Same signature and
# conventions; work is unused.
svd3 = svd3_analytic


@njit(cache=True, nogil=True)
def _usvt(U, s0, s1, s2, V, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = U[i, 0] * s0 * V[j, 0] + U[i, 1] * s1 * V[j, 1] + U[i, 2] * s2 * V[j, 2]


@njit(cache=True, nogil=True)
def _det3(F) -> float:
    return (
        F[0, 0] * (F[1, 1] * F[2, 2] - F[1, 2] * F[2, 1])
        - F[0, 1] * (F[1, 0] * F[2, 2] - F[1, 2] * F[2, 0])
        + F[0, 2] * (F[1, 0] * F[2, 1] - F[1, 1] * F[2, 0])
    )


# ----------------------------------------------------------------------------------------
# Elastic models: kirchhoff(F, U, sig, V, mu, lam, tau) writes tau; energy(...) -> psi.
# ----------------------------------------------------------------------------------------


# Fixed corotated alone cannot carry a large compression: its Kirchhoff pressure
# lam (J - 1) J is bounded (by lam / 4, at J = 1/2) and its shear term by mu / 2 per
# direction, so a soft solid whose own weight exceeds that (a 20 cm gelatin cube with
# E = 3 kPa: rho g h = 2 kPa at its base) collapses towards J = 0 and inverts. Below
# FC_BARRIER_J the energy gains the IPC log barrier
#     psi_b(J) = -kappa (J - J_b)^2 log(J / J_b),  kappa = lam + 2 mu,
# C2 at J_b (zero energy, stress and stiffness there, so nothing changes for J >= J_b) and
# unbounded as J -> 0: a crushed element pushes back the way Neo-Hookean's lam log J
# does. Its current-configuration stiffness J^2 psi_b'' (at most about kappa) is added
# to the wave bound that sets the substep (fc_barrier_stiffness, kernels.max_wave_speed2).
FC_BARRIER_J = 0.8


@njit(cache=True, nogil=True)
def fc_barrier_dpsi(J, kappa) -> float:
    """d psi_b / dJ of the fixed-corotated volume barrier (0 for J >= FC_BARRIER_J)."""
    if J >= FC_BARRIER_J:
        return 0.0
    J = max(J, SIG_FLOOR)
    d = J - FC_BARRIER_J
    return -kappa * (2.0 * d * math.log(J / FC_BARRIER_J) + d * d / J)


@njit(cache=True, nogil=True)
def fc_barrier_stiffness(J) -> float:
    """J^2 psi_b''(J) / kappa: the barrier's stiffness in the current configuration, as a
    fraction of kappa = lam + 2 mu (0 for J >= FC_BARRIER_J; about 1 at J = 0.5)."""
    if J >= FC_BARRIER_J:
        return 0.0
    J = max(J, SIG_FLOOR)
    d = J - FC_BARRIER_J
    return J * J * (-2.0 * math.log(J / FC_BARRIER_J) - 4.0 * d / J) + d * d


@njit(cache=True, nogil=True)
def fc_barrier_energy(J, kappa) -> float:
    if J >= FC_BARRIER_J:
        return 0.0
    J = max(J, SIG_FLOOR)
    d = J - FC_BARRIER_J
    return -kappa * d * d * math.log(J / FC_BARRIER_J)


@njit(cache=True, nogil=True)
def fc_pressure(J, mu, lam) -> float:
    """The isotropic part of the fixed-corotated Kirchhoff stress: lam (J - 1) J plus the
    barrier's J psi_b'(J) (J floored like Neo-Hookean's log J for inverted elements)."""
    Jb = max(J, SIG_FLOOR)
    return lam * (J - 1.0) * J + Jb * fc_barrier_dpsi(J, lam + 2.0 * mu)


@njit(cache=True, nogil=True)
def kirchhoff_fixed_corotated(F, U, sig, V, mu, lam, tau):
    """tau = 2 mu (F - R) F^T + (lam (J - 1) J + J psi_b'(J)) I, R = U V^T (Stomakhin 2012,
    plus the volume barrier above)."""
    J = sig[0] * sig[1] * sig[2]
    # (F - R) F^T = U (S - I) S U^T
    a0 = 2.0 * mu * (sig[0] - 1.0) * sig[0]
    a1 = 2.0 * mu * (sig[1] - 1.0) * sig[1]
    a2 = 2.0 * mu * (sig[2] - 1.0) * sig[2]
    _usvt(U, a0, a1, a2, U, tau)
    p = fc_pressure(J, mu, lam)
    for i in range(3):
        tau[i, i] += p


@njit(cache=True, nogil=True)
def energy_fixed_corotated(F, U, sig, V, mu, lam) -> float:
    J = sig[0] * sig[1] * sig[2]
    return (
        mu * ((sig[0] - 1.0) ** 2 + (sig[1] - 1.0) ** 2 + (sig[2] - 1.0) ** 2)
        + 0.5 * lam * (J - 1.0) ** 2
        + fc_barrier_energy(J, lam + 2.0 * mu)
    )


# The polar fast path below handles F with det F above this (and Newton converging within
# POLAR_MAX_ITER); anything more distorted, inverted or degenerate goes through svd3.
POLAR_MIN_J = 0.05
POLAR_MAX_ITER = 12


@njit(cache=True, nogil=True)
def kirchhoff_fixed_corotated_polar(F, mu, lam, tau, X) -> bool:
    """The fixed-corotated stress without an SVD: R from the polar decomposition F = R S by
    Newton's iteration X <- (X + X^-T) / 2 (quadratic; 3-4 steps for the near-identity F of
    most substeps), then tau = 2 mu (F - R) F^T + fc_pressure(J) I. For det F > 0, R equals
    svd3's U V^T, so this is the same stress as kirchhoff_fixed_corotated to round-off.

    Returns False, writing nothing, where it does not apply (det F <= POLAR_MIN_J, or no
    convergence): the caller then takes the SVD path. X: 3x3 scratch, receives R.
    """
    J = _det3(F)
    if not J > POLAR_MIN_J:
        return False
    x00, x01, x02 = F[0, 0], F[0, 1], F[0, 2]
    x10, x11, x12 = F[1, 0], F[1, 1], F[1, 2]
    x20, x21, x22 = F[2, 0], F[2, 1], F[2, 2]
    ok = False
    for _ in range(POLAR_MAX_ITER):
        # X^-T = cofactor(X) / det X
        c00 = x11 * x22 - x12 * x21
        c01 = x12 * x20 - x10 * x22
        c02 = x10 * x21 - x11 * x20
        c10 = x02 * x21 - x01 * x22
        c11 = x00 * x22 - x02 * x20
        c12 = x01 * x20 - x00 * x21
        c20 = x01 * x12 - x02 * x11
        c21 = x02 * x10 - x00 * x12
        c22 = x00 * x11 - x01 * x10
        h = 0.5 / (x00 * c00 + x01 * c01 + x02 * c02)
        n00, n01, n02 = 0.5 * x00 + h * c00, 0.5 * x01 + h * c01, 0.5 * x02 + h * c02
        n10, n11, n12 = 0.5 * x10 + h * c10, 0.5 * x11 + h * c11, 0.5 * x12 + h * c12
        n20, n21, n22 = 0.5 * x20 + h * c20, 0.5 * x21 + h * c21, 0.5 * x22 + h * c22
        d = max(
            abs(n00 - x00), abs(n01 - x01), abs(n02 - x02),
            abs(n10 - x10), abs(n11 - x11), abs(n12 - x12),
            abs(n20 - x20), abs(n21 - x21), abs(n22 - x22),
        )  # fmt: skip
        x00, x01, x02 = n00, n01, n02
        x10, x11, x12 = n10, n11, n12
        x20, x21, x22 = n20, n21, n22
        if d < 1e-9:  # quadratic: the next step would move it by < 1e-17
            ok = True
            break
    if not ok:
        return False
    X[0, 0], X[0, 1], X[0, 2] = x00, x01, x02
    X[1, 0], X[1, 1], X[1, 2] = x10, x11, x12
    X[2, 0], X[2, 1], X[2, 2] = x20, x21, x22
    p = fc_pressure(J, mu, lam)
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += (F[i, k] - X[i, k]) * F[j, k]
            tau[i, j] = 2.0 * mu * s + (p if i == j else 0.0)
    return True


@njit(cache=True, nogil=True)
def kirchhoff_neo_hookean(F, U, sig, V, mu, lam, tau):
    """tau = mu (F F^T - I) + lam log(J) I (compressible Neo-Hookean)."""
    J = max(sig[0] * sig[1] * sig[2], SIG_FLOOR)
    a0 = mu * (sig[0] * sig[0] - 1.0)
    a1 = mu * (sig[1] * sig[1] - 1.0)
    a2 = mu * (sig[2] * sig[2] - 1.0)
    _usvt(U, a0, a1, a2, U, tau)
    p = lam * math.log(J)
    for i in range(3):
        tau[i, i] += p


@njit(cache=True, nogil=True)
def kirchhoff_neo_hookean_direct(F, mu, lam, tau):
    """kirchhoff_neo_hookean without an SVD (F F^T = U S^2 U^T, J = det F): the same stress
    for every F, inverted included (J is floored the same way)."""
    J = max(_det3(F), SIG_FLOOR)
    p = lam * math.log(J)
    for i in range(3):
        for j in range(3):
            s = F[i, 0] * F[j, 0] + F[i, 1] * F[j, 1] + F[i, 2] * F[j, 2]
            tau[i, j] = mu * (s - (1.0 if i == j else 0.0)) + (p if i == j else 0.0)


@njit(cache=True, nogil=True)
def energy_neo_hookean(F, U, sig, V, mu, lam) -> float:
    J = max(sig[0] * sig[1] * sig[2], SIG_FLOOR)
    lj = math.log(J)
    return (
        0.5 * mu * (sig[0] ** 2 + sig[1] ** 2 + sig[2] ** 2 - 3.0) - mu * lj + 0.5 * lam * lj * lj
    )


@njit(cache=True, nogil=True)
def kirchhoff_stvk_hencky(F, U, sig, V, mu, lam, tau):
    """tau = U (2 mu eps + lam tr(eps) I) U^T with the Hencky strain eps = log(sig)."""
    e0 = math.log(max(sig[0], SIG_FLOOR))
    e1 = math.log(max(sig[1], SIG_FLOOR))
    e2 = math.log(max(sig[2], SIG_FLOOR))
    tr = e0 + e1 + e2
    _usvt(U, 2.0 * mu * e0 + lam * tr, 2.0 * mu * e1 + lam * tr, 2.0 * mu * e2 + lam * tr, U, tau)


@njit(cache=True, nogil=True)
def energy_stvk_hencky(F, U, sig, V, mu, lam) -> float:
    e0 = math.log(max(sig[0], SIG_FLOOR))
    e1 = math.log(max(sig[1], SIG_FLOOR))
    e2 = math.log(max(sig[2], SIG_FLOOR))
    tr = e0 + e1 + e2
    return mu * (e0 * e0 + e1 * e1 + e2 * e2) + 0.5 * lam * tr * tr


@njit(cache=True, nogil=True)
def kirchhoff(model, F, U, sig, V, mu, lam, tau):
    """Dispatch on the elastic model id (the shared signature)."""
    if model == FIXED_COROTATED:
        kirchhoff_fixed_corotated(F, U, sig, V, mu, lam, tau)
    elif model == NEO_HOOKEAN:
        kirchhoff_neo_hookean(F, U, sig, V, mu, lam, tau)
    else:
        kirchhoff_stvk_hencky(F, U, sig, V, mu, lam, tau)


@njit(cache=True, nogil=True)
def energy(model, F, U, sig, V, mu, lam) -> float:
    if model == FIXED_COROTATED:
        return energy_fixed_corotated(F, U, sig, V, mu, lam)
    elif model == NEO_HOOKEAN:
        return energy_neo_hookean(F, U, sig, V, mu, lam)
    return energy_stvk_hencky(F, U, sig, V, mu, lam)


# ----------------------------------------------------------------------------------------
# Return mappings: project (U, sig, V) of the trial F_E in place; return the new plastic state.
# ----------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def return_von_mises(sig, state, mu, yield_stress, hardening) -> float:
    """von Mises on the Hencky strain; state = accumulated equivalent plastic strain.

    Yield when |tau_dev| = 2 mu |eps_dev| > sqrt(2/3) sigma_y, sigma_y = yield + H * state.
    """
    e0 = math.log(max(sig[0], SIG_FLOOR))
    e1 = math.log(max(sig[1], SIG_FLOOR))
    e2 = math.log(max(sig[2], SIG_FLOOR))
    m = (e0 + e1 + e2) / 3.0
    d0, d1, d2 = e0 - m, e1 - m, e2 - m
    n = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    sy = yield_stress + hardening * state
    k = math.sqrt(2.0 / 3.0)
    dg = n - k * sy / (2.0 * mu)
    if dg <= 0.0 or n == 0.0:
        return state
    # with linear hardening the consistent increment shrinks by 1/(1 + H/(3 mu))
    dg = dg / (1.0 + hardening / (3.0 * mu))
    f = dg / n
    sig[0] = math.exp(e0 - f * d0)
    sig[1] = math.exp(e1 - f * d1)
    sig[2] = math.exp(e2 - f * d2)
    return state + k * dg


@njit(cache=True, nogil=True)
def return_drucker_prager(sig, state, mu, lam, alpha, c_eps) -> float:
    """Drucker-Prager sand (Klar et al. 2016) on the Hencky strain, cohesion as a cone shift,
    with the volume correction of Tampubolon et al. 2017.

    c_eps >= 0 is the volumetric (tensile) strain the cone apex is moved to, so a cohesive
    material carries tension up to c_eps * (lam + 2 mu / 3). state: v_c, the log volume
    the tension tip projection has taken away (>= 0). Klar's map forgets it: sand that
    separates and falls back together is stress-free at the dilated volume and pushes back
    from there, so every separation leaves it looser (artificial volume gain). Here the
    trial strain gets v_c / 3 per axis back first, so the sand recompresses stress-free to
    the volume it had before it separated; v_c returns to 0 once that volume is reached.
    """
    e0 = math.log(max(sig[0], SIG_FLOOR)) - c_eps / 3.0 + state / 3.0
    e1 = math.log(max(sig[1], SIG_FLOOR)) - c_eps / 3.0 + state / 3.0
    e2 = math.log(max(sig[2], SIG_FLOOR)) - c_eps / 3.0 + state / 3.0
    tr = e0 + e1 + e2
    m = tr / 3.0
    d0, d1, d2 = e0 - m, e1 - m, e2 - m
    n = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if tr >= 0.0:
        # tension beyond the apex: project to the tip (stress free, or the cohesion limit)
        # and remember the volume taken away (pure compression, n = 0, is inside the cone:
        # Klar's map sent it to the tip too)
        sig[0] = sig[1] = sig[2] = math.exp(c_eps / 3.0)
        return max(tr, 0.0)
    dg = n + (3.0 * lam + 2.0 * mu) / (2.0 * mu) * tr * alpha
    if dg > 0.0:  # implies n > 0
        f = dg / n
        e0 -= f * d0
        e1 -= f * d1
        e2 -= f * d2
    sig[0] = math.exp(e0 + c_eps / 3.0)
    sig[1] = math.exp(e1 + c_eps / 3.0)
    sig[2] = math.exp(e2 + c_eps / 3.0)
    return 0.0


@njit(cache=True, nogil=True)
def return_snow(sig, state, theta_c, theta_s) -> float:
    """Stomakhin 2013: clamp the singular values of F_E to [1 - theta_c, 1 + theta_s];
    what is clamped away goes into J_p (state)."""
    j_before = sig[0] * sig[1] * sig[2]
    for i in range(3):
        sig[i] = min(max(sig[i], 1.0 - theta_c), 1.0 + theta_s)
    j_after = sig[0] * sig[1] * sig[2]
    return state * j_before / j_after


@njit(cache=True, nogil=True)
def snow_inside(F, theta_c, theta_s) -> bool:
    """True when every singular value of F lies strictly inside (1 - theta_c, 1 + theta_s)
    and det F > 0: then return_snow clamps nothing (F_E and J_p stay as they are), so
    the caller may skip the SVD. Without one: the eigenvalues of C = F^T F are the
    squared singular values, and they all exceed a = (1 - theta_c)^2 (lie below
    b = (1 + theta_s)^2) iff C - a I (b I - C) is positive definite, which Sylvester's
    criterion decides from three leading minors each."""
    if not _det3(F) > 0.0:
        return False
    c00 = F[0, 0] * F[0, 0] + F[1, 0] * F[1, 0] + F[2, 0] * F[2, 0]
    c11 = F[0, 1] * F[0, 1] + F[1, 1] * F[1, 1] + F[2, 1] * F[2, 1]
    c22 = F[0, 2] * F[0, 2] + F[1, 2] * F[1, 2] + F[2, 2] * F[2, 2]
    c01 = F[0, 0] * F[0, 1] + F[1, 0] * F[1, 1] + F[2, 0] * F[2, 1]
    c02 = F[0, 0] * F[0, 2] + F[1, 0] * F[1, 2] + F[2, 0] * F[2, 2]
    c12 = F[0, 1] * F[0, 2] + F[1, 1] * F[1, 2] + F[2, 1] * F[2, 2]
    for k in range(2):
        if k == 0:  # C - a I
            a = (1.0 - theta_c) * (1.0 - theta_c)
            d0, d1, d2, o01, o02, o12 = c00 - a, c11 - a, c22 - a, c01, c02, c12
        else:  # b I - C
            b = (1.0 + theta_s) * (1.0 + theta_s)
            d0, d1, d2, o01, o02, o12 = b - c00, b - c11, b - c22, -c01, -c02, -c12
        if not d0 > 0.0:
            return False
        if not d0 * d1 - o01 * o01 > 0.0:
            return False
        det = (
            d0 * (d1 * d2 - o12 * o12) - o01 * (o01 * d2 - o12 * o02) + o02 * (o01 * o12 - d1 * o02)
        )
        if not det > 0.0:
            return False
    return True


@njit(cache=True, nogil=True)
def elastic_fast(model, F, mu, lam, tau, X) -> bool:
    """The SVD-free Kirchhoff stress where the model has one (fixed corotated: the polar
    path, which declines inverted or degenerate F; Neo-Hookean: F F^T); False, writing
    nothing, where the caller must take the SVD path. X: 3x3 scratch."""
    if model == NEO_HOOKEAN:
        kirchhoff_neo_hookean_direct(F, mu, lam, tau)
        return True
    if model == FIXED_COROTATED:
        return kirchhoff_fixed_corotated_polar(F, mu, lam, tau, X)
    return False


@njit(cache=True, nogil=True)
def snow_hardening(state, xi) -> float:
    """exp(xi (1 - J_p)), clamped to [exp(-HARDEN_EXP_MAX), HARDEN_MAX]."""
    e = xi * (1.0 - state)
    e = min(max(e, -HARDEN_EXP_MAX), HARDEN_LOG_MAX)
    return math.exp(e)
