"""The falling-head permeameter of 001 App. C.2 as a scene kind: ``falling_head``.

The disc's rim is lightly clamped between two perspex tubes; its centre (D = 20 mm) rests on a
coarse filter; a tube of d = 10 mm is filled with oil to 1 m above the disc, and the time is noted
at every 10 cm of fall down to 50 cm; five repeats; each pair of readings gives
k = -ln(h2/h1) d^2 L / (D^2 rho g (t2 - t1)) (001 App. C eq. 5), the oil's density 0.882e3 kg/m^3.

The head is a state of the model: the flow through the disc lowers it, integrated with the FE
system (:mod:`vlab.scenes.reservoir`).  Stated boundary conditions (``[permeameter]``):

* ``rim = "clamped"`` (default): the whole disc; under the tubes (r > D/2) top and bottom are held
  (u = 0) and impervious (perspex), so the flow can spread into the clamped rim; or ``"sealed"``:
  only the disc under the opening, in a rigid impervious frictionless wall: the one-dimensional
  flow the documents' formula assumes;
* ``edge``: the disc's outer edge (clamped rim) impervious (the documents assume no flow through
  it) or ``"drained"``;
* ``filter``: the coarse filter drains the bottom under the opening (p = 0) and supports it,
  ``"frictionless"`` (u_z = 0) or ``"bonded"`` (u = 0);
* the oil's pressure rho g h acts on the opening as pore pressure and total traction, so the disc's
  compliance (its seepage compaction, and the oil its deformation draws) is in the model.

Ours, not the documents': g = 9.81 m/s^2; the column refilled at once between repeats (the next
repeat starts from the disc's state at the end of the last); gravity inside the disc neglected, as
in the documents' eq. (2) (the 10 mm of oil in the disc would add 1-2 % to the driving head).

Traces (one row per time step): ``t_s`` (since the first fill), ``repeat``, ``t_repeat_s``,
``h_mm``, ``q_tube_mm3_s`` (oil leaving the tube), ``q_filter_mm3_s`` (leaving the disc through the
filter and a drained edge), ``dV_mm3_s`` (drawn by the disc's deformation), ``u_top_mm``
(settlement of the opening's centre).  Table ``readings``: one row per pair of readings with its k.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from vlab.core.errors import ConfigError
from vlab.io.config import Field
from vlab.io.table import Table
from vlab.physics.analytic.characterisation import (
    falling_head_k,
    falling_head_time_constant_s,
    oil_weight_N_mm3,
)
from vlab.scenes.common import Estimate, RunResult, dofs_at, peak_memory
from vlab.scenes.registry import RecordSpan, SceneKind, register
from vlab.scenes.reservoir import HeadSteps, permeameter_mesh, permeameter_model, steady_flow_factor
from vlab.scenes.specimen import Disc, disc_from_config, disc_schema, own_values
from vlab.scenes.verification import LU_BYTES  # the confined creep scene's memory fit
from vlab.solve.integrators import INTEGRATORS
from vlab.solve.linear import SolverSettings
from vlab.solve.schedules import STEPS_PER_LEVEL, Schedule
from vlab.solve.stats import SolverStats
from vlab.solve.step_solvers import NewtonStepSolver, StepSolver
from vlab.solve.stepper import TimeStepper

OIL_DENSITY_KG_M3 = 0.882e3  # Shell Ondina 33 (001 App. C.2; RIG_FACTS)
DT_MAX_REL = {"bdf2": 0.01, "backward_euler": 5e-4}  # of the head's time constant: ~1e-4 in k
TIME_LIMIT_FACTOR = 10.0
# Bounds of ours (assumptions of vlab's, not from the documents), generous around the documents'
# 1 m column in a 10 mm tube over a 20 mm opening: heads up to 100 m, bores up to 1 m, and at most
# MAX_READINGS readings per fill (001: 6); beyond them the time integration loses the head's fall
# to round-off (a 1 km tube: a zero step) or the readings alone fill the memory
MAX_HEAD_MM = 1e5
MAX_BORE_MM = 1e3
MAX_READINGS = 1000
# the first step after a fill, relative to the time of the last fill: far above round-off
# (1e-16; at 1e-300 the step vanished and BDF2 divided by zero)
MIN_STEP_REL_TO_TIME = 1e-12

PERMEAMETER_SCHEMA = {
    "opening_mm": Field(
        "float", 20.0, lo=0.0, lo_open=True, hi=MAX_BORE_MM, doc="D: the tubes' bore over the disc (001)"
    ),
    "tube_mm": Field("float", 10.0, lo=0.0, lo_open=True, hi=MAX_BORE_MM, doc="d: the standpipe (001)"),
    "h_start_mm": Field(
        "float",
        1000.0,
        lo=0.0,
        lo_open=True,
        hi=MAX_HEAD_MM,
        doc="head above the disc at the fill (001: 1 m)",
    ),
    "h_end_mm": Field("float", 500.0, lo=0.0, lo_open=True, hi=MAX_HEAD_MM, doc="last reading (001: 50 cm)"),
    "reading_interval_mm": Field(
        "float",
        100.0,
        lo=0.0,
        lo_open=True,
        hi=MAX_HEAD_MM,
        doc=f"fall between readings (001: 10 cm; at most {MAX_READINGS} readings per fill)",
    ),
    "repeats": Field("int", 5, lo=1, hi=50, doc="fills of the column (001: 5)"),
    "rim": Field(
        "str", "clamped", choices=("clamped", "sealed"), doc="clamped rim, or 1-D flow in a sealed wall"
    ),
    "edge": Field(
        "str", "impervious", choices=("impervious", "drained"), doc="the outer edge of a clamped disc"
    ),
    "filter": Field("str", "frictionless", choices=("frictionless", "bonded"), doc="support by the filter"),
    "oil_density_kg_m3": Field("float", OIL_DENSITY_KG_M3, lo=0.0, lo_open=True, doc="001 App. C.2"),
    "g_m_s2": Field("float", 9.81, lo=0.0, lo_open=True, doc="gravity (ours)"),
}

SOLVER_SCHEMA = {
    "refine": Field("int", 0, lo=0, hi=4, doc="mesh refinement level (element count x 2^refine)"),
    "time_integration": Field("str", "bdf2", choices=tuple(INTEGRATORS), doc="implicit integrator"),
    "first_step_rel": Field(
        "float",
        1e-3,
        lo=0.0,
        hi=1.0,
        lo_open=True,
        doc="first step after a fill / the disc's consolidation time",
    ),
    "steps_per_level": Field(
        "int", None, lo=1, hi=1024, nullable=True, doc="equal steps before the step doubles"
    ),
    "dt_max_rel": Field(
        "float",
        None,
        lo=0.0,
        hi=1.0,
        lo_open=True,
        nullable=True,
        doc="largest step / the head's time constant (default 0.01 for bdf2, 5e-4 for backward_euler)",
    ),
    "factor_cache": Field("int", 8, lo=0, hi=64, doc="LU factorisations kept"),
}


def schema() -> dict:
    return {
        "kind": Field("str", choices=("falling_head",)),
        "description": Field("str", ""),
        "disc": disc_schema(),
        "permeameter": dict(PERMEAMETER_SCHEMA),
        "solver": dict(SOLVER_SCHEMA),
    }


def reading_heads(pm: dict, source: str) -> np.ndarray:
    """The heads at which the time is noted, h_start down to h_end."""
    h0, h1, dh = pm["h_start_mm"], pm["h_end_mm"], pm["reading_interval_mm"]
    if h1 >= h0:
        raise ConfigError(
            source,
            "permeameter.h_end_mm",
            f"{h1:g} mm: the last reading must be below the fill, in (0, {h0:g})",
        )
    n = (h0 - h1) / dh
    if n > MAX_READINGS:
        raise ConfigError(
            source,
            "permeameter.reading_interval_mm",
            f"{dh:g} mm gives {n:.3g} readings per fill; at most {MAX_READINGS}: a number in "
            f"[{(h0 - h1) / MAX_READINGS:g}, {h0 - h1:g}] mm",
        )
    if abs(n - round(n)) > 1e-9 * max(1.0, n) or round(n) < 1:
        raise ConfigError(
            source,
            "permeameter.reading_interval_mm",
            f"{dh:g} mm does not divide the fall from {h0:g} to {h1:g} mm into whole intervals",
        )
    return h0 - dh * np.arange(int(round(n)) + 1)


def check(cfg: dict, source: str, disc: Disc) -> None:
    pm = cfg["permeameter"]
    if pm["rim"] == "clamped" and pm["opening_mm"] >= 2 * disc.radius_mm:
        raise ConfigError(
            source,
            "permeameter.opening_mm",
            f"{pm['opening_mm']:g} mm: a clamped rim needs an opening smaller than the disc "
            f"({2 * disc.radius_mm:g} mm)",
        )


def _crossing(t: np.ndarray, P: np.ndarray, target: float) -> float:
    """The time at which P(t), decreasing, falls to ``target``: the root of the quadratic through
    the step ends around it (linear on a first step)."""
    i = int(np.argmax(P <= target))
    if i == 0:
        return float(t[0])
    idx = np.arange(max(0, i - 2), i + 1)
    ts, ps = t[idx], P[idx]

    def f(tt):
        if idx.size == 2:
            return ps[0] + (ps[1] - ps[0]) * (tt - ts[0]) / (ts[1] - ts[0]) - target
        lag = [np.prod([(tt - ts[m]) / (ts[k] - ts[m]) for m in range(3) if m != k]) for k in range(3)]
        return float(np.dot(lag, ps)) - target

    from scipy.optimize import brentq  # only here: scipy.optimize costs every start-up otherwise

    return float(brentq(f, t[i - 1], t[i], xtol=1e-12 * max(1.0, t[i])))


def prepare(cfg: dict, source: str) -> tuple[Disc, np.ndarray]:
    """Every check of a validated scene that needs no solve: the disc and the reading heads."""
    disc = disc_from_config(cfg["disc"], source)
    check(cfg, source, disc)
    return disc, reading_heads(cfg["permeameter"], source)


@dataclass(frozen=True)
class Plan:
    """What a run steps with, computed before anything is solved: the oil's weight, the head's
    time constant and the fall's duration (s, on the disc's reference permeability), the steps
    per doubling, the first and the largest step (s)."""

    rho_g: float
    tau_s: float
    fall_s: float
    spl: int
    dt_first: float
    dt_max: float


STEP_KEYS = ("solver.dt_max_rel", "solver.first_step_rel", "solver.steps_per_level", "permeameter.repeats")


def plan(cfg: dict, source: str, disc: Disc, heads: np.ndarray) -> Plan:
    """The run's steps; a first step lost to round-off at the last fill is a ConfigError."""
    pm, sc = cfg["permeameter"], cfg["solver"]
    rho_g = oil_weight_N_mm3(pm["oil_density_kg_m3"], pm["g_m_s2"])
    tau = falling_head_time_constant_s(
        disc.series_k_mm4_Ns, disc.height_mm, pm["opening_mm"], pm["tube_mm"], rho_g
    )
    fall_s = tau * np.log(heads[0] / heads[-1])
    spl = sc["steps_per_level"] or STEPS_PER_LEVEL[sc["time_integration"]]
    dt_max = (sc["dt_max_rel"] or DT_MAX_REL[sc["time_integration"]]) * tau
    tc = disc.characteristic_time_s()
    first = sc["first_step_rel"] * tc
    t_last_fill = pm["repeats"] * fall_s
    if first < dt_max and not first >= MIN_STEP_REL_TO_TIME * t_last_fill:
        lo = MIN_STEP_REL_TO_TIME * t_last_fill / tc
        raise ConfigError(
            source,
            "solver.first_step_rel",
            f"{sc['first_step_rel']:g} is outside the allowed range [{lo:.3g}, 1] with this column: "
            f"a first step of {first:.3g} s after a fill is lost to round-off at the last fill, "
            f"about {t_last_fill:.3g} s (the fall's time follows permeameter.tube_mm, opening_mm, "
            "h_start_mm, h_end_mm)",
        )
    return Plan(rho_g, tau, fall_s, spl, min(first, dt_max), dt_max)


def estimate(cfg: dict, source: str) -> Estimate:
    """The unknowns, time steps and trace rows a run needs (nothing solved): per fill, the steps
    doubling from the first step to the largest and the fall at the largest step."""
    disc, heads = prepare(cfg, source)
    p = plan(cfg, source, disc, heads)
    pm = cfg["permeameter"]
    levels = max(0.0, np.ceil(np.log2(p.dt_max / p.dt_first)))
    steps = int(min(pm["repeats"] * (p.spl * levels + p.fall_s / p.dt_max + 1), 1e18))
    mesh0 = permeameter_mesh(disc, pm["opening_mm"], pm["rim"], 0)
    dofs = dofs_at(mesh0, cfg["solver"]["refine"])
    return Estimate(
        dofs,
        steps,
        steps,  # a trace row per step
        peak_memory(dofs, steps, LU_BYTES, BYTES_PER_SAMPLE),
        step_keys=STEP_KEYS,
        sample_keys=STEP_KEYS,
    )


# peak memory: the confined creep scene's fit (LU_BYTES, imported: the models are of a size),
# and per step the recorded values (seven floats in lists, the readings' crossings)
BYTES_PER_SAMPLE = 500.0


def run(cfg: dict, source: str) -> RunResult:
    disc, heads = prepare(cfg, source)
    p = plan(cfg, source, disc, heads)
    pm, sc = cfg["permeameter"], cfg["solver"]
    rho_g, tau, fall_s = p.rho_g, p.tau_s, p.fall_s
    D, d, L = pm["opening_mm"], pm["tube_mm"], disc.height_mm
    capacity = 0.25 * np.pi * d**2 / rho_g
    model = permeameter_model(disc, D, pm["rim"], pm["edge"], pm["filter"], capacity, sc["refine"])
    integrator = INTEGRATORS[sc["time_integration"]]
    control = HeadSteps(
        model,
        integrator,
        rho_g * heads[0],
        rho_g * heads[-1],
        pm["repeats"],
        p.dt_first,
        p.spl,
        p.dt_max,
        TIME_LIMIT_FACTOR * fall_s,
    )
    stats = SolverStats()
    settings = SolverSettings(factor_cache=sc["factor_cache"])
    solver = (NewtonStepSolver if model.nonlinear_permeability else StepSolver)(model, stats, settings)
    stats.assembly_s += model.assembly_s
    frame = Schedule(np.array([0.0, np.inf]), np.array([True]), ())
    wall0 = time.perf_counter()
    stepper = TimeStepper(model, solver, integrator, frame, stats, control=control)
    while stepper.status == "running":
        stepper.step()
    stats.wall_s += time.perf_counter() - wall0
    rec = control.rec
    t, rep, P = np.array(rec.t), np.array(rec.repeat), np.array(rec.P)
    starts = {r: t[np.argmax(rep == r)] for r in range(1, pm["repeats"] + 1)}
    step = np.isfinite(np.array(rec.q_tube))  # the fills have no rates
    traces = Table(
        {
            "t_s": t[step],
            "repeat": rep[step].astype(float),
            "t_repeat_s": t[step] - np.array([starts[r] for r in rep[step]]),
            "h_mm": P[step] / rho_g,
            "q_tube_mm3_s": np.array(rec.q_tube)[step],
            "q_filter_mm3_s": np.array(rec.q_out)[step],
            "dV_mm3_s": np.array(rec.dV)[step],
            "u_top_mm": np.array(rec.u_top)[step],
        }
    )
    rows = {k: [] for k in ("repeat", "interval", "h1_mm", "h2_mm", "t1_s", "t2_s", "k_mm4_Ns")}
    whole = []
    for r in range(1, pm["repeats"] + 1):
        sel = rep == r
        tr, Pr = t[sel] - starts[r], P[sel]
        times = [_crossing(tr, Pr, rho_g * h) for h in heads]
        for j in range(heads.size - 1):
            rows["repeat"].append(float(r))
            rows["interval"].append(float(j + 1))
            rows["h1_mm"].append(heads[j])
            rows["h2_mm"].append(heads[j + 1])
            rows["t1_s"].append(times[j])
            rows["t2_s"].append(times[j + 1])
            rows["k_mm4_Ns"].append(
                falling_head_k(heads[j], heads[j + 1], times[j], times[j + 1], L, D, d, rho_g)
            )
        whole.append(float(falling_head_k(heads[0], heads[-1], times[0], times[-1], L, D, d, rho_g)))
    k = np.array(rows["k_mm4_Ns"])
    result = {
        "k_mm4_Ns": float(k.mean()),
        "k_sd_mm4_Ns": float(k.std(ddof=1)) if k.size > 1 else 0.0,
        "n_readings": int(k.size),
        "k_whole_fall_mm4_Ns": whole,
        "statement": f"k = mean of the {k.size} values of -ln(h2/h1) d^2 L / (D^2 rho g (t2 - t1)), one per "
        f"{pm['reading_interval_mm']:g} mm of fall from {heads[0]:g} to {heads[-1]:g} mm over "
        f"{pm['repeats']} fills (001 App. C.2, Tabel C3: 'de permeabiliteiten over de totale "
        "hoogteval zijn gemiddeld'); +- the sample standard deviation",
    }
    info = {
        "test": "falling-head permeameter (001 App. C.2)",
        "permeability": result,
        "material": own_values(disc),
        "rho_g_N_mm3": rho_g,
        "tube_capacity_mm5_N": capacity,
        "head_time_constant_s": tau,
        "steady_flow_factor": steady_flow_factor(model, disc.series_k_mm4_Ns, D, L),
        "reading_heads_mm": heads.tolist(),
        "n_elements": model.mesh.n_cells,
        "n_dofs": model.dofs.n,
        "steps": stats.steps,
    }
    return RunResult(
        traces, stats, info, tables={"readings": Table({k: np.asarray(v) for k, v in rows.items()})}
    )


# what sets a record's first row (the first step after the first fill) and the latest its end
SPAN_KEYS = ("disc", "permeameter", "solver.first_step_rel", "solver.dt_max_rel", "solver.time_integration")


def record_span(cfg: dict) -> RecordSpan:
    """What is known of a run's record before it runs: its first row is the first step after the
    first fill (the fill itself, at 0 s, has no flows and is no row); its end, the step on which
    the head falls to its last reading on the last fill, is known only after solving, but no later
    than ``repeats`` x ``TIME_LIMIT_FACTOR`` x the fall's time on the reference permeability (a
    repeat that lasts longer stops the run, :class:`~vlab.scenes.reservoir.HeadSteps`)."""
    disc, heads = prepare(cfg, "")
    p = plan(cfg, "", disc, heads)
    latest = cfg["permeameter"]["repeats"] * TIME_LIMIT_FACTOR * p.fall_s
    note = (
        "the record starts at the first step after the fill; it ends when the head has fallen on the "
        "last fill, known only after solving, at the latest permeameter.repeats x "
        f"{TIME_LIMIT_FACTOR:g} x the fall's time on the reference permeability"
    )
    return RecordSpan(float(p.dt_first), float(latest), SPAN_KEYS, note)


register(
    SceneKind(
        "falling_head",
        schema,
        run,
        "falling_head",
        "the documents' falling-head permeameter (001 App. C.2): k from the times of a falling oil column",
        estimate,
        record_span,
    )
)
