"""Calibration and prediction pages of a study report: the fitted parameters and fit statistics
with the residuals on B; the multi-start and the chi-square map; the prediction errors of A, C
and D at the five comparison times (table and relative-error bars).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from vlab.report import layout as rp
from vlab.report.readers import StudyFolder, ordered
from vlab.rig import COMPARISON_TIMES, P_CHANNELS, TRACE_CHANNELS, V_TIME_S

DOCUMENTS_FIT = {"disc.E_MPa": 0.4, "disc.k_mm4_Ns": 22.5}  # 001 §3.2


def calibration_page(res: StudyFolder):
    cal = res.record.get("calibration", {})
    fig = rp.new_page(
        "Calibration: parameters and fit statistics",
        f"method {cal.get('method', '—')}: weighted least squares on the measured traces of B "
        "(lmfit); permeabilities on a log scale",
    )
    varied = {v["path"]: v for v in cal.get("varied", [])}
    rows = []
    for p, val in cal.get("values", {}).items():
        v = varied.get(p, {})
        se = cal.get("stderr", {}).get(p)
        rows.append(
            [
                p,
                rp.fmt(val, 5),
                rp.fmt(se, 3),
                f"{100 * se / abs(val):.2g} %" if se and val else "—",
                rp.fmt(v.get("lower")),
                rp.fmt(v.get("upper")),
                rp.fmt(v.get("initial")),
                "log" if v.get("log_scale") else "linear",
            ]
        )
    left_w = 0.55
    y = rp.draw_table(
        fig,
        (rp.MARGIN_L, rp.CONTENT_TOP, left_w),
        ["parameter", "value", "std error", "relative", "lower bound", "upper bound", "start", "scale"],
        rows,
        title="Parameters",
    )
    corr = cal.get("correlation") or {}
    names = list(corr)
    if names:
        crow, colours = [], {}
        for i, a in enumerate(names):
            r = [a]
            for j, b in enumerate(names):
                c = corr[a].get(b)
                r.append(rp.fmt(c, 3) if c is not None else "—")
                if c is not None and i != j and math.isfinite(c) and abs(c) > 0.9:
                    colours[(i, j + 1)] = rp.FAILS_BG
            crow.append(r)
        y = rp.draw_table(
            fig,
            (rp.MARGIN_L, y - 0.03, left_w),
            ["correlation", *names],
            crow,
            title="Correlation matrix (|C| > 0.9 shaded)",
            colours=colours,
        )
    ci = cal.get("confidence_intervals") or {}
    if ci and "error" not in ci:
        crows, levels = [], []
        missing = {p: why for p, why in ci.items() if isinstance(why, str)}  # no interval, and why
        for p, pts in ci.items():  # lmfit's order: lower limits (widest first), best, upper limits
            if p in missing:
                continue
            half = len(pts) // 2
            levels = levels or [float(s) for s, _ in pts[half + 1 :]]
            crows.append(
                [
                    p,
                    *[rp.fmt(v, 5) for _, v in pts[:half]],
                    rp.fmt(pts[half][1], 5) if pts else "—",
                    *[rp.fmt(v, 5) for _, v in pts[half + 1 :]],
                ]
            )
        head = [
            "parameter",
            *[f"lower {rp.fmt(100 * s, 3)} %" for s in reversed(levels)],
            "best",
            *[f"upper {rp.fmt(100 * s, 3)} %" for s in levels],
        ]
        if levels and all(len(r) == len(head) for r in crows):
            y = rp.draw_table(
                fig,
                (rp.MARGIN_L, y - 0.03, left_w),
                head,
                crows,
                title="Profile-likelihood confidence intervals (lmfit's definition)",
            )
        for p, why in missing.items():
            fig.text(rp.MARGIN_L, y - 0.02, f"{p}: {why}", fontsize=7)
            y -= 0.025
    elif "error" in ci:
        y = rp.note(fig, rp.MARGIN_L, y - 0.03, f"Profile-likelihood confidence intervals: {ci['error']}")
    else:
        y = rp.note(fig, rp.MARGIN_L, y - 0.03, "No profile-likelihood confidence intervals in this study.")
    stats = [
        ("method", cal.get("method")),
        ("chi-square χ²", cal.get("chisqr")),
        ("reduced chi-square χ²/ν", cal.get("redchi")),
        ("AIC", cal.get("aic")),
        ("BIC", cal.get("bic")),
        ("data points", cal.get("n_data")),
        ("forward solves", cal.get("forward_solves")),
        ("wall time (s)", cal.get("wall_s")),
        ("s per solve", cal.get("s_per_solve")),
        ("converged", cal.get("success")),
        ("message", cal.get("message")),
    ]
    for k, v in (cal.get("targets") or {}).items():
        stats.append((k, v))
    rp.kv_table(
        fig,
        (0.64, rp.CONTENT_TOP, 0.335),
        stats,
        title="Fit statistics",
        header=("statistic", "value"),
        width_chars=30,
    )
    ct = res.calibration_traces
    if ct is not None and "t_s" in ct and y > 0.35:
        _residual_axes(fig, ct, min(y - 0.08, 0.42))
    return fig


def _residual_axes(fig, ct: pd.DataFrame, top: float) -> None:
    """Model − measured of the calibration on B, with one reading's sensor sd shaded."""
    from vlab.rig.instruments import sensor_sd

    sd = sensor_sd(list(TRACE_CHANNELS))
    t = ct["t_s"].to_numpy(float)
    height = top - 0.1
    for k, (cols, unit) in enumerate(((P_CHANNELS, "kPa"), (("V_mm",), "mm"))):
        ax = fig.add_axes((rp.MARGIN_L + 0.03 + k * 0.47, 0.1, 0.42, height))
        for c in cols:
            if c in ct and f"{c}_model" in ct:
                ax.plot(
                    t,
                    ct[f"{c}_model"] - ct[c],
                    lw=0.6,
                    color=rp.COLOURS[c],
                    label=rp.channel_label(c).split(" ")[0],
                )
        s = sd[cols[0]]
        ax.axhspan(-s, s, color="0.8", zorder=0, label=f"± sensor sd ({s:.2g} {unit})")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlim(t[0], t[-1])
        rp.mark_times(ax)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"model − measured ({unit})")
        what = "pore pressures" if unit == "kPa" else "indenter travel"
        ax.set_title(f"Residuals of the fit on B: {what}", pad=12)
        ax.legend(loc="upper right", ncol=3, fontsize=6.5)


def calibration_map_page(res: StudyFolder):
    cal = res.record.get("calibration", {})
    ms = cal.get("multistart") or {}
    fig = rp.new_page(
        "Calibration: multi-start and χ² map",
        "each start a full least-squares fit; the χ² map evaluates the misfit on a grid over "
        "the two main parameters",
    )
    rows = []
    for i, s in enumerate(ms.get("starts", []), 1):
        rows.append(
            [
                i,
                "\n".join(f"{k} = {rp.fmt(v)}" for k, v in s.get("initial", {}).items()),
                "\n".join(f"{k} = {rp.fmt(v, 5)}" for k, v in s.get("values", {}).items()),
                rp.fmt(s.get("chisqr"), 6),
                rp.fmt(s.get("nfev")),
            ]
        )
    agree = ms.get("all_agree")
    title = (
        f"Multi-start: {len(rows)} start(s); all reach the same optimum: "
        f"{rp.fmt(agree) if agree is not None else '—'}"
    )
    y = rp.draw_table(
        fig,
        (rp.MARGIN_L, rp.CONTENT_TOP, 0.45),
        ["start", "initial values", "optimum reached", "chi-square χ²", "solves"],
        rows,
        title=title,
    )
    cmap = cal.get("chi2_map")
    if cmap and cmap.get("chisqr") and len(cmap["x"]) <= 7 and len(cmap["y"]) <= 12:
        grid = cmap["chisqr"]  # grid[i][j] at x[i], y[j]: one row per y here, one column per x
        body = [
            [rp.fmt(yv, 4), *[rp.fmt(grid[i][j], 4) for i in range(len(cmap["x"]))]]
            for j, yv in enumerate(cmap["y"])
        ]
        rp.draw_table(
            fig,
            (rp.MARGIN_L, y - 0.04, 0.45),
            [f"{cmap['y_path']} \\ {cmap['x_path']}", *[rp.fmt(xv, 4) for xv in cmap["x"]]],
            body,
            title="χ² on the map's grid",
        )
    if cmap and cmap.get("chisqr"):
        ax = fig.add_axes((0.575, 0.12, 0.33, 0.72))
        ref = {}
        if all(p in (cmap["x_path"], cmap["y_path"]) for p in DOCUMENTS_FIT):
            ref = {
                "documents' fit (001 §3.2)": (DOCUMENTS_FIT[cmap["x_path"]], DOCUMENTS_FIT[cmap["y_path"]])
            }
        cs = rp.chi2_contour(ax, cmap, cal.get("values", {}), ref)
        cb = fig.colorbar(cs, ax=ax, fraction=0.05, pad=0.03)
        cb.set_label("chi-square χ²")
        lv = getattr(cs, "vlab_levels", None)
        if isinstance(lv, np.ndarray):
            cb.set_ticks(lv[::2], labels=[f"{v:.3g}" for v in lv[::2]])
            cb.minorticks_off()
        n = len(cmap["x"])
        ax.set_title(f"χ² map ({n} x {len(cmap['y'])} grid) with the optimum")
    else:
        rp.note(
            fig,
            0.55,
            0.8,
            "No χ² map: none asked for (the study's chi2_map = 0, no --map of vlab calibrate) "
            "or fewer than two parameters.",
        )
    return fig


def prediction_table_page(res: StudyFolder):
    pr = res.predictions
    errs = res.record.get("errors", {})
    fig = rp.new_page(
        "Errors like with like: B's fit residual beside the predictions of A, C and D",
        "cells: model − measured (per cent of measured; in units of the sensor's accuracy, P ±0.06 kPa, "
        "V ±0.0074 mm); B: the fit's own residual, A, C, D: nothing fitted; spread over vlab's rules",
    )
    y = rp.CONTENT_TOP
    times = [*COMPARISON_TIMES, "V_end"]
    for name, g in sorted(
        pr.groupby("configuration"), key=lambda kv: ordered(pr["configuration"].unique()).index(kv[0])
    ):
        rows = []
        for c in TRACE_CHANNELS:
            gc = g[g["channel"] == c]
            if gc.empty:
                continue
            by = {r["time"]: r for _, r in gc.iterrows()}
            unit = c.split("_")[1]
            cells = []
            for k in times:
                r = by.get(k)
                acc = (
                    ""
                    if r is None or "error_accuracy_units" not in r
                    else f", {r['error_accuracy_units']:+.2g}x"
                )
                cells.append("" if r is None else f"{r['error']:+.3g} ({rp.pct(r['relative_error'])}{acc})")
            e = errs.get(name, {}).get(c, {})
            rel = e.get("max_relative_error")
            cells.append(
                f"{rp.fmt(e.get('max_abs_error'), 3)} {unit} / "
                + (f"{100 * rel:.3g} %" if isinstance(rel, (int, float)) else "—")
                + (
                    f" / rms {e['rms_error_accuracy_units']:.2g}x; rules ±{rp.fmt(e.get('rules_spread'), 2)}"
                    if "rms_error_accuracy_units" in e
                    else ""
                )
                if e
                else "—"
            )
            rows.append([rp.channel_label(c), *cells])
        head = [
            "channel",
            *[f"{k} ({t:g} s)" for k, t in COMPARISON_TIMES.items()],
            f"V({V_TIME_S:g} s)",
            "max |error| (abs / rel)",
        ]
        y = (
            rp.draw_table(
                fig,
                (rp.MARGIN_L, y, rp.MARGIN_R - rp.MARGIN_L),
                head,
                rows,
                title=f"Configuration {name}" + (" (fit residual)" if name == "B" else " (prediction)"),
                col_widths=[7, 16, 16, 16, 16, 16, 16, 27],
            )
            - 0.03
        )
    return fig


def prediction_bars_page(res: StudyFolder):
    pr = res.predictions
    fig = rp.new_page(
        "Prediction errors: relative errors, beside B's fit residual",
        "(model − measured) / measured for P1–P4 at T1–T5 and V at 12 s; shaded: ±15 %, "
        "the documents' agreement of G with A for P1–P3 (001 §3.3)",
    )
    names = ordered(pr["configuration"].unique())
    n = max(len(names), 1)
    gs = fig.add_gridspec(
        1, n, left=rp.MARGIN_L + 0.03, right=rp.MARGIN_R, bottom=0.16, top=0.84, wspace=0.25
    )
    for k, name in enumerate(names):
        ax = fig.add_subplot(gs[0, k])
        g = pr[pr["configuration"] == name]
        x0 = 0
        ticks, labels = [], []
        for c in TRACE_CHANNELS:
            gc = g[g["channel"] == c]
            if gc.empty:
                continue
            keys = ["V_end"] if c == "V_mm" else list(COMPARISON_TIMES)
            by = {r["time"]: r["relative_error"] for _, r in gc.iterrows()}
            xs = x0 + np.arange(len(keys))
            ax.bar(
                xs,
                [100 * by.get(t, np.nan) for t in keys],
                0.8,
                color=rp.COLOURS[c],
                edgecolor="0.2",
                lw=0.4,
                label=rp.channel_label(c).split(" ")[0],
            )
            ticks += list(xs)
            labels += ["V 12 s" if t == "V_end" else t for t in keys]
            x0 += len(keys) + 1
        ax.axhspan(-15, 15, color="0.85", zorder=0)
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xticks(ticks, labels, rotation=90, fontsize=6.5)
        ax.set_ylabel("relative error (%)")
        ax.set_title(
            f"{name}: fit residual (like with like)" if name == "B" else f"{name}: prediction − measurement"
        )
        ax.legend(fontsize=6.5, ncol=2)
    return fig
