"""Closed forms of the two characterisation tests of 001 App. C, for their verification.

* The falling-head permeameter with a rigid disc and one-dimensional flow through the opening
  (diameter D) into a standpipe (diameter d): Darcy through the disc, q = k rho g h / L, and the
  tube's continuity, (pi d^2 / 4) dh/dt = -(pi D^2 / 4) q, give

      dh/dt = -h / tau,   h(t) = h0 exp(-t / tau),   tau = d^2 L / (D^2 k rho g),

  which is 001 App. C eq. (4); its integral between two readings is eq. (5), the documents'
  formula for k.  Layers in series (thickness L_i, permeability k_i) carry the same flux, so k is
  their harmonic mean L / sum(L_i / k_i).
* The unconfined step test of a drained solid whose relaxation modulus is G(t) (constant
  Poisson ratio, frictionless plates): the stress is uniaxial and uniform, and Boltzmann's
  superposition over the displacement increments gives the stress at any time (a ramp of
  duration r averages G over it).

Derivations: docs/theory/characterisation.md.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np


def oil_weight_N_mm3(density_kg_m3: float, g_m_s2: float = 9.81) -> float:
    """rho g in N/mm^3 (MPa per mm of head): kg/m^3 x m/s^2 = N/m^3 = 1e-9 N/mm^3."""
    return density_kg_m3 * g_m_s2 * 1e-9


def falling_head_time_constant_s(
    k_mm4_Ns: float, L_mm: float, D_mm: float, d_mm: float, rho_g_N_mm3: float
) -> float:
    """tau = d^2 L / (D^2 k rho g) of a rigid disc with one-dimensional flow."""
    return d_mm**2 * L_mm / (D_mm**2 * k_mm4_Ns * rho_g_N_mm3)


def falling_head(t: np.ndarray, h0_mm: float, tau_s: float) -> np.ndarray:
    """The head h(t) = h0 exp(-t / tau) above a rigid disc."""
    return h0_mm * np.exp(-np.asarray(t, float) / tau_s)


def falling_head_k(
    h1_mm: float, h2_mm: float, t1_s: float, t2_s: float, L_mm: float, D_mm: float, d_mm: float, rho_g
) -> float:
    """The documents' formula (001 App. C eq. 5): k = -ln(h2/h1) d^2 L / (D^2 rho g (t2 - t1))."""
    return -np.log(h2_mm / h1_mm) * d_mm**2 * L_mm / (D_mm**2 * rho_g * (t2_s - t1_s))


def series_permeability(thicknesses_mm: Sequence[float], k_mm4_Ns: Sequence[float]) -> float:
    """The permeability of layers in series: sum(L_i) / sum(L_i / k_i)."""
    L = np.asarray(thicknesses_mm, float)
    return float(L.sum() / np.sum(L / np.asarray(k_mm4_Ns, float)))


def ramp_averaged(G: Callable[[np.ndarray], np.ndarray], s: np.ndarray, ramp_s: float, n: int = 64):
    """(1 / r) int_0^r G(s - v) dv for s >= r (Gauss-Legendre; exact for a step, r = 0)."""
    s = np.asarray(s, float)
    if ramp_s <= 0:
        return G(s)
    x, w = np.polynomial.legendre.leggauss(n)
    v = 0.5 * ramp_s * (x + 1.0)
    return np.sum(0.5 * w[:, None] * G(s[None, :] - v[:, None]), axis=0)


def step_test_stress(
    t: np.ndarray,
    G: Callable[[np.ndarray], np.ndarray],
    start_times_s: Sequence[float],
    strain_increments: Sequence[float],
    ramp_s: float = 0.0,
) -> np.ndarray:
    """Uniaxial stress sigma(t) = sum_i d_eps_i Gbar(t - t_i) of strain increments d_eps_i
    applied from t_i (over ``ramp_s``; Gbar is G averaged over the ramp); t must lie after
    every increment's ramp that it includes (the readings do)."""
    t = np.atleast_1d(np.asarray(t, float))
    out = np.zeros_like(t)
    for ti, de in zip(start_times_s, strain_increments):
        after = t >= ti + ramp_s
        if np.any((t > ti) & ~after):
            raise ValueError("a time inside an increment's ramp: the closed form is for readings after it")
        out[after] += de * ramp_averaged(G, t[after] - ti, ramp_s)
    return out


def line_fit(x: np.ndarray, y: np.ndarray, through_origin: bool = False) -> tuple[float, float]:
    """(slope, intercept) of the least-squares line through the points (intercept 0 through the
    origin)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if through_origin:
        return float(np.dot(x, y) / np.dot(x, x)), 0.0
    slope, intercept = np.polyfit(x, y, 1)
    return float(slope), float(intercept)
