"""History of viscoelastic solids: the exact exponential recursion of generalised Maxwell branches.

Branch i keeps a branch displacement v_i, updated per step as v_i <- e_i v_i + g_i du; the step
equations see the stiffness K_inf + sum g_i K_i and a history force.  Only models with viscoelastic
regions carry this state.  Derivation: docs/theory/viscoelastic.md.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


class ViscoelasticHistory:
    """Branch operators of a model and the recursion on their state."""

    def __init__(self, branches: list[tuple[sp.csr_array, float]], n_u: int):
        self.K = [k for k, _ in branches]
        self.tau = np.array([t for _, t in branches], float)
        self.n_u = n_u
        self._K_nonzero: list[sp.csr_array] | None = None

    def _products(self) -> list[sp.csr_array]:
        """The branch stiffnesses without their stored zeros, for the history force: a branch of
        one region is assembled on the whole mesh's pattern, zero outside its region (model B:
        a third of the entries each).  The products are the same (a stored zero adds +-0 to a
        row's sum), at a third of the cost."""
        if self._K_nonzero is None:
            self._K_nonzero = []
            for K in self.K:
                k = K.copy()
                k.eliminate_zeros()
                self._K_nonzero.append(k)
        return self._K_nonzero

    @property
    def n_branches(self) -> int:
        return len(self.K)

    @property
    def size(self) -> int:
        return self.n_branches * self.n_u

    def coefficients(self, dt: float | None) -> tuple[np.ndarray, np.ndarray]:
        """(e_i, g_i) for a step of length dt; dt = None or 0 is an instantaneous jump."""
        if not dt:
            return np.ones_like(self.tau), np.ones_like(self.tau)
        x = dt / self.tau
        e = np.exp(-x)
        g = -np.expm1(-x) / x
        return e, g

    def split(self, v: np.ndarray) -> list[np.ndarray]:
        return [v[i * self.n_u : (i + 1) * self.n_u] for i in range(self.n_branches)]

    def force(self, dt: float | None, u_n: np.ndarray, v_n: np.ndarray) -> np.ndarray:
        """History force on the u-dofs: -sum K_i (e_i v_i - g_i u_n)."""
        e, g = self.coefficients(dt)
        f = np.zeros(self.n_u)
        for K, ei, gi, vi in zip(self._products(), e, g, self.split(v_n)):
            f -= K @ (ei * vi - gi * u_n)
        return f

    def update(self, dt: float | None, u_n: np.ndarray, u_new: np.ndarray, v_n: np.ndarray) -> np.ndarray:
        e, g = self.coefficients(dt)
        du = u_new - u_n
        return np.concatenate([ei * vi + gi * du for ei, gi, vi in zip(e, g, self.split(v_n))])
