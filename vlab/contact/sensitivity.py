"""The trace sensitivities of a contact step: the tangent-linear step at the converged active set
(mixed into :class:`~vlab.contact.solver.ContactStepSolver`, whose factorisations, bordered
updates and contact state it uses).

The exact tangent has the current constraint gradients G(x) and the sphere's geometric
stiffness; it is solved with the chord iteration's factorised matrix (reference gradients G0)
by a fixed-point iteration on the difference (docs/theory/sensitivities.md).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from vlab.core.errors import SolverError
from vlab.solve.summing import SummingMatrix

SENSITIVITY_ITERATIONS = 30  # passes of the sensitivities' fixed-point iteration on the curvature terms
SENSITIVITY_TOL = 1e-5  # its convergence, relative to the largest sensitivity (tests ask 1e-4 of FD)
# rho, the largest ratio of successive passes' changes seen in a run times this factor, bounds a
CONTRACTION_SAFETY = 10.0  # pass's error: rho / (1 - rho) times its change
REMEASURE_STEPS = 16  # steps after which a second pass re-measures the contraction (|u|/R grows)


def _multipliers(mult: dict, name: str, act: np.ndarray, m: int) -> np.ndarray:
    """(active rows, m) multipliers of contact ``name`` from a solve's constraint multipliers."""
    return np.array([mult[("c", name, int(i))] for i in act]).reshape(act.size, m)


class ContactSensitivities:
    """The sensitivity step of :class:`~vlab.contact.solver.ContactStepSolver` (a mixin: it reads
    the solver's state, unknowns and factorised systems)."""

    def _init_sensitivities(self) -> None:
        self._patterns: dict[tuple, SummingMatrix] = {}  # (matrix, surface) -> its pattern
        self._sens_history: list[tuple] = []  # the last two steps' (dt, z_y, sphere multipliers)
        self._ratio = 0.0  # the largest ratio of successive sensitivity passes' changes seen
        self._unmeasured = 0  # steps since one took a second pass (which measures the ratio)

    def solve_sensitivity(
        self, c: float, dt: float | None, rhs: np.ndarray, undrained: bool = False
    ) -> np.ndarray:
        """The sensitivities (model dofs, w, contact pressures) x m of the step just solved.

        Differentiated at the converged active set: the exact tangent has the current constraint
        gradients G(x) and the sphere's geometric stiffness; it is solved with the factorised
        chord matrix (reference gradients G0) by a fixed-point iteration on the difference, which
        contracts by about |x|/R per pass (a few back-substitutions)."""
        if undrained:
            raise SolverError("a load jump on a contact problem is not supported")
        fluid = not self.drained
        ids = self._ids(self.state, fluid)
        n, nu = self.model.dofs.n, self.model.dofs.n_u
        x, w = self._x_last, self.w
        u = x[:nu].reshape(-1, 2)
        spheres = [cc for cc in self.interfaces.spheres if self.state.active[cc.name].any()]
        kg = None
        dG = {}  # per sphere: active rows, G - G0 over all rows and its transpose
        for cc in spheres:
            k_c = self._geometric_stiffness(cc, u, w)
            kg = k_c if kg is None else kg + k_c
            act = np.nonzero(self.state.active[cc.name])[0]
            g = self._gradient_change(cc, u, w)
            dG[cc.name] = (act, g.mat, g.t)
        contacts = self.interfaces.all()
        slices = self.extra_slices()
        m = rhs.shape[1]
        r = np.vstack([rhs[self.free], np.zeros((1, m))])
        z_y, lam_guess = self._sensitivity_guess(dt, m)
        z_l = {name: lam_guess[name][act] for name, (act, _, _) in dG.items()}
        lam_all = {name: np.zeros((g.shape[0], m)) for name, (_, g, _) in dG.items()}  # 0 where inactive
        last = None  # the previous pass's change
        for k in range(SENSITIVITY_ITERATIONS):
            y_rhs = r + kg @ z_y if kg is not None else r + 0.0
            d = {}
            for name, (act, g, gt) in dG.items():
                lam_all[name][act] = z_l[name]  # the multipliers on every row
                y_rhs = y_rhs + gt @ lam_all[name]
                off = -(g @ z_y)[act]
                d.update({("c", name, int(i)): off[j] for j, i in enumerate(act)})
            y_new, mult = self._solve_set(c, dt, fluid, ids, y_rhs, d)
            step = np.abs(y_new - z_y).max()
            z_y = y_new
            z_l = {name: _multipliers(mult, name, act, m) for name, (act, _, _) in dG.items()}
            if last is not None and last > 0:
                self._ratio = max(self._ratio, step / last)
            last = step
            remeasure = k == 0 and self._unmeasured >= REMEASURE_STEPS
            if (
                step * self._error_factor() <= SENSITIVITY_TOL * max(np.abs(z_y).max(), 1e-300)
                and not remeasure
            ):
                break
        else:
            raise SolverError(
                f"the sensitivity iteration did not converge in {SENSITIVITY_ITERATIONS} passes"
            )
        self._unmeasured = 0 if k > 0 else self._unmeasured + 1
        out = np.zeros((n + 1 + sum(cc.n for cc in contacts), m))
        out[self.free] = z_y[:-1]
        out[n] = z_y[-1]
        for cc in contacts:
            act = np.nonzero(self.state.active[cc.name])[0]
            if act.size:
                out[slices[cc.name].start + act] = _multipliers(mult, cc.name, act, m)
        lam = {cc.name: out[slices[cc.name]].copy() for cc in self.interfaces.spheres}  # out is returned
        self._sens_history = [*self._sens_history[-1:], (dt, z_y, lam)]
        return out

    def _error_factor(self) -> float:
        """A sensitivity pass's error per unit of its change: rho / (1 - rho), rho the largest
        contraction seen in this run times :data:`CONTRACTION_SAFETY`; 1 (the plain test: a
        change of at most the tolerance) before any is seen or if rho >= 1."""
        rho = CONTRACTION_SAFETY * self._ratio
        return rho / (1.0 - rho) if 0.0 < rho < 1.0 else 1.0

    def _sensitivity_guess(self, dt: float | None, m: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Where the sensitivity iteration starts: the last two steps' sensitivities extrapolated
        linearly to this step's end (zero without a history).  The iteration converges from
        any start, and its test (the error a pass leaves, estimated from its change) bounds the
        error of the result, not of the start; a good start saves a pass per step."""
        spheres = self.interfaces.spheres
        hist = [h for h in self._sens_history if h[1].shape[1] == m]
        if not hist:
            return np.zeros((self.n_y, m)), {cc.name: np.zeros((cc.n, m)) for cc in spheres}
        dt1, z1, l1 = hist[-1]
        if len(hist) < 2 or not dt or not dt1:
            return z1.copy(), l1
        f = dt / dt1
        z0, l0 = hist[-2][1], hist[-2][2]
        return z1 + f * (z1 - z0), {name: l1[name] + f * (l1[name] - l0[name]) for name in l1}

    def _gradient_change(self, cc, u: np.ndarray, w: float) -> SummingMatrix:
        """G(x) - G0 of a sphere contact over the unknowns (its rows: the surface's nodes) and its
        transpose, on a pattern worked out once per surface (entries on prescribed dofs dropped,
        duplicates summed) and overwritten by the next call."""
        key = ("dG", cc.name)
        if key not in self._patterns:
            rows, cols = cc.gradient_entries[:2]
            self._patterns[key] = SummingMatrix(rows, self._u_pos[cols], cc.n, self.n_y, transpose=True)
        self._patterns[key].set(cc.gradient_change_values(u, w))
        return self._patterns[key]

    def _geometric_stiffness(self, cc, u: np.ndarray, w: float) -> sp.csr_array:
        """A sphere contact's geometric stiffness over the unknowns; its sparsity pattern (the
        entries on prescribed dofs dropped, duplicates summed) is worked out once per surface,
        and the matrix is overwritten by the next call."""
        key = ("KG", cc.name)
        if key not in self._patterns:
            rows, cols = (self._u_pos[a.ravel()] for a in cc.geometric_stiffness_pattern())
            self._patterns[key] = SummingMatrix(rows, cols, self.n_y, self.n_y)
        vals = cc.geometric_stiffness_values(u, w, self.state.lam[cc.name])
        return self._patterns[key].set(vals.ravel())
