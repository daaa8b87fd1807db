"""The shipped synthetic measurements show what the lab saw: one test per documented fact, run on the
shipped files (the means of their repeats, as the lab averaged them, 001 §2.5).

Facts (001 §2.5, §4.1, §4.2, App. A; 000 §4.2.1, §4.2.2): the pressures fall faster than the
documents' fitted elastic model and are spread more evenly; P4 starts negative in B; 0.75 N gives
much lower pressures than 1.5 N, 2.25 N only slightly higher and flatter; V still rises at 10-12 s;
the pressures are nearly zero by 10 s.  Where the truth meets a fact only in part,
measurements/README.md says so.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vlab.rig import COMPARISON_TIMES
from vlab.rig.measurements import read_measurement
from vlab.rig.repeats import average_repeats
from vlab.scenes import indentation as rig
from vlab.workflows.runner import resolve
from vlab.workflows.synthetic import TRUTH_DISC, TRUTH_MENISCUS

ROOT = Path(__file__).resolve().parents[1]
MEASUREMENTS = ROOT / "measurements"
CONFIGS = ROOT / "rig_configs"
P_ACCURACY_KPA = 0.06  # 001 App. E
V_ACCURACY_MM = 0.0074
P_COLS = ["P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa"]


@cache
def measured(conf: str, level_mN: int) -> pd.DataFrame:
    """The mean of the shipped repeats, indexed by time (s, 2 decimals)."""
    files = sorted(MEASUREMENTS.glob(f"{conf}_{level_mN:04d}mN_r*.csv"))
    assert len(files) >= 2
    d = average_repeats([read_measurement(f) for f in files]).data
    return d.set_index(d["t_s"].round(2))


def smooth(d: pd.DataFrame, col: str, window: int = 11) -> pd.Series:
    """A centred moving mean over ``window`` samples (0.1 s at 100 Hz): below the noise, above the
    impulse's width."""
    return d[col].rolling(window, center=True, min_periods=1).mean()


def at(d: pd.DataFrame, col: str, t: float, half_s: float = 0.02) -> float:
    return float(d.loc[t - half_s : t + half_s, col].mean())


@cache
def model_F() -> pd.DataFrame:
    """The documents' fitted elastic model of B (001 §3.2, Table 3), noise-free."""
    cfg, src = resolve(CONFIGS / "model_F.toml", ["instruments.noise=false"])
    tr = rig.simulate(rig.scene_from_config(cfg, src), contact_table=False).traces
    return tr.set_index(tr["t_s"].round(2))


@pytest.mark.slow
def test_pressures_fall_faster_than_the_elastic_model():
    """001 §4.1, 000 §4.2.2: "a faster decrease of the pressures is found in the experiment" (T2 to T5)."""
    b, f = measured("B", 1500), model_F()
    t2 = COMPARISON_TIMES["T2"]
    for col in ("P1_kPa", "P2_kPa"):
        for name in ("T3", "T4"):
            t = COMPARISON_TIMES[name]
            rate_meas, rate_model = at(b, col, t) / at(b, col, t2), at(f, col, t) / at(f, col, t2)
            assert rate_meas < 0.9 * rate_model, (col, name, rate_meas, rate_model)


@pytest.mark.slow
def test_pressures_are_spread_more_evenly_than_in_the_elastic_model():
    """001 §4.1, 000 §4.2.2: the measured pressure "is more equally distributed over the surface"."""
    b, f = measured("B", 1500), model_F()
    t2 = COMPARISON_TIMES["T2"]
    for col in ("P2_kPa", "P3_kPa"):
        share_meas = at(b, col, t2) / at(b, "P1_kPa", t2)
        share_model = at(f, col, t2) / at(f, "P1_kPa", t2)
        assert share_meas > 1.03 * share_model, (col, share_meas, share_model)


def test_P4_starts_negative_in_B():
    """000 §4.2.1: "the initial negative value of P4" (disc bending, adhesion to the base).  The dip
    below the record's own zero (its first 0.05 s) is beyond three times the zero offset of a
    two-repeat mean (0.008 kPa / sqrt 2 per run, vlab.rig.instruments)."""
    b = measured("B", 1500)
    p4 = smooth(b, "P4_kPa")
    zero = float(b.loc[0.0:0.05, "P4_kPa"].mean())
    assert float(p4.loc[0.1:2.0].min()) - zero < -3 * 0.008 / np.sqrt(2)
    a = measured("A", 1500)  # with the meniscus: no negative P4 (000 §4.3.1)
    dip_a = float(smooth(a, "P4_kPa").loc[0.1:2.0].min()) - float(a.loc[0.0:0.05, "P4_kPa"].mean())
    assert dip_a > -3 * 0.008 / np.sqrt(2)  # within the zero noise


def _peaks(conf: str) -> dict[int, float]:
    return {lv: float(smooth(measured(conf, lv), "P1_kPa", 5).max()) for lv in (750, 1500, 2250)}


@pytest.mark.parametrize("conf", ["A", "B", "C", "D"])
def test_low_level_much_lower_high_level_only_slightly_higher(conf):
    """001 App. A: "the pressures for the middle load are much higher than for the lowest; the
    difference between the highest and the middle load is much smaller".  Read on P1's peak: both
    steps up are positive, the one from 0.75 N at least 1.5 times the one to 2.25 N (relative)."""
    pk = _peaks(conf)
    up_low, up_high = pk[1500] / pk[750] - 1.0, pk[2250] / pk[1500] - 1.0
    assert up_low > 0.15 and up_high > 0.0
    assert up_low > 1.5 * up_high, (conf, up_low, up_high)


@pytest.mark.parametrize("conf", ["A", "B", "C", "D"])
def test_high_level_is_flatter(conf):
    """001 App. A: at 2.25 N the pressures "show a flatter course" (outflow outpaces the longer rise):
    P1 stays within 10 % of its peak for longer than at 1.5 N."""

    def time_near_peak(lv):
        p = smooth(measured(conf, lv), "P1_kPa")
        return float((p > 0.9 * p.max()).sum()) * 0.01

    assert time_near_peak(2250) > 1.2 * time_near_peak(1500)


@pytest.mark.parametrize("conf", ["A", "B", "C", "D"])
def test_V_still_rises_at_10_to_12_s(conf):
    """001 §2.5.1: "even at t = 10 s the indenter displacement is still increasing"; by more than the
    LVDT's accuracy between 10 and 12 s in B (the largest travel), above zero in every configuration."""
    d = measured(conf, 1500)
    rise = float(d.loc[11.8:12.0, "V_mm"].mean() - d.loc[10.0:10.2, "V_mm"].mean())
    assert rise > (V_ACCURACY_MM if conf == "B" else 0.0), rise


@pytest.mark.parametrize("conf", ["A", "B", "C", "D"])
def test_pressures_nearly_zero_by_10_s(conf):
    """001 §2.5.1, 000 §4.2.1 (B), §4.3.1 (A): "at t = 10 s the fluid pressure everywhere in the disc
    is nearly zero": every channel within twice the gauges' accuracy of zero; in B, where the
    pressures are large, also below 10 % of P1's peak."""
    d = measured(conf, 1500)
    peak = float(smooth(d, "P1_kPa").max())
    for col in P_COLS:
        late = abs(at(d, col, 10.0, 0.25))
        assert late < 2 * P_ACCURACY_KPA, (col, late)
        assert conf != "B" or late < 0.1 * peak, (col, late, peak)


def test_experiments_A_to_D_are_the_synthetic_truth():
    """The virtual experiments (model_A ... model_D) run the same rig and materials as the truth
    behind the shipped files, so a run of model_B.toml is what B's files would be without noise."""
    for conf, men in (("A", "PU15"), ("B", None), ("C", "PU10"), ("D", "PU20")):
        cfg, _ = resolve(CONFIGS / f"model_{conf}.toml")
        assert {k: cfg["disc"][k] for k in TRUTH_DISC} == TRUTH_DISC
        assert cfg["meniscus"]["present"] == (men is not None)
        if men is not None:
            assert cfg["meniscus"]["material"] == TRUTH_MENISCUS[men]
        assert cfg["load"]["model"] == "balance_arm"
