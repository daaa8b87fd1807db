"""The study report's page set: summary; geometry and mesh; load histories; per configuration
the traces (measured mean ± sd and model) and the five-time bar charts; calibration parameters
and statistics; multi-start and chi-square map; prediction errors (tables, relative-error bars);
convergence evidence; the meniscus sweep (when the folder has one).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from vlab.core.errors import ConfigError
from vlab.report import layout as rp
from vlab.report.calibration_pages import (
    calibration_map_page,
    calibration_page,
    prediction_bars_page,
    prediction_table_page,
)
from vlab.report.characterisation_pages import study_characterisation_page
from vlab.report.common_pages import (
    bars_page,
    geometry_page,
    history_from_config,
    load_page,
    metadata,
    mtime,
    now,
    versions_table,
)
from vlab.report.readers import StudyFolder, ordered
from vlab.rig import COMPARISON_TIMES, TRACE_CHANNELS, V_TIME_S

SWEEP_LABELS = {
    "G": {"meniscus.E_MPa": 0.4, "meniscus.k_mm4_Ns": 22.5},
    "H": {"meniscus.E_MPa": 0.2, "meniscus.k_mm4_Ns": 45.0},
    "I": {"meniscus.E_MPa": 0.8, "meniscus.k_mm4_Ns": 12.25},
}  # 001 Table 4


# ================================================================================== study pages


def _study_base_dirs(rec: dict, folder: Path) -> list[Path]:
    """Where an older study's scene files are looked for: beside the study file (the study resolved
    them from there), then in the study folder.  Nowhere else: not the working directory, not this
    package's checkout."""
    return ([Path(rec["source"]).parent] if rec.get("source") else []) + [folder]


def _recorded_scene(entry, schema: dict) -> tuple[dict, str] | None:
    """(config, source) of a scene the study recorded in ``study.json["scenes"]``, validated again
    as a rig scene (the pages index it); None if the entry is not one."""
    from vlab.io.config import validate

    if not isinstance(entry, Mapping) or not isinstance(entry.get("config"), Mapping):
        return None
    source = str(entry.get("source") or "study.json")
    try:
        return validate(dict(entry["config"]), schema, source), source
    except (ConfigError, KeyError, TypeError, ValueError):
        return None


def _study_scenes(res: StudyFolder) -> tuple[dict[str, tuple[dict, str]], str]:
    """Resolved rig configurations of the study's configurations (B from the calibration): those
    the study recorded (``study.json["scenes"]``); for an older study, the scene files resolved
    beside the study file or in the study folder; else the rig's defaults (and a note saying so)."""
    from vlab.io.config import override, validate
    from vlab.scenes import KINDS
    from vlab.workflows.runner import resolve

    rec = res.record
    cfg = rec.get("config", {})
    cal = cfg.get("calibration", {})
    wanted = {"B": (cal.get("scene"), [override(k, v) for k, v in cal.get("overrides", {}).items()], False)}
    for name, p in cfg.get("prediction", {}).items():
        wanted[name] = (p.get("scene"), [], True)
    recorded = rec.get("scenes") if isinstance(rec.get("scenes"), Mapping) else {}
    for name in recorded:
        wanted.setdefault(str(name), (None, [], name != "B"))
    schema = KINDS["indentation_rig"].schema()
    out, missing = {}, []
    for name, (scene, overrides, meniscus) in wanted.items():
        found = _recorded_scene(recorded.get(name), schema)
        if found is not None:
            out[name] = found
            continue
        for base in _study_base_dirs(rec, res.folder):
            if scene and (base / scene).is_file():
                found = base / scene
                break
        if found is not None:
            try:
                out[name] = resolve(found, overrides)
                continue
            except ConfigError:
                pass
        missing.append(name)
        raw = {"kind": "indentation_rig", "meniscus": {"present": meniscus}}
        out[name] = (validate(raw, schema, "rig defaults"), "rig defaults")
    msg = ""
    if missing:
        msg = (
            f"scenes of {', '.join(missing)} neither recorded in study.json nor found beside the study "
            "file or in the study folder; drawn with the rig's default geometry and load"
        )
    return out, msg


def _study_traces(res: StudyFolder) -> dict[str, dict]:
    """Per configuration: t, measured {channel: (mean, sd)}, model {channel: values}, role."""
    out = {}
    ct = res.calibration_traces
    if ct is not None and "t_s" in ct:
        meas = {
            c: (ct[c].to_numpy(float), ct[f"{c}_sd"].to_numpy(float) if f"{c}_sd" in ct else None)
            for c in TRACE_CHANNELS
            if c in ct
        }
        model = {c: ct[f"{c}_model"].to_numpy(float) for c in TRACE_CHANNELS if f"{c}_model" in ct}
        out["B"] = {"t": ct["t_s"].to_numpy(float), "measured": meas, "model": model, "role": "calibration"}
    pt = res.prediction_traces
    if pt is not None and {"configuration", "channel", "t_s"} <= set(pt.columns):
        for name, g in pt.groupby("configuration", sort=False):
            meas, model, t = {}, {}, None
            for c, gc in g.groupby("channel", sort=False):
                gc = gc.sort_values("t_s")
                t = gc["t_s"].to_numpy(float)
                sd = gc["measured_sd"].to_numpy(float) if "measured_sd" in gc else None
                meas[c] = (gc["measured"].to_numpy(float), sd)
                model[c] = gc["predicted"].to_numpy(float)
            out[str(name)] = {"t": t, "measured": meas, "model": model, "role": "prediction"}
    return {k: out[k] for k in ordered(out)}


def _bar_values(res: StudyFolder, traces: dict[str, dict]) -> dict[str, dict]:
    """Per configuration: ({'measured': {ch: {time: v}}, 'model': ...}, sd {ch: {time: sd}})."""
    times = {**COMPARISON_TIMES}
    out = {}
    for name, tr in traces.items():
        if tr["role"] == "calibration":
            meas, model, sd = {}, {}, {}
            for c, (mean, s) in tr["measured"].items():
                tt = times if c != "V_mm" else {"V_end": V_TIME_S}
                meas[c] = rp.series_at(tr["t"], mean, tt)
                sd[c] = rp.series_at(tr["t"], s, tt) if s is not None else {}
            for c, v in tr["model"].items():
                model[c] = rp.series_at(tr["t"], v, times if c != "V_mm" else {"V_end": V_TIME_S})
            out[name] = ({"measured": meas, "model": model}, {"measured": sd})
    pr = res.predictions
    if pr is not None and {"configuration", "channel", "time", "measured", "predicted"} <= set(pr.columns):
        for name, g in pr.groupby("configuration", sort=False):
            if str(name) in out:  # B's fit residual rows: its bars come from the calibration traces
                continue
            meas, model, sd = {}, {}, {}
            for _, row in g.iterrows():
                meas.setdefault(row["channel"], {})[row["time"]] = float(row["measured"])
                model.setdefault(row["channel"], {})[row["time"]] = float(row["predicted"])
                sd.setdefault(row["channel"], {})[row["time"]] = float(row.get("measured_sd", 0.0))
            out[str(name)] = ({"measured": meas, "model": model}, {"measured": sd})
    return {k: out[k] for k in ordered(out)}


def _role_title(name: str, role: str) -> str:
    return f"{name} ({role})"


def study_pages(res: StudyFolder) -> tuple[list[Callable], dict]:
    rec = res.record
    h = str(rec.get("config_hash", "unknown"))
    cfg = rec.get("config", {})
    desc = cfg.get("description") or "calibration on B, predictions of A, C and D"
    subtitle = f"study {res.folder.name}: {desc}"
    scenes, scene_note = _study_scenes(res)
    traces = _study_traces(res)
    bars = _bar_values(res, traces)
    roles = {n: t["role"] for n, t in traces.items()}
    pages = [lambda: _study_summary(res, subtitle)]
    geo = [("B: no meniscus (calibration)", *scenes["B"])] if "B" in scenes else []
    with_men = [n for n in ordered(scenes) if n != "B" and scenes[n][0]["meniscus"]["present"]]
    if with_men:
        geo.append((f"{with_men[0]}: with meniscus", *scenes[with_men[0]]))
    if geo:
        pages.append(geometry_page(geo, scene_note or "mesh built from the configurations (nothing solved)"))
    t = np.linspace(0.0, 12.0, 2401)
    hist, load_rows = [], []
    for name in ordered(scenes):
        ld = scenes[name][0]["load"]
        try:
            f, pre = history_from_config(*scenes[name], t)
        except ConfigError as exc:  # e.g. a measured force file that is not where the scene says
            load_rows.append((name, f"{ld['model']}: not drawn ({exc})"))
            continue
        hist.append((f"{name}: {ld['model'].replace('_', ' ')}", t, f, pre))
        load_rows.append(
            (
                name,
                f"{ld['model'].replace('_', ' ')}: +{rp.fmt(ld['level_N'])} N, "
                f"peak {rp.fmt(float(np.max(f)))} N at "
                f"{rp.fmt(float(t[np.argmax(f)]), 3)} s; preload {rp.fmt(pre)} N",
            )
        )
    pages.append(
        load_page(
            hist,
            (scene_note + "; " if scene_note else "") + "model load histories of the "
            "configurations, as used in calibration and predictions",
            load_rows,
        )
    )
    for name, tr in traces.items():
        pages.append(_study_trace_page(name, tr, res))
    for name, (vals, sds) in bars.items():
        role = roles.get(name, "calibration" if name == "B" else "prediction")
        known = any(v > 0 for ch in sds.get("measured", {}).values() for v in ch.values())
        what = "mean ± sd of the repeats" if known else "mean of the repeats; scatter not in the folder"
        pages.append(
            bars_page(
                f"Five-time comparison: {_role_title(name, role)}",
                f"P1–P4 at T1–T5 and V at 12 s, measured ({what}) and model",
                vals,
                ["measured", "model"],
                sds,
            )
        )
    pages.append(lambda: calibration_page(res))
    if isinstance(res.record.get("characterisation"), dict):  # [calibration] start = "characterised"
        pages.append(study_characterisation_page(res.record, subtitle))
    pages.append(lambda: calibration_map_page(res))
    if res.predictions is not None:
        pages.append(lambda: prediction_table_page(res))
        pages.append(lambda: prediction_bars_page(res))
    pages.append(lambda: _convergence_page(res.convergence, res.folder))
    if res.sweep is not None:
        pages.append(lambda: _sweep_page(res.sweep))
    meta = metadata(
        f"vlab study report: {res.folder.name}",
        "calibration of the 15 % PU on experiment B and predictions of A, C and D",
        h,
        f"study; calibration; {', '.join(traces)}",
    )
    return pages, meta


def _study_summary(res: StudyFolder, subtitle: str):
    rec = res.record
    cfg = rec.get("config", {})
    cal = rec.get("calibration", {})
    fig = rp.new_page("Summary: validation study", subtitle)
    files = cal.get("measured_files", [])
    what = [
        ("study file", rec.get("source", "—")),
        (
            "calibration",
            f"{cal.get('method', '—')} fit of {', '.join(cal.get('values', {}))} on "
            f"{cfg.get('calibration', {}).get('scene', 'B')}",
        ),
        ("measured (B)", f"{len(files)} file(s): " + ", ".join(Path(f).name for f in files)),
        ("rule (ours)", rec.get("rule", {}).get("statement", "—")),
        (
            "rule factors",
            f"E x {rp.fmt(rec.get('rule', {}).get('E_factor'))}, "
            f"k x {rp.fmt(rec.get('rule', {}).get('k_factor'))} "
            f"(rule {rec.get('rule', {}).get('rule', '—')}, reference "
            f"{rec.get('rule', {}).get('reference', rec.get('rule', {}).get('reference_material', '—'))})",
        ),
    ]
    for name, d in rec.get("derived_materials", {}).items():
        what.append(
            (
                f"prediction {name}",
                f"meniscus {d.get('meniscus_material', '?')}: E = "
                f"{rp.fmt(d.get('E_MPa'))} MPa, k = {rp.fmt(d.get('k_mm4_Ns'))} "
                "mm^4/(N s)"
                + "".join(
                    f"; {r}: {rp.fmt(m.get('E_MPa'))} / {rp.fmt(m.get('k_mm4_Ns'))}"
                    for r, m in d.get("under_rules", {}).items()
                ),
            )
        )
    timing = rec.get("timing_s", {})
    what += [
        ("configuration hash", rec.get("config_hash", "—")),
        ("study written", mtime(res.folder / "study.json")),
        ("report built", now()),
        ("wall time", ", ".join(f"{k} {rp.fmt(v, 3)} s" for k, v in timing.items()) or "—"),
    ]
    y = rp.kv_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, 0.56), what, title="What was run", width_chars=82)
    # calibrated values
    rows = []
    for p, v in cal.get("values", {}).items():
        se = cal.get("stderr", {}).get(p)
        rel = f"{100 * se / abs(v):.2g} %" if se and v else "—"
        rows.append([p, rp.fmt(v, 5), rp.fmt(se, 3), rel])
    rows.append(["reduced chi-square", rp.fmt(cal.get("redchi"), 4), "", ""])
    y = rp.draw_table(
        fig,
        (rp.MARGIN_L, y - 0.03, 0.56),
        ["calibrated parameter", "value", "std error", "relative"],
        rows,
        title="Calibrated values",
    )
    versions_table(fig, (0.64, rp.CONTENT_TOP, 0.335), rec.get("versions", {}))
    _facts_table(fig, (rp.MARGIN_L, y - 0.03, rp.MARGIN_R - rp.MARGIN_L), rec.get("facts", []))
    return fig


def _facts_table(fig, rect, facts: list[dict]) -> float:
    rows, colours = [], {}
    for i, f in enumerate(facts):
        holds = bool(f.get("holds"))
        rows.append(
            [
                rp.wrap(f.get("fact", ""), 60),
                f.get("on", ""),
                rp.fmt(f.get("value"), 3),
                rp.fmt(f.get("documents"), 3),
                "holds" if holds else "fails",
            ]
        )
        colours[(i, 4)] = rp.HOLDS_BG if holds else rp.FAILS_BG
    return rp.draw_table(
        fig,
        rect,
        ["the documents' fact (001 §2.5, App. A; 000 §4.2)", "checked on", "value", "documents", "outcome"],
        rows,
        title="Facts: holds / fails",
        colours=colours,
        col_widths=[64, 12, 22, 12, 9],
    )


def _study_trace_page(name: str, tr: dict, res: StudyFolder) -> Callable:
    def build():
        role = tr["role"]
        sub = (
            "B: the femur–tibia test, fitted by the calibration"
            if role == "calibration"
            else f"{name}: predicted with the derived meniscus material, not fitted"
        )
        fig = rp.new_page(
            f"Traces: {_role_title(name, role)}",
            sub + "; measured mean of the repeats "
            "(± 1 sd band where the repeats' scatter is known) and model side by side",
        )
        rp.trace_panels(
            fig,
            (rp.MARGIN_L + 0.02, 0.13, rp.MARGIN_R - rp.MARGIN_L - 0.03, 0.71),
            tr["t"],
            tr["measured"],
            tr["t"],
            tr["model"],
            model_label="model (calibrated)" if role == "calibration" else "model (prediction)",
        )
        return fig

    return build


def _flatten(obj, prefix: str = "") -> list[tuple[str, object]]:
    if isinstance(obj, Mapping):
        out = []
        for k, v in obj.items():
            out += _flatten(v, f"{prefix} / {k}" if prefix else str(k))
        return out
    if isinstance(obj, list) and obj and all(isinstance(v, Mapping) for v in obj):
        out = []
        for i, v in enumerate(obj):
            name = v.get("quantity") or v.get("name") or str(i + 1)
            rest = {k: x for k, x in v.items() if k not in ("quantity", "name")}
            out += _flatten(rest, f"{prefix} / {name}" if prefix else str(name))
        return out
    return [(prefix, obj)]


def _convergence_page(conv, folder: Path):
    fig = rp.new_page(
        "Convergence evidence",
        "mesh and time-step convergence of the study's quantities (convergence.json in the study folder)",
    )
    if conv is None:
        rp.note(
            fig,
            rp.MARGIN_L,
            rp.CONTENT_TOP,
            f"No convergence evidence: {folder.name}/convergence.json "
            "is absent. The solver's verification (errors against analytical solutions, observed orders) "
            "is in the test suite (tests/test_verification.py, tests/test_rig.py).",
            fontsize=10,
        )
        return fig
    rows, notes = [], []
    for key, v in _flatten(conv):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            if isinstance(v, list) and all(isinstance(x, (int, float)) for x in v):
                rows.append([rp.wrap(key, 70), rp.fmt(v), ""])
            else:
                notes.append((key, v))
            continue
        rows.append([rp.wrap(key, 70), rp.fmt(v, 4), f"{100 * v:.3g} %" if abs(v) < 10 else ""])
    y = rp.draw_table(
        fig,
        (rp.MARGIN_L, rp.CONTENT_TOP, 0.62),
        ["quantity", "relative difference", "(percent)"],
        rows,
        title="Quantity -> relative difference",
        col_widths=[70, 22, 12],
    )
    if notes:
        rp.kv_table(fig, (0.69, rp.CONTENT_TOP, 0.285), notes, title="Settings and notes", width_chars=30)
    del y
    return fig


def _sweep_page(table: pd.DataFrame):
    from vlab.report.sweep_plots import plot_sweep

    title = "Meniscus study: E and k around model G"
    labels = {
        k: v
        for k, v in SWEEP_LABELS.items()
        if all(p in table.columns and (table[p] == x).any() for p, x in v.items())
    }
    ts = sorted(table["t_s"].unique())
    t_v = V_TIME_S if V_TIME_S in ts else ts[-1]
    t_p = COMPARISON_TIMES["T2"] if COMPARISON_TIMES["T2"] in ts else ts[0]
    fig = plot_sweep(
        table,
        "meniscus.E_MPa",
        ["P1_kPa", "V_mm"],
        t_s=[t_p, t_v],
        group="meniscus.k_mm4_Ns",
        logx=True,
        labels=labels,
    )
    fig.set_size_inches(*rp.PAGE_SIZE_IN)
    fig.get_layout_engine().set(rect=(0.03, 0.07, 0.94, 0.78))
    for ax, what, unit in zip(fig.axes, ("P1 (kPa) at T2", f"V (mm) at {t_v:g} s"), ("kPa", "mm")):
        ax.set_title(what)
        ax.set_xlabel("meniscus E (MPa), meniscus.E_MPa")
        ax.set_ylabel(f"{what.split(' ')[0]} ({unit}) at t = {t_p if unit == 'kPa' else t_v:g} s")
    fig.text(rp.MARGIN_L, 0.965, title, fontsize=15, weight="bold", va="top")
    fig.text(
        rp.MARGIN_L,
        0.925,
        "vlab sweep rig_configs/sweeps/meniscus_study.toml: one line per meniscus k "
        "(mm^4/(N s)); G, H, I of 001 Table 4 labelled",
        fontsize=8.5,
        va="top",
        color="0.25",
    )
    return fig
