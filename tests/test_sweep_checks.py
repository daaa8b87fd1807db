"""A sweep refuses, before any run, the grid values, draws and output times its runs would refuse:
exit status 2, one line naming the file, the key and the allowed range, no output folder, nothing
solved (the runs' scenes are resolved, not run).  A sweep the scene accepts runs every point."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest
from conftest import ROOT, VERIFICATION

from vlab.cli import main
from vlab.core.errors import ConfigError
from vlab.io.config import display_path
from vlab.scenes import KINDS
from vlab.workflows import runner
from vlab.workflows.sweep import Parameter, checks, expand, load_sweep, read_table, sample

CREEP = VERIFICATION / "confined_ramp_creep.toml"
RELAXATION = VERIFICATION / "confined_relaxation.toml"  # strain control: a target of 1 or more is refused
STEPS = ROOT / "rig_configs" / "characterisation" / "unconfined_steps.toml"  # records [0, 1800] s
HEAD = ROOT / "rig_configs" / "characterisation" / "falling_head.toml"
MODEL_G = ROOT / "rig_configs" / "model_G.toml"  # records [0, 12] s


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


@pytest.fixture
def resolves(monkeypatch) -> list:
    """The scenes resolved (validated, budgets checked) by the sweep's checks and its runs."""
    calls: list = []
    real = runner.validate_scene

    def counting(raw, source):
        calls.append(raw)
        return real(raw, source)

    monkeypatch.setattr(runner, "validate_scene", counting)
    return calls


def write_sweep(folder: Path, base: Path, body: str, mode: str = "factorial") -> Path:
    path = folder / "sweep.toml"
    path.write_text(f'base = "{base.as_posix()}"\nmode = "{mode}"\nworkers = 1\n{body}\n', encoding="utf-8")
    return path


def values(start: float, step: float, n: int) -> str:
    return ", ".join(repr(round(start + step * i, 6)) for i in range(n))


HEAD_FIRST = KINDS["falling_head"].record_span(runner.resolve(HEAD)[0]).first  # the first step, 2.5 ms

REFUSED = [
    pytest.param(
        CREEP,
        '[parameters]\n"material.E_MPa" = { values = [0.5, -1.0] }',
        "factorial",
        'parameters."material.E_MPa"',
        ["-1.0 is outside the allowed range: a number in [0.0001, 100000]"],
        id="grid-value-outside-the-schema-range",
    ),
    pytest.param(
        CREEP,
        '[parameters]\n"material.E_MPa" = { factors = [1.0, 1e9] }',
        "factorial",
        'parameters."material.E_MPa"',
        ["is outside the allowed range: a number in [0.0001, 100000]"],
        id="factor-beyond-the-range",
    ),
    pytest.param(
        CREEP,
        '[parameters]\n"material.nu" = [0.1, 0.3, 0.6]\n"material.E_MPa" = [0.4]',
        "one_at_a_time",
        'parameters."material.nu"',
        ["0.6 is outside the allowed range: a number in (-1, 0.5)"],
        id="one-at-a-time-value-outside-the-range",
    ),
    pytest.param(
        RELAXATION,
        '[parameters]\n"load.target" = [0.01, 1.5]',
        "factorial",
        'parameters."load.target"',
        ["1.5 is outside the allowed range for a strain: a number in (0, 1)"],
        id="value-the-scene-refuses-past-its-schema",
    ),
    pytest.param(
        STEPS,
        '[parameters]\n"steps.n_steps" = [5, 40]\n"steps.step_mm" = [0.2, 0.3]',
        "factorial",
        'parameters."steps.step_mm"',
        ["0.5 + 40 x 0.3 = 12.5 mm >= its thickness 10 mm", "the run with steps.n_steps = 40"],
        id="values-refused-only-together",
    ),
    pytest.param(
        CREEP,
        '[fixed]\n"specimen.height_mm" = 0.001\n[parameters]\n"specimen.radius_mm" = [0.001, 10000.0]',
        "factorial",
        'parameters."specimen.radius_mm"',
        ["the run with specimen.radius_mm = 10000.0 is refused", "cannot be meshed"],
        id="geometry-that-cannot-be-meshed",
    ),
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


def test_draws_outside_the_range_are_refused_naming_the_distribution_and_their_count(
    tmp_path: Path, capsys, solves
):
    sweep = write_sweep(
        tmp_path,
        CREEP,
        '[random]\nn = 50\nseed = 4\n[parameters]\n"material.E_MPa" = '
        '{ distribution = "normal", mean = 0.4, sd = 0.5 }',
        "random",
    )
    drawn = sample(Parameter("material.E_MPa", distribution="normal", args={"mean": 0.4, "sd": 0.5}), 50, 4)
    below = sum(v < 1e-4 for v in drawn)
    assert 0 < below < 50
    line = refused_line(capsys, sweep, tmp_path / "out")
    assert f'{display_path(sweep)}: parameters."material.E_MPa".distribution: {below} of the 50 draws' in line
    assert "normal(mean = 0.4, sd = 0.5)" in line and "a number in [0.0001, 100000]" in line
    assert solves == []


def test_output_times_are_checked_against_the_smallest_drawn_end(tmp_path: Path, capsys, solves):
    body = (
        '[random]\nn = 20\nseed = 1\n[parameters]\n"load.t_end_s" = '
        '{ distribution = "uniform", low = 2.0, high = 12.0 }\n[output]\ntimes_s = [1.0, TIME]'
    )
    drawn = sample(Parameter("load.t_end_s", distribution="uniform", args={"low": 2.0, "high": 12.0}), 20, 1)
    shortest = min(drawn)
    assert 2.0 < shortest < 11.0
    sweep = write_sweep(tmp_path, MODEL_G, body.replace("TIME", repr(shortest + 0.5)), "random")
    line = refused_line(capsys, sweep, tmp_path / "out")
    assert f"{display_path(sweep)}: output.times_s[1]: {shortest + 0.5:g} s lies outside" in line
    assert f"load.t_end_s = {shortest!r} (the smallest of its 20 draws)" in line
    # a time inside every drawn record passes
    load_sweep(write_sweep(tmp_path, MODEL_G, body.replace("TIME", repr(shortest - 0.1)), "random"))
    assert solves == []


def test_a_value_the_base_alone_refuses_but_no_run_does_is_accepted(tmp_path: Path):
    # 0.5 + 5 x 2 mm (the base's 5 steps) would compress the 10 mm disc through itself; no run has 5
    sweep = load_sweep(
        write_sweep(tmp_path, STEPS, '[parameters]\n"steps.step_mm" = [2.0]\n"steps.n_steps" = [2, 3]')
    )
    assert [dict(r.values) for r in expand(sweep)] == [
        {"steps.step_mm": 2.0, "steps.n_steps": 2},
        {"steps.step_mm": 2.0, "steps.n_steps": 3},
    ]


def test_a_valid_sweep_runs_every_point_and_resolves_each_once_before(tmp_path: Path, solves, resolves):
    sweep = write_sweep(
        tmp_path,
        CREEP,
        '[parameters]\n"material.E_MPa" = [0.4, 0.5, 0.6]\n"material.k_mm4_Ns" = { factors = [1.0, 2.0] }',
    )
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out)]) == 0
    assert len(solves) == 6  # every point ran
    table = read_table(out / "results.csv")
    assert table["run_id"].nunique() == 6 and len(pd.read_csv(out / "failures.csv")) == 0
    # the base (twice: as it is, with the fixed settings), each run checked once, each run
    assert len(resolves) == 2 + 6 + 6


def test_the_checks_resolve_at_most_the_bound_and_cover_every_grid_value(tmp_path: Path, resolves):
    grid = (
        f'"material.E_MPa" = [{values(0.2, 0.01, 40)}]\n'
        f'"material.k_mm4_Ns" = {{ factors = [{values(0.5, 0.05, 40)}] }}'
    )
    load_sweep(write_sweep(tmp_path, RELAXATION, f'[parameters]\n"load.target" = [0.01, 0.02, 0.03]\n{grid}'))
    assert len(resolves) == 2 + checks.MAX_RESOLVES  # of 3 x 40 x 40 = 4800 runs
    # a bad value that the runs in their order reach only after 3200 runs: a run taking every value
    # of every grid (as many as the longest) finds it third
    resolves.clear()
    sweep = write_sweep(tmp_path, RELAXATION, f'[parameters]\n"load.target" = [0.01, 0.02, 1.5]\n{grid}')
    with pytest.raises(ConfigError) as err:
        load_sweep(sweep)
    assert err.value.key == 'parameters."load.target"' and "a number in (0, 1)" in err.value.message
    assert len(resolves) == 2 + 3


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
