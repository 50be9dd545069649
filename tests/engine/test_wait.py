"""What a user sees during long work: frame progress, heartbeats in `cp4d status`, the
thread plan of a single scene, `show` summaries, `--explain` details, storage encoding."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import xarray as xr

from cp4d_graph import ArtifactStore, Pipeline, Scene, build, node, open_scene, param
from cp4d_graph import progress as P
from cp4d_graph.cli import main
from cp4d_graph.events import MissReason, explain_miss
from cp4d_graph.index import Heartbeat, heartbeats
from cp4d_graph.store import DECIMALS_ATTR, KEEPBITS_ATTR, quantum, storage_encoding
from cp4d_graph.threads import plan_threads
from tests.engine.engine_helpers import TOY, write_dataset

GATE = threading.Event()  # the `frames` node waits on it after its first frames


@node("frames", version="1", params={"n": param("n", default=10), "hold": param("hold", default=0)})
def frames(ctx, *, n: int, hold: int) -> xr.Dataset:
    """Reports n frames (10 substeps each); after `hold` of them waits for GATE."""
    for f in range(1, n + 1):
        P.report(f, n, 10 * f)
        if f == hold:
            assert GATE.wait(60), "the test never released the gate"
    return xr.Dataset({"n": ((), n)})


FRAMES = Pipeline("toy-frames", [frames])


def test_report_is_silent_without_a_sink_and_per_thread():
    P.report(1, 2, 3)  # no sink installed: nothing happens, nothing fails
    got: dict[str, list] = {"a": [], "b": []}

    def worker(name: str, n: int) -> None:
        with P.reporting(lambda d, t, s: got[name].append((d, t, s))):
            for f in range(n):
                P.report(f + 1, n, f)
                time.sleep(0.001)

    ts = [threading.Thread(target=worker, args=(k, n)) for k, n in (("a", 5), ("b", 3))]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert got["a"] == [(f + 1, 5, f) for f in range(5)]
    assert got["b"] == [(f + 1, 3, f) for f in range(3)]


def test_status_shows_the_running_stage_and_frame_then_the_result(tmp_path, capsys):
    store = tmp_path / "store"
    GATE.clear()
    done: dict = {}
    t = threading.Thread(
        target=lambda: done.update(
            r=build(FRAMES, [Scene("s0", {"n": 8, "hold": 3}, tmp_path)], store, progress=False)
        )
    )
    t.start()
    try:
        deadline = time.time() + 60
        while time.time() < deadline:
            hb = heartbeats(ArtifactStore(store)).get("s0", [])
            if hb and hb[0]["done"] == 3:
                break
            time.sleep(0.05)
        else:
            pytest.fail("no heartbeat with frame 3 appeared")
        assert hb[0]["stage"] == "frames" and hb[0]["total"] == 8 and hb[0]["state"] == "running"
        rc = main(["status", "--store", str(store)])
        out = capsys.readouterr().out
        assert "s0: running (first build)" in out, out  # not "not built"
        assert "running: frames frame 3/8, 30 substeps, since " in out, out
        assert rc == 0
    finally:
        GATE.set()
        t.join(60)
    assert done["r"].ok
    assert heartbeats(ArtifactStore(store)) == {}  # removed when the task ended
    main(["status", "--store", str(store)])
    out = capsys.readouterr().out
    assert "s0: ok" in out and "running" not in out


def test_a_heartbeat_of_a_dead_process_is_shown_stale(tmp_path, capsys):
    store = ArtifactStore(tmp_path / "store")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    beat = Heartbeat(store, "s0", "simulate", "k" * 64)
    beat.info["pid"] = dead.pid
    beat.tick(12, 61, 3400)
    beat._write()  # what the dead process wrote last
    (hb,) = heartbeats(store)["s0"]
    assert hb["state"] == "stale" and hb["done"] == 12
    rc = main(["status", "--store", str(store.root)])
    out = capsys.readouterr().out
    assert "STALE: simulate frame 12/61, 3,400 substeps" in out and "died" in out, out
    assert rc == 1  # nothing is built and nothing runs
    # An old heartbeat of a live process (a hang outside Python) is stale too.
    beat.info["pid"] = 1
    store.write_text(beat.rel, json.dumps({**beat.info, "updated": time.time() - 3600}))
    assert heartbeats(store)["s0"][0]["state"] == "stale"


def test_bars_show_frames_substeps_per_second_and_an_eta():
    out = io.StringIO()
    bars = P.Bars({"simulate": 2, "render": 1}, stream=out)
    bars.tick("t1", "ball simulate", 1, 10, 100)
    time.sleep(0.05)
    bars.tick("t1", "ball simulate", 5, 10, 500)
    text = out.getvalue()
    assert "ball simulate" in text and "5/10" in text and "substeps/s" in text, text
    assert "frame" in text
    bars.finished("t1", "simulate")
    assert bars.stages["simulate"].n == 1 and bars.overall.n == 1
    bars.close()
    assert "overall" in out.getvalue()
    tick = P.Tick()
    tick.update(0, 10, 0)
    time.sleep(0.02)
    tick.update(5, 10, 50)
    fps, sub_s = tick.rates()
    assert sub_s == pytest.approx(10 * fps) and tick.eta_s() == pytest.approx(5 / fps, rel=0.2)
    assert P.fmt_duration(40) == "40 s" and P.fmt_duration(480) == "8 min"


def test_build_draws_task_bars_on_a_terminal_and_is_quiet_otherwise(tmp_path, capsys, monkeypatch):
    GATE.set()
    build(FRAMES, [Scene("q", {"n": 4}, tmp_path)], tmp_path / "a", progress=True)
    err = capsys.readouterr().err
    assert "substeps/s" not in err and "[1/1" in err  # a log line, no bars
    monkeypatch.setattr(P, "is_terminal", lambda stream=None: True)
    build(FRAMES, [Scene("q", {"n": 4}, tmp_path)], tmp_path / "b", progress=True)
    err = capsys.readouterr().err
    assert "q frames" in err and "substeps/s" in err and "overall" in err, err
    build(FRAMES, [Scene("q", {"n": 5}, tmp_path)], tmp_path / "c", progress=False)
    assert capsys.readouterr().err == ""  # -q: nothing at all


def test_thread_plan_gives_a_single_scene_every_core(tmp_path):
    p = plan_threads(cores=8, width=1)
    assert (p.threads, p.numba_threads) == (1, 8)
    p = plan_threads(cores=8, width=3)
    assert (p.threads, p.numba_threads) == (3, 2)
    p = plan_threads(cores=8, width=100)
    assert (p.threads, p.numba_threads) == (8, 1)
    p = plan_threads(cores=8, workers=2, width=1)
    assert (p.processes, p.threads, p.numba_threads) == (2, 1, 4)
    p = plan_threads(cores=8, threads=2, width=1)  # what the user asks for wins
    assert (p.threads, p.numba_threads) == (2, 4)
    from tests.engine.toy_pipeline import THREADS_PIPELINE

    one = build(THREADS_PIPELINE, [Scene("t", {}, tmp_path)], tmp_path / "one", cores=2,
                progress=False)  # fmt: skip
    assert (one.threads.threads, one.threads.numba_threads) == (1, 2)
    assert int(open_scene(tmp_path / "one", "t")["threads"].ctx) == 2
    # Two scenes that share their key are one task: still one chain, every core.
    same = build(THREADS_PIPELINE, [Scene(f"t{i}", {}, tmp_path) for i in range(2)],
                 tmp_path / "same", cores=2, progress=False)  # fmt: skip
    assert (same.threads.threads, same.threads.numba_threads) == (1, 2)
    GATE.set()
    two = build(FRAMES, [Scene(f"f{i}", {"n": i + 1}, tmp_path) for i in range(2)],
                tmp_path / "two", cores=2, progress=False)  # fmt: skip
    assert (two.threads.threads, two.threads.numba_threads) == (2, 1)


def test_tasks_run_with_single_threaded_blas(tmp_path):
    # Two render threads in a threaded OpenBLAS deadlocked a physbench build (numpy#17752):
    # after a build's first task, every BLAS pool of the process has one thread.
    from threadpoolctl import threadpool_info

    from tests.engine.toy_pipeline import THREADS_PIPELINE

    np.ones((64, 64)) @ np.ones((64, 64))  # numpy's BLAS is loaded
    build(THREADS_PIPELINE, [Scene("b", {}, tmp_path)], tmp_path / "b", cores=2, progress=False)
    blas = [i for i in threadpool_info() if i["user_api"] == "blas"]
    assert blas and all(i["num_threads"] == 1 for i in blas), blas


def test_bad_until_writes_no_store(tmp_path, capsys):
    ds = write_dataset(tmp_path, {"s0": {"size": {"n": 4}}})
    store = tmp_path / "never"
    rc = main(["build", str(ds), "--pipeline", TOY, "--store", str(store), "--until", "nope"])
    assert rc == 2 and "unknown stage 'nope'" in capsys.readouterr().err
    assert not store.exists()


def test_explain_names_the_changed_leaf_and_both_values_whole(tmp_path, capsys):
    long_old = "a fairly long description of the jelly cube that goes on and on " * 2
    old = {"version": "1", "params": {"materials": {"jelly": {"E": 5e4, "note": long_old}}},
           "inputs": {}, "libs": {}}  # fmt: skip
    new = json.loads(json.dumps(old))
    new["params"]["materials"]["jelly"].update(E=2e5, note=long_old + "more")
    reason, detail = explain_miss(old, new)
    assert reason == MissReason.PARAMS_CHANGED
    assert detail.splitlines() == [
        "materials.jelly.E: 50000.0 -> 200000.0",
        f"materials.jelly.note: {long_old!r} -> {long_old + 'more'!r}",
    ]
    ds = write_dataset(tmp_path, {"s0": {"size": {"n": 4}, "scale": 2.0}})
    store = str(tmp_path / "store")
    assert main(["build", str(ds), "--pipeline", TOY, "--store", store, "-q"]) == 0
    ds = write_dataset(tmp_path, {"s0": {"size": {"n": 4}, "scale": 3.0}})
    assert main(["build", str(ds), "--pipeline", TOY, "--store", store, "-q"]) == 0
    capsys.readouterr()
    main(["status", "s0", "--explain", "--store", store])
    lines = capsys.readouterr().out.splitlines()
    i = next(i for i, ln in enumerate(lines) if ln.strip().startswith("double"))
    assert "[miss (params-changed)]" in lines[i] and lines[i + 1].strip() == "scale: 2.0 -> 3.0"


def test_storage_encoding_chunks_by_time_and_rounds_only_where_asked(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.standard_normal((50, 3000, 3)).astype(np.float32)
    F = (np.eye(3) + 0.05 * rng.standard_normal((50, 3000, 3, 3))).astype(np.float32)
    ds = xr.Dataset(
        {
            "position": (("time", "particle", "xyz"), x, {KEEPBITS_ATTR: 16}),
            "F": (("time", "particle", "row", "col"), F),
            "n": ((), 3),
        }
    )
    enc = storage_encoding(ds["position"])
    assert enc["chunks"][1:] == (3000, 3) and 1 <= enc["chunks"][0] <= 50  # whole frames
    assert "BitRound" in {type(f).__name__ for f in enc["filters"]}
    # no rounding without the attribute (a transpose, lossless, may be chosen)
    assert {type(f).__name__ for f in storage_encoding(ds["F"]).get("filters", [])} <= {
        "TransposeCodec"
    }
    assert storage_encoding(ds["n"]) == {}
    store = ArtifactStore(tmp_path / "store")
    staging = store.staging("sim", "k")
    store.commit("sim", "k", ds, {"node": "sim"}, staging)
    back = store.open("sim", "k")
    np.testing.assert_array_equal(back["F"].values, F)  # lossless without the attribute
    rel = np.abs(back["position"].values - x) / np.maximum(np.abs(x), 1e-30)
    assert rel.max() <= 2.0**-17 and rel.max() > 0  # 16 mantissa bits, round to nearest
    # Deterministic: the same data stores to the same bytes (data is a function of the key).
    staging = store.staging("sim", "k2")
    store.commit("sim", "k2", ds, {"node": "sim"}, staging)
    man1, man2 = store.manifest("sim", "k")["files"], store.manifest("sim", "k2")["files"]
    assert {k: v for k, v in man1.items() if "position" in k} == {
        k: v for k, v in man2.items() if "position" in k
    }


def test_absolute_grid_keeps_nan_stores_time_last_and_beats_relative_rounding(tmp_path):
    """DECIMALS_ATTR: every value within half the grid step (absolute), NaN kept, the same
    bytes for the same data; a deformation gradient near the identity (small off-diagonal
    entries, whose low bits are solver noise) is stored time-last (transpose codec) and
    ends up under half the size of the 16-bit relative rounding."""
    rng = np.random.default_rng(1)
    T, P = 40, 2000
    t = np.arange(T)[:, None, None, None] / 30.0
    strain = 1e-3 * rng.standard_normal((1, P, 3, 3)) * np.sin(2 * np.pi * 2.0 * t)
    x = (np.eye(3) + strain + 1e-7 * rng.standard_normal((T, P, 3, 3))).astype(np.float32)
    x[:5, :10] = np.nan  # a fluid particle's F
    dims = ("time", "particle", "row", "col")
    absolute = xr.Dataset({"F": (dims, x, {DECIMALS_ATTR: 5})})
    relative = xr.Dataset({"F": (dims, x, {KEEPBITS_ATTR: 16})})
    enc = storage_encoding(absolute["F"])
    assert type(enc["filters"][0]).__name__ == "TransposeCodec"  # time-last won here
    store = ArtifactStore(tmp_path / "store")
    sizes = {}
    for name, ds in (("abs", absolute), ("abs2", absolute), ("rel", relative)):
        store.commit("sim", name, ds, {"node": "sim"}, store.staging("sim", name))
        files = store.manifest("sim", name)["files"]
        sizes[name] = sum(v[0] if isinstance(v, list) else v["size"] for k, v in files.items()
                          if k.startswith("F/c"))  # fmt: skip
    back = store.open("sim", "abs")["F"].values
    assert back.dtype == np.float32
    np.testing.assert_array_equal(np.isnan(back), np.isnan(x))
    err = np.nanmax(np.abs(back.astype(np.float64) - x))
    assert 0 < err <= quantum(5) / 2 * (1 + 1e-6) and quantum(5) == 2.0**-17
    files = store.manifest("sim", "abs")["files"], store.manifest("sim", "abs2")["files"]
    assert files[0] == files[1]
    assert sizes["abs"] * 2 < sizes["rel"], sizes
