"""The example pipeline does real numeric work: check it against the analytic solution."""

from __future__ import annotations

import math
import os

import pytest

from cp4d_graph import Scene, build, load_dataset, open_scene
from nodes.examples import PIPELINE
from tests.engine.engine_helpers import REPO


def heat_scene(name, root, n, modes=(1, 1), **heat):
    params = {"alpha": 0.01, "t_end": 0.2, "frames": 4, "modes": list(modes), **heat}
    return Scene(name, {"grid": {"n": n}, "heat": params}, root)


def test_mode_decay_matches_analytic_and_converges(tmp_path):
    # Same r = alpha dt / h^2 on both grids, so the error ratio isolates the order.
    scenes = [
        heat_scene("coarse", tmp_path, 13, dt=0.05),
        heat_scene("fine", tmp_path, 25, dt=0.0125),
    ]
    report = build(PIPELINE, scenes, tmp_path / "store", until=["metrics"], progress=False)
    assert report.ok, report.records
    err = {
        s: float(open_scene(tmp_path / "store", s)["metrics"].rel_l2_error.max())
        for s in ("coarse", "fine")
    }
    assert err["fine"] < 2e-3
    # FTCS is second order in h at fixed r: halving h cuts the error ~4x.
    assert 3.0 < err["coarse"] / err["fine"] < 5.0
    m = open_scene(tmp_path / "store", "fine")["metrics"]
    assert float(m.decay_rate) == pytest.approx(float(m.decay_rate_exact), rel=2e-3)
    assert float(m.decay_rate_exact) == pytest.approx(0.01 * 2 * math.pi**2)


def test_unstable_dt_is_refused_naming_the_field(tmp_path):
    report = build(
        PIPELINE, [heat_scene("u", tmp_path, 13, dt=1.0)], tmp_path / "store", progress=False
    )
    err = report.records["u"]["stages"]["simulate"]["error"]
    assert (
        err["type"] == "ConfigError"
        and "heat.dt" in err["message"]
        and "stability limit" in err["message"]
    )
    assert report.records["u"]["stages"]["metrics"]["status"] == "skipped"


def test_example_dataset_loads():
    scenes, name = load_dataset(REPO / "datasets" / "heat" / "dataset.yaml", PIPELINE)
    assert name == "heat" and len(scenes) == 6
    by = {s.name: s for s in scenes}
    assert by["heat-a-fine"].params["grid"]["n"] == 96 and by["heat-a"].params["grid"]["n"] == 48
    assert (
        by["heat-b-noisy"].params["init"]["noise"] == 0.05
        and by["heat-b"].params["heat"]["alpha"] == 0.02
    )


def test_recompute_is_bit_identical_including_noise_and_video(tmp_path):
    from cp4d_graph import ArtifactStore

    params = {
        "grid": {"n": 13},
        "heat": {"alpha": 0.01, "t_end": 0.1, "modes": [1, 1], "frames": 3},
    }
    sc = [Scene("h", {**params, "init": {"noise": 0.1}}, tmp_path)]
    digests = []
    for i in range(2):  # two independent stores: every node recomputed from scratch
        store = ArtifactStore(tmp_path / f"s{i}")
        report = build(PIPELINE, sc, store, progress=False)
        assert report.ok and report.executed == 5
        digests.append(
            {
                (st["node"], rel): sha
                for st in report.records["h"]["stages"].values()
                for rel, (_size, sha) in store.manifest(st["node"], st["key"])["files"].items()
                if not rel.endswith("zarr.json")  # metadata holds wall time and host
            }
        )
    assert digests[0] == digests[1]
    assert ("render", "files/heat.mp4") in digests[0] and ("initial", "u0/c/0/0") in digests[0]


def test_run_prints_each_video_path_that_exists(tmp_path):
    from tests.engine.engine_helpers import cp4d

    store = tmp_path / "store"
    scene = tmp_path / "heat-a.yaml"
    scene.write_text(
        "name: heat-a\ngrid: {n: 16, length: 1.0}\n"
        "heat: {alpha: 0.01, modes: [1, 1], t_end: 0.1, frames: 3, amplitude: 1.0}\n"
        "render: {fps: 10}\n"
    )
    out = cp4d(
        "run", str(scene), "--pipeline", "nodes.examples:PIPELINE", "--store", str(store), "-q",
        check=True,
    )  # fmt: skip
    lines = [ln for ln in out.stdout.splitlines() if ln.endswith(".mp4")]
    assert lines, out.stdout
    for ln in lines:
        scene_name, stage, rest = ln.split(" ", 2)
        path = rest.split(": ", 1)[1]
        assert scene_name == "heat-a"
        assert os.path.getsize(path) > 0 and str(store) in path
