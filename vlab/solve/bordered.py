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
import scipy.sparse as sp

SINGULAR_PIVOT = 1e-13  # a capacitance pivot below this fraction of its largest entry is singular


def constrained_matrix(a: sp.csc_array, C: sp.csr_array) -> sp.csc_array:
    """``[[a, 0, -C^T], [0, 0, .], [-C, ., 0]]``: a (n x n) with one more unknown that a enters
    nowhere (a zero row and column) and the m rows of ``C`` (m x (n + 1)) as constraints.

    Built by placing the index arrays directly (each column of a followed by that column of
    -C, then the columns of -C^T), which gives the same arrays as ``sp.block_array`` (every
    stored entry kept, sorted within columns) at a tenth of its cost; the contact solver builds
    one per factorisation.
    """
    n = a.shape[0]
    m = C.shape[0]
    a = a if a.has_sorted_indices else a.sorted_indices()
    cc = sp.csc_array(C)
    cc.sort_indices()
    a_ptr = np.append(a.indptr, a.indptr[-1])  # column n (the extra unknown) has no entry of a
    c_ptr = cc.indptr
    top = a_ptr + c_ptr  # where each of the first n + 1 columns starts
    a_cols = np.repeat(np.arange(n), np.diff(a.indptr))
    c_cols = np.repeat(np.arange(n + 1), np.diff(c_ptr))
    nnz_top = top[-1]
    indices = np.empty(nnz_top + C.nnz, dtype=a.indices.dtype)
    data = np.empty(nnz_top + C.nnz)
    pos_a = np.arange(a.nnz) + c_ptr[a_cols]
    pos_c = np.arange(cc.nnz) + a_ptr[c_cols + 1]
    indices[pos_a], data[pos_a] = a.indices, a.data
    indices[pos_c], data[pos_c] = cc.indices + (n + 1), -cc.data
    rows = C if C.has_sorted_indices else C.sorted_indices()  # not sorted in place: C is the caller's
    indices[nnz_top:], data[nnz_top:] = rows.indices, -rows.data
    indptr = np.concatenate([top, nnz_top + rows.indptr[1:]])
    size = n + 1 + m
    return sp.csc_array((data, indices, indptr), shape=(size, size))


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
