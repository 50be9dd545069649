"""The model backends with tiny random-weight models saved by the test (save_pretrained):
the real loading and calling code, offline."""

from __future__ import annotations

import numpy as np
import pytest

from solvers.errors import ConfigError
from tests.stage1.tiny_models import (
    save_tiny_depth_anything,
    save_tiny_instruct_pix2pix,
    save_tiny_sam,
    save_tiny_sd,
)

W, H = 32, 24


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tmp_path_factory.mktemp("models")
    return {
        "sd": save_tiny_sd(root / "sd"),
        "instruct-pix2pix": save_tiny_instruct_pix2pix(root / "ip2p"),
        "sam": save_tiny_sam(root / "sam"),
        "depth-anything": save_tiny_depth_anything(root / "da"),
    }


def _camera():
    from cp4d_graph.splats.cameras import Camera, look_at

    return Camera.from_fov(50, W, H, look_at([0.0, 0.5, 0.9], [0.0, 0.1, 0.0]))


def _scene_images():
    rng = np.random.default_rng(0)
    I_b = (0.4 + 0.2 * rng.random((H, W, 3))).astype(np.float32)
    I_bf = I_b.copy()
    I_bf[8:18, 10:22] = [0.8, 0.1, 0.1]
    return I_b, I_bf


def test_sd_text_to_image(models):
    from backends.t2i import make_t2i

    b = make_t2i({"name": "sd", "path": str(models["sd"]), "steps": 2})
    a = b.generate("a wooden table", camera=_camera(), seed=3)
    assert a.rgb.shape == (H, W, 3) and a.rgb.dtype == np.float32 and a.depth is None
    assert 0.0 <= a.rgb.min() and a.rgb.max() <= 1.0
    assert np.array_equal(a.rgb, b.generate("a wooden table", camera=_camera(), seed=3).rgb)
    assert not np.array_equal(a.rgb, b.generate("a wooden table", camera=_camera(), seed=4).rgb)


def test_sdxl_text_to_image(tmp_path):
    from backends.t2i import make_t2i
    from tests.stage1.tiny_models import save_tiny_sdxl

    path = save_tiny_sdxl(tmp_path / "sdxl")
    b = make_t2i({"name": "sd", "xl": True, "path": str(path), "steps": 2})
    assert type(b.pipe).__name__ == "StableDiffusionXLPipeline"
    a = b.generate("a wooden table", camera=_camera(), seed=3)
    assert a.rgb.shape == (H, W, 3) and a.rgb.dtype == np.float32
    assert np.array_equal(a.rgb, b.generate("a wooden table", camera=_camera(), seed=3).rgb)
    assert not np.array_equal(a.rgb, b.generate("a wooden table", camera=_camera(), seed=4).rgb)


def test_instruct_pix2pix_edit(models):
    from backends.edit import make_edit

    e = make_edit({"name": "instruct-pix2pix", "path": str(models["instruct-pix2pix"]),
                   "steps": 2})  # fmt: skip
    I_b, _ = _scene_images()
    a = e.edit(I_b, "add a red ball", seed=1)
    assert a.rgb.shape == (H, W, 3) and a.rgb.dtype == np.float32 and a.truth == {}
    assert np.array_equal(a.rgb, e.edit(I_b, "add a red ball", seed=1).rgb)
    assert not np.array_equal(a.rgb, e.edit(I_b, "add a red ball", seed=2).rgb)


def test_sam_segmenter(models):
    from backends.segment import make_segment

    s = make_segment({"name": "sam", "path": str(models["sam"])})
    I_b, I_bf = _scene_images()
    objs = {"ball": {"color": [0.8, 0.1, 0.1]}, "cube": {"color": [0.1, 0.2, 0.9]}}
    r = s.segment(I_bf, image_b=I_b, names=["ball", "cube"], objects=objs)
    assert r.masks.shape == (2, H, W) and r.masks.dtype == np.uint8
    assert r.masks[0].any() and not r.masks[1].any()  # the cube was never inserted
    assert r.image_f.shape == (H, W, 3) and r.image_f.dtype == np.float32
    again = s.segment(I_bf, image_b=I_b, names=["ball", "cube"], objects=objs)
    assert np.array_equal(r.masks, again.masks)


def test_depth_anything_relative_fitted_to_the_ground(models):
    from backends.depth import ground_depth, make_depth

    d = make_depth({"name": "depth-anything", "path": str(models["depth-anything"])})
    assert not d.metric
    _, I_bf = _scene_images()
    masks = np.zeros((1, H, W), np.uint8)
    masks[0, 8:18, 10:22] = 1
    D = d.estimate(I_bf, camera=_camera(), masks=masks)
    assert D.shape == (H, W) and D.dtype == np.float32 and (D > 0).all() and (D <= 30).all()
    assert np.array_equal(D, d.estimate(I_bf, camera=_camera(), masks=masks))
    # The fit is exact when the relative output is an affine function of the disparity.
    from backends.depth import fit_to_ground

    Dg = ground_depth(_camera())
    rel = 3.0 / Dg - 0.2
    assert np.allclose(fit_to_ground(rel, _camera(), masks)[Dg < 30], Dg[Dg < 30], rtol=1e-4)


def test_depth_anything_metric(tmp_path):
    from backends.depth import make_depth

    path = save_tiny_depth_anything(tmp_path / "da-metric", metric=True)
    d = make_depth({"name": "depth-anything", "path": str(path)})
    assert d.metric
    raw = d.predict(_scene_images()[1])
    D = d.estimate(_scene_images()[1], camera=_camera(), masks=np.zeros((0, H, W)))
    assert np.allclose(D, np.clip(raw, 1e-3, 30.0).astype(np.float32))


@pytest.mark.parametrize(
    "role, name",
    [("t2i", "sd"), ("t2i", "qwen-image"), ("edit", "instruct-pix2pix"),
     ("edit", "qwen-image-edit"), ("segment", "sam"), ("depth", "depth-anything")],
)  # fmt: skip
def test_missing_or_unreadable_weights_name_the_path_and_backend(tmp_path, role, name):
    from backends.depth import make_depth
    from backends.edit import make_edit
    from backends.segment import make_segment
    from backends.t2i import make_t2i

    make = {"t2i": make_t2i, "edit": make_edit, "segment": make_segment, "depth": make_depth}
    missing = tmp_path / "no-such-weights"
    with pytest.raises(ConfigError) as e:
        make[role]({"name": name, "path": str(missing)})
    assert str(missing) in str(e.value) and name in str(e.value)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ConfigError) as e:
        make[role]({"name": name, "path": str(empty)})
    assert str(empty) in str(e.value) and name in str(e.value)


def test_weights_load_only_through_safetensors_or_weights_only(models, monkeypatch):
    import torch

    for path in models.values():
        files = [p.name for p in path.rglob("*") if p.is_file()]
        assert any(f.endswith(".safetensors") for f in files)
        assert not [f for f in files if f.endswith((".bin", ".pt", ".pth", ".ckpt", ".pkl"))]
    calls = []
    real = torch.load

    def spy(*a, **kw):
        calls.append(kw.get("weights_only"))
        return real(*a, **kw)

    monkeypatch.setattr(torch, "load", spy)
    from backends.depth import make_depth
    from backends.edit import make_edit
    from backends.segment import make_segment
    from backends.t2i import make_t2i

    make_t2i({"name": "sd", "path": str(models["sd"])})
    make_edit({"name": "instruct-pix2pix", "path": str(models["instruct-pix2pix"])})
    make_segment({"name": "sam", "path": str(models["sam"])})
    make_depth({"name": "depth-anything", "path": str(models["depth-anything"])})
    assert all(c is True for c in calls), calls  # safetensors only: normally no call at all
    from backends.weights import load_tensors

    pt = models["sd"].parent / "plain.pt"
    torch.save({"w": torch.ones(2)}, pt)
    assert load_tensors(pt)["w"].sum() == 2 and calls[-1] is True


def test_model_backends_run_through_the_nodes(models, tmp_path):
    """The Stage I nodes with sd + instruct-pix2pix + depth-anything: no RGB-D, so no
    ground truth, and lift_background falls back to the metrology ground plane."""
    from cp4d_graph import Scene, build, open_scene
    from nodes.stage1 import PIPELINE
    from tests.stage1.conftest import two_object_params

    p = two_object_params(W)
    p["backends"] = {
        "t2i": {"name": "sd", "path": str(models["sd"]), "steps": 2},
        "edit": {"name": "instruct-pix2pix", "path": str(models["instruct-pix2pix"]),
                 "steps": 2},
        "depth": {"name": "depth-anything", "path": str(models["depth-anything"])},
    }  # fmt: skip
    rep = build(PIPELINE, [Scene("m", p, tmp_path)], tmp_path / "s", progress=False,
                until=["depth", "lift_background", "stage1_truth"])  # fmt: skip
    assert rep.ok, rep.records
    arts = open_scene(tmp_path / "s", "m")
    assert "D_b" not in arts["background_image"] and "D_bf" not in arts["composite_image"]
    assert arts["stage1_truth"].attrs["cp4d"]["meta"]["available"] is False
    assert arts["depth"]["D_bf"].shape == (H, W)
    meta = arts["lift_background"].attrs["cp4d"]["meta"]
    assert meta["depth_source"] == "metrology ground plane"


def test_the_key_holds_the_weights_content_not_their_path(models, tmp_path):
    import shutil

    from cp4d_graph import Scene, build
    from nodes.stage1 import PIPELINE
    from tests.stage1.conftest import executed, two_object_params

    def scene(path):
        p = two_object_params(W)
        p["backends"] = {"t2i": {"name": "sd", "path": str(path), "steps": 1}}
        return [Scene("k", p, tmp_path)]

    store = tmp_path / "s"
    rep = build(PIPELINE, scene(models["sd"]), store, progress=False, until=["background_image"])
    assert rep.ok and executed(rep, "k") == {"background_image"}
    moved = tmp_path / "moved-sd"
    shutil.copytree(models["sd"], moved)
    rep = build(PIPELINE, scene(moved), store, progress=False, until=["background_image"])
    assert rep.ok and executed(rep, "k") == set()  # same weights elsewhere: a hit
    cfg = moved / "scheduler" / "scheduler_config.json"
    cfg.write_text(cfg.read_text().replace('"steps_offset": 1', '"steps_offset": 0'))
    rep = build(PIPELINE, scene(moved), store, progress=False, until=["background_image"])
    assert rep.ok and executed(rep, "k") == {"background_image"}  # new content: a miss
    rep = build(PIPELINE, scene(tmp_path / "gone"), store, progress=False,
                until=["background_image"])  # fmt: skip
    err = rep.records["k"]["stages"]["background_image"]["error"]["message"]
    assert str(tmp_path / "gone") in err and "'sd'" in err


def test_qwen_image_text_to_image(tmp_path):
    from backends.t2i import make_t2i
    from cp4d_graph.splats.cameras import Camera
    from tests.stage1.tiny_models import save_tiny_qwen_image

    path = save_tiny_qwen_image(tmp_path / "qwen-image")
    b = make_t2i({"name": "qwen-image", "path": str(path), "steps": 2, "max_sequence_length": 16})
    cam = Camera.from_fov(50, 32, 32)
    a = b.generate("a wooden table", camera=cam, seed=1)
    assert a.rgb.shape == (32, 32, 3) and a.rgb.dtype == np.float32 and a.depth is None
    assert np.array_equal(a.rgb, b.generate("a wooden table", camera=cam, seed=1).rgb)
    assert not np.array_equal(a.rgb, b.generate("a wooden table", camera=cam, seed=2).rgb)
