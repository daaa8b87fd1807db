"""A biphasic material: a solid law plus a permeability law, after FEBio's ``solid`` +
``permeability`` split, with intrinsically incompressible phases.

The laws and their parameter declarations live in :mod:`vlab.physics.solids` and
:mod:`vlab.physics.permeability` (registered in :mod:`vlab.physics.laws`);
:func:`from_parameters` makes a material from named parameters (scene files, the library).
"""

from __future__ import annotations

from dataclasses import dataclass

from vlab.core.errors import ParameterError
from vlab.physics.laws import PERMEABILITIES, SOLIDS
from vlab.physics.permeability import (
    ConstantPermeability,
    ExponentialPermeability,
    HolmesMowPermeability,
    PermeabilityLaw,
    PorosityPermeability,
)
from vlab.physics.solids import (
    LinearElastic,
    Maxwell,
    Prony,
    SolidLaw,
    TransverselyIsotropic,
    ViscoelasticSolid,
    isotropic_d,
)

__all__ = [
    "Biphasic",
    "ConstantPermeability",
    "ExponentialPermeability",
    "HolmesMowPermeability",
    "LinearElastic",
    "Maxwell",
    "PERMEABILITIES",
    "PermeabilityLaw",
    "PorosityPermeability",
    "Prony",
    "SOLIDS",
    "SolidLaw",
    "TransverselyIsotropic",
    "ViscoelasticSolid",
    "from_parameters",
    "isotropic_d",
    "law_names",
    "parameter_keys",
]


@dataclass(frozen=True)
class Biphasic:
    """A biphasic material: solid matrix + permeability (intrinsically incompressible phases)."""

    solid: SolidLaw
    permeability: PermeabilityLaw

    @property
    def consolidation_coefficient_mm2_s(self) -> float:
        """c = H_A k: the diffusivity of the pore pressure (equilibrium modulus, reference k)."""
        return self.solid.aggregate_modulus_MPa * self.permeability.k_mm4_Ns

    def characteristic_time_s(self, length_mm: float) -> float:
        """L^2 / (H_A k) over a drainage length L, or the solid's longest relaxation time if that
        is longer: the time scale a run's steps are sized by."""
        return max(
            [length_mm**2 / self.consolidation_coefficient_mm2_s] + list(self.solid.relaxation_times_s())
        )

    @classmethod
    def isotropic(cls, E_MPa: float, nu: float, k_mm4_Ns: float) -> Biphasic:
        return cls(LinearElastic(E_MPa, nu), ConstantPermeability(k_mm4_Ns))


def law_names(params: dict) -> tuple[str, str]:
    """(solid law, permeability law) named in ``params`` (defaults: elastic, constant)."""
    return params.get("solid") or "elastic", params.get("permeability") or "constant"


def parameter_keys(params: dict) -> tuple[str, ...]:
    """The keys the solid and permeability laws named in ``params`` read."""
    solid, perm = law_names(params)
    return tuple(
        p.name
        for reg, name in ((SOLIDS, solid), (PERMEABILITIES, perm))
        if name in reg
        for p in reg[name].PARAMS
    )


def from_parameters(params: dict) -> Biphasic:
    """A biphasic material from named parameters (scene files and the material library).

    ``solid`` selects the law (default "elastic"), ``permeability`` the Darcy law (default
    "constant"); each law reads the keys it declares.  Errors are :class:`ParameterError`
    naming the offending key.
    """
    solid, perm = law_names(params)
    for key, reg, name in (("solid", SOLIDS, solid), ("permeability", PERMEABILITIES, perm)):
        if name not in reg:
            raise ParameterError(key, f"unknown {reg.what} {name!r}; use one of {', '.join(reg)}")
    s = SOLIDS[solid].from_parameters(params)
    k = PERMEABILITIES[perm].from_parameters(params)
    return Biphasic(s, k)


def check_keys(params: dict, allowed_extra: tuple[str, ...] = ()) -> None:
    """Refuse keys the named laws do not read (a typo would otherwise be silently ignored)."""
    known = {"solid", "permeability", *parameter_keys(params), *allowed_extra}
    for key in params:
        if key not in known:
            solid, perm = law_names(params)
            raise ParameterError(
                key,
                f"{key} is not a parameter of the {solid} solid with {perm} "
                f"permeability; they read {', '.join(parameter_keys(params))}",
            )
