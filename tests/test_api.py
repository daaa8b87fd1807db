"""The Python API: the same results as the command line, immutable, a summary that states the
traces, a plot inside the run's transaction, stage lines in a log."""

from __future__ import annotations

import dataclasses
import io
import json
import re
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from conftest import ROOT, VERIFICATION

import vlab
from vlab.cli import main
from vlab.core import progress
from vlab.rig import COMPARISON_TIMES
from vlab.workflows.runner import execute, resolve

CONFINED = VERIFICATION / "confined_creep.toml"
MODEL_B = ROOT / "rig_configs" / "model_B.toml"


def test_api_result_is_the_command_lines(tmp_path):
    over = {"output.n_times": 40, "load.hold_s": 50.0}
    result = vlab.load_scene(CONFINED, overrides=over).run()
    cfg, src = resolve(CONFINED, ["output.n_times=40", "load.hold_s=50.0"])
    direct = execute(cfg, src).traces
    assert list(result.traces.columns) == list(direct.columns)
    np.testing.assert_allclose(result.traces.to_numpy(), direct.to_numpy(), rtol=1e-12, atol=0)
    result.save(tmp_path / "api")
    assert (
        main(
            [
                "run",
                str(CONFINED),
                "--out",
                str(tmp_path / "cli"),
                "--set",
                "output.n_times=40",
                "--set",
                "load.hold_s=50.0",
            ]
        )
        == 0
    )
    assert (tmp_path / "api" / "traces.csv").read_bytes() == (tmp_path / "cli" / "traces.csv").read_bytes()
    api_rec = json.loads((tmp_path / "api" / "run.json").read_text())
    cli_rec = json.loads((tmp_path / "cli" / "run.json").read_text())
    assert api_rec["config_hash"] == cli_rec["config_hash"] == result.record["config_hash"]
    assert api_rec["files"]["traces.csv"] == cli_rec["files"]["traces.csv"]


def test_results_are_immutable():
    scene = vlab.load_scene(CONFINED, {"output.n_times": 20, "load.hold_s": 20.0})
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.path = MODEL_B
    scene.config["material"]["E_MPa"] = 99.0
    assert scene.config["material"]["E_MPa"] != 99.0
    result = scene.run()
    tr = result.traces
    tr.loc[:, "u_top_mm"] = 0.0
    assert result.traces["u_top_mm"].abs().max() > 0
    assert result.measured is None and result.contact is None and result.sensitivities is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.wall_s = 0.0


def test_sensitivities_where_asked():
    scene = vlab.load_scene(CONFINED, {"output.n_times": 20, "load.hold_s": 20.0})
    sens = scene.run(sensitivities=["material.E_MPa"]).sensitivities
    assert set(sens["parameter"]) == {"material.E_MPa"} and len(sens) > 0


def test_import_vlab_is_light_and_lazy():
    code = (
        "import sys, vlab; f = vlab.load_scene; import vlab.api; "
        "heavy = ('pandas', 'matplotlib', 'lmfit', 'tqdm'); "
        "print(f.__module__, ' '.join(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["vlab.api.scenes"]
    with pytest.raises(AttributeError):
        vlab.no_such_function  # noqa: B018


def _summary_table(text: str) -> dict[str, list[float]]:
    rows = {}
    for line in text.splitlines():
        m = re.match(r"^(T\d)\s+[\d.]+ s((?:\s+-?[\d.]+){4})$", line)
        if m:
            rows[m.group(1)] = [float(x) for x in m.group(2).split()]
    return rows


@pytest.mark.slow
def test_run_summary_states_the_traces(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["run", str(MODEL_B), "--out", str(out), "--set", "load.t_end_s=5.5", "--plot"]) == 0
    text = capsys.readouterr().out
    tr = pd.read_csv(out / "traces.csv")
    rows = _summary_table(text)
    assert list(rows) == list(COMPARISON_TIMES)
    for name, t in COMPARISON_TIMES.items():
        expect = [np.interp(t, tr["t_s"], tr[f"P{i}_kPa"]) for i in range(1, 5)]
        np.testing.assert_allclose(rows[name], expect, atol=5.1e-5)  # 4 decimals printed
    v = float(re.search(r"V at 5.5 s = ([\d.]+) mm", text).group(1))
    assert abs(v - tr["V_mm"].iloc[-1]) < 5.1e-6
    rec = json.loads((out / "run.json").read_text())
    assert "traces.png" in rec["files"]  # part of the folder's transaction
    assert (out / "traces.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    steps = int(re.search(r"solver: (\d+) steps", text).group(1))
    assert steps == rec["solver"]["steps"]
    pre = re.search(r"preload equilibrium: F = ([\d.]+) N", text)
    assert float(pre.group(1)) == pytest.approx(rec["info"]["preload"]["F_N"], rel=1e-3)


def test_verification_summary_errors_against_the_analytical_solution(capsys, tmp_path):
    assert main(["run", str(CONFINED), "--out", str(tmp_path / "c"), "--set", "output.n_times=60"]) == 0
    text = capsys.readouterr().out
    from vlab.scenes.verification import analytic_errors

    cfg, _ = resolve(CONFINED, ["output.n_times=60"])
    errors = analytic_errors(cfg, pd.read_csv(tmp_path / "c" / "traces.csv"))
    line = next(ln for ln in text.splitlines() if ln.startswith("u_top_mm"))
    printed = float(line.split()[-1].rstrip("%")) / 100
    assert printed == pytest.approx(errors["u_top_mm"], rel=2e-3)
    assert printed < 0.005  # the verification's 0.5 % bound


def test_stage_lines_when_not_a_terminal():
    buf = io.StringIO()
    with progress.reporting(None, progress.StageLines(buf)):
        with progress.stage("fit"):
            pass
        progress.finished("run 1 of 2", 2.5)
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2
    assert re.fullmatch(r"vlab: fit: \d+\.\d s \(total \d+\.\d s\)", lines[0])
    assert lines[1].startswith("vlab: run 1 of 2: 2.5 s")
    with progress.stage("nobody listens"):  # no reporter: nothing happens
        pass


@pytest.mark.slow
def test_synthesize_prints_its_stages_in_a_log(tmp_path):
    argv = [
        sys.executable,
        "-m",
        "vlab",
        "synthesize",
        "--out",
        str(tmp_path / "m"),
        "--configurations",
        "B",
        "--levels",
        "1.5",
        "--repeats",
        "1",
        "--t-end",
        "2.0",
    ]
    out = subprocess.run(argv, capture_output=True, text=True, check=True, cwd=ROOT)
    assert re.search(r"^vlab: synthesize: B at 1.5 N, repeat 1: \d+\.\d s", out.stderr, re.M), out.stderr


def test_the_package_exports_exactly_the_api_layers_names():
    """vlab.API (the lazy re-exports) and vlab.api.__all__ name the same objects."""
    import vlab.api

    assert sorted(vlab.API) == sorted(vlab.api.__all__)
    for name in vlab.API:
        assert getattr(vlab, name) is getattr(vlab.api, name)
