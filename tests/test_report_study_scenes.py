"""Where the study report finds the scenes it draws (geometry and load pages): the resolved
configurations the study recorded in ``study.json["scenes"]``; for older study folders, the scene
files beside the study file or in the study folder; else the rig's defaults, with a note.  Never the
working directory or the checkout of vlab."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from test_report import write_fake_study

from vlab.io.folders import seal
from vlab.report.build import build_report
from vlab.workflows.runner import resolve

pymupdf = pytest.importorskip("pymupdf")
pytestmark = [pytest.mark.filterwarnings("error:report page"), pytest.mark.slow]  # studies: rig solves

ROOT = Path(__file__).resolve().parents[1]
SCENES = {"B": "model_B.toml", "A": "model_A.toml", "C": "model_C.toml", "D": "model_D.toml"}


def _study_elsewhere(folder: Path, **changes) -> dict:
    """A fake study whose study file was somewhere that no longer holds the scene files."""
    rec = write_fake_study(folder, convergence=False, sweep=False)
    rec["source"] = str(folder.parent / "gone" / "study.toml")
    rec.update(changes)
    (folder / "study.json").write_text(json.dumps(rec))
    return rec


def _geometry_and_load(pdf: Path) -> tuple[str, str]:
    with pymupdf.open(pdf) as doc:
        texts = [p.get_text() for p in doc]
    geo = next(t for t in texts if "Geometry and mesh of the rig" in t)
    load = next(t for t in texts if "Load history" in t)
    return geo, load


def test_recorded_scenes_are_drawn(tmp_path: Path):
    scenes = {}
    for name, file in SCENES.items():
        over = ["load.level_N=1.234"] if name == "B" else []
        cfg, src = resolve(ROOT / "rig_configs" / file, over)
        scenes[name] = {"config": cfg, "source": src}
    _study_elsewhere(tmp_path / "study", scenes=scenes)
    geo, load = _geometry_and_load(build_report(tmp_path / "study", tmp_path / "study.pdf"))
    assert "+1.234 N" in load  # B's recorded load, not the scene file's 1.5 N
    assert "+1.5 N" in load  # A, C, D
    assert "default geometry" not in geo + load


def test_an_older_study_finds_its_scene_files_in_the_study_folder(tmp_path: Path):
    _study_elsewhere(tmp_path / "study")
    for file in [*SCENES.values(), "rig_base.toml"]:  # the scenes extend rig_base.toml
        shutil.copy(ROOT / "rig_configs" / file, tmp_path / "study" / file)
    seal(tmp_path / "study", "study.json")  # files of the study's own: its record lists them
    geo, load = _geometry_and_load(build_report(tmp_path / "study", tmp_path / "study.pdf"))
    assert "default geometry" not in geo + load
    assert "meniscus elements" in geo


def test_scene_files_are_not_looked_for_in_the_working_directory(tmp_path: Path, monkeypatch):
    monkeypatch.chdir(ROOT)  # rig_configs/model_*.toml are here, but the study did not say so
    _study_elsewhere(tmp_path / "study")
    geo, load = _geometry_and_load(build_report(tmp_path / "study", tmp_path / "study.pdf"))
    for text in (geo, load):
        assert "scenes of B, A, C, D neither recorded in study.json" in " ".join(text.split())
        assert "default geometry" in text
