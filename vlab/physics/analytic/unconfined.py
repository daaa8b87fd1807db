"""Unconfined compression stress relaxation (Armstrong, Lai & Mow 1984, J. Biomech. Eng. 106:165).

A cylinder of radius a between frictionless impervious platens, with a free-draining,
traction-free lateral surface; dimensionless time tau = c t / a^2 with c = H_A k.  Roots of the
characteristic equation, the modal (residue) series and its adaptive truncation, the
instantaneous and equilibrium limits.  Derivation and error bounds: docs/theory/analytic.md.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlab.core.ranges import FINITE, POISSON, POSITIVE
from vlab.physics.analytic._checks import FloatArray, check_points, check_ramp, check_times, readonly
from vlab.physics.analytic.moduli import elastic_moduli
from vlab.physics.analytic.series import phi, ramp_factor

__all__ = [
    "UnconfinedLimit",
    "UnconfinedSolution",
    "unconfined_equilibrium",
    "unconfined_instantaneous",
    "unconfined_relaxation",
    "unconfined_roots",
    "unconfined_time_constant_s",
]

_EXP_CUTOFF = 40.0  # keep every root with alpha_n^2 theta < 40
_MIN_ROOTS = 64
_MAX_ROOTS = 16384
_CHUNK = 2**22  # max elements of one (times x roots) weight matrix


def unconfined_time_constant_s(radius_mm: float, E_MPa: float, nu: float, k_mm4_Ns: float) -> float:
    """Characteristic time of unconfined compression, a^2/(H_A k) (s): tau = t / this.

    The n-th relaxation time is this constant divided by ``alpha_n^2``
    (:func:`unconfined_roots`); the slowest is 0.17 (nu -> 0.5) to 0.54 (nu -> -1) of it.
    """
    m = elastic_moduli(E_MPa, nu)
    return POSITIVE.check("radius_mm", radius_mm) ** 2 / (m.HA_MPa * POSITIVE.check("k_mm4_Ns", k_mm4_Ns))


def _kappa(nu: float) -> float:
    return (1.0 - nu) / (1.0 - 2.0 * nu)


@functools.lru_cache(maxsize=16)
def _roots(kappa: float, n: int) -> FloatArray:
    """First n positive roots of kappa J0(a) - J1(a)/a = 0 (kappa = H_A/(2 mu) > 1/2).

    On (j1_{n-1}, j0_n) (j1_0 = 0) the function J1(a)/(a J0(a)) increases
    strictly (its derivative is (J1^2 - J0 J2)/(a J0^2) > 0, Turan's
    inequality) from 0 (1/2 at a = 0) to +inf, so each such interval holds
    exactly one root; on (j0_n, j1_n) kappa a J0 and -J1 have the same sign, so
    there is none.  The roots are found by bisection on these brackets,
    vectorised over n, to the last bit (the sign of the function at the left
    end is (-1)^(n-1) and is never evaluated).
    """
    from scipy import special  # here: scipy.special costs ~0.1 s of every start-up otherwise

    hi = special.jn_zeros(0, n)
    lo = np.concatenate([[0.0], special.jn_zeros(1, n)[:-1]])
    sign_lo = (-1.0) ** np.arange(n)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if np.all((mid == lo) | (mid == hi)):
            break
        f = kappa * special.j0(mid) - special.j1(mid) / mid
        left = f * sign_lo > 0.0
        lo = np.where(left, mid, lo)
        hi = np.where(left, hi, mid)
    return readonly(0.5 * (lo + hi))


def unconfined_roots(nu: float, n: int) -> FloatArray:
    """First n roots alpha_n of J1(a) = ((1-nu)/(1-2nu)) a J0(a), a > 0 (read-only array).

    The relaxation times of unconfined compression are a^2/(H_A k alpha_n^2).
    """
    if int(n) != n or n < 1 or n > _MAX_ROOTS:
        raise ValueError(f"n must be an integer in [1, {_MAX_ROOTS}], got {n!r}")
    return _roots(_kappa(POISSON.check("nu", nu)), int(n))


@dataclass(frozen=True)
class UnconfinedSolution:
    """Unconfined compression response (compression positive).

    Attributes: ``t_s`` (n,); ``F_N`` compressive axial force (n,);
    ``u_top_mm`` downward top displacement eps(t) h (n,); ``ur_edge_mm``
    radial displacement of the lateral surface, outward positive (n,);
    ``p_center_MPa`` pore pressure on the axis (n,); ``r_mm`` and ``p_MPa``
    (n, len(r)) when r was given, else None; ``time_constant_s`` = a^2/(H_A k).
    """

    t_s: FloatArray
    F_N: FloatArray
    u_top_mm: FloatArray
    ur_edge_mm: FloatArray
    p_center_MPa: FloatArray
    r_mm: FloatArray | None
    p_MPa: FloatArray | None
    time_constant_s: float


@dataclass(frozen=True)
class UnconfinedLimit:
    """Instantaneous or equilibrium unconfined response to a held strain eps0.

    ``F_N`` compressive force, ``ur_edge_mm`` outward edge displacement,
    ``p_MPa`` interior pore pressure (uniform; 0 on the edge r = a).
    """

    F_N: float
    ur_edge_mm: float
    p_MPa: float


def unconfined_instantaneous(*, radius_mm: float, E_MPa: float, nu: float, strain: float) -> UnconfinedLimit:
    """Undrained (t = 0+) response of a step strain eps0: the solid deforms isochorically.

    F = 3 mu eps0 pi a^2 (3 mu is the incompressible Young's modulus),
    u_r(a) = eps0 a / 2, p = mu eps0 inside.
    """
    a = POSITIVE.check("radius_mm", radius_mm)
    m = elastic_moduli(E_MPa, nu)
    eps0 = FINITE.check("strain", strain)
    return UnconfinedLimit(
        F_N=3.0 * m.mu_MPa * eps0 * np.pi * a * a, ur_edge_mm=0.5 * eps0 * a, p_MPa=m.mu_MPa * eps0
    )


def unconfined_equilibrium(*, radius_mm: float, E_MPa: float, nu: float, strain: float) -> UnconfinedLimit:
    """Drained (t -> inf) response to a held strain eps0: F = E eps0 pi a^2, u_r(a) = nu eps0 a, p = 0."""
    a = POSITIVE.check("radius_mm", radius_mm)
    m = elastic_moduli(E_MPa, nu)
    eps0 = FINITE.check("strain", strain)
    return UnconfinedLimit(F_N=m.E_MPa * eps0 * np.pi * a * a, ur_edge_mm=m.nu * eps0 * a, p_MPa=0.0)


def _roots_needed(theta: FloatArray) -> NDArray[np.int64]:
    """Power-of-two number of roots keeping all alpha_n^2 theta < _EXP_CUTOFF (alpha_n > (n-1) pi)."""
    with np.errstate(divide="ignore"):
        need = np.sqrt(_EXP_CUTOFF / theta) / np.pi + 2.0
    need = np.minimum(need, _MAX_ROOTS)
    n = 2 ** np.ceil(np.log2(np.maximum(need, _MIN_ROOTS)))
    return n.astype(np.int64)


def _modal_response(
    modes: Callable[[int], tuple[FloatArray, FloatArray]],
    x_inf: FloatArray,
    x_0: FloatArray,
    w: FloatArray,
    tau: FloatArray,
    tau_r: float,
) -> FloatArray:
    """Response to the strain history r(tau) of outputs with unit step response
    ``x_inf + sum_n coef_n exp(-alpha_n^2 tau)``.

    ``modes(n)`` returns (alpha_n^2 (n,), coef (n, ncol)); ``x_0`` = x_inf + sum coef
    (instantaneous value) and ``w`` = sum coef/alpha_n^2 are known in closed form.
    Step: tau = 0 gives x_0.  Ramp: 0 during loading at tau = 0;
    ``(x_inf tau + sum coef (1 - e^{-alpha^2 tau})/alpha^2)/tau_r`` while loading,
    where the omitted terms contribute ``(w - sum_kept coef/alpha^2)
    (1 - e^{-alpha_N^2 tau})``: their constant when alpha_N^2 tau > 40 (always,
    unless the number of roots is capped), a lower bound of the same order as
    the truncation error of the step response otherwise;
    ``x_inf + sum coef e^{-alpha^2 (tau - tau_r)} phi(alpha^2 tau_r)`` after.
    """
    out = np.zeros((tau.size, x_inf.size))
    if tau_r == 0.0:
        kind = np.where(tau > 0.0, 0, -1)  # 0: step, -1: instantaneous
        theta = tau
        out[tau == 0.0] = x_0
    else:
        kind = np.where(tau > tau_r, 2, np.where(tau > 0.0, 1, -1))  # 1 loading, 2 held
        theta = np.where(kind == 2, tau - tau_r, tau)
    active = kind >= 0
    if not np.any(active):
        return out
    n_roots = np.zeros(tau.size, dtype=np.int64)
    n_roots[active] = _roots_needed(theta[active])
    alpha2_all, coef_all = modes(int(n_roots.max()))
    for n in np.unique(n_roots[active]):
        alpha2, coef = alpha2_all[:n], coef_all[:n]
        # pairwise summation along the contiguous axis: the naive running sum over
        # thousands of terms would dominate the error of the ramp at small tau
        tail = w - np.sum(np.ascontiguousarray((coef / alpha2[:, None]).T), axis=1)
        rows = np.flatnonzero(active & (n_roots == n))
        for chunk in np.array_split(rows, max(1, rows.size * n // _CHUNK + 1)):
            th = theta[chunk][:, None]
            k = kind[chunk]
            arg = th * alpha2
            weights = np.where((k == 1)[:, None], -np.expm1(-arg) / alpha2, np.exp(-arg))
            if tau_r > 0.0:
                weights[k == 2] *= phi(alpha2 * tau_r)
            val = weights @ coef
            load = k == 1
            tau_load = tau[chunk][load][:, None]
            omitted = tail * -np.expm1(-alpha2[-1] * tau_load)
            val[load] = (x_inf * tau_load + val[load] + omitted) / tau_r
            val[~load] += x_inf
            out[chunk] = val
    return out


def unconfined_relaxation(
    t: ArrayLike,
    *,
    radius_mm: float,
    height_mm: float,
    E_MPa: float,
    nu: float,
    k_mm4_Ns: float,
    strain: float,
    ramp_s: float = 0.0,
    r_mm: ArrayLike | None = None,
) -> UnconfinedSolution:
    """Unconfined compression stress relaxation under an axial strain eps0 r(t).

    Armstrong, Lai & Mow (1984).  With the tensile axial strain
    eps_zz = -eps(t), x = a sqrt(s/c), Laplace transform (bar) and
    D(x) = H_A I0(x) - 2 mu I1(x)/x::

        e_bar   = mu eps_zz_bar I0(x r/a) / D(x)            (dilatation)
        p_bar   = H_A (e_bar(r) - e_bar(a))
        F_bar   = pi a^2 eps_zz_bar [3 mu - 2 mu^2 (I1(x)/x) / D(x)]   (tension positive)
        u_bar(a) = a eps_zz_bar [mu (I1(x)/x) / D(x) - 1/2]

    Residues at x = i alpha_n, J1(alpha_n) = (H_A/(2 mu)) alpha_n J0(alpha_n),
    give the step response (tau = H_A k t / a^2, Delta_n = H_A^2 alpha_n^2 -
    4 mu (H_A - mu), C_n = 4 mu^2 H_A / Delta_n)::

        F(t)   = pi a^2 eps0 [E + sum C_n exp(-alpha_n^2 tau)]
        u_r(a) = a eps0 [nu + sum C_n/(2 mu) exp(-alpha_n^2 tau)]
        p(r,t) = eps0 sum 2 H_A^2 mu alpha_n (J0(alpha_n r/a) - J0(alpha_n))
                          / (J1(alpha_n) Delta_n) exp(-alpha_n^2 tau)

    with sum C_n = 3 mu - E, sum C_n/alpha_n^2 = mu^2 H_A/(8 (H_A - mu)^2) and
    sum p_n/alpha_n^2 = H_A mu (1 - r^2/a^2)/(4 (H_A - mu)) (from the expansion
    of the transforms at s = 0).  At t = 0 a step returns the instantaneous
    values (:func:`unconfined_instantaneous`).  Number of roots:
    docs/theory/analytic.md.

    Parameters: t (s, >= 0); radius_mm a; height_mm h (only for u_top);
    E_MPa, nu drained moduli; k_mm4_Ns permeability; strain eps0
    (compressive positive); ramp_s rise time (0: step); r_mm radii in [0, a] at
    which to return p.
    """
    t_s = check_times(t)
    a = POSITIVE.check("radius_mm", radius_mm)
    h = POSITIVE.check("height_mm", height_mm)
    m = elastic_moduli(E_MPa, nu)
    tc = unconfined_time_constant_s(a, E_MPa, nu, k_mm4_Ns)
    eps0 = FINITE.check("strain", strain)
    tr = check_ramp(ramp_s, allow_step=True)
    r = None if r_mm is None else check_points("r_mm", r_mm, a)
    rho = np.concatenate([[0.0], np.array([]) if r is None else r / a])

    from scipy import special

    HA, mu, E = m.HA_MPa, m.mu_MPa, m.E_MPa
    kappa = _kappa(m.nu)

    def modes(n: int) -> tuple[FloatArray, FloatArray]:
        alpha = _roots(kappa, n)
        delta = HA * HA * alpha * alpha - 4.0 * mu * (HA - mu)
        c_force = 4.0 * mu * mu * HA / delta
        c_p = (2.0 * HA * HA * mu * alpha / (special.j1(alpha) * delta))[:, None] * (
            special.j0(np.outer(alpha, rho)) - special.j0(alpha)[:, None]
        )
        return alpha * alpha, np.column_stack([c_force, c_force / (2.0 * mu), c_p])

    w_force = mu * mu * HA / (8.0 * (HA - mu) ** 2)
    x_inf = np.concatenate([[E, m.nu], np.zeros(rho.size)])
    x_0 = np.concatenate([[3.0 * mu, 0.5], np.where(rho < 1.0, mu, 0.0)])
    w = np.concatenate([[w_force, w_force / (2.0 * mu)], HA * mu * (1.0 - rho**2) / (4.0 * (HA - mu))])
    R = _modal_response(modes, x_inf, x_0, w, t_s / tc, tr / tc)
    return UnconfinedSolution(
        t_s=readonly(t_s.copy()),
        F_N=readonly(np.pi * a * a * eps0 * R[:, 0]),
        u_top_mm=readonly(eps0 * h * ramp_factor(t_s, tr)),
        ur_edge_mm=readonly(a * eps0 * R[:, 1]),
        p_center_MPa=readonly(eps0 * R[:, 2]),
        r_mm=None if r is None else readonly(r),
        p_MPa=None if r is None else readonly(eps0 * R[:, 3:]),
        time_constant_s=tc,
    )
