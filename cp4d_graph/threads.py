"""Thread budgets: Dask threads x Numba threads per worker never exceed the cores given."""

from __future__ import annotations

import os
from dataclasses import dataclass

from solvers.errors import ConfigError


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class ThreadPlan:
    """``processes`` worker processes, each with ``threads`` Dask threads, each task
    allowed ``numba_threads`` Numba threads: processes * threads * numba_threads <= cores."""

    cores: int
    processes: int
    threads: int
    numba_threads: int

    def describe(self) -> str:
        return (
            f"{self.processes} process(es) x {self.threads} Dask thread(s) x "
            f"{self.numba_threads} Numba thread(s) <= {self.cores} core(s)"
        )


def plan_threads(
    cores: int | None = None,
    threads: int | None = None,
    numba_threads: int | None = None,
    workers: int | None = None,
    width: int | None = None,
) -> ThreadPlan:
    """Fill in whatever was not given so that the product fits ``cores``.

    ``width``: how many tasks can run at once (the scenes with work to do). Default: as
    many Dask threads per process as fit and are useful, at most ``width`` spread over the
    processes (scenes are the coarse, embarrassingly parallel axis), and the remaining
    cores to each task as Numba threads; so one scene gets every core for its solver,
    and many scenes get one core each. Asking for more than fits is a ConfigError.
    """
    cores = cores or available_cores()
    procs = workers or 1
    for name, v in (
        ("cores", cores),
        ("workers", procs),
        ("threads", threads),
        ("numba-threads", numba_threads),
    ):
        if v is not None and v < 1:
            raise ConfigError(f"--{name} must be >= 1, got {v}")
    if procs > cores:
        raise ConfigError(f"--workers {procs} exceeds the {cores} core(s) given (--cores)")
    per_proc = cores // procs
    if threads is None and numba_threads is None:
        useful = -(-width // procs) if width else per_proc  # ceil(width / procs)
        threads = max(1, min(per_proc, useful))
    if threads is None:
        threads = max(1, cores // (procs * numba_threads))
    if numba_threads is None:
        numba_threads = max(1, cores // (procs * threads))
    if procs * threads * numba_threads > cores:
        raise ConfigError(
            f"{procs} process(es) x {threads} Dask thread(s) x {numba_threads} Numba "
            f"thread(s) = {procs * threads * numba_threads} exceeds the {cores} core(s) "
            "given; lower --threads or --numba-threads, or raise --cores"
        )
    return ThreadPlan(cores, procs, threads, numba_threads)


def apply_numba_threads(n: int) -> None:
    """Limit the calling thread's Numba (and torch, if loaded) parallelism to ``n``."""
    import sys

    import numba

    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(n)
