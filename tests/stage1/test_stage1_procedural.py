"""The procedural defaults of Stage I, against the generator's ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from cp4d_graph import Scene, build, open_scene
from nodes.stage1 import PIPELINE, STAGE1_NODES
from nodes.stage1.quality import iou, scene_quality
from tests.stage1.conftest import executed, two_object_params, with_changes


def test_background_depth_lies_on_the_ground_plane():
    from backends.t2i import LABEL_GROUND, render_background
    from nodes.stage1.common import reference_camera
    from solvers.lifting import unproject

    p = two_object_params(64)
    cam, target = reference_camera(p["cameras"]["reference"])
    r = render_background(p["plan"]["background"], cam, target)
    assert r.rgb.shape == (48, 64, 3) and r.rgb.dtype == np.float32
    assert r.depth.shape == (48, 64) and r.depth.dtype == np.float32
    P = unproject(cam.K, cam.world_to_camera, r.depth)
    ground = r.labels == LABEL_GROUND
    assert ground.sum() > 0.4 * ground.size
    assert np.abs(P[ground, 1]).max() < 1e-5 * r.depth.max()  # exact ray-plane depth
    # Walls stand behind the look-at point: every wall pixel is farther than the target.
    assert (r.depth[r.labels == 1] > 0.9 - 1e-6).all()


def test_two_objects_give_two_masks_with_the_right_labels(two_object_store):
    store, _ = two_object_store
    arts = open_scene(store, "two")
    seg, truth = arts["segment"], arts["stage1_truth"]
    assert list(seg["object"].values) == ["ball", "box"]
    M, I = seg["M_f"].values, arts["composite_image"]["I_bf"].values
    assert M.dtype == np.uint8 and M.shape == (2, 84, 112)
    for k, name in enumerate(["ball", "box"]):
        assert iou(M[k], truth["mask"].values[k]) >= 0.95, name
    red, blue = I[M[0] > 0].mean(0), I[M[1] > 0].mean(0)
    assert red[0] > 2 * red[2] and blue[2] > 2 * blue[0]  # ball is red, box is blue
    # The ball lies left of the box in the image (plan order, left to right).
    assert np.nonzero(M[0])[1].mean() < np.nonzero(M[1])[1].mean()
    assert (seg["I_f"].values[M.max(0) == 0] == 0).all()


def test_like_coloured_objects_are_told_apart_by_position(tmp_path):
    p = two_object_params(96)
    p["plan"]["objects"]["box"]["color"] = [0.78, 0.12, 0.1]  # both red
    rep = build(PIPELINE, [Scene("same", p, tmp_path)], tmp_path / "s", progress=False,
                until=["segment", "stage1_truth"])  # fmt: skip
    assert rep.ok, rep.records
    arts = open_scene(tmp_path / "s", "same")
    M, Mt = arts["segment"]["M_f"].values, arts["stage1_truth"]["mask"].values
    # They touch in the image, so colour gives one region; 2D k-means on the pixels splits
    # it with a straight cut (about 0.92 here) and the plan order names the halves.
    assert iou(M[0], Mt[0]) >= 0.85 and iou(M[1], Mt[1]) >= 0.85
    assert np.nonzero(M[0])[1].mean() < np.nonzero(M[1])[1].mean()


def test_like_coloured_stack_is_split_top_from_bottom(tmp_path):
    # A red ball dropped onto a red box (physbench's multi_drop_on_stack): Stage I draws the
    # ball at rest on the box, one region of one colour. The split is seeded top to bottom
    # and the ball (stack level 1) takes the upper part; before, a left/right k-means cut
    # gave each object half of both and the ball the lower half (IoU 0.0 / 0.08).
    p = two_object_params(96)
    objs = p["plan"]["objects"]
    objs["box"].update(color=[0.78, 0.12, 0.1], size_m=0.25)
    objs["ball"]["relation"] = {"type": "onto", "target": "box"}
    rep = build(PIPELINE, [Scene("stack", p, tmp_path)], tmp_path / "s", progress=False,
                until=["segment", "stage1_truth"])  # fmt: skip
    assert rep.ok, rep.records
    arts = open_scene(tmp_path / "s", "stack")
    M, Mt = arts["segment"]["M_f"].values, arts["stage1_truth"]["mask"].values
    assert np.nonzero(Mt[0])[0].mean() < np.nonzero(Mt[1])[0].mean()  # the ball is on top
    assert iou(M[0], Mt[0]) >= 0.7 and iou(M[1], Mt[1]) >= 0.7
    assert np.nonzero(M[0])[0].mean() < np.nonzero(M[1])[0].mean()


def test_an_object_pushed_into_another_stands_on_the_ground():
    # "a puck slides into another puck": the relation 'into' names what it hits, not what
    # it stands on; its motion starts on the ground (rest_on: ground), so Stage I draws both
    # on the ground side by side and place snaps both onto the ground plane. A dropped
    # object (rest_on unset) is drawn at rest on its onto/into target.
    from backends.edit import support_of
    from nodes.plan.layout import image_support

    objs = {
        "puck": {"motion": {"rest_on": "ground"}, "relation": {"type": "into", "target": "puck_2"}},
        "puck_2": {"motion": {"rest_on": "ground"}, "relation": {"type": None, "target": None}},
        "ball": {"motion": {"rest_on": None}, "relation": {"type": "onto", "target": "box"}},
        "box": {"motion": {"rest_on": "ground"}, "relation": {}},
        "block": {"motion": {"rest_on": "box"}, "relation": {"type": "onto", "target": "box"}},
    }
    assert support_of("puck", objs) is None and image_support("puck", objs) is None
    assert support_of("puck_2", objs) is None
    assert support_of("ball", objs) == "box" and image_support("ball", objs) == "box"
    assert support_of("block", objs) == "box"


def test_counts_and_drop_heights_are_drawn(tmp_path):
    """Two red balls (one plan object, count 2) and a blue box dropped from 0.15 m: I_bf
    shows both balls (one mask of two pieces: one mask per plan object, as place reads)
    and the box in the air, where the truth has them."""
    from scipy import ndimage as ndi

    p = two_object_params(96)
    p["plan"]["objects"]["ball"].update(count=2, size_m=0.12)
    p["plan"]["objects"]["box"]["motion"] = {"verb": "fall", "height_m": 0.15}
    rep = build(PIPELINE, [Scene("c", p, tmp_path)], tmp_path / "s", progress=False,
                until=["segment", "stage1_truth"])  # fmt: skip
    assert rep.ok, rep.records
    arts = open_scene(tmp_path / "s", "c")
    seg, truth = arts["segment"], arts["stage1_truth"]
    assert list(seg["object"].values) == ["ball", "box"]
    M, Mt = seg["M_f"].values, truth["mask"].values
    assert ndi.label(Mt[0])[1] == 2 and ndi.label(M[0])[1] == 2  # both balls, one mask
    for k in range(2):
        assert iou(M[k], Mt[k]) >= 0.95
    owner = truth["instance_object"].values
    pos = truth["instance_position"].values
    assert list(owner) == [0, 0, 1]
    assert pos[0, 1] == pytest.approx(0.06) and pos[1, 1] == pytest.approx(0.06)
    assert abs(pos[0, 0] - pos[1, 0]) > 0.12  # side by side, not overlapping
    box_h = truth["dims"].values[1, 1]
    assert pos[2, 1] == pytest.approx(0.15 + 0.5 * box_h)  # its bottom at height_m
    # The box floats: no changed pixel under it down to the ground it would stand on.
    ground = two_object_params(96)
    ground["plan"]["objects"]["ball"].update(count=2, size_m=0.12)
    rep = build(PIPELINE, [Scene("g", ground, tmp_path)], tmp_path / "s", progress=False,
                until=["segment"])  # fmt: skip
    low = np.nonzero(open_scene(tmp_path / "s", "g")["segment"]["M_f"].values[1])[0].max()
    assert np.nonzero(M[1])[0].max() < low - 3  # its lowest pixel is well above


def test_plan_named_instances_are_drawn_once_each():
    from backends.edit import instance_count, layout
    from nodes.stage1.common import reference_camera

    objs = {f"ball_{i}": {"template": "sphere", "size_m": 0.1, "count": 2, "group": 0,
                          "color": [0.8, 0.1, 0.1]} for i in (1, 2)}  # fmt: skip
    objs["pile"] = {"template": "box", "size_m": 0.1, "count": 3, "color": [0.1, 0.2, 0.8]}
    assert [instance_count(objs, n) for n in objs] == [1, 1, 3]
    cam, target = reference_camera(two_object_params(64)["cameras"]["reference"])
    placed = layout(objs, cam, target, seed=1)
    assert [p.name for p in placed] == ["ball_1", "ball_2", "pile", "pile", "pile"]
    assert [p.instance for p in placed] == [0, 0, 0, 1, 2]


def test_defaults_meet_the_quality_targets_on_generated_scenes(tmp_path):
    from benchmarks.stage1_quality import random_scene

    scenes = [Scene(f"g{i}", random_scene(i, 96), tmp_path) for i in (1, 4, 9)]
    rep = build(PIPELINE, scenes, tmp_path / "s", progress=False)
    assert rep.ok, rep.records
    for s in scenes:
        q = scene_quality(open_scene(tmp_path / "s", s.name), s.params["plan"]["background"])
        assert min(q["iou"].values()) >= 0.95, (s.name, q["iou"])
        assert q["psnr"]["ref"] >= 30.0, (s.name, q["psnr"])
        assert q["depth_objects"] == (0.0, 1.0)  # generator depth: copied exactly
        assert max(q["chamfer"].values()) < 0.2, q["chamfer"]


def test_metrology_depth_against_the_truth(two_object_store):
    from backends.depth import metrology_depth
    from nodes.stage1.common import artifact_meta, camera_from_meta
    from nodes.stage1.quality import depth_errors

    store, _ = two_object_store
    arts = open_scene(store, "two")
    cam, _ = camera_from_meta(artifact_meta(arts["composite_image"])["camera"])
    truth = arts["stage1_truth"]
    D = metrology_depth(cam, arts["segment"]["M_f"].values)
    objects = truth["mask"].values.max(0) > 0
    absrel, delta = depth_errors(D, truth["depth"].values, objects)
    assert absrel < 0.12 and delta > 0.95
    from backends.t2i import LABEL_GROUND, render_background

    bg = render_background(arts_background(store), cam, [0.0, 0.1, 0.0])
    ground = (bg.labels == LABEL_GROUND) & ~objects & (arts["segment"]["M_f"].values.max(0) == 0)
    assert np.abs(D[ground] - truth["depth"].values[ground]).max() < 1e-4


def arts_background(store):
    return two_object_params()["plan"]["background"]


def test_lift_background_frame_and_no_void(two_object_store):
    from nodes.stage1.common import artifact_meta, camera_from_meta
    from nodes.stage1.lift_background import render_rgb
    from nodes.stage1.quality import orbit_camera

    store, _ = two_object_store
    G_b = open_scene(store, "two")["lift_background"]
    meta = artifact_meta(G_b)
    n = np.asarray(meta["ground_plane"]["normal_world"])
    assert np.degrees(np.arccos(min(n[1], 1.0))) < 0.5  # the true ground is y = 0
    assert abs(meta["ground_plane"]["offset_world"]) < 2e-3
    assert np.allclose(meta["world_to_physics"], np.eye(4), atol=1e-2)
    cam, target = camera_from_meta(meta["camera_physics"])
    # Ground and sky extended: no void anywhere, from the arc views to behind the scene
    # (the sharp pixel discs alone leave half-covered pixels off the reference view). The
    # thinnest cover is the strip just outside the image's lower edge, where the ground
    # discs shrink so as not to cover the lifted pixels at the reference view.
    for deg in (-30.0, 30.0, 90.0, 180.0):
        r = render_rgb(G_b, orbit_camera(cam, target, deg))
        assert r.alpha.min() > 0.7 and (r.alpha < 0.95).mean() < 0.02, deg


def test_lift_foreground_canonical_frames(two_object_store):
    store, _ = two_object_store
    G = open_scene(store, "two")["lift_foreground"]
    assert list(G["object"].values) == ["ball", "box"]
    for k in range(2):
        p = G["position"].values[G["gaussian_object"].values == k]
        lo, hi = p.min(0), p.max(0)
        assert np.allclose(0.5 * (lo + hi), 0.0, atol=1e-9)
        assert np.max(hi - lo) == pytest.approx(1.0)
    # The fitted sizes are metric: the ball is 0.2 m across, seen from its front half.
    assert G["extent_m"].values[0] == pytest.approx(0.2, rel=0.15)


def test_template_fit_recovers_the_shape(tmp_path):
    from solvers.lifting import chamfer_after_similarity

    p = with_changes(two_object_params(96), **{"stage1.lift_foreground.method": "template"})
    rep = build(PIPELINE, [Scene("t", p, tmp_path)], tmp_path / "s", progress=False)
    assert rep.ok, rep.records
    arts = open_scene(tmp_path / "s", "t")
    G, truth = arts["lift_foreground"], arts["stage1_truth"]
    assert set(G["method"].values) == {"template"}
    for k in range(2):
        pred = G["position"].values[G["gaussian_object"].values == k]
        assert chamfer_after_similarity(pred, truth["surface"].values[k]) < 0.05
    assert G["extent_m"].values[0] == pytest.approx(0.2, rel=0.1)


def test_background_text_change_recomputes_the_right_nodes(tmp_path):
    """A new background (T_b and its surface) recomputes background_image, lift_background
    and what follows the image, but not lift_foreground: foreground (M_f, I_f, D_f) comes
    out bit-identical, and lift_foreground keys on its content (early cut-off). The
    foreground's own settings do not touch the background side. Executions counted."""
    from cp4d_graph.events import Cutoff

    base = two_object_params(64)
    store = tmp_path / "s"
    rep = build(PIPELINE, [Scene("a", base, tmp_path)], store, progress=False)
    assert rep.ok and len(executed(rep, "a")) == len(STAGE1_NODES)
    grass = with_changes(base, **{"plan.T_b": "a lawn", "plan.background.surface": "grass"})
    rep = build(PIPELINE, [Scene("a", grass, tmp_path)], store, progress=False)
    assert rep.ok
    assert executed(rep, "a") == {"background_image", "lift_background", "composite_image",
                                  "stage1_truth", "segment", "depth", "foreground"}  # fmt: skip
    ev = {e.node: e for e in rep.events}
    assert ev["foreground"].cutoff == Cutoff.UNCHANGED
    assert ev["lift_foreground"].cutoff == Cutoff.RESOLVED
    assert rep.executed == 7
    arts = open_scene(store, "a")
    assert arts["background_image"]["I_b"].values.std() > 0  # the lawn was drawn
    # Rewording T_b alone draws the same I_b: everything stops at background_image.
    reworded = with_changes(grass, **{"plan.T_b": "a green lawn"})
    rep = build(PIPELINE, [Scene("a", reworded, tmp_path)], store, progress=False)
    assert rep.ok and executed(rep, "a") == {"background_image"} and rep.executed == 1
    tpl = with_changes(reworded, **{"stage1.lift_foreground.method": "template"})
    rep = build(PIPELINE, [Scene("a", tpl, tmp_path)], store, progress=False)
    assert rep.ok and executed(rep, "a") == {"lift_foreground"}
    metro = with_changes(tpl, **{"backends.depth": {"name": "metrology"}})
    rep = build(PIPELINE, [Scene("a", metro, tmp_path)], store, progress=False)
    assert rep.ok and executed(rep, "a") == {"depth", "foreground", "lift_foreground"}


def test_foreground_is_bit_identical_on_every_background():
    """What ``foreground`` stores (M_f, I_f, the depth under the masks) does not depend on
    the background's surface or surroundings, bit for bit: the early cut-off of
    lift_foreground holds for all of these edits, not only the one built above."""
    from backends.edit import make_edit
    from backends.segment import make_segment
    from backends.t2i import make_t2i
    from nodes.stage1.common import reference_camera

    def foreground(**bg):
        p = two_object_params(64)
        p["plan"]["background"].update(bg)
        plan = p["plan"]
        cam, target = reference_camera(p["cameras"]["reference"])
        b = make_t2i(None).generate("", background=plan["background"], camera=cam,
                                    target=target, seed=5)  # fmt: skip
        e = make_edit(None).edit(b.rgb, "", depth=b.depth, camera=cam, objects=plan["objects"],
                                 background=plan["background"], target=target, seed=5)  # fmt: skip
        s = make_segment(None).segment(e.rgb, image_b=b.rgb, names=list(plan["objects"]),
                                       objects=plan["objects"])  # fmt: skip
        return b.rgb, s.masks, s.image_f, np.where(s.masks.max(0) > 0, e.depth, 0.0)

    base = foreground()
    for bg in ({"surface": "grass"}, {"surroundings": "open_sky"}, {"surface": "snow"},
               {"surface": "carpet", "surroundings": "walls"}):  # fmt: skip
        other = foreground(**bg)
        assert not np.array_equal(base[0], other[0]), bg  # I_b did change
        for a, b in zip(base[1:], other[1:]):
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), bg


def test_no_pipeline_node_reads_the_truth():
    for n in STAGE1_NODES:
        assert "stage1_truth" not in n.inputs.values(), n.name


def _sha(path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_lift_background_imports_a_3dgs_ply_and_levels_it(two_object_store, tmp_path):
    """A tilted, raised reconstruction: RANSAC finds its floor, and the physics frame puts
    that floor at y = 0 with gravity along -y."""
    from cp4d_graph.splats.model import transform_splats
    from cp4d_graph.splats.ply import write_splats
    from nodes.stage1.lift_background import SOURCE_PLY
    from solvers.lifting import align_up

    store, params = two_object_store
    G_b = open_scene(store, "two")["lift_background"]
    G = G_b[["position", "scale", "rotation", "opacity", "color"]]
    G = G.isel(gaussian=np.flatnonzero(G_b["gaussian_source"].values == 0))
    tilt = align_up(np.array([0.0, np.cos(0.2), np.sin(0.2)])).T  # +y -> tilted by 0.2 rad
    ply = write_splats(transform_splats(G, R=tilt, t=[0.0, 0.3, 0.0]), tmp_path / "bg.ply")
    p = with_changes(params, background={"splats": {"path": "bg.ply", "sha256": _sha(ply)}})
    rep = build(PIPELINE, [Scene("ply", p, tmp_path)], tmp_path / "s", progress=False,
                until=["lift_background"])  # fmt: skip
    assert rep.ok, rep.records
    out = open_scene(tmp_path / "s", "ply")["lift_background"]
    assert (out["gaussian_source"].values == SOURCE_PLY).all()
    y = out["position"].values[:, 1]
    floor = np.abs(G["position"].values[:, 1]) < 1e-3  # the floor pixels before the tilt
    assert np.abs(y[floor]).max() < 5e-3
    n = np.asarray(out.attrs["cp4d"]["meta"]["ground_plane"]["normal_world"])
    assert np.allclose(n, [0.0, np.cos(0.2), np.sin(0.2)], atol=2e-3)


def test_lift_foreground_imports_a_mesh_asset(two_object_store, tmp_path):
    import trimesh

    store, params = two_object_store
    mesh = trimesh.creation.box(extents=(0.4, 0.1, 0.2))
    path = tmp_path / "slab.glb"
    mesh.export(path)
    assets = {"box": {"path": "slab.glb", "sha256": _sha(path)}}
    p = with_changes(params, **{"stage1.lift_foreground.assets": assets})
    rep = build(PIPELINE, [Scene("asset", p, tmp_path)], tmp_path / "s", progress=False,
                until=["lift_foreground"])  # fmt: skip
    assert rep.ok, rep.records
    G = open_scene(tmp_path / "s", "asset")["lift_foreground"]
    assert list(G["method"].values) == ["depth", "asset"]
    pts = G["position"].values[G["gaussian_object"].values == 1]
    ext = pts.max(0) - pts.min(0)
    assert np.allclose(ext, [1.0, 0.25, 0.5], atol=0.03)  # canonical: unit largest extent
    bad = with_changes(p, **{"stage1.lift_foreground.assets.box.sha256": "0" * 64})
    rep = build(PIPELINE, [Scene("asset", bad, tmp_path)], tmp_path / "s", progress=False,
                until=["lift_foreground"])  # fmt: skip
    err = rep.records["asset"]["stages"]["lift_foreground"]["error"]
    assert err["type"] == "ConfigError" and _sha(path) in err["message"]


def test_like_coloured_stacked_objects_are_split_between_rows(tmp_path):
    """physbench's multi_brick_on_slab (issue 15): a brick on a slab of the same colour
    touch in the image and are wider than tall, so a 2D k-means cut them into a left and
    a right half and place found the brick beside its support. Stacked, the cut runs
    between image rows and the top piece is the brick."""
    red = [0.8, 0.15, 0.1]
    p = two_object_params(
        96,
        objects={
            "slab": {"template": "box", "size_m": 0.3, "dims_m": [0.3, 0.06, 0.3], "color": red},
            "brick": {"template": "box", "size_m": 0.22, "dims_m": [0.22, 0.066, 0.1056],
                      "color": red, "relation": {"type": "onto", "target": "slab"}},
        },
    )  # fmt: skip
    rep = build(PIPELINE, [Scene("stack", p, tmp_path)], tmp_path / "s", progress=False,
                until=["segment", "stage1_truth"])  # fmt: skip
    assert rep.ok, rep.records
    arts = open_scene(tmp_path / "s", "stack")
    M, Mt = arts["segment"]["M_f"].values, arts["stage1_truth"]["mask"].values
    assert list(arts["segment"]["object"].values) == ["slab", "brick"]
    assert np.nonzero(Mt[1])[0].mean() < np.nonzero(Mt[0])[0].mean()  # the truth: brick on top
    assert np.nonzero(M[1])[0].mean() < np.nonzero(M[0])[0].mean()
    assert iou(M[0], Mt[0]) >= 0.6 and iou(M[1], Mt[1]) >= 0.6
