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
scene = "rig_configs/model_B.toml"
overrides = { "disc.material" = "PU15" }
measured = "measurements/B_1500mN_r1.csv"
method = "two-point"
[prediction.A]
scene = "rig_configs/model_A.toml"
measured = "measurements/A_1500mN_r1.csv"
[prediction.C]
scene = "rig_configs/model_C.toml"
measured = "measurements/C_1500mN_r1.csv"
meniscus_material = "PU10"
[prediction.D]
scene = "rig_configs/model_D.toml"
measured = "measurements/D_1500mN_r1.csv"
meniscus_material = "PU20"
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
        assert scene["source"] == f"rig_configs/model_{name}.toml"  # as the study file gives it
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
