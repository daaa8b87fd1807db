"""Time integration of a :class:`~vlab.model.BiphasicModel`.

Each step solves ``A(c) x = b`` with ``A(c) = [[K, -Q], [-Q^T, -c H]]`` reduced
to the free degrees of freedom.  Factorisations are cached by ``c``: a schedule
of equal steps factorises once.  Load jumps get an instantaneous (undrained,
``c = 0``) solve, which is the exact t = 0+ state of the discrete model.

Output is decoupled from the steps: probe values (and fields, when asked for)
are interpolated at the requested output times from the last three step states
(quadratic within a smooth segment, linear on the first step after a restart).
Nothing but those three states is kept in memory.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from vlab.core.errors import SolverError, StepFailure
from vlab.physics.model import BiphasicModel
from vlab.solve.timestepping import Integrator, Schedule, step_key

MAX_CACHED_FACTORS = 8  # steps revisit few step sizes; each factor of a fine mesh is tens of MB
# SuperLU options: a symmetric ordering and threshold pivoting that prefers the diagonal.  For
# c > 0 the matrix is symmetric quasi-definite, which needs little pivoting; every solve is
# checked and the factorisation redone with full partial pivoting if the residual is poor.
LU_OPTIONS = {"permc_spec": "MMD_AT_PLUS_A", "diag_pivot_thresh": 0.01}
LU_FALLBACK = {"permc_spec": "COLAMD", "diag_pivot_thresh": 1.0}
RESIDUAL_TOL = 1e-9

Probe = Callable[[np.ndarray, float], float]






MAX_CUTBACKS = 6  # a failing step is halved at most this many times

@dataclass
class SolverStats:
    steps: int = 0
    newton_iterations: int = 0
    factorizations: int = 0
    solves: int = 0
    cutbacks: int = 0
    rejected_steps: int = 0
    assembly_s: float = 0.0
    factorization_s: float = 0.0
    solve_s: float = 0.0
    contact_s: float = 0.0
    wall_s: float = 0.0
    n_dofs: int = 0
    contact_cycles_held: int = 0  # steps whose contact active-set cycle was broken by holding nodes closed
    held_tension_rel: float = 0.0  # largest tension at a held node, relative to the indenter force
    notes: list[str] = field(default_factory=list)

    def add(self, other: SolverStats) -> None:
        """Accumulate another run's effort (repeats of one scene): counts and times add, the
        held tension is the worst of both, the mesh size is the same."""
        for f in dataclasses.fields(self):
            if f.name == "held_tension_rel":
                self.held_tension_rel = max(self.held_tension_rel, other.held_tension_rel)
            elif f.name != "n_dofs":
                setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["other_s"] = max(0.0, self.wall_s - self.assembly_s - self.factorization_s - self.solve_s
                           - self.contact_s)
        return d


class FactorCache:
    """Sparse LU factorisations by key, least recently used dropped first.

    Every new factorisation is checked on its first solve; a poor residual means the
    threshold pivoting was not enough, and the matrix is refactorised with full pivoting.
    """

    def __init__(self, stats: SolverStats, size: int | None = None):
        self.stats = stats
        self.size = MAX_CACHED_FACTORS if size is None else size
        self._lu: OrderedDict[object, tuple[spla.SuperLU, sp.csc_array]] = OrderedDict()

    def _factor(self, key, mat: sp.csc_array, options: dict) -> tuple[spla.SuperLU, sp.csc_array]:
        t0 = time.perf_counter()
        try:
            lu = spla.splu(mat, **options)
        except RuntimeError as exc:  # "Factor is exactly singular"
            raise SolverError(f"the system matrix is singular ({exc}); a body may be "
                              "unconstrained or out of contact") from None
        self.stats.factorization_s += time.perf_counter() - t0
        self.stats.factorizations += 1
        self._lu[key] = (lu, mat)
        if len(self._lu) > self.size:
            self._lu.popitem(last=False)
        return lu, mat

    def solve(self, key, build, b: np.ndarray) -> np.ndarray:
        """Solve M x = b with M = build() factorised once per key."""
        fresh = key not in self._lu
        if fresh:
            lu, mat = self._factor(key, build(), LU_OPTIONS)
        else:
            self._lu.move_to_end(key)
            lu, mat = self._lu[key]
        t0 = time.perf_counter()
        x = lu.solve(b)
        if fresh:
            res = np.linalg.norm(mat @ x - b) / max(np.linalg.norm(b), 1e-300)
            if not res <= RESIDUAL_TOL:
                self.stats.notes.append(f"LU residual {res:.1e}: refactorised with full pivoting")
                lu, mat = self._factor(key, mat, LU_FALLBACK)
                x = lu.solve(b)
        self.stats.solve_s += time.perf_counter() - t0
        self.stats.solves += 1 if b.ndim == 1 else b.shape[1]
        return x


class LinearSystem:
    """A(c, dt) on the free dofs with a cache of sparse LU factorisations.

    A(c, dt) = sum coef_k(c, dt) M_k over the model's step terms; for an elastic solid the
    matrix depends on c only, for a viscoelastic one also on the step length dt.
    """

    def __init__(self, model: BiphasicModel, stats: SolverStats, free: np.ndarray | None = None):
        self.model = model
        self.stats = stats
        self.free = model.free if free is None else free
        fixed = np.setdiff1d(np.arange(model.dofs.n), self.free)
        self.fixed = fixed
        self.terms = []
        for mat, coef in model.step_terms():
            rows = mat[self.free]
            self.terms.append((rows[:, self.free].tocsc(), rows[:, fixed].tocsr(), coef))
        self.uses_dt = model.viscoelastic is not None
        self.cache = FactorCache(stats)
        self._fc: dict[tuple, sp.csr_array] = {}

    def key(self, c: float, dt: float | None) -> tuple:
        return (step_key(c), step_key(dt or 0.0) if self.uses_dt else None)

    def matrix(self, c: float, dt: float | None = None) -> sp.csc_array:
        """A(c, dt) on the free dofs."""
        m = self.terms[0][0].copy()
        for ff, _, coef in self.terms[1:]:
            k = coef(c, dt)
            if k:
                m = m + k * ff
        return m.tocsc()

    def solve(self, c: float, b: np.ndarray, dt: float | None = None) -> np.ndarray:
        """Solve A(c, dt) x = b (b may have several columns)."""
        return self.cache.solve(self.key(c, dt), lambda: self.matrix(c, dt), b)

    def rhs(self, c: float, b_full: np.ndarray, x_fixed: np.ndarray, dt: float | None = None) -> np.ndarray:
        """Free-dof right-hand side b_f - A_fc(c, dt) x_c."""
        r = b_full[self.free]
        if x_fixed.any():
            r = r - self._coupling(c, dt) @ x_fixed
        return r

    def _coupling(self, c: float, dt: float | None) -> sp.csr_array:
        """A_fc(c, dt), summed once per step key: one matrix-vector product per step instead of
        one per term (scipy's per-product overhead dominated small meshes' time stepping)."""
        key = self.key(c, dt)
        fc = self._fc.get(key)
        if fc is None:
            fc = self.terms[0][1] * self.terms[0][2](c, dt)
            for _, term_fc, coef in self.terms[1:]:
                k = coef(c, dt)
                if k:
                    fc = fc + k * term_fc
            fc = sp.csr_array(fc)
            if len(self._fc) >= 64:
                self._fc.pop(next(iter(self._fc)))
            self._fc[key] = fc
        return fc


class StepSolver:
    """Solves one step; subclasses add constraints (contact) on top of the linear system."""

    def __init__(self, model: BiphasicModel, stats: SolverStats):
        self.model = model
        self.stats = stats
        self.system = LinearSystem(model, stats)
        stats.n_dofs = int(self.system.free.size)
        self._undrained: LinearSystem | None = None

    def snapshot(self):
        """Solver state needed to retry a step (none for a linear model)."""
        return None

    def restore(self, snap) -> None:
        pass

    def undrained_system(self) -> LinearSystem:
        """The t = 0+ system: no fluid crosses any boundary in zero time, so drained
        pressures are unknowns too, and the response is the incompressible elastic one."""
        if self._undrained is None:
            m = self.model
            free = np.concatenate([m.u_free, np.arange(m.dofs.n_u, m.dofs.n)])
            self._undrained = LinearSystem(m, self.stats, free=free)
        return self._undrained

    def solve(self, c: float, b_full: np.ndarray, t: float, dt: float | None = None,
              undrained: bool = False) -> np.ndarray:
        m = self.model
        system = self.undrained_system() if undrained else self.system
        x = m.dirichlet_values(t)
        xc = x[system.fixed]
        x[system.free] = system.solve(c, system.rhs(c, b_full, xc, dt), dt)
        if not np.all(np.isfinite(x)):
            raise SolverError(f"non-finite solution at t = {t:g} s")
        return x


NEWTON_MAXITER = 25
NEWTON_TOL = 1e-10  # residual, relative to the right-hand side


class NewtonStepSolver(StepSolver):
    """Steps of a model whose permeability depends on the strain: Newton's method with the
    consistent tangent (quadratic convergence), one factorisation per iteration."""

    def __init__(self, model: BiphasicModel, stats: SolverStats):
        super().__init__(model, stats)
        terms = model.step_terms()
        self._terms = [terms[0], *terms[2:]]  # A0 and the viscous branches: c H(x) replaces c A1
        self._x_last: np.ndarray | None = None
        self.residuals: list[list[float]] = []  # per step: the relative residual of each iteration

    def snapshot(self):
        return None if self._x_last is None else self._x_last.copy()

    def restore(self, snap) -> None:
        self._x_last = snap

    def solve(self, c: float, b_full: np.ndarray, t: float, dt: float | None = None,
              undrained: bool = False) -> np.ndarray:
        if undrained or c == 0.0:
            x = super().solve(c, b_full, t, dt, undrained)
            self._x_last = x
            return x
        m = self.model
        nu = m.dofs.n_u
        free = self.system.free
        x = m.dirichlet_values(t)
        if self._x_last is not None:
            x[free] = self._x_last[free]
        a_lin = None  # the part of the step matrix that does not depend on x, once per step
        for mat, coef in self._terms:
            k = coef(c, dt)
            if k:
                a_lin = k * mat if a_lin is None else a_lin + k * mat
        a_ff = a_lin[free][:, free]
        no_u_rows = sp.csr_array((nu, m.dofs.n))
        scale = max(np.linalg.norm(b_full[free]), 1e-300)
        history = []
        for _ in range(NEWTON_MAXITER):
            h, tangent = m.conductivity(x)
            r = a_lin @ x - b_full
            r[nu:] -= c * (h @ x[nu:])
            r = r[free]
            history.append(float(np.linalg.norm(r) / scale))
            if history[-1] <= NEWTON_TOL:
                break
            jac_p = sp.vstack([no_u_rows, sp.hstack([tangent, h])], format="csr")  # d(H(x) p)/dx
            jac = (a_ff - c * jac_p[free][:, free]).tocsc()
            t0 = time.perf_counter()
            try:
                lu = spla.splu(jac, **LU_FALLBACK)
            except RuntimeError as exc:
                raise StepFailure(f"singular Newton matrix at t = {t:.6g} s: {exc}") from None
            self.stats.factorization_s += time.perf_counter() - t0
            self.stats.factorizations += 1
            t0 = time.perf_counter()
            x[free] -= lu.solve(r)
            self.stats.solve_s += time.perf_counter() - t0
            self.stats.solves += 1
            self.stats.newton_iterations += 1
        else:
            raise StepFailure(f"Newton did not converge in {NEWTON_MAXITER} iterations at t = {t:.6g} s "
                              f"(residual {history[-1]:.1e})")
        if not np.all(np.isfinite(x)):
            raise StepFailure(f"non-finite solution at t = {t:.6g} s")
        self.residuals.append(history)
        self._x_last = x.copy()
        return x


@dataclass
class SolveResult:
    t: np.ndarray
    values: dict[str, np.ndarray]
    fields: list[tuple[float, np.ndarray]]
    stats: SolverStats
    final_state: np.ndarray
    step_times: np.ndarray


def _rhs(model: BiphasicModel, t: float, g: np.ndarray) -> np.ndarray:
    return np.concatenate([model.force(t), g])


def integrate(model: BiphasicModel, schedule: Schedule, integrator: Integrator,
              probes: dict[str, Probe], t_out: np.ndarray, x0: np.ndarray | None = None,
              field_times: np.ndarray | None = None, step_solver: StepSolver | None = None,
              stats: SolverStats | None = None, strides: dict[str, int] | None = None,
              adaptive: AdaptiveStepping | None = None) -> SolveResult:
    """March the model through ``schedule``; return probe values at ``t_out``.

    ``field_times`` (a subset of output times) asks for full states to be kept
    there, for field output.  ``x0`` is the state before the first step
    (default: at rest).  A step solver may carry extra state after the model's
    degrees of freedom (e.g. an indenter displacement and contact pressures); it
    is interpolated for output like the rest but takes no part in the history.
    ``strides`` evaluates costly probes only at every n-th output time (NaN elsewhere).
    With ``adaptive`` the steps are chosen by local error control; the schedule then
    only supplies the segment boundaries (load changes) and must-points.
    """
    wall0 = time.perf_counter()
    stats = stats or SolverStats()
    stats.assembly_s += model.assembly_s
    if step_solver is None:
        step_solver = (NewtonStepSolver if model.nonlinear_permeability else StepSolver)(model, stats)
    solver = step_solver
    history_op = sp.hstack([model.Q.T, model.S], format="csr")  # g = Q^T h_u + S h_p
    n, nu = model.dofs.n, model.dofs.n_u
    ve = model.viscoelastic
    n_ve = ve.size if ve is not None else 0
    x = np.zeros(n) if x0 is None else np.asarray(x0, float).copy()
    if n_ve:
        x = np.concatenate([x, np.zeros(n_ve)])  # branches relaxed at the start
    t_out = np.asarray(t_out, float)
    field_set = set(np.round(np.asarray(field_times if field_times is not None else []), 12))
    names = list(probes)
    out = np.full((t_out.size, len(names)), np.nan)
    fields: list[tuple[float, np.ndarray]] = []
    t0 = schedule.times[0]
    jumps = [tj for tj in schedule.jumps if t0 <= tj < schedule.times[-1]]

    stride = [max(1, (strides or {}).get(k, 1)) for k in names]

    def record(i: int, tt: float, xx: np.ndarray) -> None:
        out[i] = [probes[k](xx, tt) if i % s == 0 else np.nan for k, s in zip(names, stride)]
        if round(tt, 12) in field_set:
            fields.append((tt, xx.copy()))

    # history within the current smooth segment: [(t, x), ...] newest last
    hist: list[tuple[float, np.ndarray]] = [(t0, x)]
    i_out = 0

    def emit_until(t_hi: float) -> None:
        """Record every output time <= t_hi from the current history."""
        nonlocal i_out
        while i_out < t_out.size and t_out[i_out] <= t_hi + 1e-12 * max(1.0, abs(t_hi)):
            record(i_out, t_out[i_out], _interpolate(hist, t_out[i_out]))
            i_out += 1

    def solve_step(ta: float, tb: float) -> np.ndarray:
        """One step ta -> tb from the newest history points."""
        dts = [tb - ta] + [hist[j][0] - hist[j - 1][0] for j in range(len(hist) - 1, 0, -1)]
        a = integrator.coefficients(dts[: integrator.order])
        hsum = np.zeros(n)
        for j in range(1, a.size):
            hsum += (a[j] / a[0]) * hist[-j][1][:n]
        b = _rhs(model, tb, history_op @ hsum)
        x_n = hist[-1][1]
        if n_ve:
            b[:nu] += ve.force(tb - ta, x_n[:nu], x_n[-n_ve:])
        sol = solver.solve(1.0 / a[0], b, tb, tb - ta)
        if n_ve:
            sol = np.concatenate([sol, ve.update(tb - ta, x_n[:nu], sol[:nu], x_n[-n_ve:])])
        return sol

    def advance(ta: float, tb: float) -> np.ndarray:
        """The step ta -> tb; a StepFailure halves the failing (sub)step, up to MAX_CUTBACKS times.
        Completed substeps join the history (untrimmed: output times inside the step are
        interpolated between them); the state at tb is returned."""
        pending = [(ta, tb, 0)]
        while True:
            a, b, depth = pending[-1]
            try:
                x_b = solve_step(a, b)
            except StepFailure as exc:
                if depth >= MAX_CUTBACKS:
                    raise SolverError(f"step {a:.6g} -> {b:.6g} s failed after {depth} cut-backs: "
                                      f"{exc}") from None
                stats.cutbacks += 1
                stats.notes.append(f"step {a:.6g} -> {b:.6g} s cut back: {exc}")
                m = 0.5 * (a + b)
                pending[-1] = (m, b, depth + 1)
                pending.append((a, m, depth + 1))
                continue
            pending.pop()
            if not pending:
                return x_b
            hist.append((b, x_b))
            stats.steps += 1

    if t0 in jumps:
        x = _instantaneous(solver, model, history_op, x, t0)
        hist = [(t0, x)]
    emit_until(t0)
    if adaptive is None:
        steps = ((schedule.times[k], schedule.times[k + 1], bool(schedule.restart[k]))
                 for k in range(schedule.n_steps))
    else:
        def set_hist(h: list) -> None:
            nonlocal hist
            hist = h

        steps = ((ta, tb, False) for ta, tb in adaptive.steps(
            schedule, lambda: hist, set_hist, solver, n_u=nu, n=n, order=integrator.order,
            advance=advance, stats=stats))
    t_last = schedule.times[-1]
    step_times = [t0]
    for ta, tb, restart in steps:
        if restart:
            hist = hist[-1:]
        x = adaptive.accepted if adaptive is not None else advance(ta, tb)
        step_times.append(tb)
        stats.steps += 1
        hist.append((tb, x))
        if tb in jumps and tb < t_last:
            emit_until(tb - 1e-12 * max(1.0, tb))
            x = _instantaneous(solver, model, history_op, x, tb)
            hist = [(tb, x)]
        emit_until(tb)
        hist = hist[-3:]  # what the integrator and the next output times need
    stats.wall_s += time.perf_counter() - wall0
    values = {k: out[:, i] for i, k in enumerate(names)}
    return SolveResult(t_out, values, fields, stats, x, np.array(step_times))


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
        self.accepted: np.ndarray | None = None
        self.rejected = 0
        self._u_scale = 0.0
        self._p_scale = 0.0

    def _lattice(self, h: float) -> float:
        k = math.floor(self.LATTICE_PER_DOUBLING * math.log2(max(h, 1e-300) / self.dt_first) + 1e-9)
        return min(self.dt_first * 2.0 ** (k / self.LATTICE_PER_DOUBLING), self.dt_max)

    def _error(self, hist, x_new: np.ndarray, tb: float, n_u: int, n: int, order: int) -> float:
        """Estimated local error / tolerance (0 while the segment has too little history)."""
        if len(hist) < order + 1:
            return 0.0
        pts = [(p[0], p[1][:n]) for p in hist[-(order + 1):]]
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

    def steps(self, schedule: Schedule, hist_fn, set_hist, solver, n_u: int, n: int, order: int,
              advance, stats: SolverStats):
        """Yield accepted steps (ta, tb); the accepted state is left in ``accepted``.

        ``hist_fn()`` is the integrator's history, ``set_hist(h)`` replaces it: a rejected step
        rewinds it (a cut-back inside the step may have added substeps), a load change trims it."""
        t_start, t_end = schedule.times[0], schedule.times[-1]
        starts = {schedule.times[k] for k in range(schedule.n_steps) if schedule.restart[k]}
        marks = sorted(m for m in starts | set(self.forced) | {t_end} if t_start < m <= t_end)
        t, h = t_start, self.dt_first
        if t_start in starts or schedule.restart[0]:
            set_hist(hist_fn()[-1:])
        for mark in marks:
            while t < mark - 1e-12 * max(1.0, abs(mark)):
                remaining = mark - t
                h_try = self._lattice(h)
                if h_try >= remaining * (1 - 1e-9) or remaining - h_try < 0.2 * h_try:
                    h_try = remaining
                snap, hist0 = solver.snapshot(), list(hist_fn())
                for _ in range(self.MAX_REJECTS):
                    x_new = advance(t, t + h_try)
                    err = self._error(hist_fn(), x_new, t + h_try, n_u, n, order)
                    if err <= 1.0 or h_try <= 1e-6 * self.dt_first:
                        break
                    self.rejected += 1
                    solver.restore(snap)
                    set_hist(list(hist0))
                    h_try = min(self._lattice(max(h_try * max(self.MIN_FACTOR,
                                                            self.SAFETY * err ** (-1.0 / (order + 1))),
                                                  1e-6 * self.dt_first)), remaining)
                stats.rejected_steps = self.rejected
                self.accepted = x_new
                yield t, t + h_try
                grow = self.MAX_FACTOR if err == 0 else min(self.MAX_FACTOR,
                                                           self.SAFETY * err ** (-1.0 / (order + 1)))
                if h_try < remaining:  # a step cut to land on a mark says nothing about the next
                    h = h_try * 2.0 if grow >= 2.0 else h_try  # dead band: keep the size until it can double
                t += h_try
            if mark in starts:
                set_hist(hist_fn()[-1:])
                h = self.dt_first


def _instantaneous(solver: StepSolver, model: BiphasicModel, history_op: sp.csr_array,
                   x_before: np.ndarray, t: float) -> np.ndarray:
    """Undrained response to a load jump: Q^T (u+ - u-) + S (p+ - p-) = 0 everywhere, drained
    edges included (the c -> 0 limit of a step, with no fluid crossing any boundary); a
    viscoelastic solid responds with its instantaneous modulus."""
    nu, n = model.dofs.n_u, model.dofs.n
    b = _rhs(model, t, -(history_op @ x_before[:n]))
    ve = model.viscoelastic
    if ve is not None:
        v = x_before[-ve.size:]
        b[:nu] += ve.force(None, x_before[:nu], v)
    sol = solver.solve(0.0, b, t, None, undrained=True)
    if ve is None:
        return sol
    return np.concatenate([sol, ve.update(None, x_before[:nu], sol[:nu], v)])


def _interpolate(hist: list[tuple[float, np.ndarray]], t: float) -> np.ndarray:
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
    x[model.dofs.n_u:] = 0.0
    stats.wall_s += time.perf_counter() - t0
    return x
