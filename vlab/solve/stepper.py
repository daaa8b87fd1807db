"""The time integrator as a stepper object, in the manner of SciPy's ``OdeSolver``.

A :class:`TimeStepper` advances a model one accepted step per :meth:`TimeStepper.step` and owns
its status (``"running"`` until the end of the schedule, then ``"finished"``) and its history:
the states of the current smooth segment, newest last, which the BDF formula, the adaptive error
estimate and the dense output read.  Which step comes next is the business of a step control:
:class:`FixedSteps` walks a :class:`~vlab.solve.schedules.Schedule`;
:class:`~vlab.solve.adaptive.AdaptiveStepping` chooses steps by a local error estimate.  Output
times are not steps: :func:`interpolate` evaluates the history between them.

A load jump gets an instantaneous (undrained) solve, the exact t = 0+ state of the discrete
model; the history restarts there.  A step whose nonlinear iteration fails is halved, up to
:data:`MAX_CUTBACKS` times; the substeps join the history.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterator

import numpy as np
import scipy.sparse as sp

from vlab.core.errors import SolverError, StepFailure
from vlab.physics.model import BiphasicModel
from vlab.solve.integrators import Integrator
from vlab.solve.schedules import Schedule
from vlab.solve.stats import SolverStats
from vlab.solve.step_solvers import StepSolver

MAX_CUTBACKS = 6  # a failing step is halved at most this many times
HISTORY_KEPT = 3  # states the integrator and the next output times need


class FixedSteps:
    """The steps of a schedule, in order; a step flagged ``restart`` starts a new smooth segment."""

    def __init__(self, schedule: Schedule):
        self._steps: Iterator[tuple[float, float, bool]] = iter(
            [
                (schedule.times[k], schedule.times[k + 1], bool(schedule.restart[k]))
                for k in range(schedule.n_steps)
            ]
        )
        self._next = next(self._steps, None)

    def start(self, stepper: TimeStepper) -> None:
        pass

    def finished(self, stepper: TimeStepper) -> bool:
        return self._next is None

    def advance(self, stepper: TimeStepper) -> tuple[float, float, np.ndarray]:
        ta, tb, restart = self._next
        self._next = next(self._steps, None)
        if restart:
            stepper.history = stepper.history[-1:]
        return ta, tb, stepper.attempt(ta, tb)


class TimeStepper:
    """March ``model`` with ``solver`` and ``integrator`` from ``x0`` over ``schedule``.

    ``x0`` is the model state before the first step (default: at rest); a step solver may carry
    extra state after the model's degrees of freedom (an indenter's travel, contact pressures),
    which the history keeps but the integrator's formula does not read; a viscoelastic model's
    branch displacements are appended (relaxed at the start).  After each :meth:`step`,
    ``t``, ``x`` are the accepted state, ``history`` the segment's states and, if the step ended
    on a load jump, ``history_before_jump`` the states before it (for output times before the
    jump).
    """

    def __init__(
        self,
        model: BiphasicModel,
        solver: StepSolver,
        integrator: Integrator,
        schedule: Schedule,
        stats: SolverStats,
        x0: np.ndarray | None = None,
        control=None,
    ):
        self.model = model
        self.solver = solver
        self.integrator = integrator
        self.schedule = schedule
        self.stats = stats
        self.history_op = sp.hstack([model.Q.T, model.S], format="csr")  # g = Q^T h_u + S h_p
        self.n, self.n_u = model.dofs.n, model.dofs.n_u
        self.ve = model.viscoelastic
        self.n_ve = self.ve.size if self.ve is not None else 0
        x = np.zeros(self.n) if x0 is None else np.asarray(x0, float).copy()
        if self.n_ve:
            x = np.concatenate([x, np.zeros(self.n_ve)])  # branches relaxed at the start
        t0 = float(schedule.times[0])
        self.t_end = float(schedule.times[-1])
        self.jumps = [tj for tj in schedule.jumps if t0 <= tj < self.t_end]
        if t0 in self.jumps:
            x = self._instantaneous(x, t0)
        self.t, self.x = t0, x
        self.history: list[tuple[float, np.ndarray]] = [(t0, x)]
        self.history_before_jump: list[tuple[float, np.ndarray]] | None = None
        self.step_times = [t0]
        self.control = control if control is not None else FixedSteps(schedule)
        self.control.start(self)
        self.status = "finished" if self.control.finished(self) else "running"

    # ------------------------------------------------------------------ the public step
    def step(self) -> None:
        """Advance one accepted step (raises :class:`~vlab.core.errors.SolverError` if it fails
        after its cut-backs)."""
        if self.status != "running":
            raise RuntimeError(f"the stepper is {self.status}")
        self.history = self.history[-HISTORY_KEPT:]
        self.history_before_jump = None
        _, tb, x = self.control.advance(self)
        self.step_times.append(tb)
        self.stats.steps += 1
        self.history.append((tb, x))
        if tb in self.jumps and tb < self.t_end:
            self.history_before_jump = self.history
            x = self._instantaneous(x, tb)
            self.history = [(tb, x)]
        self.t, self.x = tb, x
        if self.control.finished(self):
            self.status = "finished"

    # ------------------------------------------------------------------ what controls call
    def attempt(self, ta: float, tb: float) -> np.ndarray:
        """The step ta -> tb; a StepFailure halves the failing (sub)step, up to MAX_CUTBACKS times.
        Completed substeps join the history (output times inside the step are interpolated
        between them); the state at tb is returned, not appended."""
        pending = [(ta, tb, 0)]
        while True:
            a, b, depth = pending[-1]
            try:
                x_b = self._solve_step(a, b)
            except StepFailure as exc:
                if depth >= MAX_CUTBACKS:
                    raise SolverError(
                        f"step {a:.6g} -> {b:.6g} s failed after {depth} cut-backs: {exc}"
                    ) from None
                self.stats.cutbacks += 1
                self.stats.notes.append(f"step {a:.6g} -> {b:.6g} s cut back: {exc}")
                m = 0.5 * (a + b)
                pending[-1] = (m, b, depth + 1)
                pending.append((a, m, depth + 1))
                continue
            pending.pop()
            if not pending:
                return x_b
            self.history.append((b, x_b))
            self.stats.steps += 1

    # ------------------------------------------------------------------ one implicit step
    def _rhs(self, t: float, g: np.ndarray) -> np.ndarray:
        return np.concatenate([self.model.force(t), g])

    def _solve_step(self, ta: float, tb: float) -> np.ndarray:
        """One step ta -> tb from the newest history points."""
        hist, n, nu = self.history, self.n, self.n_u
        dts = [tb - ta] + [hist[j][0] - hist[j - 1][0] for j in range(len(hist) - 1, 0, -1)]
        a = self.integrator.coefficients(dts[: self.integrator.order])
        hsum = np.zeros(n)
        for j in range(1, a.size):
            hsum += (a[j] / a[0]) * hist[-j][1][:n]
        b = self._rhs(tb, self.history_op @ hsum)
        x_n = hist[-1][1]
        if self.n_ve:
            b[:nu] += self.ve.force(tb - ta, x_n[:nu], x_n[-self.n_ve :])
        sol = self.solver.solve(1.0 / a[0], b, tb, tb - ta)
        if self.n_ve:
            sol = np.concatenate([sol, self.ve.update(tb - ta, x_n[:nu], sol[:nu], x_n[-self.n_ve :])])
        return sol

    def _instantaneous(self, x_before: np.ndarray, t: float) -> np.ndarray:
        """Undrained response to a load jump: Q^T (u+ - u-) + S (p+ - p-) = 0 everywhere, drained
        edges included (the c -> 0 limit of a step, with no fluid crossing any boundary); a
        viscoelastic solid responds with its instantaneous modulus."""
        nu, n = self.n_u, self.n
        b = self._rhs(t, -(self.history_op @ x_before[:n]))
        if self.ve is not None:
            v = x_before[-self.ve.size :]
            b[:nu] += self.ve.force(None, x_before[:nu], v)
        sol = self.solver.solve(0.0, b, t, None, undrained=True)
        if self.ve is None:
            return sol
        return np.concatenate([sol, self.ve.update(None, x_before[:nu], sol[:nu], v)])


def interpolate(hist: list[tuple[float, np.ndarray]], t: float) -> np.ndarray:
    """State at t from the history points around it: quadratic through the point at or after t
    and the two before it, linear when only one is before it."""
    ts = [h[0] for h in hist]
    if len(hist) == 1 or t >= ts[-1]:
        return hist[-1][1]
    i = max(1, bisect.bisect_left(ts, t))  # ts[i-1] < t <= ts[i]
    if i == 1:
        (ta, xa), (tb, xb) = hist[0], hist[1]
        w = (t - ta) / (tb - ta)
        return (1 - w) * xa + w * xb
    (t0, x0), (t1, x1), (t2, x2) = hist[i - 2], hist[i - 1], hist[i]
    l0 = (t - t1) * (t - t2) / ((t0 - t1) * (t0 - t2))
    l1 = (t - t0) * (t - t2) / ((t1 - t0) * (t1 - t2))
    l2 = (t - t0) * (t - t1) / ((t2 - t0) * (t2 - t1))
    return l0 * x0 + l1 * x1 + l2 * x2
