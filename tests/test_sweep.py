"""Parameter studies (issue 7): sweep files, serial / process-pool / Dask runs giving the same
table, resumption, failures recorded, random samples, and the shipped meniscus study."""

from __future__ import annotations

import importlib.util
import json
import logging
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import (
    CREEP_FAILING_SWEEP,
    CREEP_SWEEP,
    CREEP_SWEEP_SCENE,
    CREEP_SWEEP_TIMES,
    ROOT,
    failing_at_nu,
)

from vlab.cli import main
from vlab.core.errors import ConfigError, OutputError
from vlab.io.config import display_path, parse_override, toml_literal
from vlab.io.output import config_hash
from vlab.report.sweep_plots import plot_sweep
from vlab.workflows import runner
from vlab.workflows.sweep import (
    DaskExecutor,
    ProcessExecutor,
    SerialExecutor,
    checks,
    expand,
    load_sweep,
    read_table,
    run_id,
    run_sweep,
)

CREEP, TIMES, SMALL = CREEP_SWEEP_SCENE, CREEP_SWEEP_TIMES, CREEP_SWEEP


def write(folder: Path, text: str, name: str = "sweep.toml") -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture
def count_runs(monkeypatch):
    """Counts the solves of in-process (serial) runs; ``stop_after`` interrupts like Ctrl-C."""
    calls = {"n": 0, "stop_after": None}
    real = runner.execute

    def counting(cfg, source):
        if calls["stop_after"] is not None and calls["n"] >= calls["stop_after"]:
            raise KeyboardInterrupt
        calls["n"] += 1
        return real(cfg, source)

    monkeypatch.setattr(runner, "execute", counting)
    return calls


@pytest.mark.slow
def test_serial_process_pool_and_dask_give_the_same_table(tmp_path: Path):
    from dask.distributed import LocalCluster

    sweep = write(tmp_path, SMALL)
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "serial"), "--workers", "1"]) == 0
    pool = run_sweep(sweep, tmp_path / "pool", executor=ProcessExecutor(2), progress=False)
    with LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None, silence_logs=logging.ERROR
    ) as cluster:
        dask = run_sweep(sweep, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)

    serial = read_table(tmp_path / "serial" / "results.csv")
    assert len(serial) == 4 * len(TIMES)  # 2 x 2 runs, one row per output time
    assert list(serial.columns) == [
        "run_id",
        "material.E_MPa",
        "material.k_mm4_Ns",
        "t_s",
        "u_top_mm",
        "p_bottom_MPa",
        "sigma_top_MPa",
    ]
    assert sorted(serial["material.k_mm4_Ns"].unique()) == [1e-3, 2e-3]  # factors of the base 1e-3
    # sorted by run, then time; the values are the interpolated traces of each run
    assert serial["run_id"].is_monotonic_increasing
    pd.testing.assert_frame_equal(serial, read_table(tmp_path / "pool" / "results.csv"))
    pd.testing.assert_frame_equal(serial, read_table(tmp_path / "dask" / "results.csv"))
    pd.testing.assert_frame_equal(pool.table, dask.table)
    assert pool.record["executor"] == {"kind": "process_pool", "workers": 2}
    assert dask.record["executor"]["kind"] == "dask"
    for res in (pool, dask):
        assert res.record["counts"]["executed"] == 4 and res.record["counts"]["failures"] == 0

    # one row checked against a bare solve of the same experiment
    row = serial.iloc[0]
    cfg, src = runner.resolve(
        CREEP,
        [
            "output.n_times=50",
            f"material.E_MPa={toml_literal(row['material.E_MPa'])}",
            f"material.k_mm4_Ns={toml_literal(row['material.k_mm4_Ns'])}",
        ],
    )
    tr = runner.execute(cfg, src).traces
    assert row["t_s"] == TIMES[0]
    assert row["u_top_mm"] == np.interp(TIMES[0], tr["t_s"], tr["u_top_mm"])
    rec = json.loads((tmp_path / "serial" / "sweep.json").read_text())
    assert rec["status"] == "complete" and rec["counts"]["planned"] == 4
    assert "dask" in rec["versions"] and rec["throughput_runs_per_min"] > 0
    base_cfg = rec["base_config"]
    assert base_cfg["kind"] == "confined_compression" and base_cfg["output"]["n_times"] == 50
    # each part records its run as run.json would: the resolved config, its seed, the solver's cost
    part = json.loads((tmp_path / "serial" / "parts" / f"{row['run_id']}.json").read_text())
    assert part["config"]["material"]["E_MPa"] == row["material.E_MPa"] and part["seed"] == cfg.get("seed")
    assert part["config_hash"] == config_hash(cfg) and part["solver"]["steps"] > 0
    assert not list((tmp_path / "serial").rglob(".*tmp"))  # atomic writes left no temporaries


@pytest.mark.slow
def test_resume_after_interruption_loses_nothing_and_repeats_nothing(tmp_path: Path, count_runs):
    sweep = write(tmp_path, SMALL)
    clean = run_sweep(sweep, tmp_path / "clean", workers=1, progress=False).table
    clean_file = read_table(tmp_path / "clean" / "results.csv")
    count_runs["n"] = 0

    out = tmp_path / "out"
    count_runs["stop_after"] = 2  # Ctrl-C during the third run
    with pytest.raises(KeyboardInterrupt):
        run_sweep(sweep, out, workers=1, progress=False)
    assert count_runs["n"] == 2
    assert len(list((out / "parts").glob("*.json"))) == 2  # the finished runs are kept
    rec = json.loads((out / "sweep.json").read_text())
    assert rec["status"] == "interrupted" and rec["counts"]["in_table"] == 2

    count_runs.update(n=0, stop_after=None)
    res = run_sweep(sweep, out, workers=1, progress=False)
    assert count_runs["n"] == 2  # only the two runs not done before
    assert res.record["counts"]["already_done"] == 2 and res.record["counts"]["executed"] == 2
    pd.testing.assert_frame_equal(res.table, clean)
    pd.testing.assert_frame_equal(read_table(out / "results.csv"), clean_file)

    # the final table and one part lost: exactly that run is repeated
    (out / "results.csv").unlink()
    next((out / "parts").glob("*.json")).unlink()
    count_runs["n"] = 0
    res = run_sweep(sweep, out, workers=1, progress=False)
    assert count_runs["n"] == 1
    pd.testing.assert_frame_equal(read_table(out / "results.csv"), clean_file)

    # nothing left to do
    count_runs["n"] = 0
    assert run_sweep(sweep, out, workers=1, progress=False).record["counts"]["executed"] == 0
    assert count_runs["n"] == 0

    # the folder of another sweep (other fixed settings) is refused, not mixed
    other = write(tmp_path, SMALL.replace('"output.n_times" = 50', '"output.n_times" = 60'), "other.toml")
    with pytest.raises(OutputError, match="different sweep"):
        run_sweep(other, out, workers=1, progress=False)


@pytest.mark.slow
def test_a_failing_run_is_recorded_and_the_others_complete(tmp_path: Path, count_runs, monkeypatch):
    sweep = write(tmp_path, CREEP_FAILING_SWEEP)
    monkeypatch.setattr(runner, "execute", failing_at_nu(runner.execute))  # the counting one
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1"]) == 1  # some runs failed
    table = read_table(out / "results.csv")
    failures = pd.read_csv(out / "failures.csv")
    assert sorted(table["material.nu"].unique()) == [0.1, 0.3]
    assert len(failures) == 1 and failures["material.nu"].iloc[0] == 0.45
    assert failures["error"].iloc[0] == "SolverError: no convergence at t = 12 s"
    assert failures["run_id"].iloc[0] == run_id(["material.nu=0.45"])
    assert count_runs["n"] == 2  # the two runs that solved

    # a rerun retries the failure only (and records it again); --no-retry skips it
    res = run_sweep(sweep, out, workers=1, progress=False)
    c = res.record["counts"]
    assert (c["already_done"], c["retried_failures"], c["executed"], c["failures"]) == (2, 1, 1, 1)
    res = run_sweep(sweep, out, workers=1, progress=False, retry_failed=False)
    assert res.record["counts"]["executed"] == 0 and len(res.failures) == 1

    # any exception in a run is a failure with its type and message
    def broken(cfg, source):
        raise RuntimeError("solver diverged")

    monkeypatch.setattr(runner, "execute", broken)
    res = run_sweep(sweep, tmp_path / "broken", workers=1, progress=False)
    assert len(res.table) == 0 and len(res.failures) == 3
    assert (res.failures["error"] == "RuntimeError: solver diverged").all()


BAD = [
    ('"material.G_MPa" = [1.0]', 'parameters."material.G_MPa"', "unknown scene path"),
    ('"materail.E_MPa" = [1.0]', 'parameters."materail.E_MPa"', "unknown scene path"),
    ('"material" = { values = [1.0] }', 'parameters."material"', "is a table of the scene"),
    ('"material.E_MPa" = { values = [] }', 'parameters."material.E_MPa".values', "non-empty list"),
    ('"material.E_MPa" = { factors = [] }', 'parameters."material.E_MPa".factors', "non-empty list"),
    ('"material.E_MPa" = { factors = [-1.0] }', 'parameters."material.E_MPa".factors[0]', "outside"),
    ('"material.E_MPa" = { valeus = [1.0] }', 'parameters."material.E_MPa".valeus', "unknown key"),
    ('"material.E_MPa" = { values = [1.0], factors = [2.0] }', 'parameters."material.E_MPa"', "either"),
    ('"material.E_MPa" = { values = [1.0, 1.0] }', 'parameters."material.E_MPa"', "duplicate"),
    (
        '"material.E_MPa" = { values = [0.5, -1.0] }',
        'parameters."material.E_MPa"',
        "-1.0 is outside the allowed range: a number in [0.0001, 100000]",
    ),
    (
        '"material.nu" = [0.1, 0.6]\n"material.E_MPa" = [0.4]',
        'parameters."material.nu"',
        "0.6 is outside the allowed range: a number in (-1, 0.5)",
    ),
    (
        '"material.E_MPa" = { distribution = "normal", mean = 1.0, sd = 0.1 }',
        'parameters."material.E_MPa".distribution',
        "mode = 'random'",
    ),
    (
        '"solver.time_integration" = { factors = [2.0] }',
        'parameters."solver.time_integration".factors',
        "real-valued reference",
    ),
]


@pytest.mark.parametrize("line,key,what", BAD)
def test_bad_parameters_name_the_key(tmp_path: Path, line: str, key: str, what: str):
    sweep = write(tmp_path, f'base = "{CREEP.as_posix()}"\nmode = "factorial"\n[parameters]\n{line}\n')
    with pytest.raises(ConfigError) as err:
        load_sweep(sweep)
    assert err.value.key == key and what in err.value.message, str(err.value)
    assert err.value.source == display_path(sweep)  # never absolute


BAD_RANDOM = [
    (
        '"material.E_MPa" = { distribution = "gamma", mean = 1.0 }',
        'parameters."material.E_MPa".distribution',
        "'gamma' is not allowed",
    ),
    (
        '"material.E_MPa" = { distribution = "lognormal", median = -0.4, cv = 0.1 }',
        'parameters."material.E_MPa".median',
        "outside the allowed range",
    ),
    (
        '"material.E_MPa" = { distribution = "lognormal", median = 0.4 }',
        'parameters."material.E_MPa".cv',
        "missing required key",
    ),
    (
        '"material.E_MPa" = { distribution = "normal", mean = 0.4, cv = 0.1 }',
        'parameters."material.E_MPa".cv',
        "unknown key",
    ),
    (
        '"material.E_MPa" = { distribution = "uniform", low = 0.5, high = 0.4 }',
        'parameters."material.E_MPa".high',
        "above low",
    ),
    ('"material.E_MPa" = { values = [0.4] }', 'parameters."material.E_MPa"', "needs distribution"),
]


@pytest.mark.parametrize("line,key,what", BAD_RANDOM)
def test_bad_distributions_name_the_key(tmp_path: Path, line: str, key: str, what: str):
    sweep = write(
        tmp_path, f'base = "{CREEP.as_posix()}"\nmode = "random"\n[random]\nn = 3\n[parameters]\n{line}\n'
    )
    with pytest.raises(ConfigError) as err:
        load_sweep(sweep)
    assert err.value.key == key and what in err.value.message, str(err.value)


@pytest.mark.parametrize(
    "text,key",
    [
        ('mode = "latin_hypercube"\n[parameters]\n"material.nu" = [0.1]', "mode"),
        ('mode = "factorial"\ncolour = "red"\n[parameters]\n"material.nu" = [0.1]', "colour"),
        ('mode = "factorial"\n[parameters]', "parameters"),
        (
            'mode = "random"\n[parameters]\n'
            '"material.nu" = { distribution = "uniform", low = 0.1, high = 0.2 }',
            "random.n",
        ),
        ('mode = "factorial"\n[random]\nn = 3\n[parameters]\n"material.nu" = [0.1]', "random"),
        (
            'mode = "factorial"\n[fixed]\n"material.nu" = 0.7\n[parameters]\n"material.E_MPa" = [0.4]',
            'fixed."material.nu"',
        ),
        ('mode = "factorial"\n[parameters]\n"material.nu" = [0.1]\n[output]\ntimes_s = []', "output.times_s"),
        ('mode = "one_at_a_time"\n[parameters]\n"material.nu" = [0.1, 0.6]', 'parameters."material.nu"'),
        (
            'mode = "random"\n[random]\nn = 20\n[parameters]\n'
            '"material.nu" = { distribution = "normal", mean = 0.45, sd = 0.1 }',
            'parameters."material.nu".distribution',
        ),
        (
            'mode = "factorial"\n[parameters]\n"material.nu" = [0.1]\n[output]\nformat = "xlsx"',
            "output.format",
        ),
    ],
)
def test_bad_sweep_files_exit_2_via_the_cli(tmp_path: Path, capsys, text: str, key: str):
    sweep = write(tmp_path, f'base = "{CREEP.as_posix()}"\n{text}\n')
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{display_path(sweep)}: {key}:" in err[0], err
    assert not out.exists()  # checked before anything is written


def test_unknown_base_and_bad_workers_exit_2(tmp_path: Path, capsys):
    sweep = write(tmp_path, 'base = "nowhere.toml"\nmode = "factorial"\n[parameters]\n"seed" = [1]\n')
    assert main(["sweep", str(sweep)]) == 2
    assert "base: " in capsys.readouterr().err
    sweep = write(tmp_path, SMALL)
    assert main(["sweep", str(sweep), "--workers", "0", "--out", str(tmp_path / "o")]) == 2
    assert "--workers" in capsys.readouterr().err


@pytest.mark.slow
def test_random_samples_are_seeded_and_follow_their_distributions(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(checks, "MAX_RESOLVES", 4)  # the samples, not the runs' scenes (test_sweep_checks)

    def sweep_file(seed: int, n: int, extra: str = "") -> Path:
        return write(
            tmp_path,
            f"""
base = "{(ROOT / "rig_configs" / "model_F.toml").as_posix()}"
mode = "random"
[random]
n = {n}
seed = {seed}
[parameters]
"disc.E_MPa" = {{ distribution = "lognormal", median = 0.4, cv = 0.1 }}
"load.level_N" = {{ distribution = "uniform", low = 1.0, high = 2.0 }}
"seed" = {{ distribution = "integers", low = 0, high = 9 }}
{extra}
""",
            f"random_{seed}_{n}.toml",
        )

    n = 4000
    a = expand(load_sweep(sweep_file(7, n)))
    b = expand(load_sweep(sweep_file(7, n)))
    c = expand(load_sweep(sweep_file(8, n)))
    assert [r.values for r in a] == [r.values for r in b] and [r.run_id for r in a] == [r.run_id for r in b]
    assert [r.values for r in a] != [r.values for r in c]
    e = np.array([r.values["disc.E_MPa"] for r in a])
    sigma = math.sqrt(math.log1p(0.1**2))
    se_median = 1.2533 * sigma * 0.4 / math.sqrt(n)  # standard error of a sample median
    assert abs(np.median(e) - 0.4) < 4 * se_median
    assert abs(np.std(np.log(e)) / sigma - 1) < 0.05  # the log sd of a cv of 0.1
    level = np.array([r.values["load.level_N"] for r in a])
    assert level.min() >= 1.0 and level.max() <= 2.0 and abs(level.mean() - 1.5) < 4 * (1 / math.sqrt(12 * n))
    seeds = {r.values["seed"] for r in a}
    assert seeds == set(range(10)) and all(type(s) is int for s in seeds)
    # every value goes to the run exactly, as a --set item
    for r in a[:50]:
        for item in r.overrides:
            path, value = item.split("=", 1)
            assert parse_override(item)[1] == r.values[path]
    # a parameter added later leaves the others' samples as they were
    more = '"meniscus.nu" = { distribution = "normal", mean = 0.3, sd = 0.01 }'
    d = expand(load_sweep(sweep_file(7, n, more)))
    assert [r.values["disc.E_MPa"] for r in d] == list(e)


@pytest.mark.slow
def test_random_sweep_runs_with_the_sampled_values(tmp_path: Path):
    sweep = write(
        tmp_path,
        f"""
base = "{CREEP.as_posix()}"
mode = "random"
[random]
n = 2
seed = 3
[fixed]
"output.n_times" = 50
[parameters]
"material.E_MPa" = {{ distribution = "lognormal", median = 0.5, cv = 0.2 }}
""",
    )
    runs = expand(load_sweep(sweep))
    res = run_sweep(sweep, tmp_path / "out", workers=1, progress=False)
    table = read_table(tmp_path / "out" / "results.csv")
    assert sorted(table["material.E_MPa"].unique()) == sorted(r.values["material.E_MPa"] for r in runs)
    assert table.groupby("run_id").size().tolist() == [50, 50]  # no output.times_s: every output time
    pd.testing.assert_frame_equal(table, res.table)


def test_one_at_a_time_varies_one_parameter_around_the_reference(tmp_path: Path):
    sweep = write(
        tmp_path,
        f"""
base = "{(ROOT / "rig_configs" / "model_G.toml").as_posix()}"
mode = "one_at_a_time"
[parameters]
"meniscus.E_MPa" = {{ factors = [0.5, 1.0, 2.0] }}
"meniscus.k_mm4_Ns" = {{ factors = [0.5, 1.0, 2.0] }}
"load.level_N" = [0.75, 1.5, 2.25]
""",
    )
    runs = expand(load_sweep(sweep))
    centre = {"meniscus.E_MPa": 0.4, "meniscus.k_mm4_Ns": 22.5, "load.level_N": 1.5}
    assert len(runs) == 7  # 3 x 3 points, the centre once
    for r in runs:
        assert sum(r.values[p] != centre[p] for p in centre) <= 1
    assert centre in [dict(r.values) for r in runs]


def test_override_literals_read_back_exactly():
    for v in (0.1 + 0.2, 1e-300, 1e22, 5e-324, -0.0, 12.25, 7, -3, True, "bdf2", 'a "quoted" \\ name'):
        assert parse_override(f"x={toml_literal(v)}")[1] == v
        assert type(parse_override(f"x={toml_literal(v)}")[1]) is type(v)


def test_shipped_meniscus_study_expands_to_models_g_h_i(tmp_path: Path):
    sweep = load_sweep(ROOT / "rig_configs" / "sweeps" / "meniscus_study.toml")
    assert sweep.base == (ROOT / "rig_configs" / "model_G.toml").resolve()
    assert sweep.mode == "factorial" and sweep.times_s == (0.8, 1.72, 2.5, 3.5, 5.0, 12.0)
    runs = expand(sweep)
    points = {(r.values["meniscus.E_MPa"], r.values["meniscus.k_mm4_Ns"]) for r in runs}
    assert len(runs) == 9 and len(points) == 9
    assert {(0.4, 22.5), (0.2, 45.0), (0.8, 12.25)} <= points  # models G, H, I (001 Table 4)
    for model, point in (("H", (0.2, 45.0)), ("I", (0.8, 12.25))):  # the same scene as the shipped file
        cfg_model, _ = runner.resolve(ROOT / "rig_configs" / f"model_{model}.toml")
        cfg_run, _ = runner.resolve(
            sweep.base, [f"meniscus.E_MPa={point[0]!r}", f"meniscus.k_mm4_Ns={point[1]!r}"]
        )
        assert cfg_run["meniscus"] == cfg_model["meniscus"] and cfg_run["disc"] == cfg_model["disc"]

    # the report's figure: P1 at T2 and V(12 s) against meniscus E, one line per k
    rows = [
        {
            "run_id": r.run_id,
            **r.values,
            "t_s": t,
            "P1_kPa": 1 / r.values["meniscus.E_MPa"],
            "V_mm": 0.05 / r.values["meniscus.E_MPa"],
        }
        for r in runs
        for t in sweep.times_s
    ]
    fig = plot_sweep(
        pd.DataFrame(rows),
        "meniscus.E_MPa",
        ["P1_kPa", "V_mm"],
        t_s=[1.72, 12.0],
        group="meniscus.k_mm4_Ns",
        logx=True,
        labels={"H": {"meniscus.E_MPa": 0.2, "meniscus.k_mm4_Ns": 45.0}},
    )
    assert len(fig.axes) == 2 and all(len(ax.lines) == 3 for ax in fig.axes)
    assert fig.axes[0].get_ylabel() == "P1_kPa at t = 1.72 s"
    assert [t.get_text() for t in fig.axes[0].texts] == ["H"]
    fig.savefig(tmp_path / "meniscus.png")
    assert (tmp_path / "meniscus.png").stat().st_size > 1000


def test_parquet_output_or_a_clear_error_without_pyarrow(tmp_path: Path):
    sweep = write(tmp_path, SMALL.replace("[output]", '[output]\nformat = "parquet"'))
    if importlib.util.find_spec("pyarrow") is None:
        with pytest.raises(ConfigError, match="needs pyarrow") as err:
            load_sweep(sweep)
        assert err.value.key == "output.format"
        return
    res = run_sweep(sweep, tmp_path / "out", workers=1, progress=False)
    pd.testing.assert_frame_equal(read_table(tmp_path / "out" / "results.parquet"), res.table)


def test_executors_are_pluggable():
    assert SerialExecutor().describe()["kind"] == "serial"
    assert DaskExecutor("tcp://example:8786").describe() == {
        "kind": "dask",
        "scheduler": "tcp://example:8786",
    }
