"""One range checker for every bounded number: configuration keys, material parameters, rig
components and the analytical solutions' inputs."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Range:
    """An interval of allowed values; ``None`` ends are unbounded (and open).

    ``Range(0, None, lo_open=True)`` is (0, inf), ``Range(-1, 0.5, True, True)`` is (-1, 0.5).
    Non-finite values are never inside.
    """

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            return False
        return not (self.hi is not None and (value >= self.hi if self.hi_open else value > self.hi))

    @property
    def bounded(self) -> bool:
        return self.lo is not None or self.hi is not None

    def interval(self) -> str:
        """``(0, inf)``, ``[0, 1]``, ``(-inf, inf)``."""
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        lb = "(" if (self.lo_open or self.lo is None) else "["
        rb = ")" if (self.hi_open or self.hi is None) else "]"
        return f"{lb}{lo}, {hi}{rb}"

    def check(self, name: str, value: float) -> float:
        """``value`` as a float if it lies in the range, else a ValueError naming ``name``."""
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name} = {value!r} is not a number") from None
        if v not in self:
            raise ValueError(f"{name} = {value!r} is outside the allowed range {self.interval()}")
        return v


ANY = Range()
FINITE = Range()
POSITIVE = Range(0.0, None, lo_open=True)
NON_NEGATIVE = Range(0.0, None)
FRACTION = Range(0.0, 1.0, lo_open=True, hi_open=True)
POISSON = Range(-1.0, 0.5, lo_open=True, hi_open=True)


# Bounds of ours that the command line and the study file share (vlab calibrate's --starts and
# --map, the study file's calibration.starts and calibration.chi2_map): here, where the CLI can
# import them without loading a workflow.
STARTS = Range(1, 16)  # multi-start: initial guesses
CHI2_MAP = Range(2, 25)  # the chi-square map's N x N grid (0: none): N^2 forward solves
