"""A run to a tolerance (``solver.tolerance``) for any scene kind.

The family's members are the scene's own fixed-schedule runs at a mesh level and a time level of
:func:`vlab.solve.schedules.family_schedule`; :mod:`vlab.solve.accuracy` estimates their errors and
chooses which to make and which to deliver.  This module builds the family from a scene's parts
and turns the outcome into the scene's :class:`~vlab.scenes.common.RunResult`, with run.json's
``accuracy`` record: the norm, the estimated error per channel (and its space and time parts),
the choices (mesh level, time level and steps, integrator) and the cost of every member made.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vlab.core.errors import ConfigError, MeshError
from vlab.scenes.common import RunResult
from vlab.solve.accuracy import (
    CostModel,
    Family,
    Member,
    Sample,
    ToleranceUnreachable,
    solve_to_tolerance,
)
from vlab.solve.integrators import INTEGRATORS
from vlab.solve.schedules import Schedule, base_offset, family_schedule, steps_per_level
from vlab.solve.stats import SolverStats

NORM = "max over the output times of |error| / max over the output times of |trace|, per channel"
SPACE_ORDER = 2.0  # Q2/Q1 Taylor-Hood: O(h^2) for pressure and displacement (tests/test_verification.py)
LOWEST_LEVEL = -2  # coarser meshes than refine = 0 serve as neighbours (where the counts divide)
HIGHEST_LEVEL = 6


@dataclass(frozen=True)
class TimeFamily:
    """What a scene's time family is made from: the load histories (breakpoints, ramps, jumps),
    the run's end, the characteristic time and the default first step (fraction of it), the
    times steps must land on (``forced``)."""

    histories: list
    t_end: float
    t_char: float
    first_rel: float
    forced: tuple[float, ...] = ()

    def schedule(self, solver_cfg: dict, integrator: str, r: int) -> Schedule:
        spl = steps_per_level({**solver_cfg, "time_integration": integrator})
        return family_schedule(
            self.histories,
            self.t_end,
            self.t_char,
            solver_cfg,
            self.first_rel,
            spl,
            r,
            forced=list(self.forced),
        )


def mesh_levels(build: Callable[[int], object]) -> tuple[int, int]:
    """(lowest, highest) mesh level the scene can build: coarser than 0 while the element counts
    divide (``build(level)`` raises MeshError when not)."""
    lowest = 0
    for level in range(-1, LOWEST_LEVEL - 1, -1):
        try:
            build(level)
        except MeshError:
            break
        lowest = level
    return lowest, HIGHEST_LEVEL


def run_to_tolerance(
    cfg: dict,
    source: str,
    solve: Callable[[int, Schedule, str], RunResult],
    times: TimeFamily,
    levels: tuple[int, int],
    growth: float,
    cost: CostModel,
) -> RunResult:
    """Make members ``solve(mesh level, schedule, integrator)`` until one is certified to meet the
    tolerance; return it with the ``accuracy`` record (and the effort of all members in its stats)."""
    solver_cfg = cfg["solver"]
    tol = solver_cfg["tolerance"]
    for key in ("step_times_s", "local_tolerance"):
        if solver_cfg.get(key) is not None:
            raise ConfigError(source, f"solver.{key}", "excludes solver.tolerance (which chooses the steps)")
    configured = solver_cfg["time_integration"]
    integrators = [configured]
    if solver_cfg["choose_integrator"]:
        integrators += [i for i in INTEGRATORS if i != configured]
    r_min = {i: -base_offset(steps_per_level({**solver_cfg, "time_integration": i})) for i in integrators}
    cpu: dict[Member, float] = {}

    def run(m: Member) -> Sample:
        t0, c0 = time.perf_counter(), time.process_time()
        res = solve(m.level, times.schedule(solver_cfg, m.integrator, m.r), m.integrator)
        cpu[m] = time.process_time() - c0
        tr = res.table()
        st = res.stats
        return Sample(
            m,
            {c: np.asarray(tr[c], float) for c in tr.columns if c != "t_s"},
            st.steps,
            st.solves,
            st.factorizations,
            st.n_dofs,
            time.perf_counter() - t0,
            res,
        )

    fam = Family(
        run,
        {i: times.schedule(solver_cfg, i, r_min[i]).n_steps for i in integrators},
        r_min,
        integrators,
        {"space": SPACE_ORDER, **{i: float(INTEGRATORS[i].order) for i in integrators}},
        levels,
        growth,
        pilot_level=levels[0] + 1,
        budget_s=solver_cfg["budget_s"],
        cost=cost,
    )
    try:
        out = solve_to_tolerance(fam, tol)
    except ToleranceUnreachable as exc:
        raise ConfigError(source, "solver.tolerance", str(exc)) from None
    best = fam.samples[out.member]
    res: RunResult = best.result
    stats = SolverStats(n_dofs=res.stats.n_dofs)
    for m in out.made:
        stats.add(fam.samples[m].result.stats)
    info = dict(res.info)
    info["accuracy"] = record(fam, out, tol, configured, times, solver_cfg, cpu)
    tables = {k: res.table(k) for k in res.table_names}
    return RunResult(res.table(), stats, info, tables, res.fields, res.step_times)


def record(
    fam: Family, out, tol: float, configured: str, times: TimeFamily, solver_cfg: dict, cpu: dict
) -> dict:
    """run.json's ``accuracy`` record of a run to a tolerance."""
    m = out.member
    best = fam.samples[m]
    spl = steps_per_level({**solver_cfg, "time_integration": m.integrator})
    return {
        "tolerance": tol,
        "norm": NORM,
        **out.estimate.record(),
        "choice": {
            **m.describe(),
            "configured_integrator": configured,
            "steps": best.steps,
            "steps_per_doubling": spl * 2.0**m.r,
            "n_dofs": best.n_dofs,
            "forced_step_times_s": list(times.forced),
        },
        "estimator": "Richardson: one mesh level coarser on the same steps (space), half the steps "
        "on the same mesh (time); orders observed from a second coarser member",
        "cost": {
            "members": len(out.made),
            "wall_s": float(sum(fam.samples[x].wall_s for x in out.made)),
            "cpu_s": float(sum(cpu[x] for x in out.made)),
            "predicted_s": float(sum(fam.samples[x].work_s(fam.cost) for x in out.made)),
            "delivered_wall_s": float(best.wall_s),
            "steps": int(sum(fam.samples[x].steps for x in out.made)),
        },
        "members": [
            {
                **x.describe(),
                "steps": fam.samples[x].steps,
                "n_dofs": fam.samples[x].n_dofs,
                "wall_s": round(fam.samples[x].wall_s, 4),
                "cpu_s": round(cpu[x], 4),
                "predicted_s": round(fam.samples[x].work_s(fam.cost), 4),
            }
            for x in out.made
        ],
        "rejected": [x.describe() for x in out.failed],
    }
