"""Reading what a run, a study or a sweep wrote into its folder, for the report pages.

:func:`read_run` reads a run folder (``run.json``, ``traces.csv``, optional ``measured.csv`` and
``contact.csv``) into a :class:`RunFolder`; :func:`read_study` a study folder (``study.json``,
``calibration_traces.csv``, ``predictions.csv``, ``prediction_traces.csv``, optional
``convergence.json`` and ``meniscus_study/results.csv``) into a :class:`StudyFolder`;
:func:`read_sweep_folder` a ``vlab sweep`` folder (``sweep.json``, ``results.csv`` or
``results.parquet``, ``failures.csv``, ``parts/``) into a :class:`SweepFolder`.  (The
in-memory result of a scene run is :class:`vlab.scenes.common.RunResult`; these are what its
folder holds.)  A folder that is not one of them, a folder whose files do not match the list in
its record (a file missing, changed, half-written or left from another run:
:func:`vlab.io.output.verify_folder`; the study's ``meniscus_study`` against its ``sweep.json``),
or a file that cannot be read, is a :class:`~vlab.core.errors.ConfigError` naming the folder.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vlab.core.errors import ConfigError
from vlab.io.config import display_path
from vlab.io.folders import read_record, verify_folder
from vlab.rig import TRACE_CHANNELS

CONFIG_ORDER = ("B", "A", "C", "D")  # the study's configurations in the documents' order


@dataclass(frozen=True)
class StudyFolder:
    """What a study folder holds (tables may be missing: the pages say so)."""

    folder: Path
    record: dict
    calibration_traces: pd.DataFrame | None
    predictions: pd.DataFrame | None
    prediction_traces: pd.DataFrame | None
    convergence: dict | list | None
    sweep: pd.DataFrame | None


@dataclass(frozen=True)
class RunFolder:
    """What a run folder holds (``measured`` and ``contact`` may be missing)."""

    folder: Path
    record: dict
    traces: pd.DataFrame
    measured: pd.DataFrame | None
    contact: pd.DataFrame | None


@dataclass(frozen=True)
class SweepFolder:
    """What a sweep folder holds: its record, the results table (one row per successful run and
    output time) and the failures table (one row per failed run), both checked."""

    folder: Path
    record: dict
    table: pd.DataFrame
    failures: pd.DataFrame
    table_name: str  # results.csv or results.parquet

    @property
    def sweep(self) -> dict:
        """The resolved sweep file (``sweep.json``'s ``sweep``)."""
        return self.record["sweep"]

    @property
    def paths(self) -> list[str]:
        """The varied dotted paths, in the sweep file's order."""
        return list(self.sweep["parameters"])

    @property
    def trace_columns(self) -> list[str]:
        """The table's columns of the runs' traces (not run_id, a varied path or t_s)."""
        skip = {"run_id", "t_s", *self.paths}
        return [c for c in self.table.columns if c not in skip]


def folder_error(folder: Path, message: str) -> ConfigError:
    """The one-line error of a folder the report cannot use: ``<folder>: <message>``."""
    return ConfigError(display_path(folder), "", message)


def _json(path: Path, folder: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise folder_error(folder, f"{path.name} cannot be read as JSON ({exc})") from None


def _record(folder: Path, name: str, required_key: str, what: str) -> dict:
    """A folder's record, checked (its kind, then every file against its list)."""
    rec = read_record(folder, name)
    if required_key not in rec:
        raise folder_error(folder, f"{name} has no {required_key!r}: not a vlab {what} record")
    return verify_folder(folder, name, rec)


def _csv(path: Path, folder: Path, required: bool = False) -> pd.DataFrame | None:
    if not path.is_file():
        if required:
            raise folder_error(folder, f"{path.name} is missing")
        return None
    try:
        return pd.read_csv(path, comment="#")  # a virtual acquisition's first line: its notice
    except (OSError, ValueError) as exc:
        raise folder_error(folder, f"{path.name} cannot be read as CSV ({exc})") from None


def source_kind(folder: Path | str) -> str:
    """``"study"`` (a ``study.json``), ``"characterisation"`` (a ``characterisation.json``, what
    ``vlab characterise`` writes), ``"calibration"`` (a ``calibration.json``, what ``vlab
    calibrate`` writes), ``"sweep"`` (a ``sweep.json``, what ``vlab sweep`` writes) or ``"run"``
    (a ``run.json``); anything else is a ConfigError naming the folder."""
    folder = Path(folder)
    kinds = "a run, calibration, study, sweep or characterisation folder (run.json, sweep.json, ...)"
    if not folder.is_dir():
        raise folder_error(folder, f"not a folder; expected {kinds}")
    for kind, record in SOURCE_RECORDS.items():
        if (folder / record).is_file():
            return kind
    raise folder_error(folder, f"none of {', '.join(SOURCE_RECORDS.values())}: expected {kinds}")


# the record that makes a folder a report source, by kind, in the order they are looked for (a
# study folder holds calibration.json too)
SOURCE_RECORDS = {
    "study": "study.json",
    "characterisation": "characterisation.json",
    "calibration": "calibration.json",
    "sweep": "sweep.json",  # a study's nested meniscus_study/ is a sweep, the study is not
    "run": "run.json",
}


def read_calibration(folder: Path | str) -> StudyFolder:
    """A ``vlab calibrate`` folder as the calibration part of a study folder (no predictions)."""
    folder = Path(folder)
    rec = _record(folder, "calibration.json", "values", "calibration")
    traces = _csv(folder / "calibration_traces.csv", folder, required=True)
    return StudyFolder(folder, {"calibration": rec}, traces, None, None, None, None)


def read_study(folder: Path | str) -> StudyFolder:
    folder = Path(folder)
    rec = _record(folder, "study.json", "calibration", "study")
    conv = _json(folder / "convergence.json", folder) if (folder / "convergence.json").is_file() else None
    sweep = None
    nested = folder / "meniscus_study"
    if nested.is_dir():
        from vlab.workflows.sweep import read_sweep, read_table

        srec = read_sweep(nested)
        table = nested / srec.get("outputs", {}).get("table", "results.csv")
        if table.is_file():
            sweep = read_table(table)
    return StudyFolder(
        folder,
        rec,
        _csv(folder / "calibration_traces.csv", folder),
        _csv(folder / "predictions.csv", folder),
        _csv(folder / "prediction_traces.csv", folder),
        conv,
        sweep,
    )


def _numbers(
    df: pd.DataFrame | None,
    name: str,
    folder: Path,
    required: tuple[str, ...] = ("t_s",),
    columns: Sequence[str] | None = None,
    what: str = "run",
):
    """``df`` (a table of numbers, as vlab writes it) checked: the ``required`` columns, every
    column (or those of ``columns``) numeric and finite; a folder edited by hand and sealed again
    fails here, not in a page."""
    if df is None:
        return None
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise folder_error(folder, f"{name} has no column {missing[0]!r}: not a vlab table of this {what}")
    for c in df.columns if columns is None else columns:
        bad = ~np.isfinite(pd.to_numeric(df[c], errors="coerce").to_numpy(float))  # text: NaN
        if bad.any():
            row = int(bad.argmax()) + 1
            raise folder_error(
                folder, f"{name}: column {c!r} holds a non-numeric or non-finite value (row {row})"
            )
    return df


def read_run(folder: Path | str) -> RunFolder:
    folder = Path(folder)
    rec = _record(folder, "run.json", "config", "run")
    rig = (rec.get("config") or {}).get("kind") == "indentation_rig"
    return RunFolder(
        folder,
        rec,
        _numbers(
            _csv(folder / "traces.csv", folder, required=True),
            "traces.csv",
            folder,
            ("t_s", *TRACE_CHANNELS) if rig else ("t_s",),
        ),
        _numbers(_csv(folder / "measured.csv", folder), "measured.csv", folder),
        _numbers(_csv(folder / "contact.csv", folder), "contact.csv", folder),
    )


def read_sweep_folder(folder: Path | str) -> SweepFolder:
    """A ``vlab sweep`` folder: ``sweep.json`` checked against the folder's files
    (:func:`vlab.workflows.sweep.read_sweep`), then its two tables: the results (run_id, the
    varied paths, t_s and the trace columns, numeric and finite) and the failures (run_id, the
    varied paths, error)."""
    from vlab.workflows.sweep import read_sweep, read_table

    folder = Path(folder)
    rec = read_sweep(folder)
    sweep = rec.get("sweep")
    params = sweep.get("parameters") if isinstance(sweep, dict) else None
    if not isinstance(params, dict) or not params or not all(isinstance(v, dict) for v in params.values()):
        raise folder_error(folder, "sweep.json has no 'sweep' with its 'parameters': not a vlab sweep record")
    paths = list(sweep["parameters"])
    outputs = rec.get("outputs") or {}
    files = rec.get("files") or {}

    def table(name: str) -> pd.DataFrame:
        if name not in files:
            raise folder_error(folder, f"{name}, the sweep's table, is not listed in sweep.json")
        try:
            return read_table(folder / name)
        except (OSError, ValueError, ImportError) as exc:  # ImportError: parquet without pyarrow
            raise folder_error(folder, f"{name} cannot be read ({type(exc).__name__}: {exc})") from None

    name = outputs.get("table", "results.csv")
    results = table(name)
    numeric = [p for p, spec in sweep["parameters"].items() if _numeric_parameter(spec)]
    trace = [c for c in results.columns if c not in ("run_id", "t_s", *paths)]
    _numbers(results, name, folder, ("run_id", *paths, "t_s"), ("t_s", *numeric, *trace), "sweep")
    failures = table(outputs.get("failures", "failures.csv"))
    _numbers(failures, "failures.csv", folder, ("run_id", *paths, "error"), numeric, "sweep")
    for df, label in ((results, name), (failures, "failures.csv")):
        missing = (df["run_id"].isna() | df[paths].isna().any(axis=1)).to_numpy(bool)
        if missing.any():
            row = int(missing.argmax()) + 1
            raise folder_error(folder, f"{label}: a run without its run_id or a varied value (row {row})")
    return SweepFolder(folder, rec, results, failures, name)


def _numeric_parameter(spec) -> bool:
    """A varied path whose values are numbers: a distribution, or a grid of numbers only."""
    if not isinstance(spec, dict):
        return False
    if "distribution" in spec:
        return True
    values = spec.get("values") or []
    return bool(values) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def ordered(names) -> list[str]:
    """Configuration names in :data:`CONFIG_ORDER`, then any others sorted."""
    names = list(names)
    return [n for n in CONFIG_ORDER if n in names] + sorted(n for n in names if n not in CONFIG_ORDER)


__all__ = [
    "CONFIG_ORDER",
    "RunFolder",
    "StudyFolder",
    "SweepFolder",
    "folder_error",
    "read_calibration",
    "ordered",
    "read_run",
    "read_study",
    "read_sweep_folder",
    "source_kind",
]
