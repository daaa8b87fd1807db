"""The examples run, and each shows what it says (one checked number or fact per example)."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pandas as pd
import pytest
from conftest import ROOT

EXAMPLES = ROOT / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_example_is_tested():
    assert {p.stem for p in EXAMPLES.glob("*.py")} == {
        "virtual_experiment",
        "calibrate_own_csv",
        "meniscus_sweep",
    }


@pytest.mark.slow
def test_virtual_experiment(tmp_path):
    out = _load("virtual_experiment").main(tmp_path / "ve")
    tr = pd.read_csv(tmp_path / "ve" / "traces.csv")
    assert out["P1_peak_kPa"] == pytest.approx(tr["P1_kPa"].max(), rel=1e-9)
    assert 1.0 < out["P1_peak_t_s"] <= 1.72 + 1e-9  # P1 peaks before the load's end (T2), not after
    rec = json.loads((tmp_path / "ve" / "run.json").read_text())
    assert "traces.png" in rec["files"]


@pytest.mark.slow
def test_calibrate_own_csv(tmp_path):
    out = _load("calibrate_own_csv").main(tmp_path / "cal")
    for path, truth in out["truth"].items():  # the truth recovered from the noisy 250 Hz plain CSV
        assert abs(out["values"][path] - truth) < 0.02 * truth, (path, out["values"][path])


@pytest.mark.slow
def test_meniscus_sweep(tmp_path):
    out = _load("meniscus_sweep").main(tmp_path / "sw")
    assert out["counts"]["succeeded"] == 3 and out["counts"]["failed"] == 0
    t = out["table"]
    at_t2 = t[np.isclose(t["t_s"], 1.72)].sort_values("meniscus.E_MPa")
    assert np.all(np.diff(at_t2["V_mm"]) < 0)  # a stiffer meniscus: less indentation
    assert (tmp_path / "sw" / "meniscus_sweep.png").stat().st_size > 10_000
