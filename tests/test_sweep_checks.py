"""A sweep refuses, before any run, the output times its runs would refuse: exit status 2, one line
naming the file, the key and the allowed range, no output folder, nothing solved."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest
from conftest import ROOT

from vlab.cli import main
from vlab.io.config import display_path
from vlab.scenes import KINDS
from vlab.workflows import runner
from vlab.workflows.sweep import load_sweep

STEPS = ROOT / "rig_configs" / "characterisation" / "unconfined_steps.toml"  # records [0, 1800] s
HEAD = ROOT / "rig_configs" / "characterisation" / "falling_head.toml"


@pytest.fixture
def solves(monkeypatch) -> list:
    """The runs solved (none should be, for a refused sweep): each a fake two-row record."""
    calls: list = []

    def fake(cfg, source):
        calls.append(cfg)
        traces = pd.DataFrame({"t_s": [0.0, 1e6], "y": [0.0, 1.0]})
        return SimpleNamespace(traces=traces, stats=SimpleNamespace(as_dict=dict))

    monkeypatch.setattr(runner, "execute", fake)
    return calls


def write_sweep(folder: Path, base: Path, body: str, mode: str = "factorial") -> Path:
    path = folder / "sweep.toml"
    path.write_text(f'base = "{base.as_posix()}"\nmode = "{mode}"\nworkers = 1\n{body}\n', encoding="utf-8")
    return path


HEAD_FIRST = KINDS["falling_head"].record_span(runner.resolve(HEAD)[0]).first  # the first step, 2.5 ms

REFUSED = [
    pytest.param(
        STEPS,
        '[parameters]\n"steps.step_mm" = [0.2, 0.3]\n[output]\ntimes_s = [100.0, 2000.0]',
        "factorial",
        "output.times_s[1]",
        ["2000 s lies outside the record of the runs, [0, 1800] s", "allowed: times in [0, 1800] s"],
        id="unconfined-steps-time-after-the-schedule",
    ),
    pytest.param(
        STEPS,
        '[parameters]\n"steps.hold_s" = [300.0, 280.0]\n[output]\ntimes_s = [100.0, 1750.0]',
        "factorial",
        "output.times_s[1]",
        ["[0, 1700] s", "steps.hold_s = 280.0"],
        id="unconfined-steps-time-after-a-varied-schedule",
    ),
    pytest.param(
        HEAD,
        '[parameters]\n"permeameter.repeats" = [2, 3]\n[output]\ntimes_s = [0.0, 100.0]',
        "factorial",
        "output.times_s[0]",
        [f"0 s lies outside [{HEAD_FIRST:g}, ", "the record starts at the first step after the fill"],
        id="falling-head-time-before-the-first-step",
    ),
    pytest.param(
        HEAD,
        '[parameters]\n"permeameter.repeats" = [2, 3]\n[output]\ntimes_s = [100.0, 1e6]',
        "factorial",
        "output.times_s[1]",
        ["1e+06 s lies outside", "known only after solving", "permeameter.repeats = 2"],
        id="falling-head-time-after-the-latest-end",
    ),
]


def refused_line(capsys, sweep: Path, out: Path) -> str:
    """``vlab sweep`` exits 2 with one line (no traceback) and makes no output folder."""
    assert main(["sweep", str(sweep), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert not out.exists()  # refused before anything was written
    return lines[0]


@pytest.mark.parametrize(("base", "body", "mode", "key", "needles"), REFUSED)
def test_a_sweep_refuses_what_its_runs_would_refuse_before_any_run(
    tmp_path: Path, capsys, solves, base: Path, body: str, mode: str, key: str, needles: list[str]
):
    sweep = write_sweep(tmp_path, base, body, mode)
    line = refused_line(capsys, sweep, tmp_path / "out")
    assert line.startswith(f"vlab: error: {display_path(sweep)}: {key}: "), line
    for needle in needles:
        assert needle in line, (needle, line)
    assert solves == []  # refused before anything was solved


def test_times_inside_what_a_kind_knows_of_its_record_pass(tmp_path: Path):
    head = load_sweep(
        write_sweep(
            tmp_path, HEAD, '[parameters]\n"permeameter.repeats" = [2, 3]\n[output]\ntimes_s = [10.0, 100.0]'
        )
    )
    steps = load_sweep(
        write_sweep(
            tmp_path, STEPS, '[parameters]\n"steps.step_mm" = [0.2, 0.3]\n[output]\ntimes_s = [0.0, 1800.0]'
        )
    )
    assert head.times_s == (10.0, 100.0) and steps.times_s == (0.0, 1800.0)


@pytest.mark.slow
def test_the_record_spans_of_the_characterisation_kinds_are_their_runs_records():
    cfg, src = runner.resolve(STEPS, ["steps.n_steps=2", "output.n_times=40"])
    span = KINDS["unconfined_steps"].record_span(cfg)
    t = runner.execute(cfg, src).traces["t_s"].to_numpy()
    assert (span.first, span.last, span.note) == (t[0], t[-1], "") == (0.0, 900.0, "")
    overrides = ["permeameter.repeats=2", 'permeameter.rim="sealed"', "permeameter.h_end_mm=800.0"]
    cfg, src = runner.resolve(HEAD, overrides)
    span = KINDS["falling_head"].record_span(cfg)
    t = runner.execute(cfg, src).traces["t_s"].to_numpy()
    assert span.first == t[0] and t[-1] < span.last and span.note  # the end: a bound, said so
