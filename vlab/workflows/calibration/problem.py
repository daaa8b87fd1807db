"""The calibration problem: the varied scene parameters, the forward model, the measured data in
their windows, each channel's weight and the weighted residuals that lmfit minimises.

:meth:`Calibration.fit` and :meth:`Calibration.two_point` solve it (:mod:`.methods`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from vlab.core.errors import CalibrationError, ConfigError
from vlab.io.config import override
from vlab.rig import TRACE_CHANNELS, V_TIME_S
from vlab.rig.instruments import sensor_sd
from vlab.rig.measurements import Measurement
from vlab.rig.repeats import check_scene, resample_to_scene
from vlab.scenes import indentation as rig
from vlab.scenes.sensitivities import log_scaled
from vlab.workflows.calibration import statistics
from vlab.workflows.calibration.varied import (
    Varied,
    _vary_item,
    parse_vary,
    scene_values,
)
from vlab.workflows.runner import resolve

if TYPE_CHECKING:
    import lmfit

    from vlab.workflows.calibration.methods import CalibrationResult


def _key(values: dict[str, float]) -> tuple:
    """The cache key of a parameter point: values to 12 significant digits, so that a point
    passed through a log scale and back (lmfit's start after vlab's polish) is the same point."""
    return tuple(sorted((p, float(f"{float(v):.12g}")) for p, v in values.items()))


class ForwardModel:
    """The rig scene as a function of the varied parameters: noise-free traces at given times and
    their sensitivities to the varied parameters (the Jacobian), computed along the same solve.

    The time steps are frozen to one schedule (unless the scene asks for accuracy-driven steps or
    gives its own), so that the forward map is smooth in the parameters and its sensitivities are
    its exact derivatives; a schedule that followed each trial value would make the map jump
    wherever a block of steps changes its count.  It starts as the schedule of the problem's
    initial values; :meth:`freeze_at` moves it to another point (the fit re-freezes at its
    optimum and polishes there, so that the fitted model is the scene as it runs at the fitted
    values).
    """

    def __init__(
        self,
        scene_path: Path | str,
        base_overrides: list[str],
        times: np.ndarray,
        varied: list[Varied] | None = None,
        steps: str | None = None,
    ):
        self.scene_path = Path(scene_path)
        self.base = list(base_overrides) + ["instruments.noise=false", "repeats=1"]
        self.times = np.asarray(times, float)
        self.varied = list(varied or [])
        self.n_solves = 0
        cfg, source = resolve(self.scene_path, self.base)
        if cfg["kind"] != "indentation_rig":
            raise CalibrationError(f"{scene_path}: calibration needs an indentation_rig scene")
        unfrozen_by = ("tolerance", "local_tolerance", "step_times_s")  # steps chosen per run, or given
        self.frozen = all(cfg["solver"].get(k) is None for k in unfrozen_by)
        self.step_override: str | None = None
        self._cache: dict[tuple, tuple[pd.DataFrame, dict | None]] = {}
        if self.frozen:
            if steps is not None:  # a worker rebuilding the problem: the steps frozen where it was
                self.step_override = steps
            else:
                self.freeze_at({v.path: float(v.initial) for v in self.varied})

    def freeze_at(self, values: dict[str, float]) -> bool:
        """Freeze the steps to the scene's schedule at ``values``; True if that changed them (the
        cache of solves is then dropped).

        A fit's approach once ran on a coarsened schedule (2 steps per doubling instead of BDF2's
        8).  On the rig's scenes that saved little -- their runs spend most steps at the largest
        step or in the ramps' minimum counts (141 -> 135 steps on the calibration scene, 108 ->
        103 on B at 1.5 N) -- while the coarse optimum's offset cost the polish more trials: the
        four-class study took 2:17-2:23 with it and 1:55 without (202 s of CPU instead of
        235-247).  A largest step three times the scene's (84 and 73 steps) likewise cost more
        polish solves than it saved (maxwell 45 instead of 42; our measurements)."""
        if not self.frozen:
            return False
        at = self.base + [override(p, float(v)) for p, v in values.items()]
        steps = rig.step_times(rig.scene_from_config(*resolve(self.scene_path, at)))
        item = override("solver.step_times_s", [float(t) for t in steps[1:]])
        if item == self.step_override:
            return False
        self.step_override = item
        self._cache.clear()
        return True

    def evaluate(self, values: dict[str, float], jacobian: bool = False) -> tuple[pd.DataFrame, dict | None]:
        """(traces at ``times``, None or {channel: (n, k) d(trace)/d(parameter in its fit scale)})."""
        key = _key(values)
        hit = self._cache.get(key)
        if hit is not None and (hit[1] is not None or not jacobian):
            return hit[0], hit[1]
        over = self.base + ([self.step_override] if self.step_override else [])
        cfg, source = resolve(self.scene_path, over + [override(p, float(v)) for p, v in values.items()])
        paths = [v.path for v in self.varied] if jacobian else []
        run = rig.simulate(rig.scene_from_config(cfg, source), contact_table=False, sensitivities=paths)
        self.n_solves += 1
        tr = run.table()
        out = pd.DataFrame(
            {"t_s": self.times, **{c: np.interp(self.times, tr["t_s"], tr[c]) for c in TRACE_CHANNELS}}
        )
        jac = None
        if jacobian:
            sens = run.table("sensitivities")
            jac = {}
            for c in TRACE_CHANNELS:
                cols = []
                for v in self.varied:
                    sel = (sens["channel"] == c) & (sens["parameter"] == v.path)
                    d = np.interp(self.times, sens["t_s"][sel], sens["value"][sel])
                    per_ln = log_scaled(v.path)  # reported per ln(theta), else per theta
                    value = float(values.get(v.path, v.initial))
                    if v.log:  # the fit's variable is log10(theta)
                        d = d * math.log(10) * (1.0 if per_ln else value)
                    elif per_ln:
                        d = d / value
                    cols.append(d)
                jac[c] = np.column_stack(cols)
        self._cache[key] = (out, jac, {"config": cfg, "solver": run.stats.as_dict()})
        return out, jac

    def traces(self, values: dict[str, float]) -> pd.DataFrame:
        return self.evaluate(values)[0]

    def cached(self, values: dict[str, float]):
        """The stored solve at ``values`` (None if there is none): to hand to another process."""
        return self._cache.get(_key(values))

    def solve_record(self, values: dict[str, float]) -> dict | None:
        """The stored solve's resolved configuration and solver statistics at ``values``."""
        entry = self._cache.get(_key(values))
        return None if entry is None else entry[2]

    def seed(self, values: dict[str, float], entry) -> None:
        """Store a solve made elsewhere (a worker's) at ``values``."""
        if entry is not None:
            self._cache[_key(values)] = entry

    def seed_from(self, other: ForwardModel, values: dict[str, float]) -> None:
        """Store ``other``'s solve at ``values`` if it is this model's (the same scene on the same
        steps, at times that include this model's): its rows at this model's times."""
        entry = other.cached(values)
        if entry is None or (other.scene_path, other.base, other.step_override) != (
            self.scene_path,
            self.base,
            self.step_override,
        ):
            return
        rows = np.searchsorted(other.times, self.times)
        if not np.array_equal(other.times[np.minimum(rows, other.times.size - 1)], self.times):
            return
        out, jac, record = entry
        sub_jac = None if jac is None else {c: j[rows] for c, j in jac.items()}
        self._cache[_key(values)] = (out.iloc[rows].reset_index(drop=True), sub_jac, record)


@dataclass(frozen=True)
class Windows:
    """Which channels and time windows enter the fit, and whether each channel's zero offset is
    a nuisance parameter (the sensors' stated accuracy includes zero drift, 001 App. E; a
    constant offset per channel is then profiled out of the least squares exactly).

    Fitting offsets makes the inference right when the model class is right (the truth then
    lies within a few standard errors; without them the sensors' zero errors bias E and k by
    10-15 standard errors).  When the model class is wrong the offsets absorb model error
    instead (in the synthetic study P1's offset comes out at 24 sensor sd), so they are off by
    default and their fitted values are reported as a diagnostic."""

    channels: tuple[str, ...] = TRACE_CHANNELS
    t_min_s: float = 0.0
    t_max_s: float = V_TIME_S
    offsets: bool = False

    def mask(self, t: np.ndarray) -> np.ndarray:
        return (t >= self.t_min_s) & (t <= self.t_max_s)


def _present_channels(windows: Windows, data: pd.DataFrame, label: str) -> Windows:
    """The windows with the channels the record has: all of the default channels that it has,
    or every channel asked for (a channel asked for and missing is an error)."""
    missing = [c for c in windows.channels if c not in data]
    if not missing:
        return windows
    if tuple(windows.channels) != TRACE_CHANNELS:
        raise ConfigError(
            "--channels",
            ",".join(missing),
            f"not in the measurement {label}; it has {', '.join(c for c in TRACE_CHANNELS if c in data)}",
        )
    return replace(windows, channels=tuple(c for c in TRACE_CHANNELS if c in data))


class Calibration:
    """A calibration problem: forward model, measured data, weights and varied parameters."""

    def __init__(
        self,
        scene_path: Path | str,
        measured: Measurement,
        vary: list[str],
        windows: Windows = Windows(),
        base_overrides: list[str] | None = None,
        frozen_steps: str | None = None,
        explicit_window: bool = False,
    ):
        """``explicit_window``: the window was chosen by the user, so a record shorter than the
        scene is fitted inside it; otherwise the record must cover the scene's load.t_end_s."""
        self.scene_path = Path(scene_path)
        self.measured = measured
        base = list(base_overrides or [])
        self.base_overrides = base
        self.explicit_window = explicit_window
        cfg, source = resolve(self.scene_path, base)
        self.config = cfg  # the scene resolved with the base overrides (before any varied value)
        check_scene(measured, cfg, source, until_s=windows.t_max_s if explicit_window else None)
        t_end = float(cfg["load"]["t_end_s"])
        if windows.t_max_s > t_end * (1 + 1e-9):
            if explicit_window:
                raise ConfigError(
                    "--window",
                    f"{windows.t_min_s:g}:{windows.t_max_s:g}",
                    f"ends after the scene's end (load.t_end_s = {t_end:g} s in {source}); allowed: an "
                    f"end <= {t_end:g} s",
                )
            raise ConfigError(
                source,
                "load.t_end_s",
                f"{t_end:g} s ends before the fit window [{windows.t_min_s:g}, {windows.t_max_s:g}] s: "
                f"give --window T0:T1 inside [0, {t_end:g}] s",
            )
        data, self.rate_note = resample_to_scene(measured, cfg)
        windows = _present_channels(windows, data, measured.label)
        mask = windows.mask(data["t_s"].to_numpy())
        if mask.sum() < 2:
            raise CalibrationError(
                f"no measured samples in the window [{windows.t_min_s:g}, {windows.t_max_s:g}] s"
            )
        self.data = data[mask].reset_index(drop=True)
        self.windows = windows
        try:
            self.varied = parse_vary(vary, cfg, source)
        except CalibrationError as exc:
            raise ConfigError(source, "--vary", str(exc)) from None
        self.forward = ForwardModel(
            self.scene_path, base, self.data["t_s"].to_numpy(), self.varied, frozen_steps
        )
        sd = sensor_sd(list(windows.channels))
        n_rep = int(measured.meta.get("n_repeats", 1))
        # each channel weighted by its sensor's accuracy; the mean of n repeats by sqrt(n) less
        self.sigma = {c: sd[c] / math.sqrt(n_rep) for c in windows.channels}

    # ------------------------------------------------------------------ lmfit plumbing
    # (lmfit, 0.4 s of imports with scipy.stats, loads where a fit first needs it: a single
    # start's approach runs meanwhile, vlab.workflows.calibration.methods.fit)
    def parameters(self, start: dict[str, float] | None = None) -> lmfit.Parameters:
        import lmfit

        ps = lmfit.Parameters()
        for v in self.varied:
            x0 = (start or {}).get(v.path, v.initial)
            ps.add(v.name, value=v.to_param(x0), min=v.to_param(v.lower), max=v.to_param(v.upper))
        return ps

    def minimizer(self, start: dict[str, float] | None = None) -> lmfit.Minimizer:
        """The least-squares problem from ``start``, with the residuals' Jacobian from the trace
        sensitivities; both are the Minimizer's own settings, so conf_interval's profile refits
        use them too."""
        import lmfit

        return lmfit.Minimizer(self.residual, self.parameters(start), Dfun=self.jacobian)

    def values_of(self, params: lmfit.Parameters) -> dict[str, float]:
        return {v.path: float(v.from_param(params[v.name].value)) for v in self.varied}

    def channel_residuals(self, values: dict[str, float], jacobian: bool = True) -> dict[str, np.ndarray]:
        """(model - measured) / sigma per channel, minus its mean when offsets are fitted (computed
        with the sensitivities unless ``jacobian`` is false: the fit asks for them next)."""
        model = self.forward.evaluate(values, jacobian)[0]
        out = {}
        for c in self.windows.channels:
            r = (model[c].to_numpy() - self.data[c].to_numpy()) / self.sigma[c]
            out[c] = r - r.mean() if self.windows.offsets else r
        return out

    def channel_jacobians(self, values: dict[str, float]) -> dict[str, np.ndarray]:
        """d(weighted residual)/d(parameter in its fit scale) per channel, (n, k) each."""
        jac = self.forward.evaluate(values, True)[1]
        out = {}
        for c in self.windows.channels:
            j = jac[c] / self.sigma[c]
            out[c] = j - j.mean(axis=0) if self.windows.offsets else j
        return out

    def stacked(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The weighted residual and its Jacobian over every varied parameter at the fit-scale
        point ``z``, the channels stacked in their order (what the Levenberg--Marquardt steps and
        the profile search read)."""
        values = scene_values(self.varied, z)
        res, jac = self.channel_residuals(values), self.channel_jacobians(values)
        chans = self.windows.channels
        return np.concatenate([res[c] for c in chans]), np.concatenate([jac[c] for c in chans])

    def residual(self, params: lmfit.Parameters) -> np.ndarray:
        return np.concatenate(list(self.channel_residuals(self.values_of(params)).values()))

    def jacobian(self, params: lmfit.Parameters) -> np.ndarray:
        """The residual's Jacobian over the parameters lmfit varies (conf_interval holds one)."""
        cols = [i for i, v in enumerate(self.varied) if params[v.name].vary]
        jac = self.channel_jacobians(self.values_of(params))
        return np.concatenate([jac[c][:, cols] for c in self.windows.channels])

    def chisqr(self, values: dict[str, float]) -> float:
        return float(sum(np.sum(r**2) for r in self.channel_residuals(values, jacobian=False).values()))

    def offsets(self, values: dict[str, float]) -> dict[str, float]:
        """The fitted zero offsets, measured - model, per channel (0 when not fitted)."""
        model = self.forward.traces(values)
        return {
            c: float(np.mean(self.data[c].to_numpy() - model[c].to_numpy())) if self.windows.offsets else 0.0
            for c in self.windows.channels
        }

    def robust_stderr(self, values: dict[str, float]) -> dict[str, float]:
        """Newey--West standard errors at ``values`` from the same Jacobian
        (:func:`.statistics.robust_stderr`)."""
        return statistics.robust_stderr(
            self.varied, values, self.channel_jacobians(values), self.channel_residuals(values)
        )

    @property
    def spec(self) -> tuple:
        """What a worker process needs to rebuild this problem (with the forward model's steps as
        they are frozen now)."""
        return (
            self.scene_path,
            self.measured,
            [_vary_item(v) for v in self.varied],
            self.windows,
            self.base_overrides,
            self.forward.step_override,
            self.explicit_window,
        )

    # ------------------------------------------------------------------ methods (.methods)
    def fit(
        self, starts: int = 1, ci: bool = False, chi2_map: int = 0, workers: int | None = None
    ) -> CalibrationResult:
        """Weighted least squares (method ``full``) from ``starts`` initial guesses
        (:func:`.methods.fit`)."""
        from vlab.workflows.calibration.methods import fit

        return fit(self, starts, ci, chi2_map, workers)

    def chi2_map(
        self, center: dict[str, float], n: int, workers: int = 1, span: float = 2.0
    ) -> tuple[dict, int]:
        """chi-square on an n x n grid over the first two parameters (:func:`.methods.chi2_map`)."""
        from vlab.workflows.calibration.methods import chi2_map

        return chi2_map(self, center, n, workers, span)

    def two_point(self, e_path: str | None = None, k_path: str | None = None) -> CalibrationResult:
        """Match V(12 s) and P1(T2) exactly by adjusting one modulus and one permeability
        (:func:`.two_point.two_point`)."""
        from vlab.workflows.calibration.two_point import two_point

        return two_point(self, e_path, k_path)
