"""Constitutive laws of the solid matrix and of the permeability.

A biphasic material is composed of a solid law (effective stress from strain)
and a permeability law (Darcy coefficient), after FEBio's ``solid`` +
``permeability`` split.  Each law checks its own parameters; the ranges are
declared here, where the parameters are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vlab.core.errors import MaterialError, ParameterError

# Voigt order (rr, zz, tt, rz), engineering shear
VOIGT_M = np.array([1.0, 1.0, 1.0, 0.0])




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
        """The (equilibrium) elasticity matrix."""
        return isotropic_d(self.E_MPa, self.nu)

    def branches(self) -> tuple[tuple[np.ndarray, float], ...]:
        """Viscous branches (D_i, tau_i): none for an elastic solid."""
        return ()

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
class MaxwellBranch:
    """One spring-dashpot branch of a generalised Maxwell solid: modulus and relaxation time."""

    E_MPa: float
    tau_s: float

    def __post_init__(self) -> None:
        _check("E_MPa", self.E_MPa, 0.0, None)
        _check("tau_s", self.tau_s, 0.0, None)


@dataclass(frozen=True)
class ViscoelasticSolid:
    """Generalised Maxwell (Prony) solid matrix, linear and isotropic:

        sigma(t) = int_0^t [E_inf + sum_i E_i exp(-(t - s)/tau_i)] D_hat : d(eps)/ds ds,

    D_hat the isotropic elasticity matrix of unit modulus and Poisson ratio nu (001 §2.3:
    the documents' 3-parameter solid has E0 = E_inf, one branch E1 with lambda1 = tau_1).
    Equilibrium modulus E_inf, instantaneous modulus E_inf + sum E_i.  Integrated with the
    exact exponential recursion for a strain linear within each step.
    """

    E_inf_MPa: float
    nu: float
    chain: tuple[MaxwellBranch, ...]

    def __post_init__(self) -> None:
        _check("E_inf_MPa", self.E_inf_MPa, 0.0, None)
        _check("nu", self.nu, -1.0, 0.5)
        if not self.chain:
            raise MaterialError("a viscoelastic solid needs at least one Maxwell branch")

    @classmethod
    def maxwell3(cls, E0_MPa: float, E1_MPa: float, tau1_s: float, nu: float) -> ViscoelasticSolid:
        """The 3-parameter (standard linear) solid of the documents: E0, E1, lambda1 = eta1/E1."""
        return cls(E0_MPa, nu, (MaxwellBranch(E1_MPa, tau1_s),))

    @property
    def E_MPa(self) -> float:
        return self.E_inf_MPa

    @property
    def instantaneous_modulus_MPa(self) -> float:
        return self.E_inf_MPa + sum(b.E_MPa for b in self.chain)

    def d_matrix(self) -> np.ndarray:
        return isotropic_d(self.E_inf_MPa, self.nu)

    def branches(self) -> tuple[tuple[np.ndarray, float], ...]:
        return tuple((isotropic_d(b.E_MPa, self.nu), b.tau_s) for b in self.chain)

    def relaxation_modulus_MPa(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        return self.E_inf_MPa + sum(b.E_MPa * np.exp(-t / b.tau_s) for b in self.chain)

    @property
    def aggregate_modulus_MPa(self) -> float:
        e, nu = self.E_inf_MPa, self.nu
        return e * (1 - nu) / ((1 + nu) * (1 - 2 * nu))


AXES = {"r": 0, "z": 1, "theta": 2}  # Voigt positions of the normal components


@dataclass(frozen=True)
class TransverselyIsotropic:
    """Transversely isotropic linear elastic solid with the fibre (longitudinal) axis r, z or theta.

    Parameters after 000 §2.3 and §5.5: E_L along the fibres, E_T across them, nu_L the
    transverse strain per longitudinal strain under a longitudinal load, nu_T the ratio of
    the two transverse strains, G_L the longitudinal shear modulus (used when the fibre lies in
    the r-z plane).  The meniscus' circumferential fibres are ``axis = "theta"``; the
    transverse shear modulus is G_T = E_T / (2 (1 + nu_T)).  The compliance is positive
    definite iff E_L, E_T, G_L > 0, |nu_T| < 1 and 1 - nu_T - 2 nu_L^2 E_T / E_L > 0.
    """

    E_L_MPa: float
    E_T_MPa: float
    nu_L: float
    nu_T: float
    axis: str = "theta"
    G_L_MPa: float | None = None

    def __post_init__(self) -> None:
        _check("E_L_MPa", self.E_L_MPa, 0.0, None)
        _check("E_T_MPa", self.E_T_MPa, 0.0, None)
        _check("nu_T", self.nu_T, -1.0, 1.0)
        if self.axis not in AXES:
            raise MaterialError(f"axis = {self.axis!r} is not allowed; use one of {sorted(AXES)}")
        limit = 1.0 - self.nu_T - 2.0 * self.nu_L**2 * self.E_T_MPa / self.E_L_MPa
        if not limit > 0:
            bound = np.sqrt(max(1.0 - self.nu_T, 0.0) * self.E_L_MPa / (2 * self.E_T_MPa))
            raise MaterialError(f"nu_L = {self.nu_L!r} with nu_T = {self.nu_T!r} makes the compliance "
                                "indefinite: need 1 - nu_T - 2 nu_L^2 E_T/E_L > 0, i.e. |nu_L| < "
                                f"{bound:.4g}")
        if self.axis != "theta":
            if self.G_L_MPa is None:
                raise MaterialError(f"G_L_MPa is required for a fibre axis {self.axis!r} in the r-z plane")
            _check("G_L_MPa", self.G_L_MPa, 0.0, None)

    def d_matrix(self) -> np.ndarray:
        el, et, nl, nt = self.E_L_MPa, self.E_T_MPa, self.nu_L, self.nu_T
        L = AXES[self.axis]
        T = [i for i in range(3) if i != L]
        s = np.zeros((3, 3))
        s[L, L] = 1 / el
        for i in T:
            s[i, i] = 1 / et
            s[i, L] = s[L, i] = -nl / el
        s[T[0], T[1]] = s[T[1], T[0]] = -nt / et
        d = np.zeros((4, 4))
        d[:3, :3] = np.linalg.inv(s)
        d[3, 3] = et / (2 * (1 + nt)) if self.axis == "theta" else self.G_L_MPa  # the r-z shear
        return d

    def branches(self) -> tuple[tuple[np.ndarray, float], ...]:
        return ()

    @property
    def aggregate_modulus_MPa(self) -> float:
        """The confined modulus along z (the thickness direction), for time scales."""
        return float(self.d_matrix()[1, 1])


@dataclass(frozen=True)
class ConstantPermeability:
    """Isotropic, strain-independent Darcy permeability k (mm^4/(N s))."""

    k_mm4_Ns: float

    def __post_init__(self) -> None:
        _check("k_mm4_Ns", self.k_mm4_Ns, 0.0, None)

    @property
    def strain_dependent(self) -> bool:
        return False

    def tensor(self) -> np.ndarray:
        return self.k_mm4_Ns * np.eye(2)

    def k(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """k(e) and dk/de at dilatations e (small strain: e = tr(eps) = J - 1)."""
        e = np.asarray(e, float)
        return np.full(e.shape, self.k_mm4_Ns), np.zeros(e.shape)


@dataclass(frozen=True)
class ExponentialPermeability:
    """Lai & Mow (1980): k = k0 exp(M e), e the dilatation (negative in compaction)."""

    k_mm4_Ns: float
    M: float

    def __post_init__(self) -> None:
        _check("k_mm4_Ns", self.k_mm4_Ns, 0.0, None)
        _check("M", self.M, 0.0, None, lo_open=False)

    strain_dependent = True

    def tensor(self) -> np.ndarray:
        return self.k_mm4_Ns * np.eye(2)

    def k(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = self.k_mm4_Ns * np.exp(self.M * np.asarray(e, float))
        return k, self.M * k


@dataclass(frozen=True)
class HolmesMowPermeability:
    """Holmes & Mow (1990): k = k0 ((J - phi0) / (1 - phi0))^kappa exp(M (J^2 - 1) / 2),
    J = 1 + e, phi0 the solid volume fraction of the reference state."""

    k_mm4_Ns: float
    M: float
    kappa: float
    solid_fraction: float

    def __post_init__(self) -> None:
        _check("k_mm4_Ns", self.k_mm4_Ns, 0.0, None)
        _check("M", self.M, 0.0, None, lo_open=False)
        _check("kappa", self.kappa, 0.0, None, lo_open=False)
        _check("solid_fraction", self.solid_fraction, 0.0, 1.0)

    strain_dependent = True

    def tensor(self) -> np.ndarray:
        return self.k_mm4_Ns * np.eye(2)

    def k(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        j = 1.0 + np.asarray(e, float)
        phi = self.solid_fraction
        base = (j - phi) / (1 - phi)
        if np.any(base <= 0):
            raise MaterialError(f"compaction beyond the solid volume fraction {phi:g} (J = {j.min():.4g}): "
                                "the Holmes-Mow permeability vanishes")
        k = self.k_mm4_Ns * base**self.kappa * np.exp(0.5 * self.M * (j * j - 1))
        dk = k * (self.kappa / (j - phi) + self.M * j)
        return k, dk


@dataclass(frozen=True)
class PorosityPermeability:
    """The thesis' law after Huyghe (1986), 000 eq. 2.23: k / k0 = (J n_f / n_f0)^2.

    With intrinsically incompressible constituents the solid volume is conserved, so the fluid
    volume per reference volume is J n_f = J - 1 + n_f0, and k = k0 (1 + e / n_f0)^2 (small
    strain, e = J - 1).  The printed equation survives only in part; this reading is the one
    consistent with its symbols (J, n_f, n_f0, k0) and with the remark that even small strains
    change k considerably for small porosities.
    """

    k_mm4_Ns: float
    porosity: float

    def __post_init__(self) -> None:
        _check("k_mm4_Ns", self.k_mm4_Ns, 0.0, None)
        _check("porosity", self.porosity, 0.0, 1.0)

    strain_dependent = True

    def tensor(self) -> np.ndarray:
        return self.k_mm4_Ns * np.eye(2)

    def k(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ratio = 1.0 + np.asarray(e, float) / self.porosity
        if np.any(ratio <= 0):
            raise MaterialError(f"compaction closes the pores (porosity {self.porosity:g})")
        return self.k_mm4_Ns * ratio**2, 2 * self.k_mm4_Ns * ratio / self.porosity


@dataclass(frozen=True)
class Biphasic:
    """A biphasic material: solid matrix + permeability (intrinsically incompressible phases)."""

    solid: LinearElastic | ViscoelasticSolid | TransverselyIsotropic
    permeability: (ConstantPermeability | ExponentialPermeability | HolmesMowPermeability
                   | PorosityPermeability)

    @property
    def consolidation_coefficient_mm2_s(self) -> float:
        """c = H_A k: the diffusivity of the pore pressure (equilibrium modulus, reference k)."""
        return self.solid.aggregate_modulus_MPa * self.permeability.k_mm4_Ns

    def characteristic_time_s(self, length_mm: float) -> float:
        """L^2 / (H_A k) over a drainage length L, or the solid's longest relaxation time if that
        is longer: the time scale a run's steps are sized by."""
        return max([length_mm**2 / self.consolidation_coefficient_mm2_s]
                   + [tau for _, tau in self.solid.branches()])

    @classmethod
    def isotropic(cls, E_MPa: float, nu: float, k_mm4_Ns: float) -> Biphasic:
        return cls(LinearElastic(E_MPa, nu), ConstantPermeability(k_mm4_Ns))


SOLIDS = ("elastic", "maxwell", "prony", "transversely_isotropic")
PERMEABILITIES = ("constant", "exponential", "holmes_mow", "porosity")
_SOLID_KEYS = {
    "elastic": ("E_MPa", "nu"),
    "maxwell": ("E0_MPa", "E1_MPa", "tau1_s", "nu"),
    "prony": ("E_inf_MPa", "branch_E_MPa", "branch_tau_s", "nu"),
    "transversely_isotropic": ("E_L_MPa", "E_T_MPa", "nu_L", "nu_T"),
}
_PERM_KEYS = {
    "constant": ("k_mm4_Ns",),
    "exponential": ("k_mm4_Ns", "M"),
    "holmes_mow": ("k_mm4_Ns", "M", "kappa", "solid_fraction"),
    "porosity": ("k_mm4_Ns", "porosity"),
}


def parameter_keys(params: dict) -> tuple[str, ...]:
    """The keys the solid and permeability laws named in ``params`` read."""
    solid = params.get("solid") or "elastic"
    perm = params.get("permeability") or "constant"
    return _SOLID_KEYS.get(solid, ()) + _PERM_KEYS.get(perm, ())




def from_parameters(params: dict) -> Biphasic:
    """A biphasic material from named parameters (scene files and the material library).

    ``solid`` selects the law (default "elastic"), ``permeability`` the Darcy law (default
    "constant"); the keys each law needs are listed in ``_SOLID_KEYS`` / ``_PERM_KEYS``.
    Errors name the offending key.
    """
    solid = params.get("solid") or "elastic"
    perm = params.get("permeability") or "constant"
    if solid not in SOLIDS:
        raise ParameterError("solid", f"unknown solid law {solid!r}; use one of {', '.join(SOLIDS)}")
    if perm not in PERMEABILITIES:
        raise ParameterError("permeability", f"unknown permeability law {perm!r}; use one of "
                             f"{', '.join(PERMEABILITIES)}")
    for key in _SOLID_KEYS[solid] + _PERM_KEYS[perm]:
        if params.get(key) is None:
            raise ParameterError(key, f"missing required key: the {solid} solid with {perm} "
                                 f"permeability needs {', '.join(_SOLID_KEYS[solid] + _PERM_KEYS[perm])}")
    p = params
    try:
        if solid == "elastic":
            s = LinearElastic(p["E_MPa"], p["nu"])
        elif solid == "maxwell":
            s = ViscoelasticSolid.maxwell3(p["E0_MPa"], p["E1_MPa"], p["tau1_s"], p["nu"])
        elif solid == "prony":
            e, tau = list(p["branch_E_MPa"]), list(p["branch_tau_s"])
            if len(e) != len(tau) or not e:
                raise ParameterError("branch_tau_s", f"branch_E_MPa and branch_tau_s need the same, "
                                     f"non-zero length (got {len(e)} and {len(tau)})")
            s = ViscoelasticSolid(p["E_inf_MPa"], p["nu"],
                                  tuple(MaxwellBranch(a, b) for a, b in zip(e, tau)))
        else:
            s = TransverselyIsotropic(p["E_L_MPa"], p["E_T_MPa"], p["nu_L"], p["nu_T"],
                                      p.get("fibre_axis") or "theta", p.get("G_L_MPa"))
        k = {"constant": lambda: ConstantPermeability(p["k_mm4_Ns"]),
             "exponential": lambda: ExponentialPermeability(p["k_mm4_Ns"], p["M"]),
             "holmes_mow": lambda: HolmesMowPermeability(p["k_mm4_Ns"], p["M"], p["kappa"],
                                                         p["solid_fraction"]),
             "porosity": lambda: PorosityPermeability(p["k_mm4_Ns"], p["porosity"])}[perm]()
    except ParameterError:
        raise
    except MaterialError as exc:
        key = str(exc).split(" ", 1)[0]
        rename = {"maxwell": {"E_MPa": "E1_MPa", "tau_s": "tau1_s", "E_inf_MPa": "E0_MPa"},
                  "prony": {"E_MPa": "branch_E_MPa", "tau_s": "branch_tau_s"}}.get(solid, {})
        key = rename.get(key, key)
        raise ParameterError(key, f"{key}{str(exc)[len(str(exc).split(' ', 1)[0]):]}") from None
    return Biphasic(s, k)
