"""Verification scenes: confined and unconfined compression of a cylindrical specimen.

Confined compression: rigid impervious bottom and confining wall, drained top
loaded through a porous platen, either by a stress (creep) or a displacement
(relaxation).  Unconfined compression: frictionless impervious platens, free
draining lateral surface, displacement control.  Both have analytical
solutions (:mod:`vlab.physics.analytic`).

Traces use compression-positive signs: ``u_top_mm`` is the downward top
displacement, ``p_bottom_MPa`` the pore pressure at the bottom centre,
``sigma_top_MPa`` the compressive total stress on the top, ``F_N`` the axial
compressive force, ``ur_edge_mm`` the outward radial displacement of the rim.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from vlab.core.errors import ConfigError, MeshError
from vlab.fem.assembly import DofMap
from vlab.fem.mesh import Block, BoundaryLayer, Mesh, build_mesh
from vlab.io.config import Field
from vlab.io.table import Table
from vlab.physics.materials import Biphasic
from vlab.physics.model import (
    BiphasicModel,
    BoundaryConditions,
    NodalLoad,
    PrescribedDisplacement,
    pressure_load,
)
from vlab.scenes.accuracy import TimeFamily, mesh_levels, run_to_tolerance
from vlab.scenes.common import (
    MAX_SIZE_MM,
    MAX_TIME_S,
    MIN_SIZE_MM,
    OUTPUT_SCHEMA,
    SOLVER_SCHEMA,
    Estimate,
    RunResult,
    dofs_at,
    field_subset,
    load_history,
    material_from_config,
    material_schema,
    peak_memory,
)
from vlab.scenes.registry import RecordSpan, SceneKind, register
from vlab.scenes.sensitivities import check_parameters, derivatives, sensitivity_table
from vlab.scenes.verification_analytic import (  # noqa: F401 (re-exported: the kind's API)
    analytic_errors,
    analytic_reference,
    analytic_scales,
    moduli,
)
from vlab.solve.accuracy import CostModel
from vlab.solve.integrate import drained_solve, integrate
from vlab.solve.integrators import INTEGRATORS
from vlab.solve.linear import SolverSettings
from vlab.solve.schedules import adaptive_control, count_steps, make_schedule, output_times
from vlab.solve.sensitivity import StepSensitivity
from vlab.solve.stats import SolverStats

# base element counts at refine = 0 (doubled per level), with a boundary layer of small
# elements at the drained surface, where a load change starts a thin diffusion layer
CONFINED_NR = 1  # the solution is uniform in r
CONFINED_NZ = 48
CONFINED_GRADING = BoundaryLayer(first=0.002, growth=1.2, at="end")
UNCONFINED_NR = 48
UNCONFINED_GRADING = BoundaryLayer(first=0.002, growth=1.2, at="end")
# first step after a load change, as a fraction of the characteristic time
STEP_FIRST_REL = 1e-5
# first output time after a load change, as a fraction of the characteristic time
OUTPUT_FIRST_REL = 1e-4
# the cost of a run from its counts (process seconds on the 2-core reference machine, fitted to
# members of the creep and relaxation scenes at mesh levels -2 to 4: within 40 %)
COST = CostModel(run=0.03, step=2.3e-5, solve=1.1e-7, factorization=2.2e-8, dof=1.4e-5)

# the largest target, ours (an assumption of vlab's), generous around the shipped cases (0.02 MPa
# or 2 %) so that the solver's round-off stays far from the results (a target of 1e300 overflowed);
# the sizes and times are bounded as every scene kind's (vlab.scenes.common.MAX_SIZE_MM, ...)
MAX_TARGET = 1e3  # MPa of stress, or an axial strain (a strain of at most 1 is the physical one)

_LOAD = {
    "control": Field(
        "str",
        choices=("stress", "strain"),
        doc="confined: stress (creep) or strain (relaxation); unconfined: strain",
    ),
    "target": Field(
        "float",
        lo=0.0,
        lo_open=True,
        hi=MAX_TARGET,
        doc="compressive stress in MPa (stress control) or compressive axial strain",
    ),
    "ramp_s": Field("float", lo=0.0, hi=MAX_TIME_S, doc="ramp duration; 0 means a step"),
    "hold_s": Field("float", lo=0.0, lo_open=True, hi=MAX_TIME_S, doc="time held after the ramp"),
}


def _schema(kind: str) -> dict:
    return {
        "kind": Field("str", choices=(kind,)),
        "description": Field("str", ""),
        "specimen": {
            "radius_mm": Field("float", lo=MIN_SIZE_MM, hi=MAX_SIZE_MM),
            "height_mm": Field("float", lo=MIN_SIZE_MM, hi=MAX_SIZE_MM),
        },
        "material": dict(material_schema()),
        "load": dict(_LOAD),
        "output": {
            **OUTPUT_SCHEMA,
            "times_s": Field(
                "floats",
                None,
                lo=0.0,
                nullable=True,
                doc="explicit output times (increasing, within the run), replacing the "
                "n_times log-spaced ones",
            ),
        },
        "solver": dict(SOLVER_SCHEMA),
    }


@dataclass(frozen=True)
class CompressionScene:
    """A validated verification scene."""

    kind: str
    radius_mm: float
    height_mm: float
    material: Biphasic
    control: str
    target: float
    ramp_s: float
    hold_s: float
    config: dict

    @property
    def t_end(self) -> float:
        return self.ramp_s + self.hold_s

    @property
    def confined(self) -> bool:
        return self.kind == "confined_compression"

    @property
    def characteristic_time_s(self) -> float:
        """H^2 / (H_A k) (confined) or a^2 / (H_A k) (unconfined), or the longest relaxation
        time of a viscoelastic solid if that is longer."""
        return self.material.characteristic_time_s(self.height_mm if self.confined else self.radius_mm)


def scene_from_config(cfg: dict, source: str) -> CompressionScene:
    kind = cfg["kind"]
    ld = cfg["load"]
    if kind == "unconfined_compression" and ld["control"] != "strain":
        raise ConfigError(
            source, "load.control", "unconfined compression is displacement controlled; expected 'strain'"
        )
    if kind == "confined_compression" and ld["control"] == "strain" and ld["ramp_s"] == 0:
        raise ConfigError(
            source,
            "load.ramp_s",
            "a step strain of an incompressible confined "
            "mixture needs infinite stress; expected a number in (0, inf) for relaxation",
        )
    if ld["control"] == "strain" and ld["target"] >= 1.0:
        raise ConfigError(
            source,
            "load.target",
            f"{ld['target']!r} is outside the allowed range for a strain: a number in (0, 1)",
        )
    mat = material_from_config(cfg["material"], source)
    sp_ = cfg["specimen"]
    return CompressionScene(
        kind,
        sp_["radius_mm"],
        sp_["height_mm"],
        mat,
        ld["control"],
        ld["target"],
        ld["ramp_s"],
        ld["hold_s"],
        cfg,
    )


def mesh_for(scene: CompressionScene, refine: int, axes: str = "xy") -> Mesh:
    """The specimen's mesh at level ``refine`` along ``axes`` (x = r, y = z)."""
    a, h = scene.radius_mm, scene.height_mm
    names = {"bottom": "bottom", "right": "outer", "top": "top", "left": "axis"}
    if scene.confined:
        blk = Block(
            ((0, 0), (a, 0), (a, h), (0, h)), CONFINED_NR, CONFINED_NZ, 1.0, CONFINED_GRADING, names=names
        )
    else:
        blk = Block(((0, 0), (a, 0), (a, h), (0, h)), UNCONFINED_NR, 1, UNCONFINED_GRADING, 1.0, names=names)
    return build_mesh([blk.refined(refine, axes)])


def varying_axis(scene: CompressionScene) -> str:
    """The one direction the solution varies in: z for confined compression (u_r = 0, every
    field uniform in r), r for unconfined compression between frictionless platens (u_z linear
    in z, u_r and p uniform in z): one element along the other direction is exact, so the
    tolerance mode refines only this one (tests/test_accuracy.py checks it)."""
    return "y" if scene.confined else "x"


def build_model(
    scene: CompressionScene, refine: int = 0, transient: bool = True, axes: str = "xy"
) -> tuple[BiphasicModel, dict]:
    """The discrete model and its probes (functions of the state and time)."""
    mesh = mesh_for(scene, refine, axes)
    dofs = DofMap.for_mesh(mesh)
    bottom, top = mesh.boundary_nodes("bottom"), mesh.boundary_nodes("top")
    axis, outer = mesh.boundary_nodes("axis"), mesh.boundary_nodes("outer")
    history = load_history(scene.ramp_s, scene.hold_s)
    bcs = BoundaryConditions()
    bcs.fixed_u += [dofs.u(bottom, 1), dofs.u(axis, 0)]
    if scene.confined:
        bcs.fixed_u.append(dofs.u(outer, 0))
        bcs.drained_p.append(dofs.p(top))
        if scene.control == "stress":
            f = pressure_load(mesh, dofs, "top", scene.target)
            bcs.loads.append(NodalLoad(f, history))
        else:
            top_z = dofs.u(top, 1)
            bcs.prescribed.append(
                PrescribedDisplacement(top_z, np.full(top_z.size, -scene.target * scene.height_mm), history)
            )
    else:
        top_z = dofs.u(top, 1)
        bcs.prescribed.append(
            PrescribedDisplacement(top_z, np.full(top_z.size, -scene.target * scene.height_mm), history)
        )
        bcs.drained_p.append(dofs.p(outer))
    model = BiphasicModel(mesh, {"default": scene.material}, bcs, transient=transient)

    return model, _probes(scene, model)[0]


def _probes(scene: CompressionScene, model: BiphasicModel, derivs: list | None = None) -> tuple[dict, dict]:
    """The traces' probes (functions of the state and time) and, for the parameters of ``derivs``
    (:class:`~vlab.physics.sensitivity.ModelDerivative`), their sensitivities (functions of the
    state, its sensitivity, the time and the parameter's index)."""
    mesh, dofs = model.mesh, model.dofs
    pts = mesh.points
    top, bottom = mesh.boundary_nodes("top"), mesh.boundary_nodes("bottom")
    i_top_axis = int(top[np.argmin(pts[top, 0])])
    i_bottom_axis = int(bottom[np.argmin(pts[bottom, 0])])
    i_rim = int(top[np.argmax(pts[top, 0])])
    pb = int(dofs.p([i_bottom_axis])[0])
    uz_top = 2 * i_top_axis + 1
    top_z = dofs.u(top, 1)
    area = np.pi * scene.radius_mm**2
    history = load_history(scene.ramp_s, scene.hold_s)
    derivs = derivs or []

    def compressive_force(x: np.ndarray, t: float) -> float:
        return -float(np.sum(model.reaction(x, t, top_z)))

    def compressive_force_s(x: np.ndarray, s: np.ndarray, t: float, j: int) -> float:
        return -float(np.sum(model.reaction_derivative(x, s, derivs[j], top_z)))

    probes = {"u_top_mm": lambda x, t: -x[uz_top]}
    sens = {"u_top_mm": lambda x, s, t, j: -s[uz_top]}
    if scene.confined:
        probes["p_bottom_MPa"] = lambda x, t: x[pb]
        sens["p_bottom_MPa"] = lambda x, s, t, j: s[pb]
        if scene.control == "stress":
            probes["sigma_top_MPa"] = lambda x, t: scene.target * history(t)
            sens["sigma_top_MPa"] = lambda x, s, t, j: 0.0
        else:
            probes["sigma_top_MPa"] = lambda x, t: compressive_force(x, t) / area
            sens["sigma_top_MPa"] = lambda x, s, t, j: compressive_force_s(x, s, t, j) / area
        order = ("u_top_mm", "p_bottom_MPa", "sigma_top_MPa")
    else:
        probes["F_N"] = compressive_force
        sens["F_N"] = compressive_force_s
        probes["ur_edge_mm"] = lambda x, t: x[2 * i_rim]
        sens["ur_edge_mm"] = lambda x, s, t, j: s[2 * i_rim]
        order = ("F_N", "u_top_mm", "ur_edge_mm")
    return {k: probes[k] for k in order}, {k: sens[k] for k in order}


def run(cfg: dict, source: str) -> RunResult:
    scene = scene_from_config(cfg, source)
    solver_cfg = cfg["solver"]
    if cfg["output"]["equilibrium_only"]:
        return _equilibrium(scene, solver_cfg["refine"])
    tc = scene.characteristic_time_s
    history = load_history(scene.ramp_s, scene.hold_s)
    if solver_cfg["tolerance"] is not None:
        return _to_tolerance(scene, cfg, source, history)
    schedule = make_schedule([history], scene.t_end, tc, solver_cfg, STEP_FIRST_REL, source=source)
    control = adaptive_control(solver_cfg, tc, STEP_FIRST_REL, scene.t_end)
    return _solve(
        scene, cfg, source, solver_cfg["refine"], "xy", schedule, solver_cfg["time_integration"], control
    )


def _to_tolerance(scene: CompressionScene, cfg: dict, source: str, history) -> RunResult:
    """The run to ``solver.tolerance``: members of the family refined along the varying axis."""
    axis = varying_axis(scene)

    return run_to_tolerance(
        cfg,
        source,
        lambda level, sched, integrator: _solve(scene, cfg, source, level, axis, sched, integrator),
        TimeFamily([history], scene.t_end, scene.characteristic_time_s, STEP_FIRST_REL),
        levels=mesh_levels(lambda level: mesh_for(scene, level, axis)),
        growth=2.0,
        cost=COST,
    )


def _solve(
    scene: CompressionScene,
    cfg: dict,
    source: str,
    refine: int,
    axes: str,
    schedule,
    integrator: str,
    control=None,
) -> RunResult:
    """One time march of the scene at mesh level ``refine`` (along ``axes``) over ``schedule``."""
    solver_cfg = cfg["solver"]
    model, probes = build_model(scene, refine, axes=axes)
    tc = scene.characteristic_time_s
    history = load_history(scene.ramp_s, scene.hold_s)
    t_out = output_times(history.breakpoints(), scene.t_end, cfg["output"]["n_times"], OUTPUT_FIRST_REL * tc)
    if cfg["output"]["times_s"] is not None:
        t_out = np.asarray(cfg["output"]["times_s"], float)
        if t_out.size < 1 or np.any(np.diff(t_out) <= 0) or t_out[-1] > scene.t_end * (1 + 1e-12):
            raise ConfigError(
                source, "output.times_s", f"expected increasing times in [0, {scene.t_end:g}] s"
            )
    ftimes = field_subset(t_out, cfg["output"]["n_field_times"]) if cfg["output"]["fields"] else None
    stats = SolverStats()
    paths = check_parameters(cfg, source, ("material",))
    sens = sprobes = None
    if paths:
        derivs = derivatives(
            model, cfg, paths, lambda c: {"default": material_from_config(c["material"], source)}
        )
        sens, sprobes = StepSensitivity(model, derivs), _probes(scene, model, derivs)[1]
    res = integrate(
        model,
        schedule,
        INTEGRATORS[integrator],
        probes,
        t_out,
        field_times=ftimes,
        stats=stats,
        adaptive=control,
        settings=SolverSettings.from_config(solver_cfg),
        sensitivity=sens,
        sensitivity_probes=sprobes,
    )
    traces = Table({"t_s": res.t, **res.values})
    tables = {"sensitivities": sensitivity_table(res.t, res.sensitivities, paths)} if paths else {}
    info = {
        "characteristic_time_s": tc,
        "n_elements": model.mesh.n_cells,
        "n_dofs": model.dofs.n,
        "steps": stats.steps,
        "distinct_step_sizes": schedule.distinct_dts() if control is None else None,
    }
    fields = None
    if ftimes is not None:
        from vlab.fem.fields import FieldSeries

        fields = FieldSeries.from_states(model, res.fields)
    return RunResult(traces, stats, info, tables, fields=fields, step_times=res.step_times)


def _equilibrium(scene: CompressionScene, refine: int) -> RunResult:
    """The drained equilibrium at the final load: one elastic solve, no time march."""
    stats = SolverStats()
    t0 = time.perf_counter()
    model, probes = build_model(scene, refine, transient=False)
    x = drained_solve(model, scene.t_end, stats)
    stats.assembly_s = model.assembly_s
    stats.wall_s = time.perf_counter() - t0
    row = {"t_s": [scene.t_end], **{k: [float(f(x, scene.t_end))] for k, f in probes.items()}}
    info = {"equilibrium_only": True, "n_dofs": model.dofs.n_u, "steps": 0}
    return RunResult(Table(row), stats, info)


# ------------------------------------------------------------------ analytical references


def estimate(cfg: dict, source: str) -> Estimate:
    """The unknowns, time steps and output rows a run needs (nothing solved)."""
    scene = scene_from_config(cfg, source)
    solver_cfg = cfg["solver"]
    try:
        mesh0 = mesh_for(scene, 0)
    except MeshError as exc:  # a bound alone does not exclude it: the aspect ratio of two bounded keys
        raise ConfigError(
            source,
            "specimen.radius_mm, specimen.height_mm",
            f"= {scene.radius_mm:g}, {scene.height_mm:g} mm cannot be meshed: {exc}",
        ) from None
    dofs = dofs_at(mesh0, solver_cfg["refine"])
    if cfg["output"]["equilibrium_only"]:
        return Estimate(dofs, 0, 1, peak_memory(dofs, 1, LU_BYTES, BYTES_PER_SAMPLE))
    steps = None
    if solver_cfg.get("tolerance") is None:
        history = load_history(scene.ramp_s, scene.hold_s)
        tc = scene.characteristic_time_s
        steps = count_steps([history], scene.t_end, tc, solver_cfg, STEP_FIRST_REL, source=source)
    samples = cfg["output"]["n_times"]
    return Estimate(
        dofs,
        steps,
        samples,
        peak_memory(dofs, samples, LU_BYTES, BYTES_PER_SAMPLE),
        step_keys=("solver.time_refine", "solver.steps_per_level", "solver.dt_max_rel"),
        sample_keys=("output.n_times",),
    )


# peak memory fitted to the confined creep scene's measured peaks (/usr/bin/time; estimated
# unknowns): 680 (refine 0) 77 MB, 10880 (2) 186 MB, 174080 (4) more than 3.6 GB (still growing
# after 20 minutes); the output is a few hundred rows of a few values
LU_BYTES = (1028.0, 1.247)
BYTES_PER_SAMPLE = 1000.0


def record_span(cfg: dict) -> RecordSpan:
    """The record a run writes: [0, load.ramp_s + load.hold_s], or its own output.times_s."""
    own = cfg["output"].get("times_s")
    if own:
        return RecordSpan(float(own[0]), float(own[-1]), ("output.times_s",))
    t_end = float(cfg["load"]["ramp_s"] + cfg["load"]["hold_s"])
    return RecordSpan(0.0, t_end, ("load.ramp_s", "load.hold_s"))


register(
    SceneKind(
        "confined_compression",
        lambda: _schema("confined_compression"),
        run,
        "verification",
        "confined compression (Terzaghi) creep or relaxation",
        estimate,
        record_span,
    )
)
register(
    SceneKind(
        "unconfined_compression",
        lambda: _schema("unconfined_compression"),
        run,
        "verification",
        "unconfined compression relaxation (Armstrong et al. 1984)",
        estimate,
        record_span,
    )
)
