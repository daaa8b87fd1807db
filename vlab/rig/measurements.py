"""The rig's acquisition files: reading, writing, averaging repeats, checking a scene against a file.

No trace of the real rig survives (/work/shared/RIG_FACTS.md), so vlab defines the file format.
A measurement file is a CSV whose first lines are a header of ``# key: value`` comment lines, then
the column header, then the data::

    # vlab_measurement: 1
    # configuration: B
    # meniscus: none
    # level_N: 1.5
    # repeat: 1
    # units: volts
    # rate_Hz: 100.0
    # calibration_kPa_per_V: 0.9824, 0.9833, 0.9831, 0.9825
    # lvdt_mm_per_V: 0.1219
    # synthetic: true
    # description: ...
    t_s,P1_V,P2_V,P3_V,P4_V,V_V
    0.0,-0.0082397460937500,...

Header keys (:data:`HEADER_KEYS`; unknown or repeated keys are errors):

* ``vlab_measurement`` (required) -- the format version, 1;
* ``configuration`` (required) -- the experiment, A, B, C or D (001 Table 2);
* ``meniscus`` (required) -- the meniscus material of the configuration: none (B), PU15 (A),
  PU10 (C), PU20 (D); a mismatch with ``configuration`` is an error;
* ``level_N`` (required, > 0) -- the nominal main-load increment (0.75, 1.5, 2.25 N in the documents);
* ``repeat`` (integer >= 1) -- which repeat of the level; an averaged file has ``repeats``
  (a comma-separated list of the averaged repeats) and ``n_repeats`` instead; exactly one of
  ``repeat`` / ``repeats`` is required;
* ``units`` (required) -- ``volts`` (what the acquisition stores: columns
  ``t_s, P1_V, P2_V, P3_V, P4_V, V_V``) or ``engineering`` (``t_s`` and some or all of
  ``P1_kPa, ..., P4_kPa, V_mm``: a record from another acquisition may lack channels);
  ``F_N`` (the main-load increment, N) is optional in both; engineering files with ``repeats``
  may carry ``<column>_sd`` columns (the scatter over the repeats);
* ``rate_Hz`` (required, > 0) -- the sampling rate;
* ``calibration_kPa_per_V`` -- four gauge calibrations dp/dV of P1-P4, applied to volts files
  (default: the documents' Table E1, 0.9824, 0.9833, 0.9831, 0.9825); recorded only in
  engineering files;
* ``lvdt_mm_per_V`` -- the LVDT calibration, applied to volts files (default 0.1219, 001 App. E);
* ``synthetic`` (true / false) -- the data were made by a model, not measured; see the JSON
  sidecar of the same name;
* ``description`` -- free text on one line.

Data are in the engineering units of the project once read (P in kPa, V in mm, compression
positive, t = 0 at the start of the main load); a volts file is converted with its own
calibrations, P_i = c_i V_i and u = c_V V.  Every problem raises :class:`MeasurementFileError`
naming the file, the header key or the column and row, and what is allowed.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vlab.core.errors import MeasurementFileError
from vlab.io.config import MAX_CSV_BYTES, display_path, read_text_file
from vlab.io.folders import write_output_file
from vlab.rig.instruments import INSTRUMENTS, default_instruments

FORMAT_VERSION = 1
MEASUREMENT_SIGNATURE = b"# vlab_measurement:"  # how every file of this format begins
CONFIGURATIONS = ("A", "B", "C", "D")
MENISCI = ("none", "PU10", "PU15", "PU20")
CONFIGURATION_MENISCUS = {"A": "PU15", "B": "none", "C": "PU10", "D": "PU20"}  # 001 Table 2
UNITS = ("volts", "engineering")
FORCE_COLUMN = "F_N"


# The file's columns and calibrations follow the instrument registry (acquisition order); they
# are read when a file is read or written, so an instrument registered later is included.
def _gauges() -> tuple:
    return default_instruments().gauges


def gauge_names() -> tuple[str, ...]:
    """The gauges whose calibrations a volts file carries (``calibration_kPa_per_V``)."""
    return tuple(g.name for g in _gauges())


def table_e1_kPa_per_V() -> tuple[float, ...]:
    return tuple(g.kPa_per_V for g in _gauges())


def volts_columns() -> tuple[str, ...]:
    return ("t_s", *(i.voltage_column for i in INSTRUMENTS.values()))


def engineering_columns() -> tuple[str, ...]:
    return ("t_s", *(i.column for i in INSTRUMENTS.values()))


def value_columns() -> tuple[str, ...]:
    """The columns that may carry a ``<col>_sd`` in an averaged file."""
    return (*engineering_columns()[1:], FORCE_COLUMN)


SD_SUFFIX = "_sd"
REL_TOL = 1e-9  # level and rate comparisons
RATE_TOL = 1e-3  # the header's rate_Hz against the time column's median step (relative)

# key -> (required, description of what is allowed); the canonical order of a written header
HEADER_KEYS: dict[str, tuple[bool, str]] = {
    "vlab_measurement": (True, f"the format version, {FORMAT_VERSION}"),
    "configuration": (True, "one of " + ", ".join(CONFIGURATIONS)),
    "meniscus": (True, "one of " + ", ".join(MENISCI)),
    "level_N": (True, "a number > 0"),
    "repeat": (False, "an integer >= 1 (or 'repeats' in an averaged file)"),
    "repeats": (False, "a comma-separated list of integers >= 1 (averaged files)"),
    "n_repeats": (False, "the number of entries of 'repeats'"),
    "units": (True, "one of " + ", ".join(UNITS)),
    "rate_Hz": (True, "a number > 0"),
    "calibration_kPa_per_V": (False, "one number > 0 per gauge (P1-P4), comma-separated"),
    "lvdt_mm_per_V": (False, "a number > 0"),
    "synthetic": (False, "true or false"),
    "description": (False, "free text on one line"),
}
_ALLOWED_KEYS = ", ".join(HEADER_KEYS)
_HEADER_LINE = re.compile(r"^#\s*([A-Za-z_][A-Za-z0-9_]*)\s*:\s*(.*?)\s*$")
_INT = re.compile(r"^[+]?\d+$")


@dataclass(frozen=True, eq=False)
class Measurement:
    """One acquisition record (or the mean of repeats).

    ``meta`` the typed header (volts files get the calibration defaults filled in); ``data`` in
    engineering units: ``t_s, P1_kPa, ..., P4_kPa, V_mm`` [+ ``F_N``] [+ ``<col>_sd``]; ``path`` the
    file (None for an average, whose files are in ``sources``); ``raw`` the columns as stored in
    the file (the voltages of a volts file), None for an average.
    """

    meta: dict
    data: pd.DataFrame
    path: Path | None
    raw: pd.DataFrame | None = None
    sources: tuple[Path, ...] = field(default_factory=tuple)

    @property
    def label(self) -> str:
        """The file, or for an average the files it was made from."""
        if self.path is not None:
            return str(self.path)
        return "mean of " + " + ".join(str(p) for p in self.sources) if self.sources else "<measurement>"

    @property
    def configuration(self) -> str:
        return self.meta["configuration"]

    @property
    def level_N(self) -> float:
        return self.meta["level_N"]


# ----------------------------------------------------------------------------- header


def _fail(where: str, message: str) -> MeasurementFileError:
    return MeasurementFileError(f"{where}: {message}")


def _key_error(label: str, key: str, message: str) -> MeasurementFileError:
    return _fail(label, f"header key {key!r}: {message}; allowed: {HEADER_KEYS[key][1]}")


def _float(label: str, key: str, text: str, positive: bool = True) -> float:
    try:
        x = float(text)
    except ValueError:
        raise _key_error(label, key, f"not a number: {text!r}") from None
    if not math.isfinite(x) or (positive and x <= 0):
        raise _key_error(label, key, f"{text!r} is not allowed")
    return x


def _int(label: str, key: str, text: str) -> int:
    if not _INT.match(text) or int(text) < 1:
        raise _key_error(label, key, f"{text!r} is not allowed")
    return int(text)


def _parse_value(label: str, key: str, text: str) -> Any:
    if key == "vlab_measurement":
        if not _INT.match(text):
            raise _key_error(label, key, f"not an integer: {text!r}")
        if int(text) != FORMAT_VERSION:
            raise _key_error(
                label, key, f"version {int(text)} is not supported (this vlab reads version {FORMAT_VERSION})"
            )
        return int(text)
    if key in ("configuration", "meniscus", "units"):
        choices = {"configuration": CONFIGURATIONS, "meniscus": MENISCI, "units": UNITS}[key]
        if text not in choices:
            raise _key_error(label, key, f"{text!r} is not allowed")
        return text
    if key in ("level_N", "rate_Hz", "lvdt_mm_per_V"):
        return _float(label, key, text)
    if key in ("repeat", "n_repeats"):
        return _int(label, key, text)
    if key == "repeats":
        items = [s.strip() for s in text.split(",")]
        return [_int(label, key, s) for s in items]
    if key == "calibration_kPa_per_V":
        items = [s.strip() for s in text.split(",")]
        if len(items) != len(gauge_names()):
            raise _key_error(label, key, f"{len(items)} values given, {len(gauge_names())} needed")
        return [_float(label, key, s) for s in items]
    if key == "synthetic":
        if text.lower() not in ("true", "false"):
            raise _key_error(label, key, f"{text!r} is not allowed")
        return text.lower() == "true"
    return text  # description


def _check_meta(label: str, meta: dict) -> dict:
    """Cross-key rules of a parsed header; fills the volts calibrations' defaults."""
    for key, (required, allowed) in HEADER_KEYS.items():
        if required and key not in meta:
            raise _fail(
                label,
                f"missing header key {key!r} ({allowed}); a file starts with "
                f"'# key: value' lines, required: " + ", ".join(k for k, (r, _) in HEADER_KEYS.items() if r),
            )
    conf, men = meta["configuration"], meta["meniscus"]
    if CONFIGURATION_MENISCUS[conf] != men:
        raise _fail(
            label,
            f"header key 'meniscus': {men!r} does not match configuration {conf} "
            f"(allowed: " + ", ".join(f"{c} {m}" for c, m in CONFIGURATION_MENISCUS.items()) + ")",
        )
    if ("repeat" in meta) == ("repeats" in meta):
        raise _fail(
            label,
            "header key 'repeat': exactly one of 'repeat' (a single record) and 'repeats' "
            "(an average) is required",
        )
    if "n_repeats" in meta:
        if "repeats" not in meta:
            raise _key_error(label, "n_repeats", "given without 'repeats'")
        if meta["n_repeats"] != len(meta["repeats"]):
            raise _key_error(
                label,
                "n_repeats",
                f"{meta['n_repeats']} does not match the {len(meta['repeats'])} entries of 'repeats'",
            )
    if "repeats" in meta and len(set(meta["repeats"])) != len(meta["repeats"]):
        raise _key_error(label, "repeats", f"repeated entries in {meta['repeats']}")
    if meta["units"] == "volts":
        meta.setdefault("calibration_kPa_per_V", list(table_e1_kPa_per_V()))
        meta.setdefault("lvdt_mm_per_V", default_instruments().lvdt.mm_per_V)
    return meta


# ----------------------------------------------------------------------------- reading


def _columns_allowed(meta: dict) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(required, optional) columns of a file with this header."""
    if meta["units"] == "volts":
        return volts_columns(), (FORCE_COLUMN,)
    optional: tuple[str, ...] = (*engineering_columns()[1:], FORCE_COLUMN)
    if "repeats" in meta:
        optional += tuple(c + SD_SUFFIX for c in value_columns())
    return ("t_s",), optional


def _parse(text: str, label: str) -> tuple[dict, pd.DataFrame]:
    """Header and the file's columns (as stored) of a measurement file's text."""
    lines = text.splitlines()
    meta: dict[str, Any] = {}
    i = 0
    while i < len(lines) and (lines[i].lstrip().startswith("#") or not lines[i].strip()):
        line = lines[i].strip()
        i += 1
        if not line:
            continue
        m = _HEADER_LINE.match(line)
        if not m:
            raise _fail(label, f"line {i}: expected a header line '# key: value' (keys: {_ALLOWED_KEYS})")
        key, value = m.group(1), m.group(2)
        if key not in HEADER_KEYS:
            raise _fail(label, f"line {i}: unknown header key {key!r}; allowed: {_ALLOWED_KEYS}")
        if key in meta:
            raise _fail(label, f"line {i}: header key {key!r} given twice")
        meta[key] = _parse_value(label, key, value)
    if not meta:
        raise _fail(
            label, f"no header: a measurement file starts with '# key: value' lines (keys: {_ALLOWED_KEYS})"
        )
    meta = _check_meta(label, meta)
    if i >= len(lines):
        raise _fail(label, "no column header after the '#' header lines")
    header_line = i + 1
    header = [h.strip() for h in next(csv.reader([lines[i]]))]
    required, optional = _columns_allowed(meta)
    allowed = required + optional
    for c in header:
        if c not in allowed:
            raise _fail(
                label,
                f"line {header_line}: unknown column {c!r} for units = {meta['units']}; "
                f"allowed: {', '.join(allowed)}",
            )
    dup = sorted({c for c in header if header.count(c) > 1})
    if dup:
        raise _fail(label, f"line {header_line}: column {dup[0]!r} given twice")
    missing = [c for c in required if c not in header]
    channels = engineering_columns()[1:]
    if meta["units"] == "engineering" and not missing and not any(c in header for c in channels):
        raise _fail(
            label,
            f"line {header_line}: no channel column (units = engineering needs t_s and some of "
            f"{', '.join(channels)}; found {', '.join(header)})",
        )
    if missing:
        raise _fail(
            label,
            f"missing column {', '.join(repr(c) for c in missing)} (units = "
            f"{meta['units']} needs {', '.join(required)}; found {', '.join(header)})",
        )
    rows = [(n, line) for n, line in enumerate(lines[i + 1 :], start=header_line + 1) if line.strip()]
    if len(rows) < 2:
        raise _fail(label, f"needs at least 2 data rows, found {len(rows)}")
    values = np.empty((len(rows), len(header)))
    for r, (n, line) in enumerate(rows, start=1):
        fields = line.split(",")
        if len(fields) != len(header):
            raise _fail(
                label, f"row {r} (line {n}): {len(fields)} fields, the column header has {len(header)}"
            )
        for j, s in enumerate(fields):
            try:
                x = float(s)
            except ValueError:
                raise _fail(
                    label,
                    f"column {header[j]}, row {r} (line {n}): not a number: {s.strip()!r} "
                    "(allowed: finite numbers)",
                ) from None
            if not math.isfinite(x):
                raise _fail(
                    label,
                    f"column {header[j]}, row {r} (line {n}): non-finite value {s.strip()!r} "
                    "(allowed: finite numbers)",
                )
            values[r - 1, j] = x
    raw = pd.DataFrame(values, columns=header)
    t = raw["t_s"].to_numpy()
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        r = int(bad[0]) + 2
        raise _fail(
            label,
            f"column t_s, row {r} (line {rows[r - 1][0]}): time not strictly increasing "
            f"({t[r - 1]!r} after {t[r - 2]!r})",
        )
    step = float(np.median(np.diff(t)))
    if abs(step * meta["rate_Hz"] - 1.0) > RATE_TOL:
        raise _fail(
            label,
            f"header key 'rate_Hz': {meta['rate_Hz']!r} Hz does not match the time column t_s (its "
            f"median step is {step:.6g} s, {1.0 / step:.6g} Hz); allowed: the time column's rate, "
            f"within {100 * RATE_TOL:g} %",
        )
    for c in header:
        if c.endswith(SD_SUFFIX):
            neg = np.flatnonzero(raw[c].to_numpy() < 0)
            if neg.size:
                r = int(neg[0]) + 1
                raise _fail(
                    label,
                    f"column {c}, row {r} (line {rows[r - 1][0]}): negative standard "
                    "deviation (allowed: >= 0)",
                )
    order = [c for c in allowed if c in header]
    return meta, raw[order]


def _engineering(meta: dict, raw: pd.DataFrame) -> pd.DataFrame:
    """The data in engineering units, columns in the canonical order."""
    if meta["units"] == "engineering":
        data = raw.copy()
    else:
        cal = meta["calibration_kPa_per_V"]
        data = pd.DataFrame(
            {
                "t_s": raw["t_s"],
                "V_mm": meta["lvdt_mm_per_V"] * raw["V_V"],
                **{f"{c}_kPa": cal[i] * raw[f"{c}_V"] for i, c in enumerate(gauge_names())},
            }
        )
        if FORCE_COLUMN in raw:
            data[FORCE_COLUMN] = raw[FORCE_COLUMN]
    order = [*engineering_columns(), FORCE_COLUMN, *(c + SD_SUFFIX for c in value_columns())]
    return data[[c for c in order if c in data.columns]].reset_index(drop=True)


def read_measurement(path: str | Path) -> Measurement:
    """Read a measurement file (module docstring for the format); volts are converted with the
    file's own calibrations.  Raises :class:`MeasurementFileError` naming the file and the place;
    a file that is not a regular text file of at most :data:`vlab.io.config.MAX_CSV_BYTES` bytes
    is refused before it is read."""
    path = Path(path)
    label = display_path(path)
    text = read_text_file(
        path, MAX_CSV_BYTES, "measurement file (CSV)", lambda problem: _fail(label, problem)
    )
    meta, raw = _parse(text, str(path))
    return Measurement(meta, _engineering(meta, raw), path, raw)


# ----------------------------------------------------------------------------- writing


def _format_value(key: str, value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return ", ".join(_format_value(key, v) for v in value)
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    text = str(value)
    if "\n" in text or "\r" in text:
        raise MeasurementFileError(f"header key {key!r}: must be one line")
    return text


def format_measurement(meta: dict, data: pd.DataFrame) -> str:
    """The text of a measurement file (the header in canonical order; numbers as Python's shortest
    repr, which reads back to the identical float)."""
    unknown = [k for k in meta if k not in HEADER_KEYS]
    if unknown:
        raise MeasurementFileError(f"unknown header key {unknown[0]!r}; allowed: {_ALLOWED_KEYS}")
    meta = dict(meta)
    if meta.get("units") == "volts":
        meta.setdefault("calibration_kPa_per_V", list(table_e1_kPa_per_V()))
        meta.setdefault("lvdt_mm_per_V", default_instruments().lvdt.mm_per_V)
    lines = [f"# {k}: {_format_value(k, meta[k])}" for k in HEADER_KEYS if k in meta]
    if not isinstance(data, pd.DataFrame):
        raise MeasurementFileError(f"data must be a pandas DataFrame, got {type(data).__name__}")
    cols = [str(c) for c in data.columns]
    lines.append(",".join(cols))
    try:
        arr = data.to_numpy(dtype=float)
    except (TypeError, ValueError):
        raise MeasurementFileError("data: every column must be numeric") from None
    lines.extend(",".join(map(repr, row)) for row in arr.tolist())
    return "\n".join(lines) + "\n"


def write_measurement(path: str | Path, meta: dict, data: pd.DataFrame) -> Path:
    """Write a measurement file atomically (temporary file beside it, then renamed), making
    missing parent folders.

    ``data`` holds the columns of the file's ``units`` (volts: ``t_s, P1_V .. P4_V, V_V`` [+ F_N];
    engineering: ``t_s, P1_kPa .. P4_kPa, V_mm`` [+ F_N] [+ ``_sd`` columns with ``repeats``]).
    The text is checked with the reader's rules before anything is written, so every file written
    reads back, to the identical floats.
    """
    path = Path(path)
    text = format_measurement(meta, data)
    _parse(text, str(path))  # the reader's checks; raises MeasurementFileError naming the file
    return write_output_file(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))  # makes parents


__all__ = [
    "CONFIGURATIONS",
    "CONFIGURATION_MENISCUS",
    "HEADER_KEYS",
    "MENISCI",
    "MEASUREMENT_SIGNATURE",
    "Measurement",
    "MeasurementFileError",
    "format_measurement",
    "read_measurement",
    "write_measurement",
]
