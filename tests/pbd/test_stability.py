"""Stability at the extremes (issue 6)."""

import warnings

import numpy as np
import pytest

from solvers.errors import InfeasibleSceneError, SimulationError
from solvers.pbd import Domain, Emitter, FluidVolume, PBFSolver

TANK = Domain((0, 0, 0), (0.2, 0.3, 0.2))


def _column(**kw):
    return PBFSolver(
        [FluidVolume.box((0.0, 0.0, 0.0), (0.08, 0.16, 0.08))],
        particle_radius=0.005,
        domain=TANK,
        **kw,
    )


@pytest.mark.parametrize("iters", [1, 100])
def test_iterations_1_to_100(iters):
    s = _column(preset="draft", iterations=iters)
    res = s.run(4, 30)
    assert all(np.isfinite(p).all() for p in res.positions)
    assert res.diagnostics[-1].iterations == iters
    # more iterations hold the density better
    assert res.diagnostics[-1].density_error_mean < (0.5 if iters == 1 else 0.02)


def test_large_frame_dt_gets_substeps():
    s = _column(preset="standard")
    res = s.run(4, 30)  # dt = 1/30 s per frame
    assert all(d.substeps >= 8 for d in res.diagnostics[1:])  # max_dt = 1/240
    assert all(np.isfinite(p).all() for p in res.positions)
    fast = PBFSolver(
        [FluidVolume.box((0, 0, 0), (0.04, 0.04, 0.04), velocity=(3.0, 0, 0))],
        particle_radius=0.005,
        domain=Domain((0, 0, 0), (1, 0.2, 0.2)),
    )
    d = fast.run(2, 30).diagnostics[1]
    assert d.substeps >= np.ceil(3.0 / 30 / (0.4 * 0.01))  # the CFL count, not just max_dt


def test_all_particles_at_one_point_separate():
    p = np.full((64, 3), 0.1)
    s = PBFSolver(
        [FluidVolume.points(p)],
        preset="draft",
        particle_radius=0.005,
        domain=TANK,
        gravity=(0, 0, 0),
    )
    res = s.run(6, 30)
    x = res.positions[-1]
    assert np.isfinite(x).all() and np.isfinite(res.velocities[-1]).all()
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(64, 1)]
    assert d.min() > 1e-4  # no two particles still coincide
    assert np.abs(x.mean(0) - 0.1).max() < 0.01  # pushed apart about their common centre


def test_single_particle_free_fall_then_floor():
    s = PBFSolver([FluidVolume.points([[0.1, 0.25, 0.1]])], preset="standard", domain=TANK)
    res = s.run(7, 60)
    t = res.diagnostics[3].time
    # symplectic Euler per substep: y = y0 - g t (t + dt) / 2
    dt = t / sum(d.substeps for d in res.diagnostics[1:4])
    assert res.positions[3][0, 1] == pytest.approx(0.25 - 9.81 * t * (t + dt) / 2, rel=1e-9)
    s2 = PBFSolver([FluidVolume.points([[0.1, 0.05, 0.1]])], preset="standard", domain=TANK)
    x = s2.run(31, 30).positions[-1]
    assert x[0, 1] == pytest.approx(0.01)  # resting on the floor at one radius


def test_50_m_per_s_injection_clamped_with_counted_warning():
    em = Emitter(center=(0.1, 0.25, 0.1), direction=(0, -1, 0), radius=0.01, speed=50.0, budget=200)
    s = PBFSolver([], [em], preset="draft", particle_radius=0.005, domain=TANK)
    with pytest.warns(RuntimeWarning, match="clamped"):
        res = s.run(4, 30)
    assert sum(d.speed_clamped for d in res.diagnostics) > 0
    assert all(np.isfinite(p).all() for p in res.positions)
    assert max(d.max_speed for d in res.diagnostics) < 50.0


def test_50_m_per_s_injection_clear_error():
    em = Emitter(center=(0.1, 0.25, 0.1), direction=(0, -1, 0), radius=0.01, speed=50.0, budget=200)
    s = PBFSolver([], [em], preset="draft", particle_radius=0.005, domain=TANK, overspeed="error")
    with pytest.raises(InfeasibleSceneError, match="50 m/s"):
        s.plan(4, 30)


def test_nan_stops_with_frame_and_particle():
    s = _column(preset="draft")
    s.plan(4, 30)
    s.step_frame(1 / 30)
    s.v[5, 1] = np.nan
    bad = int(s.ids[5])
    with pytest.raises(SimulationError) as e:
        s.step_frame(1 / 30)
    assert e.value.frame == 1 and e.value.particle == bad and e.value.object == "fluid"


def test_particles_never_leave_the_domain():
    s = PBFSolver(
        [FluidVolume.box((0.0, 0.1, 0.0), (0.06, 0.2, 0.06), velocity=(4.0, 3.0, -2.0))],
        particle_radius=0.005,
        preset="draft",
        domain=TANK,
        material=None,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = s.run(16, 30)
    lo, hi = np.array(TANK.lo), np.array(TANK.hi)
    for p in res.positions:
        assert np.all(p >= lo + 0.005 - 1e-12) and np.all(p <= hi - 0.005 + 1e-12)
