"""Accuracy against analytic solutions and invariants (each fails if the physics breaks)."""

import math

import numpy as np
import pytest

from solvers.colliders import BoundaryCondition, Colliders
from solvers.mpm import (
    PRESETS,
    Box,
    ElasticMaterial,
    GaussianFollower,
    GranularMaterial,
    MPMObject,
    MPMSimulator,
    PlasticMaterial,
    deform_covariances,
)
from solvers.mpm.validation import bar_frequency, spinning_cube

G = 9.81
# CI-sized resolution (the preset studies at full size live in benchmarks/mpm_tradeoff.py)
TINY = PRESETS["draft"].with_(name="tiny", cells_across=4)
SMALL = PRESETS["draft"].with_(name="small", cells_across=6)


def test_free_fall_follows_the_parabola():
    """x(t) = x0 + v0 t + g t^2/2; symplectic Euler on the grid adds exactly -g t dt/2."""
    v0 = np.array([0.5, 1.0, -0.2])
    obj = MPMObject(
        "jelly", ElasticMaterial(E=1e4, nu=0.3, rho=1000), Box((0, 1, 0), (0.1, 1.1, 0.1)), v0
    )
    sim = MPMSimulator([obj], preset="draft", fps=60, duration=0.2)
    sim.plan()
    x0 = sim.x.mean(axis=0)
    dts = []
    n = 0
    for _ in range(12):
        before = sim.time
        sim.advance_frame()
        n = sim._substep_in_frame
        dts.append((sim.time - before) / n)
    t = sim.time
    dt = max(dts)
    exact = x0 + v0 * t + 0.5 * np.array([0, -G, 0]) * t * t
    err = np.abs(sim.x.mean(axis=0) - exact)
    # stated error: the time discretisation bound g t dt / 2 (plus float64 round-off)
    assert err[1] <= 0.5 * G * t * dt + 1e-9
    assert err[0] < 1e-9 and err[2] < 1e-9
    assert err[1] > 0.1 * 0.5 * G * t * dt  # the bound is tight, not vacuous
    assert np.allclose(sim.v.mean(axis=0), v0 + np.array([0, -G, 0]) * t, atol=1e-9)
    assert n >= 1


def test_two_blocks_colliding_conserve_momentum():
    mat = ElasticMaterial(E=5e3, nu=0.3, rho=1000)
    a = MPMObject("left", mat, Box((0.0, 0.0, 0.0), (0.1, 0.1, 0.1)), (1.0, 0.0, 0.0))
    b = MPMObject(
        "right",
        ElasticMaterial(E=2e4, nu=0.2, rho=500),
        Box((0.15, 0.02, 0.0), (0.25, 0.12, 0.1)),
        (-0.5, 0, 0),
    )
    sim = MPMSimulator([a, b], preset="draft", gravity=(0, 0, 0), fps=60, duration=0.25)
    sim.plan()
    p0 = sim.diagnostics()["momentum"]
    out = sim.run(12)
    p = out[-1].diagnostics["momentum"]
    scale = np.abs(sim.mass * np.linalg.norm(sim.v, axis=1)).sum()
    assert np.linalg.norm(p - p0) <= 1e-6 * np.linalg.norm(p0)
    # they really collided: the left block was slowed down
    vl = sim.v[out[-1].object_slices["left"]].mean(axis=0)[0]
    assert vl < 0.9 and scale > 0


def _ground(condition, friction=0.0):
    c = Colliders()
    c.add_plane((0, 0, 0), (0, 1, 0), friction=friction, condition=condition, name="ground")
    return c


def test_bouncing_block_never_gains_energy():
    """Undamped elastic block on a frictionless ground: energy <= 1% above the start over 2 s."""
    obj = MPMObject(
        "jelly", ElasticMaterial(E=2e4, nu=0.3, rho=1000), Box((0, 0.1, 0), (0.1, 0.2, 0.1))
    )
    sim = MPMSimulator(
        [obj], preset=SMALL, colliders=_ground(BoundaryCondition.SLIP), fps=30, duration=2.0
    )
    sim.plan()
    m = sim.mass.sum()
    e0 = sim.diagnostics()["total_energy"]
    energies = [out.diagnostics["total_energy"] for out in sim.frames()]
    # energy above the rest state at the ground (potential zero at y=0)
    assert max(energies) <= e0 + 0.01 * abs(e0)
    rest = m * G * 0.05  # centre of mass at half height
    dissipated = (e0 - energies[-1]) / (e0 - rest)
    print(f"numerical dissipation over 2 s: {100 * dissipated:.1f}% of the available energy")
    assert min(sim.x[:, 1]) > -0.5 * sim.plan().dx  # it did not sink through
    assert energies[-1] < e0  # it did hit the ground (and lost some to the grid)


def _bar_frequency(preset):
    r = bar_frequency(preset, L=0.4, width=0.1, E=1e3, rho=10.0, periods=2.5)
    return r["f"], r["f1"]


def test_bar_first_axial_mode_frequency_coarse():
    f, f1 = _bar_frequency(TINY)
    print(f"bar f = {f:.4f} Hz, analytic {f1:.4f} Hz, error {100 * (f / f1 - 1):+.2f}%")
    assert abs(f / f1 - 1) < 0.08


@pytest.mark.slow
def test_bar_first_axial_mode_frequency_standard():
    f, f1 = _bar_frequency("standard")
    assert abs(f / f1 - 1) < 0.05


def _stretch(yield_stress):
    mat = PlasticMaterial(E=1e4, nu=0.3, rho=1000, yield_stress=yield_stress)
    obj = MPMObject("bar", mat, Box((-0.2, -0.05, -0.05), (0.2, 0.05, 0.05)))
    sim = MPMSimulator([obj], preset=TINY, gravity=(0, 0, 0), fps=60, duration=1.5)
    sim.plan()
    sim.v[:, 0] = 1.0 * sim.x[:, 0]  # stretching: 1 /s strain rate at the start
    L0 = np.ptp(sim.x[:, 0])
    lengths = []
    for _ in range(90):
        sim.advance_frame()
        lengths.append(np.ptp(sim.x[:, 0]))
    # mean length over the last second (the bar rings about its rest length)
    return np.mean(lengths[30:]) / L0, sim.Jp.max()


def test_von_mises_bar_keeps_a_permanent_set_only_beyond_yield():
    below, plastic_below = _stretch(1e6)  # far above the stress the stretch produces
    beyond, plastic_beyond = _stretch(100.0)
    assert abs(below - 1) < 0.01 and plastic_below == 0.0
    assert beyond > 1.05 and plastic_beyond > 0.02


def test_gaussians_follow_a_homogeneous_deformation():
    """Under v = L x (APIC reproduces affine fields exactly), F = (I + dt L)^n and
    Sigma_t = F Sigma_0 F^T, also for Gaussians between particles (interpolated)."""
    Lg = np.array([[0.3, 0.5, 0.0], [-0.2, 0.1, 0.0], [0.0, 0.1, -0.25]])
    obj = MPMObject(
        "cube", ElasticMaterial(E=1e-6, nu=0.3, rho=1000), Box((-0.1, -0.1, -0.1), (0.1, 0.1, 0.1))
    )
    sim = MPMSimulator([obj], preset="draft", gravity=(0, 0, 0), fps=30, duration=0.3)
    sim.plan()
    X = sim.x.copy()
    sim.v[:] = X @ Lg.T
    sim.C[:] = Lg
    dt = 2e-3
    for _ in range(100):
        sim.substep(dt)
    # the motion stays homogeneous: fit x = A X + b, every particle's F equals A
    Xh = np.c_[X, np.ones(len(X))]
    sol = np.linalg.lstsq(Xh, sim.x, rcond=None)[0]
    A, b = sol[:3].T, sol[3]
    assert np.abs(Xh @ sol - sim.x).max() < 1e-4
    assert np.abs(A - np.eye(3)).max() > 0.05  # it really deformed
    assert np.allclose(sim.F, A, atol=2e-3)
    S0 = np.diag([1e-4, 4e-4, 9e-4])
    S = deform_covariances(sim.F, np.broadcast_to(S0, sim.F.shape))
    assert np.allclose(S[7], sim.F[7] @ S0 @ sim.F[7].T, rtol=1e-12)
    assert np.allclose(S, A @ S0 @ A.T, atol=2e-3 * 9e-4)
    # Gaussians between the particles (fewer particles than Gaussians) follow the
    # interpolated deformation
    rng = np.random.default_rng(0)
    Xg = rng.uniform(-0.05, 0.05, size=(200, 3))
    fol = GaussianFollower(Xg, X, k=8)
    means, Sg = fol.covariances(sim.x, sim.F, np.broadcast_to(S0, (200, 3, 3)))
    assert np.allclose(means, Xg @ A.T + b, atol=1e-4)
    assert np.allclose(Sg, A @ S0 @ A.T, atol=2e-3 * 9e-4)


def _pile_angle(friction_angle, width=0.1, height=0.1, dx=0.005):
    """A half column (symmetry wall at x = 0) of aspect ratio 1 on a rough ground,
    quasi-2D (slip walls in z): its free corner slides off and leaves a slope."""
    sand = GranularMaterial(E=3e4, nu=0.3, rho=1500, friction_angle=friction_angle)
    depth = 4 * dx
    c = Colliders()
    c.add_plane(
        (0, 0, 0), (0, 1, 0), friction=1.0, condition=BoundaryCondition.STICKY, name="ground"
    )
    c.add_plane((0, 0, 0), (1, 0, 0), condition=BoundaryCondition.SLIP, name="symmetry")
    c.add_plane((0, 0, 0), (0, 0, 1), condition=BoundaryCondition.SLIP, name="front")
    c.add_plane((0, 0, depth), (0, 0, -1), condition=BoundaryCondition.SLIP, name="back")
    obj = MPMObject("sand", sand, Box((0, 0, 0), (width, height, depth)))
    sim = MPMSimulator(
        [obj], preset="draft", colliders=c, fps=20, duration=1.0, dx=dx,
        bounds=((0, 0, 0), (4 * width, 1.2 * height, depth)),
    )  # fmt: skip
    sim.run()
    x, y = sim.x[:, 0], sim.x[:, 1]
    bins = np.arange(0, x.max() + dx, dx)
    h = np.array([y[(x >= a) & (x < a + dx)].max(initial=0) for a in bins])
    top = h.max()
    sel = (h > 0.15 * top) & (h < 0.85 * top)
    slope = np.polyfit(bins[sel], h[sel], 1)[0]
    return math.degrees(math.atan(-slope))


@pytest.mark.slow
def test_sand_column_collapses_to_its_friction_angle():
    angle = _pile_angle(30.0)
    print(f"angle of repose {angle:.1f} deg for a 30 deg friction angle")
    assert abs(angle - 30.0) <= 5.0


def test_snow_compacts_on_impact_and_carries_stress():
    """A snow block hitting the ground compacts plastically (J_p < 1 stays after the
    impact) and its elastic part carries stress (snow is not stress-free). Where the
    rebound pulls the block off the sticky ground it fractures instead (J_p > 1, softer)."""
    from solvers.mpm import SnowMaterial

    snow = SnowMaterial(E=1.4e4, nu=0.2, rho=400)
    obj = MPMObject("snow", snow, Box((0, 0.01, 0), (0.1, 0.11, 0.1)), (0, -3.0, 0))
    sim = MPMSimulator(
        [obj], preset=TINY, colliders=_ground(BoundaryCondition.STICKY), fps=60, duration=0.2
    )
    outs = sim.run()
    assert sim.Jp.min() < 1.0 - 0.5 * snow.theta_c  # permanent compaction
    assert max(o.diagnostics["elastic_energy"] for o in outs) > 0.0
    assert np.abs(sim.tau).max() > 0.0
    assert np.all(np.isfinite(sim.x))
    # singular values of F_E stay in the clamp interval
    s = np.linalg.svd(sim.F, compute_uv=False)
    assert s.max() <= 1 + snow.theta_s + 1e-9 and s.min() >= 1 - snow.theta_c - 1e-9


@pytest.mark.parametrize("model", ["fixed_corotated", "neo_hookean", "stvk_hencky"])
def test_each_elastic_model_rebounds_without_energy_gain(model):
    mat = ElasticMaterial(E=2e4, nu=0.3, rho=1000, model=model)
    obj = MPMObject("jelly", mat, Box((0, 0.02, 0), (0.1, 0.12, 0.1)), (0, -1.0, 0))
    sim = MPMSimulator(
        [obj], preset=TINY, colliders=_ground(BoundaryCondition.SLIP), fps=60, duration=0.3
    )
    sim.plan()
    e0 = sim.diagnostics()["total_energy"]
    outs = sim.run()
    assert max(o.diagnostics["total_energy"] for o in outs) <= e0 + 0.01 * abs(e0)
    assert max(o.diagnostics["elastic_energy"] for o in outs) > 0.0  # it was compressed
    assert (
        max(o.diagnostics["J_max"] for o in outs) < 1.5
        and min(o.diagnostics["J_min"] for o in outs) > 0.5
    )


@pytest.mark.parametrize("model", ["fixed_corotated", "neo_hookean", "stvk_hencky"])
def test_spinning_block_dilates_by_the_exact_centrifugal_amount(model):
    """A free elastic cube spinning at omega settles (about a decaying breathing mode) at the
    mean volumetric strain rho omega^2 I_perp / (3 K V) exactly, for any shape: this checks
    the bulk modulus each model carries and that rotation itself creates no volume."""
    mat = ElasticMaterial(E=1e5, nu=0.3, rho=1000, model=model)
    r = spinning_cube(TINY, mat, omega=3.0, fps=100, duration=1.2)
    eps = r["exact"]
    assert eps == pytest.approx(2.36e-4, rel=0.05)  # the load is well above round-off
    assert np.mean(r["dilatation"]) == pytest.approx(eps, rel=0.01)  # measured within 0.1%
    # and it is still spinning at omega (angular momentum about the centre kept)
    assert r["L"] == pytest.approx(r["L0"], rel=0.02)
