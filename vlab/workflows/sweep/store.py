"""The output folder of a sweep and :func:`run_sweep`, which fills it.

Output folder: ``parts/<run_id>.json`` (one per finished run, written atomically as it
finishes), ``results.csv`` or ``.parquet`` (one row per run and output time:
``run_id``, the varied values by dotted path, ``t_s``, the trace columns
interpolated at ``output.times_s``; sorted by run_id then t_s, so it does not
depend on the execution order), ``failures.csv`` (run_id, values, error) and
``sweep.json`` (resolved sweep, versions, counts, wall time, throughput, and every file
with its sha256).  Run ids hash the run's override list, so rerunning into the same folder
skips the runs already done and retries the earlier failures.

The parts are the sweep's journal: each is written into the folder as its run finishes, so an
interrupted sweep loses nothing finished.  The summary (the tables and ``sweep.json``) is made at
the end in a staging folder beside it, with the parts linked in, and swapped in for the folder in
one rename (:class:`vlab.io.output.OutputFolder`): a reader sees the summary of the parts it
lists, or refuses the folder (:func:`read_sweep`).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import time
from collections.abc import Mapping, Sequence
from contextlib import closing, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlab.core import progress as solve_progress
from vlab.core.errors import Interrupted, OutputError
from vlab.io.config import display_path, read_text_file
from vlab.io.folders import OutputFolder, read_record, verify_folder, write_record
from vlab.io.output import atomic_write, config_hash, recorded_command, versions, write_text
from vlab.workflows.sweep.design import Run, expand
from vlab.workflows.sweep.executors import make_executor, run_one
from vlab.workflows.sweep.spec import Sweep, load_sweep

PART_VERSION = 1
MAX_PART_BYTES = 64 << 20
PART_NAME = re.compile(r"^[0-9a-f]{12}\.json$")
SWEEP_ENTRIES = ("sweep.json", "results.csv", "results.parquet", "failures.csv", "parts")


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
        if not PART_NAME.match(p.name):
            continue
        try:
            rec = json.loads(read_text_file(p, MAX_PART_BYTES, "sweep part"))
        except (OSError, ValueError):
            continue
        if not isinstance(rec, dict) or rec.get("vlab_sweep_part") != PART_VERSION:
            continue
        if fingerprint is not None and rec.get("fingerprint") != fingerprint:
            raise OutputError(
                f"{display_path(out_dir)}: holds runs of a different sweep (base scene, fixed settings, "
                "parameter paths or output times differ); use another --out, or remove "
                f"{display_path(Path(out_dir) / 'parts')}"
            )
        parts[rec["run_id"]] = rec
    return parts


def sweep_folder(folder: Path, label: str) -> None:
    """Refuse (OutputError) an existing ``--out`` that is not a sweep folder: only an empty folder
    or one holding nothing but a sweep's files (``parts/``, the tables, ``sweep.json``) is filled
    and resumed, so the final swap drops no file of anyone else."""
    entries = sorted(os.listdir(folder))
    other = [e for e in entries if e not in SWEEP_ENTRIES]
    if other:
        raise OutputError(
            f"{label}: exists and is not a sweep folder (it holds {other[0]!r}); give a new or empty "
            "folder, or the folder of an earlier run of this sweep to resume it"
        )
    if "parts" in entries and not (folder / "parts").is_dir():
        raise OutputError(f"{label}: 'parts' is not a folder; this is not a sweep folder")


def read_sweep(folder: Path | str) -> dict:
    """The record of a finished (or interrupted) sweep folder, checked against its files: one
    ConfigError naming the folder if they do not match, or the sweep never finished."""
    folder = Path(folder)
    rec = read_record(folder, "sweep.json")
    return verify_folder(folder, "sweep.json", rec)


def assemble(
    sweep: Sweep, runs: Sequence[Run], parts: Mapping[str, dict]
) -> tuple[pd.DataFrame, pd.DataFrame]:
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
        frames.append(
            pd.DataFrame(
                {
                    "run_id": [run.run_id] * n,
                    **{k: [v] * n for k, v in run.values.items()},
                    **{c: data[c] for c in rec["columns"]},
                }
            )
        )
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


def run_sweep(
    sweep: Sweep | Path | str,
    out_dir: Path | str,
    workers: int | None = None,
    scheduler: Any = None,
    executor: Any = None,
    progress: bool = True,
    retry_failed: bool = True,
) -> SweepResult:
    """Run a sweep into ``out_dir``, resuming what an earlier run of it left there.

    ``executor``: anything with ``map_unordered(fn, tasks)`` yielding ``(task, result)`` and
    ``describe()``; default from ``workers`` / ``scheduler`` / the file (:func:`make_executor`).
    Runs with a part file are skipped (failed ones are retried unless ``retry_failed`` is
    false); every finished run is written to ``parts/`` at once, so an interrupted sweep
    loses nothing finished.  The tables and ``sweep.json`` are written at the end, as one swap
    (module docstring); after an interruption (SIGINT, SIGTERM) too, with ``status =
    "interrupted"``, before :class:`vlab.core.errors.Interrupted` is raised saying what was kept.
    """
    t_start = time.perf_counter()
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    out_dir = Path(out_dir)
    target = OutputFolder(out_dir, own=sweep_folder)  # checked before anything is run or written
    runs = expand(sweep)
    executor = executor or make_executor(sweep, workers, scheduler)
    fingerprint = sweep.fingerprint
    parts = read_parts(out_dir, fingerprint)  # none in a new folder
    planned = {r.run_id for r in runs}
    done = {rid for rid, rec in parts.items() if rid in planned and rec["status"] == "ok"}
    earlier_failed = {rid for rid, rec in parts.items() if rid in planned and rec["status"] != "ok"}
    todo = [r for r in runs if r.run_id not in done and (retry_failed or r.run_id not in earlier_failed)]
    counts = {
        "planned": len(runs),
        "already_done": len(done),
        "retried_failures": len(earlier_failed) if retry_failed else 0,
        "skipped_failures": 0 if retry_failed else len(earlier_failed),
        "executed": 0,
        "succeeded": 0,
        "failed": 0,
        "stale_parts": len(set(parts) - planned),
    }
    base = str(sweep.base)
    tasks = [
        {
            "run_id": r.run_id,
            "base": base,
            "source": sweep.base_label or None,
            "overrides": [*sweep.fixed, *r.overrides],
            "times_s": None if sweep.times_s is None else list(sweep.times_s),
        }
        for r in todo
    ]
    by_id = {r.run_id: r for r in todo}
    run_walls: list[float] = []
    base_cfg = sweep.base_config  # resolved with the fixed settings by load_sweep
    record = {
        "vlab_sweep": 1,
        "status": "running",
        "command": recorded_command(),
        "sweep": sweep.as_dict(),
        # the base scene resolved with the fixed overrides (each part holds its run's own config)
        "base_config_hash": config_hash(base_cfg),
        "base_config": base_cfg,
        "seed": base_cfg.get("seed"),
        "executor": executor.describe(),
        "versions": _versions(),
        "counts": counts,
    }
    t_exec = time.perf_counter()
    with executor if tasks else nullcontext():  # connect (Dask) before anything is written
        made: list[Path] = []
        try:
            if tasks:
                made = _make_journal(out_dir)
            from tqdm import tqdm

            with (
                solve_progress.reporting(None),  # one bar over the runs, none per solve
                tqdm(
                    total=len(tasks),
                    desc="sweep",
                    unit="run",
                    disable=None if progress else True,  # None: only on a terminal
                    dynamic_ncols=True,
                ) as bar,
                closing(executor.map_unordered(run_one, tasks)) as results,
            ):
                for task, res in results:
                    run = by_id[task["run_id"]]
                    rec = {
                        "vlab_sweep_part": PART_VERSION,
                        "fingerprint": fingerprint,
                        **res,
                        "values": dict(run.values),
                        "overrides": list(run.overrides),
                    }
                    write_text(part_path(out_dir, run.run_id), json.dumps(rec, allow_nan=False) + "\n")
                    parts[run.run_id] = rec
                    counts["executed"] += 1
                    counts["succeeded" if res["status"] == "ok" else "failed"] += 1
                    if res.get("wall_s") is not None:
                        run_walls.append(res["wall_s"])
                    bar.update(1)
                    solve_progress.finished(
                        f"sweep: run {counts['executed']} of {len(tasks)} ({run.run_id}, {res['status']})",
                        res.get("wall_s") or 0.0,
                    )
                    if counts["failed"]:
                        bar.set_postfix(failed=counts["failed"], refresh=False)
        except Exception:
            if not counts["executed"]:
                _undo(made)
            raise
        except KeyboardInterrupt as exc:
            signum = getattr(exc, "signum", signal.SIGINT)
            if not counts["executed"]:
                _undo(made)
                raise Interrupted(signum) from None
            exec_wall = time.perf_counter() - t_exec
            _finish(target, sweep, runs, parts, record, counts, "interrupted", t_start, exec_wall, run_walls)
            raise Interrupted(
                signum,
                f"{counts['executed']} finished run(s) kept in {display_path(out_dir)} "
                f"({counts['already_done'] + counts['succeeded']} of {counts['planned']} done); rerun the "
                "same command to resume",
            ) from None
    exec_wall = time.perf_counter() - t_exec
    return _finish(target, sweep, runs, parts, record, counts, "complete", t_start, exec_wall, run_walls)


def _make_journal(out_dir: Path) -> list[Path]:
    """Create ``out_dir/parts`` (and what is missing above it); return the folders made."""
    parts = Path(os.path.abspath(out_dir)) / "parts"
    made = [d for d in (*reversed(parts.parents), parts) if not os.path.lexists(d)]
    try:
        parts.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(
            f"{display_path(out_dir)}: the output folder cannot be written ({exc.strerror or exc})"
        ) from None
    return made


def _undo(made: list[Path]) -> None:
    """Remove the folders :func:`_make_journal` made (no part was written into them)."""
    if made:
        shutil.rmtree(made[0], ignore_errors=True)


def _link(src: Path, dst: Path) -> None:
    """A part into the staging folder: a hard link (no copy), else a copy."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _finish(target, sweep, runs, parts, record, counts, status, t_start, exec_wall, run_walls) -> SweepResult:
    """Assemble the tables and swap the summary in with the parts (module docstring)."""
    out_dir = target.folder
    table, failures = assemble(sweep, runs, parts)
    counts["in_table"] = int(table["run_id"].nunique()) if len(table) else 0
    counts["failures"] = len(failures)
    record.update(
        status=status,
        wall_s=time.perf_counter() - t_start,
        execution_wall_s=exec_wall,
        throughput_runs_per_min=(
            60.0 * counts["executed"] / exec_wall if counts["executed"] and exec_wall > 0 else None
        ),
        run_wall_s={
            "mean": float(np.mean(run_walls)) if run_walls else None,
            "total": float(np.sum(run_walls)),
        },
        outputs={"table": f"results.{sweep.format}", "failures": "failures.csv", "parts": "parts/"},
    )
    journal = out_dir / "parts"
    with target.writing() as stage:
        (stage / "parts").mkdir()
        for rid in sorted(parts):
            name = f"{rid}.json"
            if (journal / name).is_file():
                _link(journal / name, stage / "parts" / name)
        write_table(stage / f"results.{sweep.format}", table)
        write_table(stage / "failures.csv", failures)
        record = write_record(stage, "sweep.json", record)
    return SweepResult(out_dir, table, failures, record)
