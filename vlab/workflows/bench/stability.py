"""Stability stress tests: extreme first steps, permeabilities, Poisson ratios, stiffness ratios, loads."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

from vlab.rig import P_CHANNELS
from vlab.workflows.bench.common import CONFIGS, progress
from vlab.workflows.runner import timed_run


def _pressure_check(
    traces: pd.DataFrame, cols: list[str], bound_frac: float, cap: float | None
) -> tuple[bool, str]:
    vals = traces[cols].to_numpy()
    if not np.all(np.isfinite(vals)):
        return False, "non-finite outputs"
    peak = np.abs(vals).max()
    low = vals.min()
    msg = f"min/peak = {low / peak:+.2e}" if peak else "no pressure"
    ok = low >= -bound_frac * peak
    if cap is not None:
        over = vals.max() / cap - 1
        msg += f", max/applied - 1 = {over:+.2e}"
        ok &= over <= 1e-9
    return bool(ok), msg


def stress(quick: bool = False, configs: Path = CONFIGS) -> pd.DataFrame:
    rows = []

    def case(name: str, path: Path, over: list[str], check):
        t0 = time.perf_counter()
        try:
            cfg, out, _ = timed_run(path, over)
            ok, msg = check(cfg, out)
            outcome = "converged" if ok else "converged, bound violated"
        except Exception as exc:  # a clear diagnostic is an acceptable outcome; say which
            ok, msg, outcome = False, f"{type(exc).__name__}: {exc}", "stopped"
            out = None
        progress(f"stress {name}: {outcome} ({msg})")
        rows.append(
            {
                "case": name,
                "overrides": " ".join(over),
                "outcome": outcome,
                "passes": ok,
                "detail": msg,
                "wall_s": time.perf_counter() - t0,
                "steps": out.stats.steps if out is not None else None,
            }
        )

    creep = configs / "verification" / "confined_creep.toml"
    for rel in (1e-8, 1e-6, 1e-4, 1e-2):
        case(
            f"first step {rel:g} Tc",
            creep,
            [f"solver.first_step_rel={rel}", 'solver.time_integration="bdf2"'],
            lambda cfg, out: _pressure_check(out.traces, ["p_bottom_MPa"], 0.01, cfg["load"]["target"]),
        )
    unconf = configs / "verification" / "unconfined_relaxation.toml"
    for k in (1e-4, 1e4) if quick else (1e-4, 1e-2, 1.0, 1e2, 1e4):
        case(
            f"permeability {k:g} (8 decades)",
            unconf,
            [f"material.k_mm4_Ns={k}", 'solver.time_integration="bdf2"'],
            lambda cfg, out: (
                bool(np.isfinite(out.traces.to_numpy()).all()),
                f"F end {out.traces['F_N'].iloc[-1]:.4g} N",
            ),
        )
    for nu in (0.0, 0.499) if quick else (0.0, 0.2, 0.45, 0.49, 0.499):
        case(
            f"nu = {nu}",
            unconf,
            [f"material.nu={nu}", 'solver.time_integration="bdf2"'],
            lambda cfg, out: (
                bool(np.isfinite(out.traces.to_numpy()).all()),
                f"F(0+) {out.traces['F_N'].iloc[0]:.4g} N",
            ),
        )
    g = configs / "model_G.toml"
    pcols = list(P_CHANNELS)
    for factor in (1000.0,) if quick else (0.1, 10.0, 100.0, 1000.0):
        case(
            f"meniscus / disc stiffness {factor:g}",
            g,
            [f"meniscus.E_MPa={0.4 * factor}", "instruments.noise=false"],
            lambda cfg, out: _pressure_check(out.traces, pcols, 0.05, None),
        )
    f = configs / "model_F.toml"
    for level in (15.0,) if quick else (5.0, 15.0):
        case(
            f"load {level:g} N (local strain)",
            f,
            [f"load.level_N={level}", "instruments.noise=false"],
            lambda cfg, out: _pressure_check(out.traces, pcols, 0.05, None),
        )
    for nu in (0.0, 0.49):
        case(
            f"rig nu = {nu}",
            f,
            [f"disc.nu={nu}", "instruments.noise=false"],
            lambda cfg, out: _pressure_check(out.traces, pcols, 0.05, None),
        )
    return pd.DataFrame(rows)
