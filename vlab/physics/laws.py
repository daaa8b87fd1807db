"""Material laws declare their parameters once; everything else derives from the declaration.

A law is a frozen dataclass whose fields are its parameters, with a ``PARAMS`` tuple of
:class:`Param` declarations (name with unit, allowed range, one-line doc, whether it is a
modulus) and one registration line in :data:`SOLIDS` or :data:`PERMEABILITIES`::

    @SOLIDS.register("elastic")
    @dataclass(frozen=True)
    class LinearElastic(SolidLaw):
        PARAMS = (E_MPA, NU)
        E_MPa: float
        nu: float
        ...

The scene schemas, the parameter parser (:func:`vlab.physics.materials.from_parameters`), the
rig's override keys and layer rule, the material library's check and the report's material
text all read these declarations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from vlab.core.errors import ParameterError
from vlab.core.ranges import ANY, POSITIVE, Range
from vlab.core.registry import Registry


@dataclass(frozen=True)
class Param:
    """One parameter of a law: its key in scene files and the library (``E_MPa``), its unit, a
    one-line doc, the allowed range, the kind of value (``float``, ``floats`` (a list) or
    ``choice``), whether it is a modulus (scaled by the rig's layer factor and the 10/20 %
    correction rule), whether it is required and its default."""

    name: str
    unit: str
    doc: str
    range: Range = POSITIVE
    kind: str = "float"
    modulus: bool = False
    required: bool = True
    default: Any = None
    choices: tuple = ()

    def check(self, value: Any) -> Any:
        """``value`` if admissible, else a :class:`ParameterError` naming the key."""
        if self.kind == "choice":
            if value not in self.choices:
                raise ParameterError(
                    self.name,
                    f"{self.name} = {value!r} is not allowed; use one of {', '.join(map(str, self.choices))}",
                )
            return value
        if self.kind == "floats":
            values = list(value)
            for i, v in enumerate(values):
                if v not in self.range:
                    raise ParameterError(
                        self.name,
                        f"{self.name}[{i}] = {v!r} is outside the allowed range {self.range.interval()}",
                    )
            return tuple(float(v) for v in values)
        if value is None and not self.required:
            return None
        try:
            return self.range.check(self.name, value)
        except ValueError as exc:
            raise ParameterError(self.name, str(exc)) from None

    def describe(self) -> str:
        unit = f" ({self.unit})" if self.unit else ""
        return f"{self.name}{unit}: {self.doc}"


class Law:
    """Base of the solid and permeability laws: checks the declared parameters on construction
    and builds an instance from named parameters."""

    PARAMS: ClassVar[tuple[Param, ...]] = ()
    law_name: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for p in self.PARAMS:
            object.__setattr__(self, p.name, p.check(getattr(self, p.name)))
        self.validate()

    def validate(self) -> None:
        """Conditions between parameters (beyond each one's range); raise ParameterError."""

    @classmethod
    def from_parameters(cls, values: dict) -> Law:
        missing = [p.name for p in cls.PARAMS if p.required and values.get(p.name) is None]
        if missing:
            raise ParameterError(
                missing[0],
                f"missing required key: the {cls.law_name} law needs "
                f"{', '.join(p.name for p in cls.PARAMS if p.required)}",
            )
        return cls(
            **{
                p.name: values.get(p.name) if values.get(p.name) is not None else p.default
                for p in cls.PARAMS
            }
        )


class LawRegistry(Registry[type[Law]]):
    """Laws by name; registering sets the class's ``law_name``."""

    def add(self, name: str, item: type[Law]) -> type[Law]:
        item.law_name = name
        return super().add(name, item)


SOLIDS: LawRegistry = LawRegistry("solid law")
PERMEABILITIES: LawRegistry = LawRegistry("permeability law")


def all_params() -> dict[str, Param]:
    """Every parameter any registered law declares, by name; a name is declared once (two laws
    sharing a parameter share its declaration)."""
    out: dict[str, Param] = {}
    for registry in (SOLIDS, PERMEABILITIES):
        for law in registry.values():
            for p in law.PARAMS:
                if out.setdefault(p.name, p) != p:
                    raise TypeError(f"parameter {p.name!r} is declared twice, differently ({law.__name__})")
    return out


def modulus_keys() -> tuple[str, ...]:
    return tuple(name for name, p in all_params().items() if p.modulus)


# shared declarations
# Every modulus, MPa.  The bounds are ours (an assumption of vlab's, not from the documents): the
# rig's polyurethane discs have E ~ 0.1-1 MPa; [1e-4, 1e5] MPa is generous on both sides and keeps
# the solver's round-off far from the results (at E = 1e-300 or 1e308 the stiffness matrix
# under- or overflows and the solve gives NaN or does not end).
MODULUS = Range(1e-4, 1e5)
# A viscous branch's modulus may vanish (the law then tends to the elastic one); the equilibrium
# modulus keeps the matrix regular, so only the upper bound applies.  Ours, as MODULUS.
BRANCH_MODULUS = Range(0.0, 1e5)
NU = Param("nu", "", "drained Poisson ratio", Range(-1.0, 0.5, lo_open=True, hi_open=True))
# Every permeability, mm^4/(N s).  The bounds are ours (an assumption of vlab's, not from the
# documents): the rig's PU discs have k ~ 20-100, the verification scenes 1e-3-1e-2, the stress
# tests 1e-4-1e4; [1e-8, 1e8] is generous on both sides (at 1e-300 the consolidation time is
# 1e300 s and the run's steps collapse to one: exit 0 with traces of nothing).
PERMEABILITY = Range(1e-8, 1e8)
K0 = Param("k_mm4_Ns", "mm^4/(N s)", "Darcy permeability (the reference value k0)", PERMEABILITY)
STRAIN_M = Param("M", "", "strain coefficient of the permeability", Range(0.0, None))
NU_ANY = ANY
