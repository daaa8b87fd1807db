"""One model class fitted on B jointly over every load level present.

A :class:`JointFit` holds one :class:`~vlab.workflows.calibration.Calibration` per level (its
scene at that ``load.level_N``, the level's repeats averaged, each channel weighted by its
sensor's accuracy as in the single-level calibration) and minimises the concatenation of their
weighted residuals over the shared parameters, with the Jacobian from the trace sensitivities
(one solve per level and trial point gives residual and Jacobian).  Each level's time steps are
frozen (as in :class:`~vlab.workflows.calibration.ForwardModel`): the fit approaches on the
start's steps to within three standard errors, takes the
Gauss--Newton step from there, re-freezes to the scene's own steps at the point it reaches and
polishes there, so the fitted model is the scene as it runs at the fitted values.  From the
class's initial values the approach first comes near on the middle level alone (one solve per
trial point, not one per level), then goes on over every level.  Measured on the shipped
four-class study: fit solves maxwell 39 -> 27, elastic 27 -> 23 (14 with the shorter step after
a rejection, :mod:`~vlab.workflows.calibration.levenberg`), the same optima to 0.001 standard
errors.  Without the second stage the middle level's optimum started the polish: on the
tests' noise-free layered data a single level leaves the layers' factors so loosely determined
that its approach stopped at the start, and the polish then ended on steps frozen too far from
the truth (6e-5 off).  A fit from another class's optimum approaches on every level at once: on
the middle one first, prony2 took 45 solves instead of 27 and layered_maxwell 24 instead of 18
(the middle level's optimum pulls a start already near the joint one away from it).
Both stages stop on a Gauss--Newton step small against the standard errors.

Statistics at the optimum: chi-square, the white and the robust (Newey--West, per series: one
channel at one level) covariance, relative standard errors, correlations and the identifiability
flags, the effective sample size and the criteria (:mod:`.criteria`); the leave-one-level-out
predictive check (:meth:`JointFit.leave_one_out`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vlab.rig import TRACE_CHANNELS, V_TIME_S, comparison_times
from vlab.rig.loading import REFERENCE_FLOW_N_S
from vlab.rig.measurements import Measurement
from vlab.workflows.calibration import Calibration, Windows, newey_west_covariance
from vlab.workflows.calibration import levenberg as lm
from vlab.workflows.calibration.varied import fit_bounds, fit_scale, ln_steps, scene_values
from vlab.workflows.correction_rules import accuracy_of
from vlab.workflows.runner import resolve
from vlab.workflows.selection import criteria as crit

APPROACH_TOL = 1e-3
FIT_TOL = 1e-8  # of the polish, relative (1e-10 ran into the iteration cap on noisy data)
# the Gauss--Newton step, in standard errors, at which the approach and the polish stop
# (vlab.workflows.calibration.levenberg: the approach at its START_SE, then its undamped last step)
FIT_SE = 0.1
REFREEZE = 2  # polishes: on the approached point's steps, then on those of the point reached


def level_key(level: float) -> str:
    return f"{level:g} N"


class JointFit:
    """The joint least-squares problem of one class over the load levels of ``measured``."""

    def __init__(
        self,
        scene: Path | str,
        measured: dict[float, Measurement],
        vary: list[str],
        base_overrides: list[str],
        offsets: bool = False,
    ):
        self.levels = sorted(measured)
        t_end = float(resolve(scene, base_overrides)[0]["load"]["t_end_s"])
        windows = Windows(offsets=offsets, t_max_s=min(V_TIME_S, t_end))  # a reduced scene: its end
        self.cals = {
            lv: Calibration(scene, measured[lv], vary, windows, [*base_overrides, f"load.level_N={lv!r}"])
            for lv in self.levels
        }
        self.varied = self.cals[self.levels[0]].varied
        self.stops: list[dict] = []  # each minimisation's iterations and why it stopped

    # ------------------------------------------------------------------ the problem
    def z_of(self, values: dict[str, float]) -> np.ndarray:
        return fit_scale(self.varied, values)

    def values_at(self, z: np.ndarray) -> dict[str, float]:
        return scene_values(self.varied, z)

    def _rj(self, z: np.ndarray, levels) -> tuple[np.ndarray, np.ndarray]:
        """Weighted residual and its Jacobian at z (one solve per level)."""
        values = self.values_at(z)
        res, jac = self.series(values, levels)
        return np.concatenate(list(res.values())), np.concatenate(list(jac.values()))

    def _minimize(self, values: dict[str, float], levels, tol: float, step_se: float) -> dict[str, float]:
        """Levenberg--Marquardt in the fit scale within the bounds (:func:`.levenberg.minimize
        <vlab.workflows.calibration.levenberg.minimize>`; moduli, times and factors stepped in
        their logarithms), one solve per level and trial point."""
        lo, hi = fit_bounds(self.varied)

        def rj(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return self._rj(z, levels)

        z, stop = lm.minimize(rj, self.z_of(values), lo, hi, tol, step_se, ln_steps(self.varied))
        self.stops.append(stop)
        return self.values_at(z)

    def fit(self, start: dict[str, float] | None = None, levels=None) -> dict[str, float]:
        """The optimum over ``levels`` (default all) from ``start`` (default the class's initial
        values): approach on the start's steps (:meth:`ForwardModel.freeze_at
        <vlab.workflows.calibration.problem.ForwardModel.freeze_at>`; from the initial values
        on the middle level first, then on every level) to within
        :data:`~vlab.workflows.calibration.levenberg.START_SE` standard errors and take the last,
        undamped step (:func:`~vlab.workflows.calibration.levenberg.last_step`: its end is the
        first solve on the scene's own steps); re-freeze to the scene's own steps at its end and
        polish, twice at most (the steps of the point reached, until they no longer change)."""
        levels = list(levels or self.levels)
        values = dict(start or {v.path: v.initial for v in self.varied})
        for lv in levels:
            self.cals[lv].forward.freeze_at(values)
        if start is None and len(levels) > 1:  # from the initial values: near on the middle level
            values = self._minimize(values, [levels[len(levels) // 2]], APPROACH_TOL, lm.START_SE)
        values = self._minimize(values, levels, APPROACH_TOL, lm.START_SE)
        lo, hi = fit_bounds(self.varied)
        z = lm.last_step(
            lambda z: self._rj(z, levels), self.z_of(values), lo, hi, self.stops[-1], ln_steps(self.varied)
        )
        if z is not None:  # the last step, solved on the steps of the point it reaches
            values = self.values_at(z)
        for k in range(REFREEZE):  # the steps of the point reached, until they no longer change
            if not any([self.cals[lv].forward.freeze_at(values) for lv in levels]) and k > 0:
                break
            values = self._minimize(values, levels, FIT_TOL, FIT_SE)
        return values

    def n_solves(self) -> int:
        return sum(c.forward.n_solves for c in self.cals.values())

    # ------------------------------------------------------------------ statistics
    def series(self, values: dict[str, float], levels=None) -> tuple[dict, dict]:
        """Weighted residuals and their Jacobians per (level, channel) series at ``values``."""
        res, jac = {}, {}
        for lv in levels or self.levels:
            cal = self.cals[lv]
            r, j = cal.channel_residuals(values), cal.channel_jacobians(values)
            for c in cal.windows.channels:
                res[(lv, c)], jac[(lv, c)] = r[c], j[c]
        return res, jac

    def statistics(
        self,
        values: dict[str, float],
        rel_se_bound: float = crit.REL_SE_BOUND,
        corr_bound: float = crit.CORR_BOUND,
    ) -> dict:
        res, jac = self.series(values)
        r = np.concatenate(list(res.values()))
        j = np.concatenate(list(jac.values()))
        n, k = r.size, len(self.varied)
        chisqr = float(r @ r)
        paths = [v.path for v in self.varied]
        cov = newey_west_covariance(jac, res)  # in the fit scale z
        try:
            cov_white = np.linalg.inv(j.T @ j) * chisqr / max(n - k, 1)
        except np.linalg.LinAlgError:
            cov_white = np.full((k, k), np.nan)
        se_z = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(se_z, se_z)
        z = self.z_of(values)
        rel = crit.relative_se(se_z, [v.log for v in self.varied], np.array([values[p] for p in paths]))
        n_eff = crit.effective_n_total(res)
        return {
            "values": values,
            "z": z.tolist(),
            "log_scale": [v.log for v in self.varied],
            "covariance_robust_z": cov.tolist(),
            "covariance_white_z": cov_white.tolist(),
            "stderr_robust": {p: float(rel[i] * abs(values[p])) for i, p in enumerate(paths)},
            "relative_stderr_robust": {p: float(rel[i]) for i, p in enumerate(paths)},
            "correlation_robust": {
                p: {q: float(corr[i, m]) for m, q in enumerate(paths)} for i, p in enumerate(paths)
            },
            "flags": crit.identifiability(paths, rel, corr, rel_se_bound, corr_bound),
            "chisqr": chisqr,
            "n_data": n,
            "n_varied": k,
            "redchi": chisqr / max(n - k, 1),
            "n_eff": n_eff,
            "white": crit.criteria(chisqr, n, k),
            "effective": crit.criteria(chisqr, n, k, n_eff),
            "chisqr_by_level": {
                level_key(lv): float(sum(np.sum(res[(lv, c)] ** 2) for c in self.cals[lv].windows.channels))
                for lv in self.levels
            },
        }

    # ------------------------------------------------------------------ predictive check
    def level_error(self, level: float, model: dict[str, np.ndarray]) -> dict:
        """The prediction errors of one level at its T1-T5 (P) and V at 12 s, in the sensors'
        accuracy: each (model - measured) / accuracy and their RMS."""
        cal = self.cals[level]
        t = cal.data["t_s"].to_numpy()
        times = {k: v for k, v in comparison_times(level / REFERENCE_FLOW_N_S).items() if v <= t[-1]}
        errs = {}
        for c in TRACE_CHANNELS:
            at = {"V_end": min(V_TIME_S, t[-1])} if c == "V_mm" else times
            for label, tt in at.items():
                e = float(np.interp(tt, t, model[c]) - np.interp(tt, t, cal.data[c].to_numpy()))
                errs[f"{c}@{label}"] = e / accuracy_of(c)
        return {
            "errors_accuracy_units": errs,
            "rms_accuracy_units": float(np.sqrt(np.mean(np.square(list(errs.values()))))),
        }

    def leave_one_out(self, values: dict[str, float], method: str = "linearised") -> dict:
        """Leave each level out, fit on the others, predict it.  ``linearised``: one Gauss--Newton
        step from the all-level optimum with the Jacobians already computed there (no solve);
        ``refit``: a fit on the other levels warm-started at the optimum, and a solve of the held-out
        level at its values.  The measure: the RMS in the sensors' accuracy over the held-out
        level's T1-T5 (P) and V at 12 s, averaged over the levels."""
        out = {}
        if len(self.levels) < 2:
            return {"method": method, "levels": {}, "error": math.nan}
        for held in self.levels:
            others = [lv for lv in self.levels if lv != held]
            cal = self.cals[held]
            if method == "refit":
                vals = self.fit(values, others)
                tr = cal.forward.traces(vals)
                model = {c: tr[c].to_numpy() for c in TRACE_CHANNELS}
            else:
                res, jac = self.series(values, others)
                dz = -np.linalg.lstsq(
                    np.concatenate(list(jac.values())), np.concatenate(list(res.values())), rcond=None
                )[0]
                z = self.z_of(values) + dz
                vals = self.values_at(z)
                tr, j = cal.forward.evaluate(values, True)
                model = {c: tr[c].to_numpy() + j[c] @ dz for c in TRACE_CHANNELS}
            out[level_key(held)] = {"values": vals, **self.level_error(held, model)}
        return {
            "method": method,
            "levels": out,
            "error": float(np.mean([o["rms_accuracy_units"] for o in out.values()])),
        }
