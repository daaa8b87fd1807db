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
from vlab.solve.sensitivity import StepSensitivity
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

    def advance(self, stepper: TimeStepper) -> tuple[float, float, tuple]:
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
        sensitivity: StepSensitivity | None = None,
        s0: np.ndarray | None = None,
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
        self.sensitivity = sensitivity
        state = (x,)
        if sensitivity is not None:
            s = np.zeros((x.size, sensitivity.m)) if s0 is None else np.asarray(s0, float).copy()
            state = (x, s)
        if self.n_ve:  # branches relaxed at the start
            state = tuple(np.concatenate([a, np.zeros((self.n_ve, *a.shape[1:]))]) for a in state)
        t0 = float(schedule.times[0])
        self.t_end = float(schedule.times[-1])
        self.jumps = [tj for tj in schedule.jumps if t0 <= tj < self.t_end]
        if t0 in self.jumps:
            state = self._instantaneous(state, t0)
        self.t, self.x = t0, state[0]
        self.s = state[1] if sensitivity is not None else None
        # history points: (t, x) or, with sensitivities, (t, x, s) with s (state size, parameters)
        self.history: list[tuple] = [(t0, *state)]
        self.history_before_jump: list[tuple] | None = None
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
        _, tb, state = self.control.advance(self)
        self.step_times.append(tb)
        self.stats.steps += 1
        self.history.append((tb, *state))
        if tb in self.jumps and tb < self.t_end:
            self.history_before_jump = self.history
            state = self._instantaneous(state, tb)
            self.history = [(tb, *state)]
        self.t, self.x = tb, state[0]
        if self.sensitivity is not None:
            self.s = state[1]
        if self.control.finished(self):
            self.status = "finished"

    # ------------------------------------------------------------------ what controls call
    def attempt(self, ta: float, tb: float) -> tuple:
        """The step ta -> tb; a StepFailure halves the failing (sub)step, up to MAX_CUTBACKS times.
        Completed substeps join the history (output times inside the step are interpolated
        between them); the state at tb (``(x,)`` or ``(x, s)``) is returned, not appended."""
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
            self.history.append((b, *x_b))
            self.stats.steps += 1

    # ------------------------------------------------------------------ one implicit step
    def _rhs(self, t: float, g: np.ndarray) -> np.ndarray:
        return np.concatenate([self.model.force(t), g])

    def _solve_step(self, ta: float, tb: float) -> tuple:
        """One step ta -> tb from the newest history points; (x,) or (x, s)."""
        hist, n, nu = self.history, self.n, self.n_u
        dts = [tb - ta] + [hist[j][0] - hist[j - 1][0] for j in range(len(hist) - 1, 0, -1)]
        a = self.integrator.coefficients(dts[: self.integrator.order])
        hsum = np.zeros(n)
        for j in range(1, a.size):
            hsum += (a[j] / a[0]) * hist[-j][1][:n]
        # a step ending on a load jump sees the load just before it (the jump itself is the
        # undrained solve that follows); histories are right-continuous, so read them 1 ulp earlier
        t_load = float(np.nextafter(tb, -np.inf)) if tb in self.jumps else tb
        b = self._rhs(t_load, self.history_op @ hsum)
        x_n = hist[-1][1]
        if self.n_ve:
            b[:nu] += self.ve.force(tb - ta, x_n[:nu], x_n[-self.n_ve :])
        c, dt = 1.0 / a[0], tb - ta
        sol = self.solver.solve(c, b, t_load, dt)
        x_new = sol
        if self.n_ve:
            x_new = np.concatenate([sol, self.ve.update(dt, x_n[:nu], sol[:nu], x_n[-self.n_ve :])])
        if self.sensitivity is None:
            return (x_new,)
        sens = self.sensitivity
        s_new = self.solver.solve_sensitivity(c, dt, sens.step_rhs(c, dt, a, hist, sol))
        if self.n_ve:
            s_new = np.vstack([s_new, sens.ve_update(dt, x_n, hist[-1][2], x_new, s_new)])
        return x_new, s_new

    def _instantaneous(self, before: tuple, t: float) -> tuple:
        """Undrained response to a load jump: Q^T (u+ - u-) + S (p+ - p-) = 0 everywhere, drained
        edges included (the c -> 0 limit of a step, with no fluid crossing any boundary); a
        viscoelastic solid responds with its instantaneous modulus."""
        x_before = before[0]
        nu, n = self.n_u, self.n
        b = self._rhs(t, -(self.history_op @ x_before[:n]))
        if self.ve is not None:
            v = x_before[-self.ve.size :]
            b[:nu] += self.ve.force(None, x_before[:nu], v)
        sol = self.solver.solve(0.0, b, t, None, undrained=True)
        x_after = (
            sol
            if self.ve is None
            else np.concatenate([sol, self.ve.update(None, x_before[:nu], sol[:nu], v)])
        )
        if self.sensitivity is None:
            return (x_after,)
        sens = self.sensitivity
        s_after = self.solver.solve_sensitivity(
            0.0, None, sens.jump_rhs(x_before, before[1], sol), undrained=True
        )
        if self.ve is not None:
            s_after = np.vstack([s_after, sens.ve_update(None, x_before, before[1], x_after, s_after)])
        return x_after, s_after


def interpolation_weights(hist: list[tuple], t: float) -> list[tuple[float, int]]:
    """(weight, history index) of the interpolant at t: quadratic through the point at or after t
    and the two before it, linear when only one is before it, the newest point at or after it."""
    ts = [h[0] for h in hist]
    if len(hist) == 1 or t >= ts[-1]:
        return [(1.0, len(hist) - 1)]
    i = max(1, bisect.bisect_left(ts, t))  # ts[i-1] < t <= ts[i]
    if i == 1:
        w = (t - ts[0]) / (ts[1] - ts[0])
        return [(1 - w, 0), (w, 1)]
    t0, t1, t2 = ts[i - 2 : i + 1]
    l0 = (t - t1) * (t - t2) / ((t0 - t1) * (t0 - t2))
    l1 = (t - t0) * (t - t2) / ((t1 - t0) * (t1 - t2))
    l2 = (t - t0) * (t - t1) / ((t2 - t0) * (t2 - t1))
    return [(l0, i - 2), (l1, i - 1), (l2, i)]


class Interpolant:
    """Entry ``k`` of the history points interpolated at one time, evaluated only where it is
    read: ``x[key]`` combines the points' entries ``key`` (the same sums, element by element, as
    the whole vector's, so a probe reading a few dofs reads the same numbers without the
    interpolation of the whole state); ``np.asarray(x)`` gives the whole of it."""

    __slots__ = ("_terms", "_full", "shape", "size", "ndim")

    def __init__(self, terms: list[tuple[float, np.ndarray]]):
        self._terms = terms
        self._full = None
        a = terms[0][1]
        self.shape, self.size, self.ndim = a.shape, a.size, a.ndim

    def __getitem__(self, key):
        if self._full is not None:
            return self._full[key]
        (w, a), *rest = self._terms
        if not rest:
            return a[key]
        out = w * a[key]
        for w, a in rest:
            out = out + w * a[key]
        return out

    def __len__(self) -> int:
        return self.shape[0]

    def __array__(self, dtype=None, copy=None):
        if self._full is None:
            self._full = self[...] if len(self._terms) > 1 else self._terms[0][1]
        out = self._full if dtype is None else self._full.astype(dtype)
        return out.copy() if copy and out is self._full else out  # never the history's own array

    @classmethod
    def of(cls, hist: list[tuple], weights: list[tuple[float, int]], k: int = 1) -> Interpolant:
        """Entry ``k`` of the history points combined with ``weights`` (:func:`interpolation_weights`)."""
        return cls([(w, hist[i][k]) for w, i in weights])

    def column(self, j: int) -> Interpolant:
        """Column j of a 2-d entry (one parameter's sensitivities), interpolated lazily too."""
        return Interpolant([(w, a[:, j]) for w, a in self._terms])


def interpolant(hist: list[tuple], t: float, k: int = 1) -> Interpolant:
    """Entry ``k`` of the history points (1: the state, 2: its sensitivities) at t, lazily
    (:class:`Interpolant`): quadratic through the point at or after t and the two before it,
    linear when only one is before it."""
    return Interpolant.of(hist, interpolation_weights(hist, t), k)


def interpolate(hist: list[tuple], t: float, k: int = 1) -> np.ndarray:
    """Entry ``k`` of the history points (1: the state, 2: its sensitivities) at t, as an array
    (:func:`interpolant`, whole)."""
    return np.asarray(interpolant(hist, t, k))
