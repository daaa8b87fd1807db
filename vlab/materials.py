"""Constitutive laws of the solid matrix and of the permeability.

A biphasic material is composed of a solid law (effective stress from strain)
and a permeability law (Darcy coefficient), after FEBio's ``solid`` +
``permeability`` split.  Each law checks its own parameters; the ranges are
declared here, where the parameters are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Voigt order (rr, zz, tt, rz), engineering shear
VOIGT_M = np.array([1.0, 1.0, 1.0, 0.0])


class MaterialError(ValueError):
    """A material parameter outside its admissible range."""


def _check(name: str, value: float, lo: float | None, hi: float | None,
           lo_open: bool = True, hi_open: bool = True) -> None:
    ok = np.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        rng = f"{'(' if lo_open else '['}{lo_s}, {hi_s}{')' if hi_open else ']'}"
        raise MaterialError(f"{name} = {value!r} is outside the allowed range {rng}")


def isotropic_d(e_mpa: float, nu: float) -> np.ndarray:
    """Isotropic elasticity matrix (4 x 4) in Voigt order (rr, zz, tt, rz)."""
    lam = e_mpa * nu / ((1 + nu) * (1 - 2 * nu))
    mu = e_mpa / (2 * (1 + nu))
    d = lam * np.outer(VOIGT_M, VOIGT_M)
    d += np.diag([2 * mu, 2 * mu, 2 * mu, mu])
    return d


@dataclass(frozen=True)
class LinearElastic:
    """Isotropic linear elastic solid matrix (drained Young's modulus and Poisson ratio)."""

    E_MPa: float
    nu: float

    def __post_init__(self) -> None:
        _check("E_MPa", self.E_MPa, 0.0, None)
        _check("nu", self.nu, -1.0, 0.5)

    def d_matrix(self) -> np.ndarray:
        return isotropic_d(self.E_MPa, self.nu)

    @property
    def aggregate_modulus_MPa(self) -> float:
        """H_A = E (1 - nu) / ((1 + nu)(1 - 2 nu)), the confined (oedometric) modulus."""
        e, nu = self.E_MPa, self.nu
        return e * (1 - nu) / ((1 + nu) * (1 - 2 * nu))

    @property
    def shear_modulus_MPa(self) -> float:
        return self.E_MPa / (2 * (1 + self.nu))

    @property
    def lame_lambda_MPa(self) -> float:
        return self.E_MPa * self.nu / ((1 + self.nu) * (1 - 2 * self.nu))


@dataclass(frozen=True)
class ConstantPermeability:
    """Isotropic, strain-independent Darcy permeability k (mm^4/(N s))."""

    k_mm4_Ns: float

    def __post_init__(self) -> None:
        _check("k_mm4_Ns", self.k_mm4_Ns, 0.0, None)

    def tensor(self) -> np.ndarray:
        return self.k_mm4_Ns * np.eye(2)


@dataclass(frozen=True)
class Biphasic:
    """A biphasic material: solid matrix + permeability (intrinsically incompressible phases)."""

    solid: LinearElastic
    permeability: ConstantPermeability

    @property
    def consolidation_coefficient_mm2_s(self) -> float:
        """c = H_A k: the diffusivity of the pore pressure."""
        return self.solid.aggregate_modulus_MPa * self.permeability.k_mm4_Ns

    @classmethod
    def isotropic(cls, E_MPa: float, nu: float, k_mm4_Ns: float) -> Biphasic:
        return cls(LinearElastic(E_MPa, nu), ConstantPermeability(k_mm4_Ns))
