"""Bad command-line values and sweep-file keys that an audit found accepted or answered with a
traceback: each exits with status 2 and one line naming the option (or the file and key) and
what is allowed, before anything is solved and without making ``--out``."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import ROOT

from vlab.cli import main

SCENE_B = str(ROOT / "rig_configs" / "model_B.toml")
B_FILE = str(ROOT / "measurements" / "B_1500mN_r1.csv")


def _refused(capsys, argv: list[str], out: Path, *needles: str) -> str:
    """``main(argv)`` exits 2 with one line holding every needle, no traceback, ``out`` not made."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.startswith("vlab: error: ") and err.count("\n") == 1, err
    for n in needles:
        assert n in err, (n, err)
    assert not out.exists()
    return err


def _calibrate(out: Path, *extra: str) -> list[str]:
    return ["calibrate", "--scene", SCENE_B, "--measured", B_FILE, "--out", str(out), *extra]


# ----------------------------------------------------------------------------- calibrate --vary


def test_calibrate_refuses_a_channel_named_twice(tmp_path, capsys):
    out = tmp_path / "out"
    argv = _calibrate(out, "--vary", "disc.k_mm4_Ns=40:1:100", "--channels", "P1_kPa,P1_kPa")
    _refused(capsys, argv, out, "--channels", "P1_kPa named twice")


@pytest.mark.parametrize("plain", [False, True])
@pytest.mark.parametrize("copy", [False, True])
def test_calibrate_refuses_a_record_given_twice(tmp_path, capsys, plain, copy):
    """The same record twice would be averaged as two repeats and halve their scatter; vlab's
    files carry a repeat number, plain CSVs (``--columns``) and copies are compared by content."""
    second = B_FILE
    if copy:
        second = str(tmp_path / "copy.csv")
        Path(second).write_bytes(Path(B_FILE).read_bytes())
    out = tmp_path / "out"
    argv = _calibrate(out, "--vary", "disc.E_MPa")
    argv[argv.index(B_FILE)] = f"{B_FILE},{second}"
    if plain:
        argv += ["--columns", "t=t_s,P1=P1_kPa"]
    how = "the same content as" if copy else "the same file"
    _refused(capsys, argv, out, "--measured", "given twice", how)


def test_calibrate_refuses_a_path_varied_twice(tmp_path, capsys):
    out = tmp_path / "out"
    argv = _calibrate(out, "--vary", "disc.k_mm4_Ns=40:1:100,disc.k_mm4_Ns=40:1:100")
    _refused(capsys, argv, out, "model_B.toml", "--vary", "disc.k_mm4_Ns is varied twice")


@pytest.mark.parametrize("vary", ["load.t_end_s=12:6:20", "instruments.rate_Hz", "load.level_N=1.5:1:3"])
def test_calibrate_refuses_a_path_without_sensitivities(tmp_path, capsys, vary):
    out = tmp_path / "out"
    err = _refused(capsys, _calibrate(out, "--vary", vary), out, "model_B.toml", "--vary", vary.split("=")[0])
    assert "not a material parameter" in err and "allowed: disc.<" in err and "k_mm4_Ns" in err


@pytest.mark.parametrize(
    ("vary", "needle"),
    [
        ("disc.nu=0.38:0.1:0.7", "upper = 0.7 is outside disc.nu's allowed range (-1, 0.5)"),
        ("disc.nu=0.6:0.1:0.7", "outside disc.nu's allowed range (-1, 0.5)"),
        ("disc.nu=0.3:-1:0.45", "lower = -1 is outside disc.nu's allowed range (-1, 0.5)"),
        ("load.level_N=1.5:0:1e300", "lower = 0 is outside load.level_N's allowed range (0, 100]"),
        ("disc.E_MPa=0.4:0:1", "lower = 0 is outside disc.E_MPa's allowed range [0.0001, 100000]"),
        ("disc.layer_E_factor=1:0:2", "outside disc.layer_E_factor's allowed range (0, inf)"),
    ],
)
def test_calibrate_refuses_values_outside_the_parameters_range(tmp_path, capsys, vary, needle):
    out = tmp_path / "out"
    _refused(capsys, _calibrate(out, "--vary", vary), out, "model_B.toml", "--vary", needle)


# ----------------------------------------------------------------------------- sweep files


def _sweep(tmp_path: Path, body: str, mode: str = "factorial") -> str:
    base = (ROOT / "rig_configs" / "model_G.toml").as_posix()
    f = tmp_path / "study.toml"
    f.write_text(f'base = "{base}"\nmode = "{mode}"\n{body}')
    return str(f)


@pytest.mark.parametrize(
    ("spec", "key", "needle"),
    [
        ('distribution = "uniform", low = -1e308, high = 1e308', ".high", "overflows a float"),
        ('distribution = "normal", mean = 0.4, sd = 1e307', ".sd", "the draws overflow"),
        ('distribution = "lognormal", median = 1e307, cv = 1.0', ".median", "the draws overflow"),
        ('distribution = "integers", low = 0, high = 99999999999999999999', ".high", "64-bit integers"),
        ('distribution = "uniform", low = -inf, high = 1.0', ".low", "finite number"),
    ],
)
def test_sweep_refuses_a_distribution_that_overflows(tmp_path, capsys, spec, key, needle):
    out = tmp_path / "out"
    sweep = _sweep(tmp_path, f'[random]\nn = 3\n[parameters]\n"disc.E_MPa" = {{ {spec} }}\n', "random")
    _refused(
        capsys,
        ["sweep", sweep, "--out", str(out)],
        out,
        "study.toml",
        f'parameters."disc.E_MPa"{key}',
        needle,
    )


def test_sweep_refuses_output_times_after_the_record(tmp_path, capsys):
    out = tmp_path / "out"
    sweep = _sweep(
        tmp_path, '[parameters]\n"meniscus.E_MPa" = [0.2, 0.4]\n[output]\ntimes_s = [1.0, 1000.0]\n'
    )
    _refused(
        capsys,
        ["sweep", sweep, "--out", str(out)],
        out,
        "study.toml: output.times_s[1]: 1000 s",
        "[0, 12] s",
        "load.t_end_s = 12.0",
    )


def test_sweep_refuses_output_times_after_a_varied_end(tmp_path, capsys):
    out = tmp_path / "out"
    sweep = _sweep(tmp_path, '[parameters]\n"load.t_end_s" = [12.0, 6.0]\n[output]\ntimes_s = [1.0, 8.0]\n')
    _refused(capsys, ["sweep", sweep, "--out", str(out)], out, "output.times_s[1]: 8 s", "[0, 6] s")


def test_sweep_names_the_file_for_its_scheduler(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    out = tmp_path / "out"
    sweep = _sweep(
        tmp_path, 'scheduler = "nonsense://nowhere"\n[parameters]\n"meniscus.E_MPa" = [0.2, 0.4]\n'
    )
    err = _refused(
        capsys, ["sweep", sweep, "--out", str(out)], out, "study.toml: scheduler: 'nonsense://nowhere'"
    )
    assert "--scheduler" not in err
    _refused(
        capsys, ["sweep", sweep, "--scheduler", "foo://x", "--out", str(out)], out, "--scheduler: foo://x"
    )


# ----------------------------------------------------------------------------- empty lists, columns


@pytest.mark.parametrize("value", ["", ",,,", " , "])
def test_run_refuses_an_empty_sensitivities_list(tmp_path, capsys, value):
    out = tmp_path / "out"
    argv = ["run", SCENE_B, "--sensitivities", value, "--out", str(out)]
    _refused(capsys, argv, out, "--sensitivities", "non-empty comma-separated list")


def test_bench_refuses_an_empty_parts_list_without_earlier_parts(tmp_path, capsys):
    out = tmp_path / "out"  # '' redraws an earlier bench's report: here there is none
    _refused(
        capsys,
        ["bench", "--parts", "", "--out", str(out)],
        out,
        "--parts",
        "holds no earlier parts to report",
    )


@pytest.mark.parametrize(
    ("columns", "needle"),
    [
        ("t=time,P1=p1,P1=p2", "--columns: 'P1' is given twice"),
        ("t=t_s,P1=P1_kPa,P1_kPa=P2_kPa", "columns: 'P1_kPa' maps P1_kPa a second time"),
        ("t=t_s,P1=P1_kPa,P2=P1_kPa", "columns: the file column 'P1_kPa' is mapped twice"),
    ],
)
def test_import_refuses_a_column_mapped_twice(tmp_path, capsys, columns, needle):
    out = tmp_path / "out.csv"
    argv = [
        "import",
        B_FILE,
        "--configuration",
        "B",
        "--level",
        "1.5",
        "--columns",
        columns,
        "--out",
        str(out),
    ]
    _refused(capsys, argv, out, needle)


def test_default_bounds_stay_inside_the_parameters_range():
    from vlab.workflows.calibration.varied import parse_vary
    from vlab.workflows.runner import resolve

    cfg, src = resolve(SCENE_B.replace("model_B", "model_F"), [])
    nu, e = parse_vary(["disc.nu", "disc.E_MPa"], cfg, src)
    assert (nu.lower, nu.initial) == (0.038, 0.38) and 0.49 < nu.upper < 0.5  # x 10 would be 3.8
    assert (e.lower, e.upper) == (e.initial / 10, e.initial * 10)  # inside [1e-4, 1e5]: as given
