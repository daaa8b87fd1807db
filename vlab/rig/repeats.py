"""Repeats of one level averaged, and a rig scene checked against a measurement file."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from vlab.core.errors import ConfigError, MeasurementFileError
from vlab.rig.measurements import (
    FORCE_COLUMN,
    FORMAT_VERSION,
    REL_TOL,
    SD_SUFFIX,
    Measurement,
    engineering_columns,
)


def _same(a: float, b: float) -> bool:
    return abs(a - b) <= REL_TOL * max(abs(a), abs(b))


def average_repeats(measurements: Sequence[Measurement]) -> Measurement:
    """The mean of repeats of one level (001 §2.5: the lab averaged them), with the scatter kept.

    All must have the same configuration and level.  If their sample times differ, every record
    is interpolated (linearly) onto the first one's times inside the intersection of their time
    ranges.  Returns engineering data with the mean columns and ``<col>_sd``, the sample standard
    deviation over the repeats (0 for a single record); meta ``repeats`` (the repeat numbers) and
    ``n_repeats``; ``synthetic`` is true if any input says so.
    """
    ms = list(measurements)
    if not ms:
        raise MeasurementFileError("average_repeats: no measurements given")
    first = ms[0]
    for m in ms:
        if "repeats" in m.meta:
            raise MeasurementFileError(
                f"{m.label}: header key 'repeats': already an average of repeats "
                "(average the single records instead)"
            )
    for m in ms[1:]:
        if m.meta["configuration"] != first.meta["configuration"]:
            raise MeasurementFileError(
                f"{m.label}: header key 'configuration': "
                f"{m.meta['configuration']!r} differs from {first.label} "
                f"({first.meta['configuration']!r}); only repeats of one "
                "configuration and level can be averaged"
            )
        if not _same(m.meta["level_N"], first.meta["level_N"]):
            raise MeasurementFileError(
                f"{m.label}: header key 'level_N': {m.meta['level_N']!r} differs "
                f"from {first.label} ({first.meta['level_N']!r}); only repeats of one "
                "configuration and level can be averaged"
            )
    reps = [m.meta["repeat"] for m in ms]
    if len(set(reps)) != len(reps):
        given = ", ".join(f"{m.label}: {r}" for m, r in zip(ms, reps))
        raise MeasurementFileError(
            f"average_repeats: header key 'repeat': the same repeat given twice ({given})"
        )
    cols = [c for c in (*engineering_columns()[1:], FORCE_COLUMN) if all(c in m.data for m in ms)]
    t0 = first.data["t_s"].to_numpy()
    same_times = all(np.array_equal(m.data["t_s"].to_numpy(), t0) for m in ms)
    if same_times:
        t = t0
        stack = np.stack([m.data[cols].to_numpy(dtype=float) for m in ms])
    else:
        lo = max(float(m.data["t_s"].iloc[0]) for m in ms)
        hi = min(float(m.data["t_s"].iloc[-1]) for m in ms)
        eps = 1e-9 * max(1.0, abs(hi))
        t = t0[(t0 >= lo - eps) & (t0 <= hi + eps)]
        if t.size < 2:
            names = ", ".join(m.label for m in ms)
            raise MeasurementFileError(
                f"average_repeats: the time ranges of {names} overlap on fewer "
                f"than 2 samples of {first.label}"
            )
        stack = np.stack(
            [
                np.column_stack([np.interp(t, m.data["t_s"].to_numpy(), m.data[c].to_numpy()) for c in cols])
                for m in ms
            ]
        )
    mean = stack.mean(axis=0)
    sd = stack.std(axis=0, ddof=1) if len(ms) > 1 else np.zeros_like(mean)
    data = pd.DataFrame(
        {
            "t_s": t,
            **{c: mean[:, j] for j, c in enumerate(cols)},
            **{c + SD_SUFFIX: sd[:, j] for j, c in enumerate(cols)},
        }
    )
    meta = {
        "vlab_measurement": FORMAT_VERSION,
        "configuration": first.meta["configuration"],
        "meniscus": first.meta["meniscus"],
        "level_N": first.meta["level_N"],
        "repeats": reps,
        "n_repeats": len(ms),
        "units": "engineering",
        "rate_Hz": first.meta["rate_Hz"],
    }
    if any("synthetic" in m.meta for m in ms):
        meta["synthetic"] = any(m.meta.get("synthetic", False) for m in ms)
    how = "" if same_times else ", interpolated onto the first file's times"
    meta["description"] = f"mean of {len(ms)} repeat(s) {', '.join(map(str, reps))}{how}: " + "; ".join(
        m.label for m in ms
    )
    sources = tuple(p for m in ms for p in ((m.path,) if m.path is not None else m.sources))
    return Measurement(meta, data, None, None, sources)


# ----------------------------------------------------------------------------- scene check


def material_family(name: str) -> str:
    """The PU concentration a library material name stands for: ``PU15_fitted`` -> ``PU15``."""
    return str(name).split("_", 1)[0]


def check_scene(measurement: Measurement, cfg: dict, source: str, until_s: float | None = None) -> None:
    """Raise :class:`vlab.core.errors.ConfigError` if a resolved rig scene does not match the file:
    the kind, the configuration (meniscus presence and the meniscus material's concentration,
    001 Table 2), ``load.level_N`` (relative 1e-9) and the record's length: it must reach the
    scene's ``load.t_end_s`` (or ``until_s``, the end of an explicit fit window), within half a
    sample.  A record at another sampling rate than the scene's ``instruments.rate_Hz`` is
    accepted: the calibration compares it at the model's output times
    (:func:`resample_to_scene`)."""
    label, meta = measurement.label, measurement.meta
    if cfg.get("kind") != "indentation_rig":
        raise ConfigError(
            source,
            "kind",
            f"{cfg.get('kind')!r} cannot be compared with the measurement "
            f"{label}; expected 'indentation_rig'",
        )
    present = bool(cfg["meniscus"]["present"])
    want = meta["meniscus"] != "none"
    if present != want:
        raise ConfigError(
            source,
            "meniscus.present",
            f"{str(present).lower()} does not match the measurement {label} (configuration "
            f"{meta['configuration']}, meniscus {meta['meniscus']}): expected "
            f"{str(want).lower()}",
        )
    if want and material_family(cfg["meniscus"]["material"]) != meta["meniscus"]:
        raise ConfigError(
            source,
            "meniscus.material",
            f"{cfg['meniscus']['material']!r} is not a {meta['meniscus']} material, as the measurement "
            f"{label} needs (configuration {meta['configuration']}, meniscus {meta['meniscus']}); "
            f"allowed: a {meta['meniscus']}* material of the library",
        )
    for key, file_key in (("load.level_N", "level_N"),):
        section, name = key.split(".")
        v = float(cfg[section][name])
        if not _same(v, float(meta[file_key])):
            raise ConfigError(
                source, key, f"{v!r} does not match the measurement {label} ({file_key} = {meta[file_key]!r})"
            )
    t = measurement.data["t_s"].to_numpy()
    half = 0.5 / float(meta["rate_Hz"])
    t_end = float(cfg["load"]["t_end_s"])
    if until_s is None and t[-1] < t_end - half:
        raise ConfigError(
            source,
            "load.t_end_s",
            f"{t_end:g} s, but the measurement {label} ends at {t[-1]:g} s: the record is shorter "
            "than the scene; give a complete record, or fit an explicit window inside it (--window T0:T1)",
        )
    if until_s is not None and t[-1] < until_s - half:
        raise ConfigError(
            "--window",
            f"{until_s:g}",
            f"the window ends after the measurement {label} ({t[-1]:g} s); allowed: an end <= {t[-1]:g} s",
        )


def resample_to_scene(measurement: Measurement, cfg: dict) -> tuple[pd.DataFrame, str | None]:
    """The measured data at the scene's output times (multiples of ``1 / instruments.rate_Hz``
    inside the record, linear interpolation) when the record's rate differs from the scene's;
    (data, a sentence stating both rates) -- or (the data as they are, None) at the same rate."""
    rate_m = float(measurement.meta["rate_Hz"])
    rate_s = float(cfg["instruments"]["rate_Hz"])
    if _same(rate_m, rate_s):
        return measurement.data, None
    data = measurement.data
    t = data["t_s"].to_numpy()
    eps = 1e-9 * max(1.0, abs(float(t[-1])))
    k0, k1 = math.ceil((t[0] - eps) * rate_s), math.floor((t[-1] + eps) * rate_s)
    grid = np.arange(k0, k1 + 1) / rate_s
    out = pd.DataFrame(
        {"t_s": grid, **{c: np.interp(grid, t, data[c].to_numpy()) for c in data if c != "t_s"}}
    )
    note = (
        f"measured at {rate_m:g} Hz, compared at the model's {rate_s:g} Hz output times "
        "(linear interpolation)"
    )
    return out, note
