"""Shared helpers: shipped scenes, runs through the library API, errors against analytic solutions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vlab import analytic
from vlab.runner import execute, resolve

ROOT = Path(__file__).resolve().parents[1]
VERIFICATION = ROOT / "rig_configs" / "verification"


def run_scene(name: str, *overrides: str):
    """Run a shipped verification scene with ``--set``-style overrides; return (config, output)."""
    cfg, source = resolve(VERIFICATION / name, list(overrides))
    return cfg, execute(cfg, source)


def moduli(cfg: dict) -> tuple[float, float, float]:
    m = cfg["material"]
    e = analytic.elastic_moduli(m["E_MPa"], m["nu"])
    return e.HA_MPa, e.mu_MPa, m["k_mm4_Ns"]


def reference(cfg: dict, t: np.ndarray):
    """The analytical solution of a verification scene at times t."""
    ha, _, k = moduli(cfg)
    sp, ld, m = cfg["specimen"], cfg["load"], cfg["material"]
    if cfg["kind"] == "confined_compression":
        if ld["control"] == "stress":
            return analytic.confined_creep(t, height_mm=sp["height_mm"], HA_MPa=ha, k_mm4_Ns=k,
                                           stress_MPa=ld["target"], ramp_s=ld["ramp_s"])
        return analytic.confined_relaxation(t, height_mm=sp["height_mm"], HA_MPa=ha, k_mm4_Ns=k,
                                            strain=ld["target"], ramp_s=ld["ramp_s"])
    return analytic.unconfined_relaxation(t, radius_mm=sp["radius_mm"], height_mm=sp["height_mm"],
                                          E_MPa=m["E_MPa"], nu=m["nu"], k_mm4_Ns=k,
                                          strain=ld["target"], ramp_s=ld["ramp_s"])


def compute_errors(cfg: dict, traces) -> dict[str, float]:
    """Max error over the whole history of each trace, relative to its equilibrium scale.

    Confined creep: u_top by the equilibrium settlement, p_bottom by the applied stress;
    confined relaxation: sigma_top and p_bottom by the equilibrium stress H_A eps;
    unconfined: F by the equilibrium force E eps pi a^2, ur_edge by nu eps a.
    """
    t = traces["t_s"].to_numpy()
    ref = reference(cfg, t)
    ha, _, _ = moduli(cfg)
    sp, ld, m = cfg["specimen"], cfg["load"], cfg["material"]
    if cfg["kind"] == "confined_compression":
        if ld["control"] == "stress":
            scales = {"u_top_mm": ld["target"] * sp["height_mm"] / ha, "p_bottom_MPa": ld["target"]}
            refs = {"u_top_mm": ref.u_top_mm, "p_bottom_MPa": ref.p_bottom_MPa}
        else:
            s_eq = ha * ld["target"]
            scales = {"sigma_top_MPa": s_eq, "p_bottom_MPa": s_eq}
            refs = {"sigma_top_MPa": ref.sigma_top_MPa, "p_bottom_MPa": ref.p_bottom_MPa}
    else:
        a = sp["radius_mm"]
        scales = {"F_N": m["E_MPa"] * ld["target"] * np.pi * a**2, "ur_edge_mm": m["nu"] * ld["target"] * a}
        refs = {"F_N": ref.F_N, "ur_edge_mm": ref.ur_edge_mm}
    return {k: float(np.max(np.abs(traces[k].to_numpy() - refs[k])) / scales[k]) for k in scales}


@pytest.fixture
def tmp_out(tmp_path: Path) -> Path:
    return tmp_path / "out"
