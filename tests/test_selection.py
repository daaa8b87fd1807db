"""The model-selection study (issue 14) on SYNTHETIC data of the tests' own making: noise-free data
from a class member fitted back; noisy data from a maxwell truth at three levels select maxwell,
whose bands cover the noise-free truth in A, C and D while the elastic class's do not.  Reduced
scenes (4 s records at 25 Hz) keep them affordable."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pymupdf
import pytest

from tests.selection_data import CONFIGS, scene_overrides, write_files
from vlab.cli import main
from vlab.rig.measurements import read_measurement
from vlab.workflows.selection.classes import presets
from vlab.workflows.selection.joint import JointFit
from vlab.workflows.selection.study import run_selection

REDUCED = {"load.t_end_s": 4.0, "instruments.rate_Hz": 25.0, "solver.steps_per_level": 2}
LEVELS = (0.75, 1.5, 2.25)
MAXWELL_TRUTH = {"disc.E0_MPa": 0.35, "disc.E1_MPa": 0.25, "disc.tau1_s": 1.2, "disc.k_mm4_Ns": 30.0}
PRONY2_TRUTH = {
    "disc.E_inf_MPa": 0.3,
    "disc.E1_MPa": 0.25,
    "disc.tau1_s": 0.8,
    "disc.E2_MPa": 0.15,
    "disc.tau2_s": 3.0,
    "disc.k_mm4_Ns": 30.0,
}
LAYER_FACTORS = {"disc.layer_E_factor": 2.5, "disc.layer_k_factor": 0.5}
LAYERED_TRUTH = {"disc.E_MPa": 0.45, "disc.k_mm4_Ns": 20.0, **LAYER_FACTORS}


def _truth(cls: str, values: dict) -> list[str]:
    return scene_overrides({**presets()[cls].overrides, **values})


@pytest.mark.slow
@pytest.mark.parametrize(
    "cls, values, levels",
    [
        ("elastic", {"disc.E_MPa": 0.45, "disc.k_mm4_Ns": 20.0}, (0.75, 1.5)),
        ("layered", LAYERED_TRUTH, (0.75, 2.25)),
        # six parameters each: 6 min (prony2) and 2 min on 2 cores, run with -m reference
        pytest.param("prony2", PRONY2_TRUTH, (0.75, 2.25), marks=pytest.mark.reference),
        pytest.param(
            "layered_maxwell", {**MAXWELL_TRUTH, **LAYER_FACTORS}, (0.75, 2.25), marks=pytest.mark.reference
        ),
    ],
)
def test_noise_free_data_are_fitted_back(tmp_path, cls, values, levels):
    truth = _truth(cls, values)
    reduced = scene_overrides(REDUCED)
    meas = {
        lv: read_measurement(write_files(tmp_path, "B", lv, truth, reduced, 1, False)[0]) for lv in levels
    }
    joint = JointFit(CONFIGS / "model_B.toml", meas, list(presets()[cls].vary), reduced + truth)
    fitted = joint.fit()
    flags = joint.statistics(fitted)["flags"]
    for path, v in values.items():
        if not flags[path]:
            assert fitted[path] == pytest.approx(v, rel=1e-5), path
    assert not all(flags.values())


def _study_file(tmp_path, classes: str, configurations: str, loo: str = "linearised") -> Path:
    over = ", ".join(f'"{k}" = {v!r}' for k, v in REDUCED.items())
    study = tmp_path / "study.toml"
    study.write_text(
        f'[selection]\nscene = "{CONFIGS / "model_B.toml"}"\nmeasured = "B_*.csv"\nloo = "{loo}"\n'
        f"overrides = {{ {over} }}\n"
        + "".join(f"[classes.{c}]\n" for c in classes.split())
        + "".join(
            f'[prediction.{c}]\nscene = "{CONFIGS / f"model_{c}.toml"}"\nmeasured = "{c}_*.csv"\n'
            for c in configurations
        )
    )
    return study


def _report_pages(out, tmp_path) -> list[str]:
    pdf = tmp_path / "selection.pdf"
    assert main(["report", str(out), "--out", str(pdf)]) == 0
    with pymupdf.open(pdf) as doc:
        texts = [p.get_text() for p in doc]
    assert not any("could not be drawn" in t for t in texts)
    return texts


@pytest.mark.slow
def test_a_selection_study_fits_back_its_truth_class_and_picks_it(tmp_path):
    """The study end to end on noise-free data of a maxwell member at two levels, with elastic as
    the other candidate, the refit leave-one-level-out check (a fit on the other level,
    warm-started at the joint optimum, and a solve of the held-out one) and A predicted:
    maxwell's joint fit and each refit return the truth (1e-5 on its unflagged parameters), it
    predicts each held-out level far inside the sensors' accuracy while elastic misses by more
    than the accuracy, so it is picked, first in the ranking; its
    prediction of A is the truth's; the tables and the report pages (three, and one per
    configuration) are there."""
    truth = _truth("maxwell", MAXWELL_TRUTH)
    reduced = scene_overrides(REDUCED)
    for lv in (0.75, 2.25):
        write_files(tmp_path, "B", lv, truth, reduced, 1, False)
    a_truth = write_files(tmp_path, "A", 1.5, truth, reduced, 1, False)[1]
    rec = run_selection(_study_file(tmp_path, "elastic maxwell", "A", "refit"), tmp_path / "out")
    sel, classes = rec["selection"], rec["classes"]
    assert sel["pick"] == "maxwell", sel["why"]
    held_out = classes["maxwell"]["leave_one_out"]
    assert held_out["method"] == "refit" and set(held_out["levels"]) == {"0.75 N", "2.25 N"}
    for fitted in [classes["maxwell"]["values"], *(h["values"] for h in held_out["levels"].values())]:
        for path, v in MAXWELL_TRUTH.items():
            if not classes["maxwell"]["flags"][path]:
                assert fitted[path] == pytest.approx(v, rel=1e-5), path
    loo = {c: classes[c]["leave_one_out"]["error"] for c in classes}
    assert loo["maxwell"] < 1e-2 and loo["elastic"] > 1.0, loo
    ranking = pd.read_csv(tmp_path / "out" / "ranking.csv")
    assert list(ranking["class"]) == ["maxwell", "elastic"]
    bands = pd.read_csv(tmp_path / "out" / "bands.csv")
    for ch, g in bands[bands["class"] == "maxwell"].groupby("channel"):  # A's file is the truth's
        assert np.abs(g["predicted"] - g["measured"]).max() < 1e-4 * np.abs(a_truth[ch]).max(), ch
    cover = pd.read_csv(tmp_path / "out" / "coverage.csv")
    assert len(cover) == 2 * 5  # a row per class and channel of the one configuration
    texts = _report_pages(tmp_path / "out", tmp_path)
    assert len(texts) == 3 + 1 and "maxwell" in texts[0] and "Configuration A" in texts[2]


@pytest.mark.slow
@pytest.mark.reference  # four classes fitted on three levels: ~4 min on 2 cores, run with -m reference
def test_selection_picks_maxwell_and_its_bands_cover_the_truth(tmp_path):
    truth = _truth("maxwell", MAXWELL_TRUTH)
    reduced = scene_overrides(REDUCED)
    noise_free = {}
    for i, lv in enumerate(LEVELS):
        write_files(tmp_path, "B", lv, truth, reduced, 7100 + i, True)
    for i, conf in enumerate("ACD"):
        noise_free[conf] = write_files(tmp_path, conf, 1.5, truth, reduced, 7200 + i, True)[1]
    rec = run_selection(_study_file(tmp_path, "elastic maxwell", "ACD"), tmp_path / "out")
    assert rec["selection"]["pick"] == "maxwell", rec["selection"]["why"]
    bands = pd.read_csv(tmp_path / "out" / "bands.csv")
    cover = {}
    for (cls, conf), g in bands.groupby(["class", "configuration"]):
        inside = []
        for ch, gc in g.groupby("channel"):
            y = np.interp(gc["t_s"], noise_free[conf]["t_s"], noise_free[conf][ch])
            inside.append((y >= gc["band_lo"]) & (y <= gc["band_hi"]))
        cover[cls, conf] = float(np.mean(np.concatenate(inside)))
    print(json.dumps({f"{k[0]} {k[1]}": v for k, v in cover.items()}))
    for conf in "ACD":
        assert cover["maxwell", conf] >= 0.9, (conf, cover)
    assert np.mean([cover["elastic", c] for c in "ACD"]) < np.mean([cover["maxwell", c] for c in "ACD"]) - 0.3
    # the report: ranking, one page per configuration, coverage; every page drawn
    texts = _report_pages(tmp_path / "out", tmp_path)
    assert len(texts) == 6
    assert (
        "maxwell" in texts[0]
        and "identifiability" in texts[1]
        and "Configuration C" in texts[3]
        and "Coverage" in texts[5]
    )
