"""The acquisition chain: gauges P1-P4, the LVDT and the ADC (001 App. D, E)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from vlab.rig.instruments import (
    Adc,
    Lvdt,
    MeasurementError,
    PressureGauge,
    acquire,
    ar1_filter,
    default_instruments,
    sample_times,
)

GAUGES, LVDT = default_instruments()
ADC = Adc()
COLUMNS = ["t_s", "P1_V", "P2_V", "P3_V", "P4_V", "V_V", "P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa", "V_mm"]
P_COLUMNS = ["P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa"]


def physical_record(t_end_s: float = 12.0, rate_Hz: float = 100.0, flat: bool = False) -> pd.DataFrame:
    """A physical record at the sample times: a consolidation-like pressure and a creeping V, or zeros."""
    t = sample_times(t_end_s, rate_Hz)
    if flat:
        return pd.DataFrame({"t_s": t, "V_mm": 0.0 * t, **{c: 0.0 * t for c in P_COLUMNS}})
    p = {
        c: (4.0 - i) * (1 - np.exp(-t / 0.5)) * np.exp(-t / 3.0) - 0.2 * (i == 3)
        for i, c in enumerate(P_COLUMNS)
    }
    return pd.DataFrame({"t_s": t, "V_mm": 0.3 * (1 - np.exp(-t / 2.0)), **p})


def flat_gauge(**errors: float) -> PressureGauge:
    base = {"noise_sd_kPa": 0.0, "interference_kPa": 0.0, "drift_kPa_per_s": 0.0, "offset_sd_kPa": 0.0}
    return PressureGauge("P1", r_mm=0.0, kPa_per_V=0.9824, calibration_sd_kPa=0.0054, **{**base, **errors})


QUIET_LVDT = Lvdt(noise_sd_mm=0.0, offset_sd_mm=0.0, drift_mm_per_s=0.0)


@pytest.mark.parametrize("phi", [0.0, 0.5, 0.9, 0.999, 0.999999])
def test_ar1_filter_is_the_recursion(phi):
    """The blocked vectorised AR(1) filter equals the plain recursion and scipy's lfilter."""
    from scipy.signal import lfilter

    e = np.random.default_rng(3).standard_normal(5000)
    x = np.empty_like(e)
    prev = 0.0
    for i, ei in enumerate(e):
        prev = phi * prev + ei
        x[i] = prev
    got = ar1_filter(e, phi)
    scale = np.max(np.abs(x))
    assert np.max(np.abs(got - x)) <= 1e-12 * scale
    assert np.max(np.abs(got - lfilter([1.0], [1.0, -phi], e))) <= 1e-12 * scale
    with pytest.raises(ValueError, match="phi"):
        ar1_filter(e, 1.0)


# ----------------------------------------------------------------------------- the documents' instruments


def test_default_instruments_carry_the_calibrations_of_appendix_e():
    assert [g.name for g in GAUGES] == ["P1", "P2", "P3", "P4"]
    assert [g.r_mm for g in GAUGES] == [0.0, 7.0, 14.0, 21.0]
    assert [g.kPa_per_V for g in GAUGES] == [0.9824, 0.9833, 0.9831, 0.9825]
    assert [g.calibration_sd_kPa for g in GAUGES] == [0.0054, 0.0060, 0.0066, 0.0063]
    assert [g.noise_sd_kPa for g in GAUGES] == [g.calibration_sd_kPa for g in GAUGES]
    assert LVDT.mm_per_V == 0.1219
    # the assumed +-10 V range spans the calibrated 0-10 kPa (to 2 %) and the LVDT's +-1.22 mm
    assert all(abs(g.kPa_per_V * ADC.range_V - 10.0) < 0.2 for g in GAUGES)
    assert LVDT.mm_per_V * ADC.range_V == pytest.approx(1.219)


def test_sample_times():
    t = sample_times(12.0, 100.0)
    assert t.size == 1201 and t[0] == 0.0 and t[-1] == pytest.approx(12.0)
    np.testing.assert_allclose(np.diff(t), 0.01, rtol=1e-12)
    t = sample_times(1.0, 8.0, t_start_s=0.5)
    np.testing.assert_allclose(t, [0.5, 0.625, 0.75, 0.875, 1.0])
    assert sample_times(0.0, 10.0).tolist() == [0.0]
    for args in [(1.0, 0.0), (1.0, -5.0), (-1.0, 10.0), (math.nan, 10.0)]:
        with pytest.raises(ValueError):
            sample_times(*args)


# ----------------------------------------------------------------------------- noise-free acquisition


def test_noise_free_differs_only_by_quantisation():
    phys = physical_record()
    rng = np.random.default_rng(5)
    state = rng.bit_generator.state
    out = acquire(phys, GAUGES, LVDT, ADC, rng, noise=False)
    assert rng.bit_generator.state == state  # nothing random was drawn
    assert list(out.columns) == COLUMNS
    for g in GAUGES:
        err = np.abs(out[g.column] - phys[g.column]).max()
        assert err <= 0.5 * ADC.lsb_V * g.kPa_per_V * (1 + 1e-9)
        np.testing.assert_allclose(
            out[g.voltage_column], phys[g.column] / g.kPa_per_V, rtol=0, atol=0.5 * ADC.lsb_V * (1 + 1e-9)
        )
    assert np.abs(out["V_mm"] - phys["V_mm"]).max() <= 0.5 * ADC.lsb_V * LVDT.mm_per_V * (1 + 1e-9)
    np.testing.assert_array_equal(out["t_s"], phys["t_s"])
    pd.testing.assert_frame_equal(acquire(phys, GAUGES, LVDT, ADC, None), out)


def test_voltages_are_whole_adc_codes():
    out = acquire(physical_record(), GAUGES, LVDT, ADC, np.random.default_rng(3))
    codes = out[["P1_V", "P2_V", "P3_V", "P4_V", "V_V"]].to_numpy() / ADC.lsb_V
    np.testing.assert_allclose(codes, np.rint(codes), rtol=0, atol=1e-6)


def test_each_channel_uses_its_own_calibration():
    gauges = [
        PressureGauge(f"P{i + 1}", r_mm=7.0 * i, kPa_per_V=c, calibration_sd_kPa=0.0)
        for i, c in enumerate((0.8, 1.0, 2.0, 4.0))
    ]
    t = sample_times(0.1, 100.0)
    phys = pd.DataFrame({"t_s": t, "V_mm": 0.25 + 0 * t, **{c: 5.0 + 0 * t for c in P_COLUMNS}})
    out = acquire(phys, gauges, Lvdt(mm_per_V=0.05), ADC, None)
    for g in gauges:
        np.testing.assert_allclose(out[g.voltage_column], 5.0 / g.kPa_per_V, atol=ADC.lsb_V)
        np.testing.assert_allclose(out[g.column], 5.0, atol=ADC.lsb_V * g.kPa_per_V)
    np.testing.assert_allclose(out["V_V"], 5.0, atol=ADC.lsb_V)
    np.testing.assert_allclose(out["V_mm"], 0.25, atol=ADC.lsb_V * 0.05)


def test_clipping_at_the_adc_range():
    t = sample_times(0.05, 100.0)
    phys = pd.DataFrame(
        {
            "t_s": t,
            "V_mm": 2.0 + 0 * t,
            "P1_kPa": 20.0 + 0 * t,
            "P2_kPa": -20.0 + 0 * t,
            "P3_kPa": 5.0 + 0 * t,
            "P4_kPa": 0 * t,
        }
    )
    out = acquire(phys, GAUGES, LVDT, ADC, np.random.default_rng(0))
    top = ADC.range_V - ADC.lsb_V  # the highest code of a bipolar converter
    np.testing.assert_array_equal(out["P1_V"], top)
    np.testing.assert_array_equal(out["P2_V"], -ADC.range_V)
    np.testing.assert_array_equal(out["V_V"], top)
    np.testing.assert_allclose(out["P1_kPa"], top * 0.9824)
    np.testing.assert_allclose(out["V_mm"], top * 0.1219)
    assert out.attrs["clipped_samples"] == {
        "P1_V": t.size,
        "P2_V": t.size,
        "P3_V": 0,
        "P4_V": 0,
        "V_V": t.size,
    }
    assert np.isfinite(out.to_numpy()).all()


def test_coarse_adc_quantises_coarsely():
    adc = Adc(bits=8, range_V=10.0)
    phys = physical_record(2.0)
    out = acquire(phys, GAUGES, LVDT, adc, None)
    err = (out["P1_kPa"] - phys["P1_kPa"]).abs()
    assert err.max() <= 0.5 * adc.lsb_V * 0.9824 * (1 + 1e-9)
    assert err.max() > 0.25 * adc.lsb_V * 0.9824  # the steps are really there


# ----------------------------------------------------------------------------- noise


def test_seeds_reproduce_and_differ():
    phys = physical_record()
    a = acquire(phys, GAUGES, LVDT, ADC, np.random.default_rng(7))
    b = acquire(phys, GAUGES, LVDT, ADC, np.random.default_rng(7))
    c = acquire(phys, GAUGES, LVDT, ADC, np.random.default_rng(8))
    pd.testing.assert_frame_equal(a, b)
    assert not np.allclose(a[P_COLUMNS], c[P_COLUMNS])
    assert list(a.columns) == COLUMNS
    assert np.isfinite(a.to_numpy()).all()


def test_white_noise_level_on_a_long_flat_record():
    gauge = flat_gauge(noise_sd_kPa=0.02)
    lvdt = Lvdt(noise_sd_mm=0.002, offset_sd_mm=0.0, drift_mm_per_s=0.0)
    phys = physical_record(600.0, flat=True)  # 60 001 samples
    out = acquire(phys, [gauge], lvdt, ADC, np.random.default_rng(1))
    e = out["P1_kPa"].to_numpy()
    q = ADC.lsb_V * gauge.kPa_per_V
    assert np.std(e) == pytest.approx(math.sqrt(0.02**2 + q**2 / 12), rel=0.02)
    assert abs(np.mean(e)) < 4 * 0.02 / math.sqrt(e.size)
    r = np.corrcoef(e[:-1], e[1:])[0, 1]
    assert abs(r) < 4 / math.sqrt(e.size)  # white
    assert np.std(out["V_mm"]) == pytest.approx(0.002, rel=0.02)


def test_interference_is_band_limited_noise_not_an_aliased_constant():
    gauge = flat_gauge(interference_kPa=0.01, interference_tau_s=0.1)
    phys = physical_record(600.0, flat=True)
    e = acquire(phys, [gauge], QUIET_LVDT, ADC, np.random.default_rng(2))["P1_kPa"].to_numpy()
    # 6000 correlation times: sd and mean within sampling error
    assert np.std(e) == pytest.approx(0.01, rel=0.08)
    assert abs(np.mean(e)) < 0.002
    # correlation exp(-lag / tau): lag 0.1 s = 10 samples
    lag = 10
    assert np.corrcoef(e[:-lag], e[lag:])[0, 1] == pytest.approx(math.exp(-1.0), abs=0.05)
    assert abs(np.corrcoef(e[:-100], e[100:])[0, 1]) < 0.05  # decorrelated after 1 s


def test_total_error_spread_matches_the_budget():
    """Across runs, the error at elapsed time t has the variance noise^2 + interference^2 + offset^2
    + (drift t)^2 (plus quantisation)."""
    gauge = GAUGES[2]
    phys = physical_record(12.0, flat=True)
    runs = np.array(
        [
            acquire(phys, [gauge], QUIET_LVDT, ADC, np.random.default_rng(1000 + i))["P3_kPa"]
            for i in range(400)
        ]
    )
    q2 = (ADC.lsb_V * gauge.kPa_per_V) ** 2 / 12
    for i in (0, 600, 1200):
        t = phys["t_s"].iloc[i]
        expected = math.sqrt(
            gauge.noise_sd_kPa**2
            + gauge.interference_kPa**2
            + gauge.offset_sd_kPa**2
            + (gauge.drift_kPa_per_s * t) ** 2
            + q2
        )
        assert np.std(runs[:, i]) == pytest.approx(expected, rel=0.12)
        assert gauge.error_sd_kPa(t) == pytest.approx(math.sqrt(expected**2 - q2), rel=1e-12)
    # the drift: the spread of (last - first) grows with the drift rate over 12 s
    d = runs[:, -1] - runs[:, 0]
    assert np.std(d) > 0.9 * gauge.drift_kPa_per_s * 12.0


def test_documented_accuracy_holds_over_12_s_tests():
    """+-0.06 kPa and +-0.0074 mm (001 App. E) bound the whole 12 s record in >= ~95 % of tests."""
    phys = physical_record(12.0, flat=True)
    n = 300
    max_p = np.empty((n, 4))
    max_v = np.empty(n)
    rms_p = np.empty(n)
    for i in range(n):
        out = acquire(phys, GAUGES, LVDT, ADC, np.random.default_rng(i))
        err = out[P_COLUMNS].to_numpy()  # the physical values are 0
        max_p[i] = np.abs(err).max(axis=0)
        rms_p[i] = np.sqrt(np.mean(err**2))
        max_v[i] = np.abs(out["V_mm"]).max()
    assert np.all(np.mean(max_p <= 0.06, axis=0) >= 0.93)
    assert np.mean(max_v <= 0.0074) >= 0.93
    # the budget is not trivially small: it uses most of the stated accuracy
    assert np.all(np.quantile(max_p, 0.95, axis=0) > 0.04)
    assert np.quantile(max_v, 0.95) > 0.005
    # and read as 2 standard deviations of a reading, +-0.06 kPa holds as well
    assert 2 * np.sqrt(np.mean(rms_p**2)) <= 0.06


def test_noise_rides_on_the_physical_signal():
    phys = physical_record()
    out = acquire(phys, GAUGES, LVDT, ADC, np.random.default_rng(4))
    clean = acquire(phys, GAUGES, LVDT, ADC, None)
    err = (out[P_COLUMNS] - phys[P_COLUMNS]).to_numpy()
    assert np.abs(err).max() < 0.1  # noise, not a different signal
    assert np.std(err) > 0.005
    assert not np.allclose(out["V_mm"], clean["V_mm"])


# ----------------------------------------------------------------------------- bad input


def test_missing_column():
    phys = physical_record(1.0).drop(columns="P3_kPa")
    with pytest.raises(MeasurementError, match="P3_kPa"):
        acquire(phys, GAUGES, LVDT, ADC, None)


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_values(value):
    phys = physical_record(1.0)
    phys.loc[7, "P2_kPa"] = value
    with pytest.raises(MeasurementError, match="P2_kPa, row 7"):
        acquire(phys, GAUGES, LVDT, ADC, np.random.default_rng(0))


def test_times_must_be_the_adc_sample_times():
    phys = physical_record(1.0)
    with pytest.raises(MeasurementError, match="1/rate_Hz"):
        acquire(phys, GAUGES, LVDT, Adc(rate_Hz=50.0), None)
    phys.loc[5, "t_s"] = phys.loc[4, "t_s"]
    with pytest.raises(MeasurementError, match="row 5"):
        acquire(phys, GAUGES, LVDT, ADC, None)


def test_other_bad_inputs():
    with pytest.raises(MeasurementError, match="no rows"):
        acquire(physical_record(1.0).iloc[:0], GAUGES, LVDT, ADC, None)
    with pytest.raises(MeasurementError, match="unique"):
        acquire(physical_record(1.0), [GAUGES[0], GAUGES[0]], LVDT, ADC, None)
    with pytest.raises(MeasurementError, match="DataFrame"):
        acquire({"t_s": [0.0]}, GAUGES, LVDT, ADC, None)
    phys = physical_record(1.0)
    phys["V_mm"] = "x"
    with pytest.raises(MeasurementError, match="V_mm"):
        acquire(phys, GAUGES, LVDT, ADC, None)


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: replace(GAUGES[0], noise_sd_kPa=-0.1), "noise_sd_kPa"),
        (lambda: replace(GAUGES[0], kPa_per_V=0.0), "kPa_per_V"),
        (lambda: replace(GAUGES[0], interference_tau_s=0.0), "tau"),
        (lambda: Lvdt(drift_mm_per_s=math.nan), "drift_mm_per_s"),
        (lambda: Adc(bits=0), "bits"),
        (lambda: Adc(rate_Hz=-1.0), "rate_Hz"),
    ],
)
def test_instrument_validation(make, name):
    with pytest.raises(ValueError, match=name):
        make()
