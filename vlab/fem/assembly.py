"""Vectorised assembly of the axisymmetric biphasic operators.

Weak forms (axisymmetric, integrated over the meridian plane with weight 2 pi r,
so forces come out in N and volumes in mm^3):

* stiffness   K_ij = int  B_i^T D B_j               (solid matrix, effective stress)
* coupling    Q_ij = int  (div N_i) M_j             (displacement i, pressure j)
* conductivity H_ij = int  grad M_i . k grad M_j     (Darcy)

with Voigt order (rr, zz, tt, rz), engineering shear strain, and the hoop strain
u_r / r.  No Python loop runs over elements: everything is an einsum or a batched matrix
product over (element, Gauss point) arrays, summed into CSR on a pattern found once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from vlab.fem.element import QuadratureRule, edge_quadratic, gauss_legendre, q4, q9
from vlab.fem.mesh import Mesh

TWO_PI = 2.0 * np.pi
R_AXIS_TOL = 1e-12


@dataclass(frozen=True)
class DofMap:
    """Global numbering: displacements first (node n: 2n, 2n+1), then pressures.

    Pressure unknowns sit on element corners only (Q1).  ``p_index[n]`` is the
    pressure number of node n, or -1 for edge-middle and centre nodes.
    """

    n_nodes: int
    p_nodes: np.ndarray
    p_index: np.ndarray

    @classmethod
    def for_mesh(cls, mesh: Mesh) -> DofMap:
        p_nodes = mesh.vertex_nodes()
        p_index = np.full(mesh.n_nodes, -1, dtype=int)
        p_index[p_nodes] = np.arange(p_nodes.size)
        return cls(mesh.n_nodes, p_nodes, p_index)

    @property
    def n_u(self) -> int:
        return 2 * self.n_nodes

    @property
    def n_p(self) -> int:
        return self.p_nodes.size

    @property
    def n(self) -> int:
        return self.n_u + self.n_p

    def u(self, nodes: np.ndarray, component: int) -> np.ndarray:
        """Displacement dofs of ``nodes`` (component 0 = r, 1 = z)."""
        return 2 * np.asarray(nodes, dtype=int) + component

    def p(self, nodes: np.ndarray) -> np.ndarray:
        """Pressure dofs of corner ``nodes``; edge-middle nodes are dropped."""
        idx = self.p_index[np.asarray(nodes, dtype=int)]
        return self.n_u + idx[idx >= 0]

    def cell_u(self, cells: np.ndarray) -> np.ndarray:
        return np.stack([2 * cells, 2 * cells + 1], axis=-1).reshape(cells.shape[0], -1)

    def cell_p(self, cells: np.ndarray) -> np.ndarray:
        return self.n_u + self.p_index[cells[:, :4]]


class Basis:
    """Shape functions, gradients and integration weights on every element."""

    def __init__(self, mesh: Mesh, rule: QuadratureRule | None = None):
        self.mesh = mesh
        self.rule = rule or QuadratureRule.gauss(3)
        n, dn = q9(self.rule.xi, self.rule.eta)
        npr, dnp = q4(self.rule.xi, self.rule.eta)
        x = mesh.points[mesh.cells]  # (e, 9, 2)
        jac = np.einsum("eka,gkb->egab", x, dn)
        det = jac[..., 0, 0] * jac[..., 1, 1] - jac[..., 0, 1] * jac[..., 1, 0]
        inv = np.empty_like(jac)
        inv[..., 0, 0] = jac[..., 1, 1] / det
        inv[..., 1, 1] = jac[..., 0, 0] / det
        inv[..., 0, 1] = -jac[..., 0, 1] / det
        inv[..., 1, 0] = -jac[..., 1, 0] / det
        self.x = np.matmul(n, x)  # Gauss point coordinates (e, g, 2)
        self.r = self.x[..., 0]
        self.dV = det * self.rule.weights[None, :] * TWO_PI * self.r  # (e, g)
        self.N = n  # (g, 9)
        self.dNdx = np.matmul(dn[None], inv)  # (e, g, 9, 2); the einsum "gkb,egba->egka", 8x faster
        self.M = npr  # (g, 4)
        self.dMdx = np.matmul(dnp[None], inv)  # (e, g, 4, 2)

        self._b: np.ndarray | None = None

    @property
    def n_cells(self) -> int:
        return self.mesh.n_cells

    def strain_operator(self) -> np.ndarray:
        """B with shape (e, g, 4, 18): strains (rr, zz, tt, rz) from element dofs; made once per
        basis (a model's stiffness, its branches' and its sensitivities' all read it), read-only."""
        if self._b is None:
            self._b = strain_operator(self.N[None, :, :], self.dNdx, self.r)
            self._b.setflags(write=False)
        return self._b

    def divergence_operator(self) -> np.ndarray:
        """div u at Gauss points from element dofs, shape (e, g, 18)."""
        b = self.strain_operator()
        return b[:, :, 0] + b[:, :, 1] + b[:, :, 2]


def strain_operator(n: np.ndarray, dndx: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Strain operator at points with shape functions ``n`` (.., 9) and gradients (.., 9, 2).

    On the axis (r = 0) the hoop strain u_r / r is replaced by its limit du_r/dr.
    """
    shape = dndx.shape[:-2]
    b = np.zeros(shape + (4, 18))
    dr, dz = dndx[..., 0], dndx[..., 1]
    on_axis = np.abs(r) < R_AXIS_TOL
    with np.errstate(divide="ignore", invalid="ignore"):
        hoop = np.where(on_axis[..., None], dr, np.broadcast_to(n, dr.shape) / r[..., None])
    b[..., 0, 0::2] = dr
    b[..., 1, 1::2] = dz
    b[..., 2, 0::2] = hoop
    b[..., 3, 0::2] = dz
    b[..., 3, 1::2] = dr
    return b


def stiffness_local(basis: Basis, d: np.ndarray, cells: np.ndarray | None = None) -> np.ndarray:
    """Element stiffness (e, 18, 18) for constitutive matrices ``d`` of shape (e, 4, 4), or (4, 4)
    for one matrix on every cell.  With ``cells`` (indices), only those cells' blocks are
    integrated (``d`` then per those cells, or one matrix) and the others are zero: the stiffness
    of a region, such as one of its viscous branches.

    Two batched matrix products, sum_g dV_g B_g^T (d B_g): the same sums as the einsum
    ``egik,eij,egjl,eg->ekl`` in another order (round-off), in about half its time."""
    b, dv = basis.strain_operator(), basis.dV
    if cells is not None:
        b, dv = b[cells], dv[cells]
    e, g = b.shape[:2]
    d = np.broadcast_to(d, (e, 4, 4))
    db = np.matmul(d[:, None], b) * dv[:, :, None, None]  # (e, g, 4, 18)
    local = np.matmul(b.reshape(e, 4 * g, 18).transpose(0, 2, 1), db.reshape(e, 4 * g, 18))
    if cells is None:
        return local
    out = np.zeros((basis.n_cells, 18, 18))
    out[cells] = local
    return out


def coupling_local(basis: Basis) -> np.ndarray:
    """Element coupling (e, 18, 4): int div(N_i) M_j dV."""
    return np.einsum("egk,gj,eg->ekj", basis.divergence_operator(), basis.M, basis.dV, optimize=True)


def conductivity_local(basis: Basis, k: np.ndarray) -> np.ndarray:
    """Element conductivity (e, 4, 4) for permeability tensors ``k`` of shape (e, 2, 2)."""
    return np.einsum("egia,eab,egjb,eg->eij", basis.dMdx, k, basis.dMdx, basis.dV, optimize=True)


def element_metric(mesh: Mesh) -> np.ndarray:
    """Per element the tensor h h^T = 4 J J^T at the centre: squared sizes along each direction."""
    _, dn = q9(np.zeros(1), np.zeros(1))
    x = mesh.points[mesh.cells]
    jac = np.einsum("eka,kb->eab", x, dn[0])
    return 4.0 * np.einsum("eab,ecb->eac", jac, jac)


@dataclass(frozen=True)
class AssemblyPattern:
    """Where each entry of an element-block array lands in the CSR matrix of its sum: the
    sorted, summed (row, col) structure of ``rows`` x ``cols`` and each block entry's slot in it.

    SciPy's COO ``sum_duplicates`` sorts stably and sums each run of equal (row, col) with
    ``np.add.reduceat``: the run's first entry plus the sequential sum of the rest (for runs of
    at most :data:`MAX_RUN` entries; longer runs are summed pairwise).  :meth:`matrix` sums the
    same way, the first entries plus one ``bincount`` of the rest in the order they occur, so the
    matrix is SciPy's bit for bit.  A pattern with a longer run (pressure nodes tied to one
    unknown) keeps SciPy's path (``slots`` None)."""

    first: np.ndarray | None  # the block entry that opens each run (one per stored entry)
    rest: np.ndarray | None  # the other block entries, in the order they occur ...
    slots: np.ndarray | None  # ... and their stored entries
    indptr: np.ndarray
    indices: np.ndarray
    shape: tuple[int, int]
    rows: np.ndarray
    cols: np.ndarray

    @classmethod
    def of(cls, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> AssemblyPattern:
        blocks = (rows.shape[0], rows.shape[1], cols.shape[1])
        r = np.broadcast_to(rows[:, :, None], blocks).ravel().astype(np.int64)
        c = np.broadcast_to(cols[:, None, :], blocks).ravel().astype(np.int64)
        keys, first, inverse, counts = np.unique(
            r * shape[1] + c, return_index=True, return_inverse=True, return_counts=True
        )
        indptr = np.zeros(shape[0] + 1, np.int64)
        np.cumsum(np.bincount(keys // shape[1], minlength=shape[0]), out=indptr[1:])
        small = max(keys.size, r.size, *shape) < np.iinfo(np.int32).max
        idx = np.int32 if small and rows.itemsize <= 4 and cols.itemsize <= 4 else np.int64  # as SciPy's
        indptr, indices = indptr.astype(idx), (keys % shape[1]).astype(idx)
        if counts.size and counts.max() > MAX_RUN:
            return cls(None, None, None, indptr, indices, shape, rows, cols)
        opens = np.zeros(r.size, dtype=bool)
        opens[first] = True
        rest = np.nonzero(~opens)[0]
        return cls(first, rest, inverse.ravel()[rest], indptr, indices, shape, rows, cols)

    def matrix(self, local: np.ndarray) -> sp.csr_array:
        if self.slots is None:
            return _coo_sum(local, self.rows, self.cols, self.shape)
        v = local.ravel()
        data = v[self.first] + np.bincount(self.slots, weights=v[self.rest], minlength=self.indices.size)
        return sp.csr_array((data, self.indices, self.indptr), shape=self.shape)


MAX_RUN = 8  # np.add.reduceat sums a run of up to 8 as first + sequential rest (numpy's pairwise sum)


def _coo_sum(local: np.ndarray, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> sp.csr_array:
    r = np.broadcast_to(rows[:, :, None], local.shape).ravel()
    c = np.broadcast_to(cols[:, None, :], local.shape).ravel()
    m = sp.coo_array((local.ravel(), (r, c)), shape=shape)
    m.sum_duplicates()
    return m.tocsr()


_PATTERNS: dict[tuple, AssemblyPattern] = {}
MAX_PATTERNS = 32  # a run builds a handful (u-u, u-p, p-p, p-u on each mesh it meets)


def _pattern(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> AssemblyPattern:
    """The pattern of (rows, cols, shape), found once per content (a calibration rebuilds the
    model on the same mesh for every trial point)."""
    key = (rows.shape, cols.shape, tuple(shape), rows.tobytes(), cols.tobytes())
    hit = _PATTERNS.get(key)
    if hit is None:
        if len(_PATTERNS) >= MAX_PATTERNS:
            _PATTERNS.pop(next(iter(_PATTERNS)))
        hit = _PATTERNS[key] = AssemblyPattern.of(np.asarray(rows), np.asarray(cols), shape)
    return hit


def assemble(local: np.ndarray, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> sp.csr_array:
    """Sum element blocks ``local[e]`` into a sparse matrix at (rows[e], cols[e])."""
    return _pattern(rows, cols, shape).matrix(local)


@dataclass(frozen=True)
class EdgeQuadrature:
    """Integration on a set of 3-node boundary edges (quadratic geometry)."""

    edges: np.ndarray  # (n_e, 3) node indices
    N: np.ndarray  # (q, 3)
    x: np.ndarray  # (n_e, q, 2) points
    normal: np.ndarray  # (n_e, q, 2) unit outward normal
    dA: np.ndarray  # (n_e, q) weights including 2 pi r and the line element
    s: np.ndarray  # (q,) reference coordinates

    @classmethod
    def on(cls, mesh: Mesh, edges: np.ndarray, n_points: int = 4) -> EdgeQuadrature:
        s, w = gauss_legendre(n_points)
        n, dn = edge_quadratic(s)
        xe = mesh.points[edges]  # (n_e, 3, 2)
        x = np.einsum("qk,eka->eqa", n, xe)
        t = np.einsum("qk,eka->eqa", dn, xe)
        length = np.linalg.norm(t, axis=-1)
        normal = np.stack([t[..., 1], -t[..., 0]], axis=-1) / length[..., None]
        da = length * w[None, :] * TWO_PI * x[..., 0]
        return cls(np.asarray(edges), n, x, normal, da, s)

    def load_vector(self, traction: np.ndarray, dofs: DofMap) -> np.ndarray:
        """Consistent nodal forces of a traction field (n_e, q, 2), as a global u-vector."""
        f_local = np.einsum("qk,eqa,eq->eka", self.N, traction, self.dA)
        f = np.zeros(dofs.n_u)
        np.add.at(f, 2 * self.edges, f_local[..., 0])
        np.add.at(f, 2 * self.edges + 1, f_local[..., 1])
        return f
