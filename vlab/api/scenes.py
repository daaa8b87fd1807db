"""Scenes and their results: :func:`load_scene`, :class:`Scene`, :class:`Result`, and reading
measurements (vlab's format or a plain CSV).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vlab.io.config import override
from vlab.scenes import RunResult
from vlab.workflows import runner

Overrides = Mapping[str, Any] | Iterable[str] | None


def _override_items(overrides: Overrides) -> tuple[str, ...]:
    """``{"disc.E_MPa": 0.45}`` or ``["disc.E_MPa=0.45"]`` as ``--set`` items."""
    if overrides is None:
        return ()
    if isinstance(overrides, Mapping):
        return tuple(override(str(k), v) for k, v in overrides.items())
    if isinstance(overrides, str):
        return (overrides,)
    return tuple(str(o) for o in overrides)


@dataclass(frozen=True)
class Scene:
    """A scene file resolved with its overrides: validated and checked against the budgets,
    nothing solved.  Made by :func:`load_scene`."""

    path: Path
    overrides: tuple[str, ...]
    source: str
    _config: dict = field(repr=False)

    @property
    def config(self) -> dict:
        """The resolved configuration (a copy: defaults filled in, overrides applied)."""
        return copy.deepcopy(self._config)

    @property
    def kind(self) -> str:
        return self._config["kind"]

    def with_overrides(self, overrides: Overrides) -> Scene:
        """A new scene: this one's overrides followed by ``overrides``."""
        return load_scene(self.path, [*self.overrides, *_override_items(overrides)])

    def run(
        self, out: str | Path | None = None, *, plot: bool = False, sensitivities: Sequence[str] | None = None
    ) -> Result:
        """Solve the scene.

        Parameters
        ----------
        out : str or Path, optional
            Also write the result folder (as ``vlab run --out``); it is checked before anything
            is solved, and written as one transaction after the solve.
        plot : bool
            With ``out``: also write ``traces.png`` (listed in ``run.json``).
        sensitivities : sequence of str, optional
            Material parameters (dotted scene paths) whose trace sensitivities are computed
            along the solve, e.g. ``["disc.E_MPa", "disc.k_mm4_Ns"]``.

        Returns
        -------
        Result
        """
        scene = self
        if sensitivities is not None:
            scene = self.with_overrides({"output.sensitivities": [str(p) for p in sensitivities]})
        target = None
        if out is not None:
            from vlab.io.folders import OutputFolder

            target = OutputFolder(out)  # checked before anything is solved
        t0 = time.perf_counter()
        run = runner.execute(scene._config, scene.source)
        result = Result(scene, run, time.perf_counter() - t0)
        if target is not None:
            result._write(target, plot)
        return result


def load_scene(path: str | Path, overrides: Overrides = None) -> Scene:
    """Read, inherit (``extends``), override and validate a scene file.

    Parameters
    ----------
    path : str or Path
        A scene TOML file, e.g. ``"rig_configs/model_B.toml"``.
    overrides : mapping or iterable of str, optional
        Keys by dotted path and their values (``{"disc.E_MPa": 0.45}``), or ``--set`` items
        (``["disc.E_MPa=0.45"]``); checked as the file is.

    Returns
    -------
    Scene

    Raises
    ------
    vlab.core.errors.ConfigError
        A bad key or value, naming the file, the key and the allowed range.
    """
    items = _override_items(overrides)
    cfg, source = runner.resolve(path, list(items))
    return Scene(Path(path), items, source, cfg)


@dataclass(frozen=True)
class Result:
    """A solved scene: its tables as pandas DataFrames, its record, a plot and a summary."""

    scene: Scene
    run: RunResult = field(repr=False)
    wall_s: float

    def _table(self, name: str):
        return self.run._frame(name).copy() if name == "traces" or name in self.run.table_names else None

    @property
    def config(self) -> dict:
        """The resolved configuration that was run (a copy)."""
        return self.scene.config

    @property
    def traces(self):
        """The physical traces (``t_s`` and the scene's channels), a new DataFrame."""
        return self._table("traces")

    @property
    def measured(self):
        """The rig's acquisition (voltages and converted values, with noise), or None."""
        return self._table("measured")

    @property
    def contact(self):
        """The rig's contact record over time, or None."""
        return self._table("contact")

    @property
    def sensitivities(self):
        """Trace sensitivities (long format: ``t_s, channel, parameter, value``) where asked, else
        None."""
        return self._table("sensitivities")

    @property
    def tables(self) -> dict:
        """Every extra table by name (``measured``, ``contact``, ...), as new DataFrames."""
        return {k: self._table(k) for k in self.run.table_names}

    @property
    def stats(self) -> dict:
        """The solver's statistics (steps, Newton iterations, factorisations, wall times)."""
        return {**self.run.stats.as_dict(), "total_wall_s": self.wall_s}

    @property
    def record(self) -> dict:
        """What ``run.json`` holds (without its file list, which only a saved folder has)."""
        from vlab.io.output import run_record

        cfg = self.scene._config
        return copy.deepcopy(run_record(cfg, self.scene.source, self.stats, self.run.info, cfg.get("seed")))

    def summary(self) -> str:
        """What the run showed, as ``vlab run`` prints it (:mod:`vlab.workflows.summary`)."""
        from vlab.workflows.summary import summary

        return summary(self.scene._config, self.run)

    def plot(self, measured: bool = True):
        """The traces against time (rig: P1-P4 and V with T1-T5 marked, the noisy acquisition
        behind them when ``measured``; verification: with the analytical solution).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from vlab.report.run_plots import plot_run

        meas = None
        if measured and "measured" in self.run.table_names:
            meas = self.run.table("measured")
        return plot_run(self.scene._config, self.run.table(), meas, title=self.scene.source)

    def _write(self, target, plot: bool) -> dict:
        with target.writing() as stage:
            if plot:
                self.plot().savefig(stage / "traces.png", dpi=120)
            return runner.write_results(stage, self.scene._config, self.scene.source, self.run, self.wall_s)

    def save(self, out: str | Path, *, plot: bool = False) -> dict:
        """Write the result folder ``vlab run --out`` writes (``traces.csv``, the extra tables,
        ``run.json`` listing every file with its sha256; ``traces.png`` with ``plot``), as one
        transaction; return the record written."""
        from vlab.io.folders import OutputFolder

        return self._write(OutputFolder(out), plot)

    def _repr_html_(self) -> str:  # a notebook shows the summary
        return f"<pre>{self.scene.source}\n{self.summary()}</pre>"


# ----------------------------------------------------------------------------- measurements


def read_measurement(path: str | Path):
    """Read a file in vlab's measurement format (:mod:`vlab.rig.measurements`)."""
    from vlab.rig.measurements import read_measurement as read

    return read(path)


def read_csv_trace(path: str | Path, **kwargs):
    """Read a plain CSV from another acquisition as a measurement (keywords of
    :func:`vlab.rig.imports.read_plain_csv`: ``configuration``, ``level_N``, ``columns``, ``units``,
    ``rate_Hz``, ``t0_s``, ``repeat``, ``description``)."""
    from vlab.rig.imports import read_plain_csv

    return read_plain_csv(path, **kwargs)


def import_csv(path: str | Path, out: str | Path, **kwargs):
    """Convert a plain CSV (as :func:`read_csv_trace`) into vlab's measurement format at ``out``;
    return the measurement written."""
    from vlab.rig.imports import import_csv as convert

    return convert(path, out, **kwargs)
