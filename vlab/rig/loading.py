"""Main-load force histories on the indenter.

Conventions
-----------
Every history here is the *main-load increment* dF(t) >= 0 in N acting on the indenter, on top of
the preload (indenter weight 0.25 N, plus 1 N with a meniscus; 001 §2.4, Table 2), which is not
part of it.  t = 0 s is the start of the main load; dF(t) = 0 for t < 0 and dF is held at its final
value after the last breakpoint.

Three models:

* :func:`ramp` -- the idealised linear ramp of the DIANA deck (001 App. F: +1.5 N over 1.72 s);
* :class:`BalanceArm` -- the rig itself (001 §2.2, §2.4, Fig. 5 and 7; 000 §4.1.2): sand streams
  at a constant rate from a funnel onto the tray of a balance arm, so the stream time follows
  from the level (0.86, 1.72, 2.58 s at 0.75, 1.5, 2.25 N); the load rises linearly and "the
  impulse of the falling sand gives an extra load at the end of load appliance" (the peak at the
  end of the stream, T2 = 1.72 s at 1.5 N);
* :func:`from_csv` -- a measured force-time record (the documents measured the curves with a force
  transducer halfway along the arm before the tests, 001 §2.4; no trace survives).

All three return a :class:`ForceHistory`.  Its ``breakpoints`` are the few times where the character
of the history changes (a time-stepping code restarts its step growth there); the smooth shape in
between is evaluated by calling the history.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

import numpy as np

from vlab.core.errors import LoadFileError
from vlab.core.ranges import FINITE, NON_NEGATIVE, POSITIVE
from vlab.io.config import MAX_CSV_BYTES, display_path, read_text_file

DOCUMENT_LEVELS_N = (0.75, 1.5, 2.25)  # main-load levels tested (001 App. A)
DOCUMENT_COMPARISON_TIMES_S = {"T1": 0.8, "T2": 1.72, "T3": 2.5, "T4": 3.5, "T5": 5.0}  # 001 Fig. 12, 1.5 N
NEGATIVE_FORCE_TOL_N = 1e-9  # a measured increment down to -this is read as 0


# ----------------------------------------------------------------------------- the history object


@dataclass(frozen=True)
class ForceHistory:
    """A main-load increment dF(t) in N (see the module docstring for the conventions).

    ``profile`` evaluates the shape on an array of times in [0, breakpoints[-1]); the object adds
    dF = 0 for t < 0 and dF = ``final_N`` for t >= ``breakpoints[-1]``.  ``parameters`` are the
    model's inputs and derived quantities, reported by :meth:`describe`.
    """

    kind: str
    breakpoints: tuple[float, ...]
    final_N: float
    peak_N: float
    t_peak_s: float
    parameters: tuple[tuple[str, float | int | str], ...]
    profile: Callable[[np.ndarray], np.ndarray] = field(repr=False, compare=False)
    step_end_s: float | None = None  # the end of the load step (T2): the ramp's end, the stream's end

    def __post_init__(self) -> None:
        b = np.asarray(self.breakpoints, float)
        if b.size == 0 or not np.all(np.isfinite(b)) or np.any(np.diff(b) <= 0) or b[0] < 0:
            raise ValueError(
                f"ForceHistory.breakpoints must be finite, >= 0 and strictly increasing, "
                f"got {self.breakpoints}"
            )

    def __call__(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """dF(t) in N; vectorised (a scalar in gives a float out: the profile evaluated on a
        one-element array, as the scalar's 0-d array was)."""
        if np.ndim(t_s) == 0:  # the solver and the probes ask one time at a time
            t = float(t_s)
            if 0.0 <= t < self.breakpoints[-1]:
                return float(self.profile(np.array([t]))[0])
            return float(self.final_N) if t >= self.breakpoints[-1] else 0.0
        t = np.asarray(t_s, dtype=float)
        inside = (t >= 0.0) & (t < self.breakpoints[-1])
        f = np.where(t >= self.breakpoints[-1], self.final_N, 0.0)
        if np.any(inside):
            f[inside] = self.profile(t[inside])
        return float(f) if t.ndim == 0 else f

    def describe(self) -> dict[str, float | int | str | list[float]]:
        """A flat, JSON-friendly record of the history for a run record."""
        return {
            "kind": self.kind,
            **dict(self.parameters),
            "final_N": self.final_N,
            "peak_N": self.peak_N,
            "t_peak_s": self.t_peak_s,
            "step_end_s": self.end_of_step_s,
            "breakpoints_s": list(self.breakpoints),
        }

    @property
    def end_of_step_s(self) -> float:
        """The end of the load step: given by the model, else the time of the maximum."""
        return self.t_peak_s if self.step_end_s is None else self.step_end_s


def comparison_times(step_end_s: float = 1.72) -> dict[str, float]:
    """T1-T5 for a load step that ends at ``step_end_s`` (vlab's reading at other levels).

    The documents define T1-T5 = 0.8, 1.72, 2.5, 3.5, 5 s for the 1.5 N step only (001 Fig. 12;
    000 §4.2.1: "T2 is defined at the end of the load step"); they compared no other level at
    fixed times (001 §2.5: only the middle load is compared).  vlab reads them in the step's
    frame: T2 at the end of the step, T1 at the same fraction of the rise (0.8 / 1.72), T3-T5 the
    same delays after its end (0.78, 1.78, 3.28 s).  At 1.5 N (step end 1.72 s) these are the
    documents' times; at 0.75 N (0.86 s) 0.4, 0.86, 1.64, 2.64, 4.14 s; at 2.25 N (2.58 s) 1.2,
    2.58, 3.36, 4.36, 5.86 s.  Fixed clock times would put T2 (1.72 s) on the decay at 0.75 N and
    inside the rise at 2.25 N, so no T would be "the end of the load step" there.  An assumption
    of ours, not the documents'.
    """
    end = POSITIVE.check("comparison_times.step_end_s", step_end_s)
    ref = DOCUMENT_COMPARISON_TIMES_S
    out = {"T1": ref["T1"] / ref["T2"] * end, "T2": end}
    out.update({k: end + (t - ref["T2"]) for k, t in ref.items() if k not in ("T1", "T2")})
    return out


# ----------------------------------------------------------------------------- a) linear ramp


def _ramp_profile(level_N: float, ramp_s: float, t: np.ndarray) -> np.ndarray:
    return level_N * t / ramp_s


def ramp(level_N: float, ramp_s: float) -> ForceHistory:
    """Linear ramp from 0 to ``level_N`` over ``ramp_s``, then held (the DIANA load, 001 App. F)."""
    level = POSITIVE.check("ramp.level_N", level_N)
    duration = POSITIVE.check("ramp.ramp_s", ramp_s)
    return ForceHistory(
        kind="ramp",
        breakpoints=(0.0, duration),
        final_N=level,
        peak_N=level,
        t_peak_s=duration,
        parameters=(("level_N", level), ("ramp_s", duration)),
        profile=partial(_ramp_profile, level, duration),
        step_end_s=duration,
    )


# ----------------------------------------------------------------------------- b) the balance arm


def _smoothstep(x: np.ndarray) -> np.ndarray:
    """S(x) = 3x^2 - 2x^3 on [0, 1], 0 below, 1 above (C1 ramp with S' = 0 at both ends)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _smoothstep_integral(x: np.ndarray) -> np.ndarray:
    """Integral of S from 0 to x: x^3 - x^4/2 on [0, 1], 0 below, x - 1/2 above."""
    xc = np.clip(x, 0.0, 1.0)
    return xc**3 * (1.0 - 0.5 * xc) + np.maximum(x - 1.0, 0.0)


REFERENCE_LEVEL_N = 1.5  # the documents' middle level, the one their figures and models show (001 §2.5)
REFERENCE_STREAM_S = 1.72  # its load step: "t = 0 to 1.72 s" (001 §2.5.1, §3.1)
REFERENCE_FLOW_N_S = REFERENCE_LEVEL_N / REFERENCE_STREAM_S  # sand flow as a weight rate at the indenter


@dataclass(frozen=True)
class BalanceArm:
    """Sand streamed from a funnel onto the tray of a balance arm (001 §2.2, §2.4, Fig. 5, 7).

    Physics (quasi-static arm: its inertia and elasticity, and the indenter travel, are neglected):
    the tray sits at ``lever_ratio`` times the distance of the loading rod from the pivot, so a
    force on the tray acts ``lever_ratio`` times on the indenter.  Sand leaves the funnel at a
    constant mass flow q0 (000 §4.1.2: "letting sand flow at a constant rate"; granular discharge
    from an orifice does not depend on the head, Beverloo's law), falls the height h (fall time
    sqrt(2h/g)), lands with the speed v = sqrt(2 g h) and comes to rest on the tray (no bounce).
    The tray then carries the weight of the sand on it plus the momentum flux of the landing
    stream::

        dF(t) = lever_ratio * [g m(t) + v w(t)],   m(t) = integral_0^t w,

    w(t) being the landing flow: the funnel flow delayed by the fall time.  t = 0 is the landing of
    the first sand (the start of the main load), so the funnel gate opens at t = -sqrt(2h/g).  The
    landing flow rises from 0 to q0 over ``open_s`` and, once the gate closes, falls back to 0
    over ``close_s`` (smoothstep ramps S(x) = 3x^2 - 2x^3, C1; each ramp passes half the mass a
    full-rate flow would in that time)::

        w(t) = q0 [S(t / open_s) - S((t - stream_s) / close_s)].

    **Constant flow, so the stream time follows from the level.**  The flow is a property of the
    funnel, the same at every level; a higher level takes longer to pour (001 App. A explains the
    flatter 2.25 N response by outflow during the longer rise).  ``flow_N_s`` is the flow as the
    rate of rise of the weight at the indenter, lever_ratio g q0; its default is the documents'
    1.5 N step, 1.5 N in 1.72 s.  The stream lasts ``stream_s = level_N / flow_N_s +
    (open_s - close_s) / 2`` from the first landing to the closing of the gate seen at the tray
    (0.86, 1.72, 2.58 s at 0.75, 1.5, 2.25 N with the default equal ramps).

    **The impulse at the end of the stream.**  While sand lands, the tray carries, besides the
    sand's weight, the momentum flux q0 v of the stream (:attr:`momentum_force_N` at the
    indenter, lever_ratio q0 v): during the steady stream dF rises exactly linearly with slope
    ``flow_N_s``, offset above the weight by that term.  The offset lasts as long as sand lands:
    the gate closes at ``stream_s - sqrt(2h/g)``, the sand already in the air keeps landing for
    one fall time, and the landing flow stops over the gate's closing time ``close_s``.  So the
    load is highest at the end of the stream, ``stream_s`` (to within the closing ramp: the peak
    is where g w + v dw/dt = 0, a few ms after ``stream_s``), and then falls by the momentum term
    to the final weight ``level_N`` over ``close_s``: the documents' "extra load at the end of
    load appliance" and "sudden peak ... at t = 1.72 s" (001 §2.4, §2.5.1), and the maximum
    pressure at the end of the load step that they calibrated on (000 §4.2.2).  The momentum term
    is the same force at every level (the flow is), v / (g stream_s) = 4.5 % of 1.5 N with the
    defaults.

    Parameters (defaults: the documents' middle level, +1.5 N, its stream ending at 1.72 s):

    * ``level_N`` -- final increment lever_ratio g M (> 0); the sand mass M follows from it.
      The documents' levels are :data:`DOCUMENT_LEVELS_N` = 0.75, 1.5, 2.25 N.
    * ``flow_N_s`` -- the sand flow as a weight rate at the indenter, 1.5 / 1.72 N/s.
    * ``lever_ratio`` -- 2.0, assumed: the documents do not give the arm's proportions (they only
      say the force transducer that measured the curves sat "halfway along the arm", 001 §2.4).
    * ``fall_height_mm`` -- 30 mm, NOT given in the documents (nor is the spike's size: Fig. 7 is
      not preserved).  0 removes the impulse.
    * ``open_s``, ``close_s`` -- 0.05 s each, assumed (a funnel gate operated by hand).
    * ``counterweight_imbalance_N`` -- residual force of the counterweighted, unloaded arm at the
      indenter, 0 by default.  It is constant, so it ADDS TO THE PRELOAD and is not part of dF; it
      is returned separately as :attr:`preload_offset_N` (the indenter then carries
      preload + preload_offset_N + dF(t)).
    * ``g_m_s2`` -- 9.81 m/s^2.
    """

    level_N: float = REFERENCE_LEVEL_N
    flow_N_s: float = REFERENCE_FLOW_N_S
    lever_ratio: float = 2.0
    fall_height_mm: float = 30.0
    open_s: float = 0.05
    close_s: float = 0.05
    counterweight_imbalance_N: float = 0.0
    g_m_s2: float = 9.81

    def __post_init__(self) -> None:
        for name in ("level_N", "flow_N_s", "lever_ratio", "open_s", "close_s", "g_m_s2"):
            POSITIVE.check(f"BalanceArm.{name}", getattr(self, name))
        NON_NEGATIVE.check("BalanceArm.fall_height_mm", self.fall_height_mm)
        FINITE.check("BalanceArm.counterweight_imbalance_N", self.counterweight_imbalance_N)
        if self.open_s >= self.stream_s:
            raise ValueError(
                f"BalanceArm.open_s must be < the stream time level_N / flow_N_s + (open_s - close_s) / 2"
                f" = {self.stream_s:g} s, got {self.open_s} s"
            )

    # derived quantities (SI inside: kg, m, s)
    @property
    def stream_s(self) -> float:
        """First landing to the gate's closing seen at the tray: level / flow + (open - close) / 2."""
        return self.level_N / self.flow_N_s + 0.5 * (self.open_s - self.close_s)

    @property
    def last_landing_s(self) -> float:
        """When the last sand has landed and the force has its final value: stream_s + close_s."""
        return self.stream_s + self.close_s

    @property
    def sand_mass_kg(self) -> float:
        """Total sand mass M = level_N / (lever_ratio g)."""
        return self.level_N / (self.lever_ratio * self.g_m_s2)

    @property
    def flow_kg_s(self) -> float:
        """Steady mass flow q0 = flow_N_s / (lever_ratio g)."""
        return self.flow_N_s / (self.lever_ratio * self.g_m_s2)

    @property
    def landing_speed_m_s(self) -> float:
        """v = sqrt(2 g h)."""
        return math.sqrt(2.0 * self.g_m_s2 * self.fall_height_mm * 1e-3)

    @property
    def fall_time_s(self) -> float:
        """sqrt(2 h / g): the gate opens this long before t = 0 and closes this long before stream_s."""
        return math.sqrt(2.0 * self.fall_height_mm * 1e-3 / self.g_m_s2)

    @property
    def momentum_force_N(self) -> float:
        """The momentum-flux term at the indenter during the steady stream, lever_ratio q0 v."""
        return self.lever_ratio * self.flow_kg_s * self.landing_speed_m_s

    @property
    def preload_offset_N(self) -> float:
        """Constant residual force of the counterweighted arm at the indenter (adds to the preload)."""
        return self.counterweight_imbalance_N

    def landing_flow_kg_s(self, t_s: np.ndarray) -> np.ndarray:
        """w(t), the mass flow landing on the tray."""
        t = np.asarray(t_s, dtype=float)
        return self.flow_kg_s * (
            _smoothstep(t / self.open_s) - _smoothstep((t - self.stream_s) / self.close_s)
        )

    def sand_on_tray_kg(self, t_s: np.ndarray) -> np.ndarray:
        """m(t), the sand mass resting on the tray (integral of w)."""
        t = np.asarray(t_s, dtype=float)
        return self.flow_kg_s * (
            self.open_s * _smoothstep_integral(t / self.open_s)
            - self.close_s * _smoothstep_integral((t - self.stream_s) / self.close_s)
        )

    def force_N(self, t_s: np.ndarray) -> np.ndarray:
        """dF(t) = lever_ratio [g m(t) + v w(t)] (no clamping; use :meth:`history` for the hold)."""
        return self.lever_ratio * (
            self.g_m_s2 * self.sand_on_tray_kg(t_s) + self.landing_speed_m_s * self.landing_flow_kg_s(t_s)
        )

    def _peak_time_s(self) -> float:
        """The maximum of dF: inside the closing ramp, where g w + v dw/dt = 0.

        With s = (t - stream_s) / close_s and gc = g close_s this is (s - 1)(2 gc s^2 + (6v - gc) s - gc)
        = 0; the root in (0, 1] of the quadratic is taken in its cancellation-free form (s = 1 for
        v = 0: no impulse, the maximum is the final value).
        """
        gc, v = self.g_m_s2 * self.close_s, self.landing_speed_m_s
        b = 6.0 * v - gc
        s = 2.0 * gc / (b + math.sqrt(b * b + 8.0 * gc * gc))
        return self.stream_s + s * self.close_s

    def history(self) -> ForceHistory:
        """The main-load increment; breakpoints: first landing, steady flow, stream end, last landing."""
        t_peak = self._peak_time_s()
        peak = max(float(self.force_N(t_peak)), self.level_N)
        names = (
            "level_N",
            "flow_N_s",
            "stream_s",
            "last_landing_s",
            "lever_ratio",
            "fall_height_mm",
            "open_s",
            "close_s",
            "g_m_s2",
            "sand_mass_kg",
            "flow_kg_s",
            "landing_speed_m_s",
            "fall_time_s",
            "momentum_force_N",
            "preload_offset_N",
        )
        params = tuple((name, float(getattr(self, name))) for name in names)
        return ForceHistory(
            kind="balance_arm",
            breakpoints=(0.0, self.open_s, self.stream_s, self.last_landing_s),
            final_N=self.level_N,
            peak_N=peak,
            t_peak_s=t_peak,
            parameters=params,
            profile=self.force_N,
            step_end_s=self.stream_s,
        )

    def scattered(self, rng: np.random.Generator, flow_cv: float = 0.03, mass_cv: float = 0.01) -> BalanceArm:
        """A repeat of the test: this arm with the sand flow rate and the sand mass perturbed.

        The flow rate and the mass M are multiplied by 1 + flow_cv z1 and 1 + mass_cv z2
        (z1, z2 standard normal, drawn from ``rng`` in that order, so a seeded generator reproduces
        the repeat).  The level scales with the mass, the slope of the rise with the flow, and the
        stream time follows from both (level / flow); the ramps and everything else are kept.  The
        documents' repeats agreed within 10 % of their mean (001 §2.5); the default coefficients
        of variation (1 % weighed sand, 3 % funnel flow) are assumptions.  Both must lie in
        [0, 0.2] (a non-positive factor would then need a 5-sigma draw).
        """
        for name, cv in (("flow_cv", flow_cv), ("mass_cv", mass_cv)):
            if not (math.isfinite(cv) and 0.0 <= cv <= 0.2):
                raise ValueError(f"BalanceArm.scattered: {name} must be in [0, 0.2], got {cv!r}")
        z_flow, z_mass = rng.standard_normal(2)
        flow_factor, mass_factor = 1.0 + flow_cv * z_flow, 1.0 + mass_cv * z_mass
        return replace(self, level_N=self.level_N * mass_factor, flow_N_s=self.flow_N_s * flow_factor)


# ----------------------------------------------------------------------------- c) measured record


def _interp_profile(t_knots: np.ndarray, f_knots: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.interp(t, t_knots, f_knots)


_COLUMN_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,40}$")


def _read_rows(path: Path) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """Header and (line number, fields) rows; '#' comment lines and blank lines skipped."""
    label = display_path(path)
    text = read_text_file(
        path, MAX_CSV_BYTES, "force history (CSV)", lambda p: LoadFileError(f"{label}: {p}")
    )
    rows = [
        (n, next(csv.reader([line])))
        for n, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not rows:
        raise LoadFileError(f"{path}: no header line (expected columns t_s, F_N)")
    (_, header), data = rows[0], rows[1:]
    return [h.strip() for h in header], data


def from_csv(path: str | Path) -> ForceHistory:
    """A measured main-load increment from a CSV file with columns ``t_s, F_N``.

    Lines starting with ``#`` are comments; other columns are ignored.  Rules (a violation raises
    :class:`LoadFileError` naming the file, line and column): at least 2 rows; finite numbers;
    t_s >= 0 and strictly increasing; F_N >= 0 (values down to -1e-9 N are read as 0).  The
    history is the piecewise-linear interpolant of the samples, held at the first sample's value
    between t = 0 and the first sample (so a record should start at or before t = 0 s with
    F_N = 0) and at the last value after it; breakpoints: first time, time of the maximum (its
    first occurrence), last time.
    """
    path = Path(path)
    header, data = _read_rows(path)
    missing = [c for c in ("t_s", "F_N") if c not in header]
    if missing:
        found = (
            f"found columns: {', '.join(header)}"
            if all(_COLUMN_NAME.match(h) for h in header)
            else "the first line that is not a comment is not a column header"
        )  # a file that is not a CSV: its content is not quoted
        raise LoadFileError(f"{path}: missing column {', '.join(missing)} ({found})")
    if len(data) < 2:
        raise LoadFileError(f"{path}: needs at least 2 data rows, found {len(data)}")
    cols = {c: header.index(c) for c in ("t_s", "F_N")}
    values = {c: np.empty(len(data)) for c in cols}
    for i, (line, fields) in enumerate(data):
        if len(fields) != len(header):
            raise LoadFileError(f"{path}: line {line}: {len(fields)} fields, the header has {len(header)}")
        for c, j in cols.items():
            try:
                x = float(fields[j])
            except ValueError:
                raise LoadFileError(f"{path}: line {line}, column {c}: not a number: {fields[j]!r}") from None
            if not math.isfinite(x):
                raise LoadFileError(f"{path}: line {line}, column {c}: not finite: {fields[j]!r}")
            values[c][i] = x
    t, f = values["t_s"], values["F_N"]
    lines = [line for line, _ in data]
    if t[0] < 0:
        raise LoadFileError(
            f"{path}: line {lines[0]}, column t_s: negative time {t[0]!r} (t = 0 is the "
            f"start of the main load)"
        )
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = bad[0] + 1
        raise LoadFileError(
            f"{path}: line {lines[i]}, column t_s: time not strictly increasing ({t[i]!r} after {t[i - 1]!r})"
        )
    bad = np.flatnonzero(f < -NEGATIVE_FORCE_TOL_N)
    if bad.size:
        i = bad[0]
        raise LoadFileError(
            f"{path}: line {lines[i]}, column F_N: negative force {f[i]!r} N (the main-load "
            f"increment must be >= 0)"
        )
    f = np.maximum(f, 0.0)
    t.setflags(write=False)
    f.setflags(write=False)
    i_max = int(np.argmax(f))
    return ForceHistory(
        kind="csv",
        breakpoints=tuple(sorted({float(t[0]), float(t[i_max]), float(t[-1])})),
        final_N=float(f[-1]),
        peak_N=float(f[i_max]),
        t_peak_s=float(t[i_max]),
        parameters=(("path", str(path)), ("n_samples", int(t.size))),
        profile=partial(_interp_profile, t, f),
    )


def to_csv(history: ForceHistory, path: str | Path, t_s: np.ndarray) -> Path:
    """Write ``history`` sampled at ``t_s`` as a ``t_s, F_N`` file that :func:`from_csv` reads back.

    The history's :meth:`~ForceHistory.describe` record goes into ``#`` comment lines; numbers are
    written with 17 significant digits (exact round trip of the samples).
    """
    path = Path(path)
    t = np.asarray(t_s, dtype=float)
    f = np.asarray(history(t), dtype=float)
    lines = [f"# {key} = {value}" for key, value in history.describe().items()]
    lines.append("t_s,F_N")
    lines += [f"{ti:.17g},{fi:.17g}" for ti, fi in zip(t, f)]
    path.write_text("\n".join(lines) + "\n")
    return path
