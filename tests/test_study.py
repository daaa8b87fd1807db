"""The study (vlab study): calibrate on B, predict A, C, D; what study.json records."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import ROOT

from vlab.workflows.study import run_study

pytestmark = pytest.mark.slow  # every test here runs full rig solves or fits

STUDY = """
description = "a quick study: the two-point calibration"
[calibration]
scene = "rig_configs/model_F.toml"
overrides = { "disc.material" = "PU15", "load.model" = "balance_arm" }
measured = "measurements/B_1500mN_r1.csv"
method = "two-point"
rule = "cast"
[prediction.A]
scene = "rig_configs/model_G.toml"
measured = "measurements/A_1500mN_r1.csv"
overrides = { "load.model" = "balance_arm" }
[prediction.C]
scene = "rig_configs/model_G.toml"
measured = "measurements/C_1500mN_r1.csv"
meniscus_material = "PU10"
overrides = { "load.model" = "balance_arm" }
[prediction.D]
scene = "rig_configs/model_G.toml"
measured = "measurements/D_1500mN_r1.csv"
meniscus_material = "PU20"
overrides = { "load.model" = "balance_arm" }
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> tuple[Path, dict]:
    base = tmp_path_factory.mktemp("study")
    for folder in ("rig_configs", "measurements"):  # the study file's relative paths resolve here
        (base / folder).symlink_to(ROOT / folder, target_is_directory=True)
    (base / "study.toml").write_text(STUDY, encoding="utf-8")
    out = base / "out"
    rec = run_study(base / "study.toml", out)
    return out, rec


def test_study_json_records_every_scene_it_ran(study):
    out, rec = study
    on_disk = json.loads((out / "study.json").read_text(encoding="utf-8"))
    scenes = on_disk["scenes"]
    assert set(scenes) == {"B", "A", "C", "D"}
    for name, scene in scenes.items():
        assert scene["config"]["kind"] == "indentation_rig", name
        want = "rig_configs/model_F.toml" if name == "B" else "rig_configs/model_G.toml"
        assert scene["source"] == want  # as the study file gives it
        assert scene["config"]["load"]["model"] == "balance_arm"
    assert scenes["B"]["config"]["disc"]["material"] == "PU15"  # the calibration's override
    assert scenes["B"]["config"]["meniscus"]["present"] is False
    fit = rec["calibration"]["values"]
    for name in "ACD":  # predictions: the calibrated disc and the derived meniscus material
        cfg = scenes[name]["config"]
        assert cfg["meniscus"]["present"] is True
        assert cfg["disc"]["E_MPa"] == fit["disc.E_MPa"] and cfg["disc"]["k_mm4_Ns"] == fit["disc.k_mm4_Ns"]
        assert cfg["meniscus"]["E_MPa"] == rec["derived_materials"][name]["E_MPa"]
    assert {s["config"]["meniscus"].get("material") for n, s in scenes.items() if n != "B"} == {
        "PU15",
        "PU10",
        "PU20",
    }
    assert str(out.parent) not in json.dumps(scenes)  # no absolute paths


def test_the_correction_rule_is_ours_and_its_reference_a_choice(study):
    out, rec = study
    rule = rec["rule"]
    assert rule["ours"] is True and "assumption of ours" in rule["statement"]
    assert rule["rule"] == "cast" and rule["reference"] == "PU15_cast"
    e_fit = rec["calibration"]["values"]["disc.E_MPa"]
    k_fit = rec["calibration"]["values"]["disc.k_mm4_Ns"]
    under = rec["derived_materials"]["C"]["under_rules"]
    assert set(under) == {"block_cut", "cast", "none"}
    assert under["cast"]["E_MPa"] == pytest.approx(0.08 * e_fit / 0.13, rel=1e-12)
    assert under["block_cut"]["E_MPa"] == pytest.approx(0.08 * e_fit / 0.25, rel=1e-12)
    assert under["none"]["E_MPa"] == 0.08 and under["none"]["k_mm4_Ns"] == 510.2
    assert rec["derived_materials"]["C"]["E_MPa"] == under["cast"]["E_MPa"]  # the chosen rule predicts
    for r in under:  # the 15 % meniscus is the fitted disc material under every rule
        assert rec["derived_materials"]["A"]["under_rules"][r]["E_MPa"] == pytest.approx(e_fit, rel=1e-12)
        assert rec["derived_materials"]["A"]["under_rules"][r]["k_mm4_Ns"] == pytest.approx(k_fit, rel=1e-12)


def test_errors_like_with_like(study):
    import pandas as pd

    out, rec = study
    pr = pd.read_csv(out / "predictions.csv")
    b = pr[pr["configuration"] == "B"]
    assert set(b["kind"]) == {"fit residual"} and set(pr[pr["configuration"] != "B"]["kind"]) == {
        "prediction"
    }
    # the same times and channels for B's residual as for every prediction
    keys = {tuple(x) for x in b[["channel", "time"]].to_numpy()}
    for name in "ACD":
        assert {tuple(x) for x in pr[pr["configuration"] == name][["channel", "time"]].to_numpy()} == keys
    p = pr[pr["channel"] != "V_mm"]
    assert (p["error_accuracy_units"] - p["error"] / 0.06).abs().max() < 1e-9
    v = pr[pr["channel"] == "V_mm"]
    assert (v["error_accuracy_units"] - v["error"] / 0.0074).abs().max() < 1e-9
    c = pr[pr["configuration"] == "C"]
    assert (c["rules_max"] - c["rules_min"]).max() > 0  # the rules disagree on C
    assert (c["rules_min"] <= c["predicted"] + 1e-12).all() and (
        c["predicted"] <= c["rules_max"] + 1e-12
    ).all()
    assert rec["errors"]["B"]["P1_kPa"]["kind"] == "fit residual"
    facts = {f["fact"] for f in rec["facts"]}
    assert any("0.75 N" in f for f in facts) and any("P4 starts negative" in f for f in facts)
