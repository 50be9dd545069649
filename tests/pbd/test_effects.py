"""The paper's extra effects: each off unless asked, each doing what it says."""

import numpy as np
import pytest

from solvers.errors import ConfigError
from solvers.pbd import Domain, FluidEffects, FluidMaterial, FluidVolume, PBFSolver

ZERO_G = (0.0, 0.0, 0.0)
BOX = Domain((-1, -1, -1), (1, 1, 1))


def _blob(effects, *, material=None, gravity=ZERO_G, frames=16, **kw):
    s = PBFSolver(
        [FluidVolume.box((-0.04, -0.04, -0.04), (0.04, 0.04, 0.04), **kw)],
        material=material,
        effects=effects,
        preset="draft",
        particle_radius=0.005,
        gravity=gravity,
        domain=BOX,
    )
    return s, s.run(frames, 30)


def _rg(x):
    return float(np.sqrt(((x - x.mean(0)) ** 2).sum(1).mean()))


def test_effects_off_by_default():
    assert FluidEffects().active == []
    assert FluidEffects(cohesion=1.0, noise=0.1).active == ["cohesion", "noise"]


def test_cohesion_pulls_a_splash_back_together():
    # a blob bursting outward at 0.5 m/s: cohesion toward the centre of mass turns it around
    rng = np.random.default_rng(0)
    p = rng.normal(size=(400, 3)) * 0.02
    v = p / 0.02 * 0.5

    def run(alpha):
        s = PBFSolver(
            [FluidVolume.points(p)],
            effects=FluidEffects(cohesion=alpha),
            preset="draft",
            particle_radius=0.005,
            gravity=ZERO_G,
            domain=BOX,
        )
        s.plan(31, 30)
        s._allocate()
        s.v[: s.n] = v[s.ids[: s.n]]
        rg = [_rg(s.positions)]
        for _ in range(30):
            s.step_frame(1 / 30)
            rg.append(_rg(s.positions))
        return np.array(rg)

    off, on = run(0.0), run(400.0)
    assert off[-1] > 2 * off[0]  # without cohesion the splash keeps spreading
    assert (
        on.max() > on[0] and on[-1] < 0.6 * on.max()
    )  # with it the radius of gyration shrinks again
    assert on[-1] < off[-1] / 2


def test_turbulence_adds_energy_zero_when_off():
    mat = FluidMaterial(tensile_k=0.0)  # a lattice at rest is then an exact equilibrium
    _, off = _blob(FluidEffects(), material=mat)
    ke_off = max(float((v**2).sum()) for v in off.velocities)
    assert ke_off < 1e-20
    _, on = _blob(FluidEffects(turbulence=2.0, turbulence_omega=(20.0, 20.0, 20.0)), material=mat)
    ke_on = [float((v**2).sum()) for v in on.velocities]
    assert ke_on[-1] > 1e-3 and ke_on[-1] > ke_on[1]


def test_flow_drives_the_centre_of_mass():
    s, res = _blob(FluidEffects(flow=0.5, flow_direction=(0, 0, 2)), frames=11)
    t = (len(res.positions) - 1) / 30
    dt = t / sum(d.substeps for d in res.diagnostics[1:])
    dz = res.positions[-1][:, 2].mean() - res.positions[0][:, 2].mean()
    # symplectic Euler: z = a t (t + dt) / 2; the pair forces inside the blob cancel
    assert dz == pytest.approx(0.5 * 0.5 * t * (t + dt), rel=1e-6)
    dx = res.positions[-1][:, 0].mean() - res.positions[0][:, 0].mean()
    assert abs(dx) < 1e-6


def test_noise_is_seeded():
    a = _blob(FluidEffects(noise=1.0, noise_seed=1), frames=4)[1].positions[-1]
    b = _blob(FluidEffects(noise=1.0, noise_seed=1), frames=4)[1].positions[-1]
    c = _blob(FluidEffects(noise=1.0, noise_seed=2), frames=4)[1].positions[-1]
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_surface_tension_rounds_a_slab():
    # a flat slab in zero g: the pull toward the local neighbour centre contracts it (smaller
    # radius of gyration) and thickens it
    def run(alpha):
        s = PBFSolver(
            [FluidVolume.box((-0.05, -0.015, -0.05), (0.05, 0.015, 0.05))],
            effects=FluidEffects(surface_tension=alpha),
            preset="draft",
            particle_radius=0.005,
            gravity=ZERO_G,
            domain=BOX,
        )
        x = s.run(21, 30).positions[-1]
        return _rg(x), float(np.ptp(x[:, 1]))

    rg0, t0 = run(0.0)
    rg1, t1 = run(300.0)
    assert rg1 < 0.97 * rg0 and t1 > t0


def test_effect_options_validated():
    with pytest.raises(ConfigError, match="cohesion"):
        FluidEffects(cohesion=-1)
    with pytest.raises(ConfigError, match="flow_direction"):
        FluidEffects(flow=1.0, flow_direction=(0, 0, 0))
    with pytest.raises(ConfigError, match="turbulence_omega"):
        FluidEffects(turbulence_omega=(1, 2))
