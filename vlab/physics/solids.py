"""Solid matrix laws: effective stress from strain (Voigt order rr, zz, tt, rz; engineering
shear).  One class and one registration line per law (see :mod:`vlab.physics.laws`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vlab.core.errors import ParameterError
from vlab.core.ranges import ANY, Range
from vlab.physics.laws import BRANCH_MODULUS, MODULUS, NU, SOLIDS, Law, Param

VOIGT_M = np.array([1.0, 1.0, 1.0, 0.0])


def isotropic_d(e_mpa: float, nu: float) -> np.ndarray:
    """Isotropic elasticity matrix (4 x 4) in Voigt order (rr, zz, tt, rz)."""
    lam = e_mpa * nu / ((1 + nu) * (1 - 2 * nu))
    mu = e_mpa / (2 * (1 + nu))
    d = lam * np.outer(VOIGT_M, VOIGT_M)
    d += np.diag([2 * mu, 2 * mu, 2 * mu, mu])
    return d


class SolidLaw(Law):
    """What the model needs of a solid: the equilibrium elasticity matrix, the viscous branches
    (D_i, tau_i), the confined modulus for time scales and the equilibrium Young's modulus."""

    def d_matrix(self) -> np.ndarray:
        raise NotImplementedError

    def branches(self) -> tuple[tuple[np.ndarray, float], ...]:
        """Viscous branches (D_i, tau_i): none for an elastic solid."""
        return ()

    def relaxation_times_s(self) -> tuple[float, ...]:
        return tuple(tau for _, tau in self.branches())

    @property
    def aggregate_modulus_MPa(self) -> float:
        """The confined modulus along z (the thickness direction), for time scales."""
        return float(self.d_matrix()[1, 1])

    @property
    def equilibrium_modulus_MPa(self) -> float:
        raise NotImplementedError


@SOLIDS.register("elastic")
@dataclass(frozen=True)
class LinearElastic(SolidLaw):
    """Isotropic linear elastic solid matrix (drained Young's modulus and Poisson ratio)."""

    PARAMS = (Param("E_MPa", "MPa", "drained Young's modulus", range=MODULUS, modulus=True), NU)
    E_MPa: float
    nu: float

    def d_matrix(self) -> np.ndarray:
        """The (equilibrium) elasticity matrix."""
        return isotropic_d(self.E_MPa, self.nu)

    @property
    def equilibrium_modulus_MPa(self) -> float:
        return self.E_MPa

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


class ViscoelasticSolid(SolidLaw):
    """Generalised Maxwell (Prony) solid matrix, linear and isotropic:

        sigma(t) = int_0^t [E_inf + sum_i E_i exp(-(t - s)/tau_i)] D_hat : d(eps)/ds ds,

    D_hat the isotropic elasticity matrix of unit modulus and Poisson ratio nu.  Equilibrium
    modulus E_inf, instantaneous modulus E_inf + sum E_i.  Integrated with the exact exponential
    recursion for a strain linear within each step (docs/theory/viscoelastic.md).  Subclasses
    give ``E_inf_MPa`` and ``chain`` ((E_i, tau_i) pairs) from their own parameters.
    """

    @property
    def equilibrium_modulus_MPa(self) -> float:
        return self.E_inf_MPa

    @property
    def instantaneous_modulus_MPa(self) -> float:
        return self.E_inf_MPa + sum(e for e, _ in self.chain)

    def d_matrix(self) -> np.ndarray:
        return isotropic_d(self.E_inf_MPa, self.nu)

    def branches(self) -> tuple[tuple[np.ndarray, float], ...]:
        return tuple((isotropic_d(e, self.nu), tau) for e, tau in self.chain)

    def relaxation_modulus_MPa(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        return self.E_inf_MPa + sum(e * np.exp(-t / tau) for e, tau in self.chain)

    @property
    def aggregate_modulus_MPa(self) -> float:
        e, nu = self.E_inf_MPa, self.nu
        return e * (1 - nu) / ((1 + nu) * (1 - 2 * nu))


@SOLIDS.register("maxwell")
@dataclass(frozen=True)
class Maxwell(ViscoelasticSolid):
    """The documents' 3-parameter (standard linear) solid: E0 = E_inf and one branch E1 with
    lambda1 = eta1 / E1 = tau1 (001 §2.3)."""

    PARAMS = (
        Param("E0_MPa", "MPa", "maxwell: equilibrium modulus", range=MODULUS, modulus=True),
        Param("E1_MPa", "MPa", "maxwell: branch modulus", range=BRANCH_MODULUS, modulus=True),
        Param("tau1_s", "s", "maxwell: relaxation time eta1/E1"),
        NU,
    )
    E0_MPa: float
    E1_MPa: float
    tau1_s: float
    nu: float

    @property
    def E_inf_MPa(self) -> float:
        return self.E0_MPa

    @property
    def chain(self) -> tuple[tuple[float, float], ...]:
        return ((self.E1_MPa, self.tau1_s),)


@SOLIDS.register("prony")
@dataclass(frozen=True)
class Prony(ViscoelasticSolid):
    """A generalised Maxwell solid with any number of branches (E_i, tau_i)."""

    PARAMS = (
        Param("E_inf_MPa", "MPa", "prony: equilibrium modulus", range=MODULUS, modulus=True),
        Param(
            "branch_E_MPa", "MPa", "prony: branch moduli", kind="floats", range=BRANCH_MODULUS, modulus=True
        ),
        Param("branch_tau_s", "s", "prony: branch relaxation times", kind="floats"),
        NU,
    )
    E_inf_MPa: float
    branch_E_MPa: tuple[float, ...]
    branch_tau_s: tuple[float, ...]
    nu: float

    def validate(self) -> None:
        if len(self.branch_E_MPa) != len(self.branch_tau_s) or not self.branch_E_MPa:
            raise ParameterError(
                "branch_tau_s",
                f"branch_E_MPa and branch_tau_s need the same, non-zero "
                f"length (got {len(self.branch_E_MPa)} and {len(self.branch_tau_s)})",
            )

    @property
    def chain(self) -> tuple[tuple[float, float], ...]:
        return tuple(zip(self.branch_E_MPa, self.branch_tau_s))


@SOLIDS.register("prony2")
@dataclass(frozen=True)
class Prony2(ViscoelasticSolid):
    """The two-branch (5-parameter) Prony solid with scalar parameters, so that every one of them
    can be varied and differentiated (``prony``'s branch lists cannot): E_inf plus branches
    (E1, tau1) and (E2, tau2); with E2 = 0 it is ``maxwell``."""

    PARAMS = (
        Prony.PARAMS[0],
        Maxwell.PARAMS[1],
        Maxwell.PARAMS[2],
        Param("E2_MPa", "MPa", "prony2: second branch modulus", range=BRANCH_MODULUS, modulus=True),
        Param("tau2_s", "s", "prony2: second branch relaxation time"),
        NU,
    )
    E_inf_MPa: float
    E1_MPa: float
    tau1_s: float
    E2_MPa: float
    tau2_s: float
    nu: float

    @property
    def chain(self) -> tuple[tuple[float, float], ...]:
        return ((self.E1_MPa, self.tau1_s), (self.E2_MPa, self.tau2_s))


AXES = {"r": 0, "z": 1, "theta": 2}  # Voigt positions of the normal components


@SOLIDS.register("transversely_isotropic")
@dataclass(frozen=True)
class TransverselyIsotropic(SolidLaw):
    """Transversely isotropic linear elastic solid with the fibre (longitudinal) axis r, z or theta.

    Parameters after 000 §2.3 and §5.5: E_L along the fibres, E_T across them, nu_L the
    transverse strain per longitudinal strain under a longitudinal load, nu_T the ratio of
    the two transverse strains, G_L the longitudinal shear modulus (used when the fibre lies in
    the r-z plane).  The meniscus' circumferential fibres are ``fibre_axis = "theta"``; the
    transverse shear modulus is G_T = E_T / (2 (1 + nu_T)).  The compliance is positive
    definite iff E_L, E_T, G_L > 0, |nu_T| < 1 and 1 - nu_T - 2 nu_L^2 E_T / E_L > 0.
    """

    PARAMS = (
        Param(
            "E_L_MPa", "MPa", "transversely isotropic: modulus along the fibres", range=MODULUS, modulus=True
        ),
        Param(
            "E_T_MPa", "MPa", "transversely isotropic: modulus across the fibres", range=MODULUS, modulus=True
        ),
        Param("nu_L", "", "transverse / longitudinal strain, fibre load", ANY),
        Param("nu_T", "", "ratio of the two transverse strains", Range(-1.0, 1.0, True, True)),
        Param(
            "fibre_axis",
            "",
            "fibre axis",
            kind="choice",
            choices=tuple(AXES),
            required=False,
            default="theta",
        ),
        Param(
            "G_L_MPa",
            "MPa",
            "longitudinal shear modulus (fibres in the r-z plane)",
            range=MODULUS,
            modulus=True,
            required=False,
        ),
    )
    E_L_MPa: float
    E_T_MPa: float
    nu_L: float
    nu_T: float
    fibre_axis: str = "theta"
    G_L_MPa: float | None = None

    def validate(self) -> None:
        limit = 1.0 - self.nu_T - 2.0 * self.nu_L**2 * self.E_T_MPa / self.E_L_MPa
        if not limit > 0:
            bound = np.sqrt(max(1.0 - self.nu_T, 0.0) * self.E_L_MPa / (2 * self.E_T_MPa))
            raise ParameterError(
                "nu_L",
                f"nu_L = {self.nu_L!r} with nu_T = {self.nu_T!r} makes the "
                "compliance indefinite: need 1 - nu_T - 2 nu_L^2 E_T/E_L > 0, i.e. "
                f"|nu_L| < {bound:.4g}",
            )
        if self.fibre_axis != "theta" and self.G_L_MPa is None:
            raise ParameterError(
                "G_L_MPa", f"G_L_MPa is required for a fibre axis {self.fibre_axis!r} in the r-z plane"
            )

    def d_matrix(self) -> np.ndarray:
        el, et, nl, nt = self.E_L_MPa, self.E_T_MPa, self.nu_L, self.nu_T
        L = AXES[self.fibre_axis]
        T = [i for i in range(3) if i != L]
        s = np.zeros((3, 3))
        s[L, L] = 1 / el
        for i in T:
            s[i, i] = 1 / et
            s[i, L] = s[L, i] = -nl / el
        s[T[0], T[1]] = s[T[1], T[0]] = -nt / et
        d = np.zeros((4, 4))
        d[:3, :3] = np.linalg.inv(s)
        d[3, 3] = et / (2 * (1 + nt)) if self.fibre_axis == "theta" else self.G_L_MPa  # the r-z shear
        return d

    @property
    def equilibrium_modulus_MPa(self) -> float:
        return self.E_T_MPa
