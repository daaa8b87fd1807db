"""A fill-reducing ordering under which SuperLU can pivot on the diagonal of a step's saddle system.

A step matrix ``[[K, -Q], [-Q^T, -S - c H]]`` has small pressure diagonals (``S = 0`` for
intrinsically incompressible constituents, and ``c H`` shrinks with the step), and the contact
solver borders it with constraint rows whose diagonal is zero.  Ordered by SuperLU's minimum
degree on A^T + A alone, many of those columns come before the displacements they couple to, so
threshold pivoting leaves the diagonal there and the factors fill in far beyond the ordering's
prediction (model B's step matrices: 0.95-1.16 M entries in L + U, 40-55 ms per factorisation).

:class:`SaddleOrdering` keeps the minimum-degree ordering but moves each such column after the
last of its neighbours that has a sound diagonal (a pressure after the displacements of its
elements, a constraint after the dofs it constrains, an unknown that enters no row of the
displacement-pressure block, such as the indenter travel, last).  By then its pivot is a Schur
complement, not a small or zero entry, and SuperLU keeps it (the same matrices: 0.58 M entries,
15 ms).  The ordering of the step block is computed once per sparsity pattern.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

# keys by pattern: a calibration rebuilds the model on the same mesh for every trial point
_KEYS: OrderedDict[bytes, np.ndarray] = OrderedDict()
_KEYS_KEPT = 8


def minimum_degree(pattern: sp.csc_array) -> np.ndarray:
    """SuperLU's multiple minimum degree ordering of ``pattern + pattern^T``: position k holds
    the index eliminated k-th.

    SciPy exposes the ordering only through a factorisation, so this factorises a throwaway,
    diagonally dominant matrix of the symmetrised pattern (SuperLU fixes its column order, the
    ordering and its elimination-tree postorder, before the numeric stage; the dominance only
    keeps that stage from failing).  The factorisation is an incomplete one that drops nearly
    every fill-in: SuperLU's ILU orders the columns as its LU does (the same ``perm_c``) and its
    numeric stage costs half (model B's step block: 15 ms instead of 32).  Once per pattern:
    :class:`SaddleOrdering` keeps the result."""
    ones = sp.csc_array((np.ones(pattern.nnz), pattern.indices, pattern.indptr), shape=pattern.shape)
    sym = ones + ones.T
    sym.data[:] = 1.0
    degree = np.diff(sym.indptr).astype(float)
    sym = (sym + sp.diags_array(degree + 1.0)).tocsc()
    ilu = spla.spilu(sym, drop_tol=0.99, fill_factor=1.0, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0)
    return np.argsort(ilu.perm_c)


class SaddleOrdering:
    """Elimination keys for the n unknowns of a step block; ``late`` marks the unknowns (the
    pressures) whose own diagonal is too small to pivot on (default: none, a displacement block)."""

    def __init__(self, pattern: sp.csc_array, late: np.ndarray | None = None):
        self.n = pattern.shape[0]
        self.late = np.zeros(self.n, dtype=bool) if late is None else np.asarray(late, dtype=bool)
        digest = hashlib.blake2b(digest_size=16)
        for part in (np.asarray(pattern.shape), pattern.indptr, pattern.indices, self.late):
            digest.update(np.ascontiguousarray(part).tobytes())
        tag = digest.digest()
        if tag in _KEYS:
            _KEYS.move_to_end(tag)
        else:
            _KEYS[tag] = self._keys(pattern, self.late)
            if len(_KEYS) > _KEYS_KEPT:
                _KEYS.popitem(last=False)
        self.keys = _KEYS[tag]
        self._block_order = np.lexsort((np.arange(self.n), self.keys))  # the block's own order
        self._block_order.setflags(write=False)

    @staticmethod
    def _keys(pattern: sp.csc_array, late: np.ndarray) -> np.ndarray:
        n = pattern.shape[0]
        position = np.empty(n)
        position[minimum_degree(pattern)] = np.arange(n)
        coo = sp.coo_array(pattern)
        pair = late[coo.row] & ~late[coo.col]  # a late unknown and a sound neighbour
        keys = position.copy()
        np.maximum.at(keys, coo.row[pair], position[coo.col[pair]] + 0.25)
        keys.setflags(write=False)
        return keys  # a late unknown sits just after its last sound neighbour

    def permutation(self, mat: sp.csc_array) -> np.ndarray:
        """The elimination order of ``mat`` (the step block bordered by further columns): the
        block's n unknowns in the order of their keys, each further column k (a constraint, the
        indenter travel) inserted just after the last of the block's rows it has an entry in, or
        at the end if it has none.  It reads the border's columns, so the border must be
        structurally symmetric, as :func:`vlab.solve.bordered.constrained_matrix` builds it."""
        size = mat.shape[0]
        if size == self.n:
            return self._block_order
        keys = np.full(size, np.inf)
        keys[: self.n] = self.keys
        start, stop = mat.indptr[self.n], mat.indptr[size]
        rows = mat.indices[start:stop]
        cols = np.repeat(np.arange(self.n, size), np.diff(mat.indptr[self.n :]))
        inner = rows < self.n
        last = np.full(size, -np.inf)
        np.maximum.at(last, cols[inner], self.keys[rows[inner]])
        extra = np.arange(self.n, size)
        has = np.isfinite(last[extra])
        keys[extra[has]] = last[extra[has]] + 0.5  # after a late unknown too (keys k + 0.25)
        return np.lexsort((np.arange(size), keys))
