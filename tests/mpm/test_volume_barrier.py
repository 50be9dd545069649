"""The fixed-corotated volume barrier (issue 16): a soft solid under its own weight no
longer collapses towards det F = 0, and nothing changes where J >= FC_BARRIER_J."""

import numpy as np
import pytest

from solvers.colliders import BoundaryCondition, Colliders
from solvers.mpm import Box, ElasticMaterial, MPMObject, MPMSimulator
from solvers.mpm import constitutive as cm
from solvers.mpm import kernels as K

JB = cm.FC_BARRIER_J


def test_barrier_is_c2_at_jb_and_its_derivatives_are_consistent():
    kappa = 2.5e3
    for J in (JB, JB + 1e-3, 1.0, 1.7):
        assert cm.fc_barrier_energy(J, kappa) == 0.0
        assert cm.fc_barrier_dpsi(J, kappa) == 0.0 and cm.fc_barrier_stiffness(J) == 0.0
    # Just below J_b everything vanishes continuously (C2: energy ~ d^3, slope ~ d^2).
    d = 1e-4
    assert cm.fc_barrier_energy(JB - d, kappa) < 1e-10 * kappa
    assert abs(cm.fc_barrier_dpsi(JB - d, kappa)) < 1e-6 * kappa
    assert cm.fc_barrier_stiffness(JB - d) < 1e-3
    h = 1e-7
    for J in np.linspace(0.05, JB - 0.01, 12):
        e = lambda j: cm.fc_barrier_energy(j, kappa)  # noqa: E731
        p = lambda j: cm.fc_barrier_dpsi(j, kappa)  # noqa: E731
        assert p(J) == pytest.approx((e(J + h) - e(J - h)) / (2 * h), rel=1e-5)
        d2 = (p(J + h) - p(J - h)) / (2 * h)
        assert cm.fc_barrier_stiffness(J) == pytest.approx(J * J * d2 / kappa, rel=1e-5)
        assert p(J) < 0  # it always pushes outward


def _svd(F):
    U, s, V = np.empty((3, 3)), np.empty(3), np.empty((3, 3))
    cm.svd3(np.ascontiguousarray(F, dtype=float), U, s, V, np.empty((3, 3, 3)))
    return U, s, V


def test_fixed_corotated_stress_is_the_energy_derivative_under_strong_compression():
    rng = np.random.default_rng(3)
    mu, lam = 1154.0, 1731.0  # E = 3 kPa, nu = 0.3
    for scale in (0.5, 0.65, 0.75, 0.9):
        F = scale * np.eye(3) + 0.05 * rng.normal(size=(3, 3))
        U, s, V = _svd(F)
        tau = np.empty((3, 3))
        cm.kirchhoff_fixed_corotated(F, U, s, V, mu, lam, tau)
        P, h = np.zeros((3, 3)), 1e-6
        for i in range(3):
            for j in range(3):
                Fp, Fm = F.copy(), F.copy()
                Fp[i, j] += h
                Fm[i, j] -= h
                P[i, j] = (
                    cm.energy_fixed_corotated(Fp, *_svd(Fp), mu, lam)
                    - cm.energy_fixed_corotated(Fm, *_svd(Fm), mu, lam)
                ) / (2 * h)
        assert np.allclose(tau, P @ F.T, rtol=1e-5, atol=1e-6 * mu)
        # The SVD-free path used in the kernels gives the same stress.
        fast, R = np.empty((3, 3)), np.empty((3, 3))
        assert cm.kirchhoff_fixed_corotated_polar(F, mu, lam, fast, R)
        assert np.allclose(fast, tau, rtol=0, atol=1e-9 * (mu + lam))


def test_compressive_pressure_grows_without_bound_as_volume_vanishes():
    """Plain fixed corotated tops out (Cauchy pressure <= lam + ...): that is the collapse.
    With the barrier the pressure needed to crush an element grows without bound."""
    mu, lam = 1154.0, 1731.0
    pressures = []
    for J in (0.7, 0.5, 0.3, 0.1, 0.01):
        a = J ** (1 / 3)
        F = a * np.eye(3)
        U, s, V = _svd(F)
        tau = np.empty((3, 3))
        cm.kirchhoff_fixed_corotated(F, U, s, V, mu, lam, tau)
        pressures.append(-tau[0, 0] / J)  # Cauchy pressure
    assert all(b > a for a, b in zip(pressures, pressures[1:]))
    assert pressures[-1] > 50 * (lam + mu)


def test_wave_bound_sees_the_barrier_stiffness():
    m = ElasticMaterial(E=3e3, nu=0.3, rho=1000.0)
    mp = np.stack([m.row()])
    mat = np.zeros(1, np.int32)
    Jp = np.ones(1)
    rest = K.max_wave_speed2(Jp, np.eye(3)[None].copy(), mat, mp)
    assert rest == pytest.approx(m.wave_speed**2)
    squeezed = K.max_wave_speed2(Jp, (0.5 ** (1 / 3) * np.eye(3))[None].copy(), mat, mp)
    assert squeezed == pytest.approx(rest * (1 + cm.fc_barrier_stiffness(0.5)))
    assert squeezed > 1.5 * rest


def _resting_gelatin_cube(E: float, model: str, frames: int) -> list[float]:
    """A 20 cm cube of gelatin (rho 1000, nu 0.3) released 1 mm above the ground, draft."""
    c = Colliders()
    c.add_plane(
        (0, 0, 0), (0, 1, 0), friction=0.5, condition=BoundaryCondition.SEPARATE, name="ground"
    )
    box = Box((-0.1, 0.001, -0.1), (0.1, 0.201, 0.1))
    obj = MPMObject("gel", ElasticMaterial(E=E, nu=0.3, rho=1000.0, model=model), box, (0, 0, 0))
    sim = MPMSimulator([obj], preset="draft", colliders=c, fps=30, duration=frames / 30)
    return [out.diagnostics["J_min"] for out in sim.frames()]


def test_soft_gelatin_cube_resting_on_the_ground_keeps_its_volume():
    """E = 3 kPa: its own weight (rho g h = 2 kPa at the base) exceeds what plain fixed
    corotated can carry; before the barrier J_min fell to 0.22 within 6 frames (and to 0
    at E = 1 kPa). Neo-Hookean's log J gives 0.45 on the same scene."""
    jmin = _resting_gelatin_cube(3e3, "fixed_corotated", 15)
    assert min(jmin) > 0.4
    assert min(_resting_gelatin_cube(3e3, "neo_hookean", 15)) > 0.4
