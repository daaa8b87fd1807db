"""Characterise -> calibrate -> predict: the study started from a virtual characterisation of the
synthetic measurements' truth materials (issue 16)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import ROOT

from vlab.cli import main
from vlab.core.errors import ConfigError
from vlab.workflows.characterise import _truth_section
from vlab.workflows.study import run_study

STUDY = """
description = "two-point calibration started from the characterised truth"
[calibration]
scene = "rig_configs/model_B.toml"
overrides = { "disc.material" = "PU15" }
measured = "measurements/B_1500mN_r1.csv"
method = "two-point"
start = "characterised"
[prediction.A]
scene = "rig_configs/model_A.toml"
measured = "measurements/A_1500mN_r1.csv"
[prediction.C]
scene = "rig_configs/model_C.toml"
measured = "measurements/C_1500mN_r1.csv"
meniscus_material = "PU10"
"""


def test_a_measurement_without_a_truth_cannot_start_a_characterised_calibration(tmp_path: Path):
    f = tmp_path / "lab.csv"
    f.write_text("# a laboratory file has no sidecar\n", encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        _truth_section(f, "disc", "study.toml")
    assert exc.value.key == "calibration.start" and "lab.json" in str(exc.value)


def test_the_truth_disc_is_read_from_the_sidecar():
    sec = _truth_section(ROOT / "measurements" / "B_1500mN_r1.csv", "disc", "study.toml")
    assert sec == {
        "material": "PU15_truth",
        "top_layer_mm": 1.0,
        "bottom_layer_mm": 1.0,
        "layer_E_factor": 1.25,
        "layer_k_factor": 0.4,
    }
    assert _truth_section(ROOT / "measurements" / "C_1500mN_r1.csv", "meniscus", "s") == {
        "material": "PU10_truth"
    }


@pytest.mark.slow
def test_study_starts_from_the_characterised_truth_and_reports_it(tmp_path: Path):
    for folder in ("rig_configs", "measurements"):
        (tmp_path / folder).symlink_to(ROOT / folder, target_is_directory=True)
    (tmp_path / "study.toml").write_text(STUDY, encoding="utf-8")
    out = tmp_path / "out"
    rec = run_study(tmp_path / "study.toml", out)
    ch = rec["characterisation"]
    assert set(ch["materials"]) == {"disc", "A", "C"}
    disc = ch["materials"]["disc"]
    assert disc["disc"]["material"] == "PU15_truth" and disc["disc"]["top_layer_mm"] == 1.0
    # the calibration started there: the scene B it fitted carries the characterised values
    b = rec["scenes"]["B"]["config"]["disc"]
    assert (b["E_MPa"], b["k_mm4_Ns"]) == (disc["E_MPa"], disc["k_mm4_Ns"])
    # the layered two-branch disc reads the long-time moduli of core and layers, between their
    # Reuss and Voigt averages through the thickness, and more than its series k (the clamped rim)
    own = disc["own_values"]
    e_core, e_layer = own["equilibrium_E_MPa"], 1.25 * own["equilibrium_E_MPa"]
    reuss, voigt = 10.0 / (8.0 / e_core + 2.0 / e_layer), 0.8 * e_core + 0.2 * e_layer
    assert reuss < disc["E_MPa"] < voigt
    assert disc["k_mm4_Ns"] > own["series_k0_mm4_Ns"]
    # the rule: each meniscus' characterised values times the disc's correction
    f_e = rec["rule"]["E_factor"]
    assert f_e == pytest.approx(rec["calibration"]["values"]["disc.E_MPa"] / disc["E_MPa"])
    for name in ("A", "C"):
        assert rec["derived_materials"][name]["E_MPa"] == pytest.approx(ch["materials"][name]["E_MPa"] * f_e)
    assert json.loads((out / "study.json").read_text())["characterisation"]["documents_pair"]["fitted"] == {
        "E_MPa": 0.4,
        "k_mm4_Ns": 22.5,
    }
    pdf = tmp_path / "study.pdf"
    assert main(["report", str(out), "--out", str(pdf)]) == 0
    pymupdf = pytest.importorskip("pymupdf")
    with pymupdf.open(pdf) as doc:
        text = "\n".join(p.get_text() for p in doc)
    assert "Characterisation, calibration and the documents' pair" in text
    assert "Not laboratory data" in text
