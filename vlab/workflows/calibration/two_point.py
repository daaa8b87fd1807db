"""The documents' calibration (001 §3.2, 000 §4.2.2): one modulus and one permeability adjusted
until the model's V(12 s) and P1(T2) equal the measured values exactly (method ``two-point``; the
least-squares fit is :mod:`.methods`)."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np

from vlab.core.errors import CalibrationError
from vlab.io.config import display_path
from vlab.rig import COMPARISON_TIMES, V_TIME_S
from vlab.workflows.calibration.methods import CalibrationResult, _label, _synthetic
from vlab.workflows.calibration.problem import Calibration, ForwardModel
from vlab.workflows.calibration.statistics import information_criteria
from vlab.workflows.calibration.varied import fit_scale, scene_values

# the two-point equations' relative residual at which they hold: hybr, stopping on its step
# (xtol 1e-10), went on for 1-3 solves within 1e-10 of a point that matched to this
MATCHED = 1e-12


class _Matched(Exception):
    """The equations hold at ``args[0]`` (the fit-scale point)."""


def two_point(cal: Calibration, e_path: str | None = None, k_path: str | None = None) -> CalibrationResult:
    """Match V(12 s) and P1(T2) exactly by adjusting one modulus and one permeability."""
    t0 = time.perf_counter()
    if len(cal.varied) != 2:
        raise CalibrationError("two-point needs exactly two varied parameters (a modulus and a permeability)")
    data = cal.measured.data
    lacking = [c for c in ("V_mm", "P1_kPa") if c not in data]
    if lacking:
        raise CalibrationError(f"two-point needs V_mm and P1_kPa; the measurement lacks {', '.join(lacking)}")
    t_end = float(data["t_s"].iloc[-1])
    t_v = min(V_TIME_S, t_end)
    t_2 = COMPARISON_TIMES["T2"]
    targets = {
        "V_mm": float(np.interp(t_v, data["t_s"], data["V_mm"])),
        "P1_kPa": float(np.interp(t_2, data["t_s"], data["P1_kPa"])),
    }
    # the fit's times too: the solve at the solution is the fitted traces' (one more, before)
    times = np.union1d(cal.forward.times, [t_2, t_v])
    i_2, i_v = (int(np.searchsorted(times, t)) for t in (t_2, t_v))
    fwd = ForwardModel(cal.scene_path, cal.base_overrides, times, cal.varied)
    from scipy.optimize import root

    def equations(z):
        vals = scene_values(cal.varied, z)
        tr, jac = fwd.evaluate(vals, jacobian=True)
        f = [tr["V_mm"].iloc[i_v] / targets["V_mm"] - 1.0, tr["P1_kPa"].iloc[i_2] / targets["P1_kPa"] - 1.0]
        if max(abs(f[0]), abs(f[1])) <= MATCHED:
            raise _Matched(z)
        return f, np.vstack([jac["V_mm"][i_v] / targets["V_mm"], jac["P1_kPa"][i_2] / targets["P1_kPa"]])

    def match(z0: np.ndarray):
        try:
            return root(equations, z0, jac=True, method="hybr", options={"xtol": 1e-10})
        except _Matched as done:
            z = np.array(done.args[0], float)
            return SimpleNamespace(x=z, success=True, message=f"the targets matched to {MATCHED:g}")

    sol = match(fit_scale(cal.varied, {}))
    values = scene_values(cal.varied, sol.x)
    if fwd.freeze_at(values):  # match again with the solution's own steps
        sol = match(sol.x)
        values = scene_values(cal.varied, sol.x)
    if cal.forward.step_override != fwd.step_override:
        cal.forward.step_override = fwd.step_override
        cal.forward._cache.clear()
    cal.forward.seed_from(fwd, values)
    fitted = cal.forward.traces(values)
    chi = cal.chisqr(values)
    n = int(sum(len(cal.data) for _ in cal.windows.channels))
    k = len(cal.varied)
    aic, bic = information_criteria(chi, n, k)
    tr = fwd.traces(values)
    achieved = {"V_mm": float(tr["V_mm"].iloc[i_v]), "P1_kPa": float(tr["P1_kPa"].iloc[i_2])}
    return CalibrationResult(
        "two-point",
        display_path(cal.scene_path),
        _label(cal.measured, cal.rate_note),
        tuple(cal.varied),
        values,
        {p: None for p in values},
        {},
        chi,
        chi / max(n - k, 1),
        aic,
        bic,
        n,
        fwd.n_solves + cal.forward.n_solves,
        time.perf_counter() - t0,
        bool(sol.success),
        str(sol.message),
        targets={
            **{f"target_{c}": v for c, v in targets.items()},
            **{f"model_{c}": v for c, v in achieved.items()},
        },
        fitted=fitted,
        fitted_solve=cal.forward.solve_record(values),
        measured_synthetic=_synthetic(cal.measured),
    )
