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

from vlab.contact.surfaces import (
    BaseContact,
    DrainageRule,
    FlatContact,
    InterfaceSet,
    PressureTie,
    Sphere,
    SphereContact,
)
from vlab.physics.laws import modulus_keys
from vlab.physics.materials import Biphasic, from_parameters
from vlab.physics.model import BiphasicModel, BoundaryConditions
from vlab.rig.geometry import RigGeometry, channel_weights, rig_mesh
from vlab.rig.instruments import INSTRUMENTS
from vlab.rig.loading import BalanceArm, ForceHistory

INDENTER_WEIGHT_N = 0.25  # 001 §2.4, Table 2
MENISCUS_EXTRA_PRELOAD_N = 1.0  # "to ensure all surfaces touch"
BASES = ("bonded", "sliding", "unilateral", "adhesive")
RIMS = ("sealed", "draining")
SEPARATED_FACES = ("draining", "impervious")


@dataclass(frozen=True)
class Support:
    """How the disc sits on the container floor, and what separated faces do with the fluid.

    * ``base``: ``"bonded"`` -- u_r = u_z = 0 on the disc bottom, the documents' models (001 §3.1,
      App. F ``TR 1 TR 2``; 000 §4.2.2); ``"sliding"`` -- u_z = 0 only, frictionless radially (the
      documents' untested assumption, 001 §5.1); ``"unilateral"`` -- frictionless contact with
      lift-off, a lifted part draining into the bath (000 §4.5: "free to lift slightly from its
      rigid support ... the fluid can flow freely out"); ``"adhesive"`` -- as unilateral, but the
      bottom holds on against a pull up to ``tensile_MPa`` (001 §4.1: "held down to the
      underground due to adhesion").  The floor is impervious wherever the disc touches it.
    * ``rim``: ``"sealed"`` -- the disc bottom is impervious out to its edge (the documents'
      models); ``"draining"`` -- an outer ring of width ``rim_width_mm`` of the bottom drains
      (p = 0), a lifted or thinner edge (001 §5.1, 000 §4.5).
    * ``separated``: what the meniscus' and the disc's faces do where the two separate:
      ``"draining"`` (vlab's default: the rig stands under oil, so a gap fills with the bath's
      oil at p = 0) or ``"impervious"`` (no flow, pressure unknown: DIANA's mixture-mixture
      contact, 000 §3.2, which the documents' models used).
    """

    base: str = "bonded"
    tensile_MPa: float = 0.0
    rim: str = "sealed"
    rim_width_mm: float = 2.0
    separated: str = "draining"

    def __post_init__(self) -> None:
        for name, allowed in (("base", BASES), ("rim", RIMS), ("separated", SEPARATED_FACES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"Support.{name} must be one of {allowed}, got {getattr(self, name)!r}")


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
    bottom_uz: np.ndarray  # empty where the base is a contact (the reaction is then its force)


def build_rig_model(
    geo: RigGeometry,
    disc: Biphasic,
    meniscus: Biphasic | None,
    channels_r_mm: dict[str, float],
    channel_diameter_mm: float,
    refine: int = 0,
    transient: bool = True,
    layers: dict[str, Biphasic] | None = None,
    support: Support = Support(),
) -> RigModel:
    """The rig's model; ``layers`` gives the materials of the disc's surface layers, ``support``
    the base, the rim and the separated faces."""
    mesh = rig_mesh(geo, refine)
    from vlab.fem.assembly import DofMap

    dofs = DofMap.for_mesh(mesh)
    has_m = geo.meniscus is not None
    bcs = BoundaryConditions()
    bottom = mesh.boundary_nodes("disc_bottom")
    bcs.fixed_u.append(dofs.u(mesh.boundary_nodes("disc_axis"), 0))
    if support.base in ("bonded", "sliding"):
        bcs.fixed_u.append(dofs.u(bottom, 1))
    if support.base == "bonded":
        bcs.fixed_u.append(dofs.u(bottom, 0))
    drained = ["disc_outer"] + (["disc_top_outer", "meniscus_inner", "meniscus_outer"] if has_m else [])
    for name in drained:
        bcs.drained_p.append(dofs.p(mesh.boundary_nodes(name)))
    if support.rim == "draining":
        rim = bottom[mesh.points[bottom, 0] >= geo.disc_radius_mm - support.rim_width_mm - 1e-9]
        bcs.drained_p.append(dofs.p(rim))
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
    if support.base in ("unilateral", "adhesive"):
        tension = support.tensile_MPa if support.base == "adhesive" else 0.0
        interfaces.bases.append(BaseContact("base", mesh, mesh.boundary_edges("disc_bottom"), tension))
    fixed = model.constrained
    for c in interfaces.bases:  # a lifted part of the bottom drains into the bath
        for i, node in enumerate(c.quad.nodes):
            p = dofs.p([node])
            if p.size and not fixed[p[0]]:
                interfaces.drainage.append(DrainageRule(int(p[0]), c.name, i))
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
            if support.separated == "impervious":
                continue  # separated faces: no flow, pressure unknown (DIANA, 000 §3.2)
            for p in (pu, pl):
                if not fixed[p]:
                    interfaces.drainage.append(DrainageRule(p, c.name, i))
    chans = {}
    for name, r in channels_r_mm.items():
        nodes, w = channel_weights(mesh, "disc_bottom", r, channel_diameter_mm)
        chans[name] = (dofs.p(nodes), w)
    bottom_uz = dofs.u(bottom, 1) if support.base in ("bonded", "sliding") else np.zeros(0, dtype=int)
    return RigModel(geo, model, interfaces, chans, bottom_uz)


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
        support_of(scene.config),
    )


def support_of(config: dict) -> Support:
    """The :class:`Support` of a resolved rig configuration."""
    d, m = config["disc"], config["meniscus"]
    return Support(d["base"], d["base_tensile_MPa"], d["rim"], d["rim_width_mm"], m["separated_faces"])
