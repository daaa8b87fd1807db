"""Forward (tangent-linear) sensitivities of a time march: ds/dtheta carried beside the state.

Differentiating a step's equations A(c, dt) x_{n+1} = b(x_n, x_{n-1}) with respect to a
material parameter theta at the converged step gives, for s = dx/dtheta,

    A(c, dt) s_{n+1} = db/dtheta - dA/dtheta x_{n+1},

the same matrix as the step (so its factorisation serves: one back-substitution per parameter
per step), a right-hand side from the step's own history of s, the operators' derivatives
(:mod:`vlab.physics.sensitivity`) and, for a viscoelastic solid, the derivative of the branches'
exponential recursion.  Dirichlet values and loads do not depend on material parameters, so
s = 0 on prescribed dofs.  The sensitivities are those of the discrete solution on the run's own
time grid.  Derivation: docs/theory/sensitivities.md.
"""

from __future__ import annotations

import numpy as np

from vlab.physics.model import BiphasicModel
from vlab.physics.sensitivity import ModelDerivative


def _branch_coefficients(tau: np.ndarray, dt: float | None) -> tuple[np.ndarray, ...]:
    """e, g and their derivatives with respect to tau for a step dt (None: a jump)."""
    if not dt:
        one, zero = np.ones_like(tau), np.zeros_like(tau)
        return one, one, zero, zero
    e = np.exp(-dt / tau)
    g = -np.expm1(-dt / tau) * tau / dt
    de = e * dt / tau**2
    dg = (1.0 - e) / dt - e / tau
    return e, g, de, dg


class StepSensitivity:
    """The right-hand sides of the sensitivity equations of a model, for several parameters."""

    def __init__(self, model: BiphasicModel, derivatives: list[ModelDerivative]):
        self.model = model
        self.derivatives = list(derivatives)
        self.names = [d.name for d in self.derivatives]
        self.m = len(self.derivatives)
        self.n, self.n_u = model.dofs.n, model.dofs.n_u
        self.ve = model.viscoelastic
        self.n_ve = self.ve.size if self.ve is not None else 0

    # ------------------------------------------------------------------ viscoelastic pieces
    def _ve_force_derivative(self, j: int, dt, x_n: np.ndarray, s_n: np.ndarray) -> np.ndarray:
        """d/dtheta of the history force -sum K_i (e_i v_i - g_i u_n)."""
        ve, d, nu = self.ve, self.derivatives[j], self.n_u
        e, g, de_t, dg_t = _branch_coefficients(ve.tau, dt)
        de, dg = de_t * d.dtau, dg_t * d.dtau
        u_n, su_n = x_n[:nu], s_n[:nu]
        v, sv = ve.split(x_n[-self.n_ve :]), ve.split(s_n[-self.n_ve :])
        f = np.zeros(nu)
        for i, K in enumerate(ve.K):
            f -= d.dK_branches[i] @ (e[i] * v[i] - g[i] * u_n)
            f -= K @ (de[i] * v[i] + e[i] * sv[i] - dg[i] * u_n - g[i] * su_n)
        return f

    def _branch_stiffness_derivative(self, j: int, dt, u: np.ndarray) -> np.ndarray:
        """d/dtheta of sum g_i K_i applied to u (the branches' part of the step matrix)."""
        ve, d = self.ve, self.derivatives[j]
        _, g, _, dg_t = _branch_coefficients(ve.tau, dt)
        out = np.zeros(self.n_u)
        for i, K in enumerate(ve.K):
            out += g[i] * (d.dK_branches[i] @ u) + dg_t[i] * d.dtau[i] * (K @ u)
        return out

    def ve_update(
        self, dt, x_n: np.ndarray, s_n: np.ndarray, x_new: np.ndarray, s_new: np.ndarray
    ) -> np.ndarray:
        """The branch states' sensitivities after a step (columns: parameters)."""
        ve, nu = self.ve, self.n_u
        e, g, de_t, dg_t = _branch_coefficients(ve.tau, dt)
        v = ve.split(x_n[-self.n_ve :])
        du = x_new[:nu] - x_n[:nu]
        out = np.zeros((self.n_ve, self.m))
        for j, d in enumerate(self.derivatives):
            sv = ve.split(s_n[-self.n_ve :, j])
            dsu = s_new[:nu, j] - s_n[:nu, j]
            out[:, j] = np.concatenate(
                [
                    de_t[i] * d.dtau[i] * v[i] + e[i] * sv[i] + dg_t[i] * d.dtau[i] * du + g[i] * dsu
                    for i in range(ve.n_branches)
                ]
            )
        return out

    # ------------------------------------------------------------------ right-hand sides
    def step_rhs(self, c: float, dt: float, a: np.ndarray, hist: list, x_new: np.ndarray) -> np.ndarray:
        """(n, m) right-hand sides db/dtheta - dA/dtheta x_{n+1} of a step with BDF coefficients
        ``a`` from the history points ``hist`` ((t, x, s) tuples, newest last)."""
        m, n, nu = self.model, self.n, self.n_u
        u, p = x_new[:nu], x_new[nu:n]
        hx = np.zeros(n)
        hs = np.zeros((n, self.m))
        for jj in range(1, a.size):
            hx += (a[jj] / a[0]) * hist[-jj][1][:n]
            hs += (a[jj] / a[0]) * hist[-jj][2][:n]
        x_n, s_n = hist[-1][1], hist[-1][2]
        out = np.empty((n, self.m))
        for j, d in enumerate(self.derivatives):
            ru = -(d.dK @ u)
            if self.n_ve:
                ru += self._ve_force_derivative(j, dt, x_n, s_n[:, j]) - self._branch_stiffness_derivative(
                    j, dt, u
                )
            dH = d.dH_at(m, x_new)
            rp = m.Q.T @ hs[:nu, j] + m.S @ hs[nu:, j] + d.dS @ (hx[nu:] + p) + c * (dH @ p)
            out[:nu, j], out[nu:, j] = ru, rp
        return out

    def jump_rhs(self, x_before: np.ndarray, s_before: np.ndarray, x_after: np.ndarray) -> np.ndarray:
        """(n, m) right-hand sides of the instantaneous (undrained) response to a load jump."""
        m, n, nu = self.model, self.n, self.n_u
        out = np.empty((n, self.m))
        for j, d in enumerate(self.derivatives):
            ru = -(d.dK @ x_after[:nu])
            if self.n_ve:
                ru += self._ve_force_derivative(j, None, x_before, s_before[:, j])
                ru -= self._branch_stiffness_derivative(j, None, x_after[:nu])
            rp = -(m.Q.T @ s_before[:nu, j] + m.S @ s_before[nu:n, j]) + d.dS @ (
                x_after[nu:n] - x_before[nu:n]
            )
            out[:nu, j], out[nu:, j] = ru, rp
        return out

    def drained_rhs(self, x: np.ndarray) -> np.ndarray:
        """(n_u, m) right-hand sides -dK/dtheta u of a drained equilibrium (relaxed branches)."""
        return np.column_stack([-(d.dK @ x[: self.n_u]) for d in self.derivatives])
