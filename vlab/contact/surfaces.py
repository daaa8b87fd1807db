"""Frictionless contact: a rigid sphere on biphasic surfaces, sliding between two bodies, and a body
on a rigid flat base (unilateral or adhesive).

Contact is imposed with Lagrange multipliers on mortar-weighted gaps (hat functions on the surface
nodes; the exact distance to the sphere, or the normal opening of a flat interface), and the fluid
boundary follows the contact state (drainage switching, meniscus-disc pressure ties).
Formulation: docs/theory/contact.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from vlab.fem.assembly import TWO_PI
from vlab.fem.element import edge_quadratic, gauss_legendre
from vlab.fem.mesh import Mesh, chain_edges

HALF_EDGE_POINTS = 4  # Gauss points on each half of a quadratic edge


@dataclass(frozen=True)
class SurfaceQuadrature:
    """Quadrature on a chain of 3-node edges with hat functions on every chain node.

    Each edge (a, m, b) is split at its middle node; on each half the two end
    nodes' hats are linear in the edge coordinate.  Arrays are per quadrature
    point q: the edge's three nodes, their quadratic shape functions, the two
    chain positions whose hats are non-zero there and the hat values, the
    reference position and the area weight 2 pi r |dX/ds| w.
    """

    nodes: np.ndarray  # chain nodes (global ids), ordered along the surface
    q_edge_nodes: np.ndarray  # (Q, 3)
    q_N: np.ndarray  # (Q, 3)
    q_hat_pos: np.ndarray  # (Q, 2) positions in ``nodes``
    q_hat: np.ndarray  # (Q, 2)
    q_X: np.ndarray  # (Q, 2)
    q_dA: np.ndarray  # (Q,)

    @classmethod
    def on(cls, mesh: Mesh, edges: np.ndarray) -> SurfaceQuadrature:
        edges = np.asarray(edges)
        nodes = chain_edges(edges)
        pos = np.full(mesh.n_nodes, -1)
        pos[nodes] = np.arange(nodes.size)
        s, w = gauss_legendre(HALF_EDGE_POINTS)
        X = mesh.points[edges]  # (E, 3, 2)
        en, nn, hp, hv, xx, da = [], [], [], [], [], []  # per half, (E, q, ...)
        for lo, hi in ((-1.0, 0.0), (0.0, 1.0)):
            xi = lo + (s + 1.0) * 0.5 * (hi - lo)
            wq = w * 0.5 * (hi - lo)
            n, dn = edge_quadratic(xi)
            x = np.matmul(n, X)  # (E, q, 2)
            t = np.matmul(dn, X)
            if lo < 0:  # half a-m: hats of a (1 at xi=-1) and m (1 at xi=0)
                ends, hval = edges[:, [0, 1]], np.stack([-xi, 1 + xi], -1)
            else:  # half m-b
                ends, hval = edges[:, [1, 2]], np.stack([1 - xi, xi], -1)
            shape = (edges.shape[0], xi.size)
            en.append(np.broadcast_to(edges[:, None, :], (*shape, 3)))
            nn.append(np.broadcast_to(n, (*shape, 3)))
            hp.append(np.broadcast_to(pos[ends][:, None, :], (*shape, 2)))
            hv.append(np.broadcast_to(hval, (*shape, 2)))
            xx.append(x)
            da.append(TWO_PI * x[..., 0] * np.linalg.norm(t, axis=-1) * wq)
        # points ordered by edge, then half, then Gauss point
        return cls(
            nodes, *(np.stack(a, axis=1).reshape(-1, *a[0].shape[2:]) for a in (en, nn, hp, hv, xx, da))
        )

    @property
    def n(self) -> int:
        return self.nodes.size

    def weights(self) -> np.ndarray:
        """int psi_i dA per chain node (mm^2)."""
        w = np.zeros(self.n)
        np.add.at(w, self.q_hat_pos, self.q_hat * self.q_dA[:, None])
        return w

    def hat_matrix(self) -> sp.csr_array:
        """(n_chain x Q) matrix of psi_i(q) dA_q: weighted integrals of point values."""
        q = np.arange(self.q_dA.size)
        rows = self.q_hat_pos.ravel()
        cols = np.repeat(q, 2)
        vals = (self.q_hat * self.q_dA[:, None]).ravel()
        return sp.csr_array((vals, (rows, cols)), shape=(self.n, q.size))

    def positions(self, u: np.ndarray) -> np.ndarray:
        """Deformed positions of the quadrature points for nodal displacements u (n_nodes, 2)."""
        return self.q_X + np.einsum("qk,qka->qa", self.q_N, u[self.q_edge_nodes])


@dataclass(frozen=True)
class Sphere:
    """A rigid sphere of radius R whose centre starts at (0, z_center) and moves down by w."""

    radius_mm: float
    z_center_mm: float

    def center(self, w: float) -> np.ndarray:
        return np.array([0.0, self.z_center_mm - w])


class SphereContact:
    """Weighted gaps of one body's surface against the rigid sphere."""

    def __init__(self, name: str, mesh: Mesh, edges: np.ndarray, sphere: Sphere):
        self.name = name
        self.sphere = sphere
        self.quad = SurfaceQuadrature.on(mesh, edges)
        self.hats = self.quad.hat_matrix()
        self.w = self.quad.weights()
        self.r = mesh.points[self.quad.nodes, 0]
        self.n_nodes_mesh = mesh.n_nodes
        c0 = sphere.center(0.0)
        d0 = self.quad.q_X - c0
        self._n0 = d0 / np.linalg.norm(d0, axis=1, keepdims=True)
        self.gradient_entries = self._gradient_entries()
        en = 2 * self.quad.q_edge_nodes.ravel()
        self._force_slots = np.concatenate([en, en + 1])  # (r, z) of each (point, edge node)
        self.G0 = self._gradient(self._n0)

    @property
    def n(self) -> int:
        return self.quad.n

    def _normals(self, u: np.ndarray, w: float) -> tuple[np.ndarray, np.ndarray]:
        d = self.quad.positions(u) - self.sphere.center(w)
        dist = np.linalg.norm(d, axis=1)
        return dist - self.sphere.radius_mm, d / dist[:, None]

    def gaps(self, u: np.ndarray, w: float) -> np.ndarray:
        """Weighted gaps (mm^3) for nodal displacements u (n_nodes, 2) and indenter travel w."""
        g, _ = self._normals(u, w)
        return self.hats @ g

    def force(self, u: np.ndarray, w: float, lam: np.ndarray, reference: bool = False) -> np.ndarray:
        """G^T lambda over (u-dofs, w): nodal contact forces and the force on the indenter.

        With the current normals unless ``reference``; the w entry is minus the
        sphere's push on the body, i.e. -F_z."""
        q = self.quad
        nrm = self._n0 if reference else self._normals(u, w)[1]
        a = np.einsum("qa,qa->q", q.q_hat, lam[q.q_hat_pos]) * q.q_dA  # traction x area per point
        fq = a[:, None, None] * q.q_N[:, :, None] * nrm[:, None, :]  # (Q, 3, 2)
        vals = np.concatenate([fq[..., 0].ravel(), fq[..., 1].ravel()])
        f = np.bincount(self._force_slots, weights=vals, minlength=2 * self.n_nodes_mesh + 1)
        f[-1] = float(a @ nrm[:, 1])
        return f

    def force_z_N(self, u: np.ndarray, w: float, lam: np.ndarray) -> float:
        """Vertical force of the sphere on this surface (N, downward positive)."""
        q = self.quad
        if not lam.any():
            return 0.0
        a = np.einsum("qa,qa->q", q.q_hat, lam[q.q_hat_pos]) * q.q_dA
        return -float(a @ self._normals(u, w)[1][:, 1])

    def gradient_change_values(self, u: np.ndarray, w: float) -> np.ndarray:
        """The entries (:attr:`gradient_entries`, duplicates unsummed) of G(u, w) - G0: the
        gradient's change from the reference normals, the part the sensitivities add to the chord
        iteration's matrix."""
        _, _, coefs, point, comp = self.gradient_entries
        return coefs * (self._normals(u, w)[1] - self._n0)[point, comp]

    def geometric_stiffness_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols), each (Q, 7, 7), of :meth:`geometric_stiffness_values` over (u-dofs, w):
        the 7 coordinates a point moves with are (edge node k, component) for k < 3, and w."""
        q = self.quad
        nq = q.q_dA.size
        cols = np.concatenate(
            [
                (2 * q.q_edge_nodes[:, :, None] + np.arange(2)[None, None, :]).reshape(nq, 6),
                np.full((nq, 1), 2 * self.n_nodes_mesh),
            ],
            axis=1,
        )
        return (np.broadcast_to(cols[:, :, None], (nq, 7, 7)), np.broadcast_to(cols[:, None, :], (nq, 7, 7)))

    def geometric_stiffness_values(self, u: np.ndarray, w: float, lam: np.ndarray) -> np.ndarray:
        """d(G(u, w)^T lambda)/d(u-dofs, w) at fixed multipliers (the sphere's curvature), as (Q, 7, 7)
        entries on :meth:`geometric_stiffness_pattern` (duplicates add up):
        sum_q a_q J_q^T (I - n n^T) / |d_q| J_q with d_q the point's distance vector to the centre
        and J_q = d d_q / d(u-dofs, w) (edge shape functions; +e_z for w)."""
        q = self.quad
        d = q.positions(u) - self.sphere.center(w)
        dist = np.linalg.norm(d, axis=1)
        nrm = d / dist[:, None]
        a = np.einsum("qa,qa->q", q.q_hat, lam[q.q_hat_pos]) * q.q_dA
        proj = (np.eye(2)[None] - nrm[:, :, None] * nrm[:, None, :]) * (a / dist)[:, None, None]  # (Q,2,2)
        weight = np.concatenate([np.repeat(q.q_N, 2, axis=1), np.ones((q.q_dA.size, 1))], axis=1)  # (Q, 7)
        comp = np.array([0, 1, 0, 1, 0, 1, 1])  # the component each coordinate moves (w moves z)
        return weight[:, :, None] * weight[:, None, :] * proj[:, comp[:, None], comp[None, :]]

    def geometric_stiffness(self, u: np.ndarray, w: float, lam: np.ndarray) -> sp.csr_array:
        """:meth:`geometric_stiffness_values` assembled over (u-dofs, w) x (u-dofs, w)."""
        rows, cols = self.geometric_stiffness_pattern()
        vals = self.geometric_stiffness_values(u, w, lam)
        n = 2 * self.n_nodes_mesh + 1
        m = sp.coo_array((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(n, n))
        m.sum_duplicates()
        return m.tocsr()

    def _gradient_entries(self) -> tuple[np.ndarray, ...]:
        """The gradient's entries, duplicates included, as (row, col, coef, point, comp): entry
        value coef * n[point, comp] for the normals n (chain node a's hat at point q, the edge's
        node k moving in comp, or the indenter's w moving in z)."""
        q = self.quad
        nq = q.q_dA.size
        hw = q.q_hat * q.q_dA[:, None]  # (Q, 2)
        rows, cols, coefs, comps = [], [], [], []
        for a in range(2):  # hat of chain node a at q
            for k in range(3):  # edge node k
                for comp in range(2):
                    rows.append(q.q_hat_pos[:, a])
                    cols.append(2 * q.q_edge_nodes[:, k] + comp)
                    coefs.append(hw[:, a] * q.q_N[:, k])
                    comps.append(comp)
            rows.append(q.q_hat_pos[:, a])
            cols.append(np.full(nq, 2 * self.n_nodes_mesh))  # the indenter's w
            coefs.append(hw[:, a])
            comps.append(1)
        point = np.tile(np.arange(nq), len(comps))
        return (
            np.concatenate(rows),
            np.concatenate(cols),
            np.concatenate(coefs),
            point,
            np.repeat(np.array(comps), nq),
        )

    def _gradient(self, nrm: np.ndarray) -> sp.csr_array:
        rows, cols, coefs, point, comp = self.gradient_entries
        m = sp.coo_array((coefs * nrm[point, comp], (rows, cols)), shape=(self.n, 2 * self.n_nodes_mesh + 1))
        m.sum_duplicates()
        return m.tocsr()


class FlatContact:
    """Normal opening between a body's flat bottom and the flat top of the body below it.

    The interface is conforming (node pairs at equal reference positions) and
    sliding is small, as in the small-strain theory: the opening is
    u_z(upper) - u_z(lower), weighted by the hats of the upper surface.
    """

    def __init__(self, name: str, mesh: Mesh, upper_edges: np.ndarray, lower_nodes: np.ndarray):
        self.name = name
        self.quad = SurfaceQuadrature.on(mesh, upper_edges)
        self.w = self.quad.weights()
        self.r = mesh.points[self.quad.nodes, 0]
        pts = mesh.points
        lower = np.asarray(lower_nodes)
        partner = {}
        for nd in self.quad.nodes:
            d = np.linalg.norm(pts[lower] - pts[nd], axis=1)
            j = int(np.argmin(d))
            if d[j] > 1e-9 * max(1.0, np.abs(pts).max()):
                raise ValueError(
                    f"contact {name}: node at r={pts[nd, 0]:g}, z={pts[nd, 1]:g} has no "
                    "partner on the lower surface; the interface meshes must match"
                )
            partner[int(nd)] = int(lower[j])
        self.partner = np.array([partner[int(v)] for v in self.quad.nodes])
        # gap_i = sum_j W_ij (u_z(upper_j) - u_z(lower_j)), W the lumped-consistent hat integrals
        q = self.quad
        n_mesh = mesh.n_nodes
        rows, cols, vals = [], [], []
        hw_coo = q.hat_matrix().tocoo()
        for k in range(3):
            nk = q.q_edge_nodes[:, k]
            lk = np.array([partner[int(v)] for v in nk])
            val = hw_coo.data * q.q_N[hw_coo.col, k]
            rows += [hw_coo.row, hw_coo.row]
            cols += [2 * nk[hw_coo.col] + 1, 2 * lk[hw_coo.col] + 1]
            vals += [val, -val]
        g = sp.coo_array(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(self.n, 2 * n_mesh + 1),
        )
        g.sum_duplicates()
        self.G0 = g.tocsr()

    @property
    def n(self) -> int:
        return self.quad.n

    def gaps(self, u: np.ndarray, w: float) -> np.ndarray:
        full = np.concatenate([u.ravel(), [w]])
        return self.G0 @ full


class BaseContact:
    """Frictionless contact of a body's flat bottom with a rigid flat base (the rig's container floor).

    The gap of chain node i is the weighted lift of the surface, g_i = int psi_i u_z dA (mm^3), the
    base being at the surface's reference height: g >= 0, and the contact pressure lambda_i
    (MPa, pushing the body up) >= -``tension_limit_MPa``.  With a zero limit the contact is
    unilateral (the bottom may lift off); a positive limit is an adhesive bond of that tensile
    strength that lets go where the pull exceeds it and bonds again where the surface comes
    back down (an oil film's suction, not a glue with memory).  No friction: u_r is free.
    """

    def __init__(self, name: str, mesh: Mesh, edges: np.ndarray, tension_limit_MPa: float = 0.0):
        if not (np.isfinite(tension_limit_MPa) and tension_limit_MPa >= 0.0):
            raise ValueError(f"contact {name}: tension_limit_MPa must be >= 0, got {tension_limit_MPa!r}")
        self.name = name
        self.tension_limit = float(tension_limit_MPa)
        self.quad = SurfaceQuadrature.on(mesh, edges)
        self.w = self.quad.weights()
        self.r = mesh.points[self.quad.nodes, 0]
        q = self.quad
        hw = q.hat_matrix().tocoo()
        rows = np.concatenate([hw.row] * 3)
        cols = np.concatenate([2 * q.q_edge_nodes[hw.col, k] + 1 for k in range(3)])
        vals = np.concatenate([hw.data * q.q_N[hw.col, k] for k in range(3)])
        g = sp.coo_array((vals, (rows, cols)), shape=(self.n, 2 * mesh.n_nodes + 1))
        g.sum_duplicates()
        self.G0 = g.tocsr()

    @property
    def n(self) -> int:
        return self.quad.n

    def gaps(self, u: np.ndarray, w: float) -> np.ndarray:
        return self.G0 @ np.concatenate([u.ravel(), [w]])

    def force_z_N(self, lam: np.ndarray) -> float:
        """Upward force of the base on the body (N): int lambda dA with lambda on the hats."""
        return float(self.w @ lam)


@dataclass
class ContactState:
    """Multipliers and active flags of every contact surface."""

    lam: dict[str, np.ndarray]
    active: dict[str, np.ndarray]

    def copy(self) -> ContactState:
        return ContactState(
            {k: v.copy() for k, v in self.lam.items()}, {k: v.copy() for k, v in self.active.items()}
        )

    def signature(self) -> bytes:
        return b"".join(np.packbits(self.active[k]).tobytes() for k in sorted(self.active))


@dataclass
class DrainageRule:
    """A surface pressure node that drains when its controlling contact node is not active.

    ``p_dof`` drains (p = 0) while ``contact``'s chain node ``index`` is inactive.
    """

    p_dof: int
    contact: str
    index: int


@dataclass
class PressureTie:
    """Pressure continuity across an interface while the pair is in contact."""

    p_upper: int
    p_lower: int
    contact: str
    index: int


@dataclass
class InterfaceSet:
    """Everything that switches with contact: the surfaces, their drainage and pressure ties."""

    spheres: list[SphereContact] = field(default_factory=list)
    flats: list[FlatContact] = field(default_factory=list)
    drainage: list[DrainageRule] = field(default_factory=list)
    ties: list[PressureTie] = field(default_factory=list)
    bases: list[BaseContact] = field(default_factory=list)

    def all(self) -> list:
        return [*self.spheres, *self.flats, *self.bases]

    def initial_state(self, mesh: Mesh, u: np.ndarray | None = None, w: float = 0.0) -> ContactState:
        """Nodes with a closed (or negative) weighted gap start active."""
        u = np.zeros((mesh.n_nodes, 2)) if u is None else u
        lam, act = {}, {}
        for c in self.all():
            g = c.gaps(u, w) / c.w
            lam[c.name] = np.zeros(c.n)
            act[c.name] = g <= 1e-12
            if isinstance(c, SphereContact) and not act[c.name].any():
                act[c.name][np.argmin(g)] = True  # the first point the sphere touches
        return ContactState(lam, act)
