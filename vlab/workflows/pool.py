"""The one process pool of the workflows: calibration's independent fits and the sweep's runs.

:func:`process_pool` is a ``ProcessPoolExecutor`` with a chosen start method (the method when
the platform has it, else the platform's default) that cancels what has not started when its
block ends early; :func:`pmap` maps a function over items in order, in this process for one
worker or one item, else on a pool.  Calibration forks (its workers rebuild the problem from a
picklable spec and inherit the imported modules); the sweep spawns, so that a run in a local
pool sees a fresh interpreter as on a Dask worker.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager

DEFAULT_START = "fork"
MAX_WORKERS = 4  # the workflows' default cap on processes (calibration, study, selection)
# A pool's processes already fill the cores, so each worker's BLAS (OpenBLAS: SuperLU's
# supernodes, the dense steps) runs on one thread; with its own pool of threads per worker they
# contended for the cores.  Measured back to back on 2 cores, the four-class study: 81.9 and
# 87.8 s wall (152 and 163 s CPU) against 101.3 and 106.2 s (190 and 197 s), the same results to
# the bit; a single process (``vlab run``) gains nothing from it and keeps the default.
WORKER_BLAS_THREADS = 1


def default_workers(workers: int | None = None) -> int:
    """``workers`` if given, else the machine's cores up to :data:`MAX_WORKERS`."""
    return workers or min(os.cpu_count() or 1, MAX_WORKERS)


def mp_context(start_method: str = DEFAULT_START):
    """The multiprocessing context of ``start_method`` where available, else the default one."""
    if start_method in mp.get_all_start_methods():
        return mp.get_context(start_method)
    return mp.get_context()


def _worker_start() -> None:
    """Workers leave SIGINT and SIGTERM to the parent (a Ctrl-C reaches the whole process group):
    the parent stops them, and no worker prints a traceback.  Their BLAS runs on one thread
    (:data:`WORKER_BLAS_THREADS`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # loaded hereafter (spawn)
        os.environ[var] = str(WORKER_BLAS_THREADS)
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=WORKER_BLAS_THREADS, user_api="blas")  # loaded already (fork)


@contextmanager
def process_pool(workers: int, start_method: str = DEFAULT_START) -> Iterator[ProcessPoolExecutor]:
    """A pool of ``workers`` processes; on leaving the block, waits for the running tasks and
    cancels those not started (an exception inside the block); an interruption (SIGINT, SIGTERM)
    kills the workers at once instead of waiting for their tasks."""
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=mp_context(start_method), initializer=_worker_start
    )
    try:
        yield pool
    except KeyboardInterrupt:
        procs = getattr(pool, "_processes", None) or {}  # the executor's own table of its workers
        for proc in list(procs.values()):
            proc.kill()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def pmap(fn: Callable, items: Iterable, workers: int, start_method: str = DEFAULT_START) -> list:
    """``[fn(item) for item in items]``, in this process (one worker or one item) or on a pool of
    at most ``workers`` processes; results in the order of ``items``."""
    items = list(items)
    if workers <= 1 or len(items) <= 1:
        return [fn(it) for it in items]
    with process_pool(min(workers, len(items)), start_method) as pool:
        return list(pool.map(fn, items))


def prior_cycle(after: list[int | None]) -> int | None:
    """The first item whose chain of priors (``after[i]``, then its prior, ...) never ends, or
    None: each chain must end within len(after) hops."""
    for i in range(len(after)):
        j, hops = after[i], 0
        while j is not None:
            hops += 1
            if hops > len(after):
                return i
            j = after[j]
    return None


def pmap_after(
    fn: Callable,
    items: list,
    after: list[int | None],
    workers: int,
    prior_of: Callable = lambda result: result,
    start_method: str = DEFAULT_START,
) -> list:
    """``[fn(item, prior) for item in items]`` where ``prior`` is ``prior_of`` the result of the
    item ``after[i]`` (None where it is None): an item starts once its prior has finished, the
    others in the order of ``items`` as workers free up; results in the order of ``items``.
    Priors that are out of range or form a cycle are a ValueError."""
    items, out = list(items), [None] * len(items)
    if len(after) != len(items) or any(a is not None and not 0 <= a < len(items) for a in after):
        raise ValueError(f"pmap_after: an index of after {after} is not an item's")
    if prior_cycle(after) is not None:
        raise ValueError(f"pmap_after: the priors {after} form a cycle")
    ready = [i for i in range(len(items)) if after[i] is None]
    waiting = [i for i in range(len(items)) if after[i] is not None]
    if workers <= 1 or len(items) <= 1:
        while ready:
            i = ready.pop(0)
            out[i] = fn(items[i], None if after[i] is None else prior_of(out[after[i]]))
            ready = sorted(ready + [j for j in waiting if after[j] == i])
        return out
    with process_pool(min(workers, len(items)), start_method) as pool:
        running = {}
        while ready or running:
            while ready and len(running) < workers:
                i = ready.pop(0)
                prior = None if after[i] is None else prior_of(out[after[i]])
                running[pool.submit(fn, items[i], prior)] = i
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for f in finished:
                i = running.pop(f)
                out[i] = f.result()
                ready = sorted(ready + [j for j in waiting if after[j] == i])
    return out
