"""Constitutive models and return mappings, checked against their definitions."""

import math

import numpy as np
import pytest

from solvers.errors import ConfigError
from solvers.mpm import (
    ElasticMaterial,
    GranularMaterial,
    MPMObject,
    PlasticMaterial,
    SnowMaterial,
    Sphere,
)
from solvers.mpm import constitutive as cm
from solvers.mpm import kernels as K
from solvers.mpm.constitutive import svd3

RNG = np.random.default_rng(7)


def _svd(F):
    U, s, V = np.empty((3, 3)), np.empty(3), np.empty((3, 3))
    svd3(np.ascontiguousarray(F, dtype=float), U, s, V, np.empty((3, 3, 3)))
    return U, s, V


@pytest.mark.parametrize("trial", range(40))
def test_svd3_reconstructs_rotation_variant(trial):
    F = np.eye(3) + 0.6 * RNG.normal(size=(3, 3))
    if trial % 4 == 0:
        F[:, 0] *= -1.0  # inverted element
    if trial % 7 == 0:
        F[:, 2] = F[:, 1] * 0.5  # rank 2
    U, s, V = _svd(F)
    assert np.allclose(U @ np.diag(s) @ V.T, F, atol=1e-10)
    assert np.allclose(U.T @ U, np.eye(3), atol=1e-10) and np.allclose(
        V.T @ V, np.eye(3), atol=1e-10
    )
    assert np.linalg.det(U) == pytest.approx(1.0) and np.linalg.det(V) == pytest.approx(1.0)
    assert s[0] >= s[1] >= abs(s[2]) - 1e-12
    assert np.sign(s[2]) == np.sign(np.linalg.det(F)) or abs(np.linalg.det(F)) < 1e-12


MODELS = [
    (cm.FIXED_COROTATED, cm.kirchhoff_fixed_corotated, cm.energy_fixed_corotated),
    (cm.NEO_HOOKEAN, cm.kirchhoff_neo_hookean, cm.energy_neo_hookean),
    (cm.STVK_HENCKY, cm.kirchhoff_stvk_hencky, cm.energy_stvk_hencky),
]


@pytest.mark.parametrize("model,kirchhoff,energy", MODELS)
def test_kirchhoff_stress_is_energy_derivative(model, kirchhoff, energy):
    """tau = (d psi / d F) F^T by central differences, and zero stress at rest."""
    mu, lam = 3.0e4, 5.0e4
    for _ in range(5):
        F = np.eye(3) + 0.2 * RNG.normal(size=(3, 3))
        U, s, V = _svd(F)
        tau = np.empty((3, 3))
        kirchhoff(F, U, s, V, mu, lam, tau)
        P = np.zeros((3, 3))
        h = 1e-6
        for i in range(3):
            for j in range(3):
                Fp, Fm = F.copy(), F.copy()
                Fp[i, j] += h
                Fm[i, j] -= h
                P[i, j] = (energy(Fp, *_svd(Fp), mu, lam) - energy(Fm, *_svd(Fm), mu, lam)) / (
                    2 * h
                )
        assert np.allclose(tau, P @ F.T, rtol=1e-5, atol=1e-3 * mu * 1e-3)
        # the shared dispatch gives the same thing
        tau2 = np.empty((3, 3))
        cm.kirchhoff(model, F, U, s, V, mu, lam, tau2)
        assert np.allclose(tau, tau2)
    U, s, V = _svd(np.eye(3))
    tau = np.empty((3, 3))
    kirchhoff(np.eye(3), U, s, V, mu, lam, tau)
    assert np.allclose(tau, 0.0, atol=1e-9)


def test_fixed_corotated_polar_fast_path_equals_the_svd_path():
    """The SVD-free stress used for purely elastic fixed-corotated particles: the same tau as
    the SVD path wherever it accepts F (det F > POLAR_MIN_J), and it declines the rest."""
    mu, lam = 3.7e4, 5.5e4
    accepted = declined = 0
    for amp in (1e-7, 1e-3, 0.1, 0.5, 1.5):
        for _ in range(60):
            F = np.eye(3) + amp * RNG.normal(size=(3, 3))
            tau, R = np.full((3, 3), np.nan), np.empty((3, 3))
            ok = cm.kirchhoff_fixed_corotated_polar(F, mu, lam, tau, R)
            if np.linalg.det(F) <= cm.POLAR_MIN_J:
                assert not ok and np.isnan(tau).all()  # declined, nothing written
                declined += 1
                continue
            assert ok
            accepted += 1
            U, s, V = _svd(F)
            ref = np.empty((3, 3))
            cm.kirchhoff_fixed_corotated(F, U, s, V, mu, lam, ref)
            assert np.allclose(tau, ref, rtol=0, atol=1e-10 * (mu + lam))
            assert np.allclose(R, U @ V.T, atol=1e-10) and np.allclose(R.T @ R, np.eye(3))
    assert accepted > 200 and declined > 5  # both branches ran
    # an inverted element goes to the SVD path (its rotation-variant R has det +1)
    F = np.diag([1.0, 1.0, -0.5])
    assert not cm.kirchhoff_fixed_corotated_polar(F, mu, lam, np.empty((3, 3)), np.empty((3, 3)))


def test_neo_hookean_direct_stress_equals_the_svd_path():
    mu, lam = 3.7e4, 5.5e4
    for trial in range(60):
        F = np.eye(3) + 0.5 * RNG.normal(size=(3, 3))
        if trial % 5 == 0:
            F[:, 0] *= -1.0  # inverted: both floor J the same way
        tau = np.empty((3, 3))
        cm.kirchhoff_neo_hookean_direct(F, mu, lam, tau)
        U, s, V = _svd(F)
        ref = np.empty((3, 3))
        cm.kirchhoff_neo_hookean(F, U, s, V, mu, lam, ref)
        assert np.allclose(
            tau, ref, rtol=0, atol=1e-9 * (mu + lam) * max(1.0, np.abs(F).max() ** 2)
        )


def test_von_mises_projects_onto_the_yield_surface():
    mu, sy = 1e5, 2e3
    sig = np.array([1.05, 0.99, 0.97])
    state = cm.return_von_mises(sig, 0.0, mu, sy, 0.0)
    e = np.log(sig)
    dev = e - e.mean()
    assert 2 * mu * np.linalg.norm(dev) == pytest.approx(math.sqrt(2 / 3) * sy, rel=1e-9)
    assert state > 0
    assert np.log(sig).sum() == pytest.approx(np.log([1.05, 0.99, 0.97]).sum())  # volume kept
    small = np.array([1.001, 1.0, 0.999])
    before = small.copy()
    assert cm.return_von_mises(small, 0.0, mu, sy, 0.0) == 0.0
    assert np.array_equal(small, before)  # inside the surface: untouched
    # hardening raises the surface
    sig2 = np.array([1.05, 0.99, 0.97])
    cm.return_von_mises(sig2, 0.01, mu, sy, 1e6)
    assert np.linalg.norm(np.log(sig2) - np.log(sig2).mean()) > np.linalg.norm(dev)


def test_drucker_prager_cone_and_tension_tip():
    mat = GranularMaterial(E=1e5, nu=0.3, rho=1500, friction_angle=30.0)
    mu, lam, a = mat.mu, mat.lam, mat.dp_alpha
    # compression with too much shear: projected onto the cone |dev| = -alpha (3 lam + 2 mu)/(2 mu) tr
    sig = np.exp(np.array([0.02, -0.01, -0.05]))
    cm.return_drucker_prager(sig, 0.0, mu, lam, a, 0.0)
    e = np.log(sig)
    tr = e.sum()
    assert tr < 0
    assert np.linalg.norm(e - tr / 3) == pytest.approx(
        -(3 * lam + 2 * mu) / (2 * mu) * tr * a, rel=1e-9
    )
    # tension: stress free (sig = 1) without cohesion
    sig = np.array([1.02, 1.01, 1.0])
    cm.return_drucker_prager(sig, 0.0, mu, lam, a, 0.0)
    assert np.allclose(sig, 1.0)
    # cohesion lets the material keep some tension
    coh = GranularMaterial(E=1e5, nu=0.3, rho=1500, friction_angle=30.0, cohesion=500.0)
    sig = np.array([1.02, 1.01, 1.0])
    ceps = coh.row()[cm.COL_COHESION_STRAIN]
    cm.return_drucker_prager(sig, 0.0, mu, lam, a, ceps)
    assert np.log(sig).sum() == pytest.approx(ceps, rel=1e-9)


def test_snow_clamps_hardens_and_has_stress():
    m = SnowMaterial(E=1.4e5, nu=0.2, rho=400)
    sig = np.array([1.1, 0.9, 1.0])
    jp = cm.return_snow(sig, 1.0, m.theta_c, m.theta_s)
    assert np.allclose(sig, [1 + m.theta_s, 1 - m.theta_c, 1.0])
    assert jp == pytest.approx(1.1 * 0.9 / ((1 + m.theta_s) * (1 - m.theta_c)))
    # compaction (J_p < 1) hardens
    assert cm.snow_hardening(0.9, m.hardening) == pytest.approx(math.exp(1.0))
    # up to the cap of 10 (reached at J_p = 1 - ln 10 / xi = 0.770; docs/mpm.md, issue 18),
    # and the wave bound sees the same capped stiffness as the stress
    assert cm.snow_hardening(0.8, m.hardening) == pytest.approx(math.exp(2.0))
    assert cm.snow_hardening(0.6, m.hardening) == pytest.approx(cm.HARDEN_MAX) == 10.0
    assert cm.snow_hardening(1.5, m.hardening) == pytest.approx(math.exp(-5.0))
    mp = m.row()[None, :]
    F = np.eye(3)[None].repeat(2, 0)
    c2 = K.max_wave_speed2(np.array([1.0, 0.6]), F, np.zeros(2, np.int32), mp)
    assert c2 == pytest.approx(10.0 * (m.lam + 2 * m.mu) / m.rho)
    # and the elastic part still carries stress (fixed corotated)
    U, s, V = np.eye(3), sig.copy(), np.eye(3)
    tau = np.empty((3, 3))
    cm.kirchhoff_fixed_corotated(np.diag(s), U, s, V, m.mu, m.lam, tau)
    assert np.abs(tau).max() > 0.01 * m.mu


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(E=0.0, nu=0.3, rho=1000), "E"),
        (dict(E=-1.0, nu=0.3, rho=1000), "E"),
        (dict(E=1e5, nu=0.5, rho=1000), "nu"),
        (dict(E=1e5, nu=-0.1, rho=1000), "nu"),
        (dict(E=1e5, nu=0.3, rho=0.0), "rho"),
        (dict(E=float("nan"), nu=0.3, rho=1000), "E"),
    ],
)
def test_bad_parameters_name_the_object_and_field(kwargs, field):
    with pytest.raises(ConfigError, match=rf"object 'jelly'.*{field}="):
        ElasticMaterial(**kwargs, name="jelly")
    with pytest.raises(ConfigError, match="object 'bar'.*yield_stress"):
        PlasticMaterial(E=1e5, nu=0.3, rho=1000, yield_stress=-1.0, name="bar")


def test_object_revalidates_under_its_name():
    m = ElasticMaterial(E=1e5, nu=0.3, rho=1000)
    obj = MPMObject("cube", m, Sphere((0, 0, 0), 0.1))
    assert obj.material.name == "cube"
    with pytest.raises(ConfigError, match="object 'sand'.*friction_angle"):
        GranularMaterial(E=1e5, nu=0.3, rho=1500, friction_angle=95.0, name="sand")
