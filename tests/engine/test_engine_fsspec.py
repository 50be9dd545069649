"""The same engine on an fsspec URL (memory://): manifest-last commit, corruption, gc."""

from __future__ import annotations

import uuid

import fsspec
import numpy as np
import pytest

from cp4d_graph import ArtifactStore, CorruptArtifactError, Scene, build, open_scene
from cp4d_graph.events import EventKind
from cp4d_graph.index import read_index, referenced
from cp4d_graph.store import MANIFEST, FsspecArtifactStore
from tests.engine.toy_pipeline import PIPELINE


@pytest.fixture
def url():
    u = f"memory://cp4d-test-{uuid.uuid4().hex[:8]}/store"
    yield u
    fs = fsspec.filesystem("memory")
    root = u.split("://", 1)[1].split("/")[0]
    if fs.exists(f"/{root}"):
        fs.rm(f"/{root}", recursive=True)


def test_build_hit_and_open_on_memory_url(url, tmp_path, counts):
    store = ArtifactStore(url)
    assert isinstance(store, FsspecArtifactStore)
    sc = [Scene("a", {"size": {"n": 7}, "scale": 3.0}, tmp_path)]
    report = build(PIPELINE, sc, url, progress=False)
    assert report.ok and report.executed == 4
    arts = open_scene(url, "a")
    np.testing.assert_allclose(arts["double"].y.values, 3.0 * arts["source"].x.values)
    counts.clear()
    again = build(PIPELINE, sc, url, progress=False)
    assert again.executed == 0 and not counts and {e.kind for e in again.events} == {EventKind.HIT}
    assert {(a.node, a.key) for a in store.artifacts()} == referenced(store)
    assert read_index(store, "a")["status"] == "ok"


def test_interrupted_upload_is_never_read_and_corruption_is_caught(url, tmp_path, counts):
    store = ArtifactStore(url)
    sc = [Scene("a", {"size": {"n": 7}}, tmp_path)]
    report = build(PIPELINE, sc, url, progress=False)
    key = report.records["a"]["stages"]["tail"]["key"]
    # An upload killed before its manifest: the group exists but is not committed.
    store.fs.rm_file(store._p("tail", key, MANIFEST))
    assert not store.has("tail", key) and [p.name for p in store.stale_temporaries()] == [key]
    counts.clear()
    build(PIPELINE, sc, url, progress=False)
    assert counts == {"tail": 1} and store.has("tail", key)
    # A flipped byte in a chunk object.
    src = report.records["a"]["stages"]["source"]["key"]
    chunk = next(p for p in store.fs.find(store._p("source", src)) if "/c/" in p)
    data = bytearray(store.fs.cat_file(chunk))
    data[-1] ^= 0xFF
    store.fs.pipe_file(chunk, bytes(data))
    with pytest.raises(CorruptArtifactError, match="sha256 mismatch"):
        open_scene(url, "a")
    assert len(store.quarantined()) == 1 and not store.has("source", src)
    counts.clear()
    build(PIPELINE, sc, url, progress=False)
    assert counts == {"source": 1}
    store.verify("source", src)
