"""Permeability laws: the Darcy coefficient k (mm^4/(N s)), constant or strain-dependent.
One class and one registration line per law (see :mod:`vlab.physics.laws`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vlab.core.errors import MaterialError
from vlab.core.ranges import FRACTION, Range
from vlab.physics.laws import K0, PERMEABILITIES, STRAIN_M, Law, Param


class PermeabilityLaw(Law):
    """What the model needs of a permeability: the reference tensor, whether k depends on the
    strain and k(e), dk/de at dilatations e (small strain: e = tr(eps) = J - 1)."""

    k_mm4_Ns: float
    strain_dependent = True

    def tensor(self) -> np.ndarray:
        return self.k_mm4_Ns * np.eye(2)

    def k(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


@PERMEABILITIES.register("constant")
@dataclass(frozen=True)
class ConstantPermeability(PermeabilityLaw):
    """Isotropic, strain-independent Darcy permeability k (mm^4/(N s))."""

    PARAMS = (K0,)
    k_mm4_Ns: float
    strain_dependent = False

    def k(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        e = np.asarray(e, float)
        return np.full(e.shape, self.k_mm4_Ns), np.zeros(e.shape)


@PERMEABILITIES.register("exponential")
@dataclass(frozen=True)
class ExponentialPermeability(PermeabilityLaw):
    """Lai & Mow (1980): k = k0 exp(M e), e the dilatation (negative in compaction)."""

    PARAMS = (K0, STRAIN_M)
    k_mm4_Ns: float
    M: float

    def k(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = self.k_mm4_Ns * np.exp(self.M * np.asarray(e, float))
        return k, self.M * k


@PERMEABILITIES.register("holmes_mow")
@dataclass(frozen=True)
class HolmesMowPermeability(PermeabilityLaw):
    """Holmes & Mow (1990): k = k0 ((J - phi0) / (1 - phi0))^kappa exp(M (J^2 - 1) / 2),
    J = 1 + e, phi0 the solid volume fraction of the reference state."""

    PARAMS = (
        K0,
        STRAIN_M,
        Param("kappa", "", "Holmes-Mow exponent", Range(0.0, None)),
        Param("solid_fraction", "", "Holmes-Mow: solid volume fraction phi0", FRACTION),
    )
    k_mm4_Ns: float
    M: float
    kappa: float
    solid_fraction: float

    def k(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        j = 1.0 + np.asarray(e, float)
        phi = self.solid_fraction
        base = (j - phi) / (1 - phi)
        if np.any(base <= 0):
            raise MaterialError(
                f"compaction beyond the solid volume fraction {phi:g} (J = {j.min():.4g}): "
                "the Holmes-Mow permeability vanishes"
            )
        k = self.k_mm4_Ns * base**self.kappa * np.exp(0.5 * self.M * (j * j - 1))
        dk = k * (self.kappa / (j - phi) + self.M * j)
        return k, dk


@PERMEABILITIES.register("porosity")
@dataclass(frozen=True)
class PorosityPermeability(PermeabilityLaw):
    """The thesis' law after Huyghe (1986), 000 eq. 2.23: k / k0 = (J n_f / n_f0)^2.

    With intrinsically incompressible constituents the solid volume is conserved, so the fluid
    volume per reference volume is J n_f = J - 1 + n_f0, and k = k0 (1 + e / n_f0)^2 (small
    strain, e = J - 1).  The printed equation survives only in part; this reading is the one
    consistent with its symbols (J, n_f, n_f0, k0) and with the remark that even small strains
    change k considerably for small porosities.
    """

    PARAMS = (K0, Param("porosity", "", "porosity law (000 eq. 2.23): fluid volume fraction n_f0", FRACTION))
    k_mm4_Ns: float
    porosity: float

    def k(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ratio = 1.0 + np.asarray(e, float) / self.porosity
        if np.any(ratio <= 0):
            raise MaterialError(f"compaction closes the pores (porosity {self.porosity:g})")
        return self.k_mm4_Ns * ratio**2, 2 * self.k_mm4_Ns * ratio / self.porosity
