"""The benchmark's bookkeeping: the Pareto front and the rig error measure (a benchmark measures;
these check that what it reports means what it says)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vlab.workflows.bench import mark_pareto, rig_error


def test_pareto_front_is_exactly_the_non_dominated_points():
    rng = np.random.default_rng(7)
    df = pd.DataFrame(
        {
            "case": rng.choice(["a", "b"], 60),
            "wall_s": rng.uniform(0.1, 5.0, 60),
            "error": 10.0 ** rng.uniform(-5, -1, 60),
        }
    )
    marked = mark_pareto(df)
    for _, g in marked.groupby("case"):
        for _, r in g.iterrows():
            dominated = (
                (g["wall_s"] <= r["wall_s"])
                & (g["error"] <= r["error"])
                & ((g["wall_s"] < r["wall_s"]) | (g["error"] < r["error"]))
            ).any()
            assert r["pareto"] == (not dominated)
    assert "pareto" not in df  # the input is left alone


def test_rig_error_is_relative_to_each_channels_peak():
    """The norm of solver.tolerance: max over time of |error| / max over time of |reference|."""
    t = np.linspace(0.0, 12.0, 50)
    ref = pd.DataFrame(
        {
            "t_s": t,
            "V_mm": 0.5 * (1 - np.exp(-t)),
            **{f"P{i}_kPa": (5.0 - i) * np.exp(-t) for i in range(1, 5)},
        }
    )
    assert rig_error(ref, ref) == 0.0
    off = ref.copy()
    off["P3_kPa"] += 0.02  # 1 % of the P3 peak (2 kPa)
    assert np.isclose(rig_error(off, ref), 0.01)
    off = ref.copy()
    off["V_mm"] *= 1.02
    assert np.isclose(rig_error(off, ref), 0.02)


@pytest.mark.parametrize("script", sorted((Path(__file__).resolve().parents[1] / "benchmarks").glob("*.py")))
def test_benchmark_scripts_import(script):
    """The scripts in benchmarks/ load (their imports follow the layout) and offer a main()."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(script.stem, script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert callable(getattr(module, "main", None))


@pytest.mark.slow  # fresh processes: ~1.5 s
def test_speed_measures_a_whole_command_in_a_fresh_process():
    """The speed part's probe: the exit status of the command, a wall time that includes the
    interpreter's start (more than its own CPU time for a --help), a peak memory read."""
    from vlab.workflows.bench.goals import _measure

    m = _measure(["--help"], 1)
    assert m["exit"] == 0 and m["error"] == ""
    assert 0 < m["cpu_s"] <= m["wall_s"] * 1.5  # one process: CPU cannot exceed the wall by much
    assert 10 < m["max_rss_MB"] < 500
    bad = _measure(["run", "no_such_scene.toml"], 1)
    assert bad["exit"] == 2


@pytest.mark.slow  # fresh processes: ~1.5 s
def test_the_floor_imports_numpy_and_scipy_but_not_vlab():
    """The speed part's floor row is a fresh Python that imports numpy and scipy.sparse.linalg
    and nothing of vlab: it exits 0 and holds more memory than ``vlab --help``, which imports
    neither (the lean start-up)."""
    from vlab.workflows.bench.goals import FLOOR_SCRIPT, _measure

    assert "vlab" not in FLOOR_SCRIPT
    floor, start = _measure([], 1, FLOOR_SCRIPT), _measure(["--help"], 1)
    assert floor["exit"] == 0 and floor["error"] == ""
    assert start["max_rss_MB"] + 5 < floor["max_rss_MB"] < 500


@pytest.mark.slow  # four fresh processes: ~2.7 s
def test_interleaved_measurements_pair_their_runs_by_round():
    """Commands measured together alternate (a, b, a, b): each keeps its own runs, and the
    ratios the goals compare are medians of the ratios within a round, start-up subtracted."""
    from vlab.workflows.bench.goals import _measure_together, _median_ratio

    ok, bad = _measure_together([["--help"], ["run", "no_such_scene.toml"]], 2)
    assert ok["exit"] == 0 and bad["exit"] == 2
    assert len(ok["cpu_runs"]) == len(bad["cpu_runs"]) == 2
    assert ok["cpu_s"] == pytest.approx(sum(ok["cpu_runs"]) / 2)  # the median of two runs
    assert _median_ratio([3.0, 5.0, 90.0], [2.0, 3.0, 5.0], 1.0) == 2.0  # (2/1, 4/2, 89/4): the middle
    assert np.isnan(_median_ratio([], []))
