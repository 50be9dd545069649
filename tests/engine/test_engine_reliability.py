"""Issue 16's engine defects, each reproduced: a store that heals, no stale pairing after
``--until``, names checked on every read path, bad dataset entries isolated."""

from __future__ import annotations

import json
import time

import pytest
import yaml

from cp4d_graph import build, load_pipeline, load_scenes, open_scene
from cp4d_graph.cli import main
from cp4d_graph.index import read_index
from cp4d_graph.store import MANIFEST, ArtifactStore, MissingArtifactError
from solvers.errors import ConfigError
from tests.engine.engine_helpers import TOY, cp4d, write_dataset


def _build(ds, store, **kw):
    pipe = load_pipeline(TOY)
    return build(pipe, load_scenes(pipe, ds, dataset=True), store, progress=False, **kw)


def _key(store, scene, stage):
    return read_index(ArtifactStore(store), scene)["stages"][stage]["key"]


def test_deleted_manifest_is_quarantined_and_the_artifact_republished(tmp_path, counts, capsys):
    ds = write_dataset(tmp_path, {"a": {"size": {"n": 5}}})
    store = str(tmp_path / "store")
    assert _build(ds, store).ok
    key = _key(store, "a", "double")
    s = ArtifactStore(store)
    (s.path("double", key) / MANIFEST).unlink()  # an interrupted rm -rf, a partial copy
    # Before the rebuild, status, gc and open_scene agree that it is gone.
    assert main(["status", "--store", store]) == 1
    assert "double           missing" in capsys.readouterr().out
    assert main(["gc", "--dry-run", "--store", store]) == 0
    assert f"would remove incomplete double/{key}" in capsys.readouterr().out
    with pytest.raises(MissingArtifactError):
        open_scene(store, "a")
    # The rebuild computes it again and publishes it over the incomplete folder.
    counts.clear()
    r = _build(ds, store)
    assert r.ok and counts["double"] == 1
    assert s.has("double", key) and s.committed("double", key)
    s.verify("double", key)
    assert set(open_scene(store, "a")) == {"source", "double", "tail", "slow"}
    assert any(p.name.startswith(key) for p in s.quarantined())  # kept aside, not deleted
    assert main(["status", "--store", store]) == 0
    capsys.readouterr()
    # And it stays healed: the next build is all hits.
    counts.clear()
    assert _build(ds, store).executed == 0 and not counts


def test_commit_keeps_a_valid_artifact_of_another_writer(tmp_path):
    import xarray as xr

    s = ArtifactStore(tmp_path / "store")
    ds = xr.Dataset({"x": ("i", [1.0, 2.0])})
    assert s.commit("n", "k" * 64, ds, {}, s.staging("n", "k" * 64)) is True
    assert s.commit("n", "k" * 64, ds, {}, s.staging("n", "k" * 64)) is False
    assert not s.quarantined()


def test_until_never_pairs_a_stage_with_a_newer_version_of_its_inputs(tmp_path, capsys):
    ds = write_dataset(tmp_path, {"a": {"size": {"n": 5}}})
    store = str(tmp_path / "store")
    assert _build(ds, store).ok
    old_tail = _key(store, "a", "tail")
    (tmp_path / "scenes" / "a.yaml").write_text(yaml.safe_dump({"name": "a", "size": {"n": 7}}))
    r = _build(ds, store, until=["double"])
    assert r.ok  # a partial build is not a failure
    arts = open_scene(store, "a")
    assert set(arts) == {"source", "double"}  # tail and slow were built from n = 5
    assert arts["double"].sizes["i"] == 7
    rec = read_index(ArtifactStore(store), "a")
    assert rec["stages"]["tail"]["status"] == "stale" == rec["stages"]["slow"]["status"]
    assert rec["stages"]["tail"]["key"] == old_tail
    assert main(["status", "a", "--store", store]) == 0
    out = capsys.readouterr().out
    assert "tail             stale" in out and "rebuild" in out
    # gc may reclaim the stale artifacts: no current scene references them.
    assert main(["gc", "--dry-run", "--store", store]) == 0
    assert f"would remove artifact tail/{old_tail}" in capsys.readouterr().out
    # A full build brings every stage back to the current version.
    assert _build(ds, store).ok
    arts = open_scene(store, "a")
    assert set(arts) == {"source", "double", "tail", "slow"}
    assert arts["tail"].attrs["cp4d"]["inputs"]["double"]["key"] == _key(store, "a", "double")


def test_read_paths_refuse_names_that_leave_the_store(tmp_path, capsys):
    store = tmp_path / "deep" / "store"
    outside = tmp_path / "x.json"
    outside.write_text(json.dumps({"stages": {}}))
    for bad in ("../../x", "a/b", ".hidden", "a\n", "x" * 300, ""):
        with pytest.raises(ConfigError, match="scene name"):
            open_scene(str(store), bad)
        with pytest.raises(ConfigError, match="scene name"):
            read_index(ArtifactStore(store), bad)
    assert main(["show", "../../x", "--store", str(store)]) == 2
    assert main(["status", "../../x", "--store", str(store)]) == 2
    assert not store.exists(), "a read wrote into (or created) the store"
    assert json.loads(outside.read_text()) == {"stages": {}}
    capsys.readouterr()


def test_status_and_show_on_an_empty_or_malformed_index(tmp_path, capsys):
    store = tmp_path / "store"
    (store / "_index").mkdir(parents=True)
    (store / "_index" / "e.json").write_text("{}")
    (store / "_index" / "m.json").write_text(json.dumps({"stages": {"s": {"node": "s"}}}))
    assert main(["status", "--store", str(store)]) == 1
    out = capsys.readouterr()
    assert "e: empty" in out.out and "m: not built" in out.out
    assert "unreadable" in out.err  # m.json kept aside, with a warning
    assert main(["show", "e", "--store", str(store)]) == 1
    assert "no stage recorded" in capsys.readouterr().out


def alias_bomb(levels: int = 9, width: int = 10) -> str:
    """The billion laughs: ``levels`` anchors, each a list of ``width`` aliases of the
    previous one (width ** levels leaves in a few hundred bytes)."""
    names = "abcdefghijklmnopqrstuvwxyz"
    lines = [f"{names[0]}: &{names[0]} [" + ",".join(["x"] * width) + "]"]
    for i in range(1, levels):
        lines.append(f"{names[i]}: &{names[i]} [" + ",".join([f"*{names[i - 1]}"] * width) + "]")
    return "\n".join(lines) + "\nsize: {n: 3}\n"


def test_bad_dataset_entries_never_stop_the_other_scenes(tmp_path):
    ds = write_dataset(tmp_path, {"first": {"size": {"n": 3}}, "last": {"size": {"n": 4}}})
    (tmp_path / "scenes" / "bomb.yaml").write_text(alias_bomb())
    assert len((tmp_path / "scenes" / "bomb.yaml").read_bytes()) < 500
    (tmp_path / "scenes" / "bin.yaml").write_bytes(b"\x00\xff\xfe binary")
    (tmp_path / "scenes" / "nl.yaml").write_text('name: "x\\n"\n')
    data = yaml.safe_load(ds.read_text())
    data["scenes"] = [
        "scenes/first.yaml",
        "scenes/bomb.yaml",
        42,
        {"file": "scenes/missing.yaml"},
        {"nofile": 1},
        "scenes/bin.yaml",
        "scenes/nl.yaml",
        "scenes",
        "scenes/first.yaml",  # a duplicate name
        "scenes/last.yaml",
    ]
    ds.write_text(yaml.safe_dump(data))
    t0 = time.perf_counter()
    r = _build(ds, str(tmp_path / "store"))
    assert time.perf_counter() - t0 < 60
    assert set(r.records) - set(r.failed) == {"first", "last"}
    assert len(r.failed) == 8
    assert set(open_scene(str(tmp_path / "store"), "first")) == {"source", "double", "tail", "slow"}
    errs = {n: r.records[n]["error"]["message"] for n in r.failed}
    assert "aliases" in errs["bomb"] and "bomb.yaml:9" in errs["bomb"]
    assert "not UTF-8" in errs["bin"]
    assert "name" in errs["nl"]
    assert "is a directory" in errs["scenes"]
    assert "used by both" in errs["scenes[8]"]


def test_run_never_prints_the_videos_of_a_stale_render(tmp_path):
    """`cp4d run --until simulate` after a change must not list the render (and its mp4)
    that was built from the previous simulate."""
    scene = tmp_path / "h.yaml"
    text = (
        "name: h\ngrid: {n: 12, length: 1.0}\nrender: {fps: 10}\n"
        "heat: {alpha: 0.01, modes: [1, 1], t_end: 0.05, frames: 3, amplitude: 1.0}\n"
    )
    scene.write_text(text)
    store = str(tmp_path / "store")
    args = ["run", str(scene), "--store", store, "--pipeline", "nodes.examples:PIPELINE", "-q"]
    first = cp4d(*args, check=True)
    assert "heat.mp4" in first.stdout
    scene.write_text(text.replace("alpha: 0.01", "alpha: 0.02"))
    second = cp4d(*args, "--until", "simulate", check=True)
    assert "heat.mp4" not in second.stdout, second.stdout
    assert "render" not in open_scene(store, "h")
    assert read_index(ArtifactStore(store), "h")["stages"]["render"]["status"] == "stale"
