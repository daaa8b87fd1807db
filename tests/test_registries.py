"""What is declared once is registered once: a new solid law, scene kind or instrument is one
class (or record) and one registration, and the schemas, parsers, acquisition and files follow."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest
from conftest import ROOT, VERIFICATION

from vlab.core.errors import ConfigError
from vlab.physics.laws import NU, SOLIDS, Param, all_params
from vlab.physics.solids import SolidLaw, isotropic_d
from vlab.rig.instruments import INSTRUMENTS, PressureGauge
from vlab.rig.measurements import read_measurement, write_measurement
from vlab.scenes import KINDS, RunResult, SceneKind
from vlab.scenes.indentation import scene_from_config
from vlab.solve.stats import SolverStats
from vlab.workflows.runner import execute, resolve


@dataclass(frozen=True)
class ShearElastic(SolidLaw):
    """A toy law: the isotropic elastic solid parametrised by its shear modulus."""

    PARAMS = (Param("mu_MPa", "MPa", "toy: shear modulus", modulus=True), NU)
    mu_MPa: float
    nu: float

    def d_matrix(self) -> np.ndarray:
        return isotropic_d(2 * self.mu_MPa * (1 + self.nu), self.nu)

    @property
    def equilibrium_modulus_MPa(self) -> float:
        return 2 * self.mu_MPa * (1 + self.nu)


def test_a_new_solid_law_is_one_class_and_one_registration():
    e, nu = 0.5, 0.1  # the shipped creep scene's material
    with SOLIDS.temporarily("shear_elastic", ShearElastic):
        cfg, src = resolve(
            VERIFICATION / "confined_creep.toml",
            ['material.solid="shear_elastic"', f"material.mu_MPa={e / (2 * (1 + nu))!r}"],
        )
        toy = execute(cfg, src).traces
        with pytest.raises(ConfigError, match=r"material\.mu_MPa.*outside the allowed range"):
            resolve(
                VERIFICATION / "confined_creep.toml",
                ['material.solid="shear_elastic"', "material.mu_MPa=-1.0"],
            )
    ref = execute(*resolve(VERIFICATION / "confined_creep.toml", [])).traces
    for c in ("u_top_mm", "p_bottom_MPa"):
        assert np.max(np.abs(toy[c] - ref[c])) <= 1e-12 * np.max(np.abs(ref[c]))
    assert "mu_MPa" not in all_params()  # gone with its law


def test_a_parameter_is_declared_once():
    clash = type("Clash", (ShearElastic,), {"PARAMS": (Param("nu", "", "another nu"),)})
    with SOLIDS.temporarily("clash", clash), pytest.raises(TypeError, match="declared twice"):
        all_params()


def test_a_new_scene_kind_is_one_record(tmp_path):
    from vlab.io.config import Field

    def run(cfg, source):
        t = np.linspace(0.0, cfg["t_end_s"], 5)
        return RunResult(pd.DataFrame({"t_s": t, "x_mm": cfg["rate_mm_s"] * t}), SolverStats())

    kind = SceneKind(
        "toy_kind",
        lambda: {
            "kind": Field("str", choices=("toy_kind",)),
            "t_end_s": Field("float", 1.0, lo=0.0, lo_open=True),
            "rate_mm_s": Field("float", 2.0),
        },
        run,
        "none",
        "a toy",
    )
    path = tmp_path / "toy.toml"
    path.write_text('kind = "toy_kind"\nt_end_s = 4.0\n')
    with KINDS.temporarily("toy_kind", kind):
        tr = execute(*resolve(path)).traces
        assert tr["x_mm"].iloc[-1] == 8.0
        path.write_text('kind = "toy_kind"\nt_end_s = -4.0\n')
        with pytest.raises(ConfigError, match="t_end_s"):
            resolve(path)
    path.write_text('kind = "toy_kind"\n')
    with pytest.raises(ConfigError, match="unknown scene kind 'toy_kind'"):
        resolve(path)


@pytest.mark.slow
def test_a_new_instrument_is_one_registry_entry(tmp_path):
    """A fifth gauge at the axis: the rig's traces, acquisition and measurement files carry it,
    and it reads exactly what P1 (also at the axis) reads."""
    p5 = PressureGauge("P5", r_mm=0.0, kPa_per_V=0.98, calibration_sd_kPa=0.006, colour="C5")
    with INSTRUMENTS.temporarily("P5", p5):
        cfg, src = resolve(
            ROOT / "rig_configs" / "model_B.toml",
            ["load.t_end_s=2.0", "instruments.channels_r_mm=[0.0, 7.0, 14.0, 21.0, 0.0]"],
        )
        out = execute(cfg, src)
        tr, meas = out.traces, out.tables["measured"]
        assert list(tr.columns) == ["t_s", "F_N", "P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa", "V_mm", "P5_kPa"]
        assert np.array_equal(tr["P5_kPa"], tr["P1_kPa"]) and tr["P1_kPa"].max() > 0.1
        assert "P5_V" in meas and "P5_kPa" in meas
        noise = meas["P5_kPa"] - tr["P5_kPa"]
        assert 0 < noise.std() < 0.05  # its own noise, of the size of its error budget
        meta = {
            "vlab_measurement": 1,
            "configuration": "B",
            "meniscus": "none",
            "level_N": 1.5,
            "repeat": 1,
            "units": "volts",
            "rate_Hz": 100.0,
            "calibration_kPa_per_V": [0.9824, 0.9833, 0.9831, 0.9825, 0.98],
        }
        volts = meas[["t_s", "P1_V", "P2_V", "P3_V", "P4_V", "V_V", "P5_V"]]
        back = read_measurement(write_measurement(tmp_path / "m.csv", meta, volts))
        assert np.allclose(back.data["P5_kPa"], meas["P5_kPa"], rtol=0, atol=1e-12)
        with pytest.raises(ConfigError, match="expected 5 radii"):
            scene_from_config(*resolve(ROOT / "rig_configs" / "model_B.toml", []))
