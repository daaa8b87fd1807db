"""Where the runs of a sweep execute: one run as a worker does it (:func:`run_one`, never
raising: a failure is a result), and the executors that map it over the runs -- in this
process, on a local process pool (:mod:`vlab.workflows.pool`, spawned), or on a Dask cluster.
"""

from __future__ import annotations

import os
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import as_completed as futures_completed
from typing import Any

import numpy as np
import pandas as pd

from vlab.core.errors import ConfigError
from vlab.io.output import config_hash
from vlab.workflows import runner
from vlab.workflows.pool import process_pool
from vlab.workflows.sweep.spec import Sweep

DASK_CONNECT_TIMEOUT_S = 20
START_METHOD = "spawn"  # local workers start fresh, as on a Dask worker (nothing inherited from the parent)


# ----------------------------------------------------------------------------- one run (in a worker)


def run_one(task: Mapping[str, Any]) -> dict:
    """Resolve and run one virtual experiment; the traces at the output times, or the error.

    ``task``: ``run_id``, ``base`` (scene file), ``source`` (its name in messages: the path as
    given, not the machine's), ``overrides`` (``--set`` items), ``times_s`` (None: every output
    time).  A finished run also carries its resolved ``config``, ``config_hash``, ``seed`` and
    ``solver`` statistics.  Never raises an Exception: a failure is a result, whose ``traceback``
    names the last frames by file name and line only (no machine path).
    """
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"run_id": task["run_id"], "status": "ok", "error": None}
    try:
        cfg, src = runner.resolve(task["base"], list(task["overrides"]), source=task.get("source"))
        out = runner.execute(cfg, src)
        rec["columns"], rec["data"] = _at_times(out.traces, task["times_s"])
        # what a run folder's run.json holds of it: the resolved config, its seed and the solver's cost
        rec.update(config_hash=config_hash(cfg), seed=cfg.get("seed"), config=cfg, solver=out.stats.as_dict())
    except Exception as exc:
        rec.update(status="failed", error=error_message(exc), traceback=_frames(exc))
    rec["wall_s"] = time.perf_counter() - t0
    return rec


def _frames(exc: BaseException, n: int = 3) -> list[str]:
    """The last ``n`` frames of an exception as ``file.py:line in function`` (no directories)."""
    frames = traceback.extract_tb(exc.__traceback__)[-n:]
    return [f"{os.path.basename(f.filename)}:{f.lineno} in {f.name}" for f in frames]


def error_message(exc: BaseException) -> str:
    if isinstance(exc, ConfigError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


def _at_times(traces: pd.DataFrame, times: Sequence[float] | None) -> tuple[list[str], dict[str, list]]:
    t = traces["t_s"].to_numpy(dtype=float)
    cols = [c for c in traces.columns if c != "t_s"]
    if times is None:
        tt = t
        data = {c: traces[c].to_numpy(dtype=float) for c in cols}
    else:
        tt = np.asarray(times, dtype=float)
        outside = [float(x) for x in tt if x < t[0] or x > t[-1]]
        if outside:
            raise ValueError(f"output.times_s {outside} lie outside the record [{t[0]:g}, {t[-1]:g}] s")
        data = {c: np.interp(tt, t, traces[c].to_numpy(dtype=float)) for c in cols}
    bad = [c for c, v in data.items() if not np.all(np.isfinite(v))]
    if bad:
        raise FloatingPointError(f"non-finite values in trace column(s) {bad}")
    return ["t_s", *cols], {"t_s": tt.tolist(), **{c: v.tolist() for c, v in data.items()}}


def _failed(task: Mapping[str, Any], exc: BaseException) -> dict:
    return {"run_id": task["run_id"], "status": "failed", "error": error_message(exc), "wall_s": None}


# ----------------------------------------------------------------------------- executors


class _Executor:
    """An executor is a context manager (connect, release) with ``describe()`` and
    ``map_unordered(fn, tasks)``, which yields ``(task, fn(task))`` as runs finish."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None


class SerialExecutor(_Executor):
    """Runs in this process, one after the other."""

    def describe(self) -> dict:
        return {"kind": "serial", "workers": 1}

    def map_unordered(self, fn: Callable, tasks: Sequence[dict]) -> Iterator[tuple[dict, dict]]:
        for task in tasks:
            yield task, fn(task)


class ProcessExecutor(_Executor):
    """A local pool of worker processes (``concurrent.futures``, spawned)."""

    def __init__(self, workers: int):
        self.workers = int(workers)

    def describe(self) -> dict:
        return {"kind": "process_pool", "workers": self.workers}

    def map_unordered(self, fn: Callable, tasks: Sequence[dict]) -> Iterator[tuple[dict, dict]]:
        if not tasks:
            return
        with process_pool(min(self.workers, len(tasks)), START_METHOD) as pool:
            futures = {pool.submit(fn, task): task for task in tasks}
            for fut in futures_completed(futures):
                task = futures[fut]
                try:
                    res = fut.result()
                except Exception as exc:  # a worker that died: BrokenProcessPool
                    res = _failed(task, exc)
                yield task, res


class DaskExecutor(_Executor):
    """A Dask distributed cluster: ``Client(address)``, ``client.map`` and ``as_completed``.

    The workers must be able to import vlab and read the scene files (a shared file system).
    """

    def __init__(self, scheduler: Any, origin: tuple[str, str] | None = None):
        """``origin``: (file, key) when the address came from a sweep file (errors name them),
        else it is the command line's ``--scheduler``."""
        self.scheduler = scheduler  # an address, or a dask.distributed.Client
        self.client = None if isinstance(scheduler, str) else scheduler
        self.origin = origin

    def describe(self) -> dict:
        if isinstance(self.scheduler, str):
            return {"kind": "dask", "scheduler": self.scheduler}
        return {"kind": "dask", "scheduler": str(getattr(self.scheduler.scheduler, "address", "?"))}

    def __enter__(self):
        if isinstance(self.scheduler, str):
            from dask.distributed import Client

            try:
                self.client = Client(self.scheduler, timeout=DASK_CONNECT_TIMEOUT_S)
            except Exception as exc:
                if self.origin is not None:
                    raise ConfigError(
                        *self.origin, f"{self.scheduler!r}: cannot connect to the Dask scheduler: {exc}"
                    ) from None
                raise ConfigError(
                    "--scheduler", self.scheduler, f"cannot connect to the Dask scheduler: {exc}"
                ) from None
        return self

    def __exit__(self, *exc) -> None:
        if isinstance(self.scheduler, str) and self.client is not None:
            self.client.close()
            self.client = None

    def map_unordered(self, fn: Callable, tasks: Sequence[dict]) -> Iterator[tuple[dict, dict]]:
        if not tasks:
            return
        from dask.distributed import as_completed

        if self.client is None:
            raise RuntimeError("DaskExecutor.map_unordered outside its 'with' block")
        client = self.client
        futures = []
        try:
            futures = client.map(fn, list(tasks), key=[f"vlab-run-{t['run_id']}" for t in tasks], pure=False)
            by_key = {f.key: t for f, t in zip(futures, tasks)}
            for fut in as_completed(futures):
                task = by_key[fut.key]
                try:
                    res = fut.result()
                except Exception as exc:  # a lost worker (KilledWorker) or a transfer error
                    res = _failed(task, exc)
                fut.release()
                yield task, res
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                client.cancel(pending)


def make_executor(sweep: Sweep | None = None, workers: int | None = None, scheduler: Any = None):
    """Command line beats file: a scheduler, else --workers (a local pool), else the file's
    scheduler, else its workers, else one process per CPU."""
    if scheduler:
        return DaskExecutor(scheduler)
    if workers is None and sweep is not None:
        if sweep.scheduler:
            return DaskExecutor(sweep.scheduler, (sweep.source, "scheduler"))
        workers = sweep.workers
    if workers is None:
        workers = _cpus()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError("--workers", "", f"expected an integer in [1, inf), got {workers!r}")
    return SerialExecutor() if workers == 1 else ProcessExecutor(workers)


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1
