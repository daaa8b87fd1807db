"""Diffusion series shared by confined creep and relaxation, and the ramp helpers.

Every unit step response S(T) of a 1-D diffusion problem (and its time integral) has two exact
forms: a long-time Fourier series, used for T >= 1/4, and a short-time method-of-images series of
repeated erfc integrals, used below.  A linear ramp over Tr is superposed exactly (Duhamel) from
the integrals.  Derivation and truncation errors: docs/theory/analytic.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vlab.physics.analytic._checks import FloatArray

__all__ = [
    "MIDPOINT_RAMP",
    "N_FOURIER",
    "N_IMAGE",
    "T_SWITCH",
    "DiffusionSeries",
    "diffusion_response",
    "phi",
    "ramp_factor",
    "repeated_erfc_term",
]

T_SWITCH = 0.25  # Fourier series for T >= 1/4, image series below
N_FOURIER = 8  # first omitted Fourier term <= exp(-(17 pi/2)^2 / 4) ~ e^-178 at T >= 1/4
N_IMAGE = 5  # image orders 0..4: first omitted source >= 10 away, <= exp(-10^2/(4T)) < e^-100
MIDPOINT_RAMP = 1e-5  # t_r/t below which (1/t_r) int_{t-t_r}^t S is taken as S(t - t_r/2)


def ramp_factor(t: FloatArray, ramp_s: float) -> FloatArray:
    """Load history r(t): linear 0 -> 1 over ramp_s, then 1 (a step for ramp_s = 0)."""
    if ramp_s == 0.0:
        return np.ones_like(t)
    return np.minimum(t / ramp_s, 1.0)


def phi(x: FloatArray) -> FloatArray:
    """(1 - exp(-x))/x for x > 0, without cancellation for small x."""
    return -np.expm1(-x) / x


def repeated_erfc_term(order: int, x: FloatArray, T: FloatArray) -> FloatArray:
    """G_n(x, T) = (4T)^(n/2) i^n erfc(x / (2 sqrt T)) for x >= 0, n >= -1 (broadcast).

    ``i^n erfc`` is the n-th repeated integral of erfc (Carslaw & Jaeger,
    App. II), ``i^-1 erfc(y) = 2/sqrt(pi) exp(-y^2)``.  It satisfies
    dG_n/dT = G_{n-2} and dG_n/dx = -G_{n-1}; G_n(x, T) -> 0 as T -> 0+ for n >= 1
    and x >= 0, and G_0(x, 0+) = 1 if x == 0 else 0.  Evaluated as
    exp(-y^2) j_n(y) with the scaled recurrence j_n = (j_{n-2} - 2 y j_{n-1})/(2n),
    j_-1 = 2/sqrt(pi), j_0 = erfcx(y): its cancellation for large y only affects
    terms below exp(-y^2) ~ 1e-16 of the leading ones.
    """
    from scipy import special  # here: scipy.special costs ~0.1 s of every start-up otherwise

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
    j_prev, j = np.full_like(y, 2.0 / np.sqrt(np.pi)), special.erfcx(y)  # j_-1, j_0
    if order == -1:
        j = j_prev
    for n in range(1, order + 1):
        j_prev, j = j, (j_prev - 2.0 * y * j) / (2 * n)
    with np.errstate(over="ignore"):
        out[pos] = (4.0 * Tp) ** (0.5 * order) * np.exp(-y * y) * j
    return out


@dataclass(frozen=True)
class DiffusionSeries:
    """Unit step response S(T) of a group of outputs of a 1-D diffusion problem.

    Long-time (Fourier) form, exact for all T, used for T >= T_SWITCH::

        S(T)       = s0 + sum_m coef[m] exp(-lam[m] T)
        int_0^T S  = s0 T + K - sum_m coef[m]/lam[m] exp(-lam[m] T),  K = sum_m coef[m]/lam[m]

    (K in closed form).  Short-time (image) form, exact, used for T < T_SWITCH::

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
        G = repeated_erfc_term(order, self.x[None, :, :], T[:, None, None])
        return np.sum(G * self.w[None, :, :], axis=2)

    def _hybrid(
        self,
        T: FloatArray,
        fourier: Callable[[FloatArray], FloatArray],
        image: Callable[[FloatArray], FloatArray],
    ) -> FloatArray:
        out = np.empty((T.size, self.s0.size))
        long = T >= T_SWITCH
        out[long] = fourier(T[long])
        out[~long] = image(T[~long])
        return out

    def step(self, T: FloatArray) -> FloatArray:
        return self._hybrid(
            T,
            lambda Tl: self.s0 + np.exp(-np.outer(Tl, self.lam)) @ self.coef,
            lambda Ts: self.s0_image + self._image(Ts, self.order),
        )

    def integral(self, T: FloatArray) -> FloatArray:
        return self._hybrid(
            T,
            lambda Tl: (
                np.outer(Tl, self.s0) + self.K - (np.exp(-np.outer(Tl, self.lam)) / self.lam) @ self.coef
            ),
            lambda Ts: np.outer(Ts, self.s0_image) + self._image(Ts, self.order + 2),
        )

    def held(self, delta: FloatArray, Tr: float) -> FloatArray:
        """(1/Tr) int_{T-Tr}^T S for delta = T - Tr >= T_SWITCH (Fourier form)."""
        return self.s0 + (np.exp(-np.outer(delta, self.lam)) * phi(self.lam * Tr)) @ self.coef


def diffusion_response(series: list[DiffusionSeries], T: FloatArray, Tr: float) -> FloatArray:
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
        held = delta >= T_SWITCH
        out[held] = s.held(delta[held], Tr)
        rest = ~load & ~held
        tiny = rest & (Tr < MIDPOINT_RAMP * T)
        out[tiny] = s.step(T[tiny] - 0.5 * Tr)
        mid = rest & ~tiny
        out[mid] = (s.integral(T[mid]) - s.integral(delta[mid])) / Tr
        blocks.append(out)
    return np.hstack(blocks)
