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


_BLAS_LIMIT = None  # the process-wide threadpoolctl limit, once set


def single_threaded_blas() -> None:
    """Make BLAS (numpy's OpenBLAS) single-threaded in this process, once.

    Two task threads calling a threaded OpenBLAS at once can deadlock: a physbench build
    hung for 20 minutes with both render threads in ``dgemm`` (one spinning in
    ``exec_blas``, one on its mutex; numpy#17752, OpenBLAS#1844). cp4d's BLAS calls are
    small (3x3 to Nx3 products); its parallelism is the Dask threads and Numba's, so BLAS
    threads add nothing but that hazard and oversubscription."""
    global _BLAS_LIMIT
    if _BLAS_LIMIT is None:
        from threadpoolctl import threadpool_limits

        _BLAS_LIMIT = threadpool_limits(limits=1, user_api="blas")


def apply_numba_threads(n: int) -> None:
    """Limit the calling thread's Numba (and torch, if loaded) parallelism to ``n``; BLAS
    is single-threaded (:func:`single_threaded_blas`)."""
    import sys

    import numba

    single_threaded_blas()

    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(n)
