"""Sparse linear systems of a step and the cache of their LU factorisations.

Each step solves ``A(c) x = b`` with ``A(c) = [[K, -Q], [-Q^T, -S - c H]]`` (plus the viscous
branches' stiffness for a viscoelastic solid) reduced to the free degrees of freedom.
Factorisations are cached by the step key: a schedule of equal steps factorises once, in the
saddle-aware elimination order of :mod:`vlab.solve.ordering`.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from vlab.core.errors import SolverError
from vlab.physics.model import BiphasicModel
from vlab.solve.ordering import SaddleOrdering
from vlab.solve.schedules import step_key
from vlab.solve.stats import SolverStats

# SuperLU options: a symmetric ordering and threshold pivoting that prefers the diagonal.  For
# c > 0 the matrix is symmetric quasi-definite, which needs little pivoting; every solve is
# checked and the factorisation redone with full partial pivoting if the residual is poor.
LU_OPTIONS = {"permc_spec": "MMD_AT_PLUS_A", "diag_pivot_thresh": 0.01}
# a matrix already in its elimination order (SuperLU still postorders its elimination tree, which
# keeps every column after its descendants: the order's "after" relations hold)
LU_ORDERED = {"permc_spec": "NATURAL", "diag_pivot_thresh": 0.01}
LU_FALLBACK = {"permc_spec": "COLAMD", "diag_pivot_thresh": 1.0}
RESIDUAL_TOL = 1e-9


@dataclass(frozen=True)
class SolverSettings:
    """What a scene's ``[solver]`` table sets in the linear algebra (the skips the bench measures).

    ``factor_cache``: factorisations kept per system (0: every solve refactorises); steps revisit
    few step sizes, and each factor of a fine mesh is tens of MB.  ``max_border``: constraints a
    contact set may differ from its factorised base and still be solved by a bordered update
    (0: every new active set is factorised).
    """

    factor_cache: int = 8
    max_border: int = 16

    @classmethod
    def from_config(cls, solver_cfg: dict) -> SolverSettings:
        return cls(
            solver_cfg.get("factor_cache", cls.factor_cache), solver_cfg.get("max_border", cls.max_border)
        )


class _Factors:
    """The LU factors of ``mat[perm][:, perm]`` (or of ``mat`` itself without ``perm``) that solve
    ``mat x = b``."""

    def __init__(self, lu: spla.SuperLU, perm: np.ndarray | None):
        self.lu, self.perm = lu, perm

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self.perm is None:
            return self.lu.solve(b)
        x = np.empty_like(b, dtype=float)
        x[self.perm] = self.lu.solve(b[self.perm])
        return x


class FactorCache:
    """Sparse LU factorisations by key, least recently used dropped first.

    With an ``ordering`` (:class:`vlab.solve.ordering.SaddleOrdering`), each matrix is factorised
    in that order, with SuperLU's preference for the diagonal; without one, in SuperLU's own
    minimum-degree order.  Every new factorisation is checked on its first solve; a poor
    residual means the threshold pivoting was not enough, and the matrix is refactorised with
    full pivoting in SuperLU's column ordering.
    """

    def __init__(self, stats: SolverStats, size: int = 8, ordering: SaddleOrdering | None = None):
        self.stats = stats
        self.size = size
        self.ordering = ordering
        self._lu: OrderedDict[object, tuple[_Factors, sp.csc_array]] = OrderedDict()

    def _factor(self, key, mat: sp.csc_array, fallback: bool) -> tuple[_Factors, sp.csc_array]:
        t0 = time.perf_counter()
        perm = None if fallback or self.ordering is None else self.ordering.permutation(mat)
        try:
            if perm is None:
                lu = spla.splu(mat, **(LU_FALLBACK if fallback else LU_OPTIONS))
            else:
                lu = spla.splu(mat[perm][:, perm], **LU_ORDERED)
        except RuntimeError as exc:  # "Factor is exactly singular"
            raise SolverError(
                f"the system matrix is singular ({exc}); a body may be unconstrained or out of contact"
            ) from None
        self.stats.factorization_s += time.perf_counter() - t0
        self.stats.factorizations += 1
        entry = self._lu[key] = (_Factors(lu, perm), mat)
        if len(self._lu) > self.size:
            self._lu.popitem(last=False)
        return entry

    def solve(self, key, build, b: np.ndarray) -> np.ndarray:
        """Solve M x = b with M = build() factorised once per key."""
        fresh = key not in self._lu
        if fresh:
            lu, mat = self._factor(key, build(), fallback=False)
        else:
            self._lu.move_to_end(key)
            lu, mat = self._lu[key]
        t0 = time.perf_counter()
        x = lu.solve(b)
        if fresh:
            res = np.linalg.norm(mat @ x - b) / max(np.linalg.norm(b), 1e-300)
            if not res <= RESIDUAL_TOL:
                self.stats.notes.append(f"LU residual {res:.1e}: refactorised with full pivoting")
                lu, mat = self._factor(key, mat, fallback=True)
                x = lu.solve(b)
        self.stats.solve_s += time.perf_counter() - t0
        self.stats.solves += 1 if b.ndim == 1 else b.shape[1]
        return x


def _same_pattern(a: sp.csc_array, b: sp.csc_array) -> bool:
    return a is b or (
        a.nnz == b.nnz and np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices)
    )


class TermSum:
    """sum_k coef_k M_k of sparse matrices, on their union pattern found once.

    Each term's entries are laid out on the union pattern, so a sum is a few vector operations
    instead of one sparse addition per term (each of those re-merges the index arrays).  The
    values and the pattern are those of ``M_0 + coef_1 M_1 + ...`` added term by term with
    SciPy: the same floating-point sums, in the same order, and no stored zeros once anything
    was added (SciPy's sums drop them); with nothing added, a copy of ``M_0``, as stored.
    """

    def __init__(self, mats: list[sp.csc_array]):
        self.first = mats[0]
        shape = mats[0].shape
        summed = [m.copy() for m in mats]
        for m in summed:
            m.sum_duplicates()
        # the distinct patterns (a viscoelastic solid's branch stiffnesses share the elastic one's)
        distinct: list[sp.csc_array] = []
        pattern_of = []  # each term's index among them
        for m in summed:
            k = next((i for i, d in enumerate(distinct) if _same_pattern(m, d)), len(distinct))
            if k == len(distinct):
                distinct.append(m)
            pattern_of.append(k)
        ones = [sp.csc_array((np.ones(m.nnz), m.indices, m.indptr), shape=shape) for m in distinct]
        union = ones[0]
        for o in ones[1:]:
            union = union + o  # entries >= 1: nothing cancels, the union of the patterns
        union.sort_indices()
        self.indices, self.indptr, self.shape = union.indices, union.indptr, shape
        cols = np.repeat(np.arange(shape[1]), np.diff(union.indptr))
        keys = cols.astype(np.int64) * shape[0] + union.indices
        where = []  # per distinct pattern, its entries' positions on the union
        for d in distinct:
            dc = np.repeat(np.arange(shape[1]), np.diff(d.indptr)).astype(np.int64) * shape[0] + d.indices
            where.append(np.searchsorted(keys, dc))
        self.data = []
        for m, k in zip(summed, pattern_of):
            d = np.zeros(keys.size)
            d[where[k]] = m.data
            self.data.append(d)

    def __call__(self, coefs: list[float]) -> sp.csc_array:
        """M_0 + sum_k coefs[k-1] M_k (coefs for the terms after the first)."""
        data = None
        for k, d in zip(coefs, self.data[1:]):
            if k:
                data = self.data[0] + k * d if data is None else data + k * d
        if data is None:
            return self.first.copy()
        m = sp.csc_array((data, self.indices.copy(), self.indptr.copy()), shape=self.shape)
        m.eliminate_zeros()
        return m


class LinearSystem:
    """A(c, dt) on the free dofs with a cache of sparse LU factorisations.

    A(c, dt) = sum coef_k(c, dt) M_k over the model's step terms; for an elastic solid the
    matrix depends on c only, for a viscoelastic one also on the step length dt.
    """

    def __init__(
        self,
        model: BiphasicModel,
        stats: SolverStats,
        free: np.ndarray | None = None,
        settings: SolverSettings | None = None,
    ):
        self.model = model
        self.settings = settings or SolverSettings()
        self.stats = stats
        self.free = model.free if free is None else free
        fixed = np.setdiff1d(np.arange(model.dofs.n), self.free)
        self.fixed = fixed
        self.terms = []
        for mat, coef in model.step_terms():
            rows = mat[self.free]
            self.terms.append((rows[:, self.free].tocsc(), rows[:, fixed].tocsr(), coef))
        self.uses_dt = model.viscoelastic is not None
        self._sum = TermSum([ff for ff, _, _ in self.terms])
        pattern = sp.csc_array(
            (np.ones(self._sum.indices.size), self._sum.indices, self._sum.indptr), shape=self._sum.shape
        )
        self.ordering = SaddleOrdering(pattern, self.free >= model.dofs.n_u)  # the pressures late
        self.cache = FactorCache(stats, self.settings.factor_cache, self.ordering)
        self._fc: dict[tuple, sp.csr_array] = {}

    def key(self, c: float, dt: float | None) -> tuple:
        return (step_key(c), step_key(dt or 0.0) if self.uses_dt else None)

    def matrix(self, c: float, dt: float | None = None) -> sp.csc_array:
        """A(c, dt) on the free dofs."""
        return self._sum([coef(c, dt) for _, _, coef in self.terms[1:]])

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
