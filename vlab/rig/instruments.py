"""The rig's instruments and acquisition: pressure gauges P1-P4, the LVDT and the ADC.

Each channel adds its error terms (per-run zero offset and drift, per-sample white noise and, on the
gauges, band-limited interference) to the physical value, the ADC quantises the voltage, and the
calibration converts it back.  Calibrations come from the documents (001 App. E, Table E1); the
error terms and the ADC are vlab's assumptions.  Signal chain and error budget, with every number
and its source: docs/theory/instruments.md.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    pass

from vlab.core.errors import MeasurementError
from vlab.core.ranges import NON_NEGATIVE, POSITIVE
from vlab.core.registry import Registry
from vlab.io.table import Table


class Instrument:
    """What every channel of the acquisition shares (gauges and the LVDT; a new instrument is one
    subclass and one :data:`INSTRUMENTS` entry).

    ``name`` and ``unit`` make the trace column (``P1_kPa``, ``V_mm``) and the voltage column
    (``P1_V``); ``per_V`` is the calibration (engineering unit per volt); ``accuracy`` the stated
    accuracy of the documents (001 App. E); ``quantity`` the physical quantity the channel reads
    (``"pore_pressure"`` under the disc at ``r_mm``, or ``"indenter_travel"``); ``colour`` its
    colour in plots.  Subclasses give the error model: :meth:`error_sd` and :meth:`draw_errors`.
    """

    name: str
    unit: str
    quantity: str
    accuracy: float
    colour: str

    @property
    def column(self) -> str:
        return f"{self.name}_{self.unit}"

    @property
    def voltage_column(self) -> str:
        return f"{self.name}_V"

    @property
    def per_V(self) -> float:
        raise NotImplementedError

    def error_sd(self, elapsed_s: float | np.ndarray) -> float | np.ndarray:
        """Standard deviation of the total error at ``elapsed_s`` after the record start (without
        quantisation)."""
        raise NotImplementedError

    def draw_errors(
        self, rng: np.random.Generator, elapsed_s: np.ndarray, dt_s: float
    ) -> tuple[np.ndarray, ...]:
        """One record's error terms at the sample times (engineering unit), drawn from ``rng`` in
        order; the acquisition adds them to the true value one after the other."""
        raise NotImplementedError


@dataclass(frozen=True)
class PressureGauge(Instrument):
    """One pore-pressure channel (KPZ20G + MCA100), gauge pressure in kPa.

    ``kPa_per_V`` is the calibration dp/dV (Table E1); ``calibration_sd_kPa`` its residual S.
    Error terms, all standard deviations in kPa (docs/theory/instruments.md for the budget):
    ``noise_sd_kPa`` white noise per sample; ``interference_kPa`` band-limited interference with
    correlation time ``interference_tau_s``; ``drift_kPa_per_s`` the per-run zero drift rate;
    ``offset_sd_kPa`` the per-run zero offset.
    """

    name: str
    r_mm: float
    kPa_per_V: float
    calibration_sd_kPa: float
    noise_sd_kPa: float = 0.006
    interference_kPa: float = 0.009
    drift_kPa_per_s: float = 0.0007
    offset_sd_kPa: float = 0.008
    interference_tau_s: float = 0.1
    colour: str = "C0"
    unit = "kPa"
    quantity = "pore_pressure"
    accuracy = 0.06  # kPa, 001 App. E: P = 0.98 V +- 0.06 kPa

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("PressureGauge.name must be a non-empty string")
        NON_NEGATIVE.check("PressureGauge.r_mm", self.r_mm)
        POSITIVE.check("PressureGauge.kPa_per_V", self.kPa_per_V)
        POSITIVE.check("PressureGauge.interference_tau_s", self.interference_tau_s)
        for name in (
            "calibration_sd_kPa",
            "noise_sd_kPa",
            "interference_kPa",
            "drift_kPa_per_s",
            "offset_sd_kPa",
        ):
            NON_NEGATIVE.check(f"PressureGauge.{name}", getattr(self, name))

    @property
    def per_V(self) -> float:
        return self.kPa_per_V

    def error_sd(self, elapsed_s: float | np.ndarray) -> float | np.ndarray:
        """sqrt(noise^2 + interference^2 + offset^2 + (drift t)^2)."""
        return np.sqrt(
            self.noise_sd_kPa**2
            + self.interference_kPa**2
            + self.offset_sd_kPa**2
            + (self.drift_kPa_per_s * np.asarray(elapsed_s)) ** 2
        )

    error_sd_kPa = error_sd

    def draw_errors(
        self, rng: np.random.Generator, elapsed_s: np.ndarray, dt_s: float
    ) -> tuple[np.ndarray, ...]:
        """Zero offset and drift with white noise, then the band-limited interference."""
        zero = _zero_and_noise(rng, elapsed_s, self.offset_sd_kPa, self.drift_kPa_per_s, self.noise_sd_kPa)
        return zero, _interference(rng, elapsed_s.size, self.interference_kPa, self.interference_tau_s, dt_s)


@dataclass(frozen=True)
class Lvdt(Instrument):
    """The indenter-displacement channel (Schaevitz 050DC-D), V in mm, positive down.

    Calibration u = 0.1219 mm/V * V (001 App. E.2).  Error terms (standard deviations in mm, module
    docstring for the budget): ``noise_sd_mm`` white noise per sample, ``offset_sd_mm`` the per-run
    zero offset, ``drift_mm_per_s`` the per-run zero drift rate.
    """

    mm_per_V: float = 0.1219
    noise_sd_mm: float = 0.0013
    offset_sd_mm: float = 0.001
    drift_mm_per_s: float = 0.0001
    name: str = "V"
    colour: str = "C4"
    unit = "mm"
    quantity = "indenter_travel"
    accuracy = 0.0074  # mm, 001 App. E.2

    def __post_init__(self) -> None:
        POSITIVE.check("Lvdt.mm_per_V", self.mm_per_V)
        for name in ("noise_sd_mm", "offset_sd_mm", "drift_mm_per_s"):
            NON_NEGATIVE.check(f"Lvdt.{name}", getattr(self, name))

    @property
    def per_V(self) -> float:
        return self.mm_per_V

    def error_sd(self, elapsed_s: float | np.ndarray) -> float | np.ndarray:
        return np.sqrt(
            self.noise_sd_mm**2 + self.offset_sd_mm**2 + (self.drift_mm_per_s * np.asarray(elapsed_s)) ** 2
        )

    error_sd_mm = error_sd

    def draw_errors(
        self, rng: np.random.Generator, elapsed_s: np.ndarray, dt_s: float
    ) -> tuple[np.ndarray, ...]:
        return (_zero_and_noise(rng, elapsed_s, self.offset_sd_mm, self.drift_mm_per_s, self.noise_sd_mm),)


@dataclass(frozen=True)
class Adc:
    """A bipolar converter: ``bits`` over +-``range_V``, sampling at ``rate_Hz`` (all assumed)."""

    bits: int = 16
    range_V: float = 10.0
    rate_Hz: float = 100.0

    def __post_init__(self) -> None:
        if not (isinstance(self.bits, int) and 2 <= self.bits <= 32):
            raise ValueError(f"Adc.bits must be an integer in [2, 32], got {self.bits!r}")
        POSITIVE.check("Adc.range_V", self.range_V)
        POSITIVE.check("Adc.rate_Hz", self.rate_Hz)

    @property
    def lsb_V(self) -> float:
        """One quantisation step, 2 range_V / 2^bits."""
        return 2.0 * self.range_V / 2**self.bits

    def quantise(self, volts: np.ndarray) -> tuple[np.ndarray, int]:
        """Stored voltages (rounded to the nearest code, clipped to the code range) and the number of
        clipped samples."""
        lo, hi = -(2 ** (self.bits - 1)), 2 ** (self.bits - 1) - 1
        code = np.rint(np.asarray(volts, dtype=float) / self.lsb_V)
        clipped = int(np.count_nonzero((code < lo) | (code > hi)))
        return np.clip(code, lo, hi) * self.lsb_V, clipped


# The rig's channels, in acquisition order, with the documents' calibrations (001 App. E,
# Table E1); each gauge's white noise is its calibration residual S.  Everything that lists
# channels (traces, the acquisition, measurement files, fit weights, plot colours) loops over this.
INSTRUMENTS: Registry[Instrument] = Registry("instrument")
for _name, _r, _c, _s, _colour in (
    ("P1", 0.0, 0.9824, 0.0054, "C0"),
    ("P2", 7.0, 0.9833, 0.0060, "C1"),
    ("P3", 14.0, 0.9831, 0.0066, "C2"),
    ("P4", 21.0, 0.9825, 0.0063, "C3"),
):
    INSTRUMENTS.add(
        _name,
        PressureGauge(_name, r_mm=_r, kPa_per_V=_c, calibration_sd_kPa=_s, noise_sd_kPa=_s, colour=_colour),
    )
INSTRUMENTS.add("V", Lvdt())


def trace_columns() -> tuple[str, ...]:
    """The trace column of every registered instrument, in acquisition order (read at call
    time, so an instrument registered later is included)."""
    return tuple(i.column for i in INSTRUMENTS.values())


class Instruments(NamedTuple):
    gauges: tuple[PressureGauge, ...]
    lvdt: Lvdt


def default_instruments() -> Instruments:
    """The registered gauges P1-P4 and the LVDT."""
    items = list(INSTRUMENTS.values())
    return Instruments(
        gauges=tuple(i for i in items if i.quantity == "pore_pressure"),
        lvdt=next(i for i in items if i.quantity == "indenter_travel"),
    )


def sensor_sd(columns: Iterable[str], t_end_s: float = 12.0) -> dict[str, float]:
    """Standard deviation of one reading of each sensor, for weighting a fit.

    From the instruments' error budget (docs/theory/instruments.md, which reads the documents' accuracies
    P = 0.98 V +- 0.06 kPa and u +- 0.0074 mm, 001 App. E, as the bound the error of a whole
    12 s record stays within in 95 % of tests): white noise, interference, zero offset and zero
    drift.  The drift's share grows with time, so we take the root mean square over a record of
    ``t_end_s`` (default 12 s): sqrt(noise^2 + interference^2 + offset^2 + (drift t_end)^2 / 3),
    i.e. the single-reading sd at t = t_end / sqrt(3).  About 0.014 kPa per gauge (0.06 kPa is
    about 4 of these) and 0.0018 mm for the LVDT.  Quantisation (0.0003 kPa steps) is negligible.
    Offset, drift and interference are correlated in time, so a fit that weights the samples as
    independent understates its standard errors.

    ``columns``: instrument columns (``P1_kPa``, ``V_mm``) or names (``P1``, ``V``); the result is
    keyed by the names given.
    """
    NON_NEGATIVE.check("sensor_sd: t_end_s", t_end_s)
    t_rep = t_end_s / math.sqrt(3.0)
    lookup = {**{i.name: i for i in INSTRUMENTS.values()}, **{i.column: i for i in INSTRUMENTS.values()}}
    out = {}
    for c in columns:
        if c not in lookup:
            raise ValueError(
                f"sensor_sd: unknown sensor column {c!r}; allowed: "
                + ", ".join(i.column for i in INSTRUMENTS.values())
            )
        out[c] = float(lookup[c].error_sd(t_rep))
    return out


def sample_times(t_end_s: float, rate_Hz: float, t_start_s: float = 0.0) -> np.ndarray:
    """t_start + k / rate for k = 0, 1, ... up to t_end (included when it falls on a sample)."""
    if not (math.isfinite(rate_Hz) and rate_Hz > 0):
        raise ValueError(f"sample_times: rate_Hz must be finite and > 0, got {rate_Hz!r}")
    if not (math.isfinite(t_start_s) and math.isfinite(t_end_s) and t_end_s >= t_start_s):
        raise ValueError(f"sample_times: need finite t_start_s <= t_end_s, got {t_start_s!r}, {t_end_s!r}")
    n = math.floor((t_end_s - t_start_s) * rate_Hz + 1e-9) + 1
    return t_start_s + np.arange(n) / rate_Hz


def _validated(physical, columns: list[str], adc: Adc) -> dict[str, np.ndarray]:
    if not (isinstance(physical, Table) or hasattr(physical, "columns") and hasattr(physical, "to_numpy")):
        raise MeasurementError(
            f"acquire: physical must be a Table or a pandas DataFrame, got {type(physical).__name__}"
        )
    missing = [c for c in columns if c not in physical.columns]
    if missing:
        raise MeasurementError(
            f"acquire: missing column(s) {', '.join(missing)} "
            f"(found: {', '.join(map(str, physical.columns))})"
        )
    if len(physical) == 0:
        raise MeasurementError("acquire: the physical record has no rows")
    data = {}
    for c in columns:
        try:
            x = np.asarray(physical[c], dtype=float)
        except (TypeError, ValueError):
            raise MeasurementError(f"acquire: column {c} is not numeric") from None
        bad = np.flatnonzero(~np.isfinite(x))
        if bad.size:
            raise MeasurementError(f"acquire: column {c}, row {bad[0]}: non-finite value {x[bad[0]]!r}")
        data[c] = x
    dt = np.diff(data["t_s"])
    bad = np.flatnonzero(np.abs(dt * adc.rate_Hz - 1.0) > 1e-6)
    if bad.size:
        i = bad[0] + 1
        raise MeasurementError(
            f"acquire: t_s, row {i}: samples must be 1/rate_Hz = {1 / adc.rate_Hz!r} s "
            f"apart (the ADC's sample times, see sample_times), got a step of "
            f"{dt[i - 1]!r} s"
        )
    return data


def _interference(rng: np.random.Generator, n: int, sd: float, tau_s: float, dt_s: float) -> np.ndarray:
    """Stationary OU process of standard deviation ``sd`` and correlation time ``tau_s`` at step ``dt_s``."""
    phi = math.exp(-dt_s / tau_s)
    e = rng.standard_normal(n) * (sd * math.sqrt(1.0 - phi * phi))
    e[0] *= 1.0 / math.sqrt(1.0 - phi * phi)  # start in the stationary distribution
    return ar1_filter(e, phi)


def ar1_filter(e: np.ndarray, phi: float) -> np.ndarray:
    """x[i] = phi x[i-1] + e[i], x[-1] = 0, for 0 <= phi < 1 (what ``lfilter([1], [1, -phi], e)`` does).

    Vectorised in blocks: inside a block x[s+k] = phi^k (phi x[s-1] + sum_j<=k e[s+j] phi^-j), with the
    block short enough that phi^-k stays far from overflow; the partial sums grow monotonically in scale,
    so the rounding error stays of order eps times the result. Written out because importing
    scipy.signal for this one recursion costs half a second per ``vlab run`` (measured with -X importtime).
    """
    e = np.asarray(e, dtype=float)
    if not 0.0 <= phi < 1.0:
        raise ValueError(f"ar1_filter: phi must be in [0, 1), got {phi!r}")
    if phi == 0.0:
        return e.copy()
    m = max(1, min(e.size, int(200.0 / -math.log(phi))))  # phi^-m <= e^200
    x = np.empty_like(e)
    prev = 0.0
    for s in range(0, e.size, m):
        k = np.arange(min(m, e.size - s))
        grow = np.exp(-k * math.log(phi))  # phi^-k
        x[s : s + k.size] = (phi * prev + np.cumsum(e[s : s + k.size] * grow)) / grow
        prev = x[s + k.size - 1]
    return x


def _zero_and_noise(
    rng: np.random.Generator, elapsed_s: np.ndarray, offset_sd: float, drift_sd: float, noise_sd: float
) -> np.ndarray:
    """Per-run zero offset and linear drift plus white noise; drawn in that order."""
    offset, rate = rng.standard_normal(2) * (offset_sd, drift_sd)
    return offset + rate * elapsed_s + noise_sd * rng.standard_normal(elapsed_s.size)


# what every table of the virtual acquisition says of itself (the first line of measured.csv)
ACQUISITION_NOTICE = (
    "SYNTHETIC: vlab's virtual acquisition (the rig's gauges, LVDT and ADC with their calibration "
    "and noise, simulated on the model's traces), not a laboratory measurement"
)


def acquire(
    physical,
    gauges: Sequence[PressureGauge],
    lvdt: Lvdt,
    adc: Adc,
    rng: np.random.Generator | None,
    noise: bool = True,
):
    """What the acquisition stores for a physical (noise-free) record.

    ``physical`` has ``t_s`` (the ADC's sample times, 1/rate_Hz apart), ``V_mm`` (positive down) and
    one ``<name>_kPa`` column per gauge (gauge pressure), e.g. P1_kPa ... P4_kPa.  Returned, in this
    order: ``t_s``, the stored voltages ``<name>_V`` per gauge and ``V_V``, then the converted values
    ``<name>_kPa`` per gauge and ``V_mm`` (stored volts * calibration); same index as ``physical``.
    ``attrs["clipped_samples"]`` counts, per voltage column, the samples clipped at the ADC range.

    Random terms (docs/theory/instruments.md) are drawn from ``rng`` channel by channel (gauges in order, then
    the LVDT), so a seeded generator reproduces the record.  With ``noise=False`` or ``rng=None``
    nothing random is generated and the record differs from ``physical`` only by quantisation
    (and clipping).
    """
    channels: list[Instrument] = [*gauges, lvdt]
    names = [g.name for g in gauges]
    if len(set(names)) != len(names):
        raise MeasurementError(f"acquire: gauge names must be unique, got {names}")
    data = _validated(physical, ["t_s"] + [c.column for c in (lvdt, *gauges)], adc)
    t = data["t_s"]
    elapsed, dt = t - t[0], 1.0 / adc.rate_Hz
    random = noise and rng is not None

    volts: dict[str, np.ndarray] = {}
    for inst in channels:
        x = data[inst.column]
        if random:
            for term in inst.draw_errors(rng, elapsed, dt):
                x = x + term
        volts[inst.voltage_column] = x / inst.per_V
    clipped = {}
    for c, v in volts.items():
        volts[c], clipped[c] = adc.quantise(v)
    values = {inst.column: volts[inst.voltage_column] * inst.per_V for inst in channels}
    out = Table(
        {"t_s": t, **volts, **values}, attrs={"clipped_samples": clipped, "notice": ACQUISITION_NOTICE}
    )
    if isinstance(physical, Table):
        return out
    df = out.to_pandas()  # a DataFrame in, a DataFrame out (same index)
    df.index = physical.index
    return df
