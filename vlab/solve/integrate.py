"""The thin driver over the stepper: probe values (and states for fields) at requested output
times, and the drained equilibrium solve.

Output is decoupled from the steps: probe values are interpolated at the output times from the
stepper's history (quadratic within a smooth segment, linear on the first step after a restart);
nothing but that history is kept in memory.  A probe linear in the state (:class:`LinearProbe`,
:class:`LinearSensitivityProbe`: a gauge, the indenter's travel) is evaluated once per history
point and its values interpolated, the same interpolant applied in the other order; any other
probe reads the interpolated state where it needs it.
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
from vlab.solve.stepper import Interpolant, TimeStepper, interpolation_weights

Probe = Callable[[np.ndarray, float], float]
# a probe's sensitivity: (state x, its sensitivity s to parameter j, time, j) -> d(probe)/d(theta_j)
SensitivityProbe = Callable[[np.ndarray, np.ndarray, float, int], float]


@dataclass(frozen=True)
class LinearProbe:
    """A probe linear in the state: ``scale * (weights @ x[index]) + offset``."""

    index: np.ndarray
    weights: np.ndarray
    scale: float = 1.0
    offset: float = 0.0

    def __call__(self, x: np.ndarray, t: float = 0.0) -> float:
        return self.scale * float(self.weights @ x[self.index]) + self.offset

    def at(self, x: np.ndarray) -> float:
        return self(x)


@dataclass(frozen=True)
class LinearSensitivityProbe:
    """The sensitivities of a probe linear in the state: to parameter j,
    ``scale * (weights @ s[index, j]) - offsets[j]`` (``offsets``: the sensitivities of a
    subtracted reference, as the travel's start; None: none)."""

    index: np.ndarray
    weights: np.ndarray
    scale: float = 1.0
    offsets: np.ndarray | None = None

    def __call__(self, x: np.ndarray, s: np.ndarray, t: float, j: int) -> float:
        v = self.scale * float(self.weights @ s[self.index])
        return v - float(self.offsets[j]) if self.offsets is not None else v

    def at(self, s: np.ndarray) -> np.ndarray:
        """(m,) for every parameter at once from the (n, m) sensitivities s."""
        v = self.scale * (self.weights @ s[self.index])
        return v - self.offsets if self.offsets is not None else v


class _PointValues:
    """The linear probes' values at the history points, each point's computed once."""

    def __init__(self, probes: list, k: int):
        self.probes, self.k = probes, k
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def keep(self, hist: list[tuple]) -> None:
        """Forget the points no longer in the history ``hist``."""
        if not self._cache:
            return
        live = {id(h[self.k]) for h in hist}
        for key in [key for key in self._cache if key not in live]:
            del self._cache[key]

    def at(self, hist: list[tuple], weights: list[tuple[float, int]]) -> np.ndarray:
        """The probes' values interpolated with ``weights`` (:func:`interpolation_weights`)."""
        out = None
        for w, i in weights:
            a = hist[i][self.k]
            hit = self._cache.get(id(a))
            if hit is None:
                hit = self._cache[id(a)] = (a, np.array([p.at(a) for p in self.probes]))
            out = w * hit[1] if out is None else out + w * hit[1]
        return out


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
    linear = [i for i, k in enumerate(names) if isinstance(probes[k], LinearProbe)]
    other = [i for i in range(len(names)) if i not in set(linear)]
    lin_values = _PointValues([probes[names[i]] for i in linear], 1)
    s_names = list(sprobes)
    s_linear = [k for k in s_names if isinstance(sprobes[k], LinearSensitivityProbe)]
    s_other = [k for k in s_names if k not in set(s_linear)]
    s_values = _PointValues([sprobes[k] for k in s_linear], 2)
    i_out = 0

    def emit_until(t_hi: float, hist: list[tuple[float, np.ndarray]], before: bool = False) -> None:
        """Record every output time <= t_hi (< t_hi with ``before``: the states just before a load
        jump at t_hi; the jump's own time reads the state after it) from the history ``hist``."""
        nonlocal i_out
        tol = 1e-12 * max(1.0, abs(t_hi))
        lin_values.keep(hist)
        s_values.keep(hist)
        while i_out < t_out.size and (t_out[i_out] < t_hi - tol if before else t_out[i_out] <= t_hi + tol):
            tt = t_out[i_out]
            weights = interpolation_weights(hist, tt)  # one interpolant for every probe
            xx = Interpolant.of(hist, weights)  # evaluated where the probes read it
            if linear:
                v = lin_values.at(hist, weights)
                for n_, i in enumerate(linear):
                    if i_out % stride[i] == 0:
                        out[i_out, i] = v[n_]
            for i in other:
                if i_out % stride[i] == 0:
                    out[i_out, i] = probes[names[i]](xx, tt)
            if sprobes:
                if s_linear:
                    sv = s_values.at(hist, weights)
                    for n_, k in enumerate(s_linear):
                        sens_out[k][i_out] = sv[n_]
                if s_other:
                    ss = Interpolant.of(hist, weights, 2)
                    for k in s_other:
                        sens_out[k][i_out] = [sprobes[k](xx, ss.column(j), tt, j) for j in range(m)]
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
