"""The specimen of the characterisation scenes: a disc (52 x 10 mm in the documents) of a library
material or of the scene's own laws, optionally with surface layers, as the ``[disc]`` section of
``unconfined_steps`` and ``falling_head`` scenes.

``disc.material`` names a library entry (``vlab/rig/materials.toml``); every law parameter given in
the section overrides it, and naming a different ``solid`` or ``permeability`` law replaces the
entry's parameters of that law.  Without a name the section's own laws and parameters are the
material.  Surface layers (``top_layer_mm``, ``bottom_layer_mm``) have the core's parameters with
every modulus times ``layer_E_factor`` and k times ``layer_k_factor``, the rig's rule
(:func:`vlab.rig.rig_model.layer_parameters`); these are the keys of the rig's ``[disc]`` section,
so a rig scene's disc (the synthetic truth's, say) is characterised as it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vlab.core.errors import ConfigError, MaterialLookupError, ParameterError
from vlab.io.config import Field
from vlab.physics.analytic.characterisation import series_permeability
from vlab.physics.laws import PERMEABILITIES, SOLIDS, all_params
from vlab.physics.materials import Biphasic, check_keys, from_parameters, law_names, parameter_keys
from vlab.rig.library import material_parameters
from vlab.rig.rig_model import layer_parameters
from vlab.scenes.common import law_fields

GEOMETRY_TOL_MM = 1e-9
LAYER_KEYS = ("top_layer_mm", "bottom_layer_mm", "layer_E_factor", "layer_k_factor")


def disc_schema() -> dict:
    """The ``[disc]`` section: size, material by name and/or laws, surface layers."""
    params = law_fields(choice_defaults=False)
    return {
        "radius_mm": Field("float", 26.0, lo=0.0, lo_open=True, doc="disc radius (001: 52 mm discs)"),
        "height_mm": Field("float", 10.0, lo=0.0, lo_open=True, doc="disc thickness L"),
        "material": Field("str", None, nullable=True, doc="a name from the material library"),
        "solid": Field("str", None, choices=SOLIDS.names(), nullable=True, doc="solid law"),
        "permeability": Field("str", None, choices=PERMEABILITIES.names(), nullable=True, doc="Darcy law"),
        **params,
        "top_layer_mm": Field("float", 0.0, lo=0.0, doc="surface layer at the top"),
        "bottom_layer_mm": Field("float", 0.0, lo=0.0, doc="surface layer at the bottom"),
        "layer_E_factor": Field(
            "float", 1.0, lo=0.0, lo_open=True, doc="surface layers' moduli / the core's"
        ),
        "layer_k_factor": Field(
            "float", 1.0, lo=0.0, lo_open=True, doc="surface layers' permeability / the core's"
        ),
    }


@dataclass(frozen=True)
class Disc:
    """A resolved specimen: size, the core's parameters and material, and its z-layers
    ``(z0, z1, region, material)`` from the bottom up (one ``"disc"`` layer if homogeneous)."""

    radius_mm: float
    height_mm: float
    params: dict
    core: Biphasic
    layers: tuple[tuple[float, float, str, Biphasic], ...]

    @property
    def layered(self) -> bool:
        return len(self.layers) > 1

    @property
    def materials(self) -> dict[str, Biphasic]:
        return {region: mat for _, _, region, mat in self.layers}

    @property
    def series_k_mm4_Ns(self) -> float:
        """The layers' permeability in series (their reference values k0): what one-dimensional
        flow through the thickness sees."""
        return series_permeability(
            [z1 - z0 for z0, z1, _, _ in self.layers], [m.permeability.k_mm4_Ns for *_, m in self.layers]
        )

    def characteristic_time_s(self) -> float:
        """The slowest of the layers' L^2 / (H_A k) over the thickness (or relaxation times)."""
        return max(m.characteristic_time_s(self.height_mm) for m in self.materials.values())


def disc_parameters(sec: dict, source: str) -> dict:
    """The core's named parameters: the library entry with the section's overrides."""
    law_keys = ("solid", "permeability", *all_params())
    own = {k: sec[k] for k in law_keys if sec.get(k) is not None}
    base: dict = {}
    if sec.get("material"):
        try:
            base = material_parameters(sec["material"])
        except MaterialLookupError as exc:
            raise ConfigError(source, "disc.material", str(exc)) from None
    if "solid" in own or "permeability" in own:
        merged = {**base, **own}
        keep = (
            {"solid", "permeability", *parameter_keys(merged)}
            if all(name in reg for name, reg in zip(law_names(merged), (SOLIDS, PERMEABILITIES)))
            else set(base)
        )
        base = {k: v for k, v in base.items() if k in keep}
    params = {**base, **own}
    try:
        check_keys(params)
        from_parameters(params)
    except ParameterError as exc:
        raise ConfigError(source, f"disc.{exc.key}", str(exc)) from None
    return params


def disc_from_config(sec: dict, source: str) -> Disc:
    params = disc_parameters(sec, source)
    core = from_parameters(params)
    h, top, bottom = sec["height_mm"], sec["top_layer_mm"], sec["bottom_layer_mm"]
    if top + bottom >= h - GEOMETRY_TOL_MM:
        raise ConfigError(
            source,
            "disc.top_layer_mm",
            f"the surface layers ({top:g} + {bottom:g} mm) leave no core in a {h:g} mm disc",
        )
    layers = []
    if top > 0 or bottom > 0:
        try:
            layer = from_parameters(layer_parameters(params, sec["layer_E_factor"], sec["layer_k_factor"]))
        except ParameterError as exc:
            key = "disc.layer_k_factor" if exc.key == "k_mm4_Ns" else "disc.layer_E_factor"
            raise ConfigError(source, key, f"the surface layers' {exc}") from None
        if bottom > 0:
            layers.append((0.0, bottom, "disc_bottom_layer", layer))
        layers.append((bottom, h - top, "disc", core))
        if top > 0:
            layers.append((h - top, h, "disc_top_layer", layer))
    else:
        layers.append((0.0, h, "disc", core))
    return Disc(sec["radius_mm"], h, params, core, tuple(layers))


def z_layout(disc: Disc, n_core: int, n_layer: int, grading_core=1.0, grading_layer=1.0) -> list[tuple]:
    """(z0, z1, elements, grading, region) of each layer, bottom up."""
    if not disc.layered:
        return [(0.0, disc.height_mm, n_core, grading_core, "disc")]
    return [
        (
            z0,
            z1,
            n_core if region == "disc" else n_layer,
            grading_core if region == "disc" else grading_layer,
            region,
        )
        for z0, z1, region, _ in disc.layers
    ]


def own_values(disc: Disc) -> dict:
    """What the material itself says, to put beside what a test reads: the core's equilibrium
    (and instantaneous) modulus, its reference k and, for a layered disc, the layers' series k."""
    s = disc.core.solid
    out = {
        "equilibrium_E_MPa": float(s.equilibrium_modulus_MPa),
        "k0_mm4_Ns": float(disc.core.permeability.k_mm4_Ns),
        "solid": law_names(disc.params)[0],
        "permeability": law_names(disc.params)[1],
    }
    if hasattr(s, "instantaneous_modulus_MPa"):
        out["instantaneous_E_MPa"] = float(s.instantaneous_modulus_MPa)
    if disc.layered:
        out["series_k0_mm4_Ns"] = disc.series_k_mm4_Ns
    return out


def relaxation_modulus(disc: Disc):
    """G(t) of the core's solid (constant for an elastic one)."""
    s = disc.core.solid
    if hasattr(s, "relaxation_modulus_MPa"):
        return s.relaxation_modulus_MPa
    e = float(s.equilibrium_modulus_MPa)
    return lambda t: np.full(np.shape(t), e)
