"""Run a scene file: resolve and validate its configuration, check it against the budgets, solve,
write the results.

``traces.csv`` holds the physical traces, ``run.json`` the run record.  All checks
(configuration, budgets, output folder) happen before any solving, and the results are written
only after the whole run succeeded, as one transaction (:class:`vlab.io.output.OutputFolder`).

Budgets: before anything is solved, :func:`resolve` estimates what a run needs (the kind's
``estimate``: unknowns, time steps, output samples, peak memory) and refuses, with one line naming
the keys and the estimate, a run of more than :data:`MAX_STEPS` time steps, :data:`MAX_SAMPLES`
output samples or :func:`memory_budget` bytes (8 GiB; the environment variable
``VLAB_MEMORY_BUDGET_GIB`` sets another).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from vlab.core.errors import ConfigError, MeshError
from vlab.io.config import apply_overrides, display_path, get, read_toml, validate
from vlab.io.folders import OutputFolder, write_record
from vlab.io.output import atomic_write, run_record, write_csv
from vlab.scenes import KINDS, RunResult
from vlab.scenes.common import Estimate

MAX_STEPS = 1_000_000  # time steps of one run (the shipped scenes take 90-1400)
MAX_SAMPLES = 10_000_000  # output rows of one run, all repeats (the rig's 12 s at 100 Hz: 1201)
DEFAULT_MEMORY_GIB = 8.0
MEMORY_ENV = "VLAB_MEMORY_BUDGET_GIB"
GIB = float(1 << 30)


def memory_budget() -> float:
    """The memory budget of one run in bytes: ``VLAB_MEMORY_BUDGET_GIB`` GiB, default 8."""
    text = os.environ.get(MEMORY_ENV, "").strip()
    if not text:
        return DEFAULT_MEMORY_GIB * GIB
    try:
        gib = float(text)
    except ValueError:
        gib = float("nan")
    if not (gib > 0 and gib < 1e6):
        raise ConfigError(MEMORY_ENV, "", f"{text!r} is not allowed; expected a number of GiB in (0, 1e6)")
    return gib * GIB


def _keys(cfg: dict, keys: tuple[str, ...]) -> str:
    """``= value`` of the keys, in their order (the keys themselves lead the message)."""
    return "= " + ", ".join(repr(get(cfg, k)) for k in keys)


def check_budget(cfg: dict, source: str) -> Estimate | None:
    """Refuse (ConfigError naming the keys and the estimate) a run beyond the budgets; return the
    kind's estimate (None for a kind without one)."""
    estimate = KINDS[cfg["kind"]].estimate
    if estimate is None:
        return None
    est = estimate(cfg, source)
    budget = memory_budget()
    out_gib = est.memory[1] / GIB
    if est.samples > MAX_SAMPLES:
        raise ConfigError(
            source,
            ", ".join(est.sample_keys),
            f"{_keys(cfg, est.sample_keys)} ask for {est.samples:.3g} output samples "
            f"(about {out_gib:.3g} GiB); the budget is {MAX_SAMPLES:.0e} samples per run",
        )
    if est.steps is not None and est.steps > MAX_STEPS:
        raise ConfigError(
            source,
            ", ".join(est.step_keys),
            f"{_keys(cfg, est.step_keys)} ask for {est.steps:.3g} time steps; the budget is "
            f"{MAX_STEPS:.0e} steps per run",
        )
    if est.memory_bytes > budget:
        keys = est.mesh_keys if est.memory[0] >= est.memory[1] else est.sample_keys
        raise ConfigError(
            source,
            ", ".join(keys),
            f"{_keys(cfg, keys)}: {est.dofs:.3g} unknowns and {est.samples:.3g} output samples need an "
            f"estimated {est.memory_bytes / GIB:.3g} GiB of memory; the budget is {budget / GIB:.3g} GiB "
            f"(the environment variable {MEMORY_ENV} sets another)",
        )
    return est


def resolve(
    path: Path | str, overrides: list[str] | None = None, source: str | None = None
) -> tuple[dict, str]:
    """Read, inherit, override and validate a scene file and check it against the budgets;
    return (config, source name: ``source``, else the path as given or relative to the working
    directory)."""
    source = source or display_path(path)
    return validate_scene(apply_overrides(read_toml(Path(path)), overrides or []), source), source


def validate_scene(raw: dict, source: str) -> dict:
    """A scene read and overridden (:func:`resolve`'s first steps) validated against its kind's
    schema and checked against the budgets, as :func:`resolve` does it: what a sweep checks of
    its runs before any of them runs (nothing solved)."""
    kind = raw.get("kind")
    if kind is None:
        raise ConfigError(source, "kind", "missing required key; one of " + ", ".join(map(repr, KINDS)))
    if not isinstance(kind, str) or kind not in KINDS:
        raise ConfigError(
            source, "kind", f"unknown scene kind {kind!r}; expected one of " + ", ".join(map(repr, KINDS))
        )
    cfg = validate(raw, KINDS[kind].schema(), source)
    check_budget(cfg, source)
    return cfg


def execute(cfg: dict, source: str) -> RunResult:
    """Run a resolved scene; a mesh its sizes cannot make (MeshError: inverted or degenerate
    elements, e.g. at an extreme aspect ratio only a finer level reaches) is a ConfigError."""
    try:
        return KINDS[cfg["kind"]].run(cfg, source)
    except MeshError as exc:
        raise ConfigError(
            source,
            "solver.refine",
            f"= {get(cfg, 'solver.refine')!r}: the scene's sizes cannot be meshed: {exc}",
        ) from None


def timed_run(path: Path | str, overrides: list[str], repeat: int = 1) -> tuple[dict, RunResult, float]:
    """Resolve and run a scene ``repeat`` times; (config, the fastest run's output, its wall time)."""
    cfg, src = resolve(path, overrides)
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = execute(cfg, src)
        wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, out)
    return cfg, best[1], best[0]


def write_results(out_dir: Path, cfg: dict, source: str, result: RunResult, wall_s: float) -> dict:
    """Write traces, extra tables, fields and, last, run.json listing them all with their sha256
    into the folder ``out_dir`` (the staging folder of a transaction); return the record."""
    out_dir = Path(out_dir)
    write_csv(out_dir / "traces.csv", result.table())
    for name in result.table_names:
        write_csv(out_dir / f"{name}.csv", result.table(name))
    if result.fields is not None:
        atomic_write(out_dir / "fields.xdmf", result.fields.write_xdmf)
    stats = result.stats.as_dict()
    stats["total_wall_s"] = wall_s
    notices = {
        f"{n}.csv": result.table(n).attrs["notice"]
        for n in result.table_names
        if "notice" in result.table(n).attrs
    }
    rec = run_record(
        cfg, source, stats, result.info, cfg.get("seed"), {"notices": notices} if notices else None
    )
    return write_record(out_dir, "run.json", rec)


def run_scene(path: Path | str, out_dir: Path | str, overrides: list[str] | None = None) -> RunResult:
    """Resolve, check (configuration, budgets, output folder), solve, then write the results into
    ``out_dir`` as one transaction: the folder holds this run's files and nothing else, or is as
    it was."""
    t0 = time.perf_counter()
    cfg, source = resolve(path, overrides)
    target = OutputFolder(out_dir)
    result = execute(cfg, source)
    with target.writing() as stage:
        write_results(stage, cfg, source, result, time.perf_counter() - t0)
    return result
