"""Run time against error: mesh levels x step counts x integrators, and the tolerance mode (whose
mesh level, steps and integrator are its own choice: run once per scene and configured integrator,
with its estimate and its choice recorded beside the error it reached)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from vlab.workflows.bench.common import CONFIGS, progress, rig_error, verification_error
from vlab.workflows.runner import resolve, timed_run


def _sweep_settings(steps: tuple[int, ...], tols: tuple[float, ...]) -> list[tuple]:
    """(mode, override, value) triples: fixed step counts, tolerances and the default."""
    out = [("steps", f"solver.steps_per_level={s}", s) for s in steps]
    out += [("tolerance", f"solver.tolerance={tol}", tol) for tol in tols]
    return out + [("default", None, None)]


def _tolerance_columns(out) -> dict:
    """What a run to a tolerance chose and estimated (empty for the other modes)."""
    acc = out.info.get("accuracy")
    if acc is None:
        return {"estimated_error": None, "choice": "", "members": None, "cpu_s": None, "predicted_s": None}
    ch = acc["choice"]
    return {
        "estimated_error": max(acc["estimated_error"].values()),
        "choice": f"{ch['integrator']} L{ch['mesh_level']} r{ch['time_level']} ({ch['steps']} steps)",
        "members": acc["cost"]["members"],
        "cpu_s": acc["cost"]["cpu_s"],
        "predicted_s": acc["cost"]["predicted_s"],
    }


def _point(
    path: Path,
    case: str,
    refine: int,
    ti: str,
    setting: tuple,
    base: list[str],
    repeat: int,
    error,
    is_default: bool,
) -> dict:
    """One point of the Pareto sweep: run, time, measure its error."""
    mode, over, value = setting
    o = base + [f"solver.refine={refine}", f'solver.time_integration="{ti}"'] + ([over] if over else [])
    cfg, out, wall = timed_run(path, o, repeat)
    progress(f"pareto {case} refine {refine} {ti} {mode} {value}: {wall:.2f} s")
    return {
        "case": case,
        "refine": refine,
        "integrator": ti,
        "mode": mode,
        "setting": value,
        "steps": out.stats.steps,
        "factorizations": out.stats.factorizations,
        "wall_s": wall,
        "error": error(cfg, out.traces),
        "default": mode == "default" and is_default,
        **_tolerance_columns(out),
    }


def _pareto_scenes(quick: bool) -> list[str]:
    return (
        ["confined_creep.toml", "unconfined_relaxation.toml"]
        if quick
        else [
            "confined_creep.toml",
            "confined_ramp_creep.toml",
            "confined_relaxation.toml",
            "unconfined_relaxation.toml",
        ]
    )


def pareto(quick: bool = False, repeat: int = 1, configs: Path = CONFIGS) -> pd.DataFrame:
    rows = []
    integrators = ("backward_euler", "bdf2")
    verification = configs / "verification"
    scenes = _pareto_scenes(quick)
    tols = (1e-3,) if quick else (1e-2, 1e-3, 1e-4, 1e-5)
    for scene in scenes:
        default_ti = cfg_default_integrator(scene, configs)
        for refine in (0, 1) if quick else (0, 1, 2):
            for ti in integrators:
                steps = (16, 128) if ti == "backward_euler" else (2, 8)
                # a tolerance chooses the mesh level itself: once, from the scene's settings
                for setting in _sweep_settings(steps, tols if refine == 0 else ()):
                    rows.append(
                        _point(
                            verification / scene,
                            scene.removesuffix(".toml"),
                            refine,
                            ti,
                            setting,
                            [],
                            repeat,
                            verification_error,
                            refine == 0 and ti == default_ti,
                        )
                    )
    for model in ("model_F.toml", "model_G.toml"):
        quiet = ["instruments.noise=false"]
        _, ref_out, _ = timed_run(
            configs / model, quiet + [f"solver.refine={1 if quick else 2}", "solver.time_refine=2"]
        )
        ref = ref_out.traces
        for refine in (0, 1):
            for ti in integrators:
                rig_tols = () if refine else ((1e-2,) if quick else (1e-2, 3e-3))
                for setting in _sweep_settings((4,) if quick else (2, 8), rig_tols):
                    rows.append(
                        _point(
                            configs / model,
                            model.removesuffix(".toml"),
                            refine,
                            ti,
                            setting,
                            quiet,
                            repeat,
                            lambda cfg, tr, ref=ref: rig_error(tr, ref),
                            refine == 0 and ti == "bdf2",
                        )
                    )
    return mark_pareto(pd.DataFrame(rows))


def mark_pareto(df: pd.DataFrame) -> pd.DataFrame:
    """Add a ``pareto`` column: per case, True where no other point is at once faster and more
    accurate (walking the points by wall time, a point is on the front if it beats every faster one);
    and ``front_ratio``: the point's wall time over that of the fastest point at least as accurate
    (1 on the front; "near the front" is below 2)."""
    df = df.copy()
    df["pareto"] = False
    df["front_ratio"] = 1.0
    for _, g in df.groupby("case"):
        best = np.inf
        for idx, r in g.sort_values("wall_s", kind="stable").iterrows():
            if r["error"] < best:
                df.loc[idx, "pareto"] = True
                best = r["error"]
        for idx, r in g.iterrows():
            better = g[g["error"] <= r["error"]]
            df.loc[idx, "front_ratio"] = r["wall_s"] / better["wall_s"].min()
    return df


def cfg_default_integrator(scene: str, configs: Path = CONFIGS) -> str:
    cfg, _ = resolve(configs / "verification" / scene, [])
    return cfg["solver"]["time_integration"]
