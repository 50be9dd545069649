"""Particle count, emitters and volume filling (issue 6, "Particle count" and "Sources")."""

import math

import numpy as np
import pytest
import trimesh

from solvers.errors import ConfigError
from solvers.pbd import Domain, Emitter, FluidVolume, PBFSolver


def test_box_fill_count_and_spacing():
    d = 0.02
    v = FluidVolume.box((0, 0, 0), (0.1, 0.2, 0.06))
    p = v.sample(d)
    assert len(p) == 5 * 10 * 3
    # half a spacing from every face
    assert p.min(0) == pytest.approx([d / 2] * 3)
    assert p.max(0) == pytest.approx([0.1 - d / 2, 0.2 - d / 2, 0.06 - d / 2])


def test_mesh_fill_volume():
    d = 0.01
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    p = FluidVolume.from_mesh(mesh).sample(d)
    vol = len(p) * d**3
    assert vol == pytest.approx(4 / 3 * math.pi * 0.1**3, rel=0.05)
    assert np.all(mesh.contains(p))


def test_non_watertight_mesh_rejected():
    mesh = trimesh.creation.box()
    mesh.faces = mesh.faces[:-2]
    with pytest.raises(ConfigError, match="watertight"):
        FluidVolume.from_mesh(mesh)


def test_particles_conserved_without_emitters():
    s = PBFSolver(
        [FluidVolume.box((0.02, 0.02, 0.02), (0.1, 0.12, 0.1))],
        preset="draft",
        particle_radius=0.005,
        domain=Domain((0, 0, 0), (0.2, 0.2, 0.2)),
    )
    res = s.run(11, 30)
    assert {d.n_particles for d in res.diagnostics} == {len(res.positions[0])}
    assert all(d.emitted == 0 for d in res.diagnostics)


@pytest.mark.parametrize("pattern", ["lattice", "random"])
def test_emitter_flow_rate(pattern):
    q = 2e-4  # m^3/s
    em = Emitter(
        center=(0.15, 0.25, 0.15),
        direction=(0, -1, 0),
        radius=0.015,
        flow_rate=q,
        pattern=pattern,
        seed=3,
    )
    s = PBFSolver(
        [], [em], preset="draft", particle_radius=0.005, domain=Domain((0, 0, 0), (0.3, 0.3, 0.3))
    )
    fps, n = 30, 31
    res = s.run(n, fps)
    d = s.preset.spacing
    T = (n - 1) / fps
    counts = np.array([x.n_particles for x in res.diagnostics])
    assert counts[0] == 0 and np.all(np.diff(counts) >= 0)
    assert s._states[0].flow_rate == pytest.approx(q, rel=1e-12)
    # measured flow over the run: particles * spacing^3 / time; whole layers (lattice) or
    # whole particles (random) are the only quantisation
    flow = counts[-1] * d**3 / T
    if pattern == "lattice":
        assert flow == pytest.approx(q, rel=0.05)
    else:
        assert abs(counts[-1] - q * T / d**3) <= 1.0
    assert np.isfinite(res.positions[-1]).all()


def test_emitter_budget_and_window():
    em = Emitter(
        center=(0.15, 0.25, 0.15),
        direction=(0, -1, 0),
        radius=0.02,
        speed=1.0,
        budget=100,
        start=0.1,
    )
    s = PBFSolver(
        [], [em], preset="draft", particle_radius=0.005, domain=Domain((0, 0, 0), (0.3, 0.3, 0.3))
    )
    res = s.run(16, 30)
    counts = [x.n_particles for x in res.diagnostics]
    assert counts[2] == 0  # t = 1/15 s < start
    assert counts[-1] == 100
    P, V = res.padded()
    assert P.shape == (16, 100, 3) and np.isnan(P[0]).all()


def test_emitter_options_validated():
    with pytest.raises(ConfigError, match="exactly one"):
        Emitter((0, 0, 0), (0, -1, 0), 0.1)
    with pytest.raises(ConfigError, match="radius"):
        Emitter((0, 0, 0), (0, -1, 0), -1.0, speed=1.0)
    with pytest.raises(ConfigError, match="direction"):
        Emitter((0, 0, 0), (0, 0, 0), 0.1, speed=1.0)
