"""The unconfined step test of 001 App. C.1 (a Zwick machine) as a scene kind: ``unconfined_steps``.

An oil-soaked disc (52 x 10 mm) between flat plates assumed frictionless: an initial displacement
of 0.5 mm (for full contact), then 5 steps of 0.2 mm, each held 300 s; stress and strain are read
270 s after each step (001 App. C.1: "270 sec na oplegging van de verplaatsing zijn rekken en
spanningen bepaald ervan uitgaande dat de schijf wrijvingsloos kon bewegen"), and E is the
modulus fitted through the readings (Tabel C1).

The model: the plates impervious and frictionless (u_z prescribed on top, 0 at the bottom, u_r
free), the rim free and draining (the disc is oil-soaked in an open bath).  What the documents
do not state is ours, and said so in the schema: the hold after the initial displacement (300 s,
as after every step), each displacement change ramped over 1 s (``ramp_s``; the machine's speed is
not given; a ramp, not a jump: the stepper applies a jump after t = 0 over the step before it), and the
fit: the least-squares line sigma = E eps + sigma_0 through the five readings (``fit = "line"``;
the intercept absorbs the uncertain zero after the initial displacement), or through the origin
(``fit = "origin"``).  Stress is the plate force over the undeformed area, strain the plate
displacement over the undeformed thickness.

Traces: ``t_s, u_mm`` (plate displacement, compression positive), ``F_N`` (plate force),
``stress_MPa``, ``strain``; table ``readings``: one row per step; run.json ``info.fit``: E.
"""

from __future__ import annotations

import numpy as np

from vlab.core.errors import ConfigError
from vlab.fem.assembly import DofMap
from vlab.fem.mesh import Block, BoundaryLayer, build_mesh
from vlab.io.config import Field
from vlab.io.table import Table
from vlab.physics.analytic.characterisation import line_fit
from vlab.physics.loads import PiecewiseLinear
from vlab.physics.model import BiphasicModel, BoundaryConditions, PrescribedDisplacement
from vlab.scenes.common import (
    MAX_TIME_S,  # the longest hold or ramp (the documents hold 300 s)
    OUTPUT_SCHEMA,
    SOLVER_SCHEMA,
    Estimate,
    RunResult,
    dofs_at,
    peak_memory,
)
from vlab.scenes.registry import RecordSpan, SceneKind, register
from vlab.scenes.specimen import Disc, disc_from_config, disc_schema, own_values, z_layout
from vlab.scenes.verification import LU_BYTES  # the confined creep scene's memory fit
from vlab.solve.integrate import integrate
from vlab.solve.integrators import INTEGRATORS
from vlab.solve.linear import SolverSettings
from vlab.solve.schedules import adaptive_control, count_steps, make_schedule, output_times
from vlab.solve.stats import SolverStats

NR = 48  # radial elements at refine 0, graded to the draining rim
R_GRADING = BoundaryLayer(first=0.002, growth=1.2, at="end")
NZ_CORE, NZ_LAYER = 4, 2  # through the thickness of a layered disc (a homogeneous one: 1, exact)
STEP_FIRST_REL = 1e-4  # first step after a load change / the radial consolidation time
OUTPUT_FIRST_REL = 1e-3


STEPS_SCHEMA = {
    "initial_mm": Field("float", 0.5, lo=0.0, doc="initial displacement, for full contact (001 App. C.1)"),
    "initial_hold_s": Field(
        "float",
        300.0,
        lo=0.0,
        lo_open=True,
        hi=MAX_TIME_S,
        doc="hold after the initial displacement (ours: as after a step)",
    ),
    "step_mm": Field("float", 0.2, lo=0.0, lo_open=True, doc="displacement of each step (001: 0.2 mm)"),
    "n_steps": Field("int", 5, lo=2, hi=100, doc="steps, each read once (001: 5)"),
    "hold_s": Field(
        "float", 300.0, lo=0.0, lo_open=True, hi=MAX_TIME_S, doc="hold of each step (001: 300 s)"
    ),
    "read_s": Field(
        "float",
        270.0,
        lo=0.0,
        lo_open=True,
        hi=MAX_TIME_S,
        doc="reading time after each step's start (001: 270 s)",
    ),
    "ramp_s": Field(
        "float",
        1.0,
        lo=0.0,
        lo_open=True,
        hi=MAX_TIME_S,
        doc="duration of each displacement change (ours: 1 s, 0.2 mm at 12 mm/min; the documents "
        "give no speed)",
    ),
    "fit": Field(
        "str",
        "line",
        choices=("line", "origin"),
        doc="E from the readings: slope of the least-squares line (line) or of the line through 0",
    ),
}


def _solver_schema() -> dict:
    out = dict(SOLVER_SCHEMA)
    out["time_integration"] = Field("str", "bdf2", choices=tuple(INTEGRATORS), doc="implicit integrator")
    return out


def schema() -> dict:
    return {
        "kind": Field("str", choices=("unconfined_steps",)),
        "description": Field("str", ""),
        "disc": disc_schema(),
        "steps": dict(STEPS_SCHEMA),
        "output": {"n_times": OUTPUT_SCHEMA["n_times"]},
        "solver": _solver_schema(),
    }


def protocol(st: dict) -> tuple[PiecewiseLinear, np.ndarray, np.ndarray]:
    """The plate displacement history (mm), each step's start time and its reading time."""
    r, t0 = st["ramp_s"], st["initial_hold_s"]
    starts = t0 + st["hold_s"] * np.arange(st["n_steps"])
    times, values = [0.0, r], [0.0, st["initial_mm"]]
    level = st["initial_mm"]
    for ts in starts:
        times += [ts, ts + r]
        values += [level, level + st["step_mm"]]
        level += st["step_mm"]
    end = t0 + st["hold_s"] * st["n_steps"]
    times.append(end)
    values.append(level)
    return PiecewiseLinear(tuple(times), tuple(values)), starts, starts + st["read_s"]


def check(cfg: dict, source: str, disc: Disc) -> None:
    st = cfg["steps"]
    total = st["initial_mm"] + st["n_steps"] * st["step_mm"]
    if total >= disc.height_mm:
        raise ConfigError(
            source,
            "steps.step_mm",
            f"the steps would compress the disc through itself: {st['initial_mm']:g} + {st['n_steps']} x "
            f"{st['step_mm']:g} = {total:g} mm >= its thickness {disc.height_mm:g} mm",
        )
    if st["read_s"] > st["hold_s"]:
        raise ConfigError(
            source,
            "steps.read_s",
            f"{st['read_s']:g} s is after the hold of {st['hold_s']:g} s: a reading must fall within the "
            f"hold, a number in (ramp_s, hold_s] = ({st['ramp_s']:g}, {st['hold_s']:g}]",
        )
    if st["ramp_s"] >= st["read_s"] or st["ramp_s"] >= st["initial_hold_s"]:
        raise ConfigError(
            source,
            "steps.ramp_s",
            f"{st['ramp_s']:g} s: a displacement change must end before the reading and the hold "
            f"(expected a number in (0, min(read_s, initial_hold_s)))",
        )


def build_mesh_for(disc: Disc, refine: int):
    """The disc's mesh: radial elements graded to the draining rim, the layers through the thickness."""
    a = disc.radius_mm
    blocks = []
    layout = z_layout(disc, NZ_CORE, NZ_LAYER) if disc.layered else [(0.0, disc.height_mm, 1, 1.0, "disc")]
    for i, (z0, z1, nz, grade, region) in enumerate(layout):
        names = {"right": "outer", "left": "axis"}
        if i == 0:
            names["bottom"] = "bottom"
        if i == len(layout) - 1:
            names["top"] = "top"
        blk = Block(
            ((0, z0), (a, z0), (a, z1), (0, z1)), NR, nz, R_GRADING, grade, names=names, region=region
        )
        blocks.append(blk.refined(refine))
    return build_mesh(blocks)


def build_model(disc: Disc, history: PiecewiseLinear, refine: int):
    mesh = build_mesh_for(disc, refine)
    dofs = DofMap.for_mesh(mesh)
    top, bottom = mesh.boundary_nodes("top"), mesh.boundary_nodes("bottom")
    bcs = BoundaryConditions()
    bcs.fixed_u += [dofs.u(bottom, 1), dofs.u(mesh.boundary_nodes("axis"), 0)]
    top_z = dofs.u(top, 1)
    bcs.prescribed.append(PrescribedDisplacement(top_z, np.full(top_z.size, -1.0), history))
    bcs.drained_p.append(dofs.p(mesh.boundary_nodes("outer")))
    model = BiphasicModel(mesh, disc.materials, bcs)
    i_top = int(top[np.argmin(mesh.points[top, 0])])
    probes = {
        "u_mm": lambda x, t: -x[2 * i_top + 1],
        "F_N": lambda x, t: -float(np.sum(model.reaction(x, t, top_z))),
    }
    return model, probes


def readings(disc: Disc, st: dict, starts, t_read, u, F, F_before) -> tuple[Table, dict]:
    """The readings table and the fit of E through them.

    Besides the documents' fit, each step's own modulus: the stress change from just before the
    step to its reading over the step's strain, (sigma_read - sigma_before) / (step / L).
    """
    area = np.pi * disc.radius_mm**2
    strain, stress = np.asarray(u) / disc.height_mm, np.asarray(F) / area
    before = np.asarray(F_before) / area
    e, s0 = line_fit(strain, stress, through_origin=st["fit"] == "origin")
    table = Table(
        {
            "step": np.arange(1, len(starts) + 1, dtype=float),
            "t_step_s": np.asarray(starts, float),
            "t_s": np.asarray(t_read, float),
            "u_mm": np.asarray(u, float),
            "strain": strain,
            "F_N": np.asarray(F, float),
            "stress_MPa": stress,
            "fit_stress_MPa": e * strain + s0,
            "stress_before_MPa": before,
            "step_modulus_MPa": (stress - before) / (st["step_mm"] / disc.height_mm),
        }
    )
    form = "stress = E strain + stress_0" if st["fit"] == "line" else "stress = E strain (through the origin)"
    fit = {
        "E_MPa": e,
        "intercept_MPa": s0,
        "method": st["fit"],
        "statement": f"E = slope of the least-squares line {form} through the {len(starts)} readings, "
        f"each {st['read_s']:g} s after its step (001 App. C.1, Tabel C1; the form of the fit is "
        "ours: the documents say only that E was fitted through the points)",
        "residual_rms_MPa": float(np.sqrt(np.mean((stress - (e * strain + s0)) ** 2))),
        "step_modulus_mean_MPa": float(np.mean(table["step_modulus_MPa"])),
    }
    return table, fit


def prepare(cfg: dict, source: str) -> Disc:
    """Every check of a validated scene that needs no solve (ConfigError naming the key)."""
    disc = disc_from_config(cfg["disc"], source)
    check(cfg, source, disc)
    return disc


def _time_scale(disc: Disc) -> float:
    """The slowest radial consolidation (or relaxation) time of the disc's materials."""
    return max(m.characteristic_time_s(disc.radius_mm) for m in disc.materials.values())


def _schedule(
    history: PiecewiseLinear,
    t_read: np.ndarray,
    tc: float,
    solver_cfg: dict,
    source: str,
    count: bool = False,
):
    """The steps of a run (forced through every reading), as the run makes them; with ``count``,
    their number, as the estimate counts them (:func:`~vlab.solve.schedules.count_steps`)."""
    return (count_steps if count else make_schedule)(
        [history], history.times[-1], tc, solver_cfg, STEP_FIRST_REL, forced=list(t_read), source=source
    )


def estimate(cfg: dict, source: str) -> Estimate:
    """The unknowns, time steps and output rows a run needs (nothing solved)."""
    disc = prepare(cfg, source)
    st, solver_cfg = cfg["steps"], cfg["solver"]
    history, _, t_read = protocol(st)
    steps = None
    if solver_cfg.get("local_tolerance") is None:  # else chosen by the error control
        steps = _schedule(history, t_read, _time_scale(disc), solver_cfg, source, count=True)
    dofs = dofs_at(build_mesh_for(disc, 0), solver_cfg["refine"])
    samples = cfg["output"]["n_times"] + 2 * st["n_steps"]
    return Estimate(
        dofs,
        steps,
        samples,
        peak_memory(dofs, samples, LU_BYTES, BYTES_PER_SAMPLE),
        step_keys=("solver.time_refine", "solver.steps_per_level", "solver.dt_max_rel", "steps.n_steps"),
        sample_keys=("output.n_times",),
    )


# peak memory: the confined creep scene's fit (LU_BYTES, imported: the models are of a size)
BYTES_PER_SAMPLE = 1000.0


def run(cfg: dict, source: str) -> RunResult:
    disc = prepare(cfg, source)
    st, solver_cfg = cfg["steps"], cfg["solver"]
    history, starts, t_read = protocol(st)
    model, probes = build_model(disc, history, solver_cfg["refine"])
    t_end = history.times[-1]
    tc = _time_scale(disc)
    forced = list(t_read)
    schedule = _schedule(history, t_read, tc, solver_cfg, source)
    t_before = starts  # the ramp of each step starts here
    t_out = np.union1d(
        output_times(history.breakpoints(), t_end, cfg["output"]["n_times"], OUTPUT_FIRST_REL * tc),
        np.concatenate([t_read, t_before]),
    )
    stats = SolverStats()
    res = integrate(
        model,
        schedule,
        INTEGRATORS[solver_cfg["time_integration"]],
        probes,
        t_out,
        stats=stats,
        adaptive=adaptive_control(solver_cfg, tc, STEP_FIRST_REL, t_end, forced),
        settings=SolverSettings.from_config(solver_cfg),
    )
    u, F = res.values["u_mm"], res.values["F_N"]
    area = np.pi * disc.radius_mm**2
    traces = Table({"t_s": res.t, "u_mm": u, "F_N": F, "stress_MPa": F / area, "strain": u / disc.height_mm})
    idx, ib = np.searchsorted(res.t, t_read), np.searchsorted(res.t, t_before)
    table, fit = readings(disc, st, starts, t_read, u[idx], F[idx], F[ib])
    info = {
        "test": "unconfined step test (001 App. C.1)",
        "fit": fit,
        "material": own_values(disc),
        "characteristic_time_s": tc,
        "n_elements": model.mesh.n_cells,
        "n_dofs": model.dofs.n,
        "steps": stats.steps,
    }
    return RunResult(traces, stats, info, tables={"readings": table})


def record_span(cfg: dict) -> RecordSpan:
    """The record a run writes: from 0 to the end of the last step's hold, initial_hold_s +
    n_steps x hold_s (the schedule's end, :func:`protocol`; :func:`run` outputs both ends)."""
    end = float(protocol(cfg["steps"])[0].times[-1])
    return RecordSpan(0.0, end, ("steps.initial_hold_s", "steps.hold_s", "steps.n_steps"))


register(
    SceneKind(
        "unconfined_steps",
        schema,
        run,
        "unconfined_steps",
        "the documents' unconfined step test (Zwick, 001 App. C.1): E from stress-strain readings",
        estimate,
        record_span,
    )
)
