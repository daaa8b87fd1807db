"""Bad study files (vlab study): one line naming the file and the key, exit status 2, no output
folder, and found before any solve (the calibration fit takes 10-60 s; an error found after it
wastes the user's time).  No test here solves: the fit, the virtual characterisation, the rig
solve and the selection study's process pool are replaced by stubs that record being entered."""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import pytest
from conftest import ROOT

from vlab.cli import main
from vlab.io.config import read_toml, toml_literal
from vlab.workflows.study import load_study


class Reached(Exception):
    """A stubbed solve was entered (the study's checks are over)."""


@pytest.fixture
def solves(monkeypatch) -> list[str]:
    """The solves entered: each stub records its name and raises :class:`Reached`."""
    entered: list[str] = []

    def stub(name):
        def solve(*args, **kwargs):
            entered.append(name)
            raise Reached(name)

        return solve

    from vlab.scenes import indentation
    from vlab.workflows import calibration, characterise
    from vlab.workflows.selection import study as selection

    monkeypatch.setattr(calibration.Calibration, "fit", stub("fit"))
    monkeypatch.setattr(calibration.Calibration, "two_point", stub("two_point"))
    monkeypatch.setattr(characterise, "characterise_truths", stub("characterise"))
    monkeypatch.setattr(indentation, "simulate", stub("simulate"))
    monkeypatch.setattr(selection, "pmap_after", stub("selection pool"))
    return entered


@pytest.fixture
def lab(tmp_path: Path, monkeypatch) -> Path:
    """A folder like the repository's: conf/ holds the shipped scenes (the study files' relative
    paths resolve there) and measurements/ the shipped measurements; the working directory."""
    (tmp_path / "conf").mkdir()
    for scene in (ROOT / "rig_configs").glob("*.toml"):
        shutil.copy(scene, tmp_path / "conf" / scene.name)
    (tmp_path / "measurements").symlink_to(ROOT / "measurements", target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _literal(v) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {_literal(x)}" for k, x in v.items()) + " }"
    return toml_literal(v)


def write_study(lab: Path, study: dict, name: str = "bad.toml") -> str:
    """``study`` as a TOML file in conf/ (every table inline); its path relative to ``lab``."""
    text = "\n".join(f"{json.dumps(k)} = {_literal(v)}" for k, v in study.items()) + "\n"
    target = lab / "conf" / name
    target.unlink(missing_ok=True)  # a copy of a shipped file: replaced, not written into
    target.write_text(text, encoding="utf-8")
    return f"conf/{name}"


def shipped(name: str = "study.toml") -> dict:
    return copy.deepcopy(read_toml(ROOT / "rig_configs" / name))


def run(lab: Path, path: str, capsys) -> tuple[int, str]:
    rc = main(["study", path, "--out", "out"])
    err = capsys.readouterr().err
    return rc, err


def assert_refused(lab: Path, path: str, key: str, capsys, *words: str, file: str | None = None) -> str:
    """``path`` refused: one line naming ``file`` (default: the study file), then ``key``."""
    rc, err = run(lab, path, capsys)
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("vlab: error: "), err
    assert "Traceback" not in err
    assert lines[0].startswith(f"vlab: error: {file or path}: {key}"), err  # the file, then the key
    for w in words:
        assert w in err, (w, err)
    assert not (lab / "out").exists()
    return err


def edit(study: dict, dotted: str, value) -> dict:
    node = study
    *parents, leaf = dotted.split("/")
    for p in parents:
        node = node.setdefault(p, {})
    node[leaf] = value
    return study


# ---- the shipped studies pass every check and reach the solve (the stubs)


@pytest.mark.parametrize("name", ["study.toml", "study_characterised.toml", "study_classes.toml"])
def test_the_shipped_studies_pass_the_checks(lab, solves, name):
    path = write_study(lab, shipped(name), name)
    with pytest.raises(Reached):
        main(["study", path, "--out", "out"])
    assert len(solves) == 1 and not (lab / "out").exists()


def test_the_defaults_of_a_prediction_are_filled_in(lab):
    study = shipped()
    del study["prediction"]["A"]["meniscus_material"]
    del study["prediction"]["A"]["overrides"]
    cfg, _ = load_study(lab / write_study(lab, study))
    assert cfg["prediction"]["A"]["meniscus_material"] == "PU15"  # calibration.reference_material
    assert cfg["prediction"]["A"]["overrides"] == {}


# ---- 1: an absolute glob is read as one


def test_an_absolute_measured_glob_is_accepted(lab, solves):
    study = edit(shipped(), "calibration/measured", str(ROOT / "measurements" / "B_1500mN_r*.csv"))
    study["prediction"]["A"]["measured"] = str(ROOT / "measurements" / "A_1500mN_r*.csv")
    with pytest.raises(Reached):
        main(["study", write_study(lab, study), "--out", "out"])
    assert solves == ["fit"]


def test_an_absolute_glob_that_matches_nothing(lab, solves, capsys):
    study = edit(shipped(), "calibration/measured", str(lab / "nowhere" / "B_*.csv"))
    assert_refused(lab, write_study(lab, study), "calibration.measured", capsys, "no measured file matches")
    assert not solves


# ---- the bad study files: every error before any solve

CASES = {
    # 2: material names, against the library
    "reference-unknown": ("calibration/reference_material", "PU99", "calibration.reference_material", "PU15"),
    "reference-maxwell": (
        "calibration/reference_material",
        "PU15_maxwell",
        "calibration.reference_material",
        "PU20",
    ),
    "meniscus-unknown": ("prediction/A/meniscus_material", "PU99", "prediction.A.meniscus_material", "PU10"),
    # 3: a prediction that is not a table
    "prediction-a-string": ("prediction", {"A": "scene measured"}, "prediction.A", "expected a table"),
    # 4: the prediction tables' schema
    "prediction-typo": (
        "prediction/D/meniscus_materal",
        "PU20",
        "prediction.D.meniscus_materal",
        "overrides",
    ),
    "prediction-no-scene": ("prediction/E", {"measured": "x.csv"}, "prediction.E.scene", "missing"),
    "prediction-scene-a-number": ("prediction/A/scene", 3, "prediction.A.scene", "expected a string"),
    "prediction-overrides-a-string": ("prediction/A/overrides", "x", "prediction.A.overrides", "a table"),
    # 5: what only the prediction's scene or files tell
    "prediction-glob-empty": (
        "prediction/C/measured",
        "../measurements/Z_*.csv",
        "prediction.C.measured",
        "Z_*",
    ),
    "prediction-scene-missing": ("prediction/A/scene", "model_Z.toml", "prediction.A.scene", "model_Z.toml"),
    "prediction-nu-out-of-range": (
        "prediction/A/overrides/disc.nu",
        0.5,
        "prediction.A.overrides.disc.nu",
        "(-1, 0.5)",
    ),
    "prediction-nan": (
        "prediction/A/overrides/meniscus.r_inner_mm",
        float("nan"),
        "prediction.A.overrides.meniscus.r_inner_mm",
        "[0.001, 10000]",
    ),
    "prediction-unknown-scene-key": (
        "prediction/A/overrides/meniscus.colour",
        "red",
        "prediction.A.overrides.meniscus.colour",
        "unknown",
    ),
    "prediction-wrong-configuration": (
        "prediction/C/measured",
        "../measurements/A_1500mN_r*.csv",
        "prediction.C",
        "PU10",
    ),
    "prediction-no-meniscus": ("prediction/A/scene", "model_F.toml", "prediction.A", "meniscus.present"),
    "calibration-nan": (
        "calibration/overrides/disc.E_MPa",
        float("inf"),
        "calibration.overrides.disc.E_MPa",
        "finite",
    ),
    # 6: chi2_map as the command line's --map
    "chi2-map-1": ("calibration/chi2_map", 1, "calibration.chi2_map", "0 or an integer in [2, 25]"),
    "chi2-map-26": ("calibration/chi2_map", 26, "calibration.chi2_map", "0 or an integer in [2, 25]"),
    "chi2-map-negative": ("calibration/chi2_map", -1, "calibration.chi2_map", "0 or an integer in [2, 25]"),
}


@pytest.mark.parametrize("where,value,key,word", CASES.values(), ids=list(CASES))
def test_a_bad_study_file_is_refused_before_any_solve(lab, solves, capsys, where, value, key, word):
    path = write_study(lab, edit(shipped(), where, value))
    assert_refused(lab, path, key, capsys, word)
    assert not solves


@pytest.mark.parametrize("where,value,key,word", CASES.values(), ids=list(CASES))
def test_a_bad_characterised_study_is_refused_before_the_characterisation(
    lab, solves, capsys, where, value, key, word
):
    path = write_study(lab, edit(shipped("study_characterised.toml"), where, value))
    assert_refused(lab, path, key, capsys, word)
    assert not solves


def test_a_characterised_study_checks_its_calibration_scene_before_characterising(lab, solves, capsys):
    study = edit(shipped("study_characterised.toml"), "calibration/scene", "model_G.toml")  # a meniscus
    path = write_study(lab, study)
    assert_refused(lab, path, "meniscus.present", capsys, "does not match", file="conf/model_G.toml")
    assert not solves


# ---- the model-selection study's predictions ([classes], vlab.workflows.selection)

SELECTION_CASES = {
    "prediction-a-string": ("prediction", {"A": "scene measured"}, "prediction.A", "expected a table"),
    "prediction-typo": ("prediction/A/overides", {}, "prediction.A.overides", "overrides"),
    "meniscus-material-not-here": (
        "prediction/A/meniscus_material",
        "PU15",
        "prediction.A.meniscus",
        "scene",
    ),
    "prediction-glob-empty": (
        "prediction/C/measured",
        "../measurements/Z_*.csv",
        "prediction.C.measured",
        "Z_*",
    ),
    "prediction-nan": (
        "prediction/A/overrides/meniscus.r_inner_mm",
        float("nan"),
        "prediction.A.overrides.meniscus.r_inner_mm",
        "[0.001, 10000]",
    ),
    "selection-glob-absolute-empty": (
        "selection/measured",
        "/nowhere/B_*.csv",
        "selection.measured",
        "no measured",
    ),
    "reference-unknown": ("selection/reference_material", "PU99", "selection.reference_material", "PU15"),
    "prediction-scene-missing": ("prediction/A/scene", "model_Z.toml", "prediction.A.scene", "model_Z.toml"),
    "prediction-nu-out-of-range": (
        "prediction/A/overrides/disc.nu",
        0.5,
        "prediction.A.overrides.disc.nu",
        "0.5)",
    ),
    "prediction-wrong-configuration": (
        "prediction/C/measured",
        "../measurements/A_1500mN_r*.csv",
        "prediction.C",
        "does not match",
    ),
    "prediction-no-meniscus": ("prediction/A/scene", "model_B.toml", "prediction.A", "meniscus.present"),
}


@pytest.mark.parametrize("where,value,key,word", SELECTION_CASES.values(), ids=list(SELECTION_CASES))
def test_a_bad_selection_study_is_refused_before_any_solve(lab, solves, capsys, where, value, key, word):
    path = write_study(lab, edit(shipped("study_classes.toml"), where, value))
    assert_refused(lab, path, key, capsys, word)
    assert not solves


def test_a_selection_study_reads_an_absolute_glob(lab, solves):
    study = edit(
        shipped("study_classes.toml"), "selection/measured", str(ROOT / "measurements" / "B_*mN_r*.csv")
    )
    with pytest.raises(Reached):
        main(["study", write_study(lab, study), "--out", "out"])
    assert solves == ["selection pool"]
