"""Accuracy against analytic states and experiments (issue 6, "Accuracy tests")."""

import numpy as np
import pytest

from solvers.pbd import Domain, FluidVolume, PBFSolver, lattice_constants
from solvers.pbd import kernels as K
from solvers.pbd.validation import MARTIN_MOYCE_225, dam_break, hydrostatic_column


def test_lattice_mass_gives_rest_density_inside_and_at_walls():
    # a 9^3 lattice in a box that fits it exactly: every particle, also at faces, sees ~rho0
    d = 0.02
    s = PBFSolver(
        [FluidVolume.box((0, 0, 0), (9 * d, 9 * d, 9 * d))],
        particle_radius=d / 2,
        domain=Domain((0, 0, 0), (9 * d, 9 * d, 9 * d)),
    )
    s.plan(2, 30)
    s._allocate()
    _, _, rho = s.density_error()
    x = s.positions
    inner = np.all((x > 2.5 * d) & (x < 6.5 * d), axis=1)
    assert np.allclose(rho[inner], 1000.0, rtol=1e-9)
    # a face particle (one wall, not an edge) sees the wall's ghost lattice: rho0 too
    face = (np.abs(x[:, 0] - d / 2) < 1e-9) & np.all(
        (x[:, 1:] > 2.5 * d) & (x[:, 1:] < 6.5 * d), axis=1
    )
    assert face.sum() > 0 and np.allclose(rho[face], 1000.0, rtol=1e-6)


def test_kernels_normalised():
    # poly6 integrates to 1 over its support; lattice mass matches rho0 * spacing^3 closely
    h = 1.0
    r = np.linspace(0, h, 20001)
    w = np.array([K.poly6(q * q, h) for q in r])
    assert np.trapezoid(4 * np.pi * r**2 * w, r) == pytest.approx(1.0, rel=1e-6)
    m, _ = lattice_constants(0.5, 1.0, 1000.0)
    assert m == pytest.approx(1000.0 * 0.5**3, rel=0.05)


def test_hydrostatic_column_at_rest_standard():
    res = hydrostatic_column("standard", seconds=2.0)
    assert res["err_mean"] < 0.01, res["err_mean"]
    assert res["drift"] < 0.01, res["drift"]
    v = res["final"].velocities
    assert np.isfinite(v).all()
    assert res["final"].diagnostics.iterations == 4


def test_dam_break_matches_martin_moyce():
    res = dam_break("standard", n_across=20)
    # the leading edge of the bulk (99.5th percentile of x) within 10% at every data point
    assert np.all(np.abs(res["err_bulk"]) < 0.10), res["err_bulk"]
    # the very first particle runs ahead early (inviscid flow, no gate): within 20%, reported in docs
    assert np.all(np.abs(res["err_front"]) < 0.20), res["err_front"]
    # the surge really travelled: Z goes from 1 to about 3 by T = 2.5
    assert res["bulk"][0] == pytest.approx(1.0, abs=0.05)
    assert np.interp(MARTIN_MOYCE_225[-1, 0], res["T"], res["bulk"]) > 2.7
