"""Parameter studies and ensembles: many virtual experiments from one sweep file.

A sweep file (TOML) names a base scene and the dotted scene paths to vary (the
paths of ``vlab run --set``), as grids or as seeded random samples::

    base = "../model_G.toml"          # relative to the sweep file
    mode = "factorial"                # "one_at_a_time" | "factorial" | "random"
    description = "..."               # optional
    scheduler = ""                    # optional: a Dask scheduler address ("tcp://host:8786")
    workers = 4                       # optional: local processes (default: the CPUs)

    [fixed]                           # optional: set in every run, not varied
    "load.t_end_s" = 12.0

    [parameters]                      # grids (one_at_a_time, factorial):
    "meniscus.E_MPa" = { factors = [0.5, 1.0, 2.0] }        # x the base value (or reference = ..)
    "meniscus.k_mm4_Ns" = { values = [12.25, 22.5, 45.0] }  # or a bare list [..]
    # random: { distribution = "lognormal", median = 0.4, cv = 0.1 } | "normal" (mean, sd)
    #         | "uniform" / "loguniform" (low, high) | "integers" (low, high, inclusive)

    [random]                          # mode = "random" only
    n = 50
    seed = 7

    [output]
    times_s = [0.8, 1.72, 2.5, 3.5, 5.0, 12.0]   # omitted: every output time of the runs
    format = "csv"                                # or "parquet" (needs pyarrow)

``one_at_a_time`` varies each parameter alone, the others at their reference
(base) values, the shared centre point once; ``factorial`` runs the full
product; ``random`` draws ``n`` samples, each parameter from its own stream
seeded by (seed, path), so adding a parameter leaves the others' samples as
they were.  Every dotted path is checked against the base scene before
anything runs; a run whose values the scene rejects (out of range) or whose
solve fails is recorded as a failure, and the sweep goes on.

Output folder: ``parts/<run_id>.json`` (one per finished run, written as it
finishes), ``results.csv`` or ``.parquet`` (one row per run and output time:
``run_id``, the varied values by dotted path, ``t_s``, the trace columns
interpolated at ``output.times_s``; sorted by run_id then t_s, so it does not
depend on the execution order), ``failures.csv`` (run_id, values, error) and
``sweep.json`` (resolved sweep, versions, counts, wall time, throughput).  Run
ids hash the run's override list, so rerunning into the same folder skips the
runs already done and retries the earlier failures.
"""

from __future__ import annotations

import hashlib
import importlib.util
import itertools
import json
import math
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import as_completed as futures_completed
from contextlib import closing, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlab.core.errors import ConfigError, OutputError, ScenePathError
from vlab.io.config import Field, get, override, read_toml, validate
from vlab.io.output import (
    atomic_write,
    check_writable,
    config_hash,
    versions,
    write_json,
    write_text,
)
from vlab.rig.library import scene_value
from vlab.workflows import runner
from vlab.workflows.pool import process_pool

MODES = ("one_at_a_time", "factorial", "random")
FORMATS = ("csv", "parquet")
PART_VERSION = 1
RUN_ID_LENGTH = 12  # hex digits of the sha256 of the sorted override list
DASK_CONNECT_TIMEOUT_S = 20
START_METHOD = "spawn"  # local workers start fresh, as on a Dask worker (nothing inherited from the parent)


class _Scalars(Field):
    """A non-empty list of TOML scalars (numbers, strings, booleans): the values of a grid."""

    def allowed(self) -> str:
        return "a non-empty list of numbers, strings or booleans"

    def check(self, value: Any, source: str, key: str) -> Any:
        if value is None and self.nullable:
            return None
        if not isinstance(value, list) or not value:
            raise ConfigError(source, key, f"expected {self.allowed()}, got {value!r}")
        for i, v in enumerate(value):
            if not isinstance(v, (bool, int, float, str)):
                raise ConfigError(source, f"{key}[{i}]", f"expected a number, string or boolean, got {v!r}")
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(source, f"{key}[{i}]", f"expected a finite number, got {v!r}")
        return list(value)


SWEEP_SCHEMA = {
    "description": Field("str", "", doc="what the sweep is for"),
    "base": Field("str", doc="the base scene file, relative to the sweep file"),
    "mode": Field("str", choices=MODES,
                  doc="grids one at a time, the full factorial grid, or random samples"),
    "scheduler": Field("str", "", doc="Dask scheduler address; empty: a local process pool"),
    "workers": Field("int", None, lo=1, hi=4096, nullable=True,
                     doc="local worker processes (default: the CPUs; 1: serial, in-process)"),
    "fixed": Field("table", {}, doc="dotted scene path = value, set in every run"),
    "parameters": Field("table", doc="dotted scene path = a grid or a distribution"),
    "random": {
        "n": Field("int", None, lo=1, hi=10_000_000, nullable=True, doc="number of samples"),
        "seed": Field("int", 0, lo=0, doc="seed of the samples"),
    },
    "output": {
        "times_s": Field("floats", None, lo=0.0, nullable=True,
                         doc="times the table keeps (interpolated); default: every output time"),
        "format": Field("str", "csv", choices=FORMATS, doc="table format ('parquet' needs pyarrow)"),
    },
}

GRID_SCHEMA = {
    "values": _Scalars("scalars", None, nullable=True, doc="the values"),
    "factors": Field("floats", None, lo=0.0, lo_open=True, nullable=True,
                     doc="multiples of the reference value"),
    "reference": Field("float", None, nullable=True,
                       doc="the reference value (default: the base scene's value)"),
}

_POSITIVE = Field("float", lo=0.0, lo_open=True)
DISTRIBUTIONS = {
    "lognormal": {"median": _POSITIVE, "cv": Field("float", lo=0.0, hi=10.0, lo_open=True,
                                                  doc="coefficient of variation (sd / mean)")},
    "normal": {"mean": Field("float"), "sd": _POSITIVE},
    "uniform": {"low": Field("float"), "high": Field("float")},
    "loguniform": {"low": _POSITIVE, "high": _POSITIVE},
    "integers": {"low": Field("int"), "high": Field("int")},
}
_SPEC_KEYS = {"values", "factors", "reference", "distribution"}


# ----------------------------------------------------------------------------- the sweep file

@dataclass(frozen=True)
class Parameter:
    """One varied dotted scene path: grid values, or a distribution with its arguments."""

    path: str
    values: tuple = ()
    distribution: str | None = None
    args: Mapping[str, Any] = field(default_factory=dict)
    reference: Any = None  # the value it keeps in the other lines of a one-at-a-time sweep

    def as_dict(self) -> dict:
        if self.distribution is not None:
            return {"distribution": self.distribution, **self.args}
        return {"values": list(self.values), "reference": self.reference}


@dataclass(frozen=True)
class Run:
    """One virtual experiment of a sweep: its values by dotted path, and its id."""

    run_id: str
    values: Mapping[str, Any]
    overrides: tuple[str, ...]  # the varied values as ``--set`` items


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file."""

    source: str
    base: Path
    mode: str
    parameters: tuple[Parameter, ...]
    fixed: tuple[str, ...]  # ``--set`` items applied to every run
    times_s: tuple[float, ...] | None
    format: str
    n: int | None
    seed: int
    scheduler: str
    workers: int | None
    description: str
    base_config: dict  # the base scene resolved with the fixed settings

    @property
    def paths(self) -> list[str]:
        return [p.path for p in self.parameters]

    @property
    def fingerprint(self) -> str:
        """What the part files of an output folder must share to be reused."""
        return config_hash({"base": self.base_config, "paths": self.paths,
                            "times_s": None if self.times_s is None else list(self.times_s)})

    def as_dict(self) -> dict:
        return {"source": self.source, "base": str(self.base), "mode": self.mode,
                "description": self.description, "fixed": list(self.fixed),
                "parameters": {p.path: p.as_dict() for p in self.parameters},
                "random": {"n": self.n, "seed": self.seed} if self.mode == "random" else None,
                "output": {"times_s": None if self.times_s is None else list(self.times_s),
                           "format": self.format},
                "fingerprint": self.fingerprint}


def run_id(overrides: Iterable[str]) -> str:
    """A stable id of a run: the sha256 of its sorted override list."""
    text = "\n".join(sorted(overrides))
    return hashlib.sha256(text.encode()).hexdigest()[:RUN_ID_LENGTH]


def _flatten(table: Mapping, prefix: str = "", is_leaf: Callable[[Any], bool] | None = None):
    for key, value in table.items():
        path = prefix + key
        if isinstance(value, dict) and value and not (is_leaf and is_leaf(value)):
            yield from _flatten(value, path + ".", is_leaf)
        else:
            yield path, value


def _is_spec(value: dict) -> bool:
    return bool(set(value) & _SPEC_KEYS) or not all(isinstance(v, dict) for v in value.values())


def _scene_value(cfg: dict, path: str, source: str, key: str, base: Path) -> Any:
    """The base scene's value at ``path`` (null ones from the named library material); a
    ConfigError naming the sweep key if ``path`` names no value of the scene."""
    if path == "kind":
        raise ConfigError(source, key, "the scene kind cannot be varied; make one sweep per kind")
    try:
        return scene_value(cfg, path)
    except ScenePathError as exc:
        if exc.problem == "table":
            raise ConfigError(source, key, str(exc)) from None
        raise ConfigError(source, key, f"unknown scene path {path!r} for {base.name}; "
                                       f"allowed {exc.where}: {exc.allowed}") from None


def _normalise(value: Any, base_value: Any) -> Any:
    """An integer where the scene holds a float becomes that float (one literal per value)."""
    if isinstance(base_value, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def _grid_parameter(path: str, spec: dict, cfg: dict, sweep: dict, source: str, base: Path) -> Parameter:
    key = f'parameters."{path}"'
    if "distribution" in spec:
        raise ConfigError(source, f"{key}.distribution",
                          f"distributions need mode = 'random'; mode {sweep['mode']!r} takes "
                          "values = [...] or factors = [...]")
    spec = validate(spec, GRID_SCHEMA, source, key + ".")
    default = _scene_value(cfg, path, source, key, base)
    base_value = get(cfg, path)  # the scene's own value: None where the library material gives it
    if (spec["values"] is None) == (spec["factors"] is None):
        raise ConfigError(source, key, "give either values = [...] or factors = [...] (not both)")
    reference = spec["reference"]
    if reference is None:
        reference = default
        if isinstance(reference, int) and not isinstance(reference, bool) and base_value is None:
            reference = float(reference)
    if spec["factors"] is not None:
        if not spec["factors"]:
            raise ConfigError(source, f"{key}.factors", "expected a non-empty list of numbers in (0, inf)")
        if not isinstance(reference, float):
            what = "null" if reference is None else repr(reference)
            raise ConfigError(source, f"{key}.factors",
                              f"factors multiply a real-valued reference; the base scene's {path} is {what}: "
                              "give reference = <number>, or values = [...]")
        values = [reference * f for f in spec["factors"]]
    else:
        values = [_normalise(v, base_value) for v in spec["values"]]
    for i, v in enumerate(values):
        if v in values[:i]:
            raise ConfigError(source, key, f"duplicate value {v!r}")
    if sweep["mode"] == "one_at_a_time" and reference is None:
        raise ConfigError(source, f"{key}.reference",
                          f"the base scene leaves {path} unset (null); one_at_a_time keeps each "
                          "parameter at its reference in the other lines: give reference = <value>")
    if reference is not None:
        reference = _normalise(reference, base_value)
    return Parameter(path, tuple(values), reference=reference)


def _random_parameter(path: str, spec: dict, cfg: dict, source: str, base: Path) -> Parameter:
    key = f'parameters."{path}"'
    if "distribution" not in spec:
        raise ConfigError(source, key, "mode = 'random' needs distribution = one of "
                          + ", ".join(map(repr, DISTRIBUTIONS)))
    dist_field = Field("str", choices=tuple(DISTRIBUTIONS))
    dist = dist_field.check(spec["distribution"], source, f"{key}.distribution")
    args = validate(spec, {"distribution": dist_field, **DISTRIBUTIONS[dist]}, source, key + ".")
    args.pop("distribution")
    _scene_value(cfg, path, source, key, base)
    if "high" in args and not args["high"] > args["low"]:
        raise ConfigError(source, f"{key}.high", f"{args['high']!r} is outside the allowed range: "
                                                 f"a number above low = {args['low']!r}")
    return Parameter(path, distribution=dist, args=args)


def load_sweep(path: Path | str) -> Sweep:
    """Read and validate a sweep file, and check every path against the base scene."""
    path = Path(path)
    source = str(path)
    raw = read_toml(path)
    data = validate(raw, SWEEP_SCHEMA, source)
    mode = data["mode"]
    base = (path.parent / data["base"]).resolve()
    if not base.is_file():
        raise ConfigError(source, "base", f"{base}: file not found")
    if mode != "random" and "random" in raw:
        raise ConfigError(source, "random", f"[random] is for mode = 'random', not {mode!r}")
    if mode == "random" and data["random"]["n"] is None:
        raise ConfigError(source, "random.n",
                          "missing required key for mode = 'random' (an integer in [1, inf))")

    base_cfg, _ = runner.resolve(base)
    fixed: list[str] = []
    fixed_paths = []
    for fpath, value in _flatten(data["fixed"]):
        key = f'fixed."{fpath}"'
        _scene_value(base_cfg, fpath, source, key, base)
        try:
            fixed.append(override(fpath, value))
        except (TypeError, ConfigError):
            raise ConfigError(source, key, f"expected a TOML value, got {value!r}") from None
        fixed_paths.append(fpath)
    try:
        cfg, _ = runner.resolve(base, fixed)
    except ConfigError as exc:
        if exc.key in fixed_paths:
            raise ConfigError(source, f'fixed."{exc.key}"', exc.message) from None
        raise

    specs = list(_flatten(data["parameters"], is_leaf=_is_spec))
    if not specs:
        raise ConfigError(source, "parameters", "no parameters to vary: give at least one dotted scene path")
    params = []
    for ppath, spec in specs:
        key = f'parameters."{ppath}"'
        if ppath in fixed_paths:
            raise ConfigError(source, key, "is also set in [fixed]: vary it or fix it, not both")
        if isinstance(spec, list):
            spec = {"values": spec}
        if not isinstance(spec, dict):
            raise ConfigError(source, key, "expected a table, e.g. { values = [...] }, { factors = [...] } "
                                           f"or {{ distribution = ... }}, got {spec!r}")
        if mode == "random":
            params.append(_random_parameter(ppath, spec, cfg, source, base))
        else:
            params.append(_grid_parameter(ppath, spec, cfg, data, source, base))

    out = data["output"]
    times = out["times_s"]
    if times is not None:
        if not times:
            raise ConfigError(source, "output.times_s",
                              "expected a non-empty list of times (or leave it out)")
        for i, t in enumerate(times):
            if t in times[:i]:
                raise ConfigError(source, f"output.times_s[{i}]", f"duplicate time {t!r}")
        times = tuple(times)
    if out["format"] == "parquet" and importlib.util.find_spec("pyarrow") is None:
        raise ConfigError(source, "output.format", "'parquet' needs pyarrow, which is not installed: "
                                                   "pip install 'vlab[parquet]', or use format = 'csv'")
    return Sweep(source, base, mode, tuple(params), tuple(fixed), times, out["format"],
                 data["random"]["n"], data["random"]["seed"], data["scheduler"], data["workers"],
                 data["description"], cfg)


# ----------------------------------------------------------------------------- expansion

def _path_stream(seed: int, path: str) -> np.random.Generator:
    """The random stream of one parameter: seeded by (seed, the path)."""
    salt = int.from_bytes(hashlib.sha256(path.encode()).digest()[:8], "little")
    return np.random.default_rng([seed, salt])


def sample(param: Parameter, n: int, seed: int) -> list:
    """``n`` draws of a random parameter (plain Python numbers)."""
    rng = _path_stream(seed, param.path)
    a = param.args
    d = param.distribution
    if d == "lognormal":
        sigma = math.sqrt(math.log1p(a["cv"] ** 2))
        x = a["median"] * np.exp(sigma * rng.standard_normal(n))
    elif d == "normal":
        x = rng.normal(a["mean"], a["sd"], n)
    elif d == "uniform":
        x = rng.uniform(a["low"], a["high"], n)
    elif d == "loguniform":
        x = np.exp(rng.uniform(math.log(a["low"]), math.log(a["high"]), n))
    elif d == "integers":
        return [int(v) for v in rng.integers(a["low"], a["high"], size=n, endpoint=True)]
    else:
        raise ValueError(f"unknown distribution {d!r}")
    return [float(v) for v in x]


def expand(sweep: Sweep) -> list[Run]:
    """The runs of a sweep, each once (a repeated point, like the centre of a one-at-a-time
    sweep, is one run), in a deterministic order."""
    params = sweep.parameters
    if sweep.mode == "factorial":
        points = [dict(zip(sweep.paths, combo)) for combo in itertools.product(*(p.values for p in params))]
    elif sweep.mode == "one_at_a_time":
        centre = {p.path: p.reference for p in params}
        points = [{**centre, p.path: v} for p in params for v in p.values]
    else:
        draws = {p.path: sample(p, sweep.n, sweep.seed) for p in params}
        points = [{path: draws[path][i] for path in sweep.paths} for i in range(sweep.n)]
    runs, seen = [], set()
    for point in points:
        try:
            items = tuple(override(path, v) for path, v in point.items())
        except ConfigError as exc:
            raise ConfigError(sweep.source, f'parameters."{exc.key}"', exc.message) from None
        rid = run_id(items)
        if rid not in seen:
            seen.add(rid)
            runs.append(Run(rid, point, items))
    return runs


# ----------------------------------------------------------------------------- one run (in a worker)

def run_one(task: Mapping[str, Any]) -> dict:
    """Resolve and run one virtual experiment; the traces at the output times, or the error.

    ``task``: ``run_id``, ``base`` (scene file), ``overrides`` (``--set`` items), ``times_s``
    (None: every output time).  Never raises an Exception: a failure is a result.
    """
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"run_id": task["run_id"], "status": "ok", "error": None}
    try:
        cfg, src = runner.resolve(task["base"], list(task["overrides"]))
        out = runner.execute(cfg, src)
        rec["columns"], rec["data"] = _at_times(out.traces, task["times_s"])
    except Exception as exc:
        rec.update(status="failed", error=error_message(exc), traceback=traceback.format_exc(limit=-3))
    rec["wall_s"] = time.perf_counter() - t0
    return rec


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

    def __init__(self, scheduler: Any):
        self.scheduler = scheduler  # an address, or a dask.distributed.Client
        self.client = None if isinstance(scheduler, str) else scheduler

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
                raise ConfigError("--scheduler", self.scheduler,
                                  f"cannot connect to the Dask scheduler: {exc}") from None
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
            return DaskExecutor(sweep.scheduler)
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


# ----------------------------------------------------------------------------- the sweep

@dataclass(frozen=True)
class SweepResult:
    out_dir: Path
    table: pd.DataFrame  # one row per successful run and output time
    failures: pd.DataFrame  # run_id, the values, error
    record: dict  # what sweep.json holds

    @property
    def table_path(self) -> Path:
        return self.out_dir / f"results.{self.record['sweep']['output']['format']}"


def part_path(out_dir: Path, rid: str) -> Path:
    return Path(out_dir) / "parts" / f"{rid}.json"


def read_parts(out_dir: Path, fingerprint: str | None = None) -> dict[str, dict]:
    """The finished runs recorded in ``out_dir/parts`` (unreadable parts are ignored: rerun)."""
    parts = {}
    for p in sorted((Path(out_dir) / "parts").glob("*.json")):
        try:
            rec = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if not isinstance(rec, dict) or rec.get("vlab_sweep_part") != PART_VERSION:
            continue
        if fingerprint is not None and rec.get("fingerprint") != fingerprint:
            raise OutputError(f"{out_dir}: holds runs of a different sweep (base scene, fixed settings, "
                              "parameter paths or output times differ); use another --out, or remove "
                              f"{Path(out_dir) / 'parts'}")
        parts[rec["run_id"]] = rec
    return parts


def assemble(sweep: Sweep, runs: Sequence[Run],
             parts: Mapping[str, dict]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The results table and the failures table of ``runs`` from their part records."""
    frames, failed = [], []
    for run in runs:
        rec = parts.get(run.run_id)
        if rec is None:
            continue
        if rec["status"] != "ok":
            failed.append({"run_id": run.run_id, **run.values, "error": rec["error"]})
            continue
        data = rec["data"]
        n = len(data["t_s"])
        frames.append(pd.DataFrame({"run_id": [run.run_id] * n, **{k: [v] * n for k, v in run.values.items()},
                                    **{c: data[c] for c in rec["columns"]}}))
    if frames:
        table = pd.concat(frames, ignore_index=True)
        table = table.sort_values(["run_id", "t_s"], kind="mergesort").reset_index(drop=True)
    else:
        table = pd.DataFrame(columns=["run_id", *sweep.paths, "t_s"])
    failures = pd.DataFrame(failed, columns=["run_id", *sweep.paths, "error"])
    failures = failures.sort_values("run_id", kind="mergesort").reset_index(drop=True)
    return table, failures


def write_table(path: Path, df: pd.DataFrame) -> None:
    """CSV (every float written so that it reads back exactly) or Parquet, atomically."""
    path = Path(path)
    if path.suffix == ".parquet":
        atomic_write(path, lambda p: df.to_parquet(p, index=False))
    else:
        atomic_write(path, lambda p: df.to_csv(p, index=False))


def read_table(path: Path | str) -> pd.DataFrame:
    """A sweep table as written (CSV floats read back exactly)."""
    path = Path(path)
    if path.suffix == ".parquet":
        return pd.read_parquet(path)
    # pandas >= 3 reads floats back exactly by default (and deprecates the option)
    exact = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}
    return pd.read_csv(path, dtype={"run_id": str}, **exact)


def _versions() -> dict:
    out = versions()
    for pkg in ("dask", "distributed", "tqdm", "pyarrow"):
        try:
            from importlib import metadata

            out[pkg] = metadata.version(pkg)
        except Exception:
            out[pkg] = "not installed"
    return out


def run_sweep(sweep: Sweep | Path | str, out_dir: Path | str, workers: int | None = None,
              scheduler: Any = None, executor: Any = None, progress: bool = True,
              retry_failed: bool = True) -> SweepResult:
    """Run a sweep into ``out_dir``, resuming what an earlier run of it left there.

    ``executor``: anything with ``map_unordered(fn, tasks)`` yielding ``(task, result)`` and
    ``describe()``; default from ``workers`` / ``scheduler`` / the file (:func:`make_executor`).
    Runs with a part file are skipped (failed ones are retried unless ``retry_failed`` is
    false); every finished run is written to ``parts/`` at once, so an interrupted sweep
    loses nothing finished.  The tables and ``sweep.json`` are written at the end (also after
    an interruption, with ``status = "interrupted"``).
    """
    t_start = time.perf_counter()
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    runs = expand(sweep)
    executor = executor or make_executor(sweep, workers, scheduler)
    out_dir = Path(out_dir)
    fingerprint = sweep.fingerprint
    parts = read_parts(out_dir, fingerprint)  # none in a new folder
    planned = {r.run_id for r in runs}
    done = {rid for rid, rec in parts.items() if rid in planned and rec["status"] == "ok"}
    earlier_failed = {rid for rid, rec in parts.items() if rid in planned and rec["status"] != "ok"}
    todo = [r for r in runs if r.run_id not in done and (retry_failed or r.run_id not in earlier_failed)]
    counts = {"planned": len(runs), "already_done": len(done),
              "retried_failures": len(earlier_failed) if retry_failed else 0,
              "skipped_failures": 0 if retry_failed else len(earlier_failed),
              "executed": 0, "succeeded": 0, "failed": 0,
              "stale_parts": len(set(parts) - planned)}
    base = str(sweep.base)
    tasks = [{"run_id": r.run_id, "base": base, "overrides": [*sweep.fixed, *r.overrides],
              "times_s": None if sweep.times_s is None else list(sweep.times_s)} for r in todo]
    by_id = {r.run_id: r for r in todo}
    run_walls: list[float] = []
    with executor if tasks else nullcontext():  # connect (Dask) before anything is written
        check_writable(out_dir)
        check_writable(out_dir / "parts")
        record = {"vlab_sweep": 1, "status": "running", "command": sys.argv, "sweep": sweep.as_dict(),
                  "executor": executor.describe(), "versions": _versions(), "counts": counts}
        write_json(out_dir / "sweep.json", record)
        status = "interrupted"
        t_exec = time.perf_counter()
        try:
            from tqdm import tqdm

            with (tqdm(total=len(tasks), desc="sweep", unit="run", file=sys.stderr, disable=not progress,
                       dynamic_ncols=True) as bar,
                  closing(executor.map_unordered(run_one, tasks)) as results):
                for task, res in results:
                    run = by_id[task["run_id"]]
                    rec = {"vlab_sweep_part": PART_VERSION, "fingerprint": fingerprint, **res,
                           "values": dict(run.values), "overrides": list(run.overrides)}
                    write_text(part_path(out_dir, run.run_id), json.dumps(rec, allow_nan=False) + "\n")
                    parts[run.run_id] = rec
                    counts["executed"] += 1
                    counts["succeeded" if res["status"] == "ok" else "failed"] += 1
                    if res.get("wall_s") is not None:
                        run_walls.append(res["wall_s"])
                    bar.update(1)
                    if counts["failed"]:
                        bar.set_postfix(failed=counts["failed"], refresh=False)
            status = "complete"
        finally:
            exec_wall = time.perf_counter() - t_exec
            table, failures = assemble(sweep, runs, parts)
            write_table(out_dir / f"results.{sweep.format}", table)
            write_table(out_dir / "failures.csv", failures)
            counts["in_table"] = int(table["run_id"].nunique()) if len(table) else 0
            counts["failures"] = len(failures)
            record.update(status=status, wall_s=time.perf_counter() - t_start, execution_wall_s=exec_wall,
                          throughput_runs_per_min=(60.0 * counts["executed"] / exec_wall
                                                   if counts["executed"] and exec_wall > 0 else None),
                          run_wall_s={"mean": float(np.mean(run_walls)) if run_walls else None,
                                      "total": float(np.sum(run_walls))},
                          files={"table": f"results.{sweep.format}", "failures": "failures.csv",
                                 "parts": "parts/"})
            write_json(out_dir / "sweep.json", record)
    return SweepResult(out_dir, table, failures, record)


# ----------------------------------------------------------------------------- plots

def plot_sweep(table: pd.DataFrame, path_x: str, path_y: str | Sequence[str], *,
               t_s: float | Sequence[float], group: str | None = None, logx: bool = False,
               labels: Mapping[str, Mapping[str, Any]] | None = None, title: str | None = None):
    """One panel per ``path_y`` (a trace column at time ``t_s``) against ``path_x`` (a varied
    path), one line per value of ``group``; ``labels`` names points, e.g. ``{"H": {"meniscus.E_MPa":
    0.2, "meniscus.k_mm4_Ns": 45.0}}``.  Returns a matplotlib Figure (Agg canvas, no window)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ys = [path_y] if isinstance(path_y, str) else list(path_y)
    ts = list(t_s) if isinstance(t_s, Sequence) else [t_s] * len(ys)
    if len(ts) != len(ys):
        raise ValueError("give one t_s per path_y")
    for col in [path_x, *ys, *([group] if group else [])]:
        if col not in table.columns:
            raise KeyError(f"{col!r} is not a column of the table; it has {list(table.columns)}")
    fig = Figure(figsize=(4.6 * len(ys), 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(ys), squeeze=False)[0]
    for ax, y, t in zip(axes, ys, ts):
        at = table[table["t_s"] == t]
        if at.empty:
            raise ValueError(f"no rows at t_s = {t!r}; the table has t_s = {sorted(table['t_s'].unique())}")
        groups = [(None, at)] if group is None else list(at.groupby(group, sort=True))
        for i, (g, sub) in enumerate(groups):  # markers and dashes tell overlapping lines apart
            sub = sub.sort_values(path_x)
            ax.plot(sub[path_x], sub[y], marker="os^vD"[i % 5], linestyle=("-", "--", ":", "-.")[i % 4],
                    markerfacecolor="none", label=None if group is None else f"{group} = {g:g}")
        for name, point in (labels or {}).items():
            hit = at
            for k, v in point.items():
                hit = hit[hit[k] == v]
            for _, row in hit.iterrows():
                ax.annotate(name, (row[path_x], row[y]), textcoords="offset points", xytext=(5, 5))
        if logx:
            ax.set_xscale("log", base=2)
            xs = sorted(at[path_x].unique())
            ax.set_xticks(xs, [f"{x:g}" for x in xs])
            ax.minorticks_off()
        ax.margins(x=0.08, y=0.12)
        ax.set_xlabel(path_x)
        ax.set_ylabel(f"{y} at t = {t:g} s")
        ax.grid(True, alpha=0.3)
        if group is not None:
            ax.legend(fontsize="small")
    if title:
        fig.suptitle(title)
    return fig
