"""The report of a sweep folder (``vlab report <sweep folder>``, vlab.report.sweep_pages): its pages
for factorial, one-at-a-time and random sweeps of any scene kind, the panels' data against the
results table, the failures page, the bounds of a large sweep, and the folders it refuses.

Small verification sweeps are run here (a few solves of a fraction of a second each); the large
sweeps and the unusual designs are folders written here and sealed as vlab seals them."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
import pytest
from conftest import (
    CREEP_FAILING_SWEEP,
    CREEP_SWEEP,
    CREEP_SWEEP_SCENE,
    CREEP_SWEEP_TIMES,
    FAILING_NU,
    ROOT,
    failing_at_nu,
)

from vlab.cli import main
from vlab.io.config import display_path
from vlab.io.folders import seal
from vlab.report import layout as rp
from vlab.report.build import build_report
from vlab.report.readers import read_sweep_folder, source_kind
from vlab.report.sweep_pages import PANELS_PER_PAGE, result_page, result_plan, sweep_pages
from vlab.workflows import runner
from vlab.workflows.sweep import expand, load_sweep, read_sweep, read_table, run_id, run_sweep, write_table

pymupdf = pytest.importorskip("pymupdf")
# a page that cannot be drawn becomes a placeholder page and a warning: here that is a failure
pytestmark = pytest.mark.filterwarnings("error:report page")

CREEP, TIMES, SMALL = CREEP_SWEEP_SCENE, CREEP_SWEEP_TIMES, CREEP_SWEEP
RANDOM = f"""
base = "{CREEP.as_posix()}"
mode = "random"
[random]
n = 3
seed = 5
[fixed]
"output.n_times" = 50
[parameters]
"material.E_MPa" = {{ distribution = "lognormal", median = 0.5, cv = 0.2 }}
[output]
times_s = [200.0, 4200.0]
"""
FAILING = CREEP_FAILING_SWEEP
SAME = 1e-8  # relative spread under which a column is the same in every run (the pages' rule)


def _sweep(base: Path, name: str, text: str) -> Path:
    base.mkdir(parents=True, exist_ok=True)
    (base / f"{name}.toml").write_text(text, encoding="utf-8")
    out = base / name
    with pytest.MonkeyPatch.context() as mp:  # the runs are in this process (workers=1)
        mp.setattr(runner, "execute", failing_at_nu(runner.execute))
        run_sweep(base / f"{name}.toml", out, workers=1, progress=False)
    return out


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory) -> dict[str, Path]:
    """The three small verification sweeps (9 solves in all, one more that fails)."""
    base = tmp_path_factory.mktemp("sweeps")
    return {
        name: _sweep(base, name, text)
        for name, text in (("small", SMALL), ("random", RANDOM), ("failing", FAILING))
    }


def _texts(pdf: Path) -> list[str]:
    with pymupdf.open(pdf) as doc:
        return [p.get_text() for p in doc]


def _varying(table: pd.DataFrame, paths: list[str]) -> dict[float, list[str]]:
    """The trace columns that vary across the runs at each output time held by two runs or more."""
    traces = [c for c in table.columns if c not in ("run_id", "t_s", *paths)]
    out = {}
    for t, at in table.groupby("t_s"):
        if at["run_id"].nunique() < 2:
            continue
        cols = [c for c in traces if np.ptp(at[c]) > SAME * np.abs(at[c]).max()]
        if cols:
            out[float(t)] = cols
    return out


def _expected_pages(folder: Path) -> int:
    """Summary, runs, the result pages of every output time at which something varies (a sweep
    of at most six such times: all are drawn), the failures page if a run failed."""
    rec = json.loads((folder / "sweep.json").read_text())
    table = read_table(folder / rec["outputs"]["table"])
    varying = _varying(table, list(rec["sweep"]["parameters"]))
    assert 0 < len(varying) <= 6
    results = sum(math.ceil(len(cols) / PANELS_PER_PAGE) for cols in varying.values())
    failed = len(pd.read_csv(folder / "failures.csv"))
    return 2 + results + (1 if failed else 0)


def _report(folder: Path, tmp_path: Path) -> list[str]:
    pdf = tmp_path / f"{folder.name}.pdf"
    assert main(["report", str(folder), "--out", str(pdf)]) == 0
    texts = _texts(pdf)
    for i, text in enumerate(texts, 1):
        assert f"page {i} of {len(texts)}" in text
    return texts


# ------------------------------------------------------------------------------- small sweeps


def test_factorial_sweep_report_pages(sweeps, tmp_path: Path):
    folder = sweeps["small"]
    texts = _report(folder, tmp_path)
    table = read_table(folder / "results.csv")
    varying = _varying(table, ["material.E_MPa", "material.k_mm4_Ns"])
    assert len(texts) == _expected_pages(folder) == 2 + len(varying)  # <= 3 columns: a page per time
    summary, runs = texts[0], texts[1]
    assert "Summary: parameter sweep" in summary and "E and k of the confined creep" in summary
    words = " ".join(summary.split())
    assert (
        "model outputs of vlab's finite-element solver (virtual experiments, one per run), not measurements"
        in words
    )
    assert "confined_compression" in summary and "4 planned: 4 succeeded, 0 failed" in summary
    rec = read_sweep(folder)
    assert rec["base_config_hash"] in summary and "serial" in summary
    assert "Runs: varied values and status" in runs
    assert set(re.findall(r"\b[0-9a-f]{12}\b", runs)) >= set(table["run_id"])
    titles = [re.search(r"Results at t = (\S+) s", t).group(1) for t in texts[2:]]
    assert titles == [f"{t:g}" for t in sorted(varying)]
    with pymupdf.open(tmp_path / "small.pdf") as doc:
        assert rec["base_config_hash"] in doc.metadata["keywords"]
        assert doc.metadata["title"] == "vlab sweep report: small"


def test_result_panels_hold_the_tables_values(sweeps):
    res = read_sweep_folder(sweeps["small"])
    plan = result_plan(res)
    x, group = "material.E_MPa", "material.k_mm4_Ns"
    varying = _varying(res.table, [x, group])
    assert [t for t, _, _ in plan.drawn] == sorted(varying)
    with matplotlib.rc_context(rp.RC):
        for t, cols, constant in plan.drawn:
            fig = result_page(res, plan, t)
            assert len(fig.axes) == len(cols) == len(varying[t])
            at = res.table[res.table["t_s"] == t]
            for ax, col in zip(fig.axes, cols):
                assert ax.get_title() == f"{col} at t = {t:g} s" and ax.get_xlabel() == f"{x} (MPa)"
                assert ax.get_ylabel().startswith(col + " (")  # the unit, from the column's name
                ks = sorted(at[group].unique())
                assert len(ax.lines) == len(ks) == 2  # factorial, two paths: a line per k
                for line, k in zip(ax.lines, ks):
                    rows = at[at[group] == k].sort_values(x)
                    assert line.get_label() == f"{group} = {k:g}" and line.get_linestyle() != "None"
                    np.testing.assert_array_equal(line.get_xdata(), rows[x].to_numpy())
                    np.testing.assert_array_equal(line.get_ydata(), rows[col].to_numpy())
            for c in constant:  # named in the note with their one value
                assert np.ptp(at[c]) <= SAME * np.abs(at[c]).max()
                assert any(c in t.get_text() for t in fig.texts)


def test_random_sweep_report_draws_markers_at_the_samples(sweeps, tmp_path: Path):
    folder = sweeps["random"]
    texts = _report(folder, tmp_path)
    assert len(texts) == _expected_pages(folder)
    assert "random: n = 3, seed = 5" in texts[0] and "lognormal: median = 0.5, cv = 0.2" in texts[0]
    res = read_sweep_folder(folder)
    sampled = sorted(r.values["material.E_MPa"] for r in expand(load_sweep(folder.parent / "random.toml")))
    plan = result_plan(res)
    assert plan.drawn
    for t, cols, _ in plan.drawn:
        fig = result_page(res, plan, t)
        assert len(fig.axes) == len(cols)
        at = res.table[res.table["t_s"] == t].sort_values("material.E_MPa")
        for ax, col in zip(fig.axes, cols):
            (line,) = ax.lines  # no grouping
            assert line.get_linestyle() == "None" and line.get_marker() == "o"  # markers alone
            assert list(line.get_xdata()) == sampled
            np.testing.assert_array_equal(line.get_ydata(), at[col].to_numpy())
        assert any("markers alone, no lines" in t.get_text() for t in fig.texts)


@pytest.mark.slow  # draws a whole sweep report: ~2.5 s
def test_a_failed_run_gets_the_failures_page(sweeps, tmp_path: Path):
    folder = sweeps["failing"]
    texts = _report(folder, tmp_path)
    failures = pd.read_csv(folder / "failures.csv", dtype={"run_id": str})
    assert len(failures) == 1
    assert len(texts) == _expected_pages(folder)
    bad = run_id([f"material.nu={FAILING_NU}"])
    assert failures["run_id"].iloc[0] == bad
    assert "Failed runs" in texts[-1] and bad in texts[-1] and "no convergence at t = 12 s" in texts[-1]
    assert "1 failed run" in texts[-1]
    assert bad in texts[1] and "failed:" in texts[1]  # the runs page too
    assert "3 planned: 2 succeeded, 1 failed" in texts[0]
    # one path, one at a time: one line through the runs
    res = read_sweep_folder(folder)
    plan = result_plan(res)
    ax = result_page(res, plan, plan.drawn[0][0]).axes[0]
    assert len(ax.lines) == 1 and ax.lines[0].get_linestyle() == "-"
    assert list(ax.lines[0].get_xdata()) == [0.1, 0.3]


# ------------------------------------------------------------------------------- refused


def test_a_tampered_sweep_folder_is_refused_via_the_cli(sweeps, tmp_path: Path, capsys):
    folder = tmp_path / "tampered"
    shutil.copytree(sweeps["small"], folder)
    table = pd.read_csv(folder / "results.csv", dtype={"run_id": str})
    table.loc[0, "u_top_mm"] *= 2.0
    table.to_csv(folder / "results.csv", index=False)
    capsys.readouterr()
    assert main(["report", str(folder), "--out", str(tmp_path / "x.pdf")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and display_path(folder) in err and "results.csv" in err
    assert not (tmp_path / "x.pdf").exists()


@pytest.mark.parametrize("edit", ["text", "inf", "drop"])
def test_a_table_edited_and_sealed_again_is_refused(sweeps, tmp_path: Path, capsys, edit):
    folder = tmp_path / "edited"
    shutil.copytree(sweeps["small"], folder)
    table = pd.read_csv(folder / "results.csv", dtype={"run_id": str})
    if edit == "drop":
        table = table.drop(columns=["material.k_mm4_Ns"])
    else:
        table["p_bottom_MPa"] = table["p_bottom_MPa"].astype(object)
        table.loc[2, "p_bottom_MPa"] = "abc" if edit == "text" else float("inf")
    table.to_csv(folder / "results.csv", index=False)
    seal(folder, "sweep.json")  # the record matches again: only the table's check catches it
    capsys.readouterr()
    assert main(["report", str(folder), "--out", str(tmp_path / "x.pdf")]) == 2
    err = capsys.readouterr().err
    want = (
        "has no column 'material.k_mm4_Ns'"
        if edit == "drop"
        else "column 'p_bottom_MPa' holds a non-numeric or non-finite value (row 3)"
    )
    assert want in err and err.count("\n") == 1 and not (tmp_path / "x.pdf").exists()


def test_out_inside_the_sweep_folder_is_refused(sweeps, tmp_path: Path, capsys):
    folder = sweeps["small"]
    capsys.readouterr()
    assert main(["report", str(folder), "--out", str(folder / "report.pdf")]) == 2
    err = capsys.readouterr().err
    assert "inside the folder" in err and err.count("\n") == 1
    assert not (folder / "report.pdf").exists()
    read_sweep(folder)  # the folder still matches its record


def test_a_study_folder_with_its_nested_sweep_is_still_a_study(tmp_path: Path):
    study = tmp_path / "study"
    (study / "meniscus_study").mkdir(parents=True)
    (study / "study.json").write_text("{}")
    (study / "meniscus_study" / "sweep.json").write_text("{}")
    assert source_kind(study) == "study"
    assert source_kind(study / "meniscus_study") == "sweep"


# ------------------------------------------------------------------------------- written folders


def fake_sweep(
    folder: Path,
    mode: str,
    paths: dict[str, dict],
    points: list[dict],
    times: list[float],
    n_columns: int,
    failed: int = 0,
) -> Path:
    """A sweep folder as vlab writes it (the tables by write_table, the record sealed), with made-up
    traces: column j at time t is (j + 1) * t * (the first varied value) + the run's number / 1000."""
    (folder / "parts").mkdir(parents=True)
    first = next(iter(paths))
    rows, fails = [], []
    for i, point in enumerate(points):
        rid = f"{i:012x}"
        if i < failed:
            fails.append({"run_id": rid, **point, "error": f"RuntimeError: solver diverged (run {i}) " * 3})
            continue
        for t in times:
            traces = {f"c{j}_kPa": (j + 1) * t * point[first] + i / 1000 for j in range(n_columns)}
            rows.append({"run_id": rid, **point, "t_s": t, **traces, "F_N": 1.5})
    write_table(folder / "results.csv", pd.DataFrame(rows))
    write_table(folder / "failures.csv", pd.DataFrame(fails, columns=["run_id", *paths, "error"]))
    rec = {
        "vlab_sweep": 1,
        "status": "complete",
        "command": ["vlab", "sweep", "made_here.toml"],
        "sweep": {
            "source": "made_here.toml",
            "base": "rig_configs/model_G.toml",
            "mode": mode,
            "parameters": paths,
            "random": {"n": len(points), "seed": 1} if mode == "random" else None,
            "output": {"times_s": times, "format": "csv"},
        },
        "base_config_hash": "0123456789abcdef",
        "base_config": {"kind": "indentation_rig"},
        "executor": {"kind": "serial", "workers": 1},
        "versions": {"vlab": "test"},
        "counts": {"planned": len(points)},
        "outputs": {"table": "results.csv", "failures": "failures.csv", "parts": "parts/"},
    }
    (folder / "sweep.json").write_text(json.dumps(rec))
    seal(folder, "sweep.json")
    return folder


@pytest.mark.slow  # 8-15 s: a 40-run sweep's pages
def test_a_large_sweep_is_shown_in_bounded_pages(tmp_path: Path):
    rng = np.random.default_rng(3)
    paths = {p: {"distribution": "uniform", "low": 1.0, "high": 3.0} for p in ("a.x_mm", "b.y_MPa")}
    points = [{p: float(rng.uniform(1, 3)) for p in paths} for _ in range(100)]
    times = [float(t) for t in np.linspace(1.0, 20.0, 14)]
    folder = fake_sweep(tmp_path / "large", "random", paths, points, times, n_columns=7, failed=30)
    texts = _report(folder, tmp_path)
    per_time = math.ceil(8 / PANELS_PER_PAGE)  # c0..c6 and F_N; F_N is the same in every run
    assert per_time == math.ceil(7 / PANELS_PER_PAGE) == 2
    assert len(texts) == 2 + 6 * per_time + 1  # six of the 14 times, two pages each; the failures

    shown = re.search(r"100 runs \(the first (\d+) shown\)", texts[1])
    more = re.search(r"and (\d+) more runs, not shown: results.csv", texts[1])
    assert shown and more and int(shown.group(1)) + int(more.group(1)) == 100
    ids = set(re.findall(r"\b[0-9a-f]{12}\b", texts[1]))
    assert len(ids) == int(shown.group(1)) < 100
    assert re.search(r"30 failed runs \(the first (\d+) shown\)", texts[-1])
    assert "more failed runs, not shown: failures.csv" in texts[-1]

    drawn = sorted({float(m) for t in texts[2:-1] for m in re.findall(r"Results at t = (\S+) s", t)})
    assert len(drawn) == 6 and drawn[0] == pytest.approx(times[0]) and drawn[-1] == pytest.approx(times[-1])
    left_out = [t for t in times if not any(t == pytest.approx(d, rel=1e-5) for d in drawn)]
    assert len(left_out) == 8
    note = " ".join(texts[2].split())
    assert "Output times not drawn:" in note and all(f"{t:g}" in note for t in left_out)
    assert "F_N = 1.5" in note  # constant: named, not drawn
    res = read_sweep_folder(folder)
    plan = result_plan(res)
    fig = result_page(res, plan, plan.drawn[0][0], PANELS_PER_PAGE)  # the second page of a time
    assert [ax.get_title().split(" ")[0] for ax in fig.axes] == ["c6_kPa"]


def test_one_at_a_time_and_three_path_factorial_draw_markers_by_group(tmp_path: Path):
    oat = {
        "m.E_MPa": {"values": [1.0, 2.0, 4.0], "reference": 2.0},
        "m.k_mm4_Ns": {"values": [5.0, 10.0], "reference": 5.0},
    }
    points = [{"m.E_MPa": e, "m.k_mm4_Ns": 5.0} for e in (1.0, 2.0, 4.0)] + [
        {"m.E_MPa": 2.0, "m.k_mm4_Ns": 10.0}
    ]
    res = read_sweep_folder(fake_sweep(tmp_path / "oat", "one_at_a_time", oat, points, [1.0], n_columns=2))
    plan = result_plan(res)
    ax = result_page(res, plan, 1.0).axes[0]
    labels = {line.get_label(): line for line in ax.lines}
    assert set(labels) == {
        "varied path = centre (all at reference)",
        "varied path = m.E_MPa",
        "varied path = m.k_mm4_Ns",
    }
    assert all(line.get_linestyle() == "None" for line in ax.lines)
    assert list(labels["varied path = m.E_MPa"].get_xdata()) == [1.0, 4.0]
    assert list(labels["varied path = m.k_mm4_Ns"].get_xdata()) == [2.0]  # at the reference of x

    grid = {p: {"values": [1.0, 2.0], "reference": 1.0} for p in ("a.x_mm", "b.y_mm", "c.z_mm")}
    points = [
        {"a.x_mm": a, "b.y_mm": b, "c.z_mm": c} for a in (1.0, 2.0) for b in (1.0, 2.0) for c in (1.0, 2.0)
    ]
    res = read_sweep_folder(fake_sweep(tmp_path / "three", "factorial", grid, points, [1.0], n_columns=1))
    plan = result_plan(res)
    fig = result_page(res, plan, 1.0)
    (ax,) = fig.axes
    assert [line.get_label() for line in ax.lines] == ["b.y_mm = 1", "b.y_mm = 2"]
    assert all(line.get_linestyle() == "None" and len(line.get_xdata()) == 4 for line in ax.lines)
    assert any("differ also in c.z_mm" in t.get_text() for t in fig.texts)


def test_runs_without_common_output_times_are_said_so(tmp_path: Path):
    paths = {"a.x_mm": {"distribution": "uniform", "low": 1.0, "high": 2.0}}
    folder = fake_sweep(tmp_path / "own", "random", paths, [{"a.x_mm": 1.5}], [1.0, 2.0], n_columns=1)
    table = read_table(folder / "results.csv")
    other = table.assign(run_id="0000000000ff", t_s=table["t_s"] + 0.5, **{"a.x_mm": 1.7})
    write_table(folder / "results.csv", pd.concat([table, other], ignore_index=True))
    seal(folder, "sweep.json")
    pdf = build_report(folder, tmp_path / "own.pdf")
    texts = _texts(pdf)
    assert len(texts) == 2  # no time is held by two runs: nothing to compare, no result page
    assert "4 output times are held by one run each" in " ".join(texts[0].split())


# ------------------------------------------------------------------------------- the rig


@pytest.mark.slow
def test_the_meniscus_study_sweep_report(tmp_path: Path):
    out = tmp_path / "meniscus_study"
    assert (
        main(["sweep", str(ROOT / "rig_configs" / "sweeps" / "meniscus_study.toml"), "--out", str(out)]) == 0
    )
    texts = _report(out, tmp_path)
    assert len(texts) == _expected_pages(out) == 2 + 6  # T1-T5 and 12 s, five gauges' columns each
    res = read_sweep_folder(out)
    plan = result_plan(res)
    for t, cols, constant in plan.drawn:
        assert constant == ["F_N"]  # the load is the same in every run
        fig = result_page(res, plan, t)
        assert [ax.get_ylabel() for ax in fig.axes] == [f"{c} ({c.split('_')[1]})" for c in cols]
        assert all(len(ax.lines) == 3 for ax in fig.axes)  # one per meniscus k
        assert fig.axes[0].get_xscale() == "log"  # E x {0.5, 1, 2}
    pages, meta = sweep_pages(res)
    assert len(pages) == len(texts) and meta["_hash"] == read_sweep(out)["base_config_hash"]
