"""The implicit integrators: BDF formulas of order 1 (backward Euler) and 2, variable step.

The semi-discrete biphasic system is

    K u - Q p = f(t)          (equilibrium)
    Q^T du/dt + H p = 0       (mass balance, Darcy flow)

A multistep formula du/dt ~ a0 u_{n+1} + a1 u_n + a2 u_{n-1} turns each step into one linear
solve with the symmetric matrix [[K, -Q], [-Q^T, -c H]], c = 1 / a0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Integrator:
    """A BDF formula: du/dt(t_{n+1}) ~ sum_j a_j u_{n+1-j}."""

    name: str
    order: int

    def coefficients(self, dts: list[float]) -> np.ndarray:
        """Coefficients a_0..a_k given the current step and previous steps of the segment.

        ``dts[0]`` is the current step, ``dts[1]`` the previous one (if any, within
        the same smooth stretch of the load); the formula falls back to backward
        Euler when there is no usable history.
        """
        h = dts[0]
        if self.order == 1 or len(dts) < 2:
            return np.array([1.0 / h, -1.0 / h])
        w = h / dts[1]
        a0 = (1 + 2 * w) / ((1 + w) * h)
        a1 = -(1 + w) / h
        a2 = w * w / ((1 + w) * h)
        return np.array([a0, a1, a2])


INTEGRATORS = {
    "backward_euler": Integrator("backward_euler", 1),
    "bdf2": Integrator("bdf2", 2),
}
