"""Main-load histories: the ramp, the sand-on-balance-arm model and measured CSV records."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from vlab.core.errors import LoadFileError
from vlab.rig.loading import DOCUMENT_LEVELS_N, BalanceArm, from_csv, ramp, to_csv

G = 9.81


def steady_window(arm: BalanceArm, n: int = 2001) -> np.ndarray:
    """Times strictly inside the steady stream (between the end of opening and the end of the stream)."""
    return np.linspace(arm.open_s, arm.stream_s, n)[1:-1]


def expected_flow_kg_s(arm: BalanceArm) -> float:
    """q0 from the parameters: the weight rate flow_N_s at the indenter is L g q0."""
    return arm.flow_N_s / (arm.lever_ratio * G)


# ----------------------------------------------------------------------------- ramp


def test_ramp_is_linear_then_held():
    h = ramp(2.0, 0.5)
    t = np.array([-1.0, 0.0, 0.125, 0.25, 0.5, 0.75, 100.0])
    np.testing.assert_allclose(h(t), [0.0, 0.0, 0.5, 1.0, 2.0, 2.0, 2.0], rtol=0, atol=1e-15)
    assert h.breakpoints == (0.0, 0.5)
    assert (h.final_N, h.peak_N, h.t_peak_s) == (2.0, 2.0, 0.5)
    assert isinstance(h(0.3), float)
    assert h(np.zeros((2, 3))).shape == (2, 3)
    assert h.describe()["kind"] == "ramp"


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"level_N": 0.0, "ramp_s": 1.0}, "level_N"),
        ({"level_N": 1.0, "ramp_s": -1.0}, "ramp_s"),
        ({"level_N": 1.0, "ramp_s": math.nan}, "ramp_s"),
    ],
)
def test_ramp_rejects_bad_parameters(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ramp(**kwargs)


# ----------------------------------------------------------------------------- balance arm


def test_defaults_are_the_documents_middle_level():
    arm = BalanceArm()
    h = arm.history()
    assert arm.level_N == 1.5 and arm.stream_s == pytest.approx(1.72, abs=1e-15)
    assert h.final_N == 1.5 and h.end_of_step_s == arm.stream_s
    assert h(30.0) == 1.5
    assert h.breakpoints[0] == 0.0 and h.breakpoints[-1] == pytest.approx(1.77) and len(h.breakpoints) <= 8
    assert h(-0.01) == 0.0
    # continuous into the hold, to round-off
    assert abs(h(h.breakpoints[-1] - 1e-12) - 1.5) < 1e-9
    # the peak lies at the end of the stream, within the gate's closing (a few ms after 1.72 s)
    assert 1.72 <= h.t_peak_s < 1.72 + 0.2 * arm.close_s
    assert h.peak_N > h.final_N
    assert h(1.72) > h(1.70) and h(1.72) > h(1.74)


def test_constant_flow_sets_the_stream_time_of_each_level():
    """The documents' constant sand flow: 0.86 / 1.72 / 2.58 s at 0.75 / 1.5 / 2.25 N."""
    for level, stream in zip(DOCUMENT_LEVELS_N, (0.86, 1.72, 2.58)):
        arm = BalanceArm(level_N=level)
        assert arm.stream_s == pytest.approx(stream, rel=1e-12)
        h = arm.history()
        t = np.linspace(0.1, 0.8, 71)  # during every level's steady stream: the same slope and force
        np.testing.assert_allclose(h(t), BalanceArm().history()(t), rtol=1e-12)
        assert h.end_of_step_s == pytest.approx(stream, rel=1e-12)
    # unequal ramps: the mass still comes out right
    arm = BalanceArm(open_s=0.1, close_s=0.04)
    assert arm.stream_s == pytest.approx(1.72 + 0.03, rel=1e-12)


def test_comparison_times_at_the_other_levels():
    from vlab.rig.loading import comparison_times

    assert comparison_times(1.72) == pytest.approx({"T1": 0.8, "T2": 1.72, "T3": 2.5, "T4": 3.5, "T5": 5.0})
    low, high = comparison_times(0.86), comparison_times(2.58)
    assert low["T2"] == 0.86 and high["T2"] == 2.58
    assert low["T1"] == pytest.approx(0.4) and high["T1"] == pytest.approx(1.2)
    assert high["T5"] - high["T2"] == pytest.approx(5.0 - 1.72)
    assert list(high.values()) == sorted(high.values())


def test_final_value_equals_level_for_the_documents_levels():
    for level in DOCUMENT_LEVELS_N:
        h = BalanceArm(level_N=level).history()
        assert abs(h(h.breakpoints[-1] + 1.0) - level) <= 1e-12 * level
        # the sand model itself (not only the hold) reaches the level when the last sand has landed
        arm = BalanceArm(level_N=level)
        assert abs(arm.force_N(arm.last_landing_s) - level) <= 1e-12 * level


def test_momentum_term_during_the_stream_is_lever_times_flow_times_landing_speed():
    arm = BalanceArm()
    still = replace(arm, fall_height_mm=0.0)  # same flow, no landing speed
    t = steady_window(arm)
    extra = arm.history()(t) - still.history()(t)
    predicted = arm.lever_ratio * expected_flow_kg_s(arm) * math.sqrt(2 * G * arm.fall_height_mm * 1e-3)
    np.testing.assert_allclose(extra, predicted, rtol=1e-9)
    # about 4.5 % of the level with the default 30 mm fall, the same force at every level
    assert 0.04 < predicted / arm.level_N < 0.05
    assert BalanceArm(level_N=0.75).momentum_force_N == pytest.approx(arm.momentum_force_N, rel=1e-12)


def test_spike_at_the_end_of_the_stream():
    arm = BalanceArm()
    h = arm.history()
    q0 = expected_flow_kg_s(arm)
    v = math.sqrt(2 * G * arm.fall_height_mm * 1e-3)
    overshoot = h.peak_N - h.final_N
    # the momentum term is lost over the closing ramp while the last sand (at most q0 close_s / 2 by
    # mass) still lands: the overshoot lies between these bounds
    assert arm.lever_ratio * q0 * (v - G * arm.close_s / 2) < overshoot < arm.lever_ratio * q0 * v
    # the reported peak is the maximum of the history
    t = np.linspace(0.0, 3.0, 300_001)
    f = h(t)
    assert abs(f.max() - h.peak_N) < 1e-9 * h.peak_N
    assert abs(t[f.argmax()] - h.t_peak_s) < 2e-5
    # after the last landing the force is the weight only
    after = np.linspace(arm.last_landing_s, arm.last_landing_s + 10.0, 101)
    np.testing.assert_array_equal(h(after), h.final_N)


def test_force_rises_nearly_linearly_over_the_stream():
    arm = BalanceArm()
    h = arm.history()
    # exactly linear during the steady stream, with the slope of the weight of the flow: L g q0
    t = steady_window(arm)
    slope, intercept = np.polyfit(t, h(t), 1)
    assert np.max(np.abs(h(t) - (slope * t + intercept))) < 1e-12 * arm.level_N
    assert slope == pytest.approx(arm.lever_ratio * G * expected_flow_kg_s(arm), rel=1e-9)
    # nearly linear from 0 to the end of the stream: deviations of a few per cent of the level
    t = np.linspace(0.0, arm.stream_s, 2001)
    slope, intercept = np.polyfit(t, h(t), 1)
    assert np.max(np.abs(h(t) - (slope * t + intercept))) < 0.05 * arm.level_N


def test_no_fall_height_no_spike():
    arm = BalanceArm(fall_height_mm=0.0)
    h = arm.history()
    t = np.linspace(-0.1, 3.0, 31001)
    f = h(t)
    assert np.all(np.diff(f) >= -1e-15)  # monotone: the weight only
    assert h.peak_N == h.final_N == arm.level_N
    assert h.t_peak_s == arm.last_landing_s


def test_extra_force_is_the_landing_momentum_flux():
    """F_h - F_0 = L v w = (v / g) dF_0/dt, and its time integral is L v M = level v / g."""
    arm = BalanceArm(level_N=2.25, fall_height_mm=50.0, open_s=0.1, close_s=0.08)
    still = replace(arm, fall_height_mm=0.0)
    v = math.sqrt(2 * G * 0.05)
    t = np.linspace(-0.05, arm.last_landing_s + 0.05, 400_001)
    extra = arm.history()(t) - still.history()(t)
    assert np.trapezoid(extra, t) == pytest.approx(arm.level_N * v / G, rel=1e-6)
    dfdt = np.gradient(still.history()(t), t)
    inner = np.abs(t - np.array(arm.history().breakpoints)[:, None]).min(axis=0) > 1e-3
    np.testing.assert_allclose(extra[inner], v / G * dfdt[inner], rtol=0, atol=1e-6 * arm.level_N)


def test_fall_time_and_landing_speed():
    arm = BalanceArm(fall_height_mm=20.0)
    assert arm.fall_time_s == pytest.approx(math.sqrt(2 * 0.02 / G), rel=1e-12)
    assert arm.landing_speed_m_s == pytest.approx(G * arm.fall_time_s, rel=1e-12)  # v = g t_fall
    assert arm.history().describe()["fall_time_s"] == arm.fall_time_s


def test_counterweight_imbalance_is_reported_apart_from_the_increment():
    arm = BalanceArm(counterweight_imbalance_N=0.1)
    t = np.linspace(-1.0, 5.0, 601)
    np.testing.assert_array_equal(arm.history()(t), BalanceArm().history()(t))
    assert arm.preload_offset_N == 0.1
    assert arm.history().describe()["preload_offset_N"] == 0.1


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"level_N": -1.0}, "level_N"),
        ({"flow_N_s": 0.0}, "flow_N_s"),
        ({"lever_ratio": 0.0}, "lever_ratio"),
        ({"fall_height_mm": -1.0}, "fall_height_mm"),
        ({"open_s": 0.0}, "open_s"),
        ({"close_s": -0.1}, "close_s"),
        ({"level_N": 0.1, "open_s": 0.5}, "open_s must be < the stream time"),
        ({"counterweight_imbalance_N": math.inf}, "counterweight"),
        ({"g_m_s2": 0.0}, "g_m_s2"),
    ],
)
def test_balance_arm_validation(kwargs, name):
    with pytest.raises(ValueError, match=name):
        BalanceArm(**kwargs)


# ----------------------------------------------------------------------------- repeats


def test_scattered_repeats_are_reproducible():
    arm = BalanceArm()
    a = arm.scattered(np.random.default_rng(11))
    b = arm.scattered(np.random.default_rng(11))
    c = arm.scattered(np.random.default_rng(12))
    assert a == b and a != c
    assert replace(a, level_N=arm.level_N, flow_N_s=arm.flow_N_s) == arm  # nothing else changes
    assert arm.scattered(np.random.default_rng(1), flow_cv=0.0, mass_cv=0.0) == arm


def test_scattered_spread_of_level_and_duration():
    arm = BalanceArm()
    rng = np.random.default_rng(2024)
    reps = [arm.scattered(rng, flow_cv=0.03, mass_cv=0.01) for _ in range(2000)]
    levels = np.array([r.history().final_N for r in reps])
    streams = np.array([r.history().end_of_step_s for r in reps])
    slopes = np.array([r.flow_N_s for r in reps])
    assert np.std(slopes) / arm.flow_N_s == pytest.approx(0.03, rel=0.1)  # the scatter is the flow's
    assert np.std(levels) / arm.level_N == pytest.approx(0.01, rel=0.1)
    assert abs(np.mean(levels) - arm.level_N) < 4 * 0.01 * arm.level_N / math.sqrt(levels.size)
    # stream time = level / flow: relative spread ~ sqrt(flow_cv^2 + mass_cv^2)
    assert np.std(streams) / arm.stream_s == pytest.approx(math.hypot(0.03, 0.01), rel=0.1)
    # a lab repeat stays within the documents' 10 % of the mean
    assert np.all(np.abs(levels / arm.level_N - 1) < 0.1)


@pytest.mark.parametrize("kwargs", [{"flow_cv": -0.01}, {"mass_cv": 0.5}])
def test_scattered_rejects_bad_cv(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        BalanceArm().scattered(np.random.default_rng(0), **kwargs)


# ----------------------------------------------------------------------------- CSV records


def test_csv_round_trip(tmp_path):
    arm_history = BalanceArm().history()
    t = np.arange(0, 301) * 0.01
    path = to_csv(arm_history, tmp_path / "force.csv", t)
    h = from_csv(path)
    np.testing.assert_array_equal(h(t), arm_history(t))
    assert h.breakpoints == (0.0, float(t[np.argmax(arm_history(t))]), 3.0)
    assert h.final_N == arm_history(3.0)
    assert h.peak_N == np.max(arm_history(t))
    # between samples: the piecewise-linear interpolant
    assert h(0.005) == pytest.approx(0.5 * (arm_history(0.0) + arm_history(0.01)), rel=1e-12)
    assert h(-1.0) == 0.0 and h(50.0) == h.final_N
    assert h.describe()["n_samples"] == t.size


def test_csv_with_comments_extra_columns_and_spaces(tmp_path):
    path = tmp_path / "measured.csv"
    path.write_text(
        "# force transducer, halfway along the arm\n"
        "# units: s, N\n"
        "t_s, F_N, note\n"
        "0.0, 0.0, start\n"
        "\n"
        "1.0, 2.0, x\n"
        "# a comment inside\n"
        "2.0, 1.0, y\n"
        "3.0, -1e-12, tiny negative read as zero\n"
    )
    h = from_csv(path)
    np.testing.assert_allclose(h(np.array([0.5, 1.0, 1.5, 2.5, 4.0])), [1.0, 2.0, 1.5, 0.5, 0.0])
    assert h.breakpoints == (0.0, 1.0, 3.0)
    assert (h.peak_N, h.t_peak_s, h.final_N) == (2.0, 1.0, 0.0)


BAD_FILES = {
    "missing column": ("t_s,force\n0,0\n1,1\n", ["F_N"]),
    "one row": ("t_s,F_N\n0,0\n", ["at least 2"]),
    "non-numeric": ("t_s,F_N\n0,0\n1,abc\n", ["line 3", "F_N", "abc"]),
    "nan": ("t_s,F_N\n0,0\nnan,1\n", ["line 3", "t_s", "finite"]),
    "not increasing": ("t_s,F_N\n0,0\n1,1\n1,2\n", ["line 4", "t_s", "increasing"]),
    "negative time": ("#c\nt_s,F_N\n-0.5,0\n1,1\n", ["line 3", "t_s", "negative"]),
    "negative force": ("t_s,F_N\n0,0\n1,-0.01\n", ["line 3", "F_N", "negative"]),
    "ragged": ("t_s,F_N\n0,0\n1\n", ["line 3", "fields"]),
    "empty": ("# only a comment\n", ["header"]),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_csv_files(tmp_path, case):
    text, words = BAD_FILES[case]
    path = tmp_path / f"{case.replace(' ', '_')}.csv"
    path.write_text(text)
    with pytest.raises(LoadFileError) as err:
        from_csv(path)
    message = str(err.value)
    assert path.name in message
    for word in words:
        assert word in message


def test_missing_csv_file(tmp_path):
    with pytest.raises(LoadFileError, match="not found") as err:
        from_csv(tmp_path / "nowhere.csv")
    assert "nowhere.csv" in str(err.value)
    assert isinstance(err.value, ValueError)


@pytest.mark.parametrize("history", [BalanceArm().history(), ramp(1.5, 1.72)], ids=["balance_arm", "ramp"])
def test_a_scalar_time_reads_the_vectorised_history_bit_for_bit(history):
    """The solver asks one time at a time: a scalar gives the same float as the same time in an
    array, before the load (0), on the profile, at and after its last breakpoint (the level)."""
    end = history.breakpoints[-1]
    t = np.array([-1.0, 0.0, 1e-9, 0.3, 0.8, 1.1, end - 1e-9, end, end + 1.0, 1e6])
    vec = history(t)
    for ti, vi in zip(t, vec):
        got = history(float(ti))
        assert isinstance(got, float) and got == vi, (ti, got, vi)
    assert history(-1.0) == 0.0 and history(end + 1.0) == history.final_N
