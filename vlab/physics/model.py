"""The discrete biphasic model: mesh, degrees of freedom, operators and boundary conditions.

A :class:`BiphasicModel` assembles only what its scene needs: the coupling and
conductivity operators are skipped for a drained (equilibrium-only) model.
Boundary conditions are sets of degrees of freedom: fixed or prescribed
displacements (Dirichlet on u), drained edges (p = 0) and nodal load vectors
scaled by load histories.  Impervious edges are the natural condition and need
nothing.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from vlab.fem.assembly import (
    Basis,
    DofMap,
    EdgeQuadrature,
    assemble,
    conductivity_local,
    coupling_local,
    element_metric,
    stiffness_local,
)
from vlab.fem.mesh import Mesh
from vlab.physics.loads import PiecewiseLinear
from vlab.physics.materials import Biphasic
from vlab.physics.viscoelastic import ViscoelasticHistory

# Pressure stabilisation of Taylor--Hood: the mass balance gains -div(beta grad dp/dt),
# beta = alpha h h^T / H_A per element, against pressure overshoot under short steps.
# Why, and the choice of alpha: docs/theory/stabilisation.md (tests/test_stability.py).
STABILIZATION_ALPHA = 0.2


@dataclass(frozen=True)
class NodalLoad:
    """A load vector over the u-dofs, scaled in time by ``history``."""

    vector: np.ndarray
    history: PiecewiseLinear


@dataclass(frozen=True)
class PrescribedDisplacement:
    """u[dofs] = values * history(t)."""

    dofs: np.ndarray
    values: np.ndarray
    history: PiecewiseLinear


@dataclass
class BoundaryConditions:
    fixed_u: list[np.ndarray] = field(default_factory=list)  # u = 0
    drained_p: list[np.ndarray] = field(default_factory=list)  # p = 0
    prescribed: list[PrescribedDisplacement] = field(default_factory=list)
    loads: list[NodalLoad] = field(default_factory=list)


class BiphasicModel:
    """Operators K, Q, H of a meshed body set and its constraint sets."""

    def __init__(
        self,
        mesh: Mesh,
        materials: dict[str, Biphasic],
        bcs: BoundaryConditions,
        transient: bool = True,
        stabilization: float = STABILIZATION_ALPHA,
        dofs: DofMap | None = None,
    ):
        """``dofs`` numbers the unknowns (default :meth:`DofMap.for_mesh`); a map that gives several
        pressure nodes one number ties their pressures to one unknown (the assembly sums their
        rows), as the falling-head permeameter ties the face under its oil column."""
        t0 = time.perf_counter()
        missing = [r for r in mesh.regions if r not in materials]
        if missing:
            raise ValueError(f"no material given for mesh region(s) {missing}")
        self.mesh = mesh
        self.materials = materials
        self.bcs = bcs
        self.transient = transient
        self._step_terms: list | None = None
        self.dofs = dofs if dofs is not None else DofMap.for_mesh(mesh)
        self.basis = Basis(mesh)
        regions = [materials[r] for r in mesh.regions]
        d = np.stack([m.solid.d_matrix() for m in regions])[mesh.cell_region]
        kt = np.stack([m.permeability.tensor() for m in regions])[mesh.cell_region]
        cu = self.dofs.cell_u(mesh.cells)
        cp = self.dofs.cell_p(mesh.cells) - self.dofs.n_u
        self._cu, self._cp = cu, cp
        self.stabilization = stabilization
        nu, npr = self.dofs.n_u, self.dofs.n_p
        self.K = assemble(stiffness_local(self.basis, d), cu, cu, (nu, nu))
        branches = []
        for ir, mat in enumerate(regions):
            cells = np.nonzero(mesh.cell_region == ir)[0]
            for d_i, tau in mat.solid.branches():  # the branch's stiffness: its region's cells
                branches.append((assemble(stiffness_local(self.basis, d_i, cells), cu, cu, (nu, nu)), tau))
        self.viscoelastic = ViscoelasticHistory(branches, nu) if branches and transient else None
        if transient:
            self.Q = assemble(coupling_local(self.basis), cu, cp, (nu, npr))
            self.H = assemble(conductivity_local(self.basis, kt), cp, cp, (npr, npr))
            laws = [m.permeability for m in regions]
            self.nonlinear_permeability = any(law.strain_dependent for law in laws)
            if self.nonlinear_permeability:
                self._laws = laws
                self._div_b = self.basis.divergence_operator()  # (e, g, 18)
            h_a = 0.5 * (d[:, 0, 0] + d[:, 1, 1])
            beta = stabilization * element_metric(mesh) / h_a[:, None, None]
            self.S = assemble(conductivity_local(self.basis, beta), cp, cp, (npr, npr))
        else:
            self.Q = sp.csr_array((nu, npr))
            self.H = sp.csr_array((npr, npr))
            self.S = sp.csr_array((npr, npr))
            self.nonlinear_permeability = False
        self._constrained()
        self._reaction_rows: dict[tuple[int, int], sp.csr_array] = {}
        self.assembly_s = time.perf_counter() - t0

    # ------------------------------------------------------------------ constraints
    def _constrained(self) -> None:
        n = self.dofs.n
        fixed = np.zeros(n, dtype=bool)
        for dofs in self.bcs.fixed_u:
            fixed[dofs] = True
        for pd in self.bcs.prescribed:
            fixed[pd.dofs] = True
        u_fixed = fixed[: self.dofs.n_u].copy()
        for dofs in self.bcs.drained_p:
            fixed[dofs] = True
        if not self.transient:
            fixed[self.dofs.n_u :] = True
        self.constrained = fixed
        self.free = np.nonzero(~fixed)[0]
        self.fixed = np.nonzero(fixed)[0]
        self.u_free = np.nonzero(~u_fixed)[0]
        self.u_fixed = np.nonzero(u_fixed)[0]

    def dirichlet_values(self, t: float) -> np.ndarray:
        """Full-length vector with the prescribed values at time t (zero elsewhere)."""
        x = np.zeros(self.dofs.n)
        for pd in self.bcs.prescribed:
            x[pd.dofs] = pd.values * pd.history(t)
        return x

    def force(self, t: float) -> np.ndarray:
        """External nodal force vector on the u-dofs at time t."""
        f = np.zeros(self.dofs.n_u)
        for ld in self.bcs.loads:
            f += ld.vector * ld.history(t)
        return f

    # ------------------------------------------------------------------ block matrices
    def saddle_blocks(self) -> tuple[sp.csr_array, sp.csr_array]:
        """A0, A1 with A(c) = A0 + c A1 = [[K, -Q], [-Q^T, -S - c H]]."""
        a0 = sp.block_array([[self.K, -self.Q], [-self.Q.T, -self.S]], format="csr")
        a1 = sp.block_array([[sp.csr_array(self.K.shape), None], [None, -self.H]], format="csr")
        return a0, a1

    def conductivity(self, x: np.ndarray, laws: list | None = None) -> tuple[sp.csr_array, sp.csr_array]:
        """H(x) with the strain-dependent permeability k(e) at the Gauss points, and its
        consistent tangent T = d(H(x) p)/du (n_p x n_u) for Newton's method; ``laws`` (one per
        region) replace the model's own (the sensitivities' perturbed laws)."""
        b = self.basis
        e_g = np.einsum("egk,ek->eg", self._div_b, x[self._cu])
        k = np.empty_like(e_g)
        dk = np.empty_like(e_g)
        for ir, law in enumerate(laws or self._laws):
            sel = self.mesh.cell_region == ir
            k[sel], dk[sel] = law.k(e_g[sel])
        h_local = np.einsum("egia,egja,eg->eij", b.dMdx, b.dMdx, k * b.dV, optimize=True)
        grad_p = np.einsum("egka,ek->ega", b.dMdx, x[self.dofs.n_u + self._cp])
        t_local = np.einsum("egia,ega,egk,eg->eik", b.dMdx, grad_p, self._div_b, dk * b.dV, optimize=True)
        npr, nu = self.dofs.n_p, self.dofs.n_u
        return (
            assemble(h_local, self._cp, self._cp, (npr, npr)),
            assemble(t_local, self._cp, self._cu, (npr, nu)),
        )

    def step_terms(self) -> list[tuple[sp.csr_array, object]]:
        """The step matrix as sum coef(c, dt) M: A0, c A1 and, per viscous branch, g_i(dt) K_i.

        c is the mass balance's step coefficient (dt for backward Euler, 0 for an
        instantaneous jump), dt the step length seen by the solid's history.  Assembled once per
        model (every linear system of a run -- transient, undrained, contact -- shares them).
        """
        if self._step_terms is not None:
            return list(self._step_terms)
        a0, a1 = self.saddle_blocks()
        terms: list[tuple[sp.csr_array, object]] = [(a0, lambda c, dt: 1.0), (a1, lambda c, dt: c)]
        if self.viscoelastic is not None:
            npr = self.dofs.n_p
            for i, K in enumerate(self.viscoelastic.K):
                block = sp.block_array([[K, None], [None, sp.csr_array((npr, npr))]], format="csr")
                terms.append((block, lambda c, dt, i=i: float(self.viscoelastic.coefficients(dt)[1][i])))
        self._step_terms = terms
        return list(terms)

    # ------------------------------------------------------------------ derived quantities
    def reaction(self, x: np.ndarray, t: float, dofs: np.ndarray) -> np.ndarray:
        """Constraint reactions at u-dofs: K u + sum K_i v_i - Q p - f (the force the support
        exerts).  ``x`` is a state as the integrator records it; a viscoelastic model's branch
        displacements v_i are its last entries."""
        key = np.asarray(dofs).tobytes()  # by content: an id could be recycled by another array
        if key not in self._reaction_rows:
            rows = [sp.hstack([self.K[dofs], -self.Q[dofs]], format="csr")]
            if self.viscoelastic is not None:
                rows.append(sp.hstack([K[dofs] for K in self.viscoelastic.K], format="csr"))
            self._reaction_rows[key] = rows
        rows = self._reaction_rows[key]
        r = rows[0] @ x[: self.dofs.n] - self.force(t)[dofs]
        if self.viscoelastic is not None and x.size >= self.dofs.n + self.viscoelastic.size:
            r += rows[1] @ x[-self.viscoelastic.size :]  # (a drained state has relaxed branches)
        return r

    def reaction_derivative(self, x: np.ndarray, s: np.ndarray, deriv, dofs: np.ndarray) -> np.ndarray:
        """d/dtheta of :meth:`reaction` at dofs: the reaction of the sensitivity s plus the
        operators' derivative (``deriv``, a :class:`~vlab.physics.sensitivity.ModelDerivative`)
        on the state x (loads do not depend on material parameters)."""
        r = self.reaction(s, 0.0, dofs) + self.force(0.0)[dofs]  # linear part, without the load
        r += deriv.dK[dofs] @ x[: self.dofs.n_u]
        if self.viscoelastic is not None and x.size >= self.dofs.n + self.viscoelastic.size:
            for dk, v in zip(deriv.dK_branches, self.viscoelastic.split(x[-self.viscoelastic.size :])):
                r += dk[dofs] @ v
        return r

    def solid_volume_change(self, x: np.ndarray) -> float:
        """int div u dV (mm^3), exact for the discrete field through the partition of unity."""
        return float(np.sum(self.Q.T @ x[: self.dofs.n_u]))


def traction_load(mesh: Mesh, dofs: DofMap, boundary: str, traction: tuple[float, float]) -> np.ndarray:
    """Consistent nodal forces of a uniform traction (t_r, t_z) in MPa on a boundary."""
    eq = EdgeQuadrature.on(mesh, mesh.boundary_edges(boundary))
    tr = np.broadcast_to(np.asarray(traction, float), eq.x.shape)
    return eq.load_vector(tr, dofs)


def pressure_load(mesh: Mesh, dofs: DofMap, boundary: str, pressure: float) -> np.ndarray:
    """Consistent nodal forces of a normal pressure (compression positive) on a boundary."""
    eq = EdgeQuadrature.on(mesh, mesh.boundary_edges(boundary))
    return eq.load_vector(-pressure * eq.normal, dofs)
