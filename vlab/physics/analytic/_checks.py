"""Input checks of the analytical solutions that :mod:`vlab.core.ranges` does not cover: time
arrays, sample points, ramp times; and read-only result arrays."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

__all__ = ["FloatArray", "check_points", "check_ramp", "check_times", "readonly"]


def check_ramp(ramp_s: float, *, allow_step: bool) -> float:
    """The rise time of the load history (s): finite and >= 0; > 0 unless a step is allowed."""
    v = float(ramp_s)
    if not np.isfinite(v) or v < 0.0:
        raise ValueError(f"ramp_s must be a finite number >= 0, got {ramp_s!r}")
    if v == 0.0 and not allow_step:
        raise ValueError(
            "ramp_s must be > 0: a step in prescribed displacement gives an infinite stress at t = 0+"
        )
    return v


def check_times(t: ArrayLike) -> FloatArray:
    """Evaluation times (s) as a 1-D float array: finite and >= 0."""
    a = np.array(t, dtype=float, ndmin=1)
    if a.ndim != 1:
        raise ValueError(f"t must be a scalar or a 1-D array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("t must be finite")
    if np.any(a < 0.0):
        raise ValueError("t must be >= 0 (the load starts at t = 0)")
    return a


def check_points(name: str, x: ArrayLike, upper: float) -> FloatArray:
    """Sample positions (mm) as a 1-D float array, each in [0, upper]."""
    a = np.array(x, dtype=float, ndmin=1)
    if a.ndim != 1:
        raise ValueError(f"{name} must be a scalar or a 1-D array, got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0.0) or np.any(a > upper):
        raise ValueError(f"{name} must lie in [0, {upper:g}] mm")
    return a


def readonly(a: FloatArray) -> FloatArray:
    """``a``, made read-only (the solution containers are frozen, so are their arrays)."""
    a.flags.writeable = False
    return a
