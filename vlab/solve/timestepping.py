"""Load histories, time-step schedules and the implicit integrators.

The semi-discrete biphasic system is

    K u - Q p = f(t)          (equilibrium)
    Q^T du/dt + H p = 0       (mass balance, Darcy flow)

A multistep formula du/dt ~ a0 u_{n+1} + a1 u_n + a2 u_{n-1} turns each step
into one linear solve with the symmetric matrix [[K, -Q], [-Q^T, -c H]],
c = 1 / a0.  The matrix depends on the step only through c, so steps of equal
size (and equal size ratio) reuse one factorisation.  Schedules are therefore
built from blocks of equal steps whose size doubles from block to block after
every load change, as a consolidation code steps through log time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# step-control constants
GROWTH = 2.0  # step size ratio between consecutive blocks
RAMP_MIN_STEPS = 16  # a ramp segment is never crossed in fewer steps


def step_key(c: float) -> float:
    """Cache key of a step coefficient: c to 10 significant digits (step sizes recomputed
    from times differ in the last bits)."""
    return float(f"{c:.10e}")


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


# ----------------------------------------------------------------------------- integrators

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


# ----------------------------------------------------------------------------- schedules

@dataclass(frozen=True)
class Schedule:
    """Step end times and, per step, whether it starts a new smooth segment."""

    times: np.ndarray  # t_0 < t_1 < ... (t_0 the start)
    restart: np.ndarray  # bool per step (len(times) - 1): history not usable across it
    jumps: tuple[float, ...]  # times with a load discontinuity (instantaneous solve)

    @property
    def n_steps(self) -> int:
        return self.times.size - 1

    @property
    def dts(self) -> np.ndarray:
        return np.diff(self.times)

    def distinct_dts(self) -> int:
        """Number of different step sizes (to 10 significant digits, as factorisations are cached)."""
        return len({step_key(d) for d in self.dts})


def segment_steps(length: float, dt_first: float, steps_per_level: int,
                  dt_max: float | None = None, min_steps: int = 1) -> np.ndarray:
    """Steps covering ``length``: blocks of ``steps_per_level`` equal steps doubling in size.

    The sequence starts at ``dt_first``, is capped at ``dt_max`` and then scaled
    so that it ends exactly at ``length`` (the block structure is kept).
    """
    if length <= 0:
        return np.zeros(0)
    cap = length / min_steps if dt_max is None else min(dt_max, length / min_steps)
    dt = min(dt_first, cap)
    steps: list[float] = []
    total = 0.0
    while total < length * (1 - 1e-12):
        for _ in range(steps_per_level):
            steps.append(dt)
            total += dt
            if total >= length * (1 - 1e-12):
                break
        dt = min(dt * GROWTH, cap)
    s = np.array(steps)
    return s * (length / s.sum())


def build_schedule(breakpoints: list[float], jumps: list[float], t_end: float,
                   dt_first: float, steps_per_level: int, ramp_segments: set[int] | None = None,
                   ramp_min_steps: int = RAMP_MIN_STEPS, dt_max: float | None = None,
                   substeps: int = 1, forced: list[float] | None = None,
                   t_start: float = 0.0) -> Schedule:
    """Schedule from ``t_start`` to ``t_end`` restarting the step growth at every breakpoint.

    ``ramp_segments`` lists the indices of segments over which the load changes
    (they get at least ``ramp_min_steps`` steps); ``forced`` adds breakpoints
    that steps must hit (must-points) without restarting the integrator history.
    ``substeps`` splits every step into that many equal parts (time refinement).
    """
    ramp_segments = ramp_segments or set()
    pts = sorted({t for t in breakpoints if t_start <= t <= t_end} | {t_start, t_end})
    forced = sorted(t for t in (forced or []) if t_start < t < t_end)
    times = [t_start]
    restart: list[bool] = []
    for iseg, (a, b) in enumerate(zip(pts[:-1], pts[1:])):
        mins = ramp_min_steps if iseg in ramp_segments else 1
        sub_pts = [a] + [t for t in forced if a < t < b] + [b]
        first = True
        # steps grow from the segment start; forced points only cut them
        steps = segment_steps(b - a, dt_first, steps_per_level, dt_max, mins)
        ends = a + np.cumsum(steps)
        ends[-1] = b
        cut = np.unique(np.concatenate([ends, sub_pts[1:-1]]))
        prev = a
        for t in cut:
            if t - prev <= 1e-12 * max(1.0, abs(t)):
                continue
            for k in range(1, substeps + 1):
                times.append(prev + (t - prev) * k / substeps)
                restart.append(first)
                first = False
            prev = t
    return Schedule(np.array(times), np.array(restart, dtype=bool), tuple(sorted(set(jumps))))


def output_times(breakpoints: list[float], t_end: float, n_times: int, first: float,
                 t_start: float = 0.0) -> np.ndarray:
    """``n_times`` output times, log-spaced after each breakpoint, always including the ends."""
    pts = sorted({t for t in breakpoints if t_start <= t <= t_end} | {t_start, t_end})
    segs = list(zip(pts[:-1], pts[1:]))
    lengths = np.array([b - a for a, b in segs])
    # share the points by the number of decades each segment spans from its first step
    dec = np.log10(np.maximum(lengths / max(first, 1e-300), 1.0)) + 1.0
    share = np.maximum(2, np.round((n_times - 1) * dec / dec.sum()).astype(int))
    out = [t_start]
    for (a, b), n in zip(segs, share):
        f = min(first, (b - a) / n)
        out.extend(a + np.geomspace(f, b - a, n))
    t = np.unique(np.asarray(out))
    return t
