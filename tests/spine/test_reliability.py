"""Issue 16 on the spine: bad input is exit 2 with file:line (never a traceback or a
hang), asset keys do not depend on where the checkout lies, data under a key is a
function of the key, and a collapsing solid is flagged by metrics."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from cp4d_graph.cli import main
from tests.engine.test_engine_reliability import alias_bomb
from tests.spine.conftest import EXAMPLES, build_files, errors

pytestmark = pytest.mark.filterwarnings("ignore:.*does not have a Zarr V3 specification")

BOUNCE = (EXAMPLES / "bounce.yaml").read_text()
SPINE = "nodes.pipeline:PIPELINE"


def _with(old: str, new: str, text: str = BOUNCE) -> str:
    assert old in text, old
    return text.replace(old, new)


# name -> (file content (str or bytes) or None for "no file", expected line or None, words)
BAD_INPUT = {
    "missing": (None, None, "scene file not found"),
    "binary": (b"\x00\xff\xfe\x80name: x\n", 1, "not UTF-8"),
    "binary_later": (BOUNCE.encode() + b"seed: \xff\n", 17, "not UTF-8"),
    "control_char": (_with("name: bounce", "name: bo\x07unce"), 2, "U+0007"),
    "huge_int": (BOUNCE + "seed: " + "9" * 5000 + "\n", 17, "too large"),
    "big_int": (BOUNCE + "seed: " + "9" * 40 + "\n", 17, "seed"),
    "nesting": ("name: deep\nduration: 1\nobjects: " + "[" * 3000 + "]" * 3000 + "\n", None, "nested"),
    "alias_bomb": (alias_bomb(), 9, "aliases"),
    "long_name": (_with("name: bounce", "name: " + "a" * 300), 2, "at most 100 characters"),
    "name_newline": (_with("name: bounce", 'name: "bounce\\n"'), 2, "name"),
    "density": (_with("density: 1000", "density: 1e-300"), 13, "density"),
    "quaternion": (_with("    color:", "    orientation: [1e200, 1e200, 0, 0]\n    color:"), 12, "orientation"),
    "similarity": (_with("    color:", "    similarity: {scale: 1e300}\n    color:"), 12, "similarity.scale"),
    "similarity_big": (_with("    color:", "    similarity: {scale: 1e9}\n    color:"), 12, "<= 1000"),
    "splats": (_with("ground:", "background: {splats: garbage.ply, ground_height: 0}\nground:"), 7, "cannot read splat PLY"),
    "mpm_settings": (
        (EXAMPLES / "jelly_drop.yaml").read_text() + "settings: {mpm: {cells_across: 1}}\n",
        17,
        "cells_across=1 must be >= 2",
    ),
    "infeasible": (
        (EXAMPLES / "jelly_drop.yaml").read_text().replace("E: 5.0e4", "E: 1.0e9") + "preset: draft\n",
        13,
        "lower E",
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(BAD_INPUT))
def test_bad_input_is_exit_2_with_file_and_line(tmp_path, capsys, case):
    content, line, words = BAD_INPUT[case]
    path = tmp_path / f"{case}.yaml"
    if content is not None:
        (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
    (tmp_path / "garbage.ply").write_bytes(
        b"ply\nformat ascii 1.0\nelement vertex 2\nend_header\n1 2\nx\n"
    )
    store = tmp_path / "store"
    t0 = time.perf_counter()
    rc = main(["run", str(path), "--store", str(store), "--pipeline", SPINE, "-q"])
    err = capsys.readouterr().err
    assert time.perf_counter() - t0 < 30, "bad input must be refused quickly"
    assert rc == 2, err
    where = f"{path.resolve() if content is not None else path}" + (f":{line}:" if line else ":")
    assert where in err, err
    assert words in err, err
    assert not store.exists(), "bad input wrote to the store"


def test_directory_given_as_scene_file(tmp_path, capsys):
    assert main(["run", str(tmp_path), "--store", str(tmp_path / "s"), "--pipeline", SPINE]) == 2
    assert f"{tmp_path}: is a directory" in capsys.readouterr().err


def _plan_keys(scene_file: Path) -> dict[str, str]:
    """Every stage's key for a scene file, from the planner alone (nothing runs)."""
    from cp4d_graph.engine import plan
    from cp4d_graph.store import ArtifactStore
    from nodes.pipeline import PIPELINE

    scene = PIPELINE.load_scene(scene_file.resolve(), {}, {})
    rest = [n for n in PIPELINE.nodes if n.name not in PIPELINE.prelude]  # a file needs no plan
    p = plan(PIPELINE, [scene], ArtifactStore(scene_file.parent / "empty-store"), nodes=rest)
    return {stage: p.tasks[tk].key for stage, tk in p.scenes[0].stages.items()}


def test_keys_depend_on_asset_bytes_and_relative_paths_not_on_the_checkout(tmp_path):
    from cp4d_graph.splats import write_splats
    from nodes.background import ground_splats

    text = (
        "name: moved\nduration: 0.5\nfps: 30\n"
        "background: {splats: assets/bg.ply, ground_height: 0.0}\n"
        "objects:\n  - name: cup\n    shape: {mesh: {path: assets/container.obj, scale: 0.5}}\n"
        "    position: [0, 0.6, 0]\n    material: {kind: rigid, density: 500}\n"
    )
    dirs = [tmp_path / "checkout-a" / "scenes", tmp_path / "elsewhere" / "deeper" / "b"]
    bg = ground_splats(0.0, (0.0, 0.0), 2.0, 8, "grass", (0.3, 0.6, 0.2))
    for d in dirs:
        (d / "assets").mkdir(parents=True)
        shutil.copy(EXAMPLES / "assets" / "container.obj", d / "assets")
        write_splats(bg, d / "assets" / "bg.ply")
        (d / "moved.yaml").write_text(text)
    a, b = (_plan_keys(d / "moved.yaml") for d in dirs)
    assert set(a) == {"lift", "refine", "simulate", "compose", "render", "metrics", "evaluate"}
    assert a == b
    # The asset's bytes are in the key: another mesh changes lift and what follows it.
    with open(dirs[1] / "assets" / "container.obj", "a") as f:
        f.write("v 0 0.001 0\n")
    c = _plan_keys(dirs[1] / "moved.yaml")
    assert c["lift"] != a["lift"] and c["render"] != a["render"]


SOFT = """
name: soft
duration: 0.5
fps: 30
preset: draft
ground: {height: 0.0, friction: 0.5, texture: plain}
objects:
  - name: gel
    shape: {box: {extents: [0.2, 0.2, 0.2]}}
    position: [0, 0.1001, 0]
    material: {kind: elastic, E: 1.0e3, nu: 0.3, density: 1000}
cameras:
  reference: {position: [0, 0.4, 1.2], look_at: [0, 0.1, 0], width: 24, height: 24}
  orbit: {frames: 2}
"""


@pytest.fixture(scope="module")
def soft_scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("soft")
    (root / "soft.yaml").write_text(SOFT)
    reports = [build_files([root / "soft.yaml"], root / f"store{i}") for i in range(2)]
    return root, reports


def test_recomputing_a_key_gives_byte_identical_data(soft_scene):
    from cp4d_graph import open_scene

    root, reports = soft_scene
    assert all(r.ok for r in reports), [errors(r) for r in reports]
    a, b = (open_scene(str(root / f"store{i}"), "soft") for i in range(2))
    for stage in a:
        assert a[stage].attrs["cp4d"]["key"] == b[stage].attrs["cp4d"]["key"]
        assert set(a[stage].variables) == set(b[stage].variables), stage
        for v in a[stage].variables:
            x, y = a[stage][v].values, b[stage][v].values
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), (stage, v)
    m = a["metrics"]
    assert "wall_time_s" not in m and "peak_rss_bytes" not in m
    assert m.attrs["simulate_wall_time_s"] > 0 and m.attrs["simulate_peak_rss_bytes"] > 0


def test_metrics_flag_volume_loss_naming_object_and_frame(soft_scene):
    from cp4d_graph import open_scene
    from nodes.metrics import VOLUME_LOSS_MAX

    root, _ = soft_scene
    arts = open_scene(str(root / "store0"), "soft")
    m, sim = arts["metrics"], arts["simulate"]
    # The 1 kPa cube cannot carry its own weight (rho g h = 2 kPa): it sags and stays
    # sagged, but the fixed-corotated volume barrier keeps every element upright.
    J = np.linalg.det(sim["F"].values.astype(np.float64))
    assert J.min() > 0.15
    lost = 1.0 - J.mean(axis=1)
    frame = int(m["volume_loss_frame"].sel(object="gel"))
    assert float(m["volume_loss"].sel(object="gel")) == pytest.approx(lost.max(), rel=1e-9)
    assert lost[frame] == lost.max()
    settled = float(m["settled_volume_loss"].sel(object="gel"))
    start = len(lost) - len(lost) // 4
    assert settled == pytest.approx(lost[start:].mean(), rel=1e-9)
    assert settled > VOLUME_LOSS_MAX
    assert float(m["min_det_F"].sel(object="gel")) == pytest.approx(J.min(), rel=1e-9)
    flags = json.loads(m.attrs["flags"])
    assert flags and all("object 'gel'" in f for f in flags)
    assert any(f"from frame {start} " in f and "cannot carry its load" in f for f in flags)
    assert not bool(m["valid"])


def test_an_inverted_element_stops_simulate_naming_frame_object_and_particle():
    """det F <= 0 never becomes data: the simulate node's per-frame record refuses it."""
    from cp4d_graph.engine import error_record
    from nodes import runs
    from solvers.errors import SimulationError
    from solvers.mpm import Box, ElasticMaterial, MPMObject, MPMSimulator

    objs = [
        MPMObject("a", ElasticMaterial(E=1e4, nu=0.3, rho=1000.0), Box((0, 0, 0), (0.1, 0.1, 0.1))),
        MPMObject(
            "b", ElasticMaterial(E=1e4, nu=0.3, rho=1000.0), Box((0.3, 0, 0), (0.4, 0.1, 0.1))
        ),
    ]
    sim = MPMSimulator(objs, preset="draft", fps=30, duration=0.1)
    n_a = sim.plan().object_slices["a"].stop
    store = runs.new_store()
    runs.mpm_frame(sim, sim.x, sim.v, sim.F, sim.diagnostics(), store)  # F = I: fine
    sim.frame = 4
    F = sim.F.copy()
    F[n_a + 2] = np.diag([1.0, 1.0, -0.2])  # a particle of "b" turned inside out
    with pytest.raises(SimulationError) as e:
        runs.mpm_frame(sim, sim.x, sim.v, F, sim.diagnostics(), store)
    assert (e.value.frame, e.value.object, e.value.particle) == (4, "b", n_a + 2)
    assert "det F" in str(e.value)
    rec = error_record(e.value, "simulate")
    assert rec["frame"] == 4 and rec["object"] == "b" and rec["particle"] == n_a + 2
