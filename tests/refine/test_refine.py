"""The refine node end to end: video-match recovers materials, dGamma closes phantom gaps,
and the cache recomputes only what a refinement setting changes."""

from __future__ import annotations

import numpy as np
import pytest

from nodes.refine.validation import BALL, JELLY, target_clip, video_match, write_scene
from tests.spine.conftest import build_files, errors, executed_stages

pytestmark = pytest.mark.filterwarnings("ignore:.*does not have a Zarr V3 specification")


def test_video_match_recovers_E_of_an_elastic_drop_from_2x_off(tmp_path):
    store = tmp_path / "store"
    truth = write_scene(tmp_path, JELLY, "jelly_true", E="2.0e4")
    target = target_clip(tmp_path, truth, store)
    ref = video_match(target, "E")
    start = write_scene(tmp_path, JELLY, "jelly_fit", E="4.0e4", refine=ref)
    r = build_files([start], store)
    assert r.ok, errors(r)
    from cp4d_graph import open_scene

    arts = open_scene(str(store), "jelly_fit")
    ref_ds = arts["refine"]
    E = float(ref_ds["theta_refined"].sel(param="jelly.E"))
    assert abs(E / 2.0e4 - 1.0) < 0.2, (E, ref_ds["loss"].values)
    assert ref_ds["loss"].values[0] > ref_ds["loss"].values.min()
    assert np.isfinite(ref_ds["fd_rel_error"].values).all()
    # The final simulate ran the refined E (its key holds refine's key, its run the value).
    sim_inputs = arts["simulate"].attrs["cp4d"]["inputs"]
    assert sim_inputs["refine"]["key"] == ref_ds.attrs["cp4d"]["key"]
    meta = ref_ds.attrs["cp4d"]["meta"]
    assert meta["materials"]["jelly"]["E"] == pytest.approx(E)
    assert len(meta["wall_time_per_iteration_s"]) == ref_ds.sizes["iteration"]


def test_video_match_recovers_a_rigid_bounce_restitution(tmp_path):
    store = tmp_path / "store"
    truth = write_scene(tmp_path, BALL, "ball_true", e="0.6")
    target = target_clip(tmp_path, truth, store)
    ref = video_match(target)
    start = write_scene(tmp_path, BALL, "ball_fit", e="0.85", refine=ref)
    r = build_files([start], store)
    assert r.ok, errors(r)
    from cp4d_graph import open_scene

    e = float(
        open_scene(str(store), "ball_fit")["refine"]["theta_refined"].sel(param="ball.restitution")
    )
    assert abs(e / 0.6 - 1.0) < 0.2, e


def test_dGamma_closes_a_1cm_phantom_contact_gap(tmp_path):
    """A ball whose Gaussians sit 1 cm inside its collision sphere rests on the ground: the
    solver's contact leaves a 1 cm visible gap; dGamma must close it to < 1 mm without
    interpenetration at any frame."""
    from cp4d_graph import open_scene
    from nodes.refine.contact import phantom_contact

    store = tmp_path / "store"
    f = (
        write_scene(tmp_path, BALL, "gap", e="0.0")
        .read_text()
        .replace("position: [0, 0.6, 0]", "position: [0, 0.15, 0]")
    )
    p = tmp_path / "gap.yaml"
    p.write_text(f)
    r = build_files([p], store)
    assert r.ok, errors(r)
    arts = open_scene(str(store), "gap")
    lift, sim = arts["lift"], arts["simulate"]
    # Shrink the visible surface (Gaussians at 2 sigma) to 1 cm inside the proxy sphere.
    from nodes.refine.contact import _support

    com_m = sim["body_com_offset"].values[0]
    d = lift["position"].values - com_m
    lo, _ = _support(d, lift["scale"].values, lift["rotation"].values, np.array([0.0, 1.0, 0.0]))
    reach = -lo.min()  # how far the visible surface reaches below the centre
    rad = np.linalg.norm(d, axis=1, keepdims=True)
    shrunk = lift.copy()
    shrunk["position"] = (lift["position"].dims, com_m + d * (rad + (0.07 - reach)) / rad)
    rep = phantom_contact(shrunk, sim, ["ball"], [0, -9.81, 0], 0.0, 30)
    assert rep.receiver == ["ground"]
    assert 0.009 < rep.gap_before[0] < 0.012, rep.gap_before
    assert -1e-9 <= rep.gap_after[0] < 1e-3, rep.gap_after  # touching, never inside
    np.testing.assert_allclose(rep.dGamma[0, [0, 2]], 0.0, atol=1e-12)
    # Without the phantom gap there is little to close: the surface discs' own 2 sigma
    # reach past the proxy sphere (about 2 mm at draft).
    rep0 = phantom_contact(lift, sim, ["ball"], [0, -9.81, 0], 0.0, 30)
    assert abs(rep0.dGamma[0, 1]) < 0.25 * abs(rep.dGamma[0, 1])


def test_refine_caches_and_recomputes_on_a_guidance_change(tmp_path):
    store = tmp_path / "store"
    truth = write_scene(tmp_path, BALL, "b0", e="0.6")
    target = target_clip(tmp_path, truth, store)
    np.save(tmp_path / "other.npy", np.load(target)[::-1].copy())
    ref = "refine: {{guidance: {{name: video-match, target: {t}}}, dGamma: geometric}}"
    a = write_scene(tmp_path, BALL, "b1", e="0.7", refine=ref.format(t=target.name))
    r = build_files([a], store)
    assert r.ok, errors(r)
    assert executed_stages(r, "b1") >= {"refine", "simulate", "compose", "render", "metrics"}
    r = build_files([a], store)
    assert r.ok and executed_stages(r, "b1") == set()
    b = write_scene(tmp_path, BALL, "b1", e="0.7", refine=ref.format(t="other.npy"))
    r = build_files([b], store)
    assert r.ok and executed_stages(r, "b1") == {
        "evaluate",
        "refine",
        "simulate",
        "compose",
        "render",
        "metrics",
    }
