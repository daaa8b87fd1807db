"""Accuracy-driven step control: a local error estimate chooses the steps of a
:class:`~vlab.solve.stepper.TimeStepper` (``solver.tolerance``)."""

from __future__ import annotations

import math

import numpy as np

from vlab.solve.schedules import Schedule


class AdaptiveStepping:
    """Step-size control by a local error estimate (Milne's device).

    After each step the solution is compared with the polynomial extrapolation of
    the previous steps (linear for backward Euler, quadratic for BDF2); the local
    error is about ``C`` times their difference (C = 1/3 and 2/11 for equal steps).
    Its root-mean-square norm is taken relative to the largest displacement and
    pressure seen so far;
    a step is accepted when that norm is below ``tolerance``, and the next step is
    ``SAFETY (tol / err)^(1 / (p + 1))`` times the current one, within
    [MIN_FACTOR, MAX_FACTOR].  Step sizes live on the lattice dt_first * 2^k and
    a step only grows when the controller would allow twice its size (a dead band,
    as in DASSL-type codes), so equal sizes recur for long stretches and the
    factorisations are reused.  Steps hit every breakpoint and must-point of the
    schedule; after a load change the step restarts from ``dt_first``.
    """

    SAFETY = 0.8
    MIN_FACTOR = 0.2
    MAX_FACTOR = 2.0
    LATTICE_PER_DOUBLING = 1
    MAX_REJECTS = 30
    C_ERROR = {1: 1.0 / 3.0, 2: 2.0 / 11.0}

    def __init__(self, tolerance: float, dt_first: float, dt_max: float, forced: list[float] | None = None):
        if not 0 < tolerance < 1:
            raise ValueError(f"tolerance = {tolerance!r} is outside the allowed range (0, 1)")
        self.tol = tolerance
        self.dt_first = dt_first
        self.dt_max = dt_max
        self.forced = sorted(forced or [])
        self.rejected = 0
        self._u_scale = 0.0
        self._p_scale = 0.0

    # ------------------------------------------------------------------ the control protocol
    def start(self, stepper) -> None:
        schedule: Schedule = stepper.schedule
        t_start, t_end = schedule.times[0], schedule.times[-1]
        self._starts = {schedule.times[k] for k in range(schedule.n_steps) if schedule.restart[k]}
        self._marks = sorted(m for m in self._starts | set(self.forced) | {t_end} if t_start < m <= t_end)
        self._i = 0
        self._t, self._h = t_start, self.dt_first
        if t_start in self._starts or schedule.restart[0]:
            stepper.history = stepper.history[-1:]

    def finished(self, stepper) -> bool:
        return self._i >= len(self._marks) or (
            self._i == len(self._marks) - 1 and not self._before(self._marks[-1])
        )

    def advance(self, stepper):
        """The next accepted step (ta, tb, state): tried, rejected and retried smaller while its
        error estimate exceeds the tolerance; a rejected step rewinds the history it extended."""
        self._pass_marks(stepper)
        mark, t = self._marks[self._i], self._t
        order = stepper.integrator.order
        remaining = mark - t
        h_try = self._lattice(self._h)
        if h_try >= remaining * (1 - 1e-9) or remaining - h_try < 0.2 * h_try:
            h_try = remaining
        snap, hist0 = stepper.solver.snapshot(), list(stepper.history)
        for _ in range(self.MAX_REJECTS):
            state = stepper.attempt(t, t + h_try)
            err = self._error(stepper.history, state[0], t + h_try, stepper.n_u, stepper.n, order)
            if err <= 1.0 or h_try <= 1e-6 * self.dt_first:
                break
            self.rejected += 1
            stepper.solver.restore(snap)
            stepper.history = list(hist0)
            h_try = min(
                self._lattice(
                    max(
                        h_try * max(self.MIN_FACTOR, self.SAFETY * err ** (-1.0 / (order + 1))),
                        1e-6 * self.dt_first,
                    )
                ),
                remaining,
            )
        stepper.stats.rejected_steps = self.rejected
        grow = (
            self.MAX_FACTOR if err == 0 else min(self.MAX_FACTOR, self.SAFETY * err ** (-1.0 / (order + 1)))
        )
        if h_try < remaining:  # a step cut to land on a mark says nothing about the next
            self._h = h_try * 2.0 if grow >= 2.0 else h_try  # dead band: keep the size until it can double
        self._t = t + h_try
        return t, t + h_try, state

    # ------------------------------------------------------------------ internals
    def _before(self, mark: float) -> bool:
        return self._t < mark - 1e-12 * max(1.0, abs(mark))

    def _pass_marks(self, stepper) -> None:
        """Move past the marks the last step reached; a load change restarts the history and the
        step size."""
        while not self._before(self._marks[self._i]):
            if self._marks[self._i] in self._starts:
                stepper.history = stepper.history[-1:]
                self._h = self.dt_first
            self._i += 1

    def _lattice(self, h: float) -> float:
        k = math.floor(self.LATTICE_PER_DOUBLING * math.log2(max(h, 1e-300) / self.dt_first) + 1e-9)
        return min(self.dt_first * 2.0 ** (k / self.LATTICE_PER_DOUBLING), self.dt_max)

    def _error(self, hist, x_new: np.ndarray, tb: float, n_u: int, n: int, order: int) -> float:
        """Estimated local error / tolerance (0 while the segment has too little history)."""
        if len(hist) < order + 1:
            return 0.0
        pts = [(p[0], p[1][:n]) for p in hist[-(order + 1) :]]
        pred = np.zeros(n)
        for i, (ti, xi) in enumerate(pts):  # Lagrange extrapolation to tb
            w = 1.0
            for j, (tj, _) in enumerate(pts):
                if j != i:
                    w *= (tb - tj) / (ti - tj)
            pred += w * xi
        d = self.C_ERROR[order] * (x_new[:n] - pred)
        self._u_scale = max(self._u_scale, float(np.abs(x_new[:n_u]).max()))
        self._p_scale = max(self._p_scale, float(np.abs(x_new[n_u:n]).max()) if n > n_u else 0.0)
        # root-mean-square norms: a single node switching between drained and in contact is a
        # kink of the discrete model, not an integration error, and must not steer the steps
        eu = np.sqrt(np.mean(d[:n_u] ** 2)) / max(self._u_scale, 1e-300)
        ep = np.sqrt(np.mean(d[n_u:] ** 2)) / max(self._p_scale, 1e-300) if n > n_u else 0.0
        return max(eu, ep) / self.tol
