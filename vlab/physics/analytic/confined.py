"""Confined compression: creep under a stress and relaxation under a displacement.

Terzaghi (1943); Mow, Kuei, Lai & Armstrong (1980), J. Biomech. Eng. 102:73.  Height H, rigid
impervious bottom (z = 0) and wall, free-draining top (p = 0 at z = H); dimensionless time
T = c t / H^2 with c = H_A k.  Series and their evaluation: docs/theory/analytic.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from vlab.core.ranges import FINITE, POSITIVE
from vlab.physics.analytic._checks import FloatArray, check_points, check_ramp, check_times, readonly
from vlab.physics.analytic.series import (
    N_FOURIER,
    N_IMAGE,
    DiffusionSeries,
    diffusion_response,
    ramp_factor,
)

__all__ = [
    "ConfinedSolution",
    "confined_creep",
    "confined_creep_equilibrium_u_top_mm",
    "confined_relaxation",
    "confined_relaxation_equilibrium_stress_MPa",
    "confined_time_constant_s",
]


def confined_time_constant_s(height_mm: float, HA_MPa: float, k_mm4_Ns: float) -> float:
    """Characteristic time of confined compression, H^2/(H_A k) (s): T = t / this."""
    return POSITIVE.check("height_mm", height_mm) ** 2 / (
        POSITIVE.check("HA_MPa", HA_MPa) * POSITIVE.check("k_mm4_Ns", k_mm4_Ns)
    )


def confined_creep_equilibrium_u_top_mm(height_mm: float, HA_MPa: float, stress_MPa: float) -> float:
    """Equilibrium (drained) top displacement of confined creep, sigma0 H / H_A (mm).

    The instantaneous response of a step is undrained: u_top = 0, p = sigma0.
    """
    return (
        FINITE.check("stress_MPa", stress_MPa)
        * POSITIVE.check("height_mm", height_mm)
        / POSITIVE.check("HA_MPa", HA_MPa)
    )


def confined_relaxation_equilibrium_stress_MPa(HA_MPa: float, strain: float) -> float:
    """Equilibrium (drained) stress of confined stress relaxation, H_A eps0 (MPa)."""
    return POSITIVE.check("HA_MPa", HA_MPa) * FINITE.check("strain", strain)


def _creep_series(zeta: FloatArray) -> list[DiffusionSeries]:
    """Confined creep, unit stress: [u_top (units sigma0 H/H_A)], [p(z) (units sigma0)].

    ``zeta = z/H``.  Step responses (M = (2m+1) pi/2)::

        u_top = 1 - sum 2/M^2 exp(-M^2 T) = G_1(0) + 2 sum_{n>=1} (-1)^n G_1(2n)
        p     = sum 2(-1)^m/M cos(M zeta) exp(-M^2 T)
              = 1 - sum_{n>=0} (-1)^n [G_0(2n + 1 - zeta) + G_0(2n + 1 + zeta)]

    with sum 2/M^4 = 1/3 and sum 2(-1)^m cos(M zeta)/M^3 = (1 - zeta^2)/2.
    """
    m = np.arange(N_FOURIER)
    M = (2 * m + 1) * np.pi / 2
    n = np.arange(N_IMAGE)
    sign = (-1.0) ** n
    u = DiffusionSeries(
        s0=np.array([1.0]),
        s0_image=np.array([0.0]),
        lam=M**2,
        coef=(-2.0 / M**2)[:, None],
        K=np.array([-1.0 / 3.0]),
        order=1,
        w=np.where(n == 0, 1.0, 2.0 * sign)[None, :],
        x=(2.0 * n)[None, :],
    )
    depth = 1.0 - zeta  # distance from the drained top
    p = DiffusionSeries(
        s0=np.zeros(zeta.size),
        s0_image=np.ones(zeta.size),
        lam=M**2,
        coef=(2.0 / M)[:, None] * np.sin(np.outer(M, depth)),  # = 2(-1)^m/M cos(M zeta)
        K=0.5 * depth * (1.0 + zeta),
        order=0,
        w=-np.tile(np.concatenate([sign, sign]), (zeta.size, 1)),
        x=np.hstack([2.0 * n[None, :] + depth[:, None], 2.0 * n[None, :] + 2.0 - depth[:, None]]),
    )
    return [u, p]


def _relaxation_series(zeta: FloatArray) -> list[DiffusionSeries]:
    """Confined relaxation, unit top displacement U = H: [sigma_top], [p(z)] (units H_A).

    ``zeta = z/H``.  The compressive displacement w solves w_T = w_zz, w(0) = 0,
    w(1) = 1; sigma = w_z(1) and p = sigma - w_z(zeta).  Step responses::

        sigma = 1 + 2 sum_{n>=1} exp(-n^2 pi^2 T) = G_-1(0) + 2 sum_{k>=1} G_-1(2k)
        p     = 2 sum_{n>=1} (1 - (-1)^n cos(n pi zeta)) exp(-n^2 pi^2 T)
              = sigma - sum_{k>=0} [G_-1(2k + 1 - zeta) + G_-1(2k + 1 + zeta)]

    with sum 2/(n pi)^2 = 1/3 and sum 2(1 - (-1)^n cos(n pi zeta))/(n pi)^2 = (1 - zeta^2)/2.
    """
    n = np.arange(1, N_FOURIER + 1)
    lam = (n * np.pi) ** 2
    k = np.arange(N_IMAGE)
    w_sigma = np.where(k == 0, 1.0, 2.0)
    sigma = DiffusionSeries(
        s0=np.array([1.0]),
        s0_image=np.array([0.0]),
        lam=lam,
        coef=np.full((n.size, 1), 2.0),
        K=np.array([1.0 / 3.0]),
        order=-1,
        w=w_sigma[None, :],
        x=(2.0 * k)[None, :],
    )
    nz = zeta.size
    p = DiffusionSeries(
        s0=np.zeros(nz),
        s0_image=np.zeros(nz),
        lam=lam,
        coef=4.0 * np.sin(np.outer(n * np.pi / 2, 1.0 - zeta)) ** 2,  # 2(1 - (-1)^n cos(n pi zeta))
        K=0.5 * (1.0 - zeta) * (1.0 + zeta),
        order=-1,
        w=np.hstack([np.tile(w_sigma, (nz, 1)), -np.ones((nz, 2 * k.size))]),
        x=np.hstack(
            [
                np.tile(2.0 * k, (nz, 1)),
                2.0 * k[None, :] + 1.0 - zeta[:, None],
                2.0 * k[None, :] + 1.0 + zeta[:, None],
            ]
        ),
    )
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


def _confined_inputs(
    t: ArrayLike, height_mm: float, HA_MPa: float, k_mm4_Ns: float, z_mm: ArrayLike | None
) -> tuple[FloatArray, float, float, FloatArray | None]:
    t_s = check_times(t)
    H = POSITIVE.check("height_mm", height_mm)
    tc = confined_time_constant_s(H, HA_MPa, k_mm4_Ns)
    z = None if z_mm is None else check_points("z_mm", z_mm, H)
    return t_s, H, tc, z


def confined_creep(
    t: ArrayLike,
    *,
    height_mm: float,
    HA_MPa: float,
    k_mm4_Ns: float,
    stress_MPa: float,
    ramp_s: float = 0.0,
    z_mm: ArrayLike | None = None,
) -> ConfinedSolution:
    """Confined compression creep under a compressive stress sigma0 r(t) on the top.

    p_z = 0 at the impervious bottom z = 0, p = 0 at the drained top z = H;
    ``p_t = c p_zz + sigma'(t)``.  Step solution (T = H_A k t / H^2,
    M = (2m+1) pi/2)::

        p(z, t) = sum 2 sigma0 (-1)^m / M cos(M z/H) exp(-M^2 T)
        u_top   = (sigma0 H / H_A) [1 - sum 2/M^2 exp(-M^2 T)]

    evaluated as described in docs/theory/analytic.md (Fourier for T >= 1/4,
    images below; ramp by exact Duhamel integration).  At t = 0 a step returns
    the undrained state: p = sigma0 for z < H (0 at z = H), u_top = 0.

    Parameters: t (s, >= 0); height_mm H; HA_MPa aggregate modulus; k_mm4_Ns
    permeability; stress_MPa sigma0 (compressive positive); ramp_s rise time
    (0: step); z_mm heights in [0, H] at which to return p.
    """
    t_s, H, tc, z = _confined_inputs(t, height_mm, HA_MPa, k_mm4_Ns, z_mm)
    HA = float(HA_MPa)
    s0 = FINITE.check("stress_MPa", stress_MPa)
    tr = check_ramp(ramp_s, allow_step=True)
    zeta = np.concatenate([[0.0], np.array([]) if z is None else z / H])
    R = diffusion_response(_creep_series(zeta), t_s / tc, tr / tc)
    return ConfinedSolution(
        t_s=readonly(t_s.copy()),
        u_top_mm=readonly(s0 * H / HA * R[:, 0]),
        p_bottom_MPa=readonly(s0 * R[:, 1]),
        sigma_top_MPa=readonly(s0 * ramp_factor(t_s, tr)),
        z_mm=None if z is None else readonly(z),
        p_MPa=None if z is None else readonly(s0 * R[:, 2:]),
        time_constant_s=tc,
    )


def confined_relaxation(
    t: ArrayLike,
    *,
    height_mm: float,
    HA_MPa: float,
    k_mm4_Ns: float,
    strain: float,
    ramp_s: float,
    z_mm: ArrayLike | None = None,
) -> ConfinedSolution:
    """Confined compression stress relaxation under a top displacement eps0 H r(t).

    The compressive displacement w(z, t) solves ``w_t = c w_zz`` with
    w(0) = 0, w(H) = eps0 H r(t); sigma_top = H_A w_z(H) (p = 0 at the top) and
    p = sigma_top - H_A w_z (total stress uniform).  Step solution per unit
    eps0 H_A::

        sigma_top = 1 + 2 sum_{n>=1} exp(-n^2 pi^2 T)
        p(z, t)   = 2 sum_{n>=1} (1 - (-1)^n cos(n pi z/H)) exp(-n^2 pi^2 T)

    superposed over the ramp exactly (docs/theory/analytic.md).  A ramp is
    required (``ramp_s > 0``): the step response is singular at t = 0+.
    Equilibrium: sigma_top = H_A eps0, p = 0.
    """
    t_s, H, tc, z = _confined_inputs(t, height_mm, HA_MPa, k_mm4_Ns, z_mm)
    HA = float(HA_MPa)
    eps0 = FINITE.check("strain", strain)
    tr = check_ramp(ramp_s, allow_step=False)
    zeta = np.concatenate([[0.0], np.array([]) if z is None else z / H])
    R = diffusion_response(_relaxation_series(zeta), t_s / tc, tr / tc)
    return ConfinedSolution(
        t_s=readonly(t_s.copy()),
        u_top_mm=readonly(eps0 * H * ramp_factor(t_s, tr)),
        p_bottom_MPa=readonly(HA * eps0 * R[:, 1]),
        sigma_top_MPa=readonly(HA * eps0 * R[:, 0]),
        z_mm=None if z is None else readonly(z),
        p_MPa=None if z is None else readonly(HA * eps0 * R[:, 2:]),
        time_constant_s=tc,
    )
