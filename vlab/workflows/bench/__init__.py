"""Benchmarks: run time against error, stability stress tests, and the cost of what is skipped.

``vlab bench [--quick] [--out DIR] [--configs rig_configs]`` runs the scene files of the configs
folder (the verification scenes in its ``verification/`` subfolder, models B, F and G and the
study) and writes, in DIR:

* ``pareto.csv``: wall time against error for the verification scenes
  (error against the analytical solutions) and for models F and G (error against a heavily
  refined reference run), the error in the norm of ``solver.tolerance`` (max over time of |error|
  / max |trace|, worst channel), over mesh levels x step counts x integrators and the tolerance
  mode (with its estimate and its choice); the Pareto front, each point's time over the front's at
  its error (``front_ratio``) and the default settings marked;
* ``stress.csv``: the stability stress tests and their outcomes;
* ``skips.csv``: each skip measured on and off in the same run;
* ``speed.csv``: the speed and memory goals of the issue, measured in fresh processes;
* ``bench.json`` (everything, with versions).

The command then draws ``bench_report.pdf`` (the tables and figure) and ``pareto.pdf`` from the
record with :mod:`vlab.report.bench_pages`: this module measures and draws nothing.

A benchmark measures; tests check correctness.  Times are best of ``repeat`` runs on
whatever machine runs it (see ``bench.json`` for the platform).
"""

from __future__ import annotations

import os
import platform
import resource
import time
from pathlib import Path

import pandas as pd

from vlab.core.errors import ConfigError
from vlab.core.progress import stage
from vlab.io.output import check_writable, versions, write_csv, write_json
from vlab.workflows.bench.accuracy import _pareto_scenes, mark_pareto, pareto
from vlab.workflows.bench.common import CONFIGS, progress, rig_error, verification_error
from vlab.workflows.bench.goals import speed
from vlab.workflows.bench.skipping import skips
from vlab.workflows.bench.stability import stress

__all__ = [
    "CONFIGS",
    "PARTS",
    "check_configs",
    "mark_pareto",
    "needed_scene_files",
    "pareto",
    "rig_error",
    "run_bench",
    "skips",
    "speed",
    "stress",
    "verification_error",
]

PARTS = ("pareto", "stress", "skips", "speed")


def needed_scene_files(parts: tuple[str, ...], quick: bool = False) -> list[str]:
    """The files of the configs folder that ``parts`` run, relative to it."""
    need = {
        "pareto": [f"verification/{s}" for s in _pareto_scenes(quick)] + ["model_F.toml", "model_G.toml"],
        "stress": [
            "verification/confined_creep.toml",
            "verification/unconfined_relaxation.toml",
            "model_G.toml",
            "model_F.toml",
        ],
        "skips": ["model_F.toml", "model_G.toml", "verification/unconfined_relaxation.toml"],
        "speed": ["model_B.toml", "model_F.toml", "verification/confined_creep.toml"]
        + ([] if quick else ["study.toml"]),
    }
    return list(dict.fromkeys(f for part in PARTS if part in parts for f in need[part]))


def check_configs(configs: Path | str, parts: tuple[str, ...], quick: bool = False) -> Path:
    """``configs`` if it is a folder holding every scene file ``parts`` need, else a ConfigError
    naming the folder and the missing files."""
    configs = Path(configs)
    files = needed_scene_files(parts, quick)
    if not files:
        return configs
    if not configs.is_dir():
        raise ConfigError(
            str(configs),
            "",
            "not a folder; the benchmarks run the scene files in it "
            "(give the scene folder with --configs DIR)",
        )
    missing = [f for f in files if not (configs / f).is_file()]
    if missing:
        raise ConfigError(
            str(configs),
            "",
            f"missing scene file(s) that the benchmark parts "
            f"{', '.join(p for p in PARTS if p in parts)} run: {', '.join(missing)}",
        )
    return configs


def run_bench(
    out_dir: Path | str,
    quick: bool = False,
    parts: tuple[str, ...] = PARTS,
    repeat: int = 1,
    configs: Path | str = CONFIGS,
) -> dict:
    """Run the benchmark ``parts`` on the scene files in ``configs``; write each part's CSV and
    ``bench.json`` into ``out_dir`` and return the record (``results``: each part's rows, also
    those of earlier runs of parts not rerun).  Draws nothing: :mod:`vlab.report.bench_pages`
    turns the record into ``bench_report.pdf`` and ``pareto.pdf``."""
    configs = check_configs(configs, parts, quick)
    out = check_writable(Path(out_dir))
    t0 = time.perf_counter()
    runners = {
        "pareto": lambda: pareto(quick, repeat, configs),
        "stress": lambda: stress(quick, configs),
        "skips": lambda: skips(repeat=max(repeat, 2), configs=configs),
        "speed": lambda: speed(out / "speed_runs", quick, configs),
    }
    results: dict[str, pd.DataFrame] = {}
    failures: dict[str, str] = {}
    for name in runners:
        if name in parts:
            try:  # each part is written when it is done; a failing part does not lose the others
                with stage(f"bench: part {name}"):
                    results[name] = runners[name]()
                write_csv(out / f"{name}.csv", results[name].fillna(""))
            except Exception as exc:
                failures[name] = f"{type(exc).__name__}: {exc}"
                progress(f"part {name} failed: {failures[name]}")
        elif (out / f"{name}.csv").exists():  # earlier results of parts not rerun go into the report
            results[name] = pd.read_csv(out / f"{name}.csv")
    rec = {
        "versions": versions(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "quick": quick,
        "configs": str(configs),
        "wall_s": time.perf_counter() - t0,
        "results": {k: v.to_dict(orient="records") for k, v in results.items()},
        "failures": failures,
        "max_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    write_json(out / "bench.json", rec)
    return rec
