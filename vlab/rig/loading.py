"""Main-load force histories on the indenter.

Conventions
-----------
Every history here is the *main-load increment* dF(t) >= 0 in N acting on the indenter, on top of
the preload (indenter weight 0.25 N, plus 1 N with a meniscus; 001 §2.4, Table 2), which is not
part of it.  t = 0 s is the start of the main load; dF(t) = 0 for t < 0 and dF is held at its final
value after the last breakpoint.

Three models:

* :func:`ramp` -- the idealised linear ramp of the DIANA deck (001 App. F: +1.5 N over 1.72 s);
* :class:`BalanceArm` -- the rig itself (001 §2.2, §2.4, Fig. 5 and 7): sand streams from a funnel
  onto the tray of a balance arm; the load rises nearly linearly and "the impulse of the falling
  sand gives an extra load at the end of load appliance" (the spike at T2 = 1.72 s);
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

DOCUMENT_LEVELS_N = (0.75, 1.5, 2.25)  # main-load levels tested (001 §2.4, 000 §4.1.3)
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

    def __post_init__(self) -> None:
        b = np.asarray(self.breakpoints, float)
        if b.size == 0 or not np.all(np.isfinite(b)) or np.any(np.diff(b) <= 0) or b[0] < 0:
            raise ValueError(
                f"ForceHistory.breakpoints must be finite, >= 0 and strictly increasing, "
                f"got {self.breakpoints}"
            )

    def __call__(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """dF(t) in N; vectorised (a scalar in gives a float out)."""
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
            "breakpoints_s": list(self.breakpoints),
        }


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


@dataclass(frozen=True)
class BalanceArm:
    """Sand streamed from a funnel onto the tray of a balance arm (001 §2.2, §2.4, Fig. 5, 7).

    Physics (quasi-static arm: its inertia and elasticity, and the indenter travel, are neglected):
    the tray sits at ``lever_ratio`` times the distance of the loading rod from the pivot, so a
    force on the tray acts ``lever_ratio`` times on the indenter.  Sand leaves the funnel at a mass
    flow q(t) and, after falling the height h (fall time sqrt(2h/g)), lands with the speed
    v = sqrt(2 g h) and comes to rest on the tray (no bounce).  The tray then carries the weight of
    the sand on it plus the momentum flux of the landing stream::

        dF(t) = lever_ratio * [g m(t) + v w(t)],   m(t) = integral_0^t w,

    w(t) being the landing flow: the funnel flow delayed by the fall time.  t = 0 is the landing of
    the first sand (the start of the main load), so the funnel opens at t = -sqrt(2h/g).  The
    funnel flow is taken constant while it runs (granular discharge from an orifice does not
    depend on the head, Beverloo's law) and rises from 0 to its steady rate over ``open_s`` and
    falls back over ``close_s`` with smoothstep ramps S(x) = 3x^2 - 2x^3 (C1; each ramp passes
    half the mass a full-rate flow would in that time).  Landing flow::

        w(t) = q0 [S(t / open_s) - S((t - t_close) / close_s)],   t_close = stream_s - close_s.

    Consequences: during the steady stream dF rises exactly linearly with slope
    lever_ratio g q0, offset above the weight by the momentum term lever_ratio q0 v
    (:attr:`momentum_force_N`); when the stream ends that term disappears, so dF peaks at the end
    of the stream and falls to the final weight ``level_N`` when the last sand has landed, at
    ``stream_s`` -- the documents' extra load at the end of the load application (spike at
    T2 = 1.72 s).  With the defaults the momentum term is v / (g (stream_s - (open_s+close_s)/2))
    = 4.7 % of the level and, because the stream tails off over ``close_s``, the peak overshoots
    the final value by 3.3 %.

    Parameters (defaults: the documents' middle level, +1.5 N with the spike at 1.72 s):

    * ``level_N`` -- final increment lever_ratio g M (> 0); the sand mass M follows from it.
      The documents' levels are :data:`DOCUMENT_LEVELS_N` = 0.75, 1.5, 2.25 N.
    * ``stream_s`` -- from the first landing to the last (the end of the spike), 1.72 s.
    * ``lever_ratio`` -- 2.0, assumed: the documents do not give the arm's proportions (they only
      say the force transducer that measured the curves sat "halfway along the arm", 001 §2.4).
    * ``fall_height_mm`` -- 30 mm, NOT given in the documents (nor is the spike's size: Fig. 7 is
      not preserved); with it the momentum term is 4.7 % of the level.  0 removes the spike.
    * ``open_s``, ``close_s`` -- 0.05 s each, assumed (a funnel gate operated by hand).
    * ``counterweight_imbalance_N`` -- residual force of the counterweighted, unloaded arm at the
      indenter, 0 by default.  It is constant, so it ADDS TO THE PRELOAD and is not part of dF; it
      is returned separately as :attr:`preload_offset_N` (the indenter then carries
      preload + preload_offset_N + dF(t)).
    * ``g_m_s2`` -- 9.81 m/s^2.
    """

    level_N: float = 1.5
    stream_s: float = 1.72
    lever_ratio: float = 2.0
    fall_height_mm: float = 30.0
    open_s: float = 0.05
    close_s: float = 0.05
    counterweight_imbalance_N: float = 0.0
    g_m_s2: float = 9.81

    def __post_init__(self) -> None:
        for name in ("level_N", "stream_s", "lever_ratio", "open_s", "close_s", "g_m_s2"):
            POSITIVE.check(f"BalanceArm.{name}", getattr(self, name))
        NON_NEGATIVE.check("BalanceArm.fall_height_mm", self.fall_height_mm)
        FINITE.check("BalanceArm.counterweight_imbalance_N", self.counterweight_imbalance_N)
        if self.open_s + self.close_s >= self.stream_s:
            raise ValueError(
                f"BalanceArm.open_s + close_s must be < stream_s = {self.stream_s} s, "
                f"got {self.open_s} + {self.close_s} s"
            )

    # derived quantities (SI inside: kg, m, s)
    @property
    def sand_mass_kg(self) -> float:
        """Total sand mass M = level_N / (lever_ratio g)."""
        return self.level_N / (self.lever_ratio * self.g_m_s2)

    @property
    def flow_kg_s(self) -> float:
        """Steady mass flow q0 = M / (stream_s - (open_s + close_s) / 2)."""
        return self.sand_mass_kg / (self.stream_s - 0.5 * (self.open_s + self.close_s))

    @property
    def landing_speed_m_s(self) -> float:
        """v = sqrt(2 g h)."""
        return math.sqrt(2.0 * self.g_m_s2 * self.fall_height_mm * 1e-3)

    @property
    def fall_time_s(self) -> float:
        """sqrt(2 h / g): the funnel opens this long before t = 0 and closes this long before stream_s."""
        return math.sqrt(2.0 * self.fall_height_mm * 1e-3 / self.g_m_s2)

    @property
    def momentum_force_N(self) -> float:
        """The momentum-flux term at the indenter during the steady stream, lever_ratio q0 v."""
        return self.lever_ratio * self.flow_kg_s * self.landing_speed_m_s

    @property
    def preload_offset_N(self) -> float:
        """Constant residual force of the counterweighted arm at the indenter (adds to the preload)."""
        return self.counterweight_imbalance_N

    @property
    def t_close_s(self) -> float:
        """Time at which the landing flow starts to fall (the funnel closing, seen at the tray)."""
        return self.stream_s - self.close_s

    def landing_flow_kg_s(self, t_s: np.ndarray) -> np.ndarray:
        """w(t), the mass flow landing on the tray."""
        t = np.asarray(t_s, dtype=float)
        return self.flow_kg_s * (
            _smoothstep(t / self.open_s) - _smoothstep((t - self.t_close_s) / self.close_s)
        )

    def sand_on_tray_kg(self, t_s: np.ndarray) -> np.ndarray:
        """m(t), the sand mass resting on the tray (integral of w)."""
        t = np.asarray(t_s, dtype=float)
        return self.flow_kg_s * (
            self.open_s * _smoothstep_integral(t / self.open_s)
            - self.close_s * _smoothstep_integral((t - self.t_close_s) / self.close_s)
        )

    def force_N(self, t_s: np.ndarray) -> np.ndarray:
        """dF(t) = lever_ratio [g m(t) + v w(t)] (no clamping; use :meth:`history` for the hold)."""
        return self.lever_ratio * (
            self.g_m_s2 * self.sand_on_tray_kg(t_s) + self.landing_speed_m_s * self.landing_flow_kg_s(t_s)
        )

    def _peak_time_s(self) -> float:
        """The maximum of dF: inside the closing ramp, where g w + v dw/dt = 0.

        With s = (t - t_close) / close_s and gc = g close_s this is (s - 1)(2 gc s^2 + (6v - gc) s - gc)
        = 0; the root in (0, 1] of the quadratic is taken in its cancellation-free form (s = 1 for
        v = 0: no spike, the maximum is the final value).
        """
        gc, v = self.g_m_s2 * self.close_s, self.landing_speed_m_s
        b = 6.0 * v - gc
        s = 2.0 * gc / (b + math.sqrt(b * b + 8.0 * gc * gc))
        return self.t_close_s + s * self.close_s

    def history(self) -> ForceHistory:
        """The main-load increment; breakpoints: first landing, steady flow, closing, last landing."""
        t_peak = self._peak_time_s()
        peak = max(float(self.force_N(t_peak)), self.level_N)
        names = (
            "level_N",
            "stream_s",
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
            breakpoints=(0.0, self.open_s, self.t_close_s, self.stream_s),
            final_N=self.level_N,
            peak_N=peak,
            t_peak_s=t_peak,
            parameters=params,
            profile=self.force_N,
        )

    def scattered(self, rng: np.random.Generator, flow_cv: float = 0.03, mass_cv: float = 0.01) -> BalanceArm:
        """A repeat of the test: this arm with the sand flow and the sand mass perturbed.

        The flow rate q0 and the mass M are multiplied by 1 + flow_cv z1 and 1 + mass_cv z2
        (z1, z2 standard normal, drawn from ``rng`` in that order, so a seeded generator reproduces
        the repeat).  The level scales with the mass; the stream time minus its ramps,
        M / q0, scales with mass / flow; the ramps and everything else are kept.  The documents'
        repeats agreed within 10 % of their mean (001 §2.5); the default coefficients of variation
        (1 % weighed sand, 3 % funnel flow) are assumptions.  Both must lie in [0, 0.2] (a
        non-positive factor would then need a 5-sigma draw).
        """
        for name, cv in (("flow_cv", flow_cv), ("mass_cv", mass_cv)):
            if not (math.isfinite(cv) and 0.0 <= cv <= 0.2):
                raise ValueError(f"BalanceArm.scattered: {name} must be in [0, 0.2], got {cv!r}")
        z_flow, z_mass = rng.standard_normal(2)
        flow_factor, mass_factor = 1.0 + flow_cv * z_flow, 1.0 + mass_cv * z_mass
        ramps = 0.5 * (self.open_s + self.close_s)
        return replace(
            self,
            level_N=self.level_N * mass_factor,
            stream_s=ramps + (self.stream_s - ramps) * mass_factor / flow_factor,
        )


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
