"""The indentation rig as a scene: a virtual experiment that records what the real rig would.

Flow: preload (indenter weight, plus 1 N with a meniscus) consolidated to its
drained equilibrium by one drained solve; then the main load from the balance
arm (or an ideal ramp, or a measured force CSV) with the indenter driven by
force; physical traces at the acquisition's sample times; the instruments turn
them into what the acquisition stores.

Outputs (t = 0 at the start of the main load):

* ``traces.csv``: ``t_s, F_N, V_mm, P1_kPa, P2_kPa, P3_kPa, P4_kPa`` -- physical and
  noise-free; F the main-load increment on the indenter, V the indenter travel
  down since the preloaded equilibrium, P the pore pressure over each channel's
  opening at the disc bottom;
* ``measured.csv``: the channel voltages and the converted values, with noise (synthetic:
  its first line says so);
* ``contact.csv``: contact radius, the share of the load carried through the
  meniscus and the global force balance over time.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from vlab.contact.solver import ContactStepSolver
from vlab.core.errors import SolverError
from vlab.io.table import Table
from vlab.physics.materials import from_parameters
from vlab.rig import comparison_times, loading
from vlab.rig import instruments as ins
from vlab.rig.geometry import rig_mesh
from vlab.rig.probes import (
    CONTACT_COLUMNS,
    contact_probes,
    contact_radius,
    hertz_radius_mm,
    trace_probes,
    trace_sensitivity_probes,
)
from vlab.rig.rig_model import (
    RigScene,
    model_for,
    region_materials,
)
from vlab.scenes.accuracy import TimeFamily, mesh_levels, run_to_tolerance
from vlab.scenes.common import Estimate, RunResult, dofs_at, field_subset, peak_memory
from vlab.scenes.indentation_setup import scene_from_config, schema  # noqa: F401 (the kind's API)
from vlab.scenes.registry import RecordSpan, SceneKind, register
from vlab.scenes.sensitivities import check_parameters, derivatives, sensitivity_table
from vlab.solve.accuracy import CostModel
from vlab.solve.integrate import integrate
from vlab.solve.integrators import INTEGRATORS
from vlab.solve.linear import SolverSettings
from vlab.solve.schedules import Schedule, adaptive_control, count_steps, make_schedule
from vlab.solve.sensitivity import StepSensitivity
from vlab.solve.stats import SolverStats

FIRST_STEP_REL = 1e-2  # first step after a load change, fraction of the disc's H^2 / (H_A k)
CONTACT_STRIDE = 10  # the contact table is kept at every 10th sample (10 Hz at 100 Hz)
# the cost of a run from its counts (process seconds on the 2-core reference machine, fitted to
# members of models F and G at mesh levels -1 to 1: within a factor 2.5, the meniscus' fill-in)
COST = CostModel(run=0.15, step=5e-5, solve=7.4e-7, factorization=1.6e-7, dof=0.0)


def simulate(
    scene: RigScene,
    history: loading.ForceHistory | None = None,
    field_output: bool = False,
    at_steps: bool = False,
    contact_table: bool = True,
    sensitivities: list[str] | None = None,
) -> RunResult:
    """Preload equilibrium, then the main load to t_end; traces at the acquisition's sample
    times (or, with ``at_steps``, at the solver's step times, where no value is interpolated).
    With ``solver.tolerance`` the mesh level, steps and integrator are chosen to meet it
    (:func:`vlab.scenes.accuracy.run_to_tolerance`; steps land on the scene's T1-T5).

    ``sensitivities`` (default: the scene's ``output.sensitivities``) are material parameter
    paths whose trace sensitivities are computed along the solve, the preload's included
    (table ``sensitivities``).  A solve that fails on a disc too soft for its load says so."""
    history = history or scene.history
    try:
        solver_cfg = scene.config["solver"]
        if solver_cfg["tolerance"] is None:
            return _march(scene, history, field_output, at_steps, contact_table, sensitivities)
        if at_steps:
            raise ValueError("traces at the step times are not comparable between the runs of a tolerance")
        forced = tuple(t for t in scene_times(scene).values() if 0.0 < t < scene.t_end_s)
        return run_to_tolerance(
            scene.config,
            scene.source,
            lambda level, sched, integrator: _march(
                scene, history, field_output, False, contact_table, sensitivities, level, sched, integrator
            ),
            TimeFamily([_StepHistory(history)], scene.t_end_s, _tc(scene), FIRST_STEP_REL, forced),
            levels=mesh_levels(lambda level: rig_mesh(scene.geometry, level)),
            growth=4.0,
            cost=COST,
        )
    except SolverError as exc:
        hint = _soft_disc_hint(scene, history)
        if not hint:
            raise
        raise SolverError(f"{exc}; {hint}") from None


def _soft_disc_hint(scene: RigScene, history: loading.ForceHistory) -> str:
    """Why a solve may have failed, when the disc is too soft for its load (ours): Hertz's
    indentation a^2 / R of an elastic half-space under the preload and final load, at the disc's
    drained modulus, beyond the disc's height.  The model is small-strain and its contact stops
    converging there; the half-space overestimates the bonded disc's indentation about twofold
    (model F at disc.E_MPa = 3e-3: 16.7 mm against 8.2 mm solved)."""
    geometry = scene.geometry
    force_N = scene.preload_N + max(float(history.final_N), 0.0)
    a = _hertz_radius_mm(scene, force_N)
    depth = a * a / geometry.indenter_radius_mm
    if not depth > geometry.disc_height_mm:
        return ""
    return (
        f"the disc is likely too soft for the load: Hertz's estimate of its drained indentation under "
        f"{force_N:.3g} N is {depth:.3g} mm, more than its height of {geometry.disc_height_mm:g} mm, "
        "where a small-strain model does not hold (a stiffer disc or a smaller load)"
    )


def _march(
    scene: RigScene,
    history: loading.ForceHistory,
    field_output: bool,
    at_steps: bool,
    contact_table: bool,
    sensitivities: list[str] | None,
    refine: int | None = None,
    schedule: Schedule | None = None,
    integrator: str | None = None,
) -> RunResult:
    """One run of the main load at mesh level ``refine`` over ``schedule`` with ``integrator``
    (default: the scene's settings and schedule)."""
    cfg = scene.config
    solver_cfg = cfg["solver"]
    refine = solver_cfg["refine"] if refine is None else refine
    integrator = integrator or solver_cfg["time_integration"]
    stats = SolverStats()
    rig = model_for(scene, refine)
    model = rig.model
    n = model.dofs.n
    # ---- preload: one drained equilibrium (the drained solve reads only the model's stiffness)
    pre = _drained_contact(scene, rig, stats, scene.preload_N)
    disc_c = rig.interfaces.spheres[0]
    x_pre = pre.solve(0.0, np.zeros(n), 0.0)[:n]
    w_pre = pre.w
    paths = check_rig_parameters(scene) if sensitivities is None else list(sensitivities)
    sens = s0 = None
    if paths:
        derivs = derivatives(
            model, cfg, paths, lambda c: region_materials(scene_from_config(c, scene.source))
        )
        sens = StepSensitivity(model, derivs)
        rhs = np.vstack([sens.drained_rhs(x_pre), np.zeros((n - model.dofs.n_u, len(paths)))])
        s0 = pre.solve_sensitivity(0.0, None, rhs)
    preload = {
        "F_N": scene.preload_N,
        "w_mm": w_pre,
        "contact_radius_mm": contact_radius(disc_c, pre.state.lam[disc_c.name]),
    }
    # ---- main load
    base_force = scene.preload_N
    step = ContactStepSolver(
        model,
        stats,
        rig.interfaces,
        lambda t: base_force + float(history(t)),
        state=pre.state.copy(),
        settings=SolverSettings.from_config(solver_cfg),
    )
    step.start_from(x_pre, w=w_pre)
    x0 = np.concatenate([x_pre, step.extra()])
    if s0 is not None:
        s0 = np.vstack([s0[:n], s0[n:]])  # (model dofs, w, contact pressures) x parameters, as x0
    fixed = schedule is not None
    tc = _tc(scene)
    if not fixed:
        schedule = _schedule(scene, history)[1]
    t_out = schedule.times if at_steps else ins.sample_times(scene.t_end_s, cfg["instruments"]["rate_Hz"])
    slices = step.extra_slices()
    probes = trace_probes(rig, slices, w_pre, history)
    if contact_table:
        probes.update({k: p for k, p in contact_probes(rig, slices, step.indenter_force).items()})
    strides = {k: (1 if at_steps else CONTACT_STRIDE) for k in CONTACT_COLUMNS}
    ftimes = field_subset(t_out, cfg["output"]["n_field_times"]) if field_output else None
    adaptive = None
    if not fixed:
        adaptive = adaptive_control(
            solver_cfg, tc, FIRST_STEP_REL, scene.t_end_s, forced=list(scene_times(scene).values())
        )
    res = integrate(
        model,
        schedule,
        INTEGRATORS[integrator],
        probes,
        t_out,
        x0=x0,
        field_times=ftimes,
        step_solver=step,
        stats=stats,
        strides=strides,
        adaptive=adaptive,
        sensitivity=sens,
        sensitivity_probes=trace_sensitivity_probes(rig, slices, s0[n]) if paths else None,
        s0=s0,
    )
    v = res.values
    traces = Table({"t_s": res.t, "F_N": v["F_N"], **{c: v[c] for c in ins.trace_columns()}})
    if contact_table:
        contact = Table({"t_s": res.t, **{k: v[k] for k in CONTACT_COLUMNS}})
        contact = contact.rows_where(np.all([np.isfinite(c) for c in contact.values()], axis=0))
    else:
        contact = Table({})
    fields = None
    if ftimes is not None:
        from vlab.fem.fields import FieldSeries

        fields = FieldSeries.from_states(model, [(t, x[:n]) for t, x in res.fields])
    tables = {"contact": contact}
    if paths:
        tables["sensitivities"] = sensitivity_table(res.t, res.sensitivities, paths)
    return RunResult(traces, stats, {"preload": preload}, tables, fields, res.step_times)


def check_rig_parameters(scene: RigScene) -> list[str]:
    """The scene's ``output.sensitivities``: material parameters of the disc (or, with a meniscus,
    of the meniscus) and the disc's layer factors."""
    sections = ("disc", "meniscus") if scene.meniscus_params else ("disc",)
    return check_parameters(
        scene.config, scene.source, sections, ("disc.layer_E_factor", "disc.layer_k_factor")
    )


def _schedule(scene: RigScene, history: loading.ForceHistory):
    """(the disc's characteristic time, the main load's step schedule)."""
    tc = _tc(scene)
    schedule = make_schedule(
        [_StepHistory(history)],
        scene.t_end_s,
        tc,
        scene.config["solver"],
        FIRST_STEP_REL,
        source=scene.source,
    )
    return tc, schedule


def _tc(scene: RigScene) -> float:
    """The disc's characteristic time H^2 / (H_A k)."""
    return from_parameters(scene.disc_params).characteristic_time_s(scene.geometry.disc_height_mm)


def step_times(scene: RigScene) -> np.ndarray:
    """The main load's step times of a scene's fixed schedule (nothing is solved)."""
    return _schedule(scene, scene.history)[1].times


class _StepHistory:
    """Adapts a ForceHistory to the breakpoint protocol of the step schedule."""

    def __init__(self, h: loading.ForceHistory):
        self.h = h

    def breakpoints(self) -> list[float]:
        return list(self.h.breakpoints)

    def jumps(self) -> list[float]:
        return []

    def __call__(self, t: float, left: bool = False) -> float:
        return float(self.h(t))


def _stacked(tables: list[Table]) -> Table:
    """The repeats' tables one below the other, with a ``repeat`` column (1, 2, ...)."""
    cols = tables[0].columns
    out = {c: np.concatenate([t[c] for t in tables]) for c in cols}
    out["repeat"] = np.concatenate([np.full(t.n_rows, i + 1) for i, t in enumerate(tables)])
    return Table(out, {"notice": tables[0].attrs["notice"]} if "notice" in tables[0].attrs else None)


def scene_times(scene: RigScene) -> dict[str, float]:
    """T1-T5 of a scene: the documents' times read in the frame of its nominal load step
    (:func:`vlab.rig.loading.comparison_times`; 0.8, 1.72, 2.5, 3.5, 5 s at 1.5 N)."""
    return comparison_times(scene.history.end_of_step_s)


def _summary(traces: Table, times: dict[str, float]) -> dict:
    t = traces["t_s"]
    out = {}
    for name, ti in times.items():
        if ti <= t[-1]:
            out[name] = {
                "t_s": ti,
                **{c: float(np.interp(ti, t, traces[c])) for c in traces.columns if c.endswith("_kPa")},
            }
    out["V_end_mm"] = float(traces["V_mm"][-1])
    out["t_end_s"] = float(t[-1])
    return out


def _hertz_radius_mm(scene: RigScene, force_N: float) -> float:
    """Hertz's contact radius of the indenter on the disc as an elastic half-space at its drained
    modulus under ``force_N``."""
    return hertz_radius_mm(
        force_N,
        scene.geometry.indenter_radius_mm,
        from_parameters(scene.disc_params).solid.equilibrium_modulus_MPa,
        scene.disc_params.get("nu") or 0.3,
    )


def _drained_contact(scene: RigScene, rig, stats: SolverStats, force_N: float) -> ContactStepSolver:
    """A drained contact solver under a constant force, its contact zone first guessed from
    Hertz's radius."""
    solver = ContactStepSolver(
        rig.model,
        stats,
        rig.interfaces,
        lambda t: force_N,
        drained=True,
        settings=SolverSettings.from_config(scene.config["solver"]),
    )
    disc_c = rig.interfaces.spheres[0]
    a0 = _hertz_radius_mm(scene, max(force_N, 1e-9))
    solver.state.active[disc_c.name] |= disc_c.r < 0.8 * a0
    return solver


def equilibrium(scene: RigScene) -> RunResult:
    """Preload and final-load drained equilibria: two drained solves, no time march."""
    stats = SolverStats()
    t0 = time.perf_counter()
    drained = model_for(scene, scene.config["solver"]["refine"], transient=False)
    n = drained.model.dofs.n
    ws = []
    for force in (scene.preload_N, scene.preload_N + scene.history.final_N):
        solver = _drained_contact(scene, drained, stats, force)
        solver.solve(0.0, np.zeros(n), 0.0)
        ws.append(solver.w)
    stats.wall_s = time.perf_counter() - t0
    final = {
        i.column: [0.0] if i.quantity == "pore_pressure" else [ws[1] - ws[0]]  # drained: no pore pressure
        for i in ins.INSTRUMENTS.values()
    }
    traces = Table({"t_s": [scene.t_end_s], "F_N": [scene.history.final_N], **final})
    return RunResult(traces, stats, {"equilibrium_only": True, "preload_w_mm": ws[0], "final_w_mm": ws[1]})


def run(cfg: dict, source: str) -> RunResult:
    scene = scene_from_config(cfg, source)
    if cfg["output"]["equilibrium_only"]:
        return equilibrium(scene)
    rng = np.random.default_rng(cfg["seed"])
    inst_cfg = cfg["instruments"]
    gauges, lvdt = ins.default_instruments()
    gauges = tuple(replace(g, r_mm=r) for g, r in zip(gauges, scene.channels_r_mm))
    adc = ins.Adc(inst_cfg["adc_bits"], inst_cfg["adc_range_V"], inst_cfg["rate_Hz"])
    runs, measured = [], []
    for k in range(cfg["repeats"]):
        # one stream per repeat for the sand scatter and one for the instruments: a repeat does
        # not depend on the others; a single run is the nominal load
        hist = scene.history
        if cfg["repeats"] > 1 and scene.arm is not None:
            load_rng = np.random.default_rng([cfg["seed"], k, 1])
            hist = scene.arm.scattered(load_rng, cfg["load"]["flow_cv"], cfg["load"]["mass_cv"]).history()
        r = simulate(
            scene, hist, field_output=cfg["output"]["fields"] and k == 0, sensitivities=None if k == 0 else []
        )
        runs.append(r)
        noise_rng = np.random.default_rng([cfg["seed"], k]) if k else rng
        measured.append(
            ins.acquire(
                r.table(),
                gauges,
                lvdt,
                adc,
                noise_rng if inst_cfg["noise"] else None,
                noise=inst_cfg["noise"],
            )
        )
    first = runs[0]
    stats = first.stats
    for r in runs[1:]:
        stats.add(r.stats)
    c = first.table("contact")
    times = scene_times(scene)
    t2 = times["T2"]
    info = {
        **({"accuracy": first.info["accuracy"]} if "accuracy" in first.info else {}),
        # the parameters solved with (the library entry a config names, with its overrides)
        "materials": {
            "disc": scene.disc_params,
            "meniscus": scene.meniscus_params,
            "preload_N": scene.preload_N,
        },
        "preload": first.preload,
        "load": scene.history.describe(),
        "summary": _summary(first.table(), times),
        "n_dofs": stats.n_dofs,
        "meniscus_load_percent": {
            "at_T2": float(np.interp(t2, c["t_s"], c["meniscus_load_percent"])),
            "at_end": float(c["meniscus_load_percent"][-1]),
        },
        "contact_radius_mm": {
            "preload": first.preload["contact_radius_mm"],
            "at_T2": float(np.interp(t2, c["t_s"], c["contact_radius_mm"])),
            "at_end": float(c["contact_radius_mm"][-1]),
        },
        "force_balance_max_N": float(np.max(np.abs(c["F_applied_N"] - c["F_reaction_bottom_N"]))),
        "repeats": cfg["repeats"],
    }
    tables = {"measured": measured[0], "contact": c}
    if "sensitivities" in first.table_names:
        tables["sensitivities"] = first.table("sensitivities")
    if cfg["repeats"] > 1:
        tables["traces_repeats"] = _stacked([r.table() for r in runs])
        tables["measured_repeats"] = _stacked(measured)
    return RunResult(first.table(), stats, info, tables, first.fields, first.step_times)


def estimate(cfg: dict, source: str) -> Estimate:
    """The unknowns, time steps, samples and peak memory a run needs (the scene built, nothing
    solved)."""
    scene = scene_from_config(cfg, source)
    solver_cfg = cfg["solver"]
    dofs = dofs_at(rig_mesh(scene.geometry, 0), solver_cfg["refine"])
    if cfg["output"]["equilibrium_only"]:
        return Estimate(dofs, 0, 1, peak_memory(dofs, 1, LU_BYTES, BYTES_PER_SAMPLE))
    repeats = cfg["repeats"]
    steps = None
    if solver_cfg.get("tolerance") is None:
        tc = from_parameters(scene.disc_params).characteristic_time_s(scene.geometry.disc_height_mm)
        hist = _StepHistory(scene.history)
        steps = count_steps([hist], scene.t_end_s, tc, solver_cfg, FIRST_STEP_REL, source=scene.source)
        steps *= repeats
    samples = (math.floor(scene.t_end_s * cfg["instruments"]["rate_Hz"] + 1e-9) + 1) * repeats
    return Estimate(
        dofs,
        steps,
        samples,
        peak_memory(dofs, samples, LU_BYTES, BYTES_PER_SAMPLE),
        step_keys=("solver.time_refine", "solver.steps_per_level", "solver.dt_max_rel", "load.t_end_s"),
        sample_keys=("load.t_end_s", "instruments.rate_Hz", "repeats"),
    )


# peak memory fitted to model_B's measured peaks (/usr/bin/time, 100 Hz, 12 s): 2353 unknowns
# (refine 0) 132 MB, 9313 (1) 430 MB, 37057 (2) 2154 MB, 148k (3) more than 9.3 GB (still growing
# after 20 minutes; the fit says 13.7 GiB); per output sample (all tables and their CSV text) about
# 1000 bytes (120001 samples at 10 kHz: 252 MB against 132 MB at 100 Hz), taken as 1500
LU_BYTES = (1541.0, 1.34)
BYTES_PER_SAMPLE = 1500.0


def record_span(cfg: dict) -> RecordSpan:
    """The record a run samples: [0, load.t_end_s] at instruments.rate_Hz
    (:func:`vlab.rig.instruments.sample_times`, as :func:`run` samples it)."""
    t = ins.sample_times(float(cfg["load"]["t_end_s"]), float(cfg["instruments"]["rate_Hz"]))
    return RecordSpan(0.0, float(t[-1]), ("load.t_end_s", "instruments.rate_Hz"))


register(
    SceneKind(
        "indentation_rig",
        schema,
        run,
        "rig",
        "the indentation rig: a virtual experiment",
        estimate,
        record_span,
    )
)
