"""Pieces shared by the scene kinds: schema sections, run results and schedule set-up."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from vlab.core.errors import ConfigError, ParameterError
from vlab.io.config import Field
from vlab.physics.loads import PiecewiseLinear
from vlab.physics.materials import PERMEABILITIES, SOLIDS, Biphasic, from_parameters
from vlab.solve.integrators import INTEGRATORS
from vlab.solve.stats import SolverStats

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
    "factor_cache": Field("int", 8, lo=0, hi=64, doc="LU factorisations kept per linear system "
                                                     "(0: every solve refactorises)"),
    "max_border": Field("int", 16, lo=0, hi=256, doc="contact constraints a new active set may differ "
                                                     "from a factorised one and still be solved by a "
                                                     "bordered update (0: always refactorise)"),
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
class RunResult:
    """What a scene run produces: traces, extra tables and metadata for run.json."""

    traces: pd.DataFrame
    stats: SolverStats
    info: dict[str, Any] = field(default_factory=dict)
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    fields: Any = None  # vlab.fields.FieldSeries or None


def load_history(ramp_s: float, hold_s: float) -> PiecewiseLinear:
    return PiecewiseLinear.ramp_hold(ramp_s, hold_s)


def field_subset(t_out: np.ndarray, n: int) -> np.ndarray:
    """About ``n`` of the output times, evenly spread by index, always with the last."""
    if n >= t_out.size:
        return t_out
    idx = np.unique(np.round(np.linspace(0, t_out.size - 1, n)).astype(int))
    return t_out[idx]
