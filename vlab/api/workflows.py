"""The workflows from Python: :func:`calibrate`, :func:`run_study`, :func:`sweep` and their
immutable results."""

from __future__ import annotations

import copy
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vlab.api.scenes import Overrides, Scene, load_scene, read_csv_trace, read_measurement

# ----------------------------------------------------------------------------- calibration

METHODS = ("full", "two-point")


def _scene_of(scene: Scene | str | Path, overrides: Overrides) -> Scene:
    if isinstance(scene, Scene):
        return scene.with_overrides(overrides) if overrides else scene
    return load_scene(scene, overrides)


def _configuration_of(cfg: dict) -> str:
    """The experiment (A-D) a rig scene is: its meniscus' concentration (001 Table 2)."""
    from vlab.rig.measurements import CONFIGURATION_MENISCUS
    from vlab.rig.repeats import material_family

    men = material_family(cfg["meniscus"]["material"]) if cfg["meniscus"]["present"] else "none"
    return next((c for c, m in CONFIGURATION_MENISCUS.items() if m == men), "B")


def _measurement(measured, scene: Scene, columns, units):
    """A Measurement from a file, a list of repeat files (averaged) or a Measurement; plain CSVs
    (``columns`` or ``units`` given) take the configuration and level from the scene."""
    from vlab.rig.measurements import Measurement
    from vlab.rig.repeats import average_repeats

    if isinstance(measured, Measurement):
        return measured
    files = [measured] if isinstance(measured, (str, Path)) else list(measured)
    if any(isinstance(f, Measurement) for f in files):
        return average_repeats(files)
    _refuse_same_file_twice(files)
    if columns is not None or units is not None:
        cfg = scene._config
        conf, level = _configuration_of(cfg), float(cfg["load"]["level_N"])
        ms = [
            read_csv_trace(f, configuration=conf, level_N=level, columns=columns, units=units, repeat=i)
            for i, f in enumerate(files, start=1)
        ]
    else:
        ms = [read_measurement(f) for f in files]
    return average_repeats(ms)


def _refuse_same_file_twice(files) -> None:
    """Repeats are averaged, and their scatter weights the fit: one record given twice (by the same
    path, or a copy of it) would count double and understate the scatter.  vlab's own files also
    say their repeat number; a plain CSV does not, so the files themselves are compared."""
    import hashlib
    import os

    from vlab.core.errors import ConfigError, InputFileError
    from vlab.io.config import MAX_CSV_BYTES, display_path, read_text_file

    by_path: dict[str, object] = {}
    by_content: dict[str, object] = {}
    for f in files:
        try:  # as the reader reads it: a regular file of bounded size, a FIFO never blocks
            digest = hashlib.sha256(read_text_file(f, MAX_CSV_BYTES).encode()).hexdigest()
        except InputFileError:
            continue  # the reader names the problem
        path = os.path.realpath(f)
        if path in by_path or digest in by_content:
            how = (
                "the same file"
                if path in by_path
                else f"the same content as {display_path(by_content[digest])}"
            )
            raise ConfigError(
                "--measured",
                display_path(f),
                f"given twice ({how}); repeats are averaged and their scatter weights the fit, "
                "so give each record once",
            )
        by_path[path] = by_content[digest] = f


@dataclass(frozen=True)
class CalibrationFit:
    """A calibration's outcome: ``params`` (lmfit :class:`~lmfit.Parameters` in the scene's units:
    value, standard error, bounds and correlations of each varied path, named with ``__`` for
    ``.``), ``values``, ``stderr``, the statistics of ``result``
    (:class:`vlab.workflows.calibration.CalibrationResult`) and ``fitted``, the model at the
    fitted values beside the measured data."""

    result: Any = field(repr=False)
    problem: Any = field(repr=False)

    @property
    def values(self) -> dict[str, float]:
        return dict(self.result.values)

    @property
    def stderr(self) -> dict[str, float | None]:
        return dict(self.result.stderr)

    @property
    def params(self):
        import lmfit

        ps = lmfit.Parameters()
        res = self.result
        for v in res.varied:
            name = v.path.replace(".", "__")
            ps.add(name, value=res.values[v.path], min=v.lower, max=v.upper, vary=True)
            ps[name].stderr = res.stderr.get(v.path)
            ps[name].correl = {
                w.path.replace(".", "__"): res.correlation[v.path][w.path]
                for w in res.varied
                if w is not v and res.correlation
            } or None
        return ps

    @property
    def fitted(self):
        """Measured (``t_s`` and the fitted channels) beside the model at the fitted values
        (``<channel>_model``), a new DataFrame."""
        import pandas as pd

        chans = list(self.problem.windows.channels)
        model = self.result.fitted[chans].rename(columns={c: f"{c}_model" for c in chans})
        return pd.concat([self.problem.data[["t_s", *chans]].reset_index(drop=True), model], axis=1)

    def report(self) -> str:
        """The text report (lmfit's ``fit_report`` layout), as ``vlab calibrate`` prints it."""
        from vlab.workflows.calibration import report

        return report(self.result)

    def save(self, out: str | Path) -> str:
        """Write ``calibration.json``, ``calibration_report.txt`` and ``calibration_traces.csv``
        into ``out`` as one transaction; return the report text."""
        from vlab.io.folders import OutputFolder

        return self._write(OutputFolder(out))

    def _write(self, target) -> str:
        from vlab.workflows.calibration import write_calibration

        with target.writing() as stage:
            return write_calibration(stage, self.problem, self.result)


def calibrate(
    scene: Scene | str | Path,
    measured,
    vary: Sequence[str],
    *,
    method: str = "full",
    overrides: Overrides = None,
    channels: Sequence[str] | None = None,
    window: tuple[float, float] | None = None,
    starts: int = 1,
    ci: bool = False,
    chi2_map: int = 0,
    offsets: bool = False,
    columns: Mapping[str, str] | None = None,
    units: Mapping[str, str] | None = None,
    out: str | Path | None = None,
) -> CalibrationFit:
    """Calibrate scene parameters against measured traces, as ``vlab calibrate``.

    Parameters
    ----------
    scene : Scene, str or Path
        A rig scene (:func:`load_scene`) or its file.
    measured : str, Path, Measurement or a sequence of them
        vlab measurement file(s) (repeats of one level are averaged), or plain CSVs with
        ``columns`` / ``units`` (:func:`read_csv_trace`; configuration and level from the scene).
        A record at another sampling rate is compared at the model's output times.
    vary : sequence of str
        Dotted scene paths, each optionally ``PATH=initial:lower:upper[:log|:lin]``.
    method : {"full", "two-point"}
        Weighted least squares over the channels (lmfit), or the documents' match of V(12 s) and
        P1(T2).
    overrides : mapping or iterable of str, optional
        Scene overrides applied before calibrating.
    channels : sequence of str, optional
        Channels in the fit (default: those of P1_kPa..P4_kPa, V_mm that the record has).
    window : (float, float), optional
        The fit's time window, s (needed for a record shorter than the scene).
    starts, ci, chi2_map, offsets
        Multi-start, profile-likelihood intervals, an N x N chi-square map, channel zero offsets
        (full method only).
    columns, units : mapping, optional
        Read ``measured`` as plain CSV (:mod:`vlab.rig.imports`).
    out : str or Path, optional
        Also write the calibration folder (checked before anything is solved).

    Returns
    -------
    CalibrationFit
    """
    from vlab.core.errors import CalibrationError, ConfigError
    from vlab.rig import TRACE_CHANNELS

    if method not in METHODS:
        raise ConfigError("--method", str(method), f"allowed: {', '.join(METHODS)}")
    bad = [c for c in (channels or ()) if c not in TRACE_CHANNELS]
    if bad:
        raise ConfigError(
            "--channels", ",".join(bad), f"unknown channel; allowed: {', '.join(TRACE_CHANNELS)}"
        )
    twice = sorted(c for c, n in Counter(channels or ()).items() if n > 1)
    if twice:
        raise ConfigError(
            "--channels",
            ",".join(channels),
            f"{', '.join(twice)} named twice (its residuals would count double); name each channel once",
        )
    if method == "two-point":
        extra = [o for o, on in (("--starts", starts != 1), ("--ci", ci), ("--map", chi2_map)) if on]
        extra += [o for o, on in (("--channels", channels), ("--offsets", offsets)) if on]
        if extra:
            raise ConfigError(
                "--method",
                "two-point",
                f"{', '.join(extra)} apply to --method full only (two-point matches V(12 s) and P1(T2))",
            )
    if chi2_map and len(vary) < 2:
        raise ConfigError("--map", str(chi2_map), "a chi-square map needs two --vary parameters")
    target = None
    if out is not None:
        from vlab.io.folders import OutputFolder

        target = OutputFolder(out)  # checked before anything is read or solved
    sc = _scene_of(scene, overrides)
    from vlab.workflows.calibration import Calibration, Windows

    meas = _measurement(measured, sc, columns, units)
    chans = tuple(channels) if channels else Windows.channels
    t0, t1 = window or (Windows.t_min_s, Windows.t_max_s)
    try:
        cal = Calibration(
            sc.path,
            meas,
            list(vary),
            Windows(chans, t0, t1, offsets),
            list(sc.overrides),
            explicit_window=window is not None,
        )
        res = cal.two_point() if method == "two-point" else cal.fit(starts, ci, chi2_map)
    except CalibrationError as exc:
        raise ConfigError(sc.source, "--vary", str(exc)) from None
    fit = CalibrationFit(res, cal)
    if target is not None:
        fit._write(target)
    return fit


# ----------------------------------------------------------------------------- study, sweep


@dataclass(frozen=True)
class StudyResult:
    """The study's record (what ``study.json`` holds) and its folder."""

    out_dir: Path
    record: dict = field(repr=False)

    def table(self, name: str = "predictions"):
        """A table of the study's folder (``predictions``, ``prediction_traces``), a DataFrame."""
        import pandas as pd

        return pd.read_csv(self.out_dir / f"{name}.csv")


def run_study(path: str | Path = "rig_configs/study.toml", out: str | Path = "runs/study") -> StudyResult:
    """Run the documents' study (calibrate on B, predict A, C, D, compare), as ``vlab study``,
    into the folder ``out``."""
    from vlab.workflows.study import run_study as study

    rec = study(path, out)
    return StudyResult(Path(out), copy.deepcopy(rec))


@dataclass(frozen=True)
class SweepRun:
    """A finished sweep: ``table`` (one row per run and output time), ``failures``, ``record``
    (what ``sweep.json`` holds) and its folder."""

    out_dir: Path
    result: Any = field(repr=False)

    @property
    def table(self):
        return self.result.table.copy()

    @property
    def failures(self):
        return self.result.failures.copy()

    @property
    def record(self) -> dict:
        return copy.deepcopy(self.result.record)

    def plot(self, x: str, y: str | Sequence[str], *, t_s: float | Sequence[float], **kwargs):
        """One panel per trace column ``y`` at time ``t_s`` against the varied path ``x``
        (:func:`vlab.report.sweep_plots.plot_sweep`: ``group``, ``logx``, ``labels``, ``title``).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from vlab.report.sweep_plots import plot_sweep

        return plot_sweep(self.result.table, x, y, t_s=t_s, **kwargs)


def sweep(
    path: str | Path,
    out: str | Path | None = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = True,
) -> SweepRun:
    """Run a sweep file into ``out`` (default ``runs/<sweep name>``), resuming what an earlier
    run left there, as ``vlab sweep``.

    Parameters
    ----------
    path : str or Path
        The sweep file (:mod:`vlab.workflows.sweep.spec` documents the format).
    out : str or Path, optional
        The sweep's folder.
    workers : int, optional
        Local worker processes (1: serially, in this process; default: the file's, else the CPUs).
    scheduler : str, optional
        A Dask scheduler address.
    retry_failed : bool
        Rerun the runs that failed before.

    Returns
    -------
    SweepRun
    """
    from vlab.workflows.sweep import run_sweep

    out = Path(out) if out is not None else Path("runs") / Path(path).stem
    res = run_sweep(path, out, workers=workers, scheduler=scheduler, retry_failed=retry_failed)
    return SweepRun(out, res)
