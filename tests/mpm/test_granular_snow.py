"""Granular column collapse and snow fracture at small sizes (issue 18).

The full tables are benchmarks/granular_collapse.py and benchmarks/snow_fragments.py; these
tests run the same scenes (solvers/mpm/granular_validation.py) at a few cells across, and
fail if the run-out stops growing with the aspect ratio the way the experiments' laws say,
if sliding sand is braked beyond Coulomb friction, or if the snowball's fragment count
stops growing with theta_c and falling with theta_s as measured (docs/mpm.md says why that
theta_c trend is the model's, and the opposite of the issue's expectation).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers.mpm import PRESETS, Box, ElasticMaterial, MPMObject, MPMSimulator
from solvers.mpm import constitutive as cm
from solvers.mpm.granular_validation import (
    SNOW,
    collapse_law,
    column_collapse,
    fragment_count,
    snowball_impact,
)

# 4 cells across the column's half width: the trend, not the draft accuracy
TINY = PRESETS["draft"].with_(name="tiny", cells_across=4)


def test_collapse_laws_are_the_published_fits():
    assert collapse_law("axisymmetric", 1.0) == pytest.approx((1.24, 0.88))
    assert collapse_law("axisymmetric", 0.5) == pytest.approx((0.62, 0.5))
    assert collapse_law("axisymmetric", 4.0) == pytest.approx((3.2, 0.88 * 4 ** (1 / 6)))
    assert collapse_law("planar", 1.0) == pytest.approx((1.2, 1.0))
    assert collapse_law("planar", 8.0) == pytest.approx((1.9 * 4.0, 8**0.4))


@pytest.mark.parametrize(
    "geometry, top, low",
    [
        # the a^(2/3) and a^(2/5) regimes of Lube et al. 2005
        ("planar", 0.6, 0.5),
        # from the 1.24 a regime (a = 1) to the 1.6 a^(1/2) one (a = 4); measured 0.61 ->
        # 2.00 (3.3x, law 2.6x): at 4 cells across the squat column's run-out is half the
        # law's (docs/mpm.md: the squat-column deficit), hence the looser lower band
        ("axisymmetric", 0.4, 0.4),
    ],
)
def test_runout_grows_with_the_aspect_ratio_like_the_law(geometry, top, low):
    """A tall column (a = 4) runs out much further than a squat one (a = 1), by about the
    law's ratio, and its final height grows slowly, far below the initial 4 r0."""
    lo = column_collapse(geometry, 1.0, TINY)
    hi = column_collapse(geometry, 4.0, TINY)
    for a, r in ((1, lo), (4, hi)):
        print(
            f"{geometry} a={a}: run-out {r['runout']:.2f} (law {r['runout_law']:.2f}), "
            f"height {r['height']:.2f} ({r['height_law']:.2f})"
        )
    ratio = hi["runout"] / lo["runout"]
    law_ratio = hi["runout_law"] / lo["runout_law"]
    assert 0.6 * law_ratio < ratio < 1.5 * law_ratio
    assert lo["height"] < hi["height"] < top * 4.0
    for r in (lo, hi):  # coarse, so a loose band around the law
        assert low < r["runout"] / r["runout_law"] < 1.3
        assert 0.7 < r["height"] / r["height_law"] < 1.2


@pytest.mark.parametrize("geometry", ["planar", "axisymmetric"])
def test_squat_columns_are_resolved_across_their_height(geometry):
    """The presets' resolution rule (docs/mpm.md "Presets"): cells_across counts grid cells
    across the object's SMALLEST extent, so a squat column (a = 0.5) gets as many cells
    across its height as a tall one (a = 2) across its half width. Resolving it by r0
    instead left the squat column 2-4 cells deep at draft and its run-out 40-50% short."""
    n = TINY.cells_across
    for a in (0.5, 2.0):
        r = column_collapse(geometry, a, TINY, t_max=1.0 / 30.0)
        assert r["dx"] == pytest.approx(min(a, 1.0) * 0.05 / n)
        assert r["h0"] / r["dx"] == pytest.approx(max(a, 1.0) * n)
    # the same rule for any scene's object: a flat slab is resolved across its thickness
    slab = MPMObject(
        "slab", ElasticMaterial(E=1e4, nu=0.3, rho=1000), Box((0, 0, 0), (0.2, 0.025, 0.2))
    )
    assert MPMSimulator([slab], preset=TINY, duration=0.1).plan().dx == pytest.approx(0.025 / n)


def test_sand_slab_slides_its_coulomb_distance():
    """The grid and the APIC transfer do not damp granular flow (issue 18's candidate
    "damping from APIC at coarse dx"): a sand slab 2 cells thick launched at 1 m/s along
    a Coulomb 0.5 ground stops (v = 0) with its centre of mass v0^2 / (2 mu g) = 102 mm
    on, plus the little its shearing adds (measured 105 mm at draft, 103 mm at standard)."""
    from solvers.mpm.granular_validation import slab_slide

    r = slab_slide("draft")
    print(f"slid {r['travel'] * 1e3:.1f} mm, rigid block {r['rigid'] * 1e3:.1f} mm")
    assert abs(r["v_end"]) < 0.01
    assert 0.99 * r["rigid"] < r["travel"] < 1.08 * r["rigid"]


def test_geostatic_start_is_at_rest_inside_the_cone():
    """initial="geostatic": the column starts from the stress of sand at rest in its
    container (Jaky's K0 = 1 - sin(phi)): tau_yy = -rho g depth, tau_xx = tau_zz = K0
    tau_yy, and the Drucker-Prager return map leaves that state alone (inside the cone)."""
    from solvers.mpm.granular_validation import SAND, _geostatic
    from solvers.mpm.materials import GranularMaterial
    from solvers.mpm.shapes import Box
    from solvers.mpm.simulator import MPMObject, MPMSimulator

    m = GranularMaterial(**SAND)
    h0 = 0.1
    sim = MPMSimulator(
        [MPMObject("sand", m, Box((0, 0, 0), (0.05, h0, 0.05)))], preset=TINY, duration=0.1
    )
    sim.plan()
    _geostatic(sim, m, h0, 0.0)
    depth = h0 - sim.x[:, 1]
    k0 = 1.0 - math.sin(math.radians(SAND["friction_angle"]))
    assert np.allclose(sim.tau[:, 1, 1], -m.rho * 9.81 * depth, rtol=1e-9, atol=1e-9)
    assert np.allclose(sim.tau[:, 0, 0], k0 * sim.tau[:, 1, 1], rtol=1e-9, atol=1e-9)
    assert np.allclose(sim.tau[:, 2, 2], k0 * sim.tau[:, 1, 1], rtol=1e-9, atol=1e-9)
    i = int(np.argmax(depth))
    sig = np.diag(sim.F[i]).copy()
    before = sig.copy()
    cm.return_drucker_prager(sig, 0.0, m.mu, m.lam, m.dp_alpha, 0.0)
    assert np.allclose(sig, before, rtol=0, atol=1e-15)


def test_drucker_prager_volume_correction_recompresses_stress_free():
    """Tampubolon et al. 2017: sand pulled apart (projected to the tip) remembers the
    volume it lost, and comes back to its old volume without pushing back."""
    mu, lam, alpha = 3.8e4, 5.8e4, 0.33
    sig = np.array([1.03, 1.02, 1.01])  # separation: stress free, log volume kept
    vc = cm.return_drucker_prager(sig, 0.0, mu, lam, alpha, 0.0)
    assert np.allclose(sig, 1.0)
    assert vc == pytest.approx(math.log(1.03 * 1.02 * 1.01))
    # half of it squeezed back: still stress free, half still owed
    s = math.exp(-0.5 * vc / 3)
    sig = np.array([s, s, s])
    vc2 = cm.return_drucker_prager(sig, vc, mu, lam, alpha, 0.0)
    assert np.allclose(sig, 1.0) and vc2 == pytest.approx(0.5 * vc)
    # more than all of it: compressed by exactly the excess, and nothing owed any more
    s = math.exp(-(vc2 + 0.003) / 3)
    sig = np.array([s, s, s])
    vc3 = cm.return_drucker_prager(sig, vc2, mu, lam, alpha, 0.0)
    assert vc3 == 0.0
    assert np.log(sig).sum() == pytest.approx(-0.003, rel=1e-9)
    # pure compression is inside the cone (Klar's map sent it to the tip)
    sig = np.full(3, math.exp(-0.01))
    cm.return_drucker_prager(sig, 0.0, mu, lam, alpha, 0.0)
    assert np.allclose(np.log(sig), -0.01)


def test_fragment_count_is_connected_components_at_1p5_spacings():
    s = 0.01
    a = np.stack(np.meshgrid(*[np.arange(3) * s] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = np.concatenate([a, a + [0.1, 0, 0], a + [0, 0.0 + 2 * s + 1.4 * s, 0]])
    n, sizes = fragment_count(x, s)
    assert n == 2 and list(sizes) == [54, 27]  # 1.4 s apart: linked; 0.1 m: separate
    n, _ = fragment_count(x, s, link=1.3)
    assert n == 3


# 4 cells across the snowball (280 particles), thrown at 5 m/s: Stomakhin's snow at 2.5e-2
# stays one piece at this size, softer snow does not
def _pieces(theta_c: float) -> int:
    r = snowball_impact(TINY, speed=5.0, snow={**SNOW, "theta_c": theta_c}, duration=0.25)
    return r["fragments"]


def test_snow_breaks_into_more_pieces_as_theta_c_grows():
    """Measured trend (benchmarks/snow_fragments.py, docs/mpm.md): a larger critical
    compression theta_c lets the snow compress elastically instead of compacting, so it
    does not harden (exp(xi (1 - J_p)) stays <= 1) and the impact's stretching softens
    it into more pieces (280 particles: 1, 68, 252 fragments for 2.5e-2, 5e-2, 1e-1; 1, 59,
    252 before the hardening cap constitutive.HARDEN_MAX)."""
    n = [_pieces(tc) for tc in (2.5e-2, 5e-2, 1e-1)]
    print("fragments for theta_c 2.5e-2, 5e-2, 1e-1:", n)
    assert n[0] < n[1] < n[2]
    assert n[0] <= 3 and n[2] > 100


def test_snow_breaks_into_fewer_pieces_as_theta_s_grows():
    """Stomakhin et al. 2013: the critical stretch and compression set when snow starts to
    break, larger = chunky, smaller = powdery. The stretch half of that holds here (280
    particles, 5 m/s: 232 fragments, the largest 1%, at theta_s = 2.5e-3 (230 before the
    hardening cap); one piece at 7.5e-3, 2e-2, 5e-2); theta_c alone goes the other way (the test above)."""
    n = [
        snowball_impact(TINY, speed=5.0, snow={**SNOW, "theta_s": ts}, duration=0.25)["fragments"]
        for ts in (2.5e-3, 7.5e-3, 2e-2)
    ]
    print("fragments for theta_s 2.5e-3, 7.5e-3, 2e-2:", n)
    assert n[0] >= n[1] >= n[2]
    assert n[0] > 100 and n[2] <= 3


@pytest.mark.slow
def test_paper_snowball_chips_at_draft():
    """Stomakhin's parameters, draft (8 cells across, 2,176 particles), 5 m/s at 45
    degrees onto the ground: pieces break off (measured with the hardening cap of 10:
    64 fragments, 11 of >= 8 particles, the largest 87%; 6, 4, 97% before it). It does
    not shatter at this size (docs/mpm.md)."""
    r = snowball_impact("draft", speed=5.0)
    big = int((r["sizes"] >= PRESETS["draft"].ppc ** 3).sum())
    print(f"{r['fragments']} fragments, {big} of >= 8 particles, largest {r['sizes'][0]}")
    assert r["fragments"] >= 4
    assert big >= 3
