"""Load histories: amplitudes a(t) that scale a model's loads and prescribed displacements."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PiecewiseLinear:
    """Amplitude a(t) through breakpoints; a repeated time is a jump (right-continuous)."""

    times: tuple[float, ...]
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        t = np.asarray(self.times, float)
        if t.size != len(self.values) or t.size == 0:
            raise ValueError("a load history needs as many values as times, at least one")
        if np.any(np.diff(t) < 0):
            raise ValueError("load history times must not decrease")

    def __call__(self, t: float, left: bool = False) -> float:
        """a(t+) (or a(t-) with ``left``); constant beyond the ends; a(t<first) = first value."""
        ts, vs = np.asarray(self.times), np.asarray(self.values)
        if left:
            i = np.searchsorted(ts, t, side="left")
        else:
            i = np.searchsorted(ts, t, side="right")
        if i == 0:
            return float(vs[0])
        if i >= ts.size:
            return float(vs[-1])
        t0, t1, v0, v1 = ts[i - 1], ts[i], vs[i - 1], vs[i]
        if t1 == t0:
            return float(v1)
        return float(v0 + (v1 - v0) * (t - t0) / (t1 - t0))

    def jumps(self) -> list[float]:
        ts, vs = self.times, self.values
        return [ts[i] for i in range(1, len(ts)) if ts[i] == ts[i - 1] and vs[i] != vs[i - 1]]

    def breakpoints(self) -> list[float]:
        return sorted(set(self.times))

    @classmethod
    def ramp_hold(cls, ramp_s: float, hold_s: float, t0: float = 0.0) -> PiecewiseLinear:
        """0 before t0, rising linearly to 1 over ``ramp_s`` (a jump if 0), then held."""
        end = t0 + ramp_s + hold_s
        return cls((t0, t0 + ramp_s, end), (0.0, 1.0, 1.0))
