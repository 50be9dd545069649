"""The planned grid of a thrown object: it covers where the object goes, and no more than
its energy allows against gravity (issue 15: a thrown snow clump at draft was planned
v0_y T = 1.7 m of headroom and 2.5 M grid nodes, over draft's 2 M limit)."""

import numpy as np

from solvers.colliders import BoundaryCondition, Colliders
from solvers.mpm import (
    PRESETS,
    Box,
    Cylinder,
    ElasticMaterial,
    MPMObject,
    MPMSimulator,
    SnowMaterial,
    plan_domain,
)

G = 9.81
SMALL = PRESETS["draft"].with_(name="small", cells_across=6)


def _ground():
    c = Colliders()
    c.add_plane((0, 0, 0), (0, 1, 0), friction=0.5, condition=BoundaryCondition.SEPARATE)
    return c


def test_thrown_snow_clump_fits_drafts_grid_and_covers_its_flight():
    """physbench's clump (8 cm x 10 cm cylinder) thrown as the plan throws: from x = -0.8 m,
    0.4 m up, at (2.5, 2.0) m/s for 0.85 s, 24 fps, on the ground, at draft."""
    v0 = np.array([2.5, 2.0, 0.0])
    snow = SnowMaterial(E=1.4e5, nu=0.2, rho=400)
    clump = MPMObject("clump", snow, Cylinder((-0.8, 0.4, 0.0), 0.04, 0.1), tuple(v0))
    sim = MPMSimulator([clump], preset="draft", colliders=_ground(), fps=24, duration=0.85)
    plan = sim.plan()  # raised InfeasibleSceneError (2.2 M nodes > 2 M) before the fix
    d = plan.domain
    assert d.n_nodes <= PRESETS["draft"].max_grid_nodes
    lo, hi = d.origin, d.upper
    x = sim.x
    apex = x[:, 1].max() + v0[1] ** 2 / (2 * G)  # the free-flight top, at t = 0.2 s
    assert hi[1] > apex + 0.1 and hi[0] > x[:, 0].max() + v0[0] * 0.85
    assert lo[1] < 0.0  # the ground's boundary layer
    # the headroom: the energy bound |v0|^2 / 2g, the clump's size, the boundary layer
    # (bound + 1 cells) and the rounding up to whole cells (one more); not v0_y T = 1.7 m
    top = x[:, 1].max() + v0 @ v0 / (2 * G) + 0.1 + (PRESETS["draft"].bound + 3) * plan.dx
    assert hi[1] <= top


def test_headroom_is_the_energy_bound_and_a_throw_stays_inside_it():
    """A block thrown straight up rises v0^2 / 2g (0.46 m at 3 m/s) and never reaches
    the planned grid's boundary layer; the plan gives it that, not v0 T = 3 m."""
    v0 = 3.0
    mat = ElasticMaterial(E=2e4, nu=0.3, rho=1000)
    obj = MPMObject("block", mat, Box((0, 0.1, 0), (0.1, 0.2, 0.1)), (0.0, v0, 0.0))
    sim = MPMSimulator([obj], preset=SMALL, colliders=_ground(), fps=30, duration=1.0)
    plan = sim.plan()
    dx, top = plan.dx, plan.domain.upper[1]
    rise = v0**2 / (2 * G)
    assert top <= 0.2 + rise + 0.1 + (SMALL.bound + 3) * dx  # energy bound + size + layer
    free_top = plan_domain([(np.array([0, 0.1, 0]), np.array([0.1, 0.2, 0.1]))],
                           [np.array([[0.0, v0, 0.0]])], np.zeros(3), 1.0, dx, SMALL.bound)  # fmt: skip
    assert free_top.upper[1] > 0.2 + v0 * 1.0  # without gravity v0 T is the reach
    highest = max(float(out.x[:, 1].max()) for out in sim.frames())
    np.testing.assert_allclose(highest, 0.2 + rise, atol=2 * dx)  # the apex, reached
    assert highest < top - (SMALL.bound + 1) * dx  # never in the boundary layer
