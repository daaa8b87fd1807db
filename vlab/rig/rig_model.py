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
from vlab.physics.laws import modulus_keys
from vlab.physics.materials import Biphasic, from_parameters
from vlab.physics.model import BiphasicModel, BoundaryConditions
from vlab.rig.geometry import RigGeometry, channel_weights, rig_mesh
from vlab.rig.instruments import INSTRUMENTS
from vlab.rig.loading import BalanceArm, ForceHistory

INDENTER_WEIGHT_N = 0.25  # 001 §2.4, Table 2
MENISCUS_EXTRA_PRELOAD_N = 1.0  # "to ensure all surfaces touch"


@dataclass(frozen=True)
class RigScene:
    """A virtual experiment as the rig's layers see it: the resolved ``config`` and its
    ``source``, the ``geometry``, the named parameters of the disc and meniscus materials (the
    library entry with the scene's overrides), the ``preload_N``, the main-load ``history`` (and
    the balance ``arm`` behind it, if any), the record's end ``t_end_s`` and the gauges'
    positions ``channels_r_mm`` (registry order)."""

    config: dict
    source: str
    geometry: RigGeometry
    disc_params: dict
    meniscus_params: dict | None
    preload_N: float
    history: ForceHistory
    arm: BalanceArm | None
    t_end_s: float
    channels_r_mm: tuple[float, ...]


@dataclass
class RigModel:
    """The rig's discrete model: the ``model`` (meshes, dofs, operators, fixed boundary
    conditions), the contact ``interfaces``, the gauges' ``channels`` (pressure dofs and opening
    weights by gauge name) and the disc bottom's fixed u_z dofs ``bottom_uz`` (for the
    reaction)."""

    geometry: RigGeometry
    model: BiphasicModel
    interfaces: InterfaceSet
    channels: dict[str, tuple[np.ndarray, np.ndarray]]
    bottom_uz: np.ndarray


def build_rig_model(
    geo: RigGeometry,
    disc: Biphasic,
    meniscus: Biphasic | None,
    channels_r_mm: dict[str, float],
    channel_diameter_mm: float,
    refine: int = 0,
    transient: bool = True,
    layers: dict[str, Biphasic] | None = None,
) -> RigModel:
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
            SphereContact("meniscus_top", mesh, mesh.boundary_edges("meniscus_top"), sphere)
        )
        interfaces.flats.append(
            FlatContact(
                "meniscus_bottom",
                mesh,
                mesh.boundary_edges("meniscus_bottom"),
                mesh.boundary_nodes("disc_top_meniscus"),
            )
        )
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


def layer_parameters(core: dict, e_factor: float, k_factor: float) -> dict:
    """A surface layer's parameters: the core's with every modulus (the laws' declarations) and
    k scaled."""
    out = dict(core)
    for key in modulus_keys():
        v = out.get(key)
        if v is not None:
            out[key] = [x * e_factor for x in v] if isinstance(v, (list, tuple)) else v * e_factor
    out["k_mm4_Ns"] = out["k_mm4_Ns"] * k_factor
    return out


def region_materials(scene: RigScene) -> dict[str, Biphasic]:
    """The material of every mesh region of a scene: the disc (its core), its surface layers (the
    core's parameters scaled by the layer factors) and the meniscus."""
    dcfg = scene.config["disc"]
    out = {"disc": from_parameters(scene.disc_params)}
    layer = from_parameters(
        layer_parameters(scene.disc_params, dcfg["layer_E_factor"], dcfg["layer_k_factor"])
    )
    for name, thick in (
        ("disc_top_layer", dcfg["top_layer_mm"]),
        ("disc_bottom_layer", dcfg["bottom_layer_mm"]),
    ):
        if thick > 0:
            out[name] = layer
    if scene.meniscus_params:
        out["meniscus"] = from_parameters(scene.meniscus_params)
    return out


def model_for(scene: RigScene, refine: int, transient: bool = True) -> RigModel:
    """The rig model of a scene at mesh level ``refine`` (``transient = False``: drained only)."""
    inst = scene.config["instruments"]
    gauges = [i.name for i in INSTRUMENTS.values() if i.quantity == "pore_pressure"]
    chans = dict(zip(gauges, scene.channels_r_mm))
    mats = region_materials(scene)
    layers = {k: v for k, v in mats.items() if k.startswith("disc_")}
    return build_rig_model(
        scene.geometry,
        mats["disc"],
        mats.get("meniscus"),
        chans,
        inst["channel_diameter_mm"],
        refine,
        transient,
        layers,
    )
