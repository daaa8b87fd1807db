"""Your own traces in: a plain CSV from another acquisition read as a vlab measurement.

A plain CSV has one header row of column names, then numbers; lines starting with ``#`` are
skipped.  Which column is which channel, and in which unit, is declared:

* ``columns`` maps vlab's names to the file's: ``{"t": "time", "P1": "p1", "V": "lvdt"}`` (on the
  command line ``t=time,P1=p1,V=lvdt``).  Keys are ``t`` / ``t_s``, a gauge ``P1`` .. ``P4`` (or
  ``P1_kPa`` ..) and ``V`` (or ``V_mm``); without a mapping the file's columns are vlab's names
  (``t_s``, ``P1_kPa`` .. ``P4_kPa``, ``V_mm``).  The time and at least one channel are needed;
  the others may be missing (the fit then uses the channels the file has).
* ``units`` gives the file's units: ``{"t": "ms", "P": "Pa", "V": "um"}`` (``t=ms,P=Pa,V=um``), or
  positionally pressure, travel[, time] (``kPa,mm``); default kPa, mm, s.  Allowed:
  :data:`PRESSURE_UNITS`, :data:`LENGTH_UNITS`, :data:`TIME_UNITS`.
* ``t0_s`` (in the file's time unit converted to s) is subtracted from the time column: vlab's
  records start at the main load (t = 0); earlier rows are dropped.
* The record is resampled (linear interpolation) onto a uniform grid at ``rate_Hz`` (default: the
  file's own rate, the inverse of its median time step), so an uneven or jittered time column is
  accepted; the measurement says so in its description.

Traces are compression positive (pore pressure rises, the indenter travels down).  The result is
labelled as measured data (``synthetic: false``).  Every problem raises
:class:`~vlab.core.errors.MeasurementFileError` naming the file, the key or column and what is
allowed.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from vlab.core.errors import MeasurementFileError
from vlab.io.config import MAX_CSV_BYTES, display_path, read_text_file
from vlab.rig.measurements import (
    CONFIGURATION_MENISCUS,
    CONFIGURATIONS,
    FORMAT_VERSION,
    Measurement,
    engineering_columns,
    write_measurement,
)

PRESSURE_UNITS = {"kPa": 1.0, "Pa": 1e-3, "MPa": 1e3, "mbar": 0.1, "bar": 100.0, "psi": 6.894757293168361}
LENGTH_UNITS = {"mm": 1.0, "um": 1e-3, "m": 1e3, "cm": 10.0, "in": 25.4}
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "min": 60.0}
MAX_LEVEL_N = 4.0  # the rig's ADC clips above 4 N (as vlab synthesize)
MAX_RATE_HZ = 1e5
MIN_ROWS = 2


def _channels() -> dict[str, str]:
    """Accepted mapping keys -> vlab column: ``t``/``t_s``, ``P1``/``P1_kPa``, ``V``/``V_mm``."""
    out = {"t": "t_s", "t_s": "t_s"}
    for col in engineering_columns()[1:]:
        out[col] = col
        out[col.split("_")[0]] = col
    return out


def _fail(label: str, message: str) -> MeasurementFileError:
    return MeasurementFileError(f"{label}: {message}")


def parse_pairs(text: str, what: str) -> dict[str, str]:
    """``a=b,c=d`` as a dict (a command-line ``--columns`` or ``--units``); a list without ``=``
    (units only) is returned as positional keys ``0``, ``1``, ..."""
    out: dict[str, str] = {}
    items = [s.strip() for s in text.split(",") if s.strip()]
    for i, item in enumerate(items):
        key, eq, value = item.partition("=")
        if not eq:
            out[str(i)] = key
        elif not key.strip() or not value.strip():
            raise MeasurementFileError(f"{what}: {item!r} is not allowed; expected KEY=VALUE")
        elif key.strip() in out:
            raise MeasurementFileError(f"{what}: {key.strip()!r} is given twice; give each key once")
        else:
            out[key.strip()] = value.strip()
    return out


def _column_map(label: str, columns: Mapping[str, str] | None) -> dict[str, str]:
    """vlab column -> the file's column."""
    names = _channels()
    if not columns:
        return {c: c for c in engineering_columns()}
    out = {}
    for key, file_col in columns.items():
        if key not in names:
            raise _fail(label, f"columns: unknown key {key!r}; allowed: {', '.join(names)}")
        if names[key] in out:
            raise _fail(label, f"columns: {key!r} maps {names[key]} a second time; map each vlab name once")
        if str(file_col) in out.values():
            raise _fail(label, f"columns: the file column {file_col!r} is mapped twice; map each column once")
        out[names[key]] = str(file_col)
    if "t_s" not in out:
        raise _fail(label, "columns: no time column given; allowed: t=<file column> (or t_s=...)")
    return out


_UNIT_KIND = {"t": "t", "t_s": "t", "P": "P", "V": "V", "V_mm": "V"}


def _unit_scales(label: str, units: Mapping[str, str] | None) -> tuple[dict[str, float], dict[str, str]]:
    """(scale of each kind 't', 'P', 'V' to vlab's s, kPa, mm; the units' names)."""
    tables = {"P": PRESSURE_UNITS, "V": LENGTH_UNITS, "t": TIME_UNITS}
    chosen = {"P": "kPa", "V": "mm", "t": "s"}
    for key, unit in (units or {}).items():
        kind = ("P", "V", "t")[int(key)] if key.isdigit() and int(key) < 3 else _UNIT_KIND.get(key)
        if kind is None:
            raise _fail(label, f"units: unknown key {key!r}; allowed: t, P, V (or pressure,travel[,time])")
        if unit not in tables[kind]:
            raise _fail(label, f"units: {unit!r} is not a unit of {kind}; allowed: {', '.join(tables[kind])}")
        chosen[kind] = unit
    return {k: tables[k][u] for k, u in chosen.items()}, chosen


def _read_table(label: str, text: str) -> tuple[list[str], np.ndarray]:
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise _fail(label, "no column header: expected a first row of column names")
    header = [h.strip() for h in next(csv.reader([lines[0]]))]
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise _fail(label, f"column {dup[0]!r} given twice")
    rows = list(csv.reader(io.StringIO("\n".join(lines[1:]))))
    if len(rows) < MIN_ROWS:
        raise _fail(label, f"needs at least {MIN_ROWS} data rows, found {len(rows)}")
    values = np.empty((len(rows), len(header)))
    for r, fields in enumerate(rows, start=1):
        if len(fields) != len(header):
            raise _fail(label, f"row {r}: {len(fields)} fields, the column header has {len(header)}")
        for j, s in enumerate(fields):
            try:
                x = float(s)
            except ValueError:
                x = math.nan
            if not math.isfinite(x):
                raise _fail(
                    label, f"column {header[j]!r}, row {r}: {s.strip()!r} is not allowed (finite numbers)"
                )
            values[r - 1, j] = x
    return header, values


def _check_number(label: str, key: str, value: float, lo: float, hi: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and lo < v <= hi):
        raise _fail(label, f"{key}: {value!r} is not allowed; expected a number in ({lo:g}, {hi:g}]")
    return v


def read_plain_csv(
    path: str | Path,
    *,
    configuration: str,
    level_N: float,
    columns: Mapping[str, str] | None = None,
    units: Mapping[str, str] | None = None,
    rate_Hz: float | None = None,
    t0_s: float = 0.0,
    repeat: int = 1,
    description: str = "",
) -> Measurement:
    """Read a plain CSV from another acquisition as a vlab measurement (module docstring).

    Parameters
    ----------
    path : str or Path
        The CSV file (at most 64 MiB of UTF-8 text).
    configuration : {"A", "B", "C", "D"}
        The experiment (001 Table 2); it sets the meniscus.
    level_N : float
        The nominal main-load increment, N, in (0, 4].
    columns, units : mapping, optional
        Which file column is which channel, and the file's units.
    rate_Hz : float, optional
        The rate of the uniform grid the record is resampled onto (default: the file's own).
    t0_s : float
        The time of the start of the main load in the file, s; subtracted.
    repeat : int
        Which repeat of the level the record is.
    description : str
        Free text kept in the header.

    Returns
    -------
    Measurement
        Engineering units (``t_s``, ``P*_kPa``, ``V_mm``), ``synthetic: false``, ``path`` the file.
    """
    path = Path(path)
    label = display_path(path)
    if configuration not in CONFIGURATIONS:
        raise _fail(
            label, f"configuration: {configuration!r} is not allowed; allowed: {', '.join(CONFIGURATIONS)}"
        )
    level = _check_number(label, "level_N", level_N, 0.0, MAX_LEVEL_N)
    if not (isinstance(repeat, int) and 1 <= repeat <= 999):
        raise _fail(label, f"repeat: {repeat!r} is not allowed; expected an integer in [1, 999]")
    cmap = _column_map(label, columns)
    scales, names = _unit_scales(label, units)
    text = read_text_file(path, MAX_CSV_BYTES, "CSV file", lambda problem: _fail(label, problem))
    header, values = _read_table(label, text)
    missing = [f for f in cmap.values() if f not in header]
    if missing and columns:
        raise _fail(
            label,
            f"column {missing[0]!r} (columns: {_key_of(cmap, missing[0])}) not in the file; "
            f"it has: {', '.join(header)}",
        )
    cmap = {k: f for k, f in cmap.items() if f in header}
    if "t_s" not in cmap:
        raise _fail(label, f"no time column 't_s'; give columns t=<name> (the file has: {', '.join(header)})")
    chans = [c for c in engineering_columns()[1:] if c in cmap]
    if not chans:
        allowed = ", ".join(engineering_columns()[1:])
        raise _fail(
            label,
            f"no channel column; expected some of {allowed} (or a columns mapping), "
            f"found: {', '.join(header)}",
        )
    col = {h: j for j, h in enumerate(header)}
    t = values[:, col[cmap["t_s"]]] * scales["t"] - float(t0_s)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        r = int(bad[0]) + 2
        raise _fail(label, f"column {cmap['t_s']!r}, row {r}: time not strictly increasing")
    keep = t >= -1e-9 * max(1.0, abs(t[-1]))
    if keep.sum() < MIN_ROWS:
        raise _fail(
            label,
            f"t0_s: {t0_s!r} leaves fewer than {MIN_ROWS} rows; allowed: a time before the record's end",
        )
    own_rate = float(f"{1.0 / float(np.median(np.diff(t[keep]))):.9g}")  # 1000, not 999.9999999999991
    rate = own_rate if rate_Hz is None else _check_number(label, "rate_Hz", rate_Hz, 0.0, MAX_RATE_HZ)
    if rate > MAX_RATE_HZ:
        raise _fail(
            label,
            f"rate_Hz: the file's rate {rate:.6g} Hz is more than {MAX_RATE_HZ:g} Hz; give a lower rate_Hz",
        )
    tk = t[keep]
    start = max(0.0, float(tk[0]))
    n = int(math.floor((tk[-1] - start) * rate * (1 + 1e-12))) + 1
    if n < MIN_ROWS:
        raise _fail(label, f"rate_Hz: {rate:g} Hz gives fewer than {MIN_ROWS} samples over the record")
    grid = start + np.arange(n) / rate
    data = {"t_s": grid}
    for c in chans:
        scale = scales["V"] if c == "V_mm" else scales["P"]
        data[c] = np.interp(grid, tk, values[keep, col[cmap[c]]] * scale)
    how = (
        f"imported from {label} (columns {', '.join(f'{k}={v}' for k, v in cmap.items())}; units "
        f"{names['P']}, {names['V']}, {names['t']}; t0 = {float(t0_s):g} s; {own_rate:.6g} Hz resampled "
        f"to {rate:.6g} Hz by linear interpolation)"
    )
    meta = {
        "vlab_measurement": FORMAT_VERSION,
        "configuration": configuration,
        "meniscus": CONFIGURATION_MENISCUS[configuration],
        "level_N": level,
        "repeat": repeat,
        "units": "engineering",
        "rate_Hz": rate,
        "synthetic": False,
        "description": f"{description.strip()}; {how}" if description.strip() else how,
    }
    return Measurement(meta, pd.DataFrame(data), path, None)


def _key_of(cmap: dict[str, str], file_col: str) -> str:
    return next(k for k, v in cmap.items() if v == file_col)


def import_csv(path: str | Path, out: str | Path, **kwargs) -> Measurement:
    """Read a plain CSV (:func:`read_plain_csv`, same keywords) and write it in vlab's measurement
    format to ``out`` (atomically); return the measurement as written."""
    m = read_plain_csv(path, **kwargs)
    write_measurement(out, m.meta, m.data)
    return Measurement(m.meta, m.data, Path(out), m.data)
