"""The page set of a single indentation-rig run (``report = "rig"`` in the scene-kind registry):
summary; geometry and mesh; load history; traces; five-time bars of the model; contact radius
and meniscus load share (when the folder has ``contact.csv``); solver statistics.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from vlab.report import layout as rp
from vlab.report.common_pages import (
    bars_page,
    geometry_page,
    load_page,
    material_text,
    run_common,
    run_metadata,
    run_name,
    run_subtitle,
    solver_page,
    versions_table,
)
from vlab.report.readers import RunFolder
from vlab.rig import COMPARISON_TIMES, P_CHANNELS, TRACE_CHANNELS, V_TIME_S


def rig_pages(res: RunFolder) -> tuple[list[Callable], dict]:
    cfg = res.record["config"]
    name = run_name(res)
    subtitle = run_subtitle(res)
    pages = [lambda: _rig_summary(res, subtitle)]
    pages.append(
        geometry_page(
            [(f"{name}", cfg, res.record.get("source", ""))],
            "mesh built from the run's configuration (nothing solved)",
        )
    )
    pages.append(_rig_load_page(res, subtitle))
    pages.append(lambda: _rig_traces_page(res, subtitle))
    model = {c: rp.frame_values(res.traces, c, COMPARISON_TIMES) for c in P_CHANNELS if c in res.traces}
    model["V_mm"] = rp.frame_values(res.traces, "V_mm", {"V_end": V_TIME_S})
    pages.append(
        bars_page(
            "Five-time values of the model",
            "P1–P4 at T1–T5 and V at 12 s (physical, noise-free traces)",
            {"model": model},
            ["model"],
            None,
        )
    )
    if res.contact is not None:
        pages.append(lambda: _contact_page(res, subtitle))
    pages.append(lambda: solver_page(res, subtitle))
    return pages, run_metadata(res)


def _rig_summary(res: RunFolder, subtitle: str):
    rec, cfg = res.record, res.record["config"]
    info = rec.get("info", {})
    fig = rp.new_page("Summary: virtual experiment", subtitle)
    men = cfg.get("meniscus", {})
    ld = cfg.get("load", {})
    items = run_common(res) + [
        ("disc", material_text(cfg.get("disc", {})) + " (empty values come from the named material)"),
        ("meniscus", material_text(men) if men.get("present") else "none"),
        (
            "load",
            f"{ld.get('model')}: +{rp.fmt(ld.get('level_N'))} N over "
            f"{rp.fmt(info.get('load', {}).get('step_end_s', ld.get('ramp_s')))} s, "
            f"record to {rp.fmt(ld.get('t_end_s'))} s; "
            f"preload {rp.fmt(info.get('preload', {}).get('F_N'))} N",
        ),
        (
            "solver",
            f"refine {cfg.get('solver', {}).get('refine')}, "
            f"{cfg.get('solver', {}).get('time_integration')}, {rp.fmt(info.get('n_dofs'))} dofs",
        ),
        ("repeats", info.get("repeats", cfg.get("repeats"))),
    ]
    y = rp.kv_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, 0.56), items, title="What was run", width_chars=82)
    summ = info.get("summary", {})
    rows = []
    for k in COMPARISON_TIMES:
        if k in summ:
            rows.append(
                [f"{k} ({rp.fmt(summ[k].get('t_s'))} s)", *[rp.fmt(summ[k].get(c), 4) for c in P_CHANNELS]]
            )
    y = rp.draw_table(
        fig,
        (rp.MARGIN_L, y - 0.03, 0.56),
        ["time", *[rp.channel_label(c) for c in P_CHANNELS]],
        rows,
        title="Pore pressures at T1–T5 (model, physical traces)",
    )
    cr, ml = info.get("contact_radius_mm", {}), info.get("meniscus_load_percent", {})
    key = [
        ("V at the end (mm)", summ.get("V_end_mm")),
        ("end of record (s)", summ.get("t_end_s")),
        ("preload indentation (mm)", info.get("preload", {}).get("w_mm")),
        (
            "contact radius: preload / T2 / end (mm)",
            f"{rp.fmt(cr.get('preload'))} / {rp.fmt(cr.get('at_T2'))} / {rp.fmt(cr.get('at_end'))}",
        ),
        ("meniscus load share: T2 / end (%)", f"{rp.fmt(ml.get('at_T2'))} / {rp.fmt(ml.get('at_end'))}"),
        ("force balance, max |applied − reaction| (N)", info.get("force_balance_max_N")),
    ]
    rp.kv_table(
        fig,
        (rp.MARGIN_L, y - 0.03, 0.56),
        key,
        title="Key results",
        header=("quantity", "value"),
        width_chars=40,
    )
    versions_table(fig, (0.64, rp.CONTENT_TOP, 0.335), rec.get("versions", {}), rec.get("platform", ""))
    return fig


def _rig_load_page(res: RunFolder, subtitle: str) -> Callable:
    tr = res.traces
    t = tr["t_s"].to_numpy(float)
    pre = float(res.record.get("info", {}).get("preload", {}).get("F_N", 0.0))
    load = res.record.get("info", {}).get("load", {})
    table = [(k, v) for k, v in load.items()]
    return load_page(
        [
            (
                f"{Path(res.record.get('source', 'run')).stem}: {load.get('kind', '')}",
                t,
                tr["F_N"].to_numpy(float),
                pre,
            )
        ],
        subtitle,
        table,
    )


def _rig_traces_page(res: RunFolder, subtitle: str):
    fig = rp.new_page("Traces: pore pressures P1–P4 and indenter travel V", subtitle)
    tr, ms = res.traces, res.measured
    t = tr["t_s"].to_numpy(float)
    meas = {}
    if ms is not None:
        meas = {c: (ms[c].to_numpy(float), None) for c in TRACE_CHANNELS if c in ms}
    rp.trace_panels(
        fig,
        (rp.MARGIN_L + 0.02, 0.13, rp.MARGIN_R - rp.MARGIN_L - 0.03, 0.71),
        ms["t_s"].to_numpy(float) if ms is not None else t,
        meas,
        t,
        {c: tr[c].to_numpy(float) for c in TRACE_CHANNELS if c in tr},
        measured_label="virtual acquisition (measured.csv, with noise)",
        model_label="physical trace (traces.csv)",
    )
    return fig


def _contact_page(res: RunFolder, subtitle: str):
    c = res.contact
    fig = rp.new_page("Contact: radius, meniscus load share and force balance", subtitle)
    gs = fig.add_gridspec(1, 3, left=rp.MARGIN_L + 0.02, right=rp.MARGIN_R, bottom=0.12, top=0.84, wspace=0.3)
    t = c["t_s"].to_numpy(float)
    ax = fig.add_subplot(gs[0, 0])
    ax.plot(t, c["contact_radius_mm"], label="contact radius (weighted)")
    if "contact_edge_mm" in c:
        ax.step(t, c["contact_edge_mm"], where="post", ls="--", label="outermost active node")
    ax.set_ylabel("contact radius on the disc (mm)")
    ax.set_title("Indenter–disc contact radius", pad=12)
    ax2 = fig.add_subplot(gs[0, 1])
    ax2.plot(t, c["meniscus_load_percent"], color="C2", label="load through the meniscus")
    ax2.set_ylabel("meniscus load share (%)")
    ax2.set_title("Share of the indenter force through the meniscus", pad=12)
    ax2.set_ylim(-2, 102)
    ax3 = fig.add_subplot(gs[0, 2])
    for col, lab in (
        ("F_applied_N", "applied (preload + main)"),
        ("F_contact_disc_N", "contact on the disc"),
        ("F_contact_meniscus_N", "contact on the meniscus"),
        ("F_reaction_bottom_N", "reaction under the disc"),
    ):
        if col in c:
            ax3.plot(t, c[col], label=lab, ls="--" if col == "F_reaction_bottom_N" else "-")
    ax3.set_ylabel("force (N)")
    ax3.set_title("Forces on the indenter and the base", pad=12)
    for a in (ax, ax2, ax3):
        a.set_xlabel("t (s)")
        rp.mark_times(a)
        a.legend(loc="lower right")
        a.grid(True, alpha=0.25)
    return fig
