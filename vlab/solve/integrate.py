"""The thin driver over the stepper: probe values (and states for fields) at requested output
times, and the drained equilibrium solve.

Output is decoupled from the steps: probe values are interpolated at the output times from the
stepper's history (quadratic within a smooth segment, linear on the first step after a restart);
nothing but that history is kept in memory.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla

from vlab.core import progress
from vlab.physics.model import BiphasicModel
from vlab.solve.integrators import Integrator
from vlab.solve.linear import SolverSettings
from vlab.solve.schedules import Schedule
from vlab.solve.sensitivity import StepSensitivity
from vlab.solve.stats import SolverStats
from vlab.solve.step_solvers import NewtonStepSolver, StepSolver
from vlab.solve.stepper import TimeStepper, interpolant

Probe = Callable[[np.ndarray, float], float]
# a probe's sensitivity: (state x, its sensitivity s to parameter j, time, j) -> d(probe)/d(theta_j)
SensitivityProbe = Callable[[np.ndarray, np.ndarray, float, int], float]


@dataclass
class SolveResult:
    """What :func:`integrate` returns: output times ``t``, probe ``values`` there, the ``fields``
    (time, state) asked for, the solver ``stats``, the ``final_state`` and the ``step_times``;
    with sensitivities, ``sensitivities[probe]`` is (len(t), parameters) of d(probe)/d(theta)."""

    t: np.ndarray
    values: dict[str, np.ndarray]
    fields: list[tuple[float, np.ndarray]]
    stats: SolverStats
    final_state: np.ndarray
    step_times: np.ndarray
    sensitivities: dict[str, np.ndarray] | None = None


def integrate(
    model: BiphasicModel,
    schedule: Schedule,
    integrator: Integrator,
    probes: dict[str, Probe],
    t_out: np.ndarray,
    x0: np.ndarray | None = None,
    field_times: np.ndarray | None = None,
    step_solver: StepSolver | None = None,
    stats: SolverStats | None = None,
    strides: dict[str, int] | None = None,
    adaptive=None,
    settings: SolverSettings | None = None,
    sensitivity: StepSensitivity | None = None,
    sensitivity_probes: dict[str, SensitivityProbe] | None = None,
    s0: np.ndarray | None = None,
) -> SolveResult:
    """March the model through ``schedule``; return probe values at ``t_out``.

    ``field_times`` (a subset of output times) asks for full states to be kept there, for
    field output.  ``x0`` is the state before the first step (default: at rest).  ``strides``
    evaluates costly probes only at every n-th output time (NaN elsewhere).  With ``adaptive``
    (an :class:`~vlab.solve.adaptive.AdaptiveStepping`) the steps are chosen by local error
    control; the schedule then only supplies the segment boundaries (load changes).
    ``settings`` configure the step solver made here when none is given.  ``sensitivity``
    carries ds/dtheta along the march (from ``s0``, default zero) and ``sensitivity_probes``
    turn it into the probes' sensitivities at the output times.
    """
    wall0 = time.perf_counter()
    stats = stats or SolverStats()
    stats.assembly_s += model.assembly_s
    if step_solver is None:
        step_solver = (NewtonStepSolver if model.nonlinear_permeability else StepSolver)(
            model, stats, settings
        )
    stepper = TimeStepper(
        model, step_solver, integrator, schedule, stats, x0, control=adaptive, sensitivity=sensitivity, s0=s0
    )
    sprobes = sensitivity_probes if sensitivity is not None else {}
    m = sensitivity.m if sensitivity is not None else 0
    sens_out = {k: np.full((np.size(t_out), m), np.nan) for k in sprobes}
    t_out = np.asarray(t_out, float)
    field_set = set(np.round(np.asarray(field_times if field_times is not None else []), 12))
    names = list(probes)
    out = np.full((t_out.size, len(names)), np.nan)
    fields: list[tuple[float, np.ndarray]] = []
    stride = [max(1, (strides or {}).get(k, 1)) for k in names]
    i_out = 0

    def emit_until(t_hi: float, hist: list[tuple[float, np.ndarray]], before: bool = False) -> None:
        """Record every output time <= t_hi (< t_hi with ``before``: the states just before a load
        jump at t_hi; the jump's own time reads the state after it) from the history ``hist``."""
        nonlocal i_out
        tol = 1e-12 * max(1.0, abs(t_hi))
        while i_out < t_out.size and (t_out[i_out] < t_hi - tol if before else t_out[i_out] <= t_hi + tol):
            tt = t_out[i_out]
            xx = interpolant(hist, tt)  # evaluated where the probes read it
            out[i_out] = [probes[k](xx, tt) if i_out % s == 0 else np.nan for k, s in zip(names, stride)]
            if sprobes:
                ss = interpolant(hist, tt, 2)
                for k, f in sprobes.items():
                    sens_out[k][i_out] = [f(xx, ss.column(j), tt, j) for j in range(m)]
            if round(tt, 12) in field_set:
                fields.append((tt, np.array(xx)))
            i_out += 1

    emit_until(stepper.t, stepper.history)
    while stepper.status == "running":
        stepper.step()
        if stepper.history_before_jump is not None:
            emit_until(stepper.t, stepper.history_before_jump, before=True)
        emit_until(stepper.t, stepper.history)
        progress.advance(stepper.t, float(schedule.times[-1]))
    stats.wall_s += time.perf_counter() - wall0
    values = {k: out[:, i] for i, k in enumerate(names)}
    return SolveResult(
        t_out, values, fields, stats, stepper.x, np.array(stepper.step_times), sens_out if sprobes else None
    )


def drained_solve(model: BiphasicModel, t: float, stats: SolverStats | None = None) -> np.ndarray:
    """Equilibrium (fully drained) state at load level t: K u = f, p = 0."""
    stats = stats or SolverStats()
    t0 = time.perf_counter()
    free, fixed = model.u_free, model.u_fixed
    x = model.dirichlet_values(t)
    u = x[: model.dofs.n_u]
    K = model.K
    b = model.force(t)[free] - K[free][:, fixed] @ u[fixed]
    lu = spla.splu(K[free][:, free].tocsc())
    stats.factorizations += 1
    u[free] = lu.solve(b)
    stats.solves += 1
    x[: model.dofs.n_u] = u
    x[model.dofs.n_u :] = 0.0
    stats.wall_s += time.perf_counter() - t0
    return x
