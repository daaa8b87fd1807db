"""Measurement files: exact round trips, per-channel calibrations, clear errors for bad files,
averaging of repeats, scenes checked against files, and the shipped synthetic measurements."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import ROOT

from vlab.core.errors import ConfigError, MeasurementFileError
from vlab.rig import instruments as ins
from vlab.rig.instruments import sensor_sd
from vlab.rig.measurements import (
    CONFIGURATION_MENISCUS,
    Measurement,
    read_measurement,
    write_measurement,
)
from vlab.rig.repeats import average_repeats, check_scene
from vlab.workflows.runner import resolve

MEASUREMENTS = ROOT / "measurements"
RIG_CONFIGS = ROOT / "rig_configs"
CAL = [0.5, 1.0, 2.0, 4.0]  # deliberately different per channel


def _meta(**kw) -> dict:
    meta = {
        "vlab_measurement": 1,
        "configuration": "B",
        "meniscus": "none",
        "level_N": 1.5,
        "repeat": 1,
        "units": "volts",
        "rate_Hz": 100.0,
        "calibration_kPa_per_V": list(CAL),
        "lvdt_mm_per_V": 0.125,
    }
    meta.update(kw)
    return meta


def _volts(n: int = 50, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    df = pd.DataFrame({"t_s": np.arange(n) / 100.0})
    for c in ("P1_V", "P2_V", "P3_V", "P4_V", "V_V"):
        df[c] = rng.normal(size=n) * 3.0
    df.loc[3, "P2_V"] = 1.0 / 3.0  # digits that only an exact format keeps
    df.loc[4, "V_V"] = -0.0
    return df


def _engineering(n: int = 50, seed: int = 1, t0: float = 0.0, rate: float = 100.0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    df = pd.DataFrame({"t_s": t0 + np.arange(n) / rate, "V_mm": rng.normal(size=n) * 0.1})
    for c in ("P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa"):
        df[c] = rng.normal(size=n)
    df["F_N"] = np.abs(rng.normal(size=n)) * 1e-7 + math.pi
    return df[["t_s", "P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa", "V_mm", "F_N"]]  # the canonical order


def _write_text(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def _good_text(units: str = "volts") -> str:
    if units == "volts":
        head = "t_s,P1_V,P2_V,P3_V,P4_V,V_V"
        rows = ["0.0,0.1,0.2,0.3,0.4,0.5", "0.01,0.2,0.3,0.4,0.5,0.6", "0.02,0.3,0.4,0.5,0.6,0.7"]
    else:
        head = "t_s,V_mm,P1_kPa,P2_kPa,P3_kPa,P4_kPa"
        rows = ["0.0,0.1,0.2,0.3,0.4,0.5", "0.01,0.2,0.3,0.4,0.5,0.6", "0.02,0.3,0.4,0.5,0.6,0.7"]
    header = [
        "# vlab_measurement: 1",
        "# configuration: B",
        "# meniscus: none",
        "# level_N: 1.5",
        "# repeat: 1",
        f"# units: {units}",
        "# rate_Hz: 100",
    ]
    return "\n".join(header + [head] + rows) + "\n"


# ----------------------------------------------------------------------------- round trips


def test_volts_round_trip_is_exact_and_uses_each_channels_calibration(tmp_path: Path):
    volts = _volts()
    path = write_measurement(tmp_path / "b.csv", _meta(), volts)
    m = read_measurement(path)
    assert m.path == path and m.meta == _meta()
    pd.testing.assert_frame_equal(m.raw, volts, check_exact=True)
    assert list(m.data.columns) == ["t_s", "P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa", "V_mm"]
    for i, c in enumerate(("P1", "P2", "P3", "P4")):
        np.testing.assert_array_equal(m.data[f"{c}_kPa"], CAL[i] * volts[f"{c}_V"])
    np.testing.assert_array_equal(m.data["V_mm"], 0.125 * volts["V_V"])
    assert not list(tmp_path.glob(".*tmp"))  # atomic: no temporary file left


def test_volts_conversion_per_channel_with_unit_volts(tmp_path: Path):
    df = pd.DataFrame(
        {"t_s": [0.0, 0.01], **{c: [1.0, 2.0] for c in ("P1_V", "P2_V", "P3_V", "P4_V", "V_V")}}
    )
    m = read_measurement(write_measurement(tmp_path / "x.csv", _meta(), df))
    assert m.data.loc[1, ["P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa"]].tolist() == [1.0, 2.0, 4.0, 8.0]
    assert m.data.loc[1, "V_mm"] == 0.25


def test_volts_defaults_are_table_e1(tmp_path: Path):
    m = read_measurement(_write_text(tmp_path / "d.csv", _good_text("volts")))
    assert m.meta["calibration_kPa_per_V"] == [0.9824, 0.9833, 0.9831, 0.9825]
    assert m.meta["lvdt_mm_per_V"] == 0.1219
    assert m.data.loc[0, "P4_kPa"] == 0.9825 * 0.4 and m.data.loc[0, "V_mm"] == 0.1219 * 0.5


def test_engineering_round_trip_is_exact(tmp_path: Path):
    data = _engineering()
    data.loc[2, "P3_kPa"] = 1e-300
    data.loc[5, "P1_kPa"] = 2.0 / 3.0
    meta = _meta(units="engineering", synthetic=False, description="a test: commas, colons, and more")
    del meta["calibration_kPa_per_V"], meta["lvdt_mm_per_V"]
    m = read_measurement(write_measurement(tmp_path / "e.csv", meta, data))
    assert m.meta == meta
    pd.testing.assert_frame_equal(m.data, data, check_exact=True)


# ----------------------------------------------------------------------------- bad files


def _replace(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new, 1)


G = _good_text()
BAD = {
    "unknown_key": (
        _replace(G, "# rate_Hz: 100", "# rate_Hz: 100\n# operator: jan"),
        ["operator", "allowed: vlab_measurement, configuration"],
    ),
    "missing_key": (_replace(G, "# level_N: 1.5\n", ""), ["level_N"]),
    "version": (_replace(G, "vlab_measurement: 1", "vlab_measurement: 2"), ["vlab_measurement", "version 2"]),
    "units": (_replace(G, "units: volts", "units: millivolts"), ["units", "volts, engineering"]),
    "configuration": (_replace(G, "configuration: B", "configuration: E"), ["configuration", "A, B, C, D"]),
    "meniscus": (_replace(G, "meniscus: none", "meniscus: PU25"), ["meniscus", "PU20"]),
    "mismatch": (_replace(G, "meniscus: none", "meniscus: PU15"), ["meniscus", "configuration B"]),
    "level": (_replace(G, "level_N: 1.5", "level_N: 0"), ["level_N", "> 0"]),
    "rate": (_replace(G, "rate_Hz: 100", "rate_Hz: -100"), ["rate_Hz", "> 0"]),
    "calibration": (
        _replace(G, "# rate_Hz: 100", "# rate_Hz: 100\n# calibration_kPa_per_V: 0.98, 0.98"),
        ["calibration_kPa_per_V", "4"],
    ),
    "missing_channel": (
        G.replace(",P3_V", "")
        .replace(",0.3,0.4,0.5,", ",0.3,0.5,")
        .replace(",0.4,0.5,0.6,", ",0.4,0.6,")
        .replace(",0.5,0.6,0.7", ",0.5,0.7"),
        ["P3_V"],
    ),
    "unknown_column": (
        "\n".join([ln + ",1" if ln[0].isdigit() else ln for ln in G.splitlines()]).replace("V_V", "V_V,T_C")
        + "\n",
        ["T_C", "allowed: t_s, P1_V"],
    ),
    "nan": (_replace(G, "0.01,0.2,0.3", "0.01,nan,0.3"), ["P1_V", "row 2"]),
    "inf": (_replace(G, "0.02,0.3,0.4,0.5,0.6,0.7", "0.02,0.3,0.4,0.5,0.6,inf"), ["V_V", "row 3"]),
    "text": (_replace(G, "0.01,0.2,0.3,0.4", "0.01,0.2,0.3,abc"), ["P3_V", "row 2", "abc"]),
    "time": (_replace(G, "0.02,0.3", "0.01,0.3"), ["t_s", "row 3", "strictly increasing"]),
    "one_row": ("\n".join(G.splitlines()[:-2]) + "\n", ["at least 2"]),
    "fields": (_replace(G, "0.01,0.2,0.3,0.4,0.5,0.6", "0.01,0.2,0.3,0.4,0.5"), ["row 2", "fields"]),
    "no_header": ("\n".join(G.splitlines()[7:]) + "\n", ["no header"]),
    "repeat": (_replace(G, "repeat: 1", "repeat: 0"), ["repeat"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_file_names_the_file_and_the_place(tmp_path: Path, case: str):
    text, words = BAD[case]
    path = _write_text(tmp_path / f"bad_{case}.csv", text)
    with pytest.raises(MeasurementFileError) as err:
        read_measurement(path)
    msg = str(err.value)
    assert str(path) in msg
    for w in words:
        assert w in msg, (case, msg)


def test_missing_file(tmp_path: Path):
    with pytest.raises(MeasurementFileError, match="nope.csv: file not found"):
        read_measurement(tmp_path / "nope.csv")


def test_write_refuses_what_it_could_not_read_back(tmp_path: Path):
    bad = _volts()
    bad.loc[7, "P1_V"] = np.nan
    with pytest.raises(MeasurementFileError, match=r"w\.csv: column P1_V, row 8"):
        write_measurement(tmp_path / "w.csv", _meta(), bad)
    with pytest.raises(MeasurementFileError, match="unknown column 'P1_kPa' for units = volts"):
        write_measurement(tmp_path / "w.csv", _meta(), _engineering())  # engineering data, volts header
    with pytest.raises(MeasurementFileError, match="missing column 'V_V'"):
        write_measurement(tmp_path / "w.csv", _meta(), _volts().drop(columns="V_V"))
    with pytest.raises(MeasurementFileError, match="unknown header key 'operator'"):
        write_measurement(tmp_path / "w.csv", _meta(operator="jan"), _volts())
    assert not list(tmp_path.iterdir())  # nothing written


# ----------------------------------------------------------------------------- repeats


def _measurement(data: pd.DataFrame, repeat: int, **meta) -> Measurement:
    return Measurement(_meta(units="engineering", repeat=repeat, **meta), data, Path(f"r{repeat}.csv"))


def test_average_of_known_inputs():
    a, b, c = _engineering(seed=1), _engineering(seed=2), _engineering(seed=3)
    avg = average_repeats([_measurement(a, 1), _measurement(b, 2), _measurement(c, 3, synthetic=True)])
    for col in ("V_mm", "P1_kPa", "P4_kPa", "F_N"):
        x = np.stack([a[col], b[col], c[col]])
        np.testing.assert_allclose(avg.data[col], x.mean(axis=0), rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(avg.data[col + "_sd"], x.std(axis=0, ddof=1), rtol=1e-12, atol=1e-15)
    assert avg.meta["repeats"] == [1, 2, 3] and avg.meta["n_repeats"] == 3
    assert avg.meta["synthetic"] is True  # never lost by averaging
    assert avg.sources == (Path("r1.csv"), Path("r2.csv"), Path("r3.csv"))
    # two values: sd = |a - b| / sqrt(2)
    two = average_repeats([_measurement(a, 1), _measurement(b, 2)])
    np.testing.assert_allclose(
        two.data["P2_kPa_sd"], np.abs(a["P2_kPa"] - b["P2_kPa"]) / np.sqrt(2), rtol=1e-12
    )


def test_average_single_file_has_zero_sd_and_writes_back(tmp_path: Path):
    a = _engineering()
    avg = average_repeats([_measurement(a, 1)])
    assert (avg.data.filter(like="_sd") == 0).all().all()
    back = read_measurement(write_measurement(tmp_path / "avg.csv", avg.meta, avg.data))
    pd.testing.assert_frame_equal(back.data, avg.data, check_exact=True)
    assert back.meta == avg.meta


def test_average_rejects_different_configuration_or_level_or_repeat():
    a = _engineering()
    with pytest.raises(MeasurementFileError, match=r"r2\.csv: header key 'configuration'"):
        average_repeats([_measurement(a, 1), _measurement(a, 2, configuration="A", meniscus="PU15")])
    with pytest.raises(MeasurementFileError, match=r"r2\.csv: header key 'level_N'"):
        average_repeats([_measurement(a, 1), _measurement(a, 2, level_N=0.75)])
    with pytest.raises(MeasurementFileError, match="same repeat given twice"):
        average_repeats([_measurement(a, 1), _measurement(a, 1)])


def test_average_interpolates_differing_time_bases():
    t1 = np.arange(0.0, 2.0 + 1e-12, 0.01)
    t2 = np.arange(0.005, 2.5, 0.02)  # other rate, other start, other end

    def linear(t, s):
        return pd.DataFrame({"t_s": t, "V_mm": s * t, **{f"P{i}_kPa": s * i * t + 1 for i in range(1, 5)}})

    avg = average_repeats([_measurement(linear(t1, 1.0), 1), _measurement(linear(t2, 3.0), 2)])
    t = avg.data["t_s"].to_numpy()
    assert t[0] == pytest.approx(0.01) and t[-1] == pytest.approx(2.0)  # the intersection, first's times
    np.testing.assert_array_equal(t, t1[(t1 >= 0.005) & (t1 <= 2.0)])
    np.testing.assert_allclose(avg.data["V_mm"], 2.0 * t, rtol=1e-12)  # linear data: exact interpolation
    np.testing.assert_allclose(avg.data["P3_kPa_sd"], np.sqrt(2.0) * 3 * t, rtol=1e-12)
    assert "F_N" not in avg.data  # only the columns all repeats have
    assert "interpolated" in avg.meta["description"]


# ----------------------------------------------------------------------------- scene check


def test_check_scene(tmp_path: Path):
    m = read_measurement(_write_text(tmp_path / "b.csv", _good_text()))  # a record of 0.02 s
    cfg, src = resolve(RIG_CONFIGS / "model_B.toml")
    check_scene(m, cfg, src, until_s=0.02)  # an explicit window inside the record
    cfg, src = resolve(RIG_CONFIGS / "model_A.toml")
    with pytest.raises(ConfigError) as err:
        check_scene(m, cfg, src, until_s=0.02)
    assert err.value.key == "meniscus.present"
    assert "b.csv" in str(err.value) and "model_A.toml" in str(err.value)
    cfg, src = resolve(RIG_CONFIGS / "model_B.toml", ["load.level_N=0.75"])
    with pytest.raises(ConfigError) as err:
        check_scene(m, cfg, src, until_s=0.02)
    assert err.value.key == "load.level_N" and "b.csv" in str(err.value)
    # another sampling rate is accepted: the fit compares the record at the model's output times
    cfg, src = resolve(RIG_CONFIGS / "model_B.toml", ["instruments.rate_Hz=200.0"])
    check_scene(m, cfg, src, until_s=0.02)
    cfg, src = resolve(RIG_CONFIGS / "model_B.toml", ["load.level_N=1.5000000000001"])
    check_scene(m, cfg, src, until_s=0.02)  # within the relative 1e-9


# ----------------------------------------------------------------------------- weights


def test_sensor_sd_from_the_error_budget():
    sd = sensor_sd(["P1_kPa", "P4_kPa", "V_mm", "P2"])
    gauges, lvdt = ins.default_instruments()
    t_rms = 12.0 / math.sqrt(3.0)
    assert sd["P1_kPa"] == pytest.approx(float(gauges[0].error_sd_kPa(t_rms)))
    assert sd["V_mm"] == pytest.approx(float(lvdt.error_sd_mm(t_rms)))
    assert 3.0 < 0.06 / sd["P1_kPa"] < 5.0  # the documents' +-0.06 kPa is ~4 sigma in the budget
    assert 3.0 < 0.0074 / sd["V_mm"] < 5.0
    assert sd["P4_kPa"] > sd["P1_kPa"]  # P4's calibration residual 0.0063 > P1's 0.0054
    with pytest.raises(ValueError, match="F_N"):
        sensor_sd(["F_N"])


# ----------------------------------------------------------------------------- shipped data

SHIPPED = sorted(MEASUREMENTS.glob("*.csv"))


def test_shipped_measurements_are_complete_and_say_synthetic():
    assert len(SHIPPED) == 24
    seen = set()
    for path in SHIPPED:
        m = read_measurement(path)
        meta = m.meta
        assert meta["synthetic"] is True and "SYNTHETIC" in meta["description"]
        assert meta["units"] == "volts" and meta["meniscus"] == CONFIGURATION_MENISCUS[meta["configuration"]]
        assert m.data["t_s"].iloc[-1] == pytest.approx(12.0) and len(m.data) == 1201
        side = json.loads(path.with_suffix(".json").read_text())
        assert side["synthetic"] is True and "NOT A LABORATORY MEASUREMENT" in side["notice"]
        assert side["regenerate"].startswith("vlab synthesize --out measurements ")
        assert f"--configurations {meta['configuration']} " in side["regenerate"]
        assert side["truth"]["scene"]["kind"] == "indentation_rig"
        assert side["truth"]["scene"]["seed"] == side["seed"]
        assert side["truth"]["scene"]["meniscus"]["present"] == (meta["meniscus"] != "none")
        assert side["outside_fitted_model_class"] and "numpy" in side["versions"]
        check_scene(m, _nominal(side["truth"]["scene"], meta["level_N"]), str(path))
        seen.add((meta["configuration"], meta["level_N"], meta["repeat"]))
    assert seen == {(c, lv, r) for c in "ABCD" for lv in (0.75, 1.5, 2.25) for r in (1, 2)}
    assert len({json.loads(p.with_suffix(".json").read_text())["seed"] for p in SHIPPED}) == 24
    assert (MEASUREMENTS / "README.md").read_text().lower().count("synthetic") >= 3


def _nominal(scene: dict, level: float) -> dict:
    cfg = json.loads(json.dumps(scene))
    cfg["load"]["level_N"] = level  # the truth's actual level scatters around the nominal one
    return cfg


def test_shipped_physics_is_plausible():
    """The documents' qualitative facts hold for the means of the shipped 1.5 N sets."""

    def mean(conf):
        ms = [read_measurement(MEASUREMENTS / f"{conf}_1500mN_r{r}.csv") for r in (1, 2)]
        return average_repeats(ms).data

    d = {c: mean(c) for c in "ABCD"}
    at = {c: d[c].set_index(d[c]["t_s"].round(2)) for c in d}
    p1 = {c: at[c].loc[1.7, "P1_kPa"] for c in d}
    v_end = {c: at[c]["V_mm"].iloc[-100:].mean() for c in d}
    assert 2.0 < p1["B"] / p1["A"] < 3.5 and 2.5 < v_end["B"] / v_end["A"] < 4.5  # documents: 2.5, 3.5
    assert p1["C"] > p1["A"] > p1["D"] and v_end["C"] > v_end["A"] > v_end["D"]
    assert at["B"]["V_mm"].iloc[-100:].mean() > at["B"].loc[8.0:9.0, "V_mm"].mean()  # still creeping


# ----------------------------------------------------------------------------- the generator


@pytest.mark.slow
def test_generator_is_reproducible_and_physical(tmp_path: Path):
    from vlab.workflows.synthetic import generate

    a = generate(tmp_path / "a", "B", (1.5,), repeats=1, t_end_s=2.0)
    b = generate(tmp_path / "b", "B", (1.5,), repeats=1, t_end_s=2.0)
    assert [p.name for p in a] == ["B_1500mN_r1.csv"]
    assert a[0].read_bytes() == b[0].read_bytes()
    m = read_measurement(a[0])
    side = json.loads(a[0].with_suffix(".json").read_text())
    assert side["regenerate"].endswith("--configurations B --levels 1.5 --repeats 1 --t-end 2.0")
    d = m.data.set_index(m.data["t_s"].round(2))
    ld = side["truth"]["scene"]["load"]
    end = ld["level_N"] / ld["flow_N_s"]  # the end of the stream (equal gate ramps)
    late = d.loc[end - 0.1 : end]
    assert late["P1_kPa"].mean() > 1.0 and late["P1_kPa"].mean() > 5 * late["P4_kPa"].mean()
    windows = [d.loc[t0 : t0 + 0.1, "V_mm"].mean() for t0 in np.arange(0.0, end - 0.1, 0.2)]
    assert np.all(np.diff(windows) > 0)  # V rises through the ramp (means of 0.1 s, above the noise)


@pytest.mark.slow
def test_shipped_file_matches_its_regeneration(tmp_path: Path):
    """Regenerating a shipped file from its sidecar's recipe gives the same volts (to the ADC step:
    exact on the platform that made it; a rounding flip elsewhere is one step)."""
    from vlab.workflows.synthetic import generate

    new = generate(tmp_path, "B", (0.75,), repeats=1)[0]
    old = read_measurement(MEASUREMENTS / new.name)
    lsb = ins.Adc().lsb_V
    diff = np.abs(read_measurement(new).raw.to_numpy() - old.raw.to_numpy())
    assert diff.max() <= 1.01 * lsb, "the shipped measurements are stale: run `vlab synthesize`"


def test_cli_synthesize_bad_arguments_exit_2(tmp_path: Path, capsys):
    from vlab.cli import main

    assert main(["synthesize", "--out", str(tmp_path / "x"), "--configurations", "BX"]) == 2
    assert "configurations" in capsys.readouterr().err
    assert main(["synthesize", "--out", str(tmp_path / "x"), "--levels", "-1"]) == 2
    assert not (tmp_path / "x").exists()
