"""Field output: nodal displacement, pressure, effective stress and Darcy flux for ParaView.

Fields are evaluated at the nodes of each element and averaged over the
elements sharing a node.  The series is written with meshio as XDMF (XML data,
no HDF5 dependency), one time step per output time; open ``fields.xdmf`` in
ParaView.  Components follow the (r, z) plane; vectors get a zero third
component so ParaView shows them as vectors.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import meshio
import numpy as np

from vlab.fem.assembly import strain_operator
from vlab.fem.element import Q9_NODES, q4, q9

STRESS_NAMES = ("sigma_rr_MPa", "sigma_zz_MPa", "sigma_tt_MPa", "sigma_rz_MPa")


@dataclass(frozen=True)
class FieldSeries:
    """Nodal fields at a sequence of times (effective stress: tension positive)."""

    points: np.ndarray
    cells: np.ndarray
    times: np.ndarray
    data: dict[str, np.ndarray]  # name -> (n_times, n_nodes[, k])

    @classmethod
    def from_states(cls, model, states: list[tuple[float, np.ndarray]]) -> FieldSeries:
        ev = NodalEvaluator(model)
        names: dict[str, list[np.ndarray]] = {}
        for _, x in states:
            for k, v in ev.fields(x).items():
                names.setdefault(k, []).append(v)
        data = {k: np.stack(v) for k, v in names.items()}
        return cls(model.mesh.points, model.mesh.cells, np.array([t for t, _ in states]), data)

    def write_xdmf(self, path: Path) -> None:
        pts = np.column_stack([self.points, np.zeros(self.points.shape[0])])
        with meshio.xdmf.TimeSeriesWriter(str(path), data_format="XML") as w:
            w.write_points_cells(pts, [("quad9", self.cells)])
            for i, t in enumerate(self.times):
                pd = {}
                for k, v in self.data.items():
                    a = v[i]
                    if a.ndim == 2 and a.shape[1] == 2:
                        a = np.column_stack([a, np.zeros(a.shape[0])])
                    pd[k] = a
                w.write_data(float(t), point_data=pd)


class NodalEvaluator:
    """Evaluates fields of a state at the mesh nodes (element-averaged)."""

    def __init__(self, model):
        self.model = model
        mesh = model.mesh
        xi, eta = Q9_NODES[:, 0], Q9_NODES[:, 1]
        n, dn = q9(xi, eta)
        m4, dm4 = q4(xi, eta)
        x = mesh.points[mesh.cells]
        jac = np.einsum("eka,gkb->egab", x, dn)
        det = jac[..., 0, 0] * jac[..., 1, 1] - jac[..., 0, 1] * jac[..., 1, 0]
        inv = (
            np.stack(
                [
                    np.stack([jac[..., 1, 1], -jac[..., 0, 1]], -1),
                    np.stack([-jac[..., 1, 0], jac[..., 0, 0]], -1),
                ],
                -2,
            )
            / det[..., None, None]
        )
        dndx = np.einsum("gkb,egba->egka", dn, inv)
        r = np.einsum("gk,ek->eg", n, x[..., 0])
        self.B = strain_operator(n[None], dndx, r)  # (e, 9, 4, 18)
        self.M = m4  # (9, 4)
        self.dMdx = np.einsum("gkb,egba->egka", dm4, inv)  # (e, 9, 4, 2)
        count = np.zeros(mesh.n_nodes)
        np.add.at(count, mesh.cells, 1.0)
        self.count = count
        regions = [model.materials[rn] for rn in mesh.regions]
        self.D = np.stack([m.solid.d_matrix() for m in regions])[mesh.cell_region]
        self.k = np.stack([m.permeability.tensor() for m in regions])[mesh.cell_region]

    def _average(self, per_node: np.ndarray) -> np.ndarray:
        cells = self.model.mesh.cells
        out = np.zeros((self.model.mesh.n_nodes,) + per_node.shape[2:])
        np.add.at(out, cells, per_node)
        return out / self.count.reshape((-1,) + (1,) * (out.ndim - 1))

    def fields(self, x: np.ndarray) -> dict[str, np.ndarray]:
        m = self.model
        cells = m.mesh.cells
        ue = x[m.dofs.cell_u(cells)]  # (e, 18)
        pe = x[m.dofs.cell_p(cells)]  # (e, 4)
        strain = np.einsum("egij,ej->egi", self.B, ue)
        stress = np.einsum("eij,egj->egi", self.D, strain)
        grad_p = np.einsum("egka,ek->ega", self.dMdx, pe)
        flux = -np.einsum("eab,egb->ega", self.k, grad_p)
        p_nodes = np.einsum("gk,ek->eg", self.M, pe)
        out = {
            "displacement_mm": x[: m.dofs.n_u].reshape(-1, 2),
            "pressure_MPa": self._average(p_nodes),
            "fluid_flux_mm_s": self._average(flux),
        }
        s = self._average(stress)
        for i, name in enumerate(STRESS_NAMES):
            out[name] = s[:, i]
        return out
