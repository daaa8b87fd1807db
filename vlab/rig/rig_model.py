"""The rig's discrete model: disc (and meniscus) meshes, boundary conditions and interfaces.

Boundary conditions (001 §3.1, App. F; 000 §4.2.2, §4.3.2): the disc bottom is
fixed to the rigid impervious foundation, the axis carries u_r = 0; the disc's
outer edge, the meniscus' inner (cavity) and outer edges and the disc top
outside the meniscus drain (p = 0).  The disc top under the indenter and the
meniscus top are in frictionless impervious contact with the sphere, draining
where out of contact; the meniscus slides frictionlessly on the disc, pressures
continuous across while in contact, both faces draining where a gap opens.
The meniscus has no support but contact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vlab.contact.surfaces import DrainageRule, FlatContact, InterfaceSet, PressureTie, Sphere, SphereContact
from vlab.physics.materials import Biphasic
from vlab.physics.model import BiphasicModel, BoundaryConditions
from vlab.rig.geometry import RigGeometry, channel_weights, rig_mesh


@dataclass
class RigModel:
    geometry: RigGeometry
    model: BiphasicModel
    interfaces: InterfaceSet
    channels: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (p dofs, weights)
    bottom_uz: np.ndarray  # fixed u_z dofs of the disc bottom (for the reaction)


def build_rig_model(geo: RigGeometry, disc: Biphasic, meniscus: Biphasic | None,
                    channels_r_mm: dict[str, float], channel_diameter_mm: float,
                    refine: int = 0, transient: bool = True,
                    layers: dict[str, Biphasic] | None = None) -> RigModel:
    """The rig's model; ``layers`` gives the materials of the disc's surface layers."""
    mesh = rig_mesh(geo, refine)
    from vlab.fem.assembly import DofMap

    dofs = DofMap.for_mesh(mesh)
    has_m = geo.meniscus is not None
    bcs = BoundaryConditions()
    bottom = mesh.boundary_nodes("disc_bottom")
    bcs.fixed_u += [dofs.u(bottom, 0), dofs.u(bottom, 1), dofs.u(mesh.boundary_nodes("disc_axis"), 0)]
    drained = ["disc_outer"] + (["disc_top_outer", "meniscus_inner", "meniscus_outer"] if has_m else [])
    for name in drained:
        bcs.drained_p.append(dofs.p(mesh.boundary_nodes(name)))
    materials = {"disc": disc, **(layers or {})}
    if has_m:
        materials["meniscus"] = meniscus
    model = BiphasicModel(mesh, materials, bcs, transient=transient)

    sphere = Sphere(geo.indenter_radius_mm, geo.indenter_center_z_mm)
    interfaces = InterfaceSet()
    disc_top = "disc_top_inner" if has_m else "disc_top"
    interfaces.spheres.append(SphereContact("disc", mesh, mesh.boundary_edges(disc_top), sphere))
    if has_m:
        interfaces.spheres.append(
            SphereContact("meniscus_top", mesh, mesh.boundary_edges("meniscus_top"), sphere))
        interfaces.flats.append(FlatContact("meniscus_bottom", mesh, mesh.boundary_edges("meniscus_bottom"),
                                            mesh.boundary_nodes("disc_top_meniscus")))
    fixed = model.constrained
    for c in interfaces.spheres:
        for i, node in enumerate(c.quad.nodes):
            p = dofs.p([node])
            if p.size and not fixed[p[0]]:
                interfaces.drainage.append(DrainageRule(int(p[0]), c.name, i))
    for c in interfaces.flats:
        for i, (up, low) in enumerate(zip(c.quad.nodes, c.partner)):
            pu, pl = dofs.p([up]), dofs.p([low])
            if not pu.size:
                continue
            pu, pl = int(pu[0]), int(pl[0])
            interfaces.ties.append(PressureTie(pu, pl, c.name, i))
            for p in (pu, pl):
                if not fixed[p]:
                    interfaces.drainage.append(DrainageRule(p, c.name, i))
    chans = {}
    for name, r in channels_r_mm.items():
        nodes, w = channel_weights(mesh, "disc_bottom", r, channel_diameter_mm)
        chans[name] = (dofs.p(nodes), w)
    return RigModel(geo, model, interfaces, chans, dofs.u(bottom, 1))
