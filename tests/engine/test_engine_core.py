"""The engine in-process: keys per stage, recompute rules, hits, failures, corruption."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cp4d_graph import ArtifactStore, CorruptArtifactError, Pipeline, Scene, build, open_scene, plan
from cp4d_graph.events import EventKind, MissReason
from cp4d_graph.index import read_index
from cp4d_graph.pipeline import SceneFailure, load_dataset
from cp4d_graph.threads import plan_threads
from solvers.errors import ConfigError
from tests.engine.toy_pipeline import PIPELINE, double, slow, source, tail


def scene(name: str, root: Path, **params) -> Scene:
    base = {"size": {"n": 12}, "scale": 2.0, "unrelated": {"x": 1}}
    base.update(params)
    return Scene(name, base, root)


def keys_of(pipeline: Pipeline, sc: Scene, store: ArtifactStore) -> dict[str, str]:
    p = plan(pipeline, [sc], store)
    out = {}
    for stage, st in p.scenes[0].stages.items():
        out[stage] = st.key if not isinstance(st, str) else p.tasks[st].key
    return out


def test_unread_parameter_leaves_keys_unchanged(tmp_path):
    store = ArtifactStore(tmp_path / "store")
    base = keys_of(PIPELINE, scene("a", tmp_path), store)
    assert keys_of(PIPELINE, scene("a", tmp_path, unrelated={"x": 2, "more": [1]}), store) == base
    # ... while a read parameter changes exactly its node and what depends on it.
    changed = keys_of(PIPELINE, scene("a", tmp_path, scale=3.0), store)
    assert [s for s in base if base[s] != changed[s]] == ["double", "tail"]


def test_hit_is_bit_identical_and_does_not_execute(tmp_path, counts):
    store = tmp_path / "store"
    sc = [scene("a", tmp_path), scene("b", tmp_path, scale=5.0)]
    first = build(PIPELINE, sc, store, progress=False)
    assert first.ok and first.executed == 6  # source and slow shared by both scenes
    assert counts == {"source": 1, "double": 2, "tail": 2, "slow": 1}
    before = {s: ds.load() for s, ds in open_scene(store, "b").items()}
    counts.clear()
    second = build(PIPELINE, sc, store, progress=False)
    assert second.executed == 0 and not counts
    assert {e.kind for e in second.events} == {EventKind.HIT}
    after = open_scene(store, "b")
    for stage, ds in before.items():
        for var in ds.data_vars:
            a, b = ds[var].values, after[stage][var].values
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
    # Recomputing a key (artifact deleted) is bit-identical too: randomness is keyed.
    st = ArtifactStore(store)
    key = second.records["b"]["stages"]["source"]["key"]
    st.remove(st.path("source", key))
    third = build(PIPELINE, sc, store, progress=False)
    assert third.executed == 1
    assert (
        open_scene(store, "b")["source"].x.values.tobytes() == before["source"].x.values.tobytes()
    )


def test_version_bump_reexecutes_downstream_only(tmp_path, counts):
    store = tmp_path / "store"
    sc = [scene("a", tmp_path)]
    build(PIPELINE, sc, store, progress=False)
    counts.clear()
    bumped = Pipeline("toy", [source, dataclasses.replace(double, version="2"), tail, slow])
    report = build(bumped, sc, store, progress=False)
    assert counts == {"double": 1, "tail": 1}
    ev = {e.node: e for e in report.events}
    assert ev["source"].kind == EventKind.HIT and ev["slow"].kind == EventKind.HIT
    assert ev["double"].reason == MissReason.VERSION_CHANGED and "1 -> 2" in ev["double"].detail
    assert ev["tail"].reason == MissReason.INPUTS_CHANGED


def test_miss_reasons_name_the_changed_parameter(tmp_path):
    store = tmp_path / "store"
    build(PIPELINE, [scene("a", tmp_path)], store, progress=False)
    report = build(PIPELINE, [scene("a", tmp_path, scale=4.0)], store, progress=False)
    ev = {e.node: e for e in report.events}
    assert ev["double"].reason == MissReason.PARAMS_CHANGED
    assert ev["double"].detail == "scale: 2.0 -> 4.0"
    assert ev["source"].kind == EventKind.HIT


def test_failing_scene_is_recorded_and_others_complete(tmp_path):
    store = tmp_path / "store"
    sc = [
        scene("good", tmp_path),
        scene("bad", tmp_path, fail=True),
        scene("nosize", tmp_path, size={}),
    ]
    report = build(PIPELINE, sc, store, progress=False)
    assert not report.ok and sorted(report.failed) == ["bad", "nosize"]
    good, bad, nosize = (report.records[n] for n in ("good", "bad", "nosize"))
    assert good["status"] == "ok" and all(s["status"] == "ok" for s in good["stages"].values())
    err = bad["stages"]["tail"]["error"]
    assert (err["type"], err["node"]) == ("ValueError", "tail") and "asked to fail" in err[
        "message"
    ]
    assert bad["stages"]["double"]["status"] == "ok"  # only the failing node and below
    # A missing required parameter fails its node with a message naming the path ...
    err = nosize["stages"]["source"]["error"]
    assert err["type"] == "ConfigError" and "'size.n'" in err["message"]
    # ... and everything downstream is skipped with the root cause.
    assert nosize["stages"]["tail"]["status"] == "skipped"
    assert nosize["stages"]["tail"]["error"]["node"] == "source"
    assert set(open_scene(store, "good")) == {"source", "double", "tail", "slow"}


def _flip_a_chunk_byte(store: ArtifactStore, node: str, key: str) -> Path:
    chunk = next(p for p in (store.path(node, key)).rglob("c/*") if p.is_file())
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0x01
    chunk.write_bytes(bytes(data))
    return chunk


def test_flipped_byte_is_detected_moved_aside_and_recomputed(tmp_path, counts):
    store = ArtifactStore(tmp_path / "store")
    sc = [scene("a", tmp_path)]
    first = build(PIPELINE, sc, store, progress=False)
    key = first.records["a"]["stages"]["source"]["key"]
    good = open_scene(store, "a")["source"].x.values.copy()
    _flip_a_chunk_byte(store, "source", key)
    with pytest.raises(CorruptArtifactError, match="source/" + key):
        open_scene(store, "a")
    assert not store.has("source", key) and len(store.quarantined()) == 1
    counts.clear()
    report = build(PIPELINE, sc, store, progress=False)  # the next build recomputes it
    assert counts == {"source": 1}
    assert open_scene(store, "a")["source"].x.values.tobytes() == good.tobytes()
    ev = {e.node: e for e in report.events}
    assert ev["source"].reason == MissReason.ABSENT


def test_verify_detects_corrupt_hit(tmp_path, counts):
    store = ArtifactStore(tmp_path / "store")
    sc = [scene("a", tmp_path)]
    first = build(PIPELINE, sc, store, progress=False)
    key = first.records["a"]["stages"]["double"]["key"]
    _flip_a_chunk_byte(store, "double", key)
    counts.clear()
    plain = build(PIPELINE, sc, store, progress=False)
    # Hits read no data: the flipped byte goes unnoticed without --verify.
    assert plain.executed == 0 and not store.quarantined()
    assert {e.kind for e in plain.events} == {EventKind.HIT}
    report = build(PIPELINE, sc, store, progress=False, verify=True)
    assert counts == {"double": 1}
    ev = {e.node: e for e in report.events}
    assert ev["double"].kind == EventKind.CORRUPT_RECOMPUTE and "sha256" in ev["double"].detail
    store.verify("double", key)


def test_corrupt_input_of_a_miss_is_recomputed_inline(tmp_path, counts):
    store = ArtifactStore(tmp_path / "store")
    first = build(PIPELINE, [scene("a", tmp_path)], store, progress=False)
    key = first.records["a"]["stages"]["source"]["key"]
    _flip_a_chunk_byte(store, "source", key)
    counts.clear()
    report = build(PIPELINE, [scene("a", tmp_path, scale=7.0)], store, progress=False)
    assert report.ok and counts == {"source": 1, "double": 1, "tail": 1}
    kinds = [(e.node, e.kind) for e in report.events]
    assert ("source", EventKind.CORRUPT_RECOMPUTE) in kinds
    assert read_index(store, "a")["stages"]["source"]["event"]["kind"] == "corrupt-recompute"
    arts = open_scene(store, "a")
    np.testing.assert_array_equal(arts["double"].y.values, 7.0 * arts["source"].x.values)


def test_until_culls_and_only_selects(tmp_path, counts):
    store = tmp_path / "store"
    sc = [scene("a", tmp_path), scene("b", tmp_path, scale=3.0)]
    report = build(PIPELINE, sc, store, until=["double"], only=["b"], progress=False)
    assert set(report.records) == {"b"} and set(report.records["b"]["stages"]) == {
        "source",
        "double",
    }
    assert counts == {"source": 1, "double": 1}
    with pytest.raises(ConfigError, match="unknown stage 'nope'"):
        build(PIPELINE, sc, store, until=["nope"], progress=False)
    with pytest.raises(ConfigError, match="unknown scene"):
        build(PIPELINE, sc, store, only=["zzz"], progress=False)


def test_side_files_are_published_and_checksummed(tmp_path):
    from nodes.examples import PIPELINE as EXAMPLES

    sc = Scene(
        "h",
        {"grid": {"n": 9}, "heat": {"alpha": 0.01, "t_end": 0.1, "modes": [1, 1], "frames": 3}},
        tmp_path,
    )
    store = ArtifactStore(tmp_path / "store")
    report = build(EXAMPLES, [sc], store, progress=False)
    assert report.ok, report.records
    key = report.records["h"]["stages"]["render"]["key"]
    files = store.files("render", key)
    assert set(files) == {"heat.mp4"} and files["heat.mp4"].stat().st_size > 0
    assert store.attrs("render", key)["cp4d"]["files"] == ["heat.mp4"]
    with open(files["heat.mp4"], "r+b") as f:
        f.seek(10)
        b = f.read(1)
        f.seek(10)
        f.write(bytes([b[0] ^ 0xFF]))
    with pytest.raises(CorruptArtifactError, match="files/heat.mp4"):
        store.verify("render", key)


def test_provenance_attrs(tmp_path):
    store = ArtifactStore(tmp_path / "store")
    report = build(PIPELINE, [scene("a", tmp_path)], store, progress=False)
    key = report.records["a"]["stages"]["double"]["key"]
    prov = store.attrs("double", key)["cp4d"]
    assert prov["params"] == {"scale": 2.0}
    assert prov["inputs"]["source"]["key"] == report.records["a"]["stages"]["source"]["key"]
    assert set(prov["libs"]) >= {"numba", "numpy", "torch"}
    for field in ("wall_time_s", "peak_rss_bytes", "host", "created"):
        assert prov[field]
    ds = open_scene(store, "a")["double"]
    assert ds.y.attrs["units"] == "m" and ds.y.dims == ("i",)


def test_thread_budget_never_exceeds_cores():
    assert plan_threads(cores=8).numba_threads == 1 and plan_threads(cores=8).threads == 8
    p = plan_threads(cores=8, numba_threads=4)
    assert (p.threads, p.numba_threads) == (2, 4)
    p = plan_threads(cores=8, workers=2, threads=2)
    assert (p.processes, p.threads, p.numba_threads) == (2, 2, 2)
    for kw in ({"threads": 3, "numba_threads": 3}, {"workers": 9}, {"threads": 0}):
        with pytest.raises(ConfigError):
            plan_threads(cores=8, **kw)
    for cores in range(1, 9):
        for t in (None, 1, 2):
            for n in (None, 1, 2):
                try:
                    p = plan_threads(cores=cores, threads=t, numba_threads=n)
                except ConfigError:
                    continue
                assert p.processes * p.threads * p.numba_threads <= cores


def test_dataset_file_scene_that_fails_to_load_is_recorded(tmp_path):
    (tmp_path / "ok.yaml").write_text("size: {n: 5}\n")
    (tmp_path / "broken.yaml").write_text("size: {n: [\n")
    (tmp_path / "d.yaml").write_text(
        "defaults: {scale: 4.0}\nscenes: [ok.yaml, broken.yaml, missing.yaml,"
        " {file: ok.yaml, overrides: {name: ok2, scale: 1.0}}]\n"
    )
    scenes, _ = load_dataset(tmp_path / "d.yaml", PIPELINE)
    report = build(PIPELINE, scenes, tmp_path / "store", progress=False)
    assert sorted(report.failed) == ["broken", "missing"]
    assert "broken.yaml:2: invalid yaml" in report.records["broken"]["error"]["message"].lower()
    assert "missing.yaml: file not found" in report.records["missing"]["error"]["message"]
    arts = open_scene(tmp_path / "store", "ok")
    np.testing.assert_allclose(arts["double"].y.values, 4.0 * arts["source"].x.values)
    arts = open_scene(tmp_path / "store", "ok2")
    np.testing.assert_allclose(arts["double"].y.values, 1.0 * arts["source"].x.values)
    # A second scene of the same name is a failed entry of its own; the first one builds.
    (tmp_path / "dup.yaml").write_text("scenes: [ok.yaml, ok.yaml]\n")
    first, second = load_dataset(tmp_path / "dup.yaml", PIPELINE)[0]
    assert first.name == "ok" and isinstance(second, SceneFailure)
    assert second.name == "scenes[1]" and "scene name 'ok' is used by both" in str(second.error)


def test_numba_thread_budget_is_applied_inside_tasks(tmp_path):
    from tests.engine.toy_pipeline import THREADS_PIPELINE

    for n in (1, 2):
        sc = [Scene(f"t{n}", {}, tmp_path)]
        report = build(
            THREADS_PIPELINE, sc, tmp_path / f"s{n}", cores=2, numba_threads=n, progress=False
        )
        assert report.threads.threads * n <= 2
        ds = open_scene(tmp_path / f"s{n}", f"t{n}")["threads"]
        assert int(ds.numba_threads) == n and int(ds.ctx) == n


def test_file_parameters_are_resolved_and_hashed_by_content(tmp_path, counts):
    from tests.engine.toy_pipeline import FILE_PIPELINE

    (tmp_path / "data").mkdir()
    table = tmp_path / "data" / "t.txt"
    table.write_text("1 2 3\n")
    store = ArtifactStore(tmp_path / "store")
    sc = [Scene("f", {"table": "data/t.txt"}, tmp_path)]
    first = build(FILE_PIPELINE, sc, store, progress=False)
    assert float(open_scene(store, "f")["checksum"]["sum"]) == 6.0
    assert build(FILE_PIPELINE, sc, store, progress=False).executed == 0
    table.write_text("1 2 3 4\n")  # same path, new bytes: a miss that names the param
    second = build(FILE_PIPELINE, sc, store, progress=False)
    assert second.executed == 1 and float(open_scene(store, "f")["checksum"]["sum"]) == 10.0
    ev = second.events[0]
    assert ev.reason == MissReason.PARAMS_CHANGED and ev.detail.startswith("table.sha256: ")
    assert (
        first.records["f"]["stages"]["checksum"]["key"]
        != second.records["f"]["stages"]["checksum"]["key"]
    )
    missing = build(
        FILE_PIPELINE, [Scene("g", {"table": "nope.txt"}, tmp_path)], store, progress=False
    )
    err = missing.records["g"]["stages"]["checksum"]["error"]
    assert err["type"] == "ConfigError" and "relative to the scene file" in err["message"]


def test_bad_scene_names_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="scene name"):
        build(
            PIPELINE,
            [Scene("../evil", {"size": {"n": 3}}, tmp_path)],
            tmp_path / "store",
            progress=False,
        )


def test_peak_memory_of_a_node_is_recorded(tmp_path):
    from tests.engine.toy_pipeline import MEMORY_PIPELINE

    store = ArtifactStore(tmp_path / "store")
    report = build(
        MEMORY_PIPELINE, [Scene("m", {"mib": 200}, tmp_path)], store, threads=1, progress=False
    )
    prov = store.attrs("hog", report.records["m"]["stages"]["hog"]["key"])["cp4d"]
    grew = prov["peak_rss_bytes"] - prov["rss_before_bytes"]
    assert 150 * 2**20 < grew < 400 * 2**20  # the node touched 200 MiB for ~0.1 s


def test_unreadable_index_is_kept_aside_and_rebuilt_from_hits(tmp_path, counts):
    store = ArtifactStore(tmp_path / "store")
    sc = [scene("a", tmp_path)]
    build(PIPELINE, sc, store, progress=False)
    (store.root / "_index" / "a.json").write_text("{ not json")
    from cp4d_graph.index import referenced

    with pytest.raises(ConfigError, match="unreadable"):  # gc refuses to guess
        referenced(store)
    counts.clear()
    report = build(PIPELINE, sc, store, progress=False)
    assert report.ok and not counts  # all hits: artifacts were never at risk
    assert (store.root / "_index" / "a.json.unreadable").read_text() == "{ not json"
    assert read_index(store, "a")["status"] == "ok"
