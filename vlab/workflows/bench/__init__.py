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
record with :mod:`vlab.report.bench_pages`: this module measures and draws nothing.  DIR is
written as one transaction (new, or an earlier bench folder whose parts not rerun are kept); a
failure or an interruption leaves it as it was.

A benchmark measures; tests check correctness.  Times are best of ``repeat`` runs on
whatever machine runs it (see ``bench.json`` for the platform).
"""

from __future__ import annotations

import os
import platform
import resource
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from vlab.core.errors import ConfigError, OutputError
from vlab.core.progress import stage
from vlab.io.config import display_path
from vlab.io.folders import OutputFolder
from vlab.io.output import versions, write_csv, write_json
from vlab.workflows.bench.accuracy import _pareto_scenes, mark_pareto, pareto
from vlab.workflows.bench.common import CONFIGS, progress, rig_error, verification_error
from vlab.workflows.bench.goals import speed
from vlab.workflows.bench.skipping import skips
from vlab.workflows.bench.stability import stress

__all__ = [
    "CONFIGS",
    "PARTS",
    "bench_folder",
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


# what a bench folder holds; --out must be new, empty or hold nothing else (the final swap
# replaces the folder as a whole, so it drops no file of anyone else); speed_runs/ only in the
# folders of earlier versions, which kept the speed part's runs there
BENCH_ENTRIES = ("bench.json", "bench_report.pdf", "pareto.pdf", "speed_runs", *(f"{p}.csv" for p in PARTS))


def _speed_elsewhere(quick: bool, configs: Path) -> pd.DataFrame:
    """The speed part, its commands' folders in a temporary folder removed afterwards (they are
    by-products: the times are the result, and folders named after the staging folder would be
    stale once it is put in place)."""
    with tempfile.TemporaryDirectory(prefix="vlab-bench-speed-") as tmp:
        return speed(Path(tmp), quick, configs)


def bench_folder(folder: Path, label: str) -> None:
    """Refuse (OutputError) an existing ``--out`` that is not a bench folder."""
    other = sorted(e for e in os.listdir(folder) if e not in BENCH_ENTRIES)
    if other:
        raise OutputError(
            f"{label}: exists and is not a bench folder (it holds {other[0]!r}); give a new or empty "
            "folder, or the folder of an earlier vlab bench"
        )


def run_bench(
    out_dir: Path | str,
    quick: bool = False,
    parts: tuple[str, ...] = PARTS,
    repeat: int = 1,
    configs: Path | str = CONFIGS,
    report: Callable[[Path, dict], object] | None = None,
) -> dict:
    """Run the benchmark ``parts`` on the scene files in ``configs``; write each part's CSV and
    ``bench.json`` into ``out_dir`` and return the record (``results``: each part's rows, also
    those of earlier runs of parts not rerun, whose files are kept).  Draws nothing itself:
    ``report(folder, record)`` (the CLI passes :func:`vlab.report.bench_pages.write_bench_report`)
    draws ``bench_report.pdf`` and ``pareto.pdf`` into the folder before it is put in place.

    The folder is written as one transaction: it holds this run's parts and the earlier ones it
    kept, or, after a failure or an interruption, is as it was."""
    configs = check_configs(configs, parts, quick)
    target = OutputFolder(out_dir, own=bench_folder)  # checked before anything runs
    old = Path(out_dir)
    t0 = time.perf_counter()
    results: dict[str, pd.DataFrame] = {}
    failures: dict[str, str] = {}
    with target.writing() as out:
        runners = {
            "pareto": lambda: pareto(quick, repeat, configs),
            "stress": lambda: stress(quick, configs),
            "skips": lambda: skips(repeat=max(repeat, 2), configs=configs),
            "speed": lambda: _speed_elsewhere(quick, configs),
        }
        for name in runners:
            if name in parts:
                try:  # a failing part does not lose the others
                    with stage(f"bench: part {name}"):
                        results[name] = runners[name]()
                    write_csv(out / f"{name}.csv", results[name].fillna(""))
                except Exception as exc:
                    failures[name] = f"{type(exc).__name__}: {exc}"
                    progress(f"part {name} failed: {failures[name]}")
            elif (old / f"{name}.csv").is_file():  # an earlier run's part, not rerun: kept, reported
                shutil.copy2(old / f"{name}.csv", out / f"{name}.csv")
                results[name] = pd.read_csv(out / f"{name}.csv")
        rec = {
            "versions": versions(),
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "quick": quick,
            "configs": display_path(configs),
            "wall_s": time.perf_counter() - t0,
            "results": {k: v.to_dict(orient="records") for k, v in results.items()},
            "failures": failures,
            "max_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        }
        write_json(out / "bench.json", rec)
        if report is not None:
            report(out, rec)
    return rec
