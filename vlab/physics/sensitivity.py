"""Derivatives of a model's operators with respect to one material parameter.

A parameter theta (a modulus, a Poisson ratio, a permeability, a relaxation time, a layer
factor) enters the discrete model only through the regions' materials: the elasticity matrices
D (stiffness K and, through the confined modulus, the stabilisation S), the permeability tensors
(conductivity H) and the viscous branches (D_i, tau_i).  The assembly is linear in D and in the
permeability, so dK = assemble(dD/dtheta) exactly; dD/dtheta itself is taken by a central
difference of the 4 x 4 material matrices (closed-form functions of theta; with a relative step
of 1e-6 the truncation error is ~1e-12 and moduli, which enter D linearly, are exact to
round-off).  A strain-dependent permeability keeps its perturbed laws: dH(x) is the central
difference of H(x) at the converged state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from vlab.fem.assembly import assemble, conductivity_local, element_metric, stiffness_local
from vlab.physics.materials import Biphasic
from vlab.physics.model import BiphasicModel


@dataclass(frozen=True)
class ModelDerivative:
    """d(operators)/dtheta of one parameter ``name``: ``dK``, ``dS``, ``dH`` (None when the
    permeability depends on the strain: then ``laws`` holds the regions' laws at theta +- h and
    ``h`` the step), the branches' ``dK_branches`` and ``dtau`` (the model's branch order)."""

    name: str
    dK: sp.csr_array
    dS: sp.csr_array
    dH: sp.csr_array | None
    dK_branches: tuple[sp.csr_array, ...]
    dtau: np.ndarray
    laws: tuple[list, list] | None = None
    h: float = 0.0

    def dH_at(self, model: BiphasicModel, x: np.ndarray) -> sp.csr_array:
        """dH/dtheta at the state x (a strain-dependent permeability's H depends on x)."""
        if self.dH is not None:
            return self.dH
        hp = model.conductivity(x, self.laws[0])[0]
        hm = model.conductivity(x, self.laws[1])[0]
        return (hp - hm) / (2.0 * self.h)


def model_derivative(
    model: BiphasicModel, name: str, plus: dict[str, Biphasic], minus: dict[str, Biphasic], h: float
) -> ModelDerivative:
    """The derivative of ``model``'s operators from its regions' materials at theta + h and
    theta - h (``plus``, ``minus``: region name -> material, as the model was built with)."""
    mesh, basis = model.mesh, model.basis
    cu, cp = model._cu, model._cp
    nu, npr = model.dofs.n_u, model.dofs.n_p
    regions = mesh.regions
    mp = [plus[r] for r in regions]
    mm = [minus[r] for r in regions]
    dd = np.stack([(a.solid.d_matrix() - b.solid.d_matrix()) / (2 * h) for a, b in zip(mp, mm)])
    dK = assemble(stiffness_local(basis, dd[mesh.cell_region]), cu, cu, (nu, nu))
    branches, dtau = [], []
    for ir, (a, b) in enumerate(zip(mp, mm)):
        ba, bb = a.solid.branches(), b.solid.branches()
        if len(ba) != len(bb) or len(ba) != len(model.materials[regions[ir]].solid.branches()):
            raise ValueError(f"{name}: the parameter changes the number of viscous branches")
        cells = np.nonzero(mesh.cell_region == ir)[0]
        for (da, ta), (db, tb) in zip(ba, bb):
            local = stiffness_local(basis, (da - db) / (2 * h), cells)
            branches.append(assemble(local, cu, cu, (nu, nu)))
            dtau.append((ta - tb) / (2 * h))
    if not model.transient:
        zero = sp.csr_array((npr, npr))
        return ModelDerivative(name, dK, zero, zero, tuple(branches), np.array(dtau))
    metric = element_metric(mesh)

    def beta(mats):
        d = np.stack([m.solid.d_matrix() for m in mats])[mesh.cell_region]
        h_a = 0.5 * (d[:, 0, 0] + d[:, 1, 1])
        return model.stabilization * metric / h_a[:, None, None]

    dS = assemble(conductivity_local(basis, (beta(mp) - beta(mm)) / (2 * h)), cp, cp, (npr, npr))
    laws = None
    if model.nonlinear_permeability:
        dH = None
        laws = ([m.permeability for m in mp], [m.permeability for m in mm])
    else:
        dk = np.stack([(a.permeability.tensor() - b.permeability.tensor()) / (2 * h) for a, b in zip(mp, mm)])
        dH = assemble(conductivity_local(basis, dk[mesh.cell_region]), cp, cp, (npr, npr))
    return ModelDerivative(name, dK, dS, dH, tuple(branches), np.array(dtau), laws, h)
