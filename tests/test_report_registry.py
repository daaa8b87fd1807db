"""The run report dispatches on the scene-kind registry: a run folder gets the page set that its
kind names (``vlab.scenes.KINDS[kind].report``, looked up in ``vlab.report.build.PAGE_SETS``); a
kind that is not registered, or whose page set is not, is refused with one line naming the folder
(it used to fall into the verification pages)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from vlab.cli import main
from vlab.io.config import Field, display_path
from vlab.io.folders import seal
from vlab.report import layout as rp
from vlab.report.build import PAGE_SETS, build_report
from vlab.report.common_pages import run_metadata, run_subtitle
from vlab.scenes import KINDS, SceneKind

pymupdf = pytest.importorskip("pymupdf")

TOY_SCHEMA = {"kind": Field("str"), "description": Field("str", "")}
TOY = SceneKind(
    "toy_kind", lambda: TOY_SCHEMA, lambda cfg, source: None, "toy_pages", "a toy kind for the report tests"
)


def _toy_run(folder: Path, kind: str = "toy_kind", **extra) -> Path:
    """A minimal run folder: run.json and traces.csv."""
    folder.mkdir(parents=True)
    rec = {
        "config": {"kind": kind, "description": "a toy run", **extra},
        "config_hash": "toyhash42",
        "source": "toy.toml",
    }
    (folder / "run.json").write_text(json.dumps(rec))
    traces = pd.DataFrame({"t_s": [0.0, 1.0, 2.0], "x_mm": [0.0, 0.5, 0.75]})
    traces.to_csv(folder / "traces.csv", index=False)
    seal(folder, "run.json")  # the record lists its files, as vlab writes it
    return folder


def _toy_pages(res):
    def page():
        fig = rp.new_page("Toy page", run_subtitle(res))
        ax = fig.add_axes((0.1, 0.1, 0.8, 0.7))
        ax.plot(res.traces["t_s"], res.traces["x_mm"])
        return fig

    return [page], run_metadata(res)


def _refused(folder: Path, tmp_path: Path, capsys) -> str:
    out = tmp_path / "toy.pdf"
    assert main(["report", str(folder), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert not out.exists()
    assert err.startswith("vlab: error:") and err.count("\n") == 1, err
    assert display_path(folder) in err
    return err


def test_every_scene_kind_names_a_registered_page_set():
    for name, kind in KINDS.items():
        assert kind.report in PAGE_SETS, f"scene kind {name!r} names page set {kind.report!r}"


def test_a_run_of_an_unknown_kind_is_refused(tmp_path: Path, capsys):
    folder = _toy_run(tmp_path / "unknown", kind="no_such_kind")
    err = _refused(folder, tmp_path, capsys)
    assert "'no_such_kind'" in err and "not a registered scene kind" in err


def test_a_record_whose_config_is_not_of_its_kind_is_refused(tmp_path: Path, capsys):
    """A run.json whose kind was changed (another kind's config under it) is refused with the key
    its kind does not know; its pages would only say "could not be drawn"."""
    folder = _toy_run(tmp_path / "relabelled", specimen={"height_mm": 1.0})
    with KINDS.temporarily(TOY.name, TOY), PAGE_SETS.temporarily("toy_pages", _toy_pages):
        err = _refused(folder, tmp_path, capsys)
    assert "its config is not a 'toy_kind' scene" in err and "specimen: unknown key" in err


def test_a_kind_without_a_registered_page_set_is_refused(tmp_path: Path, capsys):
    folder = _toy_run(tmp_path / "toy")
    with KINDS.temporarily(TOY.name, TOY):
        err = _refused(folder, tmp_path, capsys)
    assert "'toy_kind'" in err and "'toy_pages'" in err and "not registered" in err


def test_a_registered_page_set_is_drawn(tmp_path: Path):
    folder = _toy_run(tmp_path / "toy")
    with KINDS.temporarily(TOY.name, TOY), PAGE_SETS.temporarily("toy_pages", _toy_pages):
        pdf = build_report(folder, tmp_path / "toy.pdf")
    with pymupdf.open(pdf) as doc:
        texts = [p.get_text() for p in doc]
        meta = doc.metadata
    assert len(texts) == 1
    assert "Toy page" in texts[0] and "page 1 of 1" in texts[0] and "a toy run" in texts[0]
    assert meta["title"] == "vlab run report: toy" and "toyhash42" in meta["keywords"]
    assert "toy_kind" in meta["subject"]
    assert "toy_kind" not in KINDS and "toy_pages" not in PAGE_SETS  # both registrations were undone
