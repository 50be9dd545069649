"""Progress inside a stage: node loops report frames; the engine shows bars and heartbeats.

A node's frame loop calls :func:`report` (frames done, frames in all, solver substeps so
far). Nothing happens unless the engine installed a sink for the calling thread with
:func:`reporting`, so solvers and nodes stay usable from notebooks and tests. The sink is
thread-local: each Dask worker thread runs one task at a time, and Numba's own threads
never call back into Python.

The engine's sink does two things (cp4d_graph/engine.py):

- a :class:`~cp4d_graph.index.Heartbeat` writes the latest report to the store every
  few seconds, which is what ``cp4d status`` shows for a running scene (it works from
  any process of a cluster, since the store is shared);
- in the process that draws the bars (a local build on a terminal), :class:`Bars`
  shows one bar per running task with frames done, substeps per second and an ETA.

Bars are drawn only on a terminal and never with ``-q``.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

ESTIMATE_WARN_S = 120.0
"""``cp4d run`` warns when a stage is estimated to take longer than this."""

# done, total, substeps so far
Sink = Callable[[int, int, int], None]

_local = threading.local()


def report(done: int, total: int, substeps: int = 0) -> None:
    """A node loop's progress: ``done`` of ``total`` frames, ``substeps`` solver substeps
    so far. A no-op unless the engine installed a sink for this thread."""
    sink = getattr(_local, "sink", None)
    if sink is not None:
        sink(int(done), int(total), int(substeps))


@contextlib.contextmanager
def reporting(sink: Sink | None) -> Iterator[None]:
    """Route :func:`report` calls of this thread to ``sink`` (None: silent) meanwhile."""
    before = getattr(_local, "sink", None)
    _local.sink = sink
    try:
        yield
    finally:
        _local.sink = before


@dataclass
class Tick:
    """The latest report of one running task."""

    done: int = 0
    total: int = 0
    substeps: int = 0
    t_first: float | None = None  # perf_counter at the first report
    sub_first: int = 0
    done_first: int = 0

    def update(self, done: int, total: int, substeps: int) -> None:
        if self.t_first is None:
            self.t_first, self.sub_first, self.done_first = time.perf_counter(), substeps, done
        self.done, self.total, self.substeps = done, total, substeps

    def rates(self) -> tuple[float, float]:
        """(frames/s, substeps/s) since the first report (0 before two reports)."""
        if self.t_first is None:
            return 0.0, 0.0
        dt = time.perf_counter() - self.t_first
        if dt <= 0:
            return 0.0, 0.0
        return (self.done - self.done_first) / dt, (self.substeps - self.sub_first) / dt

    def eta_s(self) -> float | None:
        fps, _ = self.rates()
        if fps <= 0 or self.total <= self.done:
            return None
        return (self.total - self.done) / fps


def fmt_duration(s: float) -> str:
    """``40 s``, ``8 min``, ``1.5 h``: a human figure for estimates and ETAs."""
    if s < 1:
        return "<1 s"
    if s < 90:
        return f"{s:.0f} s"
    if s < 90 * 60:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def is_terminal(stream=None) -> bool:
    stream = stream or sys.stderr
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class Bars:
    """tqdm bars: overall (tasks), one per stage (tasks of that node), one per running task
    (frames, substeps/s, ETA). Thread-safe: task threads call :meth:`tick`."""

    def __init__(self, totals: dict[str, int], stream=None, enabled: bool = True) -> None:
        self.enabled = enabled and bool(totals)
        self._lock = threading.Lock()
        self._tasks: dict[str, object] = {}
        self._ticks: dict[str, Tick] = {}
        self.stream = stream or sys.stderr
        if not self.enabled:
            return
        from tqdm import tqdm

        self._tqdm = tqdm
        kw = dict(file=self.stream, dynamic_ncols=True, leave=True)
        self.overall = tqdm(total=sum(totals.values()), desc="overall", unit="node", **kw)
        self.stages = {
            n: tqdm(total=t, desc=f"  {n}", unit="node", position=i + 1, **kw)
            for i, (n, t) in enumerate(totals.items())
        }
        self._next_pos = len(totals) + 1

    def note(self, text: str) -> None:
        """A line above the bars (the dashboard link, an estimate)."""
        if self.enabled:
            self._tqdm.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def tick(self, task: str, label: str, done: int, total: int, substeps: int) -> None:
        if not self.enabled:
            return
        with self._lock:
            t = self._ticks.setdefault(task, Tick())
            t.update(done, total, substeps)
            bar = self._tasks.get(task)
            if bar is None:
                bar = self._tqdm(
                    total=total,
                    desc=f"    {label}",
                    unit="frame",
                    position=self._next_pos,
                    file=self.stream,
                    dynamic_ncols=True,
                    leave=False,
                )
                self._next_pos += 1
                self._tasks[task] = bar
            bar.total = total
            _, sub_s = t.rates()
            if substeps:
                bar.set_postfix_str(f"{sub_s:,.0f} substeps/s", refresh=False)
            bar.n = done
            bar.refresh()

    def finished(self, task: str, node: str) -> None:
        if not self.enabled:
            return
        with self._lock:
            bar = self._tasks.pop(task, None)
            self._ticks.pop(task, None)
            if bar is not None:
                bar.close()
            self.stages[node].update(1)
            self.overall.update(1)

    def close(self) -> None:
        if not self.enabled:
            return
        for b in list(self._tasks.values()) + list(self.stages.values()) + [self.overall]:
            b.close()
