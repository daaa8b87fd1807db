"""The characterisation pages: the page sets ``unconfined_steps`` and ``falling_head`` (a run of
either test), the page of a ``vlab characterise`` folder (the Table-1-like record) and the study's
page that puts characterisation, calibration and the documents' own pair side by side.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from vlab.report import layout as rp
from vlab.report.common_pages import (
    material_text,
    metadata,
    mtime,
    now,
    run_common,
    run_metadata,
    run_subtitle,
    solver_page,
    versions_table,
)
from vlab.report.readers import RunFolder, folder_error

RECORD = "characterisation.json"  # what vlab.workflows.characterise writes
SYNTHETIC = "virtual characterisation by vlab's finite-element scenes: not a laboratory measurement"


def _readings(folder: Path) -> pd.DataFrame | None:
    path = folder / "readings.csv"
    if not path.is_file():
        return None
    try:
        return pd.read_csv(path)
    except (OSError, ValueError) as exc:
        raise folder_error(folder, f"readings.csv cannot be read as CSV ({exc})") from None


def _own_text(own: dict) -> str:
    parts = [f"equilibrium E {rp.fmt(own.get('equilibrium_E_MPa'))} MPa"]
    if "instantaneous_E_MPa" in own:
        parts.append(f"instantaneous E {rp.fmt(own['instantaneous_E_MPa'])} MPa")
    parts.append(f"core k0 {rp.fmt(own.get('k0_mm4_Ns'))} mm^4/Ns")
    if "series_k0_mm4_Ns" in own:
        parts.append(f"layers in series {rp.fmt(own['series_k0_mm4_Ns'])} mm^4/Ns")
    return ", ".join(parts)


def _disc_text(disc: dict) -> str:
    text = material_text(disc)
    if (disc.get("top_layer_mm") or 0) > 0 or (disc.get("bottom_layer_mm") or 0) > 0:
        text += (
            f"; surface layers {rp.fmt(disc['top_layer_mm'])} mm (top), {rp.fmt(disc['bottom_layer_mm'])} mm "
            f"(bottom), moduli x {rp.fmt(disc['layer_E_factor'])}, k x {rp.fmt(disc['layer_k_factor'])}"
        )
    return text + f"; disc {rp.fmt(2 * disc['radius_mm'])} x {rp.fmt(disc['height_mm'])} mm"


# ---------------------------------------------------------------------------------- step test


def _stress_strain(ax, rd: pd.DataFrame, fit: dict, label: str = "readings") -> None:
    e = rd["strain"].to_numpy(float)
    ax.plot(100 * e, 1e3 * rd["stress_MPa"], "o", color="C0", label=label)
    xx = np.linspace(0.0, 1.05 * e.max(), 50)
    ax.plot(
        100 * xx,
        1e3 * (fit["E_MPa"] * xx + fit.get("intercept_MPa", 0.0)),
        "-",
        color="k",
        lw=0.9,
        label=f"fit: E = {rp.fmt(fit['E_MPa'])} MPa ({fit.get('method')})",
    )
    ax.set_xlabel("strain (%)")
    ax.set_ylabel("stress (kPa)")
    ax.grid(True, alpha=0.25)
    ax.legend(loc="upper left")


def unconfined_steps_pages(res: RunFolder) -> tuple[list[Callable], dict]:
    subtitle = run_subtitle(res)
    rd = _readings(res.folder)
    return [
        lambda: _steps_summary(res, rd, subtitle),
        lambda: _steps_traces(res, rd, subtitle),
        lambda: solver_page(res, subtitle),
    ], run_metadata(res)


def _steps_summary(res: RunFolder, rd, subtitle: str):
    cfg, info = res.record["config"], res.record.get("info", {})
    st, fit = cfg.get("steps", {}), info.get("fit", {})
    fig = rp.new_page("Summary: unconfined step test (001 App. C.1)", subtitle)
    items = run_common(res) + [
        ("disc", _disc_text(cfg.get("disc", {}))),
        (
            "protocol",
            f"{rp.fmt(st.get('initial_mm'))} mm, held {rp.fmt(st.get('initial_hold_s'))} s; then "
            f"{st.get('n_steps')} steps of {rp.fmt(st.get('step_mm'))} mm "
            f"(each over {rp.fmt(st.get('ramp_s'))} s), "
            f"held {rp.fmt(st.get('hold_s'))} s, read {rp.fmt(st.get('read_s'))} s after each step",
        ),
        ("plates", "frictionless, impervious; rim free and draining (oil bath)"),
        ("E read", f"{rp.fmt(fit.get('E_MPa'))} MPa (intercept {rp.fmt(fit.get('intercept_MPa'))} MPa)"),
        ("the fit", fit.get("statement")),
        ("the material's own", _own_text(info.get("material", {}))),
        ("data", SYNTHETIC),
    ]
    y = rp.kv_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, 0.58), items, title="What was run", width_chars=86)
    if rd is not None:
        rows = [
            [
                int(r.step),
                rp.fmt(r.t_s, 5),
                rp.fmt(r.u_mm),
                rp.fmt(100 * r.strain, 3),
                rp.fmt(r.F_N),
                rp.fmt(1e3 * r.stress_MPa),
                rp.fmt(r.step_modulus_MPa),
            ]
            for r in rd.itertuples()
        ]
        rp.draw_table(
            fig,
            (rp.MARGIN_L, y - 0.03, 0.58),
            ["step", "read at t (s)", "u (mm)", "strain (%)", "F (N)", "stress (kPa)", "step modulus (MPa)"],
            rows,
            title="Readings",
        )
    versions_table(
        fig, (0.66, rp.CONTENT_TOP, 0.315), res.record.get("versions", {}), res.record.get("platform", "")
    )
    return fig


def _steps_traces(res: RunFolder, rd, subtitle: str):
    fig = rp.new_page("Plate displacement, stress and the readings", subtitle)
    tr = res.traces
    gs = fig.add_gridspec(2, 2, left=0.07, right=0.97, bottom=0.1, top=0.86, wspace=0.25, hspace=0.35)
    ax = fig.add_subplot(gs[0, 0])
    ax.plot(tr["t_s"], tr["u_mm"], color="C0")
    ax.set_ylabel("plate displacement (mm)")
    ax2 = fig.add_subplot(gs[1, 0], sharex=ax)
    ax2.plot(tr["t_s"], 1e3 * tr["stress_MPa"], color="C1")
    if rd is not None:
        ax2.plot(rd["t_s"], 1e3 * rd["stress_MPa"], "o", color="k", ms=4, label="readings")
        ax2.legend()
    ax2.set_ylabel("stress (kPa)")
    ax2.set_xlabel("t (s)")
    for a in (ax, ax2):
        a.grid(True, alpha=0.25)
    if rd is not None:
        _stress_strain(fig.add_subplot(gs[:, 1]), rd, res.record.get("info", {}).get("fit", {}))
    return fig


# ---------------------------------------------------------------------------------- permeameter


def falling_head_pages(res: RunFolder) -> tuple[list[Callable], dict]:
    subtitle = run_subtitle(res)
    rd = _readings(res.folder)
    return [
        lambda: _head_summary(res, rd, subtitle),
        lambda: _head_traces(res, rd, subtitle),
        lambda: _head_readings(res, rd, subtitle),
        lambda: solver_page(res, subtitle),
    ], run_metadata(res)


def _head_summary(res: RunFolder, rd, subtitle: str):
    cfg, info = res.record["config"], res.record.get("info", {})
    pm, k = cfg.get("permeameter", {}), info.get("permeability", {})
    fig = rp.new_page("Summary: falling-head permeameter (001 App. C.2)", subtitle)
    items = run_common(res) + [
        ("disc", _disc_text(cfg.get("disc", {}))),
        (
            "permeameter",
            f"opening D {rp.fmt(pm.get('opening_mm'))} mm, tube d {rp.fmt(pm.get('tube_mm'))} mm, "
            f"oil {rp.fmt(pm.get('oil_density_kg_m3'))} kg/m^3; filled to {rp.fmt(pm.get('h_start_mm'))} mm, "
            f"read every {rp.fmt(pm.get('reading_interval_mm'))} mm down to {rp.fmt(pm.get('h_end_mm'))} mm; "
            f"{pm.get('repeats')} fills",
        ),
        (
            "boundary conditions",
            f"rim {pm.get('rim')}, edge {pm.get('edge')}, filter {pm.get('filter')} "
            "(drained); the oil's pressure on the opening as pore pressure and total traction",
        ),
        (
            "k read",
            f"{rp.fmt(k.get('k_mm4_Ns'))} ± {rp.fmt(k.get('k_sd_mm4_Ns'), 2)} mm^4/Ns "
            f"({k.get('n_readings')} pairs of readings)",
        ),
        ("how", k.get("statement")),
        ("whole fall, per fill", rp.fmt(k.get("k_whole_fall_mm4_Ns"))),
        ("the material's own", _own_text(info.get("material", {}))),
        ("head time constant", f"{rp.fmt(info.get('head_time_constant_s'))} s (rigid disc, 1-D flow, own k)"),
        ("data", SYNTHETIC),
    ]
    rp.kv_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, 0.6), items, title="What was run", width_chars=88)
    versions_table(
        fig, (0.68, rp.CONTENT_TOP, 0.295), res.record.get("versions", {}), res.record.get("platform", "")
    )
    return fig


def _head_traces(res: RunFolder, rd, subtitle: str):
    fig = rp.new_page("The head, the flows and k per pair of readings", subtitle)
    tr, info = res.traces, res.record.get("info", {})
    gs = fig.add_gridspec(1, 3, left=0.06, right=0.98, bottom=0.12, top=0.84, wspace=0.3)
    ax = fig.add_subplot(gs[0, 0])
    for r, g in tr.groupby("repeat"):
        ax.plot(g["t_repeat_s"], g["h_mm"], lw=1.0, label=f"fill {int(r)}")
    tau = info.get("head_time_constant_s")
    h0 = res.record["config"]["permeameter"]["h_start_mm"]
    if tau:
        t = np.linspace(0, tr["t_repeat_s"].max(), 100)
        ax.plot(t, h0 * np.exp(-t / tau), "k--", lw=0.8, label="rigid disc, 1-D flow, own k")
    if rd is not None:
        ax.plot(rd["t2_s"], rd["h2_mm"], "o", ms=3, color="k")
    ax.set_xlabel("t since the fill (s)")
    ax.set_ylabel("head h (mm)")
    ax.legend()
    ax = fig.add_subplot(gs[0, 1])
    ax.plot(tr["t_s"], tr["q_tube_mm3_s"], lw=1.0, label="out of the tube")
    ax.plot(tr["t_s"], tr["q_filter_mm3_s"], lw=1.0, ls="--", label="out through the filter")
    top = np.nanpercentile(np.abs(tr["q_filter_mm3_s"].to_numpy(float)), 98)
    ax.set_ylim(0.0, 1.3 * top)  # each fill's first steps (the disc's compaction) are off the scale
    ax.set_xlabel("t since the first fill (s)")
    ax.set_ylabel("flow (mm^3/s)")
    ax.legend()
    ax = fig.add_subplot(gs[0, 2])
    if rd is not None:
        for r, g in rd.groupby("repeat"):
            ax.plot(
                0.5 * (g["h1_mm"] + g["h2_mm"]), g["k_mm4_Ns"], "o-", ms=3, lw=0.7, label=f"fill {int(r)}"
            )
        own = info.get("material", {})
        k_own = own.get("series_k0_mm4_Ns", own.get("k0_mm4_Ns"))
        if k_own:
            ax.axhline(k_own, color="k", lw=0.8, ls="--", label="the material's own (series) k0")
        ax.legend()
    ax.set_xlabel("mean head of the pair (mm)")
    ax.set_ylabel("k (mm^4/Ns)")
    ax.set_title("cf. 001 Figuur C4, C5")
    for a in fig.axes:
        a.grid(True, alpha=0.25)
    return fig


def _head_readings(res: RunFolder, rd, subtitle: str):
    fig = rp.new_page("Readings", subtitle)
    if rd is None:
        rp.note(fig, rp.MARGIN_L, rp.CONTENT_TOP, "readings.csv is missing")
        return fig
    rows = [
        [
            int(r.repeat),
            int(r.interval),
            rp.fmt(r.h1_mm),
            rp.fmt(r.h2_mm),
            rp.fmt(r.t1_s, 6),
            rp.fmt(r.t2_s, 6),
            rp.fmt(r.k_mm4_Ns, 5),
        ]
        for r in rd.itertuples()
    ]
    header = ["fill", "pair", "h1 (mm)", "h2 (mm)", "t1 (s)", "t2 (s)", "k (mm^4/Ns)"]
    half = (len(rows) + 1) // 2
    rp.draw_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, 0.44), header, rows[:half])
    if rows[half:]:
        rp.draw_table(fig, (0.53, rp.CONTENT_TOP, 0.44), header, rows[half:])
    return fig


# ---------------------------------------------------------------------------------- the record


def characterisation_pages(folder: Path, shown_as: str | None = None) -> tuple[list[Callable], dict]:
    """The page of a ``vlab characterise`` folder: the record and the two tests' readings."""
    from vlab.io.folders import verify_folder

    rec = verify_folder(folder, RECORD)  # the record, and the folder's files as it lists them
    if not isinstance(rec, dict) or "E_MPa" not in rec or "k_mm4_Ns" not in rec:
        raise folder_error(folder, f"{RECORD} has no E_MPa / k_mm4_Ns: not a vlab characterisation")
    steps, perm = _readings(folder / "unconfined_steps"), _readings(folder / "falling_head")
    hashes = "/".join(str(r.get("config_hash")) for r in rec.get("runs", {}).values())
    meta = metadata(f"vlab characterisation: {rec.get('label')}", SYNTHETIC, hashes, "characterisation")
    return [lambda: _record_page(folder, shown_as or folder.name, rec, steps, perm)], meta


def _record_page(folder: Path, name: str, rec: dict, steps, perm):
    title = f"Virtual characterisation of {rec.get('label')} (after 001 Table 1)"
    fig = rp.new_page(title, f"{name}: {SYNTHETIC}")
    doc = rec.get("documents") or {}
    own = rec.get("own_values", {})
    bc = rec.get("boundary_conditions", {})
    rows = [
        [
            "this characterisation",
            rp.fmt(rec["E_MPa"]),
            f"{rp.fmt(rec['k_mm4_Ns'])} ± {rp.fmt(rec.get('k_sd_mm4_Ns'), 2)}",
        ],
        [
            "the material's own",
            f"{rp.fmt(own.get('equilibrium_E_MPa'))} (equilibrium)",
            rp.fmt(own.get("series_k0_mm4_Ns", own.get("k0_mm4_Ns"))),
        ],
    ]
    if doc:
        rows.append(
            [
                f"001 Table 1 ({rec.get('material')})",
                rp.fmt(doc["E_MPa"]),
                f"{rp.fmt(doc['k_mm4_Ns'])} ± {rp.fmt(doc.get('k_sd_mm4_Ns'), 2)}",
            ]
        )
    y = rp.draw_table(
        fig,
        (rp.MARGIN_L, rp.CONTENT_TOP, 0.5),
        ["", "E (MPa)", "k (mm^4/Ns)"],
        rows,
        title="Table 1, virtually",
    )
    items = [
        ("disc", _disc_text(rec.get("disc", {}))),
        ("E from", rec.get("E", {}).get("statement")),
        ("k from", rec.get("k", {}).get("statement")),
        ("permeameter", f"rim {bc.get('rim')}, edge {bc.get('edge')}, filter {bc.get('filter')}"),
        ("overrides", ", ".join(rec.get("overrides", [])) or "none (the documents' protocols)"),
        ("data", rec.get("notice", SYNTHETIC)),
        ("record written", mtime(folder / RECORD)),
        ("report built", now()),
    ]
    rp.kv_table(fig, (rp.MARGIN_L, y - 0.03, 0.5), items, width_chars=70)
    gs = fig.add_gridspec(2, 1, left=0.62, right=0.97, bottom=0.1, top=0.86, hspace=0.4)
    if steps is not None:
        ax = fig.add_subplot(gs[0, 0])
        _stress_strain(ax, steps, rec.get("E", {}))
        ax.set_title("unconfined step test: the readings (cf. Figuur C1)")
    if perm is not None:
        ax = fig.add_subplot(gs[1, 0])
        for r, g in perm.groupby("repeat"):
            ax.plot(
                0.5 * (g["h1_mm"] + g["h2_mm"]), g["k_mm4_Ns"], "o-", ms=3, lw=0.7, label=f"fill {int(r)}"
            )
        ax.axhline(rec["k_mm4_Ns"], color="k", lw=0.8, label="mean")
        ax.set_xlabel("mean head of the pair (mm)")
        ax.set_ylabel("k (mm^4/Ns)")
        ax.set_title("permeameter: k per pair of readings (cf. Figuur C4, C5)")
        ax.grid(True, alpha=0.25)
        ax.legend(fontsize=6)
    return fig


# ---------------------------------------------------------------------------------- the study


def study_characterisation_page(rec: dict, subtitle: str) -> Callable:
    """Characterise -> calibrate: the virtual characterisation of the truth, the calibration
    started there, and the documents' own pair, side by side."""

    def build():
        ch = rec["characterisation"]
        cal = rec.get("calibration", {}).get("values", {})
        fig = rp.new_page("Characterisation, calibration and the documents' pair", subtitle)
        pair = ch.get("documents_pair", {})
        dc, df = pair.get("characterised", {}), pair.get("fitted", {})
        disc = ch.get("materials", {}).get("disc", {})
        e_c, k_c = disc.get("E_MPa"), disc.get("k_mm4_Ns")
        e_f, k_f = cal.get("disc.E_MPa"), cal.get("disc.k_mm4_Ns")

        def ratio(a, b):
            return rp.fmt(b / a, 3) if a and b else "—"

        rows = [
            [
                "the documents (001 Table 1 -> Table 3)",
                rp.fmt(dc.get("E_MPa")),
                rp.fmt(df.get("E_MPa")),
                ratio(dc.get("E_MPa"), df.get("E_MPa")),
                rp.fmt(dc.get("k_mm4_Ns")),
                rp.fmt(df.get("k_mm4_Ns")),
                ratio(dc.get("k_mm4_Ns"), df.get("k_mm4_Ns")),
            ],
            [
                "vlab: virtual characterisation -> calibration",
                rp.fmt(e_c),
                rp.fmt(e_f),
                ratio(e_c, e_f),
                rp.fmt(k_c),
                rp.fmt(k_f),
                ratio(k_c, k_f),
            ],
        ]
        y = rp.draw_table(
            fig,
            (rp.MARGIN_L, rp.CONTENT_TOP, 0.92),
            ["disc (15 %)", "E char. (MPa)", "E fitted", "ratio", "k char. (mm^4/Ns)", "k fitted", "ratio"],
            rows,
            title="The disc: characterised, then fitted to B",
        )
        mrows = []
        for name, m in ch.get("materials", {}).items():
            own = m.get("own_values", {})
            mrows.append(
                [
                    name,
                    m.get("label"),
                    rp.fmt(m.get("E_MPa")),
                    rp.fmt(own.get("equilibrium_E_MPa")),
                    f"{rp.fmt(m.get('k_mm4_Ns'))} ± {rp.fmt(m.get('k_sd_mm4_Ns'), 2)}",
                    rp.fmt(own.get("series_k0_mm4_Ns", own.get("k0_mm4_Ns"))),
                ]
            )
        y = rp.draw_table(
            fig,
            (rp.MARGIN_L, y - 0.04, 0.92),
            [
                "role",
                "truth material",
                "E read (MPa)",
                "E_inf own (core)",
                "k read (mm^4/Ns)",
                "k0 own (series)",
            ],
            mrows,
            title="Every truth material, characterised virtually (the calibration starts at the disc's)",
        )
        rp.note(
            fig,
            rp.MARGIN_L,
            y - 0.04,
            "Virtual characterisation: the documents' unconfined step test and falling-head permeameter "
            "(001 App. C) run by vlab on the synthetic truth materials recorded beside the measurements "
            f"({ch.get('source')}). {ch.get('statement', '')} Not laboratory data.",
            width=170,
        )
        return fig

    return build
