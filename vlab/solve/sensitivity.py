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


def _nonzero(a) -> bool:
    """Whether a derivative matrix has any nonzero entry (a relaxation time's dK, a permeability's
    dK and dS are assembled from zero blocks: their products are skipped, not computed)."""
    return a is not None and a.nnz > 0 and bool(np.any(a.data))


class StepSensitivity:
    """The right-hand sides of the sensitivity equations of a model, for several parameters.

    The operators every parameter shares (the branch stiffnesses K_i, Q^T, S) are applied to all
    parameters' columns at once (one sparse product with an (n, m) block); a parameter's own
    derivative matrices only where they are nonzero."""

    def __init__(self, model: BiphasicModel, derivatives: list[ModelDerivative]):
        self.model = model
        self.derivatives = list(derivatives)
        self.names = [d.name for d in self.derivatives]
        self.m = len(self.derivatives)
        self.n, self.n_u = model.dofs.n, model.dofs.n_u
        self.ve = model.viscoelastic
        self.n_ve = self.ve.size if self.ve is not None else 0
        ds = self.derivatives
        self._dK = [(j, d.dK) for j, d in enumerate(ds) if _nonzero(d.dK)]
        self._dS = [(j, d.dS) for j, d in enumerate(ds) if _nonzero(d.dS)]
        self._dH = [(j, d) for j, d in enumerate(ds) if d.dH is None or _nonzero(d.dH)]
        n_b = self.ve.n_branches if self.ve is not None else 0
        self._dKb = [
            [(j, d.dK_branches[i]) for j, d in enumerate(ds) if _nonzero(d.dK_branches[i])]
            for i in range(n_b)
        ]
        self._dtau = np.array([d.dtau for d in ds]).reshape(self.m, n_b)  # (parameters, branches)

    # ------------------------------------------------------------------ the displacement rows
    def _u_rows(self, dt, x_n: np.ndarray, s_n: np.ndarray, u: np.ndarray) -> np.ndarray:
        """(n_u, m): -dK/dtheta u, and for a viscoelastic solid the derivatives of the history
        force -sum K_i (e_i v_i - g_i u_n) less those of the branches' stiffness sum g_i K_i u, for
        a step dt (None: a jump) from the state x_n with sensitivities s_n (n_total, m)."""
        out = np.zeros((self.n_u, self.m))
        for j, dK in self._dK:
            out[:, j] -= dK @ u
        if not self.n_ve:
            return out
        ve, nu = self.ve, self.n_u
        e, g, de_t, dg_t = _branch_coefficients(ve.tau, dt)
        u_n, su_n = x_n[:nu], s_n[:nu]
        v, sv = ve.split(x_n[-self.n_ve :]), ve.split(s_n[-self.n_ve :])
        for i, K in enumerate(ve.K):
            w = e[i] * v[i] - g[i] * u_n + g[i] * u  # what dK_i/dtheta multiplies
            for j, dKb in self._dKb[i]:
                out[:, j] -= dKb @ w
            # K_i times d/dtheta of (e_i v_i - g_i u_n) and of g_i u (through tau_i)
            y = e[i] * sv[i] - g[i] * su_n
            dtau = self._dtau[:, i]
            if np.any(dtau):
                y = y + np.outer(v[i], de_t[i] * dtau) + np.outer(u - u_n, dg_t[i] * dtau)
            out -= K @ y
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
        p = x_new[nu:n]
        hx = np.zeros(n)
        hs = np.zeros((n, self.m))
        for jj in range(1, a.size):
            hx += (a[jj] / a[0]) * hist[-jj][1][:n]
            hs += (a[jj] / a[0]) * hist[-jj][2][:n]
        out = np.empty((n, self.m))
        out[:nu] = self._u_rows(dt, hist[-1][1], hist[-1][2], x_new[:nu])
        rp = m.Q.T @ hs[:nu] + m.S @ hs[nu:]
        for j, dS in self._dS:
            rp[:, j] += dS @ (hx[nu:] + p)
        for j, d in self._dH:
            rp[:, j] += c * (d.dH_at(m, x_new) @ p)
        out[nu:] = rp
        return out

    def jump_rhs(self, x_before: np.ndarray, s_before: np.ndarray, x_after: np.ndarray) -> np.ndarray:
        """(n, m) right-hand sides of the instantaneous (undrained) response to a load jump."""
        m, n, nu = self.model, self.n, self.n_u
        out = np.empty((n, self.m))
        out[:nu] = self._u_rows(None, x_before, s_before, x_after[:nu])
        rp = -(m.Q.T @ s_before[:nu] + m.S @ s_before[nu:n])
        for j, dS in self._dS:
            rp[:, j] += dS @ (x_after[nu:n] - x_before[nu:n])
        out[nu:] = rp
        return out

    def drained_rhs(self, x: np.ndarray) -> np.ndarray:
        """(n_u, m) right-hand sides -dK/dtheta u of a drained equilibrium (relaxed branches)."""
        out = np.zeros((self.n_u, self.m))
        for j, dK in self._dK:
            out[:, j] -= dK @ x[: self.n_u]
        return out
