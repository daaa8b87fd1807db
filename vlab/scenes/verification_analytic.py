"""The analytical solutions of the verification scenes and the errors of their traces against
them (split from :mod:`vlab.scenes.verification`, which re-exports them)."""

from __future__ import annotations

import numpy as np

from vlab.physics import analytic


def moduli(cfg: dict) -> tuple[float, float, float]:
    """(H_A, mu, k) of an elastic verification scene's material."""
    m = cfg["material"]
    e = analytic.elastic_moduli(m["E_MPa"], m["nu"])
    return e.HA_MPa, e.mu_MPa, m["k_mm4_Ns"]


def analytic_reference(cfg: dict, t: np.ndarray):
    """The analytical solution of a verification scene at times t."""
    ha, _, k = moduli(cfg)
    sp, ld, m = cfg["specimen"], cfg["load"], cfg["material"]
    if cfg["kind"] == "confined_compression":
        if ld["control"] == "stress":
            return analytic.confined_creep(
                t,
                height_mm=sp["height_mm"],
                HA_MPa=ha,
                k_mm4_Ns=k,
                stress_MPa=ld["target"],
                ramp_s=ld["ramp_s"],
            )
        return analytic.confined_relaxation(
            t, height_mm=sp["height_mm"], HA_MPa=ha, k_mm4_Ns=k, strain=ld["target"], ramp_s=ld["ramp_s"]
        )
    return analytic.unconfined_relaxation(
        t,
        radius_mm=sp["radius_mm"],
        height_mm=sp["height_mm"],
        E_MPa=m["E_MPa"],
        nu=m["nu"],
        k_mm4_Ns=k,
        strain=ld["target"],
        ramp_s=ld["ramp_s"],
    )


def analytic_scales(cfg: dict) -> dict[str, float]:
    """Each checked trace's equilibrium scale.

    Confined creep: u_top by the equilibrium settlement, p_bottom by the applied stress;
    confined relaxation: sigma_top and p_bottom by the equilibrium stress H_A eps;
    unconfined: F by the equilibrium force E eps pi a^2, ur_edge by nu eps a.
    """
    ha, _, _ = moduli(cfg)
    sp, ld, m = cfg["specimen"], cfg["load"], cfg["material"]
    if cfg["kind"] == "confined_compression":
        if ld["control"] == "stress":
            return {"u_top_mm": ld["target"] * sp["height_mm"] / ha, "p_bottom_MPa": ld["target"]}
        s_eq = ha * ld["target"]
        return {"sigma_top_MPa": s_eq, "p_bottom_MPa": s_eq}
    a = sp["radius_mm"]
    return {"F_N": m["E_MPa"] * ld["target"] * np.pi * a**2, "ur_edge_mm": m["nu"] * ld["target"] * a}


def analytic_errors(cfg: dict, traces, peak: bool = False) -> dict[str, float]:
    """Max error over the whole history of each trace, relative to its equilibrium scale
    (:func:`analytic_scales`), or with ``peak`` to the largest magnitude of the analytical trace
    over the history (the norm of ``solver.tolerance``), for every trace it gives."""
    ref = analytic_reference(cfg, np.asarray(traces["t_s"], float))
    if peak:
        scales = {
            k: float(np.max(np.abs(getattr(ref, k))))
            for k in traces.columns
            if k != "t_s" and hasattr(ref, k)
        }
    else:
        scales = analytic_scales(cfg)
    return {
        k: float(np.max(np.abs(np.asarray(traces[k], float) - getattr(ref, k))) / s)
        for k, s in scales.items()
        if s > 0
    }
