"""The falling-head permeameter's discrete model: a disc whose loaded face is open to an oil column
whose head is a state of the model, and the step control that refills the column.

The face under the column (the *opening*) has one pressure unknown P = rho g h: its pressure
nodes are tied (:class:`~vlab.physics.model.BiphasicModel`'s ``dofs`` hook), so the assembly sums
their mass-balance rows into the face's flux.  The column adds two terms to that row and column
(docs/theory/characterisation.md):

* storage: the tube's continuity, (pi d^2 / 4) dh/dt = -(flux into the disc), is a capacity
  C = A_tube / (rho g) on dP/dt, added to the stabilisation block S (which the integrators treat as
  a d/dt term, so backward Euler and BDF2 integrate the head ODE with the FE system);
* load: the oil's pressure on the face, total traction -P n, is a coupling column f (the consistent
  nodal forces of a unit pressure on the face) added to Q's column of P; its transpose in the mass
  balance is the volume the face sweeps as the disc deforms, which the column follows.

:class:`HeadSteps` is the step control (:mod:`vlab.solve.stepper`): blocks of equal steps doubling
from a small first step, capped; when the head has fallen below the last reading it refills the
column (the next repeat starts from the disc's state with P = rho g h_start) until the repeats are
done.  It records every accepted step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from vlab.core.errors import SolverError
from vlab.fem.assembly import DofMap
from vlab.fem.mesh import Block, BoundaryLayer, Mesh, build_mesh
from vlab.physics.model import BiphasicModel, BoundaryConditions, pressure_load
from vlab.scenes.specimen import Disc, z_layout
from vlab.solve.schedules import GROWTH

NR_OPENING, NR_RIM = 10, 12  # radial elements under the opening and under the clamp (refine 0)
# elements shrink geometrically to the edge of the opening (r = D/2), where the flux is singular,
# and to the two faces, where each fill starts a consolidation layer
# (the apparent k of a clamped PU15 disc is 0.5 % above its extrapolated limit at refine 0,
# converging at order ~1.2: tests/test_characterisation.py)
R_IN = BoundaryLayer(first=0.002, growth=1.4, at="end")
R_OUT = BoundaryLayer(first=0.00125, growth=1.4, at="start")
NZ_HALF = 8  # elements in each half of a homogeneous disc
Z_LO = BoundaryLayer(first=0.004, growth=1.4, at="start")
Z_HI = BoundaryLayer(first=0.004, growth=1.4, at="end")
NZ_CORE, NZ_LAYER = 8, 4  # a layered disc: the core (in two graded halves) and each layer


def _z_blocks(disc: Disc) -> list[tuple[float, float, int, float, str]]:
    """(z0, z1, elements, grading, region) bottom up: the core split in two halves graded to the
    faces (or to the layers), each layer uniform."""
    out = []
    for z0, z1, n, _, region in z_layout(disc, NZ_CORE if disc.layered else 2 * NZ_HALF, NZ_LAYER):
        if region == "disc":
            zm = 0.5 * (z0 + z1)
            out += [(z0, zm, n // 2, Z_LO, region), (zm, z1, n // 2, Z_HI, region)]
        else:
            out.append((z0, z1, n, 1.0, region))
    return out


def permeameter_mesh(disc: Disc, opening_mm: float, rim: str, refine: int) -> Mesh:
    """The disc under the opening (r < D/2) and, with ``rim = "clamped"``, its clamped rim
    (D/2 < r < R).  Boundaries: axis, opening, filter, and wall (sealed) or clamp_top,
    clamp_bottom, edge (clamped)."""
    a = 0.5 * opening_mm
    zs = _z_blocks(disc)
    blocks = []
    for i, (z0, z1, nz, gz, region) in enumerate(zs):
        first, last = i == 0, i == len(zs) - 1
        names = {"left": "axis"}
        if rim == "sealed":
            names["right"] = "wall"
        if first:
            names["bottom"] = "filter"
        if last:
            names["top"] = "opening"
        nr = 1 if rim == "sealed" else NR_OPENING
        gr = 1.0 if rim == "sealed" else R_IN
        blocks.append(Block(((0, z0), (a, z0), (a, z1), (0, z1)), nr, nz, gr, gz, names=names, region=region))
        if rim == "clamped":
            names = {"right": "edge"}
            if first:
                names["bottom"] = "clamp_bottom"
            if last:
                names["top"] = "clamp_top"
            R = disc.radius_mm
            blocks.append(
                Block(((a, z0), (R, z0), (R, z1), (a, z1)), NR_RIM, nz, R_OUT, gz, names=names, region=region)
            )
    return build_mesh([b.refined(refine) for b in blocks])


def tied_dofmap(mesh: Mesh, nodes: np.ndarray) -> tuple[DofMap, int]:
    """The default numbering with the pressures of ``nodes`` tied into one unknown; (map, its dof)."""
    base = DofMap.for_mesh(mesh)
    tied = base.p_index[np.asarray(nodes, int)]
    tied = tied[tied >= 0]
    new = np.arange(base.n_p)
    new[tied] = tied.min()
    keep, inverse = np.unique(new, return_inverse=True)
    p_index = base.p_index.copy()
    has_p = p_index >= 0
    p_index[has_p] = inverse[p_index[has_p]]
    dofs = DofMap(base.n_nodes, base.p_nodes[keep], p_index)
    return dofs, int(dofs.n_u + inverse[tied.min()])


class ColumnModel(BiphasicModel):
    """A biphasic model whose ``opening`` face is under an oil column of capacity
    ``capacity_mm5_N`` = A_tube / (rho g): one pressure unknown ``head_dof`` = rho g h there."""

    def __init__(self, mesh: Mesh, materials: dict, bcs_of, capacity_mm5_N: float):
        dofs, self.head_dof = tied_dofmap(mesh, mesh.boundary_nodes("opening"))
        super().__init__(mesh, materials, bcs_of(dofs), dofs=dofs)
        n_u, j = dofs.n_u, self.head_dof - dofs.n_u
        self.face_load = pressure_load(mesh, dofs, "opening", 1.0)  # nodal forces of P = 1 MPa
        rows = np.nonzero(self.face_load)[0]
        self.Q = sp.csr_array(
            self.Q + sp.csr_array((self.face_load[rows], (rows, np.full(rows.size, j))), shape=self.Q.shape)
        )
        self.S = sp.csr_array(self.S + sp.csr_array(([capacity_mm5_N], ([j], [j])), shape=self.S.shape))
        self.capacity_mm5_N = capacity_mm5_N
        self.n_u = n_u

    def swept_volume(self, x: np.ndarray) -> float:
        """1^T Q'^T u (mm^3): the disc's volume change plus the volume its loaded face sweeps,
        i.e. the oil the disc's deformation draws from the column."""
        return float(np.sum(self.Q.T @ x[: self.n_u]))


def permeameter_model(
    disc: Disc, opening_mm: float, rim: str, edge: str, filter_: str, capacity: float, refine: int
) -> ColumnModel:
    mesh = permeameter_mesh(disc, opening_mm, rim, refine)

    def bcs_of(dofs: DofMap) -> BoundaryConditions:
        bcs = BoundaryConditions()
        nodes = mesh.boundary_nodes
        bcs.fixed_u += [dofs.u(nodes("axis"), 0), dofs.u(nodes("filter"), 1)]
        if filter_ == "bonded":
            bcs.fixed_u.append(dofs.u(nodes("filter"), 0))
        bcs.drained_p.append(dofs.p(nodes("filter")))
        if rim == "sealed":
            bcs.fixed_u.append(dofs.u(nodes("wall"), 0))
        else:
            for face in ("clamp_top", "clamp_bottom"):
                bcs.fixed_u += [dofs.u(nodes(face), 0), dofs.u(nodes(face), 1)]
            if edge == "drained":
                bcs.drained_p.append(dofs.p(nodes("edge")))
        return bcs

    return ColumnModel(mesh, disc.materials, bcs_of, capacity)


@dataclass
class Record:
    """Per accepted step: time, repeat, P and the flows (mm^3/s): out of the tube, out through the
    filter (and the edge), and the rate of the disc's swept volume; the top centre's settlement."""

    t: list = field(default_factory=list)
    repeat: list = field(default_factory=list)
    P: list = field(default_factory=list)
    q_tube: list = field(default_factory=list)
    q_out: list = field(default_factory=list)
    dV: list = field(default_factory=list)
    u_top: list = field(default_factory=list)


class HeadSteps:
    """The falling-head runs' step control: after each (re)fill, ``steps_per_level`` equal steps
    from ``dt_first``, doubling up to ``dt_max``; a repeat ends with the step on which P falls to
    ``P_end`` or below; then the column is refilled to ``P_start``; ``repeats`` runs in all.
    A repeat that lasts more than ``t_limit`` is a SolverError (a nearly impervious disc)."""

    def __init__(
        self, model: ColumnModel, integrator, P_start, P_end, repeats, dt_first, spl, dt_max, t_limit
    ):
        self.model, self.integrator = model, integrator
        self.P_start, self.P_end, self.repeats = P_start, P_end, repeats
        self.dt_first, self.spl, self.dt_max, self.t_limit = dt_first, spl, dt_max, t_limit
        self.rec = Record()
        self.done = 0
        drained = np.zeros(model.dofs.n, bool)
        for d in model.bcs.drained_p:
            drained[d] = True
        self.out_rows = np.nonzero(drained[model.dofs.n_u :])[0]
        self.g_op = sp.hstack([model.Q.T, model.S], format="csr")[self.out_rows]  # (Q'^T u + S p) rows
        self.h_rows = model.H[self.out_rows]
        top = model.mesh.boundary_nodes("opening")
        self.i_uz_top = 2 * int(top[np.argmin(model.mesh.points[top, 0])]) + 1

    def _fill(self, stepper) -> None:
        x = stepper.x.copy()
        x[self.model.head_dof] = self.P_start
        stepper.history = [(stepper.t, x)]
        stepper.x = x
        self.t0, self.dt, self.k = stepper.t, self.dt_first, 0
        self._record(stepper.t, x, None)

    def start(self, stepper) -> None:
        self._fill(stepper)

    def finished(self, stepper) -> bool:
        return self.done >= self.repeats

    def advance(self, stepper):
        if self.k < 0:  # the last step ended a repeat
            self._fill(stepper)
        ta = stepper.t
        tb = ta + self.dt
        if tb - self.t0 > self.t_limit:
            raise SolverError(
                f"the head did not fall to its last reading within {self.t_limit:.4g} s of repeat "
                f"{self.done + 1} (ten times the time a disc of the reference permeability takes)"
            )
        state = stepper.attempt(ta, tb)
        x = state[0]
        self._record(tb, x, stepper.history)
        self.k += 1
        if self.k % self.spl == 0:
            self.dt = min(self.dt * GROWTH, self.dt_max)
        if x[self.model.head_dof] <= self.P_end:
            self.done += 1
            self.k = -1
        return ta, tb, state

    def _record(self, t: float, x: np.ndarray, hist) -> None:
        m, n = self.model, self.model.dofs.n
        if hist is None:
            rates = (np.nan, np.nan, np.nan)
        else:
            dts = [t - hist[-1][0]] + [hist[j][0] - hist[j - 1][0] for j in range(len(hist) - 1, 0, -1)]
            a = self.integrator.coefficients(dts[: self.integrator.order])
            states = [x] + [hist[-j][1] for j in range(1, a.size)]

            def rate(f):
                return float(sum(aj * f(s) for aj, s in zip(a, states)))

            dP = rate(lambda s: s[m.head_dof])
            dg = rate(lambda s: np.sum(self.g_op @ s[:n]))
            q_out = -(dg + float(np.sum(self.h_rows @ x[m.dofs.n_u : n])))
            rates = (-m.capacity_mm5_N * dP, q_out, rate(lambda s: m.swept_volume(s)))
        r = self.rec
        r.t.append(t)
        r.repeat.append(self.done + 1)
        r.P.append(float(x[m.head_dof]))
        r.q_tube.append(rates[0])
        r.q_out.append(rates[1])
        r.dV.append(rates[2])
        r.u_top.append(float(-x[self.i_uz_top]))


def steady_flow_factor(model: ColumnModel, k_ref_mm4_Ns: float, opening_mm: float, height_mm: float) -> float:
    """Steady Darcy flux through the disc of the model at unit head pressure over the flux that
    one-dimensional flow through the opening would carry, k_ref (pi D^2 / 4) / L: what the
    documents' formula reads on a rigid disc, relative to k_ref (1 for a sealed homogeneous disc;
    above 1 where the flow spreads under a clamped rim)."""
    import scipy.sparse.linalg as spla

    n_u, j = model.dofs.n_u, model.head_dof - model.dofs.n_u
    H = model.H.tocsr()
    fixed = np.zeros(H.shape[0], bool)
    for d in model.bcs.drained_p:
        fixed[np.asarray(d) - n_u] = True
    fixed[j] = True
    p = np.zeros(H.shape[0])
    p[j] = 1.0
    free = ~fixed
    p[free] = spla.spsolve(H[free][:, free].tocsc(), -(H[free][:, fixed] @ p[fixed]))
    return float((H @ p)[j] / (k_ref_mm4_Ns * 0.25 * np.pi * opening_mm**2 / height_mm))
