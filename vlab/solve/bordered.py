"""The bordered update: solve a factorised system with extra rows and columns without a new
factorisation.

With A factorised, the bordered system

    [ A    B ] [z ]   [r]
    [ B^T  0 ] [nu] = [s]

is solved by z_r = A^-1 r, W = A^-1 B (k back-substitutions, once per border), the k x k
capacitance matrix C = B^T W (a dense LU), nu = C^-1 (B^T z_r - s) and z = z_r - W nu.  The
contact solver uses it when an active set differs from its factorised base by a few
constraints: an added constraint is a column (its row), a released one a unit column that frees
its multiplier (docs/theory/contact.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

SINGULAR_PIVOT = 1e-13  # a capacitance pivot below this fraction of its largest entry is singular


@dataclass(frozen=True)
class BorderedUpdate:
    """The border ``B`` of a factorised matrix A, with ``W = A^-1 B`` and the LU factors of the
    capacitance matrix B^T W."""

    B: np.ndarray
    W: np.ndarray
    lu: tuple

    @classmethod
    def prepare(cls, solve_base: Callable[[np.ndarray], np.ndarray], B: np.ndarray) -> BorderedUpdate | None:
        """The update for border ``B`` given ``solve_base(rhs) = A^-1 rhs``; None if the
        bordered system is singular (factorise it directly instead)."""
        W = solve_base(B)
        sc = B.T @ W
        try:
            lu = sla.lu_factor(sc, check_finite=True)
        except (np.linalg.LinAlgError, ValueError):
            return None
        if np.min(np.abs(np.diag(lu[0]))) <= SINGULAR_PIVOT * np.abs(sc).max():
            return None
        return cls(B, W, lu)

    def solve(self, z_r: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(z, nu) from ``z_r = A^-1 r`` and the border's right-hand side ``s``."""
        b = self.B.T @ z_r - s
        if b.ndim == 1:
            nu = sla.lu_solve(self.lu, b)
        else:  # column by column: SciPy's multi-column lu_solve costs ~15 ms for a 12 x 2 system
            nu = np.column_stack([sla.lu_solve(self.lu, b[:, j]) for j in range(b.shape[1])])
        return z_r - self.W @ nu, nu
