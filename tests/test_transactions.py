"""A result folder is one transaction, a reader refuses a folder its record does not list, an
interruption leaves nothing behind, inputs are bounded before any solve, and no output carries a
path of the machine.  One test (at least) per defect class of issue 17; the bad-input catalogue is
tests/test_bad_input.py."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from conftest import ROOT, VERIFICATION

from vlab.cli import main
from vlab.core.errors import ConfigError, SolverError
from vlab.io.config import display_argument
from vlab.io.folders import held_signals, verify_folder
from vlab.workflows import runner

CREEP = VERIFICATION / "confined_creep.toml"


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".*"))


def _files(folder: Path) -> dict[str, bytes]:
    files = sorted(p for p in folder.rglob("*") if p.is_file())
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in files}


@pytest.fixture
def here(tmp_path: Path, monkeypatch) -> Path:
    """A working directory holding a copy of the confined creep scene (relative paths)."""
    (tmp_path / "scene.toml").write_text(CREEP.read_text())
    monkeypatch.chdir(tmp_path)
    return tmp_path


# ------------------------------------------------------------------------------ one transaction


def test_absolute_paths_are_recorded_relative_to_the_working_directory(here: Path, tmp_path_factory):
    elsewhere = tmp_path_factory.mktemp("elsewhere")  # outside the working directory
    scene = elsewhere / "creep.toml"
    scene.write_text(CREEP.read_text())
    for out in (here / "inside", elsewhere / "outside"):
        assert main(["run", str(scene), "--out", str(out)]) == 0
        text = (out / "run.json").read_text()
        for folder in (here, elsewhere):
            assert str(folder) not in text, f"{folder} written into {out.name}/run.json"
        rec = json.loads(text)
        assert rec["command"][2] == os.path.relpath(scene)  # the scene, relative (.. above here)
        assert rec["command"][4] == os.path.relpath(out) and not os.path.isabs(rec["source"])
    # in a KEY=VALUE or --opt=VALUE argument and in each item of a comma-separated list
    csv = [str(elsewhere / "a.csv"), "b.csv"]
    assert display_argument(f"--measured={','.join(csv)}") == f"--measured={os.path.relpath(csv[0])},b.csv"
    assert display_argument("disc.E_MPa=0.4") == "disc.E_MPa=0.4"


def test_a_reused_out_is_replaced_as_a_whole(here: Path):
    fields = ["--set", "output.fields=true", "--set", "output.n_field_times=3"]
    assert main(["run", "scene.toml", "--out", "o", "--set", "output.n_times=20", *fields]) == 0
    assert (here / "o" / "fields.xdmf").is_file()
    assert main(["run", "scene.toml", "--out", "o", "--set", "output.n_times=30"]) == 0
    assert sorted(p.name for p in (here / "o").iterdir()) == ["run.json", "traces.csv"]  # no stale fields
    rec = verify_folder(here / "o", "run.json")
    assert list(rec["files"]) == ["traces.csv"] and len(pd.read_csv(here / "o" / "traces.csv")) == 30
    assert _hidden(here) == []


@pytest.mark.parametrize("failure", [OSError("disk full"), KeyboardInterrupt()])
def test_a_write_that_fails_leaves_the_folder_as_it_was(here: Path, monkeypatch, failure):
    assert main(["run", "scene.toml", "--out", "o", "--set", "output.n_times=20"]) == 0
    before = _files(here / "o")
    real = runner.write_csv
    calls = {"n": 0}

    def write_then_fail(path, data):
        real(path, data)
        calls["n"] += 1
        raise failure  # after the first file of the new run is written

    monkeypatch.setattr(runner, "write_csv", write_then_fail)
    with pytest.raises(type(failure)):
        runner.run_scene("scene.toml", "o", ["output.n_times=30"])
    assert calls["n"] == 1
    assert _files(here / "o") == before  # the old run, whole
    verify_folder(here / "o", "run.json")
    assert _hidden(here) == []  # no staging folder, no temporary file
    assert sorted(p.name for p in here.iterdir()) == ["o", "scene.toml"]


def test_a_stopped_solve_leaves_no_folder(here: Path, monkeypatch, capsys):
    def stops(cfg, source):
        raise SolverError("step 3 at t = 1.5 s failed after 8 cut-backs")

    monkeypatch.setattr(runner, "execute", stops)
    assert main(["run", "scene.toml", "--out", "deep/o"]) == 1
    assert capsys.readouterr().err.count("\n") == 1
    assert sorted(p.name for p in here.iterdir()) == ["scene.toml"]  # not even deep/


def test_readers_refuse_a_study_or_sweep_whose_files_do_not_match(tmp_path: Path):
    from test_report import write_fake_study

    from vlab.report.readers import read_study
    from vlab.workflows.sweep import read_sweep

    write_fake_study(tmp_path / "study")
    read_study(tmp_path / "study")  # as written: accepted
    nested = tmp_path / "study" / "meniscus_study"
    with open(nested / "results.csv", "a") as f:
        f.write("r-extra,0.1,1,0,1,1,1,1,1,1\n")
    with pytest.raises(ConfigError, match="results.csv does not match sweep.json"):
        read_sweep(nested)
    with pytest.raises(ConfigError, match="meniscus_study: results.csv does not match"):
        read_study(tmp_path / "study")
    write_fake_study(tmp_path / "study2", sweep=False)
    (tmp_path / "study2" / "predictions.csv").write_text("configuration\nB\n")
    with pytest.raises(ConfigError, match="predictions.csv does not match study.json"):
        read_study(tmp_path / "study2")


def test_synthesize_writes_nothing_until_every_file_is_made(tmp_path: Path, monkeypatch):
    from vlab.workflows import synthetic

    made = []

    def one(stage, out_arg, conf, level, rep, repeats, t_end_s, vers):
        if made:
            raise ConfigError("vlab synthesize", "levels", "the ADC clipped samples (nothing written)")
        made.append(stage / "B_1500mN_r1.csv")
        made[-1].write_text("staged\n")
        return made[-1]

    monkeypatch.setattr(synthetic, "_one", one)
    out = tmp_path / "measurements"
    out.mkdir()
    (out / "README.md").write_text("mine\n")
    with pytest.raises(ConfigError):
        synthetic.generate(out, "B", [1.5], 2)
    assert sorted(p.name for p in out.iterdir()) == ["README.md"]  # the first file was never moved in
    assert _hidden(tmp_path) == []


def test_held_signals_defer_an_interrupt_to_the_end_of_the_block():
    # Python's own SIGINT handler, whatever this process inherited (a runner started in the
    # background of a shell without job control ignores SIGINT, and so would the deferred one)
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    order = []
    try:
        with pytest.raises(KeyboardInterrupt):
            with held_signals():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
                order.append("block finished")
    finally:
        signal.signal(signal.SIGINT, inherited)
    assert order == ["block finished"]


# ------------------------------------------------------------------------------ interruptions


def _default_sigint() -> None:
    """In the child before exec: SIGINT as a terminal gives it, even when the test runner was
    started in the background of a shell without job control (which ignores SIGINT, and a
    process that inherits an ignored SIGINT rightly keeps ignoring it)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _vlab(args: list[str], cwd: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "vlab", *args]
    return subprocess.Popen(
        cmd,
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_sigint,  # the test process starts no threads before it
    )


def _wait_for(predicate, timeout_s: float = 120.0) -> None:
    t0 = time.monotonic()
    while not predicate():
        assert time.monotonic() - t0 < timeout_s, "the process did not get there"
        time.sleep(0.05)


def _in_main(p: subprocess.Popen) -> bool:
    """vlab's main has started: it catches SIGTERM (Python alone does not; Linux's /proc says
    which signals a process catches).  Where /proc is missing, wait a few seconds instead."""
    try:
        with open(f"/proc/{p.pid}/status") as f:
            caught = int(next(x.split()[1] for x in f if x.startswith("SigCgt:")), 16)
    except OSError:
        time.sleep(3.0)
        return True
    return bool(caught >> (signal.SIGTERM - 1) & 1)


@pytest.mark.slow
@pytest.mark.parametrize("sig,status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_run_writes_nothing(here: Path, sig, status):
    assert main(["run", "scene.toml", "--out", "kept", "--set", "output.n_times=20"]) == 0
    kept = _files(here / "kept")
    for out in ("new", "kept"):
        p = _vlab(["run", "scene.toml", "--out", out, "--set", "solver.time_refine=8"], here)
        _wait_for(lambda p=p: _in_main(p))  # a loaded machine can take seconds to import
        time.sleep(1.0)  # in the solve (it takes ~20 s on 2 cores)
        assert p.poll() is None
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
        assert p.returncode == status, err
        assert err.strip() == "vlab: interrupted, nothing written"
    assert not (here / "new").exists() and _files(here / "kept") == kept
    assert sorted(p.name for p in here.iterdir()) == ["kept", "scene.toml"] and _hidden(here) == []


def test_python_m_vlab_exits_130_after_an_interrupt_caught_in_an_exec(tmp_path: Path):
    """Under ``-m``, CPython kills a process with SIGINT at exit when a KeyboardInterrupt ever
    left an exec()'d string, even one caught later (a Ctrl-C while dataclasses or scipy exec
    their generated code at import).  ``python -m vlab`` ends with main's 130 all the same:
    here main catches such an interrupt and returns 130 (``sys.exit(main())`` gave -2)."""
    (tmp_path / "interrupted_main.py").write_text(
        "import runpy\n"
        "import vlab.cli\n"
        "def main():\n"
        "    try:\n"
        "        exec('raise KeyboardInterrupt')\n"
        "    except KeyboardInterrupt:\n"
        "        return 130\n"
        "vlab.cli.main = main\n"
        "runpy.run_module('vlab', run_name='__main__')\n"
    )
    r = subprocess.run([sys.executable, "-m", "interrupted_main"], cwd=tmp_path, capture_output=True)
    assert r.returncode == 130, r.stderr


@pytest.mark.slow
def test_an_interrupted_sweep_keeps_its_finished_runs_and_resumes(here: Path):
    (here / "sweep.toml").write_text(
        'base = "scene.toml"\nmode = "factorial"\nworkers = 1\n[fixed]\n"solver.time_refine" = 3\n'
        '[parameters]\n"material.E_MPa" = [0.3, 0.4, 0.5, 0.6]\n[output]\ntimes_s = [100.0, 1000.0]\n'
    )
    p = _vlab(["sweep", "sweep.toml", "--out", "s"], here)
    _wait_for(lambda: len(list((here / "s" / "parts").glob("*.json"))) >= 1 or p.poll() is not None)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143, err
    *stages, last = err.strip().splitlines()  # not a terminal: one line per finished run, then
    assert all(line.startswith("vlab: sweep: run ") for line in stages), err  # the one error line
    assert "interrupted" in last and "resume" in last, err
    rec = verify_folder(here / "s", "sweep.json")
    assert rec["status"] == "interrupted"
    done = rec["counts"]["executed"]
    assert 1 <= done < 4 and len(list((here / "s" / "parts").glob("*.json"))) == done
    assert _hidden(here) == []
    assert main(["sweep", "sweep.toml", "--out", "s"]) == 0
    rec = verify_folder(here / "s", "sweep.json")
    assert rec["status"] == "complete" and rec["counts"]["already_done"] == done
    assert rec["counts"]["executed"] == 4 - done


# ------------------------------------------------------------------------------ bounded before solving


def test_budgets_name_the_keys_and_the_estimate():
    with pytest.raises(ConfigError) as err:
        runner.resolve(ROOT / "rig_configs" / "model_B.toml", ["solver.refine=6"])
    assert err.value.key == "solver.refine" and "GiB" in err.value.message and "unknowns" in err.value.message
    with pytest.raises(ConfigError) as err:
        runner.resolve(ROOT / "rig_configs" / "model_B.toml", ["load.t_end_s=1e5", "instruments.rate_Hz=1e4"])
    assert "load.t_end_s" in err.value.key and "instruments.rate_Hz" in err.value.key
    assert "1e+09 output samples" in err.value.message


def test_the_estimate_is_what_a_run_takes():
    """The estimated steps are the steps the run takes; the estimated unknowns bound the model's."""
    for over in ([], ["solver.refine=1", 'solver.time_integration="bdf2"']):
        cfg, src = runner.resolve(CREEP, over)
        est = runner.check_budget(cfg, src)
        out = runner.execute(cfg, src)
        assert est.steps == out.stats.steps
        assert out.info["n_dofs"] <= est.dofs <= 1.5 * out.info["n_dofs"]
        assert est.samples == len(out.traces)


def test_every_shipped_scene_is_within_the_budgets():
    for path in sorted((ROOT / "rig_configs").rglob("model_*.toml")) + sorted(VERIFICATION.glob("*.toml")):
        cfg, src = runner.resolve(path)
        est = runner.check_budget(cfg, src)
        assert est.memory_bytes < runner.memory_budget() / 4 and est.steps < runner.MAX_STEPS / 100


def test_an_inline_table_override_merges_key_by_key():
    cfg, _ = runner.resolve(ROOT / "rig_configs" / "model_A.toml", ["meniscus={r_inner_mm=11.0}"])
    base, _ = runner.resolve(ROOT / "rig_configs" / "model_A.toml")
    assert cfg["meniscus"]["present"] is True and cfg["meniscus"]["r_inner_mm"] == 11.0
    assert {k: v for k, v in cfg["meniscus"].items() if k != "r_inner_mm"} == {
        k: v for k, v in base["meniscus"].items() if k != "r_inner_mm"
    }


def test_a_short_record_is_fitted_only_inside_an_explicit_window(tmp_path: Path):
    from vlab.rig.measurements import read_measurement
    from vlab.workflows.calibration import Calibration, Windows

    lines = (ROOT / "measurements" / "B_1500mN_r1.csv").read_text().splitlines()
    keep = [x for x in lines if x.startswith(("#", "t_s")) or float(x.split(",")[0]) <= 4.99]
    (tmp_path / "cut.csv").write_text("\n".join(keep) + "\n")
    meas = read_measurement(tmp_path / "cut.csv")
    scene = ROOT / "rig_configs" / "model_B.toml"
    elastic = ['disc.material="PU15"']  # the fitted model class (B's own disc is the truth's)
    with pytest.raises(ConfigError, match="ends at 4.99 s"):
        Calibration(scene, meas, ["disc.E_MPa"], Windows(), elastic)
    cal = Calibration(
        scene, meas, ["disc.E_MPa"], Windows(t_min_s=0.0, t_max_s=4.9), elastic, explicit_window=True
    )
    assert cal.data["t_s"].max() <= 4.9 and cal.forward.n_solves == 0  # nothing solved yet


# ------------------------------------------------------------------------------ no machine paths


def test_outputs_carry_no_path_of_the_machine(here: Path, monkeypatch):
    assert main(["run", "scene.toml", "--out", "o", "--set", "output.n_times=20"]) == 0
    text = (here / "o" / "run.json").read_text()
    rec = json.loads(text)
    assert rec["command"] == ["vlab", "run", "scene.toml", "--out", "o", "--set", "output.n_times=20"]
    assert rec["source"] == "scene.toml"
    real = runner.execute

    def refusing(cfg, source):  # a check a run makes after its scene resolved (a sweep cannot see it)
        if cfg["material"]["nu"] == 0.45:
            raise ConfigError(source, "material.nu", "0.45 is refused by the run")
        return real(cfg, source)

    monkeypatch.setattr(runner, "execute", refusing)
    (here / "sweep.toml").write_text(
        'base = "scene.toml"\nmode = "factorial"\nworkers = 1\n[fixed]\n"output.n_times" = 20\n'
        '[parameters]\n"material.nu" = [0.1, 0.45]\n[output]\ntimes_s = [100.0]\n'
    )
    assert main(["sweep", "sweep.toml", "--out", "s"]) == 1  # the run at nu = 0.45 failed: recorded
    outputs = [here / "o" / "run.json", *sorted((here / "s").rglob("*.*"))]
    machine = [str(here), str(ROOT), os.path.expanduser("~"), "site-packages"]
    for path in outputs:
        content = path.read_text()
        assert not [m for m in machine if m in content], (path, [m for m in machine if m in content])
    failures = pd.read_csv(here / "s" / "failures.csv")
    assert failures["error"].str.startswith("scene.toml: material.nu").all()
