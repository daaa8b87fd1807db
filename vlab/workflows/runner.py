"""Run a scene file: resolve and validate its configuration, solve, write the results.

``traces.csv`` holds the physical traces, ``run.json`` the run record.  All
checks (configuration, output folder) happen before any solving, and results
are written only after the whole run succeeded.
"""

from __future__ import annotations

import time
from pathlib import Path

from vlab.core.errors import ConfigError
from vlab.io.config import apply_overrides, read_toml, validate
from vlab.io.output import atomic_write, check_writable, run_record, write_csv, write_json
from vlab.scenes import KINDS, RunResult


def resolve(path: Path | str, overrides: list[str] | None = None) -> tuple[dict, str]:
    """Read, inherit, override and validate a scene file; return (config, source name)."""
    source = str(path)
    raw = apply_overrides(read_toml(Path(path)), overrides or [])
    kind = raw.get("kind")
    if kind is None:
        raise ConfigError(source, "kind", "missing required key; one of " + ", ".join(map(repr, KINDS)))
    if kind not in KINDS:
        raise ConfigError(
            source, "kind", f"unknown scene kind {kind!r}; expected one of " + ", ".join(map(repr, KINDS))
        )
    return validate(raw, KINDS[kind].schema(), source), source


def execute(cfg: dict, source: str) -> RunResult:
    return KINDS[cfg["kind"]].run(cfg, source)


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


def write_results(out_dir: Path, cfg: dict, source: str, result: RunResult, wall_s: float) -> None:
    """Write traces, extra tables, fields and run.json (each atomically; run.json last)."""
    out_dir = Path(out_dir)
    write_csv(out_dir / "traces.csv", result.table())
    for name in result.table_names:
        write_csv(out_dir / f"{name}.csv", result.table(name))
    if result.fields is not None:
        atomic_write(out_dir / "fields.xdmf", result.fields.write_xdmf)
    stats = result.stats.as_dict()
    stats["total_wall_s"] = wall_s
    rec = run_record(cfg, source, stats, result.info, cfg.get("seed"))
    write_json(out_dir / "run.json", rec)


def run_scene(path: Path | str, out_dir: Path | str, overrides: list[str] | None = None) -> RunResult:
    t0 = time.perf_counter()
    cfg, source = resolve(path, overrides)
    check_writable(Path(out_dir))
    result = execute(cfg, source)
    write_results(Path(out_dir), cfg, source, result, time.perf_counter() - t0)
    return result
