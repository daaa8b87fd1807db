"""A calibration's text report (lmfit's ``fit_report`` layout) and its output files."""

from __future__ import annotations

import platform
from pathlib import Path

import pandas as pd

from vlab.io.folders import write_record
from vlab.io.output import config_hash, recorded_command, versions, write_csv, write_text
from vlab.rig import TRACE_CHANNELS
from vlab.workflows.calibration.methods import CalibrationResult
from vlab.workflows.calibration.problem import Calibration


def report(res: CalibrationResult) -> str:
    """A readable text report of a calibration."""
    lines = [
        f"[[Calibration]] method {res.method}",
        f"    scene     {res.scene}",
        f"    measured  {res.measured}",
        *(
            ["    SYNTHETIC measurements: the files say a model made them, not a laboratory"]
            if res.measured_synthetic
            else []
        ),
        f"    forward solves {res.n_solves}, wall time {res.wall_s:.1f} s "
        f"({res.wall_s / max(res.n_solves, 1):.2f} s per solve)",
        f"    success {res.success}: {res.message}",
        "[[Fit statistics]]",
        f"    data points      = {res.n_data}",
        f"    chi-square       = {res.chisqr:.6g}",
        f"    reduced chi-sq   = {res.redchi:.6g}",
        f"    Akaike info crit = {res.aic:.6g}",
        f"    Bayesian info crit = {res.bic:.6g}",
        "[[Parameters]]",
    ]
    for v in res.varied:
        val = res.values[v.path]
        se = res.stderr.get(v.path)
        se_s = f"+/- {se:.4g} ({100 * se / abs(val):.2f} %)" if se else "(no error estimate)"
        rob = res.stderr_robust.get(v.path)
        if rob:
            se_s += f", robust +/- {rob:.4g}"
        lines.append(
            f"    {v.path:24s} = {val:.6g} {se_s}  (start {v.initial:g}, bounds "
            f"[{v.lower:g}, {v.upper:g}]{', log scale' if v.log else ''})"
        )
    if res.stderr_robust:
        lines.append("    (robust: Newey-West errors allowing for the sensors' correlated drift and noise)")
    if res.offsets and any(res.offsets.values()):
        lines.append("[[Fitted zero offsets (measured - model)]]")
        for c, v in res.offsets.items():
            lines.append(f"    {c:8s} {v:+.4g}")
    if res.correlation:
        lines.append("[[Correlations]]")
        paths = [v.path for v in res.varied]
        for i, a in enumerate(paths):
            for b in paths[i + 1 :]:
                lines.append(f"    C({a}, {b}) = {res.correlation[a][b]:+.4f}")
    if res.targets:
        lines.append("[[Two-point targets]]")
        for k, v in res.targets.items():
            lines.append(f"    {k:16s} = {v:.6g}")
    if res.starts:
        agree = {True: "all reach the same optimum", False: "they do NOT all reach the same optimum"}
        n = len(res.starts)
        lines.append(
            f"[[Multi-start]] {n} start{'s' if n > 1 else ''}"
            + (f"; {agree[res.starts_agree]}" if n > 1 else "")
        )
        for s in res.starts:
            lines.append(
                "    from "
                + ", ".join(f"{k}={v:.4g}" for k, v in s.initial.items())
                + " -> "
                + ", ".join(f"{k}={v:.5g}" for k, v in s.values.items())
                + f"  chi2={s.chisqr:.6g} ({s.nfev} solves)"
            )
    if res.ci:
        lines.append("[[Profile-likelihood confidence intervals]]")
        for path, pts in res.ci.items():
            if isinstance(pts, str):
                lines.append(f"    {path}: {pts}")
                continue
            vals = sorted(v for _, v in pts)
            level = max(s for s, _ in pts)
            lines.append(
                f"    {path}: [{vals[0]:.6g}, {vals[-1]:.6g}] at {100 * level:.1f} % "
                f"(best {res.values[path]:.6g})"
            )
    return "\n".join(lines) + "\n"


# the first line of calibration_traces.csv when the measured files were made by a model
SYNTHETIC_TRACES_NOTICE = (
    "SYNTHETIC: the measured columns are the mean of synthetic files (made by a model, not a "
    "laboratory measurement); the *_model columns are vlab's model at the fitted values"
)


def write_calibration(out: Path, cal: Calibration, res: CalibrationResult) -> str:
    """Write ``calibration_report.txt``, ``calibration_traces.csv`` (measured beside fitted,
    ``*_model``) and, last, ``calibration.json`` listing both with their sha256 into ``out``;
    return the report text."""
    text = report(res)
    write_text(out / "calibration_report.txt", text)
    chans = [c for c in TRACE_CHANNELS if c in cal.data]  # a record may lack channels
    fitted = res.fitted[chans].rename(columns={c: f"{c}_model" for c in chans})
    traces = pd.concat([cal.data[["t_s", *chans]].reset_index(drop=True), fitted], axis=1)
    if res.measured_synthetic:  # the table says it of itself, as a virtual acquisition's does
        traces.attrs["notice"] = SYNTHETIC_TRACES_NOTICE
    write_csv(out / "calibration_traces.csv", traces)
    cfg = cal.config  # the scene resolved with the base overrides, before any varied value
    rec = {
        **res.as_dict(),
        "command": recorded_command(),
        "config_hash": config_hash(cfg),
        "config": cfg,
        "seed": cfg.get("seed"),
        "versions": versions(),
        "platform": platform.platform(),
    }
    write_record(out, "calibration.json", rec, ["calibration_report.txt", "calibration_traces.csv"])
    return text
