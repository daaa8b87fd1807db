"""The command line: results written, reproducibility record, and clear errors for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import meshio
import numpy as np
import pandas as pd
import pytest
from conftest import ROOT, VERIFICATION

from vlab.cli import main
from vlab.io.config import display_path

CONFINED = VERIFICATION / "confined_creep.toml"


def test_run_writes_traces_and_record(tmp_out: Path):
    assert main(["run", str(CONFINED), "--out", str(tmp_out), "--set", "output.n_times=50"]) == 0
    tr = pd.read_csv(tmp_out / "traces.csv")
    assert list(tr.columns) == ["t_s", "u_top_mm", "p_bottom_MPa", "sigma_top_MPa"]
    assert np.all(np.diff(tr["t_s"]) > 0) and np.isfinite(tr.to_numpy()).all()
    rec = json.loads((tmp_out / "run.json").read_text())
    assert rec["config"]["output"]["n_times"] == 50  # the resolved configuration, overrides applied
    assert rec["config"]["solver"]["time_integration"] == "bdf2"  # the file's setting
    for key in ("numpy", "scipy", "pandas", "meshio", "vlab", "python"):
        assert key in rec["versions"]
    assert "seed" in rec
    for key in ("steps", "newton_iterations", "factorizations", "wall_s"):
        assert key in rec["solver"]
    assert rec["solver"]["steps"] > 0 and rec["solver"]["factorizations"] > 0
    assert not list(tmp_out.glob(".*tmp"))  # no temporary files left behind


def test_unconfined_columns(tmp_out: Path):
    assert main(["run", str(VERIFICATION / "unconfined_relaxation.toml"), "--out", str(tmp_out)]) == 0
    tr = pd.read_csv(tmp_out / "traces.csv")
    assert list(tr.columns) == ["t_s", "F_N", "u_top_mm", "ur_edge_mm"]


def test_factorisations_match_distinct_step_sizes(tmp_out: Path):
    """An unchanged matrix is factorised once: one LU per distinct step size, plus the t = 0+ one
    (backward Euler: its matrix depends on the step size alone)."""
    be = 'solver.time_integration="backward_euler"'
    assert main(["run", str(CONFINED), "--out", str(tmp_out), "--set", be]) == 0
    rec = json.loads((tmp_out / "run.json").read_text())
    assert rec["solver"]["factorizations"] == rec["info"]["distinct_step_sizes"] + 1
    assert rec["solver"]["factorizations"] < rec["solver"]["steps"] / 10


def test_field_output_readable_by_meshio(tmp_out: Path):
    assert (
        main(
            [
                "run",
                str(CONFINED),
                "--out",
                str(tmp_out),
                "--set",
                "output.fields=true",
                "--set",
                "output.n_field_times=5",
            ]
        )
        == 0
    )
    with meshio.xdmf.TimeSeriesReader(str(tmp_out / "fields.xdmf")) as reader:
        points, cells = reader.read_points_cells()
        assert cells[0].type == "quad9"
        times = []
        for k in range(reader.num_steps):
            t, point_data, _ = reader.read_data(k)
            times.append(t)
            for name in (
                "displacement_mm",
                "pressure_MPa",
                "fluid_flux_mm_s",
                "sigma_rr_MPa",
                "sigma_zz_MPa",
                "sigma_tt_MPa",
                "sigma_rz_MPa",
            ):
                assert name in point_data and np.isfinite(point_data[name]).all()
    assert len(times) == 5 and np.all(np.diff(times) > 0)


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "scene.toml"
    p.write_text(text)
    return p


BASE = CONFINED.read_text()


@pytest.mark.parametrize(
    "edit,key,fragment",
    [
        (('kind = "confined_compression"', 'kind = "sphere"'), "kind", "unknown scene kind"),
        (("[material]", "[material]\ncolour = 1"), "material.colour", "unknown key"),
        (("E_MPa = 0.5\n", ""), "material.E_MPa", "missing required key"),
        (("nu = 0.1", "nu = 0.5"), "material.nu", "(-1, 0.5)"),
        (("nu = 0.1", "nu = -1.0"), "material.nu", "(-1, 0.5)"),
        (("E_MPa = 0.5", "E_MPa = 0.0"), "material.E_MPa", "[0.0001, 100000]"),
        (("k_mm4_Ns = 1e-3", "k_mm4_Ns = -1e-3"), "material.k_mm4_Ns", "[1e-08, 1e+08]"),
        (("radius_mm = 3.0", "radius_mm = 0.0"), "specimen.radius_mm", "[0.001, 10000]"),
        (("height_mm = 1.0", "height_mm = -1.0"), "specimen.height_mm", "[0.001, 10000]"),
        (("hold_s = 4000.0", "hold_s = 0.0"), "load.hold_s", "(0, 1e+08]"),
        (("ramp_s = 0.0 ", "ramp_s = -1.0 "), "load.ramp_s", "[0, 1e+08]"),
        (("target = 0.02", 'target = "big"'), "load.target", "a number"),
        (("refine = 0 ", "refine = 99 "), "solver.refine", "[0, 6]"),
        (("[load]", "[load\n"), "", "malformed TOML"),
    ],
)
def test_bad_input_is_one_clear_error(tmp_path, capsys, edit, key, fragment):
    old, new = edit
    assert old in BASE
    scene = _write(tmp_path, BASE.replace(old, new, 1))
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err  # one line, no traceback
    assert display_path(scene) in err and key in err and fragment in err, err
    assert not out.exists() or not any(out.iterdir())


def test_override_gets_the_same_validation(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(CONFINED), "--out", str(out), "--set", "material.nu=0.7"]) == 2
    err = capsys.readouterr().err
    assert "material.nu" in err and "(-1, 0.5)" in err
    assert not out.exists() or not any(out.iterdir())


def test_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    assert main(["run", str(CONFINED), "--out", str(blocker / "out")]) == 2
    err = capsys.readouterr().err
    assert "output folder cannot be written" in err and display_path(blocker / "out") in err


def test_missing_scene_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml")]) == 2
    assert "file not found" in capsys.readouterr().err


def test_extends_chain_and_cycle(tmp_path, capsys):
    base = _write(tmp_path, BASE)
    child = tmp_path / "child.toml"
    child.write_text('extends = "scene.toml"\n[material]\nE_MPa = 0.8\n')
    from vlab.workflows.runner import resolve

    cfg, _ = resolve(child)
    assert cfg["material"]["E_MPa"] == 0.8 and cfg["material"]["nu"] == 0.1
    base.write_text('extends = "child.toml"\n' + BASE)
    assert main(["run", str(child), "--out", str(tmp_path / "o")]) == 2
    assert "circular extends" in capsys.readouterr().err


def test_python_dash_m_entry_point(tmp_out: Path):
    import subprocess
    import sys

    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "vlab",
            "run",
            str(CONFINED),
            "--out",
            str(tmp_out),
            "--set",
            "output.n_times=10",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_out / "traces.csv").exists()


def test_time_steps_from_a_list(tmp_out: Path, capsys):
    scene = VERIFICATION / "confined_ramp_creep.toml"
    steps = "[50.0, 100.0, 150.0, 200.0, 1000.0, 2000.0, 4200.0]"
    assert main(["run", str(scene), "--out", str(tmp_out), "--set", f"solver.step_times_s={steps}"]) == 0
    rec = json.loads((tmp_out / "run.json").read_text())
    assert rec["solver"]["steps"] == 7
    assert (
        main(
            [
                "run",
                str(scene),
                "--out",
                str(tmp_out / "bad"),
                "--set",
                "solver.step_times_s=[50.0, 10.0, 4200.0]",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "solver.step_times_s" in err and display_path(scene) in err


def test_the_command_line_imports_nothing_heavy():
    """Start-up: importing the command line must not pull in pandas, matplotlib, lmfit, dask,
    meshio, tqdm or scipy.spatial (each command imports what it uses)."""
    import subprocess
    import sys

    code = (
        "import sys, vlab.cli; "
        "print(' '.join(m for m in ('pandas', 'matplotlib', 'lmfit', 'dask', 'meshio', 'tqdm', 'scipy') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


RUN_AND_LIST_MODULES = """
import sys, tempfile
from vlab.cli import main
rc = main(["run", sys.argv[1], "--out", tempfile.mkdtemp(), *sys.argv[2:]])
heavy = ("pandas", "matplotlib", "lmfit", "dask", "scipy.spatial", "scipy.special")
print(rc, " ".join(m for m in heavy if m in sys.modules))
"""


def test_a_run_imports_no_pandas_or_matplotlib():
    """`vlab run` of a verification scene and of the rig needs neither pandas nor matplotlib; the
    rig, whose scene has no analytic solution, not scipy.special either (the verification scene
    compares with its series solution, which needs it)."""
    import subprocess
    import sys

    for scene, over, expected in (
        ("rig_configs/verification/confined_creep.toml", ["--set", "load.hold_s=10.0"], "0 scipy.special"),
        ("rig_configs/model_F.toml", ["--set", "load.t_end_s=2.0"], "0"),
    ):
        argv = [sys.executable, "-c", RUN_AND_LIST_MODULES, str(ROOT / scene), *over]
        out = subprocess.run(argv, capture_output=True, text=True, check=True)
        assert out.stdout.strip().splitlines()[-1] == expected, (scene, out.stdout)
