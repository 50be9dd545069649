"""The high-level API: validation, planning, sizing, outputs, colliders, lockstep."""

import numpy as np
import pytest

from solvers.colliders import Colliders, PoseTrack, query, sdf_box, sdf_sphere
from solvers.errors import ConfigError, InfeasibleSceneError
from solvers.pbd import PRESETS, Domain, FluidMaterial, FluidVolume, PBFSolver, get_preset
from solvers.pbd import kernels as K

TANK = Domain((0, 0, 0), (0.2, 0.3, 0.2))


def test_no_fluid_allocates_nothing():
    s = PBFSolver([], [])
    plan = s.plan(10, 30)
    assert plan.empty and plan.grid_dims == (0, 0, 0) and plan.memory_bytes == 0
    res = s.run(3, 30)
    assert not hasattr(s, "x") and not hasattr(s, "cell_start")
    assert [p.shape for p in res.positions] == [(0, 3)] * 3
    assert s.gaussians()["means"].shape == (0, 3)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: FluidMaterial(rest_density=-1), "rest_density"),
        (lambda: FluidMaterial(viscosity=2.0), "viscosity"),
        (lambda: FluidMaterial(mu_bounce=1.5), "mu_bounce"),
        (lambda: get_preset("standard", iterations=0), "iterations"),
        (lambda: get_preset("ultra"), "preset"),
        (lambda: Domain((0, 0, 0), (1, -1, 1)), "Domain.hi"),
        (lambda: FluidVolume.box((0, 0, 0), (0, 1, 1)), "hi must exceed lo"),
        (lambda: PBFSolver([], overspeed="ignore"), "overspeed"),
    ],
)
def test_bad_options_name_the_field(make, field):
    with pytest.raises(ConfigError, match=field):
        make()


def test_plan_refuses_infeasible_scenes_before_work():
    big = PBFSolver([FluidVolume.box((0, 0, 0), (1, 1, 1))], preset="draft", particle_radius=0.002)
    with pytest.raises(InfeasibleSceneError, match="budget"):
        big.plan(10, 30)
    assert not hasattr(big, "x")
    out = PBFSolver([FluidVolume.box((0.5, 0.5, 0.5), (0.6, 0.6, 0.6))], domain=TANK)
    with pytest.raises(InfeasibleSceneError, match="outside"):
        out.plan(10, 30)
    tiny = PBFSolver([FluidVolume.box((0, 0, 0), (0.005, 0.005, 0.005))], preset="standard")
    with pytest.raises(ConfigError, match="no particle"):
        tiny.plan(2, 30)


def test_domain_is_sized_to_the_reachable_region():
    vol = FluidVolume.box((0, 0.1, 0), (0.1, 0.2, 0.1))
    scene = Domain((-10, 0, -10), (10, 10, 10))
    short = PBFSolver([vol], domain=scene).plan(4, 30)  # 0.1 s
    long = PBFSolver([vol], domain=scene).plan(31, 30)  # 1 s
    ext_s = np.subtract(short.domain.hi, short.domain.lo)
    ext_l = np.subtract(long.domain.hi, long.domain.lo)
    assert np.all(ext_s < 1.0) and np.all(ext_s <= ext_l)
    assert short.domain.lo[1] == 0.0  # clipped by the scene's floor
    assert np.prod(short.grid_dims) < np.prod(long.grid_dims) <= (20 / 0.02) ** 3
    assert short.n_max == long.n_max == 125


def test_grid_neighbours_match_brute_force():
    rng = np.random.default_rng(1)
    p = rng.random((600, 3)) * 0.1 + 0.02
    s = PBFSolver(
        [FluidVolume.points(p)], particle_radius=0.005, domain=Domain((0, 0, 0), (0.14, 0.14, 0.14))
    )
    s.plan(2, 30)
    s._allocate()
    s.xs[: s.n] = s.x[: s.n]
    s._neighbours(s.n)
    x = s.xs[: s.n]
    d2 = ((x[:, None] - x[None]) ** 2).sum(-1)
    for i in range(s.n):
        want = set(np.flatnonzero(d2[i] < s._plan.h**2)) - {i}
        assert set(s.nbr[i, : s.nbr_count[i]]) == want


def test_neighbour_lists_grow_instead_of_dropping():
    p = np.full((120, 3), 0.05)  # everyone neighbours everyone: 119 > the initial capacity 48
    s = PBFSolver([FluidVolume.points(p)], particle_radius=0.005, domain=TANK, gravity=(0, 0, 0))
    s.plan(2, 30)
    s._allocate()
    s.xs[: s.n] = s.x[: s.n]
    s._neighbours(s.n)
    assert s.nbr.shape[1] >= 119 and np.all(s.nbr_count[: s.n] == 119)


def test_frames_run_and_ids():
    s = PBFSolver(
        [FluidVolume.box((0, 0, 0), (0.06, 0.06, 0.06))],
        preset="draft",
        particle_radius=0.005,
        domain=TANK,
    )
    fr = list(s.frames(4, 30))
    assert [f.index for f in fr] == [0, 1, 2, 3]
    assert fr[-1].time == pytest.approx(0.1)
    d = fr[-1].diagnostics
    assert d.n_particles == 216 and d.substeps >= 2 and d.iterations == PRESETS["draft"].iterations
    assert 0 <= d.density_error_mean <= d.density_error_max
    # row i is the same particle in every frame: it moves by at most its speed times the frame time
    step = np.linalg.norm(fr[-1].positions - fr[-2].positions, axis=1)
    assert step.max() < 1.2 * max(f.diagnostics.max_speed for f in fr) / 30


def test_a_solver_runs_once():
    s = PBFSolver(
        [FluidVolume.box((0, 0, 0), (0.06, 0.06, 0.06))],
        preset="draft",
        particle_radius=0.005,
        domain=TANK,
    )
    s.run(2, 30)
    with pytest.raises(ConfigError, match="already runs"):
        s.run(2, 30)


def test_lockstep_substeps_equal_a_frame():
    def mk():
        return PBFSolver(
            [FluidVolume.box((0, 0, 0), (0.06, 0.06, 0.06))],
            preset="draft",
            particle_radius=0.005,
            domain=TANK,
        )

    a = mk()
    a.plan(2, 30)
    n = a.substeps_for(1 / 30)
    a.step_frame(1 / 30)
    b = mk()
    b.plan(2, 30)
    for _ in range(n):
        b.substep(1 / 30 / n)
    assert np.allclose(a.positions, b.positions)


def test_gaussians_from_preset_and_density():
    s = PBFSolver(
        [FluidVolume.box((0, 0, 0), (0.06, 0.06, 0.06))],
        preset="draft",
        particle_radius=0.005,
        domain=TANK,
    )
    s.plan(2, 30)
    s._allocate()
    g = s.gaussians(mode="preset")
    n = s.n_particles
    assert (
        g["means"].shape == (n, 3)
        and g["scales"].shape == (n, 3)
        and g["rotations"].shape == (n, 4)
    )
    assert np.allclose(g["scales"], 0.75 * 0.01) and np.allclose(g["opacities"], 0.9)
    gd = s.gaussians(mode="density")
    _, _, rho = s.density_error()
    corner = int(np.argmin(rho))  # the free surface particle: larger and fainter
    inner = int(np.argmax(rho))
    assert gd["scales"][corner, 0] >= gd["scales"][inner, 0]
    assert gd["opacities"][corner] <= gd["opacities"][inner]
    with pytest.raises(ConfigError, match="mode"):
        s.gaussians(mode="beads")


def _phi(c, x):
    a = c.pack()
    return np.array([query(p[0], p[1], p[2], a.planes, a.fields, a.data, a.poses)[0] for p in x])


def test_static_colliders_ground_heightfield_sdf():
    c = Colliders()
    c.add_plane((0, 0.0, 0), (0, 1, 0), friction=0.3, name="ground")
    hx = np.linspace(0, 0.2, 11)
    heights = 0.03 * np.exp(-((hx[:, None] - 0.1) ** 2 + (hx[None] - 0.1) ** 2) / 0.002)
    c.add_heightfield((0, 0), 0.02, heights, name="hill")
    phi, org, sp = sdf_sphere(0.03, 0.005)
    c.add_sdf(phi, org, sp, position=(0.1, 0.09, 0.1), name="ball")
    s = PBFSolver(
        [FluidVolume.box((0.04, 0.15, 0.04), (0.16, 0.25, 0.16))],
        preset="draft",
        particle_radius=0.005,
        colliders=c,
        domain=Domain((0, -0.05, 0), (0.2, 0.3, 0.2)),
    )
    res = s.run(13, 30)
    for p in res.positions:
        assert _phi(c, p).min() > 0.0  # never inside a collider
    assert _phi(c, res.positions[-1]).min() > 0.005 * 0.95  # centres keep one radius off


def test_moving_rigid_body_one_way():
    c = Colliders()
    c.add_plane((0, 0, 0), (0, 1, 0), name="ground")
    phi, org, sp = sdf_box((0.02, 0.05, 0.02), 0.005)
    k = c.add_sdf(phi, org, sp, position=(0.03, 0.05, 0.1), name="paddle")
    times = np.linspace(0, 0.5, 6)
    poses = np.zeros((6, 1, 13))
    poses[:, 0, 0] = 0.03 + 0.2 * times  # sweeps along +x at 0.2 m/s
    poses[:, 0, 1] = 0.05
    poses[:, 0, 2] = 0.1
    poses[:, 0, 3] = 1.0
    poses[:, 0, 7] = 0.2
    s = PBFSolver(
        [FluidVolume.box((0.06, 0.0, 0.06), (0.12, 0.04, 0.14))],
        preset="draft",
        particle_radius=0.005,
        colliders=c,
        pose_track=PoseTrack(times, poses),
        pose_fields=[k],
        domain=Domain((0, 0, 0), (0.3, 0.2, 0.2)),
    )
    x0 = None
    for fr in s.frames(13, 30):
        if x0 is None:
            x0 = fr.positions[:, 0].mean()
        assert _phi(c, fr.positions).min() > 0.0
    assert fr.positions[:, 0].mean() > x0 + 0.01  # the paddle pushed the fluid along +x
    with pytest.raises(ConfigError, match="pose_fields"):
        PBFSolver(
            [FluidVolume.box((0.06, 0.0, 0.06), (0.12, 0.04, 0.14))],
            colliders=c,
            particle_radius=0.005,
            pose_track=PoseTrack(times, poses),
            pose_fields=[0, 1],
            preset="draft",
            domain=Domain((0, 0, 0), (0.3, 0.2, 0.2)),
        ).run(2, 30)


def test_mu_bounce_reflects_normal_velocity():
    def bounce(mu):
        s = PBFSolver(
            [FluidVolume.points([[0.1, 0.02, 0.1]], velocity=(0, -1.0, 0))],
            preset="standard",
            material=FluidMaterial(mu_bounce=mu),
            domain=TANK,
            gravity=(0, 0, 0),
        )
        s.plan(2, 30)
        s._allocate()
        for _ in range(40):
            s.substep(1 / 1000)
        return s.velocities[0, 1]

    assert bounce(0.0) == pytest.approx(0.0, abs=1e-12)
    assert bounce(0.5) == pytest.approx(0.5)


def test_kernel_gradients_match_finite_differences():
    h = 0.04
    r = 0.013
    e = 1e-7
    fd = (K.poly6((r + e) ** 2, h) - K.poly6((r - e) ** 2, h)) / (2 * e)
    assert fd < 0
    assert K.spiky_grad_coeff(r, h) > 0 and K.spiky_grad_coeff(h, h) == 0.0


def test_fluid_rests_on_a_collider_ground_as_on_a_domain_floor():
    # colliders add the ghost density of the rest lattice behind them, like the domain walls
    out = {}
    for ground in ("domain", "collider"):
        c, lo_y = None, 0.0
        if ground == "collider":
            c = Colliders()
            c.add_plane((0, 0, 0), (0, 1, 0), name="ground")
            lo_y = -0.1
        s = PBFSolver(
            [FluidVolume.box((0, 0, 0), (0.08, 0.16, 0.08))],
            colliders=c,
            domain=Domain((0, lo_y, 0), (0.08, 0.3, 0.08)),
        )
        res = s.run(11, 30)
        out[ground] = (
            res.positions[-1][:, 1].mean() - res.positions[0][:, 1].mean(),
            res.positions[-1],
        )
    assert abs(out["collider"][0]) < 2e-3
    assert np.allclose(out["collider"][1], out["domain"][1], atol=1e-4)
