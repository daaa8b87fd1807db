"""Pieces shared by the scene kinds: schema sections, run results and schedule set-up."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from vlab.core.errors import ConfigError, ParameterError
from vlab.io.config import Field
from vlab.physics.materials import PERMEABILITIES, SOLIDS, Biphasic, from_parameters
from vlab.solve.solver import SolverStats
from vlab.solve.timestepping import INTEGRATORS, PiecewiseLinear, Schedule, build_schedule

_POS = {"lo": 0.0, "lo_open": True, "nullable": True}
MATERIAL_SCHEMA = {
    "solid": Field("str", "elastic", choices=SOLIDS, doc="solid matrix law"),
    "E_MPa": Field("float", None, doc="drained Young's modulus (elastic solid)", **_POS),
    "nu": Field("float", None, lo=-1.0, hi=0.5, lo_open=True, hi_open=True, nullable=True,
                doc="drained Poisson ratio (elastic and viscoelastic solids)"),
    "E0_MPa": Field("float", None, doc="maxwell: equilibrium modulus", **_POS),
    "E1_MPa": Field("float", None, doc="maxwell: branch modulus", **_POS),
    "tau1_s": Field("float", None, doc="maxwell: relaxation time eta1/E1", **_POS),
    "E_inf_MPa": Field("float", None, doc="prony: equilibrium modulus", **_POS),
    "branch_E_MPa": Field("floats", None, lo=0.0, lo_open=True, nullable=True, doc="prony: branch moduli"),
    "branch_tau_s": Field("floats", None, lo=0.0, lo_open=True, nullable=True,
                          doc="prony: branch relaxation times"),
    "E_L_MPa": Field("float", None, doc="transversely isotropic: modulus along the fibres", **_POS),
    "E_T_MPa": Field("float", None, doc="transversely isotropic: modulus across the fibres", **_POS),
    "nu_L": Field("float", None, nullable=True, doc="transverse / longitudinal strain, fibre load"),
    "nu_T": Field("float", None, lo=-1.0, hi=1.0, lo_open=True, hi_open=True, nullable=True),
    "G_L_MPa": Field("float", None, doc="longitudinal shear modulus (fibres in the r-z plane)", **_POS),
    "fibre_axis": Field("str", "theta", choices=("r", "z", "theta")),
    "permeability": Field("str", "constant", choices=PERMEABILITIES, doc="Darcy permeability law"),
    "k_mm4_Ns": Field("float", lo=0.0, lo_open=True, doc="Darcy permeability (reference value k0)"),
    "M": Field("float", None, lo=0.0, nullable=True, doc="exponential / Holmes-Mow: strain coefficient"),
    "kappa": Field("float", None, lo=0.0, nullable=True, doc="Holmes-Mow exponent"),
    "solid_fraction": Field("float", None, lo=0.0, hi=1.0, lo_open=True, hi_open=True, nullable=True,
                            doc="Holmes-Mow: solid volume fraction"),
    "porosity": Field("float", None, lo=0.0, hi=1.0, lo_open=True, hi_open=True, nullable=True,
                      doc="porosity law (000 eq. 2.23): fluid volume fraction n_f0"),
}


def material_from_config(params: dict, source: str, section: str = "material") -> Biphasic:
    """The scene's material, with law-level errors reported as ConfigError on the key."""
    try:
        return from_parameters(params)
    except ParameterError as exc:
        raise ConfigError(source, f"{section}.{exc.key}", str(exc)) from None

SOLVER_SCHEMA = {
    "refine": Field("int", 0, lo=0, hi=6, doc="mesh refinement level (element count x 2^refine)"),
    "time_integration": Field("str", "backward_euler", choices=tuple(INTEGRATORS),
                              doc="implicit integrator"),
    "time_refine": Field("int", 0, lo=0, hi=10,
                         doc="every step split into 2^time_refine equal steps"),
    "first_step_rel": Field("float", None, lo=0.0, hi=1.0, lo_open=True, nullable=True,
                            doc="first step after a load change, as a fraction of the "
                                "characteristic time (default per scene)"),
    "steps_per_level": Field("int", None, lo=1, hi=1024, nullable=True,
                             doc="equal steps before the step size doubles (default: "
                                 "8 for bdf2, 128 for backward_euler: about the same accuracy)"),
    "dt_max_rel": Field("float", 0.05, lo=0.0, lo_open=True,
                        doc="largest step as a fraction of the characteristic time"),
    "step_times_s": Field("floats", None, lo=0.0, lo_open=True, nullable=True,
                          doc="explicit step end times (increasing, ending at the end of the run); "
                              "replaces the generated steps"),
    "tolerance": Field("float", None, lo=0.0, hi=1.0, lo_open=True, hi_open=True, nullable=True,
                       doc="accuracy-driven stepping: local error allowed per step, relative to "
                           "the largest displacement and pressure (off when not given)"),
}

OUTPUT_SCHEMA = {
    "n_times": Field("int", 200, lo=2, hi=100000, doc="output times (log-spaced after each load change)"),
    "fields": Field("bool", False, doc="write displacement, pressure, stress and flux fields "
                                      "(XDMF time series for ParaView)"),
    "n_field_times": Field("int", 20, lo=1, hi=10000, doc="how many of the output times carry fields"),
    "equilibrium_only": Field("bool", False, doc="only the final drained equilibrium: one drained "
                                                 "solve instead of a time march"),
}


@dataclass
class RunOutput:
    """What a scene run produces: traces, extra tables and metadata for run.json."""

    traces: pd.DataFrame
    stats: SolverStats
    info: dict[str, Any] = field(default_factory=dict)
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    fields: Any = None  # vlab.fields.FieldSeries or None


# default steps per doubling of the step size, per integrator (same accuracy, about 0.3 %)
STEPS_PER_LEVEL = {"bdf2": 8, "backward_euler": 128}


def steps_per_level(solver_cfg: dict) -> int:
    spl = solver_cfg.get("steps_per_level")
    return int(spl) if spl else STEPS_PER_LEVEL[solver_cfg["time_integration"]]


def make_schedule(histories: list[PiecewiseLinear], t_end: float, t_char: float,
                  solver_cfg: dict, default_first_rel: float, min_first_s: float = 0.0,
                  forced: list[float] | None = None, t_start: float = 0.0, source: str = "") -> Schedule:
    """Steps restarting their growth at every load breakpoint; ramps get a minimum step count."""
    bps = sorted({b for h in histories for b in h.breakpoints()})
    jumps = sorted({j for h in histories for j in h.jumps()})
    ramp_segments = set()
    pts = sorted({t for t in bps if t_start <= t <= t_end} | {t_start, t_end})
    for i, (a, b) in enumerate(zip(pts[:-1], pts[1:])):
        if any(abs(h(b, left=True) - h(a)) > 1e-15 for h in histories):
            ramp_segments.add(i)
    explicit = solver_cfg.get("step_times_s")
    if explicit:
        try:
            return explicit_schedule(explicit, bps, jumps, t_start, t_end)
        except ConfigError as exc:
            raise ConfigError(source, exc.key, exc.message) from None
    rel = solver_cfg.get("first_step_rel") or default_first_rel
    dt_first = max(rel * t_char, min_first_s)
    return build_schedule(bps, jumps, t_end, dt_first, steps_per_level(solver_cfg),
                          dt_max=largest_step(solver_cfg, t_char, t_end - t_start),
                          ramp_segments=ramp_segments, substeps=2 ** solver_cfg["time_refine"],
                          forced=forced, t_start=t_start)


MIN_STEPS_PER_RUN = 200  # the step cap never forces more steps than this over the run


def largest_step(solver_cfg: dict, t_char: float, run_s: float) -> float:
    """dt_max_rel of the characteristic time, but never so small that a run far longer than it
    (a very permeable specimen held long: at equilibrium almost at once) needs millions of steps."""
    return max(solver_cfg.get("dt_max_rel", 0.05) * t_char, run_s / MIN_STEPS_PER_RUN)


def explicit_schedule(times: list[float], breakpoints: list[float], jumps: list[float], t_start: float,
                      t_end: float) -> Schedule:
    """A schedule from the user's step end times; load breakpoints are added as step times
    (the integrator restarts its history there)."""
    t = np.asarray(times, float)
    if np.any(np.diff(t) <= 0) or abs(t[-1] - t_end) > 1e-9 * max(1.0, t_end) or t[0] <= t_start:
        raise ConfigError("", "solver.step_times_s", f"step times must increase from after {t_start:g} s "
                          f"and end at the end of the run, {t_end:g} s")
    pts = sorted({t_start, *t.tolist(), *(b for b in breakpoints if t_start < b < t_end)})
    bset = set(breakpoints)
    restart = [k == 0 or pts[k] in bset for k in range(len(pts) - 1)]
    return Schedule(np.array(pts), np.array(restart, dtype=bool), tuple(sorted(set(jumps))))


def adaptive_control(solver_cfg: dict, t_char: float, default_first_rel: float, run_s: float,
                     forced: list[float] | None = None):
    """The accuracy-driven step control asked for by ``solver.tolerance`` (None if not)."""
    tol = solver_cfg.get("tolerance")
    if tol is None:
        return None
    from vlab.solve.solver import AdaptiveStepping

    rel = solver_cfg.get("first_step_rel") or default_first_rel
    return AdaptiveStepping(tol, rel * t_char, largest_step(solver_cfg, t_char, run_s), forced)


def load_history(ramp_s: float, hold_s: float) -> PiecewiseLinear:
    return PiecewiseLinear.ramp_hold(ramp_s, hold_s)


def field_subset(t_out: np.ndarray, n: int) -> np.ndarray:
    """About ``n`` of the output times, evenly spread by index, always with the last."""
    if n >= t_out.size:
        return t_out
    idx = np.unique(np.round(np.linspace(0, t_out.size - 1, n)).astype(int))
    return t_out[idx]
