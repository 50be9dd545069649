"""Cold start of `cp4d run`: wall and CPU time on an empty Numba cache, and where the compile goes.

    python benchmarks/cold_start.py time examples/bounce.yaml
    python benchmarks/cold_start.py time "A red rubber ball falls onto a wooden table and bounces"
    python benchmarks/cold_start.py time examples/bounce.yaml --src ../other-checkout  # before/after
    python benchmarks/cold_start.py profile examples/bounce.yaml   # compile time per function
    python benchmarks/cold_start.py stages "A red rubber ball ..." --preset draft --src A --src B

``time`` runs ``python -m cp4d_graph.cli run SCENE --store <new>`` in a child process with a
new, empty ``NUMBA_CACHE_DIR`` (a fresh install) from the checkout ``--src`` (default: this
one), and prints its wall time, its CPU time and its children's (the render warm-up process),
and the load average before and after. Start two of them together (this checkout and
another) to compare on the same load.

``profile`` runs the CLI in this process with a Numba compile-event listener and prints the
exclusive compile time of each function (a caller's time without its callees'), grouped by
package, and the share of the wall time; ``CP4D_WARMUP=0`` is set so that the renderer's
compile shows here too. Timings on a shared machine include its load: say so.

``stages`` runs each ``--src`` checkout in turn (one process at a time, each with its own
empty Numba cache and store, the warm-up on as a user gets it) and prints side by side:
wall, the CPU of the ``cp4d run`` process alone and of its warm-up process, the wall of
every stage (from the scene's index), and the exclusive compile seconds per package and per
function in the ``cp4d run`` process. On a shared machine the CPU of the ``cp4d run``
process is the better figure: Numba compiles in one thread, so on an idle 2-core machine
with the warm-up on the other core, the run's own CPU is about its wall (the critical path).
The warm-up process's compiles are listed too (a ``sitecustomize`` on the child's
``PYTHONPATH`` registers the same listener in every Python process the run starts, which
writes its rows at exit), with the CPU each of its jobs took (from the job's done file).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this checkout's code, not an installed one


def time_run(scene: str, src: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba")}
        env["PYTHONPATH"] = str(src) + os.pathsep + env.get("PYTHONPATH", "")
        cmd = [sys.executable, "-m", "cp4d_graph.cli", "run", scene, "--store", f"{tmp}/s", "-q"]
        load0 = os.getloadavg()
        t0 = time.perf_counter()
        r0 = os.times()
        out = subprocess.run(cmd, cwd=src, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        r1 = os.times()
        load1 = os.getloadavg()
    cpu = (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)
    print(f"src {src}  scene {scene!r}  exit {out.returncode}")
    print(f"wall {wall:.1f} s; CPU (cp4d run + its warm-up process) {cpu:.1f} s")
    print(f"load average before {load0[0]:.1f}, after {load1[0]:.1f} (1 min)")
    if out.returncode != 0:
        print(out.stderr[-3000:])


def profile(scene: str) -> None:
    os.environ["CP4D_WARMUP"] = "0"
    ns: dict = {}
    exec(_LISTENER, ns)  # the same listener as the stages mode's child process
    rows: list[tuple[str, float, float]] = ns["rows"]
    from cp4d_graph import cli

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        rc = cli.main(["run", scene, "--store", f"{tmp}/s", "-q"])
    wall = time.perf_counter() - t0
    total = sum(c[1] for c in rows)
    print(f"exit {rc}; wall {wall:.1f} s, of it compiling {total:.1f} s ({len(rows)} compiles)")
    print(
        f"load average now {os.getloadavg()[0]:.1f}\n\n| package | compile s | share |\n|---|---|---|"
    )
    groups: dict[str, float] = {}
    for name, t, _ in rows:
        g = _group(name)
        groups[g] = groups.get(g, 0.0) + t
    for g, t in sorted(groups.items(), key=lambda kv: -kv[1]):
        print(f"| {g} | {t:.1f} | {t / max(total, 1e-9):.0%} |")
    print_function_table(rows, "", 30)


# Runs in a child process against the checkout on its PYTHONPATH (the "before" checkout need
# not have this script): the CLI in-process, a compile-event listener, the index's stage walls.
_LISTENER = r"""
import threading, time
from numba.core import event as ev
stacks, rows = {}, []  # (function, exclusive compile CPU s: callees' left out, perf_counter at end)
class L(ev.Listener):
    # CPU of the compiling thread, not wall: on a shared machine wall includes the waits
    def on_start(self, e):
        stacks.setdefault(threading.get_ident(), []).append([time.thread_time(), 0.0])
    def on_end(self, e):
        st = stacks[threading.get_ident()]
        t, child = st.pop()
        dt = time.thread_time() - t
        if st:
            st[-1][1] += dt
        f = getattr(e.data["dispatcher"], "py_func", None)
        name = f"{f.__module__}.{f.__qualname__}" if f else "?"
        rows.append((name, dt - child, time.perf_counter()))
ev.register("numba:compile", L())
"""
# Put on the PYTHONPATH of the child: the warm-up process (nodes/warmup.py starts it with the
# parent's environment) records its compiles too and writes them at exit, with the CPU clock
# at each compile's start so that they can be told apart by job.
_SITE = (
    "import os\nif os.environ.get('CP4D_BENCH_COMPILE_LOG'):\n"
    + "\n".join("    " + x for x in _LISTENER.strip().splitlines())
    + r"""
    import atexit, json
    def _dump():
        path = os.path.join(os.environ["CP4D_BENCH_COMPILE_LOG"], f"{os.getpid()}.json")
        with open(path, "w") as f:
            json.dump({"cpu": time.process_time(), "compiles": rows}, f)
    atexit.register(_dump)
"""
)
_CHILD = (
    _LISTENER
    + r"""
import json, os, resource, sys
t0 = time.perf_counter()
from cp4d_graph import cli
rc = cli.main(json.loads(sys.argv[1]))
wall = time.perf_counter() - t0
me = resource.getrusage(resource.RUSAGE_SELF)
warm_running = None
jobs = {}  # the warm-up's job notes: who ran each job, its wall and CPU
try:
    from nodes import warmup
    w = getattr(warmup, "_WARMUP", None)  # this checkout's warm-up, or the older one's
    procs = [p for p in (getattr(warmup, "_RUNNING", None), getattr(w, "proc", None)) if p]
    warm_running = any(p.poll() is None for p in procs)
    for p in procs:
        p.wait()
    if w is not None:
        for f in sorted(os.listdir(w.folder)):
            if f.endswith(".done"):
                jobs[f[:-5]] = open(os.path.join(w.folder, f)).read()
except ImportError:
    pass
ch = resource.getrusage(resource.RUSAGE_CHILDREN)
stages, stage_cpu = {}, {}
idx = os.path.join(sys.argv[2], "_index")
for f in sorted(os.listdir(idx)) if os.path.isdir(idx) else []:
    if not f.endswith(".json"):
        continue
    rec = json.load(open(os.path.join(idx, f)))
    for name, st in rec.get("stages", {}).items():
        stages[name] = st.get("wall_time_s")
        try:  # the stage's CPU (its thread's), from its provenance
            from cp4d_graph.store import ArtifactStore
            prov = ArtifactStore(sys.argv[2]).attrs(st["node"], st["key"]).get("cp4d", {})
            stage_cpu[name] = prov.get("cpu_time_s")
        except Exception:
            pass
print("@@" + json.dumps({
    "rc": rc, "wall": wall, "user": me.ru_utime, "sys": me.ru_stime,
    "warm_user": ch.ru_utime, "warm_sys": ch.ru_stime, "warm_running_at_end": warm_running,
    "stages": stages, "compiles": rows, "maxrss_mb": me.ru_maxrss / 1024,
    "pid": os.getpid(), "jobs": jobs, "stage_cpu": stage_cpu,
}))
"""
)


def _group(name: str) -> str:
    return name.split(".<locals>")[0].rsplit(".", 1)[0]


def print_function_table(rows, title: str, top: int) -> None:
    """The ``top`` functions by exclusive compile seconds, with their compile counts, from
    (name, seconds, ...) rows, as a Markdown table under ``title``."""
    per: dict[str, list] = {}
    for name, t, *_ in rows:
        acc = per.setdefault(name, [0, 0.0])
        acc[0] += 1
        acc[1] += t
    print(f"\n{title}| function | compiles | s |\n|---|---|---|")
    for name, (n, t) in sorted(per.items(), key=lambda kv: -kv[1][1])[:top]:
        print(f"| {name} | {n} | {t:.2f} |")


def stages_run(scene: str, srcs: list[Path], preset: str | None, dump: Path | None) -> None:
    results = []
    for src in srcs:
        with tempfile.TemporaryDirectory() as tmp:
            env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba")}
            site, log = Path(tmp) / "site", Path(tmp) / "log"
            site.mkdir()
            log.mkdir()
            (site / "sitecustomize.py").write_text(_SITE)
            env["CP4D_BENCH_COMPILE_LOG"] = str(log)
            env["PYTHONPATH"] = os.pathsep.join([str(src), str(site), env.get("PYTHONPATH", "")])
            argv = ["run", scene, "--store", f"{tmp}/s", "-q"]
            argv += ["--preset", preset] if preset else []
            load0 = os.getloadavg()[0]
            t0 = time.strftime("%H:%M:%S", time.gmtime())
            out = subprocess.run(
                [sys.executable, "-c", _CHILD, json.dumps(argv), f"{tmp}/s"],
                cwd=src, env=env, capture_output=True, text=True,
            )  # fmt: skip
            line = [x for x in out.stdout.splitlines() if x.startswith("@@")]
            if not line:
                print(f"{src}: no result (exit {out.returncode})\n{out.stderr[-3000:]}")
                return
            r = json.loads(line[-1][2:])
            r.update(src=str(src), load0=load0, load1=os.getloadavg()[0], start=t0)
            r["warm"] = [  # the other processes' compile logs: the warm-up's
                json.loads(f.read_text())
                for f in sorted(log.glob("*.json"))
                if f.stem != str(r.get("pid"))
            ]
            results.append(r)
            if r["rc"] != 0:
                print(f"{src}: cp4d run exit {r['rc']}\n{out.stderr[-3000:]}")
    if dump is not None:  # every figure of the runs, compile events with their times
        dump.write_text(json.dumps(results))
    shown = preset or "(the scene's)"
    print(f"scene {scene!r}, preset {shown}, 2 cores; UTC start and load\n")
    head = "| | " + " | ".join(Path(r["src"]).name for r in results) + " |"
    print(head + "\n|---|" + "---|" * len(results))

    def row(label, f):
        print(f"| {label} | " + " | ".join(f(r) for r in results) + " |")

    row(
        "start (UTC), load 1 min before / after",
        lambda r: f"{r['start']}, {r['load0']:.1f} / {r['load1']:.1f}",
    )
    row("wall, s", lambda r: f"{r['wall']:.1f}")
    row("CPU of `cp4d run`, user + sys s", lambda r: f"{r['user']:.1f} + {r['sys']:.1f}")
    row("CPU of its warm-up process(es), s", lambda r: f"{r['warm_user'] + r['warm_sys']:.1f}")
    row("warm-up still running at the end", lambda r: str(r["warm_running_at_end"]))
    row(
        "compiling in `cp4d run`, s (compiles)",
        lambda r: f"{sum(c[1] for c in r['compiles']):.1f} ({len(r['compiles'])})",
    )
    row("peak RSS of `cp4d run`, MB", lambda r: f"{r['maxrss_mb']:.0f}")
    names = list(dict.fromkeys(n for r in results for n in r["stages"]))
    for n in names:
        row(
            f"stage {n}, s",
            lambda r, n=n: "-" if r["stages"].get(n) is None else f"{r['stages'][n]:.1f}",
        )
    for n in names:
        row(
            f"stage {n}, CPU s (its thread)",
            lambda r, n=n: (
                "-" if r.get("stage_cpu", {}).get(n) is None else f"{r['stage_cpu'][n]:.1f}"
            ),
        )
    row(
        "compiling in the warm-up process, s (compiles)",
        lambda r: (
            f"{sum(c[1] for w in r.get('warm', []) for c in w['compiles']):.1f} "
            f"({sum(len(w['compiles']) for w in r.get('warm', []))})"
        ),
    )
    groups = {}
    for i, r in enumerate(results):
        for name, t, _ in r["compiles"]:
            groups.setdefault(_group(name), [0.0] * len(results))[i] += t
    for g, ts in sorted(groups.items(), key=lambda kv: -max(kv[1])):
        if max(ts) >= 0.2:
            row(f"compile {g}, s", lambda r, ts=ts: f"{ts[results.index(r)]:.1f}")
    for r in results:
        print_function_table(r["compiles"], f"{r['src']}: top compiles in `cp4d run`\n\n", 25)
        _warm_report(r)


def _warm_report(r: dict) -> None:
    """Who ran each warm-up job (its note: wall, CPU, perf_counter span), and the warm-up
    process's compiles per job (a compile belongs to the job whose span holds its end)."""
    notes = {}
    for job, text in r.get("jobs", {}).items():
        try:
            notes[job] = json.loads(text)
        except ValueError:
            notes[job] = {"result": text}  # claimed by the stage: it compiled as it ran
    print(
        "\nwarm-up jobs\n\n| job | ran in | wall s | CPU s | compiles there, s (n) |\n|---|---|---|---|---|"
    )
    rows = [c for w in r.get("warm", []) for c in w["compiles"]]
    for job, nt in notes.items():
        span = nt.get("t0"), nt.get("t1")
        where = nt.get("pid")
        inside = [c for c in rows if span[0] is not None and span[0] <= c[2] <= span[1]]
        who = "`cp4d run`" if where == r.get("pid") else ("warm-up" if where else "-")
        if where == r.get("pid"):
            inside = []  # the main process's listener has no timestamps: see its table
        wall = nt.get("wall_s")
        cpu = nt.get("cpu_s")
        print(
            f"| {job} | {who} | {'-' if wall is None else f'{wall:.1f}'} | "
            f"{'-' if cpu is None else f'{cpu:.1f}'} | "
            f"{sum(c[1] for c in inside):.1f} ({len(inside)}) |"
        )
    print_function_table(rows, "top compiles in the warm-up process\n\n", 25)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=["time", "profile", "stages"])
    ap.add_argument("scene", help="a scene file or a prompt")
    ap.add_argument(
        "--src", type=Path, action="append", help="checkout(s) to run (time: the first)"
    )
    ap.add_argument("--preset", help="stages mode: --preset for cp4d run")
    ap.add_argument("--json", type=Path, help="stages mode: write the raw results here")
    args = ap.parse_args()
    srcs = [p.resolve() for p in (args.src or [ROOT])]
    if args.mode == "stages":
        stages_run(args.scene, srcs, args.preset, args.json)
    elif args.mode == "time":
        time_run(args.scene, srcs[0])
    else:
        if not os.environ.get("NUMBA_CACHE_DIR"):
            sys.exit("profile: set NUMBA_CACHE_DIR to a new empty folder first (a cold cache)")
        profile(args.scene)


if __name__ == "__main__":
    main()
