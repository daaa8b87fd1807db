"""The bad-input catalogue: every command, given what a careless or hostile user gives it, answers
with exit status 2 and one line (``vlab: error: ...``) without a traceback, never quotes a file
that is not a scene or a CSV, and leaves its output location exactly as it was (nothing made,
nothing replaced, no temporary file).  Every case is refused before anything is solved, so the
catalogue runs in the quick tier, in-process through :func:`vlab.cli.main`.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
from pathlib import Path

import pytest
from conftest import ROOT

from vlab.cli import main

SECRET = "SECRET_TOKEN_4711"  # in files that are not scenes or CSVs: it must never be printed
B_FILE = "measurements/B_1500mN_r1.csv"
A_FILE = "measurements/A_1500mN_r1.csv"
CREEP = "rig_configs/verification/confined_creep.toml"


def _measurement_variants(lab: Path) -> None:
    lines = (lab / B_FILE).read_text().splitlines()
    head = [x for x in lines if x.startswith("#") or x.startswith("t_s")]
    data = [x for x in lines if not (x.startswith("#") or x.startswith("t_s"))]
    cut = [x for x in data if float(x.split(",")[0]) <= 4.99]
    (lab / "cut.csv").write_text("\n".join(head + cut) + "\n")
    rate = [x.replace("# rate_Hz: 100.0", "# rate_Hz: 200.0") for x in head]
    (lab / "rate.csv").write_text("\n".join(rate + data) + "\n")


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Path:
    """A working directory with the shipped scenes, two measurements, and every kind of bad file."""
    lab = tmp_path_factory.mktemp("lab")
    shutil.copytree(ROOT / "rig_configs", lab / "rig_configs")
    (lab / "measurements").mkdir()
    for f in (B_FILE, A_FILE):
        shutil.copy(ROOT / f, lab / f)
    os.mkfifo(lab / "fifo")
    (lab / "binary.dat").write_bytes(bytes(range(256)) * 8)
    (lab / "latin1.toml").write_bytes('kind = "confined_compression" # caf\xe9\n'.encode("latin-1"))
    with open(lab / "big.toml", "wb") as f:  # 2 MiB, sparse
        f.truncate(2 << 20)
    (lab / "secret.txt").write_text(f"root:x:0:0:{SECRET}:/root:/bin/bash\n")
    (lab / "secret.toml").write_text(f"{SECRET} is not TOML at all\n")
    chain = lab / "chain"
    chain.mkdir()
    for i in range(1000):
        (chain / f"c{i}.toml").write_text(f'extends = "c{i + 1}.toml"\n')
    shutil.copy(lab / CREEP, chain / "c1000.toml")
    (lab / "cyc_a.toml").write_text('extends = "cyc_b.toml"\n')
    (lab / "cyc_b.toml").write_text('extends = "cyc_a.toml"\n')
    (lab / "ext_fifo.toml").write_text('extends = "fifo"\n')
    (lab / "csv_secret.toml").write_text(
        'extends = "rig_configs/model_B.toml"\n[load]\nmodel = "csv"\ncsv_file = "secret.txt"\n'
    )
    (lab / "csv_fifo.toml").write_text(
        'extends = "rig_configs/model_B.toml"\n[load]\nmodel = "csv"\ncsv_file = "fifo"\n'
    )
    _measurement_variants(lab)
    sweeps = lab / "sweeps"
    sweeps.mkdir()
    (sweeps / "huge_random.toml").write_text(
        'base = "../rig_configs/model_B.toml"\nmode = "random"\n[parameters]\n'
        '"disc.E_MPa" = { distribution = "lognormal", median = 0.4, cv = 0.1 }\n[random]\nn = 10000000\n'
    )
    values = ", ".join(str(0.1 + 0.01 * i) for i in range(60))
    (sweeps / "huge_grid.toml").write_text(
        'base = "../rig_configs/model_B.toml"\nmode = "factorial"\n[parameters]\n'
        f'"disc.E_MPa" = [{values}]\n"disc.k_mm4_Ns" = [{values}]\n"meniscus.E_MPa" = [{values}]\n'
    )
    (sweeps / "no_base.toml").write_text(
        'base = "../nowhere/model_X.toml"\nmode = "factorial"\n[parameters]\n"seed" = [1, 2]\n'
    )
    (sweeps / "ok.toml").write_text(
        f'base = "../{CREEP}"\nmode = "factorial"\n[parameters]\n"material.E_MPa" = [0.4, 0.5]\n'
    )
    (lab / "mine").mkdir()
    (lab / "mine" / "notes.txt").write_text("my own notes\n")
    (lab / "afile").write_text("a file, not a folder\n")
    # a good run folder, and broken copies of it
    cwd = os.getcwd()
    os.chdir(lab)
    try:
        assert main(["run", CREEP, "--out", "runs/good", "--set", "output.n_times=20"]) == 0
    finally:
        os.chdir(cwd)
    good = lab / "runs" / "good"
    for name in ("tampered", "extra", "missing", "unlisted"):
        shutil.copytree(good, lab / "runs" / name)
    with open(lab / "runs/tampered/traces.csv", "a") as f:
        f.write("1e9,0,0,0\n")
    (lab / "runs/extra/traces_repeats.csv").write_text("t_s\n0\n")
    (lab / "runs/missing/traces.csv").unlink()
    rec = json.loads((lab / "runs/unlisted/run.json").read_text())
    rec.pop("files")
    (lab / "runs/unlisted/run.json").write_text(json.dumps(rec))
    return lab


def _calibrate(*extra: str, measured: str = B_FILE, scene: str = "rig_configs/model_B.toml") -> list[str]:
    return ["calibrate", "--scene", scene, "--measured", measured, "--vary", "disc.E_MPa", *extra]


# (case id, argv, the output location that must stay as it was, or None)
CASES = [
    # ---- run: files that are not scenes, chains, values, budgets, output folders
    ("run-fifo", ["run", "fifo", "--out", "o"], "o"),
    ("run-dev-zero", ["run", "/dev/zero", "--out", "o"], "o"),
    ("run-folder", ["run", "rig_configs", "--out", "o"], "o"),
    ("run-binary", ["run", "binary.dat", "--out", "o"], "o"),
    ("run-not-utf8", ["run", "latin1.toml", "--out", "o"], "o"),
    ("run-too-large", ["run", "big.toml", "--out", "o"], "o"),
    ("run-not-toml", ["run", "secret.toml", "--out", "o"], "o"),
    ("run-missing", ["run", "nowhere.toml", "--out", "o"], "o"),
    ("run-1000-deep-extends", ["run", "chain/c0.toml", "--out", "o"], "o"),
    ("run-circular-extends", ["run", "cyc_a.toml", "--out", "o"], "o"),
    ("run-extends-a-fifo", ["run", "ext_fifo.toml", "--out", "o"], "o"),
    ("run-force-csv-not-a-csv", ["run", "csv_secret.toml", "--out", "o"], "o"),
    ("run-force-csv-fifo", ["run", "csv_fifo.toml", "--out", "o"], "o"),
    ("run-refine-6", ["run", "rig_configs/model_B.toml", "--out", "o", "--set", "solver.refine=6"], "o"),
    (
        "run-samples-budget",
        ["run", "rig_configs/model_B.toml", "--out", "o", "--set", "load.t_end_s=1e5"]
        + ["--set", "instruments.rate_Hz=1e4"],
        "o",
    ),
    (  # 1352 steps x 2^10: over the budget of 1e6
        "run-steps-budget",
        ["run", CREEP, "--out", "o", "--set", "solver.time_refine=10", "--set", "solver.steps_per_level=128"],
        "o",
    ),
    ("run-value-range", ["run", CREEP, "--out", "o", "--set", "material.nu=0.7"], "o"),
    (
        "run-bad-inline-table",
        ["run", "rig_configs/model_A.toml", "--out", "o", "--set", "meniscus={r_inner_mm='x'}"],
        "o",
    ),
    ("run-set-not-key-value", ["run", CREEP, "--out", "o", "--set", "material.E_MPa"], "o"),
    ("run-out-is-a-file", ["run", CREEP, "--out", "afile"], "afile"),
    ("run-out-is-not-vlabs", ["run", CREEP, "--out", "mine"], "mine"),
    ("run-out-below-a-file", ["run", CREEP, "--out", "afile/o"], "afile"),
    ("run-out-changed-folder", ["run", CREEP, "--out", "runs/tampered"], "runs/tampered"),
    ("run-out-working-dir", ["run", CREEP, "--out", "."], "."),
    ("run-unknown-option", ["run", CREEP, "--out", "o", "--bogus"], "o"),
    ("run-no-scene", ["run"], None),
    ("no-command", [], None),
    ("unknown-command", ["frobnicate"], None),
    # ---- calibrate: values, files, scene against measurement
    ("calibrate-starts-0", _calibrate("--starts", "0", "--out", "c"), "c"),
    ("calibrate-starts-99", _calibrate("--starts", "99", "--out", "c"), "c"),
    ("calibrate-map-negative", _calibrate("--map", "-5", "--out", "c"), "c"),
    ("calibrate-map-1", _calibrate("--map", "1", "--out", "c"), "c"),
    ("calibrate-map-one-parameter", _calibrate("--map", "3", "--out", "c"), "c"),
    ("calibrate-window-reversed", _calibrate("--window", "5:1", "--out", "c"), "c"),
    ("calibrate-window-text", _calibrate("--window", "abc", "--out", "c"), "c"),
    ("calibrate-window-after-record", _calibrate("--window", "0:20", "--out", "c"), "c"),
    ("calibrate-channel", _calibrate("--channels", "P9_kPa", "--out", "c"), "c"),
    ("calibrate-empty-measured", _calibrate("--out", "c", measured=","), "c"),
    ("calibrate-two-point-starts", _calibrate("--method", "two-point", "--starts", "3", "--out", "c"), "c"),
    ("calibrate-fifo", _calibrate("--out", "c", measured="fifo"), "c"),
    ("calibrate-dev-zero", _calibrate("--out", "c", measured="/dev/zero"), "c"),
    ("calibrate-binary", _calibrate("--out", "c", measured="binary.dat"), "c"),
    ("calibrate-not-a-measurement", _calibrate("--out", "c", measured="secret.txt"), "c"),
    ("calibrate-missing-file", _calibrate("--out", "c", measured="measurements/none.csv"), "c"),
    ("calibrate-record-cut", _calibrate("--out", "c", measured="cut.csv"), "c"),
    ("calibrate-rate-vs-time", _calibrate("--out", "c", measured="rate.csv"), "c"),
    ("calibrate-configuration", _calibrate("--out", "c", measured=A_FILE), "c"),
    (
        "calibrate-meniscus-material",
        ["calibrate", "--scene", "rig_configs/model_A.toml", "--measured", A_FILE, "--vary", "disc.E_MPa"]
        + ["--set", 'meniscus.material="PU20_corrected"', "--out", "c"],
        "c",
    ),
    ("calibrate-scene-shorter", _calibrate("--set", "load.t_end_s=6", "--out", "c"), "c"),
    (
        "calibrate-unknown-path",
        ["calibrate", "--scene", "rig_configs/model_B.toml", "--measured", B_FILE, "--vary", "disc.colour"]
        + ["--out", "c"],
        "c",
    ),
    ("calibrate-out-not-vlabs", _calibrate("--out", "mine"), "mine"),
    ("calibrate-refine-6", _calibrate("--set", "solver.refine=6", "--out", "c"), "c"),
    # ---- report: folders that do not match their record, and --out
    ("report-out-is-a-folder", ["report", "runs/good", "--out", "mine"], "mine"),
    ("report-out-inside-source", ["report", "runs/good", "--out", "runs/good/r.pdf"], "runs/good"),
    ("report-out-below-a-file", ["report", "runs/good", "--out", "afile/r.pdf"], "afile"),
    ("report-no-folder", ["report", "nowhere", "--out", "r.pdf"], "r.pdf"),
    ("report-not-a-run", ["report", "mine", "--out", "r.pdf"], "r.pdf"),
    ("report-changed-file", ["report", "runs/tampered", "--out", "r.pdf"], "r.pdf"),
    ("report-stale-file", ["report", "runs/extra", "--out", "r.pdf"], "r.pdf"),
    ("report-missing-file", ["report", "runs/missing", "--out", "r.pdf"], "r.pdf"),
    ("report-no-file-list", ["report", "runs/unlisted", "--out", "r.pdf"], "r.pdf"),
    # ---- sweep
    ("sweep-random-n-1e7", ["sweep", "sweeps/huge_random.toml", "--out", "s"], "s"),
    ("sweep-grid-too-large", ["sweep", "sweeps/huge_grid.toml", "--out", "s"], "s"),
    ("sweep-missing-base", ["sweep", "sweeps/no_base.toml", "--out", "s"], "s"),
    ("sweep-fifo", ["sweep", "fifo", "--out", "s"], "s"),
    ("sweep-workers-0", ["sweep", "sweeps/ok.toml", "--workers", "0", "--out", "s"], "s"),
    ("sweep-out-not-a-sweep", ["sweep", "sweeps/ok.toml", "--workers", "1", "--out", "mine"], "mine"),
    ("sweep-out-a-run", ["sweep", "sweeps/ok.toml", "--workers", "1", "--out", "runs/good"], "runs/good"),
    # ---- synthesize
    ("synthesize-clipping-level", ["synthesize", "--levels", "6", "--out", "m"], "m"),
    ("synthesize-level-0", ["synthesize", "--levels", "0", "--out", "m"], "m"),
    ("synthesize-level-not-mN", ["synthesize", "--levels", "1.0005", "--out", "m"], "m"),
    ("synthesize-repeats-0", ["synthesize", "--repeats", "0", "--out", "m"], "m"),
    ("synthesize-repeats-10", ["synthesize", "--repeats", "10", "--out", "m"], "m"),
    ("synthesize-t-end-1", ["synthesize", "--t-end", "1", "--out", "m"], "m"),
    ("synthesize-t-end-nan", ["synthesize", "--t-end", "nan", "--out", "m"], "m"),
    ("synthesize-configurations", ["synthesize", "--configurations", "XZ", "--out", "m"], "m"),
    ("synthesize-out-a-file", ["synthesize", "--configurations", "B", "--out", "afile"], "afile"),
    # ---- study and bench
    ("study-fifo", ["study", "fifo", "--out", "st"], "st"),
    ("study-missing", ["study", "nowhere.toml", "--out", "st"], "st"),
    ("study-out-not-vlabs", ["study", "rig_configs/study.toml", "--out", "mine"], "mine"),
    ("bench-repeat-0", ["bench", "--repeat", "0", "--out", "b"], "b"),
    ("bench-unknown-part", ["bench", "--parts", "pareto,foo", "--out", "b"], "b"),
]


# bounded keys: (case id, argv, the output location, what the one line must name: the file, the
# key and the allowed range); each was a runaway, a traceback or NaN in an output before its bound
FH = "rig_configs/characterisation/falling_head.toml"
F = "rig_configs/model_F.toml"
B = "rig_configs/model_B.toml"


def _run(scene: str, *sets: str) -> list[str]:
    return ["run", scene, *(x for kv in sets for x in ("--set", kv)), "--out", "o"]


RANGE_CASES = [
    ("run-E-1e308", _run(F, "disc.E_MPa=1e308"), "o", (F, "disc.E_MPa", "[0.0001, 100000]")),
    ("run-E-1e-300", _run(F, "disc.E_MPa=1e-300"), "o", (F, "disc.E_MPa", "[0.0001, 100000]")),
    ("run-creep-E-1e308", _run(CREEP, "material.E_MPa=1e308"), "o", (CREEP, "material.E_MPa", "[0.0001")),
    (
        "run-creep-k-1e-300",
        _run(CREEP, "material.k_mm4_Ns=1e-300"),
        "o",
        (CREEP, "material.k_mm4_Ns", "[1e-08, 1e+08]"),
    ),
    ("run-k-1e300", _run(F, "disc.k_mm4_Ns=1e300"), "o", (F, "disc.k_mm4_Ns", "[1e-08, 1e+08]")),
    (
        "run-layer-E-factor",
        _run(F, "disc.layer_E_factor=1e10", "disc.top_layer_mm=1"),
        "o",
        (F, "disc.layer_E_factor", "[0.0001, 100000]"),
    ),
    ("run-level-1e300", _run(F, "load.level_N=1e300"), "o", (F, "load.level_N", "(0, 100]")),
    ("run-preload-1e300", _run(F, "load.preload_N=1e300"), "o", (F, "load.preload_N", "[0, 100]")),
    (
        "run-fh-readings-1e-6",
        _run(FH, "permeameter.reading_interval_mm=1e-6"),
        "o",
        (FH, "permeameter.reading_interval_mm", "[0.5, 500]"),
    ),
    ("run-fh-dt-max-1e-9", _run(FH, "solver.dt_max_rel=1e-9"), "o", (FH, "solver.dt_max_rel", "budget")),
    ("run-fh-head-1e15", _run(FH, "permeameter.h_start_mm=1e15"), "o", (FH, "h_start_mm", "(0, 100000]")),
    ("run-fh-tube-1e6", _run(FH, "permeameter.tube_mm=1e6"), "o", (FH, "permeameter.tube_mm", "(0, 1000]")),
    (
        "run-fh-first-step-1e-300",
        _run(FH, "solver.first_step_rel=1e-300"),
        "o",
        (FH, "solver.first_step_rel", "[4.69e-09, 1]"),
    ),
    ("run-creep-hold-1e300", _run(CREEP, "load.hold_s=1e300"), "o", (CREEP, "load.hold_s", "(0, 1e+08]")),
    ("run-creep-r-1e-300", _run(CREEP, "specimen.radius_mm=1e-300"), "o", (CREEP, "radius_mm", "[0.001")),
    ("run-creep-target-1e300", _run(CREEP, "load.target=1e300"), "o", (CREEP, "load.target", "(0, 1000]")),
    (
        "run-unconfined-aspect-1e7",
        _run("rig_configs/verification/unconfined_relaxation.toml", "specimen.height_mm=1e4")
        + ["--set", "specimen.radius_mm=1e-3"],
        "o",
        ("unconfined_relaxation.toml", "specimen.radius_mm, specimen.height_mm", "cannot be meshed"),
    ),
    (
        "run-steps-hold-1e300",
        _run("rig_configs/characterisation/unconfined_steps.toml", "steps.hold_s=1e300"),
        "o",
        ("unconfined_steps.toml", "steps.hold_s", "(0, 1e+08]"),
    ),
    ("synthesize-t-end-1e9", ["synthesize", "--t-end", "1e9", "--out", "m"], "m", ("t_end_s", "[2, 3600]")),
    # the rig's lengths, times and sand flow (bounds of ours: vlab.scenes.common, indentation_setup)
    ("run-flow-1e-300", _run(B, "load.flow_N_s=1e-300"), "o", (B, "load.flow_N_s", "[0.0001, 10000]")),
    ("run-disc-r-1e7", _run(F, "geometry.disc_radius_mm=1e7"), "o", (F, "disc_radius_mm", "[0.001, 10000]")),
    (
        "run-disc-under-channel",
        _run(F, "geometry.disc_radius_mm=0.01"),
        "o",
        (F, "geometry.disc_radius_mm", "does not fit under a disc of radius 0.01 mm"),
    ),
    ("run-t-end-1e300", _run(F, "load.t_end_s=1e300"), "o", (F, "load.t_end_s", "(0, 1e+08]")),
    ("run-meniscus-r-1e-9", _run(F, "meniscus.r_inner_mm=1e-9"), "o", (F, "r_inner_mm", "[0.001, 10000]")),
    ("run-lever-1e9", _run(B, "load.lever_ratio=1e9"), "o", (B, "load.lever_ratio", "[0.001, 1000]")),
    (
        "run-steps-budget-unconfined-steps",
        _run("rig_configs/characterisation/unconfined_steps.toml", "solver.time_refine=10")
        + ["--set", "solver.steps_per_level=1024"],
        "o",
        ("unconfined_steps.toml", "solver.time_refine", "budget"),
    ),
]
CASES += [c[:3] for c in RANGE_CASES]


@pytest.mark.parametrize("argv,out,names", [c[1:] for c in RANGE_CASES], ids=[c[0] for c in RANGE_CASES])
def test_a_bounded_key_names_file_key_and_range(lab: Path, monkeypatch, capsys, argv, out, names):
    monkeypatch.chdir(lab)
    before = _state(lab / out)
    rc = main(list(argv))
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert all(n in err for n in names), (names, err)
    assert _state(lab / out) == before


def _state(path: Path):
    """What is at ``path``: None, or every entry below it with its kind and content hash."""
    if not os.path.lexists(path):
        return None
    if not path.is_dir():
        return ("file", hashlib.sha256(path.read_bytes()).hexdigest())
    out = {}
    for p in sorted(path.rglob("*")):
        mode = p.lstat().st_mode
        out[p.relative_to(path).as_posix()] = (
            hashlib.sha256(p.read_bytes()).hexdigest() if stat.S_ISREG(mode) else stat.S_IFMT(mode)
        )
    return out


def _hidden(lab: Path) -> list[str]:
    """Temporary entries vlab makes (staging folders, probes, atomic-write files)."""
    return sorted(p.name for p in lab.rglob(".*") if "vlab-" in p.name or p.name.endswith(".tmp"))


def test_the_catalogue_is_large_and_covers_every_command():
    commands = {argv[0] for _, argv, _ in CASES if argv}
    assert len(CASES) >= 40
    assert {"run", "calibrate", "report", "sweep", "synthesize", "study", "bench"} <= commands


@pytest.mark.parametrize("argv,out", [(a, o) for _, a, o in CASES], ids=[c for c, _, _ in CASES])
def test_bad_input_is_one_line_exit_2_and_touches_nothing(lab: Path, monkeypatch, capsys, argv, out):
    monkeypatch.chdir(lab)
    target = lab / out if out else None
    before = _state(target) if target else None
    rc = main(list(argv))
    captured = capsys.readouterr()
    err = captured.err
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("vlab: error: "), err
    assert "Traceback" not in err and SECRET not in err + captured.out
    assert str(lab) not in err  # paths as given, relative to the working directory
    if target is not None:
        assert _state(target) == before  # not made, not replaced, not changed
    assert not _hidden(lab), _hidden(lab)
