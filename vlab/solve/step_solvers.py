"""Step solvers: one implicit step of a model, given the step coefficient and right-hand side.

:class:`StepSolver` solves the linear step (and the undrained t = 0+ jump); :class:`NewtonStepSolver`
the nonlinear step of a strain-dependent permeability.  The contact step solver
(:mod:`vlab.contact.solver`) follows the same protocol: ``solve``, ``snapshot``/``restore`` (retry
a rejected step) and ``start_from`` (the state the first step starts from).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from vlab.core.errors import SolverError, StepFailure
from vlab.physics.model import BiphasicModel
from vlab.solve.linear import LU_FALLBACK, LinearSystem, SolverSettings
from vlab.solve.stats import SolverStats


class StepSolver:
    """Solves one step; subclasses add constraints (contact) on top of the linear system."""

    def __init__(self, model: BiphasicModel, stats: SolverStats, settings: SolverSettings | None = None):
        self.model = model
        self.stats = stats
        self.settings = settings or SolverSettings()
        self.system = LinearSystem(model, stats, settings=self.settings)
        stats.n_dofs = int(self.system.free.size)
        self._undrained: LinearSystem | None = None

    def snapshot(self):
        """Solver state needed to retry a step (none for a linear model)."""
        return None

    def restore(self, snap) -> None:
        pass

    def start_from(self, x: np.ndarray) -> None:
        """The state the first step starts from (an initial guess of iterative solvers; nothing
        for a linear one)."""

    def undrained_system(self) -> LinearSystem:
        """The t = 0+ system: no fluid crosses any boundary in zero time, so drained
        pressures are unknowns too, and the response is the incompressible elastic one."""
        if self._undrained is None:
            m = self.model
            free = np.concatenate([m.u_free, np.arange(m.dofs.n_u, m.dofs.n)])
            self._undrained = LinearSystem(m, self.stats, free=free, settings=self.settings)
        return self._undrained

    def solve(
        self, c: float, b_full: np.ndarray, t: float, dt: float | None = None, undrained: bool = False
    ) -> np.ndarray:
        m = self.model
        system = self.undrained_system() if undrained else self.system
        x = m.dirichlet_values(t)
        xc = x[system.fixed]
        x[system.free] = system.solve(c, system.rhs(c, b_full, xc, dt), dt)
        if not np.all(np.isfinite(x)):
            raise SolverError(f"non-finite solution at t = {t:g} s")
        return x

    def solve_sensitivity(
        self, c: float, dt: float | None, rhs: np.ndarray, undrained: bool = False
    ) -> np.ndarray:
        """The sensitivities (n, m) of the step just solved: A s = rhs on the free dofs with the
        step's own factorisation, s = 0 on prescribed dofs (their values do not depend on
        material parameters)."""
        system = self.undrained_system() if undrained else self.system
        s = np.zeros((self.model.dofs.n, rhs.shape[1]))
        s[system.free] = system.solve(c, rhs[system.free], dt)
        return s


NEWTON_MAXITER = 25
NEWTON_TOL = 1e-10  # residual, relative to the right-hand side


class NewtonStepSolver(StepSolver):
    """Steps of a model whose permeability depends on the strain: Newton's method with the
    consistent tangent (quadratic convergence), one factorisation per iteration."""

    def __init__(self, model: BiphasicModel, stats: SolverStats, settings: SolverSettings | None = None):
        super().__init__(model, stats, settings)
        terms = model.step_terms()
        self._terms = [terms[0], *terms[2:]]  # A0 and the viscous branches: c H(x) replaces c A1
        self._x_last: np.ndarray | None = None
        self._lu_last = None
        self.residuals: list[list[float]] = []  # per step: the relative residual of each iteration

    def snapshot(self):
        return None if self._x_last is None else self._x_last.copy()

    def restore(self, snap) -> None:
        self._x_last = snap

    def start_from(self, x: np.ndarray) -> None:
        self._x_last = np.array(x, float)

    def solve_sensitivity(
        self, c: float, dt: float | None, rhs: np.ndarray, undrained: bool = False
    ) -> np.ndarray:
        """With the Jacobian of the step's last Newton iteration (converged quadratically: it differs
        from the converged state's by the last, tiny update)."""
        if undrained or c == 0.0:
            return super().solve_sensitivity(c, dt, rhs, undrained)
        if self._lu_last is None:  # the step needed no iteration: factorise its Jacobian once
            a_ff, c_step, t = self._last_step
            self._lu_last = self._factor_jacobian(a_ff, c_step, *self.model.conductivity(self._x_last), t)
        free = self.system.free
        s = np.zeros((self.model.dofs.n, rhs.shape[1]))
        s[free] = self._lu_last.solve(np.ascontiguousarray(rhs[free]))
        self.stats.solves += rhs.shape[1]
        return s

    def solve(
        self, c: float, b_full: np.ndarray, t: float, dt: float | None = None, undrained: bool = False
    ) -> np.ndarray:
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
        scale = max(np.linalg.norm(b_full[free]), 1e-300)
        history = []
        self._lu_last = None
        for _ in range(NEWTON_MAXITER):
            h, tangent = m.conductivity(x)
            r = a_lin @ x - b_full
            r[nu:] -= c * (h @ x[nu:])
            r = r[free]
            history.append(float(np.linalg.norm(r) / scale))
            if history[-1] <= NEWTON_TOL:
                break
            lu = self._factor_jacobian(a_ff, c, h, tangent, t)
            t0 = time.perf_counter()
            x[free] -= lu.solve(r)
            self._lu_last = lu
            self.stats.solve_s += time.perf_counter() - t0
            self.stats.solves += 1
            self.stats.newton_iterations += 1
        else:
            raise StepFailure(
                f"Newton did not converge in {NEWTON_MAXITER} iterations at t = {t:.6g} s "
                f"(residual {history[-1]:.1e})"
            )
        if not np.all(np.isfinite(x)):
            raise StepFailure(f"non-finite solution at t = {t:.6g} s")
        self.residuals.append(history)
        self._x_last = x.copy()
        self._last_step = (a_ff, c, t)
        return x

    def _factor_jacobian(self, a_ff, c: float, h, tangent, t: float):
        """LU of the Newton matrix A_lin - c d(H(x) p)/dx on the free dofs."""
        m, free = self.model, self.system.free
        no_u_rows = sp.csr_array((m.dofs.n_u, m.dofs.n))
        jac_p = sp.vstack([no_u_rows, sp.hstack([tangent, h])], format="csr")  # d(H(x) p)/dx
        jac = (a_ff - c * jac_p[free][:, free]).tocsc()
        t0 = time.perf_counter()
        try:
            lu = spla.splu(jac, **LU_FALLBACK)
        except RuntimeError as exc:
            raise StepFailure(f"singular Newton matrix at t = {t:.6g} s: {exc}") from None
        self.stats.factorization_s += time.perf_counter() - t0
        self.stats.factorizations += 1
        return lu
