"""Time-step schedules and output times.

The step matrix depends on the step only through c = 1 / a0, so steps of equal size (and equal
size ratio) reuse one factorisation.  Schedules are therefore built from blocks of equal steps
whose size doubles from block to block after every load change, as a consolidation code steps
through log time.  :func:`schedule_for` turns a scene's ``[solver]`` settings into a schedule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vlab.core.errors import ConfigError
from vlab.physics.loads import PiecewiseLinear

# step-control constants
GROWTH = 2.0  # step size ratio between consecutive blocks
RAMP_MIN_STEPS = 16  # a ramp segment is never crossed in fewer steps


def step_key(c: float) -> float:
    """Cache key of a step coefficient: c to 10 significant digits (step sizes recomputed
    from times differ in the last bits)."""
    return float(f"{c:.10e}")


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


def segment_steps(
    length: float, dt_first: float, steps_per_level: int, dt_max: float | None = None, min_steps: int = 1
) -> np.ndarray:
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


def build_schedule(
    breakpoints: list[float],
    jumps: list[float],
    t_end: float,
    dt_first: float,
    steps_per_level: int,
    ramp_segments: set[int] | None = None,
    ramp_min_steps: int = RAMP_MIN_STEPS,
    dt_max: float | None = None,
    substeps: int = 1,
    forced: list[float] | None = None,
    t_start: float = 0.0,
) -> Schedule:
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


def output_times(
    breakpoints: list[float], t_end: float, n_times: int, first: float, t_start: float = 0.0
) -> np.ndarray:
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


# ----------------------------------------------------------------------------- from a scene's settings

# default steps per doubling of the step size, per integrator (same accuracy, about 0.3 %)
STEPS_PER_LEVEL = {"bdf2": 8, "backward_euler": 128}


def steps_per_level(solver_cfg: dict) -> int:
    spl = solver_cfg.get("steps_per_level")
    return int(spl) if spl else STEPS_PER_LEVEL[solver_cfg["time_integration"]]


def load_segments(
    histories: list[PiecewiseLinear], t_end: float, t_start: float = 0.0
) -> tuple[list[float], list[float], set[int]]:
    """The load breakpoints, the jumps and the indices of the segments over which a load changes."""
    bps = sorted({b for h in histories for b in h.breakpoints()})
    jumps = sorted({j for h in histories for j in h.jumps()})
    ramp_segments = set()
    pts = sorted({t for t in bps if t_start <= t <= t_end} | {t_start, t_end})
    for i, (a, b) in enumerate(zip(pts[:-1], pts[1:])):
        if any(abs(h(b, left=True) - h(a)) > 1e-15 for h in histories):
            ramp_segments.add(i)
    return bps, jumps, ramp_segments


def make_schedule(
    histories: list[PiecewiseLinear],
    t_end: float,
    t_char: float,
    solver_cfg: dict,
    default_first_rel: float,
    min_first_s: float = 0.0,
    forced: list[float] | None = None,
    t_start: float = 0.0,
    source: str = "",
) -> Schedule:
    """Steps restarting their growth at every load breakpoint; ramps get a minimum step count."""
    bps, jumps, ramp_segments = load_segments(histories, t_end, t_start)
    explicit = solver_cfg.get("step_times_s")
    if explicit:
        try:
            return explicit_schedule(explicit, bps, jumps, t_start, t_end)
        except ConfigError as exc:
            raise ConfigError(source, exc.key, exc.message) from None
    rel = solver_cfg.get("first_step_rel") or default_first_rel
    dt_first = max(rel * t_char, min_first_s)
    return build_schedule(
        bps,
        jumps,
        t_end,
        dt_first,
        steps_per_level(solver_cfg),
        dt_max=largest_step(solver_cfg, t_char, t_end - t_start),
        ramp_segments=ramp_segments,
        substeps=2 ** solver_cfg["time_refine"],
        forced=forced,
        t_start=t_start,
    )


def count_steps(
    histories: list[PiecewiseLinear],
    t_end: float,
    t_char: float,
    solver_cfg: dict,
    default_first_rel: float,
    **kwargs,
) -> int:
    """``make_schedule(...).n_steps`` without making the refined steps: every step of the
    unrefined schedule is split into 2^time_refine (:func:`build_schedule`'s ``substeps``; an
    explicit schedule is not split).  For the budget check before a run, which built the steps it
    counted: 5e7 of them took 28 s and 0.4 GB before the run was refused."""
    explicit = bool(solver_cfg.get("step_times_s"))
    base = make_schedule(
        histories, t_end, t_char, {**solver_cfg, "time_refine": 0}, default_first_rel, **kwargs
    )
    return base.n_steps * (1 if explicit else 2 ** solver_cfg["time_refine"])


MIN_STEPS_PER_RUN = 200  # the step cap never forces more steps than this over the run


def largest_step(solver_cfg: dict, t_char: float, run_s: float) -> float:
    """dt_max_rel of the characteristic time, but never so small that a run far longer than it
    (a very permeable specimen held long: at equilibrium almost at once) needs millions of steps."""
    return max(solver_cfg.get("dt_max_rel", 0.05) * t_char, run_s / MIN_STEPS_PER_RUN)


def explicit_schedule(
    times: list[float], breakpoints: list[float], jumps: list[float], t_start: float, t_end: float
) -> Schedule:
    """A schedule from the user's step end times; load breakpoints are added as step times
    (the integrator restarts its history there)."""
    t = np.asarray(times, float)
    if np.any(np.diff(t) <= 0) or abs(t[-1] - t_end) > 1e-9 * max(1.0, t_end) or t[0] <= t_start:
        raise ConfigError(
            "",
            "solver.step_times_s",
            f"step times must increase from after {t_start:g} s and end at the end of the run, {t_end:g} s",
        )
    pts = sorted({t_start, *t.tolist(), *(b for b in breakpoints if t_start < b < t_end)})
    bset = set(breakpoints)
    restart = [k == 0 or pts[k] in bset for k in range(len(pts) - 1)]
    return Schedule(np.array(pts), np.array(restart, dtype=bool), tuple(sorted(set(jumps))))


def adaptive_control(
    solver_cfg: dict, t_char: float, default_first_rel: float, run_s: float, forced: list[float] | None = None
):
    """The local error step control asked for by ``solver.local_tolerance`` (None if not)."""
    tol = solver_cfg.get("local_tolerance")
    if tol is None:
        return None
    from vlab.solve.adaptive import AdaptiveStepping

    rel = solver_cfg.get("first_step_rel") or default_first_rel
    return AdaptiveStepping(tol, rel * t_char, largest_step(solver_cfg, t_char, run_s), forced)


# ----------------------------------------------------------------------------- the time family of
# a run to a tolerance (vlab.solve.accuracy)


def family_schedule(
    histories: list,
    t_end: float,
    t_char: float,
    solver_cfg: dict,
    default_first_rel: float,
    spl: int,
    r: int,
    forced: list[float] | None = None,
    t_start: float = 0.0,
) -> Schedule:
    """The member r of the time family: the base schedule (one step per doubling; first step,
    largest step and ramp steps those of the scene's schedule with 2^k = 2^floor(log2 spl) steps
    per doubling, times 2^k) with every step split into 2^(r + k) parts."""
    base = base_offset(spl)
    if r + base < 0:
        raise ValueError(f"time level {r} is coarser than the family's base (at least {-base})")
    bps, jumps, ramps = load_segments(histories, t_end, t_start)
    rel = solver_cfg.get("first_step_rel") or default_first_rel
    f = 2**base
    return build_schedule(
        bps,
        jumps,
        t_end,
        f * rel * t_char,
        1,
        ramp_segments=ramps,
        ramp_min_steps=max(1, RAMP_MIN_STEPS // f),
        dt_max=f * largest_step(solver_cfg, t_char, t_end - t_start),
        substeps=2 ** (r + base),
        forced=forced,
        t_start=t_start,
    )


def base_offset(spl: int) -> int:
    """log2 of the steps per doubling (rounded down): the time level of the base schedule is minus it."""
    return max(0, int(math.floor(math.log2(max(1, spl)) + 1e-9)))
