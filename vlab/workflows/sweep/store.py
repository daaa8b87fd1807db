"""The output folder of a sweep and :func:`run_sweep`, which fills it.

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

import json
import sys
import time
from collections.abc import Mapping, Sequence
from contextlib import closing, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlab.core.errors import OutputError
from vlab.io.output import atomic_write, check_writable, versions, write_json, write_text
from vlab.workflows.sweep.design import Run, expand
from vlab.workflows.sweep.executors import make_executor, run_one
from vlab.workflows.sweep.spec import Sweep, load_sweep

PART_VERSION = 1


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
            raise OutputError(
                f"{out_dir}: holds runs of a different sweep (base scene, fixed settings, "
                "parameter paths or output times differ); use another --out, or remove "
                f"{Path(out_dir) / 'parts'}"
            )
        parts[rec["run_id"]] = rec
    return parts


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
            "overrides": [*sweep.fixed, *r.overrides],
            "times_s": None if sweep.times_s is None else list(sweep.times_s),
        }
        for r in todo
    ]
    by_id = {r.run_id: r for r in todo}
    run_walls: list[float] = []
    with executor if tasks else nullcontext():  # connect (Dask) before anything is written
        check_writable(out_dir)
        check_writable(out_dir / "parts")
        record = {
            "vlab_sweep": 1,
            "status": "running",
            "command": sys.argv,
            "sweep": sweep.as_dict(),
            "executor": executor.describe(),
            "versions": _versions(),
            "counts": counts,
        }
        write_json(out_dir / "sweep.json", record)
        status = "interrupted"
        t_exec = time.perf_counter()
        try:
            from tqdm import tqdm

            with (
                tqdm(
                    total=len(tasks),
                    desc="sweep",
                    unit="run",
                    file=sys.stderr,
                    disable=not progress,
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
                files={"table": f"results.{sweep.format}", "failures": "failures.csv", "parts": "parts/"},
            )
            write_json(out_dir / "sweep.json", record)
    return SweepResult(out_dir, table, failures, record)
