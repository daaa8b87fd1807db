"""The benchmark measures (vlab.workflows.bench, no drawing) and the report layer draws its PDFs
(vlab.report.bench_pages); the scene folder it runs is an argument (``--configs``), never the
checkout of vlab."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vlab.cli import main
from vlab.core.errors import ConfigError
from vlab.workflows.bench import check_configs, mark_pareto, needed_scene_files

pymupdf = pytest.importorskip("pymupdf")

ROOT = Path(__file__).resolve().parents[1]


def _earlier_results(out: Path) -> None:
    """CSVs of earlier benchmark parts (invented numbers), as run_bench writes them."""
    out.mkdir(parents=True)
    rng = np.random.default_rng(2)
    rows = [
        {
            "case": case,
            "refine": r,
            "integrator": ti,
            "mode": mode,
            "setting": s,
            "steps": 10 + i,
            "factorizations": 3,
            "wall_s": float(rng.uniform(0.1, 3.0)),
            "error": float(10 ** rng.uniform(-5, -2)),
            "default": mode == "default" and r == 0 and ti == "bdf2",
            "estimated_error": float(10 ** rng.uniform(-5, -2)) if mode == "tolerance" else None,
            "choice": "bdf2 L1 r2 (300 steps)" if mode == "tolerance" else "",
        }
        for case in ("confined_creep", "model_F")
        for r in (0, 1)
        for ti in ("backward_euler", "bdf2")
        for i, (mode, s) in enumerate((("steps", 16), ("tolerance", 1e-3), ("default", None)))
    ]
    mark_pareto(pd.DataFrame(rows)).to_csv(out / "pareto.csv", index=False)
    stress = pd.DataFrame(
        [
            {
                "case": "nu = 0.0",
                "overrides": "material.nu=0.0",
                "outcome": "converged",
                "passes": True,
                "detail": "F(0+) 1.2 N",
                "wall_s": 0.4,
                "steps": 50,
            }
        ]
    )
    stress.to_csv(out / "stress.csv", index=False)


def test_the_benchmark_module_draws_nothing():
    code = (
        "import sys, vlab.workflows.bench; "
        "bad = [m for m in sys.modules if m.startswith(('matplotlib', 'vlab.report'))]; "
        "sys.exit(f'imported {bad}' if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


@pytest.mark.slow
def test_bench_command_draws_the_pdfs_from_the_record(tmp_path: Path, monkeypatch):
    out = tmp_path / "bench"
    _earlier_results(out)
    monkeypatch.chdir(tmp_path)  # no rig_configs here: no part runs, so none is needed
    assert main(["bench", "--out", str(out), "--parts", ""]) == 0
    rec = json.loads((out / "bench.json").read_text())
    assert set(rec["results"]) == {"pareto", "stress"}
    with pymupdf.open(out / "bench_report.pdf") as doc:
        texts = [p.get_text() for p in doc]
        assert doc.metadata["title"] == "vlab benchmarks"
    assert len(texts) == 4
    assert "Run time against error" in texts[0] and "Pareto front" in texts[0]
    assert "Pareto front and defaults" in texts[1] and "confined_creep" in texts[1]
    assert "Tolerance mode" in texts[2] and "bdf2 L1 r2 (300 steps)" in texts[2]
    assert "Stability stress tests" in texts[3] and "F(0+) 1.2 N" in texts[3]
    with pymupdf.open(out / "pareto.pdf") as doc:
        assert doc.page_count == 1 and "model_F" in doc[0].get_text()


def test_a_missing_scene_folder_is_one_line(tmp_path: Path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "bench"
    assert main(["bench", "--out", str(out), "--parts", "stress"]) == 2  # default: ./rig_configs
    err = capsys.readouterr().err
    assert err.startswith("vlab: error: rig_configs: not a folder") and err.count("\n") == 1
    assert "--configs" in err
    assert not out.exists()  # refused before anything was made


def test_missing_scene_files_are_named(tmp_path: Path, capsys):
    configs = tmp_path / "scenes"
    (configs / "verification").mkdir(parents=True)
    (configs / "model_F.toml").write_text("")
    assert main(["bench", "--configs", str(configs), "--out", str(tmp_path / "b"), "--parts", "skips"]) == 2
    err = capsys.readouterr().err
    assert str(configs) in err and "model_G.toml" in err and "verification/unconfined_relaxation.toml" in err
    assert "model_F.toml" not in err


def test_the_repository_scene_folder_has_what_every_part_needs():
    parts = ("pareto", "stress", "skips", "speed")
    assert check_configs(ROOT / "rig_configs", parts) == ROOT / "rig_configs"
    assert "study.toml" in needed_scene_files(parts)
    assert "study.toml" not in needed_scene_files(parts, quick=True)
    with pytest.raises(ConfigError, match="not a folder"):
        check_configs(ROOT / "no_such_folder", parts)
    assert check_configs(ROOT / "no_such_folder", ()) == ROOT / "no_such_folder"  # nothing to run


def test_bench_out_must_be_a_bench_folder_and_stays_as_it_was_after_a_failure(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    mine = tmp_path / "mine"  # a folder of the user's: refused before anything runs
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    configs = str(ROOT / "rig_configs")
    assert main(["bench", "--out", str(mine), "--parts", "stress", "--configs", configs]) == 2
    err = capsys.readouterr().err
    assert "is not a bench folder (it holds 'notes.txt')" in err and err.count("\n") == 1
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
    out = tmp_path / "bench"  # an earlier bench's parts: a failing report leaves them as they were
    _earlier_results(out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def broken(folder, rec):
        raise OSError("disk full")

    monkeypatch.setattr("vlab.report.bench_pages.write_bench_report", broken)
    with pytest.raises(OSError, match="disk full"):
        main(["bench", "--out", str(out), "--parts", ""])
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging folder left
