"""Your own traces in: a plain CSV read with declared columns and units, resampled, written in
vlab's format as measured data; bad files refused with one line naming the file and the key."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import vlab
from vlab.cli import main
from vlab.rig.measurements import read_measurement


def _plain(tmp_path, rate=1000.0, n=501, jitter=0.0):
    t = np.arange(n) / rate
    t = t + jitter * np.sin(7.0 * np.arange(n)) / rate
    t[0] = 0.0
    df = pd.DataFrame(
        {"time_ms": 1e3 * t, "p1": 1e3 * (2.0 + t), "p3": 1e3 * 0.5 * t, "lvdt": 1e3 * (0.1 + 0.2 * t)}
    )
    path = tmp_path / "mine.csv"
    df.to_csv(path, index=False)
    return path, t


ARGS = [
    "--configuration",
    "B",
    "--level",
    "1.5",
    "--columns",
    "t=time_ms,P1=p1,P3=p3,V=lvdt",
    "--units",
    "P=Pa,V=um,t=ms",
]


def test_import_round_trip_preserves_the_data(tmp_path, capsys):
    path, t = _plain(tmp_path)
    out = tmp_path / "B_mine.csv"
    assert main(["import", str(path), *ARGS, "--out", str(out)]) == 0
    assert "501 samples at 1000 Hz" in capsys.readouterr().out
    m = read_measurement(out)
    assert m.meta["synthetic"] is False and m.meta["units"] == "engineering"
    assert m.meta["configuration"] == "B" and m.meta["level_N"] == 1.5 and m.meta["rate_Hz"] == 1000.0
    assert "mine.csv" in m.meta["description"]
    assert list(m.data.columns) == ["t_s", "P1_kPa", "P3_kPa", "V_mm"]
    np.testing.assert_allclose(m.data["t_s"], t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.data["P1_kPa"], 2.0 + t, rtol=1e-12)
    np.testing.assert_allclose(m.data["V_mm"], 0.1 + 0.2 * t, rtol=1e-12)
    again = vlab.read_csv_trace(
        path,
        configuration="B",
        level_N=1.5,
        columns={"t": "time_ms", "P1": "p1", "P3": "p3", "V": "lvdt"},
        units={"t": "ms", "P": "Pa", "V": "um"},
    )
    np.testing.assert_array_equal(again.data.to_numpy(), m.data.to_numpy())  # written, read back exactly


def test_import_makes_missing_folders_and_leaves_none_behind_a_failure(tmp_path, capsys):
    path, _ = _plain(tmp_path)
    out = tmp_path / "new" / "deeper" / "B_mine.csv"
    assert main(["import", str(path), *ARGS, "--out", str(out)]) == 0
    assert read_measurement(out).meta["configuration"] == "B"
    assert sorted(p.name for p in out.parent.iterdir()) == ["B_mine.csv"]  # no temporary left
    bad = tmp_path / "other" / "B_bad.csv"  # a column the file does not have: nothing made
    assert main(["import", str(path), *ARGS[:5], "t=time_ms,P1=nope", "--out", str(bad)]) == 2
    assert "nope" in capsys.readouterr().err
    assert not (tmp_path / "other").exists()


def test_import_never_overwrites_its_input_or_another_file(tmp_path, capsys):
    path, _ = _plain(tmp_path)
    before = path.read_bytes()
    assert main(["import", str(path), *ARGS, "--out", str(path)]) == 2  # its own input
    assert "is not a vlab measurement file; it is not replaced" in capsys.readouterr().err
    assert path.read_bytes() == before
    out = tmp_path / "B_mine.csv"
    assert main(["import", str(path), *ARGS, "--out", str(out)]) == 0
    assert main(["import", str(path), *ARGS, "--out", str(out)]) == 0  # an earlier import: replaced
    assert read_measurement(out).meta["configuration"] == "B"


def test_an_uneven_record_is_resampled(tmp_path):
    path, _ = _plain(tmp_path, jitter=0.2)
    m = vlab.read_csv_trace(
        path,
        configuration="B",
        level_N=1.5,
        columns={"t": "time_ms", "P1": "p1"},
        units={"t": "ms", "P": "Pa"},
        rate_Hz=200.0,
    )
    assert np.allclose(np.diff(m.data["t_s"]), 1 / 200.0)
    np.testing.assert_allclose(m.data["P1_kPa"], 2.0 + m.data["t_s"], rtol=1e-12)  # linear: exact
    assert "resampled to 200 Hz" in m.meta["description"]


@pytest.mark.parametrize(
    "edit, fragment",
    [
        (["--columns", "t=time_ms,P1=nope"], "'nope'"),
        (["--columns", "t=time_ms,P9=p1"], "unknown key 'P9'"),
        (["--units", "P=furlong"], "'furlong' is not a unit of P"),
        (["--level", "7"], "level_N: 7.0 is not allowed; expected a number in (0, 4]"),
        (["--rate", "1e9"], "rate_Hz"),
        (["--t0", "100"], "t0_s"),
    ],
)
def test_bad_import_is_one_line_naming_file_and_key(tmp_path, capsys, edit, fragment):
    path, _ = _plain(tmp_path)
    args = list(ARGS)
    for i in range(0, len(edit), 2):
        if edit[i] in args:
            args[args.index(edit[i]) + 1] = edit[i + 1]
        else:
            args += edit[i : i + 2]
    out = tmp_path / "x.csv"
    assert main(["import", str(path), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("vlab: error: ")
    assert fragment in err and "mine.csv" in err
    assert not out.exists()


def test_bad_rows_are_named(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    argv = ["import", str(path), "--configuration", "B", "--level", "1.5", "--columns", "t=time_ms,P1=p1"]
    argv += ["--out", str(tmp_path / "o.csv")]
    path.write_text("time_ms,p1\n0,1\n1,x\n2,3\n")
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and "column 'p1', row 2" in err
    path.write_text("time_ms,p1\n0,1\n2,1\n1,3\n")
    assert main(argv) == 2
    assert "not strictly increasing" in capsys.readouterr().err


@pytest.mark.slow
def test_calibrate_a_plain_csv_at_another_rate_api_equals_cli(tmp_path, capsys):
    """A 250 Hz record of three channels in Pa and um, fitted through the API and the command line:
    the same values, and the report states the rates."""
    scene_path = "rig_configs/model_F.toml"  # B's configuration with the documents' elastic disc
    truth = vlab.load_scene(
        scene_path, {"load.t_end_s": 2.0, "instruments.rate_Hz": 250.0, "disc.E_MPa": 0.3}
    )
    m = truth.run().measured
    plain = pd.DataFrame(
        {"t": m["t_s"], "a": 1e3 * m["P1_kPa"], "b": 1e3 * m["P2_kPa"], "v": 1e3 * m["V_mm"]}
    )
    plain.to_csv(tmp_path / "mine.csv", index=False)
    columns, units = {"t": "t", "P1": "a", "P2": "b", "V": "v"}, {"P": "Pa", "V": "um"}
    fit = vlab.calibrate(
        scene_path,
        str(tmp_path / "mine.csv"),
        ["disc.E_MPa"],
        overrides={"load.t_end_s": 2.0},
        window=(0.0, 2.0),
        columns=columns,
        units=units,
    )
    assert fit.problem.windows.channels == ("P1_kPa", "P2_kPa", "V_mm")
    assert abs(fit.values["disc.E_MPa"] - 0.3) < 5 * fit.stderr["disc.E_MPa"] + 0.01
    assert fit.params["disc__E_MPa"].value == fit.values["disc.E_MPa"]
    assert "measured at 250 Hz, compared at the model's 100 Hz output times" in fit.report()
    rc = main(
        [
            "calibrate",
            "--scene",
            scene_path,
            "--measured",
            str(tmp_path / "mine.csv"),
            "--vary",
            "disc.E_MPa",
            "--set",
            "load.t_end_s=2.0",
            "--window",
            "0:2",
            "--columns",
            "t=t,P1=a,P2=b,V=v",
            "--units",
            "P=Pa,V=um",
            "--out",
            str(tmp_path / "cal"),
        ]
    )
    assert rc == 0
    import json

    rec = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    assert abs(rec["values"]["disc.E_MPa"] - fit.values["disc.E_MPa"]) <= 1e-12 * fit.values["disc.E_MPa"]
