"""The pages of a model-selection study folder (``vlab study`` on a file with ``[classes]``):
the ranking with the identifiability flags and the summary, one page per configuration with the
measured traces and every class's 95 % band and rules' spread, and the coverage table."""

from __future__ import annotations

import math
from collections.abc import Callable

import pandas as pd

from vlab.report import layout as rp
from vlab.report.readers import StudyFolder, ordered
from vlab.rig import TRACE_CHANNELS

CLASS_COLOURS = ("C0", "C3", "C2", "C4", "C1", "C5", "C6")


def _csv(res: StudyFolder, name: str) -> pd.DataFrame:
    path = res.folder / name
    return pd.read_csv(path) if path.is_file() else pd.DataFrame()


def selection_pages(res: StudyFolder) -> tuple[list[Callable], dict]:
    rec = res.record
    sel = rec["selection"]
    bands = _csv(res, "bands.csv")
    cover = _csv(res, "coverage.csv")
    classes = list(rec["classes"])
    pages = [lambda: _ranking_page(rec), lambda: _values_page(rec)]
    confs = ordered(bands["configuration"].unique()) if not bands.empty else []
    pages += [(lambda c=c: _band_page(rec, bands, c, classes)) for c in confs]
    pages.append(lambda: _coverage_page(rec, cover))
    meta = {
        "Title": "vlab model-class selection",
        "Author": "vlab",
        "Subject": f"which class predicts the meniscus configurations: {sel['pick']} by {sel['criterion']}",
        "Keywords": f"config_hash={rec['config_hash']}",
        "_hash": rec["config_hash"],
    }
    return pages, meta


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def _ranking_page(rec: dict):
    sel = rec["selection"]
    synth = (
        " The measurements are SYNTHETIC (vlab's virtual rig)." if rec.get("synthetic_measurements") else ""
    )
    fig = rp.new_page(
        "Model classes: ranking",
        f"Each class fitted on B jointly over {', '.join(f'{x:g}' for x in rec['levels_N'])} N.{synth}",
    )
    y = rp.note(fig, rp.MARGIN_L, rp.CONTENT_TOP, f"Summary: {sel['summary']}", fontsize=9.5, width=140)
    y = rp.note(
        fig, rp.MARGIN_L, y - 0.01, f"Picked: {sel['pick']} by {sel['criterion']}: {sel['why']}.", width=150
    )
    rows = [
        [
            r["class"],
            r["n_parameters"],
            rp.fmt(r["redchi"]),
            rp.fmt(r["n_eff"]),
            rp.fmt(r["aic"], 6),
            rp.fmt(r["bic"], 6),
            rp.fmt(r["predictive_error"])
            + (f" ± {rp.fmt(r['predictive_se'], 3)}" if _finite(r.get("predictive_se")) else ""),
            rp.wrap(r["flagged"] or "-", 60) if isinstance(r["flagged"], str) else "-",
        ]
        for r in sel["ranking"]
    ]
    y = rp.draw_table(
        fig,
        (rp.MARGIN_L, y - 0.02, rp.MARGIN_R - rp.MARGIN_L),
        [
            "class",
            "k",
            "reduced chi2",
            "n_eff",
            "AIC",
            "BIC",
            "pred. error ± SE (acc.)",
            "flagged (not identified)",
        ],
        rows,
        title="Ranking (AIC, BIC with the effective sample size; predictive: leave one level out)",
    )
    rp.note(
        fig,
        rp.MARGIN_L,
        y - 0.015,
        f"Effective sample size: {sel['effective_n']} Predictive error: RMS over the held-out level's "
        "P1-P4 at T1-T5 and V at 12 s in units of the sensors' accuracy, averaged over the levels "
        f"({rec['config']['selection']['loo']}). Bands: {sel['band']}. {sel['rule']['statement']}.",
        width=160,
    )
    return fig


def _values_page(rec: dict):
    fig = rp.new_page(
        "Model classes: fitted values and identifiability",
        "robust (Newey-West) standard errors; a parameter is flagged when its relative standard error "
        "or its correlation with another exceeds the study's bounds",
    )
    rows = []
    for name, c in rec["classes"].items():
        for p, v in c["values"].items():
            flags = c["flags"].get(p) or []
            rows.append(
                [
                    name,
                    p,
                    rp.fmt(v, 5),
                    rp.fmt(c["stderr_robust"][p], 2),
                    f"{100 * c['relative_stderr_robust'][p]:.3g} %",
                    rp.wrap("; ".join(flags) or "identified", 70),
                ]
            )
    rp.draw_table(
        fig,
        (rp.MARGIN_L, rp.CONTENT_TOP, rp.MARGIN_R - rp.MARGIN_L),
        ["class", "parameter", "value", "robust SE", "relative SE", "identifiability"],
        rows,
    )
    return fig


def _band_page(rec: dict, bands: pd.DataFrame, conf: str, classes: list[str]):
    fig = rp.new_page(
        f"Configuration {conf}: measured and each class's 95 % band",
        "shaded: the parameters' 95 % band (robust covariance through the sensitivities); dashed: "
        "the spread over the correction rules (ours); black: measured (repeats averaged)",
    )
    g = bands[bands["configuration"] == conf]
    axes = [
        fig.add_axes((0.08 + 0.46 * (i % 2), 0.66 - 0.28 * (i // 2), 0.38, 0.2))
        for i in range(len(TRACE_CHANNELS))
    ]
    for ax, ch in zip(axes, TRACE_CHANNELS):
        gc = g[g["channel"] == ch]
        first = gc[gc["class"] == gc["class"].iloc[0]] if len(gc) else gc
        ax.plot(first["t_s"], first["measured"], color="k", lw=0.8, label="measured")
        for i, cls in enumerate(classes):
            d = gc[gc["class"] == cls]
            if d.empty:
                continue
            col = CLASS_COLOURS[i % len(CLASS_COLOURS)]
            ax.fill_between(d["t_s"], d["band_lo"], d["band_hi"], color=col, alpha=0.3, lw=0)
            ax.plot(d["t_s"], d["predicted"], color=col, lw=0.8, label=cls)
            ax.plot(d["t_s"], d["rules_lo"], color=col, lw=0.5, ls="--")
            ax.plot(d["t_s"], d["rules_hi"], color=col, lw=0.5, ls="--")
        ax.set_title(rp.channel_label(ch), fontsize=8)
        ax.set_xlabel("t (s)", fontsize=7)
        ax.tick_params(labelsize=7)
    axes[0].legend(fontsize=6, loc="best")
    return fig


def _coverage_page(rec: dict, cover: pd.DataFrame):
    fig = rp.new_page(
        "Coverage of the measured samples",
        "fraction of the measured samples (repeats averaged) inside each class's 95 % band, inside the "
        "band widened by the sensor's accuracy, and inside the rules' spread",
    )
    rows = []
    if not cover.empty:
        for (cls, conf), g in cover.groupby(["class", "configuration"], sort=False):
            by = {r["channel"]: r for r in g.to_dict(orient="records")}
            rows.append(
                [cls, conf]
                + [
                    " / ".join(
                        f"{100 * by[c][k]:.0f} %"
                        for k in ("coverage", "coverage_with_accuracy", "coverage_rules")
                    )
                    if c in by
                    else "-"
                    for c in TRACE_CHANNELS
                ]
            )
    rp.draw_table(
        fig,
        (rp.MARGIN_L, rp.CONTENT_TOP, rp.MARGIN_R - rp.MARGIN_L),
        ["class", "configuration", *(f"{c}: band / +-accuracy / rules" for c in TRACE_CHANNELS)],
        rows,
    )
    return fig
