"""The CLI in real processes: crashes, corruption, concurrency, clusters, gc, exit codes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from cp4d_graph import ArtifactStore, Scene, build, open_scene
from cp4d_graph.index import read_index
from tests.engine.engine_helpers import REPO, TOY, cli_env, cp4d, write_dataset


def _scenes(n: int) -> dict[str, dict]:
    return {f"s{i}": {"size": {"n": 8 + i}, "scale": float(i)} for i in range(n)}


def test_help_does_not_import_torch():
    for cmd in ([], ["run"], ["build"], ["status"], ["show"], ["gc"]):
        proc = subprocess.run(
            [sys.executable, "-X", "importtime", "-m", "cp4d_graph.cli", *cmd, "--help"],
            cwd=REPO,
            env=cli_env(),
            capture_output=True,
            text=True,
            check=True,
        )
        assert "usage: cp4d" in proc.stdout
        imported = {
            line.split("|")[-1].strip().split(".")[0]
            for line in proc.stderr.splitlines()
            if "|" in line
        }
        assert "torch" not in imported and "numba" not in imported, cmd
        assert "--store" in proc.stdout or cmd == []


def test_kill_9_mid_write_then_rerun_recomputes_only_that_node(tmp_path):
    scene = tmp_path / "s.yaml"
    scene.write_text(yaml.safe_dump({"name": "k", "size": {"n": 12}, "write_delay": 0.4}))
    store = ArtifactStore(tmp_path / "store")
    args = [
        "run",
        str(scene),
        "--pipeline",
        TOY,
        "--store",
        str(store.root),
        "--until",
        "slow",
        "-q",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-m", "cp4d_graph.cli", *args],
        cwd=REPO,
        env=cli_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    deadline = time.time() + 120
    while time.time() < deadline:  # wait until `slow` has chunks on disk but is not done
        chunks = (
            list((store.root / "slow").glob(".tmp-*/group/z/c/*"))
            if (store.root / "slow").is_dir()
            else []
        )
        if chunks:
            break
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    else:
        pytest.fail("the write never started")
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert [a.node for a in store.artifacts()] == ["source"]  # slow never became visible
    assert len(store.stale_temporaries()) == 1  # ... its half-write is a dead temporary
    out = cp4d(*args[:-1], "--verify", check=True)
    assert "1 hit" in out.stdout and "executed 1 node" in out.stdout
    rec = read_index(store, "k")
    assert rec["stages"]["source"]["event"]["kind"] == "hit"
    assert rec["stages"]["slow"]["event"]["kind"] == "miss"
    arts = open_scene(store.root, "k")  # verified on open
    np.testing.assert_array_equal(arts["slow"].z.values, 3.0 * arts["source"].x.values)
    gc = cp4d("gc", "--dry-run", "--store", str(store.root), check=True)
    assert "would remove temporary slow/.tmp-" in gc.stdout


def test_concurrent_builds_on_one_store(tmp_path):
    ds = write_dataset(tmp_path, _scenes(6))
    store = ArtifactStore(tmp_path / "store")
    cmd = [
        sys.executable,
        "-m",
        "cp4d_graph.cli",
        "build",
        str(ds),
        "--pipeline",
        TOY,
        "--store",
        str(store.root),
        "-q",
    ]
    procs = [
        subprocess.Popen(
            cmd, cwd=REPO, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    arts = store.artifacts()
    assert len(arts) == 6 * 4 and len({(a.node, a.key) for a in arts}) == len(arts), arts
    for a in arts:
        store.verify(a.node, a.key)
    left = list(store.root.glob("*/.tmp-*"))
    assert not left, (left, outs)
    for i in range(6):
        rec = read_index(store, f"s{i}")
        assert rec["status"] == "ok" and set(rec["stages"]) == {"source", "double", "tail", "slow"}
        got = open_scene(store, f"s{i}")
        np.testing.assert_allclose(got["double"].y.values, float(i) * got["source"].x.values)


def test_local_cluster_with_two_worker_processes_and_existing_scheduler(tmp_path):
    from distributed import LocalCluster

    from tests.engine.toy_pipeline import PIPELINE

    store = ArtifactStore(tmp_path / "store")
    scenes = [Scene(n, p, tmp_path) for n, p in _scenes(4).items()]
    report = build(PIPELINE, scenes, store, workers=2, cores=2, progress=False)  # --workers 2
    assert report.ok, report.records
    assert report.threads.processes == 2 and report.executed == 16
    got = open_scene(store, "s3")
    assert float(got["tail"].total) == pytest.approx(3.0 * got["source"].x.values.sum())
    # --scheduler ADDRESS: an existing cluster (here two worker processes we started).
    scenes = [
        Scene(n, {**p, "scale": 10.0 + i}, tmp_path) for i, (n, p) in enumerate(_scenes(4).items())
    ]
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as cluster:
        report = build(PIPELINE, scenes, store, scheduler=cluster.scheduler_address, progress=False)
        workers = {w.pid for w in cluster.scheduler.workers.values()}
    assert report.ok and report.executed == 8  # double and tail of 4 scenes; the rest hit
    assert len(workers) == 2 and os.getpid() not in workers
    got = open_scene(store, "s2")
    np.testing.assert_allclose(got["double"].y.values, 12.0 * got["source"].x.values)


def test_failing_scene_exit_code_and_status(tmp_path):
    scenes = _scenes(3)
    scenes["s1"]["fail"] = True
    ds = write_dataset(tmp_path, scenes)
    store = str(tmp_path / "store")
    out = cp4d("build", str(ds), "--pipeline", TOY, "--store", store, "-q")
    assert out.returncode == 1, out.stderr
    assert "FAILED s1: ValueError in tail: scene s1: asked to fail" in out.stdout
    assert "2/3 scene(s) ok" in out.stdout
    st = cp4d("status", "--store", store, "--explain")
    assert st.returncode == 1
    assert "s1: failed" in st.stdout and "s0: ok" in st.stdout and "ValueError in tail" in st.stdout
    assert "[miss (new)" in st.stdout
    # A bad dataset file is exit 2 with a message naming the file and field.
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenes: []\n")
    out = cp4d("build", str(bad), "--pipeline", TOY, "--store", store)
    assert out.returncode == 2 and "bad.yaml: 'scenes' must be a non-empty list" in out.stderr


def test_show_summarises_and_json_prints_repr_and_metadata(tmp_path):
    ds = write_dataset(tmp_path, _scenes(1))
    store = str(tmp_path / "store")
    cp4d("build", str(ds), "--pipeline", TOY, "--store", store, "-q", check=True)
    out = cp4d("show", "s0", "--store", store, check=True)
    lines = out.stdout.splitlines()
    # The summary: one header per stage, its dims and each variable with dims and shape.
    assert [ln.split(":")[0] for ln in lines if ln.startswith("==")] == [
        f"== s0 / {st}" for st in read_index(ArtifactStore(store), "s0")["stages"]
    ]
    assert "  y(i) float64 8 [m]" in lines and "  dims: i=8" in lines
    assert "<xarray.Dataset>" not in out.stdout and '"params"' not in out.stdout
    assert len(lines) < 40
    out = cp4d("show", "s0", "double", "--json", "--store", store, check=True)
    assert (
        "<xarray.Dataset>" in out.stdout
        and '"params": {' in out.stdout
        and '"scale": 0.0' in out.stdout
    )
    assert cp4d("show", "nope", "--store", store).returncode == 2


def test_gc_dry_run_lists_exactly_the_unreferenced_and_gc_removes_only_those(tmp_path):
    scenes = _scenes(3)
    ds = write_dataset(tmp_path, scenes)
    store = ArtifactStore(tmp_path / "store")
    cp4d("build", str(ds), "--pipeline", TOY, "--store", str(store.root), "-q", check=True)
    old = read_index(store, "s2")["stages"]
    scenes["s2"]["scale"] = 9.0  # s2's double and tail get new keys; the old ones are orphans
    ds = write_dataset(tmp_path, scenes)
    cp4d("build", str(ds), "--pipeline", TOY, "--store", str(store.root), "-q", check=True)
    orphans = {f"double/{old['double']['key']}", f"tail/{old['tail']['key']}"}
    before = {f"{a.node}/{a.key}" for a in store.artifacts()}
    dry = cp4d("gc", "--dry-run", "--store", str(store.root), check=True)
    listed = {
        line.split()[-1]
        for line in dry.stdout.splitlines()
        if line.startswith("would remove artifact")
    }
    assert listed == orphans
    assert {f"{a.node}/{a.key}" for a in store.artifacts()} == before  # nothing removed
    assert list((store.root / "_locks").glob("*.lock"))
    cp4d("gc", "--store", str(store.root), check=True)
    assert {f"{a.node}/{a.key}" for a in store.artifacts()} == before - orphans
    assert not list((store.root / "_locks").glob("*.lock"))  # idle lock files pruned
    again = cp4d("build", str(ds), "--pipeline", TOY, "--store", str(store.root), "-q", check=True)
    assert "executed 0 node(s)" in again.stdout


def test_kill_9_of_a_distributed_worker_mid_write(tmp_path):
    """The worker writing `slow` dies; Dask reruns the task elsewhere; nothing corrupt."""
    import threading

    from tests.engine.toy_pipeline import PIPELINE

    store = ArtifactStore(tmp_path / "store")
    sc = [Scene("w", {"size": {"n": 12}, "write_delay": 0.4}, tmp_path)]
    out: dict = {}
    t = threading.Thread(
        target=lambda: out.update(
            r=build(PIPELINE, sc, store, until=["slow"], workers=2, cores=2, progress=False)
        )
    )
    t.start()
    deadline = time.time() + 120
    while time.time() < deadline:
        tmps = [p for p in store.root.glob("slow/.tmp-*") if list(p.glob("group/z/c/*"))]
        if tmps:
            break
        time.sleep(0.02)
    else:
        pytest.fail("the write never started")
    pid = int(tmps[0].name.split("~")[2])
    assert pid != os.getpid()
    (src,) = store.artifacts()
    before = store.manifest("source", src.key)
    os.kill(pid, signal.SIGKILL)
    t.join(timeout=300)
    report = out["r"]
    assert report.ok, report.records
    key = report.records["w"]["stages"]["slow"]["key"]
    store.verify("slow", key)
    arts = open_scene(store, "w")
    np.testing.assert_array_equal(arts["slow"].z.values, 3.0 * arts["source"].x.values)
    dead = store.stale_temporaries()
    assert [int(p.name.split("~")[2]) for p in dead] == [pid]
    # Only `slow` was redone: `source` is the artifact committed before the kill.
    assert report.records["w"]["stages"]["source"]["key"] == src.key
    assert store.manifest("source", src.key) == before


def test_pipeline_selection_env_and_errors(tmp_path, monkeypatch):
    scene = tmp_path / "p.yaml"
    scene.write_text(yaml.safe_dump({"name": "p", "size": {"n": 4}}))
    store = str(tmp_path / "store")
    env = {**cli_env(), "CP4D_PIPELINE": TOY}
    out = subprocess.run(
        [sys.executable, "-m", "cp4d_graph.cli", "run", str(scene), "--store", store, "-q"],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert read_index(ArtifactStore(store), "p")["pipeline"] == "toy"
    bad = cp4d("run", str(scene), "--store", store, "--pipeline", "no_such_module:P")
    assert bad.returncode == 2 and "pipeline 'no_such_module:P': cannot import" in bad.stderr
    from cp4d_graph.defaults import DEFAULT_PIPELINE
    from cp4d_graph.pipeline import load_pipeline

    # Without --pipeline or $CP4D_PIPELINE, the one default in cp4d_graph/defaults.py.
    monkeypatch.delenv("CP4D_PIPELINE", raising=False)
    assert load_pipeline().name == load_pipeline(DEFAULT_PIPELINE).name
