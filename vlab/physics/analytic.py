"""Analytical solutions of linear biphasic test problems.

Linear biphasic theory (Mow et al. 1980, equivalent to Biot consolidation
with intrinsically incompressible constituents): small strain, isotropic
linear elastic solid matrix, Darcy flow with constant permeability ``k``.
The solutions are used to verify the finite-element solver.

Units and conventions
---------------------
* N, mm, s, MPa; permeability ``k`` in mm^4/(N s).
* Compression is positive everywhere: a compressive stress or strain, a
  downward top displacement and a compressive axial force are positive numbers.
  Pore pressure is positive when the fluid is pressurised.  The radial edge
  displacement of the unconfined problem is positive outward.
* Moduli: aggregate ``H_A = E(1-nu)/((1+nu)(1-2nu))``, shear
  ``mu = E/(2(1+nu))``, Lame ``lambda = E nu/((1+nu)(1-2nu))``; consolidation
  coefficient ``c = H_A k``.
* Loading histories ``r(t)`` rise linearly from 0 to 1 over ``ramp_s`` seconds
  and are then held.  ``ramp_s = 0`` is a step at ``t = 0``; at ``t = 0`` a step
  response returns its instantaneous (``t = 0+``) value.

Problems
--------
* :func:`confined_creep`, :func:`confined_relaxation`: confined compression
  (Terzaghi 1943; Mow, Kuei, Lai & Armstrong 1980, J. Biomech. Eng. 102:73).
  Height ``H``, rigid impervious bottom (``z = 0``) and wall, free-draining top
  (``p = 0`` at ``z = H``).  Dimensionless time ``T = c t / H^2``.
* :func:`unconfined_relaxation`: unconfined compression between frictionless
  impervious platens, free-draining traction-free lateral surface (Armstrong,
  Lai & Mow 1984, J. Biomech. Eng. 106:165).  Dimensionless time
  ``tau = c t / a^2``.

Numerical method
----------------
Step responses are inverted analytically (eigenfunction series / residues)
and ramps are obtained by Duhamel superposition with the time integral of each
exponential done in closed form: during the ramp
``(1/t_r) int_0^t S``, after it ``(1/t_r) int_{t-t_r}^t S``, i.e. terms
``-expm1(-lam t)/lam`` and ``exp(-lam (t-t_r)) phi(lam t_r)`` with
``phi(x) = -expm1(-x)/x``; the constant ``sum coef/lam`` left by the integral
is summed in closed form, never by a truncated series.

*Confined compression.*  The Fourier series converge slowly for small ``T``,
so every step response and its time integral has two exact representations:
the Fourier series for ``T >= 1/4`` and the method-of-images series (repeated
integrals of erfc, ``i^n erfc``) for ``T < 1/4``.  With 8 Fourier terms and 5
image orders the first omitted term is below ``exp(-100)`` in both regimes,
so the truncation error is below 1e-40 for every ``T`` (including
``T -> 0+``); round-off dominates (~1e-15 relative).  After a ramp, when
``t - t_r`` is in the short-time regime, the result is the difference of two
integrals divided by ``t_r``; its round-off is ~1e-16 ``t/t_r``, and when
``t_r < 1e-5 t`` the midpoint value ``S(t - t_r/2)`` is used instead (error
< 1e-11).

*Unconfined compression.*  The relaxation series is truncated adaptively:
for a time whose decisive exponent argument is ``theta`` (``tau`` for a step
or during the ramp, ``tau - tau_r`` after it) all roots with
``alpha_n^2 theta < 40`` are kept (at least 64, in power-of-two blocks), so
the omitted terms are below ``exp(-40)``.  At most 16384 roots are used
(computed in ~0.1 s and cached), which covers ``theta >= 1.5e-8``.  After a
ramp the terms carry ``phi(alpha_n^2 tau_r) <= 1/(alpha_n^2 tau_r)``, so the
cap costs at most ~1e-12/tau_r there.  During a ramp at ``tau < 1.5e-8``
the error grows to ~1e-5 of the current value.  For a step at
``tau < 1.5e-8`` it grows as tau -> 0 to ~1e-5 of the instantaneous value
for F and u_r(a) and to ~5e-3 of ``mu eps0`` for p near the axis, whose
coefficients decay only like ``alpha_n^-1/2`` (measured against numerical
Laplace inversion; ``t = 0`` itself is exact).  During a ramp the
closed-form constant ``sum coef/alpha_n^2`` makes the series converge
exponentially; the subtraction that uses it costs ~1e-16/tau relative
(1e-10 at ``tau = 1e-6``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

FloatArray = NDArray[np.float64]

__all__ = [
    "ConfinedSolution",
    "ElasticModuli",
    "UnconfinedLimit",
    "UnconfinedSolution",
    "confined_creep",
    "confined_creep_equilibrium_u_top_mm",
    "confined_relaxation",
    "confined_relaxation_equilibrium_stress_MPa",
    "confined_time_constant_s",
    "elastic_moduli",
    "unconfined_equilibrium",
    "unconfined_instantaneous",
    "unconfined_relaxation",
    "unconfined_roots",
    "unconfined_time_constant_s",
]


# --------------------------------------------------------------------------
# input checks
# --------------------------------------------------------------------------

def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (np.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a finite positive number, got {value!r}")
    return v


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not np.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return v


def _poisson(nu: float) -> float:
    v = float(nu)
    if not (np.isfinite(v) and -1.0 < v < 0.5):
        raise ValueError(f"nu must lie in the open interval (-1, 0.5), got {nu!r}")
    return v


def _ramp_time(ramp_s: float, *, allow_step: bool) -> float:
    v = float(ramp_s)
    if not np.isfinite(v) or v < 0.0:
        raise ValueError(f"ramp_s must be a finite number >= 0, got {ramp_s!r}")
    if v == 0.0 and not allow_step:
        raise ValueError("ramp_s must be > 0: a step in prescribed displacement gives an "
                         "infinite stress at t = 0+")
    return v


def _times(t: ArrayLike) -> FloatArray:
    a = np.array(t, dtype=float, ndmin=1)
    if a.ndim != 1:
        raise ValueError(f"t must be a scalar or a 1-D array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("t must be finite")
    if np.any(a < 0.0):
        raise ValueError("t must be >= 0 (the load starts at t = 0)")
    return a


def _points(name: str, x: ArrayLike, upper: float) -> FloatArray:
    a = np.array(x, dtype=float, ndmin=1)
    if a.ndim != 1:
        raise ValueError(f"{name} must be a scalar or a 1-D array, got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0.0) or np.any(a > upper):
        raise ValueError(f"{name} must lie in [0, {upper:g}] mm")
    return a


def _readonly(a: FloatArray) -> FloatArray:
    a.flags.writeable = False
    return a


def _ramp_factor(t: FloatArray, ramp_s: float) -> FloatArray:
    """Load history r(t): linear 0 -> 1 over ramp_s, then 1 (a step for ramp_s = 0)."""
    if ramp_s == 0.0:
        return np.ones_like(t)
    return np.minimum(t / ramp_s, 1.0)


def _phi(x: FloatArray) -> FloatArray:
    """(1 - exp(-x))/x for x > 0, without cancellation for small x."""
    return -np.expm1(-x) / x


# --------------------------------------------------------------------------
# material helpers
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class ElasticModuli:
    """Drained moduli of an isotropic linear elastic solid matrix (MPa)."""

    E_MPa: float
    nu: float
    HA_MPa: float
    mu_MPa: float
    lambda_MPa: float


def elastic_moduli(E_MPa: float, nu: float) -> ElasticModuli:
    """Aggregate, shear and Lame moduli from Young's modulus and Poisson's ratio."""
    E = _positive("E_MPa", E_MPa)
    v = _poisson(nu)
    return ElasticModuli(E_MPa=E, nu=v,
                         HA_MPa=E * (1 - v) / ((1 + v) * (1 - 2 * v)),
                         mu_MPa=E / (2 * (1 + v)),
                         lambda_MPa=E * v / ((1 + v) * (1 - 2 * v)))


def confined_time_constant_s(height_mm: float, HA_MPa: float, k_mm4_Ns: float) -> float:
    """Characteristic time of confined compression, H^2/(H_A k) (s): T = t / this."""
    return (_positive("height_mm", height_mm) ** 2
            / (_positive("HA_MPa", HA_MPa) * _positive("k_mm4_Ns", k_mm4_Ns)))


def unconfined_time_constant_s(radius_mm: float, E_MPa: float, nu: float,
                               k_mm4_Ns: float) -> float:
    """Characteristic time of unconfined compression, a^2/(H_A k) (s): tau = t / this.

    The n-th relaxation time is this constant divided by ``alpha_n^2``
    (:func:`unconfined_roots`); the slowest is 0.17 (nu -> 0.5) to 0.54 (nu -> -1) of it.
    """
    m = elastic_moduli(E_MPa, nu)
    return _positive("radius_mm", radius_mm) ** 2 / (m.HA_MPa * _positive("k_mm4_Ns", k_mm4_Ns))


def confined_creep_equilibrium_u_top_mm(height_mm: float, HA_MPa: float,
                                        stress_MPa: float) -> float:
    """Equilibrium (drained) top displacement of confined creep, sigma0 H / H_A (mm).

    The instantaneous response of a step is undrained: u_top = 0, p = sigma0.
    """
    return (_finite("stress_MPa", stress_MPa) * _positive("height_mm", height_mm)
            / _positive("HA_MPa", HA_MPa))


def confined_relaxation_equilibrium_stress_MPa(HA_MPa: float, strain: float) -> float:
    """Equilibrium (drained) stress of confined stress relaxation, H_A eps0 (MPa)."""
    return _positive("HA_MPa", HA_MPa) * _finite("strain", strain)


# --------------------------------------------------------------------------
# confined compression: two exact representations of 1-D diffusion responses
# --------------------------------------------------------------------------

_T_SWITCH = 0.25     # Fourier series for T >= 1/4, image series below
_N_FOURIER = 8       # first omitted Fourier term <= exp(-(17 pi/2)^2 / 4) ~ e^-178 at T >= 1/4
_N_IMAGE = 5         # image orders 0..4: first omitted source >= 10 away, <= exp(-10^2/(4T)) < e^-100
_MIDPOINT_RAMP = 1e-5  # t_r/t below which (1/t_r) int_{t-t_r}^t S is taken as S(t - t_r/2)


def _repeated_erfc_term(order: int, x: FloatArray, T: FloatArray) -> FloatArray:
    """G_n(x, T) = (4T)^(n/2) i^n erfc(x / (2 sqrt T)) for x >= 0, n >= -1 (broadcast).

    ``i^n erfc`` is the n-th repeated integral of erfc (Carslaw & Jaeger,
    App. II), ``i^-1 erfc(y) = 2/sqrt(pi) exp(-y^2)``.  It satisfies
    dG_n/dT = G_{n-2} and dG_n/dx = -G_{n-1}; G_n(x, T) -> 0 as T -> 0+ for n >= 1
    and x >= 0, and G_0(x, 0+) = 1 if x == 0 else 0.  Evaluated as
    exp(-y^2) j_n(y) with the scaled recurrence j_n = (j_{n-2} - 2 y j_{n-1})/(2n),
    j_-1 = 2/sqrt(pi), j_0 = erfcx(y): its cancellation for large y only affects
    terms below exp(-y^2) ~ 1e-16 of the leading ones.
    """
    x, T = np.broadcast_arrays(np.asarray(x, float), np.asarray(T, float))
    out = np.zeros(x.shape)
    pos = T > 0.0
    if order == 0:
        out[~pos] = x[~pos] == 0.0
    elif order < 0 and not np.all(pos):
        raise ValueError("G_-1 is singular at T = 0")
    Tp = T[pos]
    y = x[pos] / (2.0 * np.sqrt(Tp))
    if order == 0:
        out[pos] = special.erfc(y)
        return out
    j_prev, j = np.full_like(y, 2.0 / np.sqrt(np.pi)), special.erfcx(y)   # j_-1, j_0
    if order == -1:
        j = j_prev
    for n in range(1, order + 1):
        j_prev, j = j, (j_prev - 2.0 * y * j) / (2 * n)
    with np.errstate(over="ignore"):
        out[pos] = (4.0 * Tp) ** (0.5 * order) * np.exp(-y * y) * j
    return out


@dataclass(frozen=True)
class _DiffusionSeries:
    """Unit step response S(T) of a group of outputs of a 1-D diffusion problem.

    Long-time (Fourier) form, exact for all T, used for T >= _T_SWITCH::

        S(T)       = s0 + sum_m coef[m] exp(-lam[m] T)
        int_0^T S  = s0 T + K - sum_m coef[m]/lam[m] exp(-lam[m] T),  K = sum_m coef[m]/lam[m]

    (K in closed form).  Short-time (image) form, exact, used for T < _T_SWITCH::

        S(T)       = s0_image + sum_j w[j] G_order(x[j], T)
        int_0^T S  = s0_image T + sum_j w[j] G_{order+2}(x[j], T)

    Shapes: s0, s0_image, K (ncol,); lam (nF,); coef (nF, ncol); w, x (ncol, J).
    """

    s0: FloatArray
    s0_image: FloatArray
    lam: FloatArray
    coef: FloatArray
    K: FloatArray
    order: int
    w: FloatArray
    x: FloatArray

    def _image(self, T: FloatArray, order: int) -> FloatArray:
        G = _repeated_erfc_term(order, self.x[None, :, :], T[:, None, None])
        return np.sum(G * self.w[None, :, :], axis=2)

    def _hybrid(self, T: FloatArray, fourier: Callable[[FloatArray], FloatArray],
                image: Callable[[FloatArray], FloatArray]) -> FloatArray:
        out = np.empty((T.size, self.s0.size))
        long = T >= _T_SWITCH
        out[long] = fourier(T[long])
        out[~long] = image(T[~long])
        return out

    def step(self, T: FloatArray) -> FloatArray:
        return self._hybrid(
            T,
            lambda Tl: self.s0 + np.exp(-np.outer(Tl, self.lam)) @ self.coef,
            lambda Ts: self.s0_image + self._image(Ts, self.order))

    def integral(self, T: FloatArray) -> FloatArray:
        return self._hybrid(
            T,
            lambda Tl: (np.outer(Tl, self.s0) + self.K
                        - (np.exp(-np.outer(Tl, self.lam)) / self.lam) @ self.coef),
            lambda Ts: np.outer(Ts, self.s0_image) + self._image(Ts, self.order + 2))

    def held(self, delta: FloatArray, Tr: float) -> FloatArray:
        """(1/Tr) int_{T-Tr}^T S for delta = T - Tr >= _T_SWITCH (Fourier form)."""
        return self.s0 + (np.exp(-np.outer(delta, self.lam)) * _phi(self.lam * Tr)) @ self.coef


def _diffusion_response(series: list[_DiffusionSeries], T: FloatArray, Tr: float) -> FloatArray:
    """Response to the load history r(T) (ramp over Tr, step if Tr == 0), columns stacked."""
    blocks = []
    for s in series:
        if Tr == 0.0:
            blocks.append(s.step(T))
            continue
        out = np.empty((T.size, s.s0.size))
        load = T <= Tr
        out[load] = s.integral(T[load]) / Tr
        delta = T - Tr
        held = delta >= _T_SWITCH
        out[held] = s.held(delta[held], Tr)
        rest = ~load & ~held
        tiny = rest & (Tr < _MIDPOINT_RAMP * T)
        out[tiny] = s.step(T[tiny] - 0.5 * Tr)
        mid = rest & ~tiny
        out[mid] = (s.integral(T[mid]) - s.integral(delta[mid])) / Tr
        blocks.append(out)
    return np.hstack(blocks)


def _creep_series(zeta: FloatArray) -> list[_DiffusionSeries]:
    """Confined creep, unit stress: [u_top (units sigma0 H/H_A)], [p(z) (units sigma0)].

    ``zeta = z/H``.  Step responses (M = (2m+1) pi/2)::

        u_top = 1 - sum 2/M^2 exp(-M^2 T) = G_1(0) + 2 sum_{n>=1} (-1)^n G_1(2n)
        p     = sum 2(-1)^m/M cos(M zeta) exp(-M^2 T)
              = 1 - sum_{n>=0} (-1)^n [G_0(2n + 1 - zeta) + G_0(2n + 1 + zeta)]

    with sum 2/M^4 = 1/3 and sum 2(-1)^m cos(M zeta)/M^3 = (1 - zeta^2)/2.
    """
    m = np.arange(_N_FOURIER)
    M = (2 * m + 1) * np.pi / 2
    n = np.arange(_N_IMAGE)
    sign = (-1.0) ** n
    u = _DiffusionSeries(
        s0=np.array([1.0]), s0_image=np.array([0.0]), lam=M ** 2, coef=(-2.0 / M ** 2)[:, None],
        K=np.array([-1.0 / 3.0]), order=1, w=np.where(n == 0, 1.0, 2.0 * sign)[None, :], x=(2.0 * n)[None, :])
    depth = 1.0 - zeta                                   # distance from the drained top
    p = _DiffusionSeries(
        s0=np.zeros(zeta.size), s0_image=np.ones(zeta.size), lam=M ** 2,
        coef=(2.0 / M)[:, None] * np.sin(np.outer(M, depth)),   # = 2(-1)^m/M cos(M zeta)
        K=0.5 * depth * (1.0 + zeta), order=0,
        w=-np.tile(np.concatenate([sign, sign]), (zeta.size, 1)),
        x=np.hstack([2.0 * n[None, :] + depth[:, None], 2.0 * n[None, :] + 2.0 - depth[:, None]]))
    return [u, p]


def _relaxation_series(zeta: FloatArray) -> list[_DiffusionSeries]:
    """Confined relaxation, unit top displacement U = H: [sigma_top], [p(z)] (units H_A).

    ``zeta = z/H``.  The compressive displacement w solves w_T = w_zz, w(0) = 0,
    w(1) = 1; sigma = w_z(1) and p = sigma - w_z(zeta).  Step responses::

        sigma = 1 + 2 sum_{n>=1} exp(-n^2 pi^2 T) = G_-1(0) + 2 sum_{k>=1} G_-1(2k)
        p     = 2 sum_{n>=1} (1 - (-1)^n cos(n pi zeta)) exp(-n^2 pi^2 T)
              = sigma - sum_{k>=0} [G_-1(2k + 1 - zeta) + G_-1(2k + 1 + zeta)]

    with sum 2/(n pi)^2 = 1/3 and sum 2(1 - (-1)^n cos(n pi zeta))/(n pi)^2 = (1 - zeta^2)/2.
    """
    n = np.arange(1, _N_FOURIER + 1)
    lam = (n * np.pi) ** 2
    k = np.arange(_N_IMAGE)
    w_sigma = np.where(k == 0, 1.0, 2.0)
    sigma = _DiffusionSeries(
        s0=np.array([1.0]), s0_image=np.array([0.0]), lam=lam, coef=np.full((n.size, 1), 2.0),
        K=np.array([1.0 / 3.0]), order=-1, w=w_sigma[None, :], x=(2.0 * k)[None, :])
    nz = zeta.size
    p = _DiffusionSeries(
        s0=np.zeros(nz), s0_image=np.zeros(nz), lam=lam,
        coef=4.0 * np.sin(np.outer(n * np.pi / 2, 1.0 - zeta)) ** 2,  # 2(1 - (-1)^n cos(n pi zeta))
        K=0.5 * (1.0 - zeta) * (1.0 + zeta), order=-1,
        w=np.hstack([np.tile(w_sigma, (nz, 1)), -np.ones((nz, 2 * k.size))]),
        x=np.hstack([np.tile(2.0 * k, (nz, 1)),
                     2.0 * k[None, :] + 1.0 - zeta[:, None],
                     2.0 * k[None, :] + 1.0 + zeta[:, None]]))
    return [sigma, p]


@dataclass(frozen=True)
class ConfinedSolution:
    """Confined compression response (compression positive).

    Attributes: ``t_s`` (n,); ``u_top_mm`` downward top displacement (n,);
    ``p_bottom_MPa`` pore pressure at the impervious bottom z = 0 (n,);
    ``sigma_top_MPa`` compressive total stress on the top (n,) (the applied
    stress for creep); ``z_mm`` and ``p_MPa`` (n, len(z)) when z was given,
    else None; ``time_constant_s`` = H^2/(H_A k).
    """

    t_s: FloatArray
    u_top_mm: FloatArray
    p_bottom_MPa: FloatArray
    sigma_top_MPa: FloatArray
    z_mm: FloatArray | None
    p_MPa: FloatArray | None
    time_constant_s: float


def _confined_inputs(t: ArrayLike, height_mm: float, HA_MPa: float, k_mm4_Ns: float,
                     z_mm: ArrayLike | None) -> tuple[FloatArray, float, float, FloatArray | None]:
    t_s = _times(t)
    H = _positive("height_mm", height_mm)
    tc = confined_time_constant_s(H, HA_MPa, k_mm4_Ns)
    z = None if z_mm is None else _points("z_mm", z_mm, H)
    return t_s, H, tc, z


def confined_creep(t: ArrayLike, *, height_mm: float, HA_MPa: float, k_mm4_Ns: float,
                   stress_MPa: float, ramp_s: float = 0.0,
                   z_mm: ArrayLike | None = None) -> ConfinedSolution:
    """Confined compression creep under a compressive stress sigma0 r(t) on the top.

    p_z = 0 at the impervious bottom z = 0, p = 0 at the drained top z = H;
    ``p_t = c p_zz + sigma'(t)``.  Step solution (T = H_A k t / H^2,
    M = (2m+1) pi/2)::

        p(z, t) = sum 2 sigma0 (-1)^m / M cos(M z/H) exp(-M^2 T)
        u_top   = (sigma0 H / H_A) [1 - sum 2/M^2 exp(-M^2 T)]

    evaluated as described in the module docstring (Fourier for T >= 1/4,
    images below; ramp by exact Duhamel integration).  At t = 0 a step returns
    the undrained state: p = sigma0 for z < H (0 at z = H), u_top = 0.

    Parameters: t (s, >= 0); height_mm H; HA_MPa aggregate modulus; k_mm4_Ns
    permeability; stress_MPa sigma0 (compressive positive); ramp_s rise time
    (0: step); z_mm heights in [0, H] at which to return p.
    """
    t_s, H, tc, z = _confined_inputs(t, height_mm, HA_MPa, k_mm4_Ns, z_mm)
    HA = float(HA_MPa)
    s0 = _finite("stress_MPa", stress_MPa)
    tr = _ramp_time(ramp_s, allow_step=True)
    zeta = np.concatenate([[0.0], np.array([]) if z is None else z / H])
    R = _diffusion_response(_creep_series(zeta), t_s / tc, tr / tc)
    return ConfinedSolution(
        t_s=_readonly(t_s.copy()),
        u_top_mm=_readonly(s0 * H / HA * R[:, 0]),
        p_bottom_MPa=_readonly(s0 * R[:, 1]),
        sigma_top_MPa=_readonly(s0 * _ramp_factor(t_s, tr)),
        z_mm=None if z is None else _readonly(z),
        p_MPa=None if z is None else _readonly(s0 * R[:, 2:]),
        time_constant_s=tc)


def confined_relaxation(t: ArrayLike, *, height_mm: float, HA_MPa: float, k_mm4_Ns: float,
                        strain: float, ramp_s: float,
                        z_mm: ArrayLike | None = None) -> ConfinedSolution:
    """Confined compression stress relaxation under a top displacement eps0 H r(t).

    The compressive displacement w(z, t) solves ``w_t = c w_zz`` with
    w(0) = 0, w(H) = eps0 H r(t); sigma_top = H_A w_z(H) (p = 0 at the top) and
    p = sigma_top - H_A w_z (total stress uniform).  Step solution per unit
    eps0 H_A::

        sigma_top = 1 + 2 sum_{n>=1} exp(-n^2 pi^2 T)
        p(z, t)   = 2 sum_{n>=1} (1 - (-1)^n cos(n pi z/H)) exp(-n^2 pi^2 T)

    superposed over the ramp exactly (see the module docstring).  A ramp is
    required (``ramp_s > 0``): the step response is singular at t = 0+.
    Equilibrium: sigma_top = H_A eps0, p = 0.
    """
    t_s, H, tc, z = _confined_inputs(t, height_mm, HA_MPa, k_mm4_Ns, z_mm)
    HA = float(HA_MPa)
    eps0 = _finite("strain", strain)
    tr = _ramp_time(ramp_s, allow_step=False)
    zeta = np.concatenate([[0.0], np.array([]) if z is None else z / H])
    R = _diffusion_response(_relaxation_series(zeta), t_s / tc, tr / tc)
    return ConfinedSolution(
        t_s=_readonly(t_s.copy()),
        u_top_mm=_readonly(eps0 * H * _ramp_factor(t_s, tr)),
        p_bottom_MPa=_readonly(HA * eps0 * R[:, 1]),
        sigma_top_MPa=_readonly(HA * eps0 * R[:, 0]),
        z_mm=None if z is None else _readonly(z),
        p_MPa=None if z is None else _readonly(HA * eps0 * R[:, 2:]),
        time_constant_s=tc)


# --------------------------------------------------------------------------
# unconfined compression
# --------------------------------------------------------------------------

_EXP_CUTOFF = 40.0   # keep every root with alpha_n^2 theta < 40
_MIN_ROOTS = 64
_MAX_ROOTS = 16384
_CHUNK = 2 ** 22     # max elements of one (times x roots) weight matrix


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
    return _readonly(0.5 * (lo + hi))


def unconfined_roots(nu: float, n: int) -> FloatArray:
    """First n roots alpha_n of J1(a) = ((1-nu)/(1-2nu)) a J0(a), a > 0 (read-only array).

    The relaxation times of unconfined compression are a^2/(H_A k alpha_n^2).
    """
    if int(n) != n or n < 1 or n > _MAX_ROOTS:
        raise ValueError(f"n must be an integer in [1, {_MAX_ROOTS}], got {n!r}")
    return _roots(_kappa(_poisson(nu)), int(n))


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


def unconfined_instantaneous(*, radius_mm: float, E_MPa: float, nu: float,
                             strain: float) -> UnconfinedLimit:
    """Undrained (t = 0+) response of a step strain eps0: the solid deforms isochorically.

    F = 3 mu eps0 pi a^2 (3 mu is the incompressible Young's modulus),
    u_r(a) = eps0 a / 2, p = mu eps0 inside.
    """
    a = _positive("radius_mm", radius_mm)
    m = elastic_moduli(E_MPa, nu)
    eps0 = _finite("strain", strain)
    return UnconfinedLimit(F_N=3.0 * m.mu_MPa * eps0 * np.pi * a * a,
                           ur_edge_mm=0.5 * eps0 * a, p_MPa=m.mu_MPa * eps0)


def unconfined_equilibrium(*, radius_mm: float, E_MPa: float, nu: float,
                           strain: float) -> UnconfinedLimit:
    """Drained (t -> inf) response to a held strain eps0: F = E eps0 pi a^2, u_r(a) = nu eps0 a, p = 0."""
    a = _positive("radius_mm", radius_mm)
    m = elastic_moduli(E_MPa, nu)
    eps0 = _finite("strain", strain)
    return UnconfinedLimit(F_N=m.E_MPa * eps0 * np.pi * a * a, ur_edge_mm=m.nu * eps0 * a,
                           p_MPa=0.0)


def _roots_needed(theta: FloatArray) -> NDArray[np.int64]:
    """Power-of-two number of roots keeping all alpha_n^2 theta < _EXP_CUTOFF (alpha_n > (n-1) pi)."""
    with np.errstate(divide="ignore"):
        need = np.sqrt(_EXP_CUTOFF / theta) / np.pi + 2.0
    need = np.minimum(need, _MAX_ROOTS)
    n = 2 ** np.ceil(np.log2(np.maximum(need, _MIN_ROOTS)))
    return n.astype(np.int64)


def _modal_response(modes: Callable[[int], tuple[FloatArray, FloatArray]], x_inf: FloatArray,
                    x_0: FloatArray, w: FloatArray, tau: FloatArray, tau_r: float) -> FloatArray:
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
        kind = np.where(tau > 0.0, 0, -1)            # 0: step, -1: instantaneous
        theta = tau
        out[tau == 0.0] = x_0
    else:
        kind = np.where(tau > tau_r, 2, np.where(tau > 0.0, 1, -1))   # 1 loading, 2 held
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
                weights[k == 2] *= _phi(alpha2 * tau_r)
            val = weights @ coef
            load = k == 1
            tau_load = tau[chunk][load][:, None]
            omitted = tail * -np.expm1(-alpha2[-1] * tau_load)
            val[load] = (x_inf * tau_load + val[load] + omitted) / tau_r
            val[~load] += x_inf
            out[chunk] = val
    return out


def unconfined_relaxation(t: ArrayLike, *, radius_mm: float, height_mm: float, E_MPa: float,
                          nu: float, k_mm4_Ns: float, strain: float, ramp_s: float = 0.0,
                          r_mm: ArrayLike | None = None) -> UnconfinedSolution:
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
    values (:func:`unconfined_instantaneous`).  Number of roots: see the
    module docstring.

    Parameters: t (s, >= 0); radius_mm a; height_mm h (only for u_top);
    E_MPa, nu drained moduli; k_mm4_Ns permeability; strain eps0
    (compressive positive); ramp_s rise time (0: step); r_mm radii in [0, a] at
    which to return p.
    """
    t_s = _times(t)
    a = _positive("radius_mm", radius_mm)
    h = _positive("height_mm", height_mm)
    m = elastic_moduli(E_MPa, nu)
    tc = unconfined_time_constant_s(a, E_MPa, nu, k_mm4_Ns)
    eps0 = _finite("strain", strain)
    tr = _ramp_time(ramp_s, allow_step=True)
    r = None if r_mm is None else _points("r_mm", r_mm, a)
    rho = np.concatenate([[0.0], np.array([]) if r is None else r / a])

    HA, mu, E = m.HA_MPa, m.mu_MPa, m.E_MPa
    kappa = _kappa(m.nu)

    def modes(n: int) -> tuple[FloatArray, FloatArray]:
        alpha = _roots(kappa, n)
        delta = HA * HA * alpha * alpha - 4.0 * mu * (HA - mu)
        c_force = 4.0 * mu * mu * HA / delta
        c_p = (2.0 * HA * HA * mu * alpha / (special.j1(alpha) * delta))[:, None] * (
            special.j0(np.outer(alpha, rho)) - special.j0(alpha)[:, None])
        return alpha * alpha, np.column_stack([c_force, c_force / (2.0 * mu), c_p])

    w_force = mu * mu * HA / (8.0 * (HA - mu) ** 2)
    x_inf = np.concatenate([[E, m.nu], np.zeros(rho.size)])
    x_0 = np.concatenate([[3.0 * mu, 0.5], np.where(rho < 1.0, mu, 0.0)])
    w = np.concatenate([[w_force, w_force / (2.0 * mu)],
                        HA * mu * (1.0 - rho ** 2) / (4.0 * (HA - mu))])
    R = _modal_response(modes, x_inf, x_0, w, t_s / tc, tr / tc)
    return UnconfinedSolution(
        t_s=_readonly(t_s.copy()),
        F_N=_readonly(np.pi * a * a * eps0 * R[:, 0]),
        u_top_mm=_readonly(eps0 * h * _ramp_factor(t_s, tr)),
        ur_edge_mm=_readonly(a * eps0 * R[:, 1]),
        p_center_MPa=_readonly(eps0 * R[:, 2]),
        r_mm=None if r is None else _readonly(r),
        p_MPa=None if r is None else _readonly(eps0 * R[:, 3:]),
        time_constant_s=tc)
