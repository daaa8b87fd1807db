"""Sparse matrices given as entries with duplicates on a pattern worked out once, refilled in
place (the contact solver's geometric stiffness and gradient change, rebuilt every step: a
SciPy constructor per step cost more than the entries' arithmetic)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


class SummingMatrix:
    """A sparse matrix given as entries (row, col) with duplicates, on a CSR pattern worked out
    once (entries with a negative row or column, on prescribed dofs, dropped); :meth:`set` sums
    new entry values onto it in place and returns it.  With ``transpose``, :attr:`t` is its
    transpose (CSR), kept equal to it by :meth:`set` (entries in the same order as the
    transpose of a row selection: a product with zeros on the unselected rows sums the same
    terms in the same order)."""

    def __init__(self, rows: np.ndarray, cols: np.ndarray, n_rows: int, n_cols: int, transpose: bool = False):
        self.keep = np.nonzero((rows >= 0) & (cols >= 0))[0]
        key = rows[self.keep] * n_cols + cols[self.keep]
        uniq, self.slot_of = np.unique(key, return_inverse=True)  # CSR order: by row, then column
        indptr = np.searchsorted(uniq // n_cols, np.arange(n_rows + 1))
        cols_u, shape = uniq % n_cols, (n_rows, n_cols)
        self.mat = sp.csr_array((np.zeros(uniq.size), cols_u, indptr), shape=shape)
        self.t = None
        if transpose:  # the transpose's pattern, and where each of its entries comes from
            t = sp.csr_array((np.arange(1.0, uniq.size + 1), cols_u, indptr), shape=shape).T.tocsr()
            self._t_from = t.data.astype(np.int64) - 1
            self.t = sp.csr_array((np.zeros(uniq.size), t.indices, t.indptr), shape=(n_cols, n_rows))

    def set(self, values: np.ndarray) -> sp.csr_array:
        self.mat.data[:] = np.bincount(self.slot_of, weights=values[self.keep], minlength=self.mat.data.size)
        if self.t is not None:
            self.t.data[:] = self.mat.data[self._t_from]
        return self.mat
