"""Validation report PDFs of a run or a study folder: ``vlab report DIR [--out reports/NAME.pdf]``.

:func:`build_report` reads what a run (``run.json``, ``traces.csv``, ``measured.csv``,
``contact.csv``) or a study (``study.json``, ``calibration_traces.csv``, ``predictions.csv``,
``prediction_traces.csv``, optional ``convergence.json`` and ``meniscus_study/results.csv``)
wrote, and lays it out as a multi-page vector PDF (matplotlib's PdfPages, Agg, no window) that a
reviewer reads without running anything.  Report functions take results and never run solves:
the mesh and the load histories are rebuilt from the configurations (cheap, nothing solved).

Study report: summary; geometry and mesh; load histories; per configuration the traces
(measured mean ± sd and model) and the five-time bar charts; calibration parameters and
statistics; multi-start and chi-square map; prediction errors (tables, relative-error bars);
convergence evidence; the meniscus sweep (when the folder has one).

Run report (indentation rig): summary; geometry and mesh; load history; traces; five-time bars
of the model; contact radius and meniscus load share; solver statistics.  Verification run:
summary; traces against the analytical solution (:mod:`vlab.physics.analytic`); their error; solver
statistics.

The PDF's metadata carry the Title, Author ``vlab``, Subject and Keywords with the
configuration hash.  It is written atomically (:func:`vlab.output.atomic_write`).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd

from vlab.core.errors import ConfigError
from vlab.io.output import atomic_write, check_writable
from vlab.report import layout as rp

SWEEP_LABELS = {"G": {"meniscus.E_MPa": 0.4, "meniscus.k_mm4_Ns": 22.5},
                "H": {"meniscus.E_MPa": 0.2, "meniscus.k_mm4_Ns": 45.0},
                "I": {"meniscus.E_MPa": 0.8, "meniscus.k_mm4_Ns": 12.25}}  # 001 Table 4
DOCUMENTS_FIT = {"disc.E_MPa": 0.4, "disc.k_mm4_Ns": 22.5}  # 001 §3.2
VERIFICATION_KINDS = ("confined_compression", "unconfined_compression")
CONFIG_ORDER = ("B", "A", "C", "D")


# ================================================================================== reading

@dataclass(frozen=True)
class StudyResults:
    """What a study folder holds (tables may be missing: the pages say so)."""

    folder: Path
    record: dict
    calibration_traces: pd.DataFrame | None
    predictions: pd.DataFrame | None
    prediction_traces: pd.DataFrame | None
    convergence: dict | list | None
    sweep: pd.DataFrame | None


@dataclass(frozen=True)
class RunResults:
    folder: Path
    record: dict
    traces: pd.DataFrame
    measured: pd.DataFrame | None
    contact: pd.DataFrame | None


def _error(folder: Path, message: str) -> ConfigError:
    return ConfigError(str(folder), "", message)


def _json(path: Path, folder: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _error(folder, f"{path.name} cannot be read as JSON ({exc})") from None


def _csv(path: Path, folder: Path, required: bool = False) -> pd.DataFrame | None:
    if not path.is_file():
        if required:
            raise _error(folder, f"{path.name} is missing")
        return None
    try:
        return pd.read_csv(path)
    except (OSError, ValueError) as exc:
        raise _error(folder, f"{path.name} cannot be read as CSV ({exc})") from None


def source_kind(folder: Path | str) -> str:
    """``"study"`` (a ``study.json``) or ``"run"`` (a ``run.json``); anything else is a ConfigError
    naming the folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise _error(folder, "not a folder; expected a run folder (run.json) or a study folder (study.json)")
    if (folder / "study.json").is_file():
        return "study"
    if (folder / "run.json").is_file():
        return "run"
    raise _error(folder, "neither a run folder (no run.json) nor a study folder (no study.json)")


def read_study(folder: Path | str) -> StudyResults:
    folder = Path(folder)
    rec = _json(folder / "study.json", folder)
    if not isinstance(rec, dict) or "calibration" not in rec:
        raise _error(folder, "study.json has no 'calibration' record: not a vlab study")
    conv = _json(folder / "convergence.json", folder) if (folder / "convergence.json").is_file() else None
    sweep = None
    table = folder / "meniscus_study" / "results.csv"
    if table.is_file():
        from vlab.workflows.sweep import read_table

        sweep = read_table(table)
    return StudyResults(folder, rec, _csv(folder / "calibration_traces.csv", folder),
                        _csv(folder / "predictions.csv", folder),
                        _csv(folder / "prediction_traces.csv", folder), conv, sweep)


def read_run(folder: Path | str) -> RunResults:
    folder = Path(folder)
    rec = _json(folder / "run.json", folder)
    if not isinstance(rec, dict) or "config" not in rec:
        raise _error(folder, "run.json has no 'config': not a vlab run record")
    return RunResults(folder, rec, _csv(folder / "traces.csv", folder, required=True),
                      _csv(folder / "measured.csv", folder), _csv(folder / "contact.csv", folder))


# ================================================================================== building

def build_report(source_dir: Path | str, out_pdf: Path | str) -> Path:
    """Write the report of a run or study folder to ``out_pdf`` (atomically); return its path."""
    source_dir = Path(source_dir)
    out_pdf = Path(out_pdf)
    kind = source_kind(source_dir)
    if kind == "study":
        res = read_study(source_dir)
        pages, meta = study_pages(res)
    else:
        res = read_run(source_dir)
        pages, meta = run_pages(res)
    check_writable(out_pdf.parent)
    atomic_write(out_pdf, lambda tmp: _save(tmp, pages, meta))
    return out_pdf


def default_output(source_dir: Path | str) -> Path:
    """``reports/<folder name>.pdf``."""
    name = Path(source_dir).resolve().name or "report"
    return Path("reports") / f"{name}.pdf"


def _save(path: Path, builders: list[Callable], meta: dict) -> None:
    """Build the pages one at a time (each numbered ``page i of n``) into a PdfPages file."""
    from matplotlib.backends.backend_pdf import PdfPages

    info = {k: v for k, v in meta.items() if not k.startswith("_")}
    footer = f"vlab report · {meta['Title']} · configuration hash {meta['_hash']}"
    with matplotlib.rc_context(rp.RC), PdfPages(path, metadata=info) as pdf:
        for i, build in enumerate(builders, 1):
            try:
                fig = build()
            except (KeyError, IndexError, TypeError, ValueError) as exc:  # one bad page spoils no other
                warnings.warn(f"report page {i} could not be drawn: {type(exc).__name__}: {exc}",
                              stacklevel=2)
                fig = rp.new_page(f"Page {i}: could not be drawn", "the results lack what this page needs")
                rp.note(fig, rp.MARGIN_L, rp.CONTENT_TOP, f"{type(exc).__name__}: {exc}", fontsize=10)
            rp.add_footer(fig, footer, i, len(builders))
            pdf.savefig(fig)
            fig.clear()


def _meta(title: str, subject: str, cfg_hash: str, extra: str = "") -> dict:
    """PDF metadata (keys starting with ``_`` are the report's own, not written to the PDF)."""
    return {"Title": title, "Author": "vlab", "Subject": subject,
            "Keywords": f"vlab; config_hash {cfg_hash}; {extra}".strip("; "),
            "Creator": "vlab.report.build (matplotlib PdfPages)", "_hash": cfg_hash}


def _mtime(path: Path) -> str:
    try:
        return _dt.datetime.fromtimestamp(path.stat().st_mtime).strftime("%Y-%m-%d %H:%M")
    except OSError:
        return "unknown"


def _now() -> str:
    return _dt.datetime.now().strftime("%Y-%m-%d %H:%M")


# ================================================================================== shared pages

def _versions_table(fig, rect, versions: Mapping, platform: str = "") -> float:
    items = [(k, v) for k, v in versions.items()]
    if platform:
        items.append(("platform", platform))
    return rp.kv_table(fig, rect, items, title="Versions", header=("package", "version"), width_chars=28)


def _scene_geometry(cfg: dict, source: str):
    """(scene, mesh) of a rig configuration; nothing is solved."""
    from vlab.rig.geometry import rig_mesh
    from vlab.scenes.indentation import scene_from_config

    cfg = {**cfg, "load": {**cfg["load"], "model": "ramp"}}  # the geometry needs no load file
    scene = scene_from_config(cfg, source)
    return scene, rig_mesh(scene.geometry, cfg["solver"]["refine"])


def geometry_page(scenes: list[tuple[str, dict, str]], subtitle: str) -> Callable:
    """Mesh of each (label, config, source): disc and meniscus elements, indenter, gauges."""

    def build():
        fig = rp.new_page("Geometry and mesh of the rig", subtitle)
        n = len(scenes)
        rows = []
        width = (rp.MARGIN_R - rp.MARGIN_L) / n
        for i, (label, cfg, source) in enumerate(scenes):
            scene, mesh = _scene_geometry(cfg, source)
            inst = cfg["instruments"]
            ax = fig.add_axes((rp.MARGIN_L + i * width + 0.03, 0.36, width - 0.05, 0.52))
            counts = rp.draw_mesh(ax, mesh, scene.geometry, inst["channels_r_mm"],
                                  inst["channel_diameter_mm"], label)
            for body, c in counts.items():
                rows.append([label, body, c["elements"], c["nodes"], cfg["solver"]["refine"]])
        rp.draw_table(fig, (rp.MARGIN_L, 0.27, 0.45),
                      ["configuration", "body", "elements (Q2/Q1, 9-node)", "nodes", "refine level"], rows,
                      title="Mesh")
        g = scenes[0][1]["geometry"]
        inst = scenes[0][1]["instruments"]
        facts = [("disc", f"r 0–{g['disc_radius_mm']:g} mm, z 0–{g['disc_height_mm']:g} mm, bottom fixed and "
                          "impervious, p = 0 on free surfaces"),
                 ("indenter", f"rigid impervious sphere R = {g['indenter_radius_mm']:g} mm, centre z = "
                              f"{g['indenter_center_z_mm']:g} mm; frictionless contact"),
                 ("gauges P1–P4", f"at r = {', '.join(f'{r:g}' for r in inst['channels_r_mm'])} mm under the "
                                  f"disc, openings {inst['channel_diameter_mm']:g} mm"),
                 ("meniscus", "wedge r 10–20 mm on the disc, top on the indenter sphere (where present)")]
        rp.kv_table(fig, (0.53, 0.27, 0.445), facts, title="Rig (001 Fig. 4, App. F)", width_chars=62)
        return fig

    return build


def load_page(histories: list[tuple[str, np.ndarray, np.ndarray, float]], subtitle: str,
              table: list[tuple[str, object]] | None = None) -> Callable:
    """Force on the indenter against time: the main-load increment (with a zoom on the end of
    the stream) and the total with the preload; ``table`` lists the load record beside them."""

    def build():
        fig = rp.new_page("Load history", subtitle)
        right = 0.60 if table else rp.MARGIN_R
        w = right - rp.MARGIN_L - 0.04
        ax1 = fig.add_axes((rp.MARGIN_L + 0.03, 0.53, w * 0.66, 0.32))
        zoom = fig.add_axes((rp.MARGIN_L + 0.03 + w * 0.76, 0.53, w * 0.24, 0.32))
        ax2 = fig.add_axes((rp.MARGIN_L + 0.03, 0.12, w, 0.30))
        styles = ["-", "--", "-.", ":"]
        for i, (label, t, f, pre) in enumerate(histories):
            for ax in (ax1, zoom):
                ax.plot(t, f, ls=styles[i % 4], lw=1.3, label=label)
            ax2.plot(t, f + pre, ls=styles[i % 4], lw=1.3, label=f"{label} (preload {pre:.3g} N)")
        zoom.set_xlim(1.3, 2.1)
        fmax = max(float(np.max(f)) for _, _, f, _ in histories) if histories else 1.0
        zoom.set_ylim(0.85 * fmax, 1.03 * fmax)
        for ax in (ax1, ax2, zoom):
            rp.mark_times(ax)
            ax.set_xlabel("t (s), from the start of the main load")
            ax.grid(True, alpha=0.25)
        ax1.legend(loc="lower right")
        ax2.legend(loc="lower right")
        zoom.set_xlabel("t (s)")
        zoom.set_ylabel("F (N)")
        zoom.set_title("End of the stream (T2)", pad=12)
        ax1.set_ylabel("main-load increment F (N)")
        ax1.set_title("Balance-arm force on the indenter (main load, T1–T5 marked)", pad=12)
        ax2.set_ylabel("total force on the indenter (N)")
        ax2.set_title("Preload + main load", pad=12)
        if table:
            rp.kv_table(fig, (0.63, rp.CONTENT_TOP, 0.345), table, title="Load record", width_chars=50)
        return fig

    return build


def _history_from_config(cfg: dict, source: str, t: np.ndarray):
    from vlab.scenes.indentation import scene_from_config

    scene = scene_from_config(cfg, source)
    return scene.history(t), scene.preload_N


# ================================================================================== study pages

def _study_base_dirs(rec: dict, folder: Path) -> list[Path]:
    src = Path(rec.get("source", ""))
    root = Path(__file__).resolve().parents[2]
    return [src.parent, root / src.parent, folder, root / "rig_configs"]


def _study_scenes(res: StudyResults) -> tuple[dict[str, tuple[dict, str]], str]:
    """Resolved rig configurations of the study's configurations (B from the calibration),
    looked up beside the study file; the rig's defaults where a scene file cannot be found."""
    from vlab.io.config import override, validate
    from vlab.scenes import KINDS
    from vlab.workflows.runner import resolve

    rec = res.record
    cfg = rec.get("config", {})
    cal = cfg.get("calibration", {})
    wanted = {"B": (cal.get("scene"), [override(k, v) for k, v in cal.get("overrides", {}).items()], False)}
    for name, p in cfg.get("prediction", {}).items():
        wanted[name] = (p.get("scene"), [], True)
    out, missing = {}, []
    for name, (scene, overrides, meniscus) in wanted.items():
        found = None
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
        out[name] = (validate(raw, KINDS["indentation_rig"].schema(), "rig defaults"), "rig defaults")
    msg = ""
    if missing:
        msg = (f"scene files of {', '.join(missing)} not found beside the study; drawn with the rig's "
               "default geometry and load")
    return out, msg


def _ordered(names) -> list[str]:
    names = list(names)
    return [n for n in CONFIG_ORDER if n in names] + sorted(n for n in names if n not in CONFIG_ORDER)


def _study_traces(res: StudyResults) -> dict[str, dict]:
    """Per configuration: t, measured {channel: (mean, sd)}, model {channel: values}, role."""
    out = {}
    ct = res.calibration_traces
    if ct is not None and "t_s" in ct:
        meas = {c: (ct[c].to_numpy(float), ct[f"{c}_sd"].to_numpy(float) if f"{c}_sd" in ct else None)
                for c in rp.CHANNELS if c in ct}
        model = {c: ct[f"{c}_model"].to_numpy(float) for c in rp.CHANNELS if f"{c}_model" in ct}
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
    return {k: out[k] for k in _ordered(out)}


def _bar_values(res: StudyResults, traces: dict[str, dict]) -> dict[str, dict]:
    """Per configuration: ({'measured': {ch: {time: v}}, 'model': ...}, sd {ch: {time: sd}})."""
    times = {**rp.TIMES}
    out = {}
    for name, tr in traces.items():
        if tr["role"] == "calibration":
            meas, model, sd = {}, {}, {}
            for c, (mean, s) in tr["measured"].items():
                tt = times if c != "V_mm" else {"V_end": rp.V_TIME_S}
                meas[c] = rp.series_at(tr["t"], mean, tt)
                sd[c] = rp.series_at(tr["t"], s, tt) if s is not None else {}
            for c, v in tr["model"].items():
                model[c] = rp.series_at(tr["t"], v, times if c != "V_mm" else {"V_end": rp.V_TIME_S})
            out[name] = ({"measured": meas, "model": model}, {"measured": sd})
    pr = res.predictions
    if pr is not None and {"configuration", "channel", "time", "measured", "predicted"} <= set(pr.columns):
        for name, g in pr.groupby("configuration", sort=False):
            meas, model, sd = {}, {}, {}
            for _, row in g.iterrows():
                meas.setdefault(row["channel"], {})[row["time"]] = float(row["measured"])
                model.setdefault(row["channel"], {})[row["time"]] = float(row["predicted"])
                sd.setdefault(row["channel"], {})[row["time"]] = float(row.get("measured_sd", 0.0))
            out[str(name)] = ({"measured": meas, "model": model}, {"measured": sd})
    return {k: out[k] for k in _ordered(out)}


def _role_title(name: str, role: str) -> str:
    return f"{name} ({role})"


def study_pages(res: StudyResults) -> tuple[list[Callable], dict]:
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
    with_men = [n for n in _ordered(scenes) if n != "B" and scenes[n][0]["meniscus"]["present"]]
    if with_men:
        geo.append((f"{with_men[0]}: with meniscus", *scenes[with_men[0]]))
    if geo:
        pages.append(geometry_page(geo, scene_note or "mesh built from the configurations (nothing solved)"))
    t = np.linspace(0.0, 12.0, 2401)
    hist, load_rows = [], []
    for name in _ordered(scenes):
        ld = scenes[name][0]["load"]
        try:
            f, pre = _history_from_config(*scenes[name], t)
        except ConfigError as exc:  # e.g. a measured force file that is not where the scene says
            load_rows.append((name, f"{ld['model']}: not drawn ({exc})"))
            continue
        hist.append((f"{name}: {ld['model'].replace('_', ' ')}", t, f, pre))
        load_rows.append((name, f"{ld['model'].replace('_', ' ')}: +{rp.fmt(ld['level_N'])} N over "
                                f"{rp.fmt(ld['ramp_s'])} s, peak {rp.fmt(float(np.max(f)))} N at "
                                f"{rp.fmt(float(t[np.argmax(f)]), 3)} s; preload {rp.fmt(pre)} N"))
    pages.append(load_page(hist, (scene_note + "; " if scene_note else "") + "model load histories of the "
                           "configurations, as used in calibration and predictions", load_rows))
    for name, tr in traces.items():
        pages.append(_study_trace_page(name, tr, res))
    for name, (vals, sds) in bars.items():
        role = roles.get(name, "calibration" if name == "B" else "prediction")
        known = any(v > 0 for ch in sds.get("measured", {}).values() for v in ch.values())
        what = "mean ± sd of the repeats" if known else "mean of the repeats; scatter not in the folder"
        pages.append(_bars_page(f"Five-time comparison: {_role_title(name, role)}",
                                f"P1–P4 at T1–T5 and V at 12 s, measured ({what}) and model", vals,
                                ["measured", "model"], sds))
    pages.append(lambda: _calibration_page(res))
    pages.append(lambda: _calibration_map_page(res))
    if res.predictions is not None:
        pages.append(lambda: _prediction_table_page(res))
        pages.append(lambda: _prediction_bars_page(res))
    pages.append(lambda: _convergence_page(res.convergence, res.folder))
    if res.sweep is not None:
        pages.append(lambda: _sweep_page(res.sweep))
    meta = _meta(f"vlab study report: {res.folder.name}",
                 "calibration of the 15 % PU on experiment B and predictions of A, C and D", h,
                 f"study; calibration; {', '.join(traces)}")
    return pages, meta


def _study_summary(res: StudyResults, subtitle: str):
    rec = res.record
    cfg = rec.get("config", {})
    cal = rec.get("calibration", {})
    fig = rp.new_page("Summary: validation study", subtitle)
    files = cal.get("measured_files", [])
    what = [("study file", rec.get("source", "—")),
            ("calibration", f"{cal.get('method', '—')} fit of {', '.join(cal.get('values', {}))} on "
                            f"{cfg.get('calibration', {}).get('scene', 'B')}"),
            ("measured (B)", f"{len(files)} file(s): " + ", ".join(Path(f).name for f in files)),
            ("rule", rec.get("rule", {}).get("statement", "—")),
            ("rule factors", f"E x {rp.fmt(rec.get('rule', {}).get('E_factor'))}, "
                             f"k x {rp.fmt(rec.get('rule', {}).get('k_factor'))} "
                             f"(reference {rec.get('rule', {}).get('reference_material', '—')})")]
    for name, d in rec.get("derived_materials", {}).items():
        what.append((f"prediction {name}", f"meniscus {d.get('meniscus_material', '?')}: E = "
                                           f"{rp.fmt(d.get('E_MPa'))} MPa, k = {rp.fmt(d.get('k_mm4_Ns'))} "
                                           "mm^4/(N s)"))
    timing = rec.get("timing_s", {})
    what += [("configuration hash", rec.get("config_hash", "—")),
             ("study written", _mtime(res.folder / "study.json")), ("report built", _now()),
             ("wall time", ", ".join(f"{k} {rp.fmt(v, 3)} s" for k, v in timing.items()) or "—")]
    y = rp.kv_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, 0.56), what, title="What was run", width_chars=82)
    # calibrated values
    rows = []
    for p, v in cal.get("values", {}).items():
        se = cal.get("stderr", {}).get(p)
        rel = f"{100 * se / abs(v):.2g} %" if se and v else "—"
        rows.append([p, rp.fmt(v, 5), rp.fmt(se, 3), rel])
    rows.append(["reduced chi-square", rp.fmt(cal.get("redchi"), 4), "", ""])
    y = rp.draw_table(fig, (rp.MARGIN_L, y - 0.03, 0.56), ["calibrated parameter", "value", "std error",
                                                           "relative"], rows, title="Calibrated values")
    _versions_table(fig, (0.64, rp.CONTENT_TOP, 0.335), rec.get("versions", {}))
    _facts_table(fig, (rp.MARGIN_L, y - 0.03, rp.MARGIN_R - rp.MARGIN_L), rec.get("facts", []))
    return fig


def _facts_table(fig, rect, facts: list[dict]) -> float:
    rows, colours = [], {}
    for i, f in enumerate(facts):
        holds = bool(f.get("holds"))
        rows.append([rp.wrap(f.get("fact", ""), 60), f.get("on", ""), rp.fmt(f.get("value"), 3),
                     rp.fmt(f.get("documents"), 3), "holds" if holds else "fails"])
        colours[(i, 4)] = rp.HOLDS_BG if holds else rp.FAILS_BG
    return rp.draw_table(fig, rect, ["the documents' fact (001 §2.5)", "checked on", "value", "documents",
                                     "outcome"], rows, title="Facts: holds / fails", colours=colours,
                         col_widths=[64, 12, 22, 12, 9])


def _study_trace_page(name: str, tr: dict, res: StudyResults) -> Callable:
    def build():
        role = tr["role"]
        sub = ("B: the femur–tibia test, fitted by the calibration" if role == "calibration"
               else f"{name}: predicted with the derived meniscus material, not fitted")
        fig = rp.new_page(f"Traces: {_role_title(name, role)}", sub + "; measured mean of the repeats "
                          "(± 1 sd band where the repeats' scatter is known) and model side by side")
        rp.trace_panels(fig, (rp.MARGIN_L + 0.02, 0.13, rp.MARGIN_R - rp.MARGIN_L - 0.03, 0.71), tr["t"],
                        tr["measured"], tr["t"], tr["model"], model_label="model (calibrated)"
                        if role == "calibration" else "model (prediction)")
        return fig

    return build


def _bars_page(title: str, subtitle: str, values: Mapping, labels: list[str],
               sds: Mapping | None) -> Callable:
    def build():
        fig = rp.new_page(title, subtitle)
        rp.five_time_bars(fig, (rp.MARGIN_L + 0.02, 0.13, rp.MARGIN_R - rp.MARGIN_L - 0.03, 0.71), values,
                          labels, sds)
        return fig

    return build


def _calibration_page(res: StudyResults):
    cal = res.record.get("calibration", {})
    fig = rp.new_page("Calibration: parameters and fit statistics",
                      f"method {cal.get('method', '—')}: weighted least squares on the measured traces of B "
                      "(lmfit); permeabilities on a log scale")
    varied = {v["path"]: v for v in cal.get("varied", [])}
    rows = []
    for p, val in cal.get("values", {}).items():
        v = varied.get(p, {})
        se = cal.get("stderr", {}).get(p)
        rows.append([p, rp.fmt(val, 5), rp.fmt(se, 3), f"{100 * se / abs(val):.2g} %" if se and val else "—",
                     rp.fmt(v.get("lower")), rp.fmt(v.get("upper")), rp.fmt(v.get("initial")),
                     "log" if v.get("log_scale") else "linear"])
    left_w = 0.55
    y = rp.draw_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, left_w),
                      ["parameter", "value", "std error", "relative", "lower bound", "upper bound", "start",
                       "scale"], rows, title="Parameters")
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
        y = rp.draw_table(fig, (rp.MARGIN_L, y - 0.03, left_w), ["correlation", *names], crow,
                          title="Correlation matrix (|C| > 0.9 shaded)", colours=colours)
    ci = cal.get("confidence_intervals") or {}
    if ci and "error" not in ci:
        crows, levels = [], []
        for p, pts in ci.items():  # lmfit's order: lower limits (widest first), best, upper limits
            half = len(pts) // 2
            levels = levels or [float(s) for s, _ in pts[half + 1:]]
            crows.append([p, *[rp.fmt(v, 5) for _, v in pts[:half]], rp.fmt(pts[half][1], 5) if pts else "—",
                          *[rp.fmt(v, 5) for _, v in pts[half + 1:]]])
        head = ["parameter", *[f"lower {rp.fmt(100 * s, 3)} %" for s in reversed(levels)], "best",
                *[f"upper {rp.fmt(100 * s, 3)} %" for s in levels]]
        if levels and all(len(r) == len(head) for r in crows):
            y = rp.draw_table(fig, (rp.MARGIN_L, y - 0.03, left_w), head, crows,
                              title="Profile-likelihood confidence intervals (lmfit conf_interval)")
    elif "error" in ci:
        y = rp.note(fig, rp.MARGIN_L, y - 0.03, f"Profile-likelihood confidence intervals: {ci['error']}")
    else:
        y = rp.note(fig, rp.MARGIN_L, y - 0.03, "No profile-likelihood confidence intervals in this study.")
    stats = [("method", cal.get("method")), ("chi-square χ²", cal.get("chisqr")),
             ("reduced chi-square χ²/ν", cal.get("redchi")), ("AIC", cal.get("aic")), ("BIC", cal.get("bic")),
             ("data points", cal.get("n_data")), ("forward solves", cal.get("forward_solves")),
             ("wall time (s)", cal.get("wall_s")), ("s per solve", cal.get("s_per_solve")),
             ("converged", cal.get("success")), ("message", cal.get("message"))]
    for k, v in (cal.get("targets") or {}).items():
        stats.append((k, v))
    rp.kv_table(fig, (0.64, rp.CONTENT_TOP, 0.335), stats, title="Fit statistics",
                header=("statistic", "value"), width_chars=30)
    ct = res.calibration_traces
    if ct is not None and "t_s" in ct and y > 0.35:
        _residual_axes(fig, ct, min(y - 0.08, 0.42))
    return fig


def _residual_axes(fig, ct: pd.DataFrame, top: float) -> None:
    """Model − measured of the calibration on B, with one reading's sensor sd shaded."""
    from vlab.rig.instruments import sensor_sd

    sd = sensor_sd(list(rp.CHANNELS))
    t = ct["t_s"].to_numpy(float)
    height = top - 0.1
    for k, (cols, unit) in enumerate(((rp.P_CHANNELS, "kPa"), (("V_mm",), "mm"))):
        ax = fig.add_axes((rp.MARGIN_L + 0.03 + k * 0.47, 0.1, 0.42, height))
        for c in cols:
            if c in ct and f"{c}_model" in ct:
                ax.plot(t, ct[f"{c}_model"] - ct[c], lw=0.6, color=rp.COLOURS[c],
                        label=rp.channel_label(c).split(" ")[0])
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


def _calibration_map_page(res: StudyResults):
    cal = res.record.get("calibration", {})
    ms = cal.get("multistart") or {}
    fig = rp.new_page("Calibration: multi-start and χ² map",
                      "each start a full least-squares fit; the χ² map evaluates the misfit on a grid over "
                      "the two main parameters")
    rows = []
    for i, s in enumerate(ms.get("starts", []), 1):
        rows.append([i, "\n".join(f"{k} = {rp.fmt(v)}" for k, v in s.get("initial", {}).items()),
                     "\n".join(f"{k} = {rp.fmt(v, 5)}" for k, v in s.get("values", {}).items()),
                     rp.fmt(s.get("chisqr"), 6), rp.fmt(s.get("nfev"))])
    agree = ms.get("all_agree")
    title = (f"Multi-start: {len(rows)} start(s); all reach the same optimum: "
             f"{rp.fmt(agree) if agree is not None else '—'}")
    y = rp.draw_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, 0.45),
                      ["start", "initial values", "optimum reached", "chi-square χ²", "solves"], rows,
                      title=title)
    cmap = cal.get("chi2_map")
    if cmap and cmap.get("chisqr") and len(cmap["x"]) <= 7 and len(cmap["y"]) <= 12:
        grid = cmap["chisqr"]  # grid[i][j] at x[i], y[j]: one row per y here, one column per x
        body = [[rp.fmt(yv, 4), *[rp.fmt(grid[i][j], 4) for i in range(len(cmap["x"]))]]
                for j, yv in enumerate(cmap["y"])]
        rp.draw_table(fig, (rp.MARGIN_L, y - 0.04, 0.45),
                      [f"{cmap['y_path']} \\ {cmap['x_path']}", *[rp.fmt(xv, 4) for xv in cmap["x"]]], body,
                      title="χ² on the map's grid")
    if cmap and cmap.get("chisqr"):
        ax = fig.add_axes((0.575, 0.12, 0.33, 0.72))
        ref = {}
        if all(p in (cmap["x_path"], cmap["y_path"]) for p in DOCUMENTS_FIT):
            ref = {"documents' fit (001 §3.2)": (DOCUMENTS_FIT[cmap["x_path"]],
                                                  DOCUMENTS_FIT[cmap["y_path"]])}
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
        rp.note(fig, 0.55, 0.8, "No χ² map in this study (chi2_map = 0 or fewer than two parameters).")
    return fig


def _prediction_table_page(res: StudyResults):
    pr = res.predictions
    errs = res.record.get("errors", {})
    fig = rp.new_page("Prediction errors: A, C and D at T1–T5 and V(12 s)",
                      "cells: predicted − measured (relative to measured); nothing fitted to these "
                      "configurations")
    y = rp.CONTENT_TOP
    times = [*rp.TIMES, "V_end"]
    for name, g in sorted(pr.groupby("configuration"), key=lambda kv: _ordered(pr["configuration"].unique())
                          .index(kv[0])):
        rows = []
        for c in rp.CHANNELS:
            gc = g[g["channel"] == c]
            if gc.empty:
                continue
            by = {r["time"]: r for _, r in gc.iterrows()}
            unit = c.split("_")[1]
            cells = []
            for k in times:
                r = by.get(k)
                cells.append("" if r is None else f"{r['error']:+.3g} {unit} ({rp.pct(r['relative_error'])})")
            e = errs.get(name, {}).get(c, {})
            rel = e.get("max_relative_error")
            cells.append(f"{rp.fmt(e.get('max_abs_error'), 3)} {unit} / "
                         + (f"{100 * rel:.3g} %" if isinstance(rel, (int, float)) else "—") if e else "—")
            rows.append([rp.channel_label(c), *cells])
        head = ["channel", *[f"{k} ({rp.TIMES[k]:g} s)" for k in rp.TIMES], f"V({rp.V_TIME_S:g} s)",
                "max |error| (abs / rel)"]
        y = rp.draw_table(fig, (rp.MARGIN_L, y, rp.MARGIN_R - rp.MARGIN_L), head, rows,
                          title=f"Configuration {name}", col_widths=[8, 17, 17, 17, 17, 17, 17, 20]) - 0.03
    return fig


def _prediction_bars_page(res: StudyResults):
    pr = res.predictions
    fig = rp.new_page("Prediction errors: relative errors",
                      "(predicted − measured) / measured for P1–P4 at T1–T5 and V at 12 s; shaded: ±15 %, "
                      "the documents' agreement of G with A for P1–P3 (001 §3.3)")
    names = _ordered(pr["configuration"].unique())
    n = max(len(names), 1)
    gs = fig.add_gridspec(1, n, left=rp.MARGIN_L + 0.03, right=rp.MARGIN_R, bottom=0.16, top=0.84,
                          wspace=0.25)
    for k, name in enumerate(names):
        ax = fig.add_subplot(gs[0, k])
        g = pr[pr["configuration"] == name]
        x0 = 0
        ticks, labels = [], []
        for c in rp.CHANNELS:
            gc = g[g["channel"] == c]
            if gc.empty:
                continue
            keys = ["V_end"] if c == "V_mm" else list(rp.TIMES)
            by = {r["time"]: r["relative_error"] for _, r in gc.iterrows()}
            xs = x0 + np.arange(len(keys))
            ax.bar(xs, [100 * by.get(t, np.nan) for t in keys], 0.8, color=rp.COLOURS[c], edgecolor="0.2",
                   lw=0.4, label=rp.channel_label(c).split(" ")[0])
            ticks += list(xs)
            labels += ["V 12 s" if t == "V_end" else t for t in keys]
            x0 += len(keys) + 1
        ax.axhspan(-15, 15, color="0.85", zorder=0)
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xticks(ticks, labels, rotation=90, fontsize=6.5)
        ax.set_ylabel("relative error (%)")
        ax.set_title(f"{name}: prediction − measurement")
        ax.legend(fontsize=6.5, ncol=2)
    return fig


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
    fig = rp.new_page("Convergence evidence", "mesh and time-step convergence of the study's quantities "
                      "(convergence.json in the study folder)")
    if conv is None:
        rp.note(fig, rp.MARGIN_L, rp.CONTENT_TOP, f"No convergence evidence: {folder.name}/convergence.json "
                "is absent. The solver's verification (errors against analytical solutions, observed orders) "
                "is in the test suite (tests/test_verification.py, tests/test_rig.py).", fontsize=10)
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
    y = rp.draw_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, 0.62), ["quantity", "relative difference",
                                                                  "(percent)"], rows,
                      title="Quantity -> relative difference", col_widths=[70, 22, 12])
    if notes:
        rp.kv_table(fig, (0.69, rp.CONTENT_TOP, 0.285), notes, title="Settings and notes", width_chars=30)
    del y
    return fig


def _sweep_page(table: pd.DataFrame):
    from vlab.workflows.sweep import plot_sweep

    title = "Meniscus study: E and k around model G"
    labels = {k: v for k, v in SWEEP_LABELS.items()
              if all(p in table.columns and (table[p] == x).any() for p, x in v.items())}
    ts = sorted(table["t_s"].unique())
    t_v = rp.V_TIME_S if rp.V_TIME_S in ts else ts[-1]
    t_p = rp.TIMES["T2"] if rp.TIMES["T2"] in ts else ts[0]
    fig = plot_sweep(table, "meniscus.E_MPa", ["P1_kPa", "V_mm"], t_s=[t_p, t_v], group="meniscus.k_mm4_Ns",
                     logx=True, labels=labels)
    fig.set_size_inches(*rp.PAGE_SIZE_IN)
    fig.get_layout_engine().set(rect=(0.03, 0.07, 0.94, 0.78))
    for ax, what, unit in zip(fig.axes, ("P1 (kPa) at T2", f"V (mm) at {t_v:g} s"), ("kPa", "mm")):
        ax.set_title(what)
        ax.set_xlabel("meniscus E (MPa), meniscus.E_MPa")
        ax.set_ylabel(f"{what.split(' ')[0]} ({unit}) at t = {t_p if unit == 'kPa' else t_v:g} s")
    fig.text(rp.MARGIN_L, 0.965, title, fontsize=15, weight="bold", va="top")
    fig.text(rp.MARGIN_L, 0.925, "vlab sweep rig_configs/sweeps/meniscus_study.toml: one line per meniscus k "
             "(mm^4/(N s)); G, H, I of 001 Table 4 labelled", fontsize=8.5, va="top", color="0.25")
    return fig


# ================================================================================== run pages

def run_pages(res: RunResults) -> tuple[list[Callable], dict]:
    cfg = res.record["config"]
    kind = cfg.get("kind", "?")
    h = str(res.record.get("config_hash", "unknown"))
    name = Path(res.record.get("source", res.folder.name)).stem
    subtitle = (f"{kind} run {res.folder.name} of {res.record.get('source', '?')}: "
                f"{cfg.get('description', '')}")
    if kind == "indentation_rig":
        pages = [lambda: _rig_summary(res, subtitle)]
        pages.append(geometry_page([(f"{name}", cfg, res.record.get("source", ""))],
                                   "mesh built from the run's configuration (nothing solved)"))
        pages.append(_rig_load_page(res, subtitle))
        pages.append(lambda: _rig_traces_page(res, subtitle))
        model = {c: rp.frame_values(res.traces, c, rp.TIMES) for c in rp.P_CHANNELS if c in res.traces}
        model["V_mm"] = rp.frame_values(res.traces, "V_mm", {"V_end": rp.V_TIME_S})
        pages.append(_bars_page("Five-time values of the model", "P1–P4 at T1–T5 and V at 12 s (physical, "
                                "noise-free traces)", {"model": model}, ["model"], None))
        if res.contact is not None:
            pages.append(lambda: _contact_page(res, subtitle))
        pages.append(lambda: _solver_page(res, subtitle))
    else:
        pages = [lambda: _verification_summary(res, subtitle)]
        pages.append(lambda: _verification_traces_page(res, subtitle, errors=False))
        pages.append(lambda: _verification_traces_page(res, subtitle, errors=True))
        pages.append(lambda: _solver_page(res, subtitle))
    meta = _meta(f"vlab run report: {res.folder.name}", f"{kind}: {cfg.get('description', '')}", h,
                 f"run; {kind}; {name}")
    return pages, meta


def _run_common(res: RunResults) -> list[tuple[str, object]]:
    rec = res.record
    return [("scene file", rec.get("source")), ("command", " ".join(map(str, rec.get("command", [])))),
            ("kind", rec["config"].get("kind")), ("description", rec["config"].get("description")),
            ("configuration hash", rec.get("config_hash")), ("seed", rec.get("seed")),
            ("run written", _mtime(res.folder / "run.json")), ("report built", _now())]


def _material_text(sec: dict) -> str:
    keys = [k for k in ("material", "solid", "E_MPa", "nu", "k_mm4_Ns", "E0_MPa", "E1_MPa", "tau1_s")
            if sec.get(k) is not None]
    return ", ".join(f"{k} = {rp.fmt(sec[k])}" for k in keys)


def _rig_summary(res: RunResults, subtitle: str):
    rec, cfg = res.record, res.record["config"]
    info = rec.get("info", {})
    fig = rp.new_page("Summary: virtual experiment", subtitle)
    men = cfg.get("meniscus", {})
    ld = cfg.get("load", {})
    items = _run_common(res) + [
        ("disc", _material_text(cfg.get("disc", {})) + " (empty values come from the named material)"),
        ("meniscus", _material_text(men) if men.get("present") else "none"),
        ("load", f"{ld.get('model')}: +{rp.fmt(ld.get('level_N'))} N over {rp.fmt(ld.get('ramp_s'))} s, "
                 f"record to {rp.fmt(ld.get('t_end_s'))} s; "
                 f"preload {rp.fmt(info.get('preload', {}).get('F_N'))} N"),
        ("solver", f"refine {cfg.get('solver', {}).get('refine')}, "
                   f"{cfg.get('solver', {}).get('time_integration')}, {rp.fmt(info.get('n_dofs'))} dofs"),
        ("repeats", info.get("repeats", cfg.get("repeats")))]
    y = rp.kv_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, 0.56), items, title="What was run", width_chars=82)
    summ = info.get("summary", {})
    rows = []
    for k in rp.TIMES:
        if k in summ:
            rows.append([f"{k} ({rp.fmt(summ[k].get('t_s'))} s)",
                         *[rp.fmt(summ[k].get(c), 4) for c in rp.P_CHANNELS]])
    y = rp.draw_table(fig, (rp.MARGIN_L, y - 0.03, 0.56),
                      ["time", *[rp.channel_label(c) for c in rp.P_CHANNELS]], rows,
                      title="Pore pressures at T1–T5 (model, physical traces)")
    cr, ml = info.get("contact_radius_mm", {}), info.get("meniscus_load_percent", {})
    key = [("V at the end (mm)", summ.get("V_end_mm")), ("end of record (s)", summ.get("t_end_s")),
           ("preload indentation (mm)", info.get("preload", {}).get("w_mm")),
           ("contact radius: preload / T2 / end (mm)",
            f"{rp.fmt(cr.get('preload'))} / {rp.fmt(cr.get('at_T2'))} / {rp.fmt(cr.get('at_end'))}"),
           ("meniscus load share: T2 / end (%)", f"{rp.fmt(ml.get('at_T2'))} / {rp.fmt(ml.get('at_end'))}"),
           ("force balance, max |applied − reaction| (N)", info.get("force_balance_max_N"))]
    rp.kv_table(fig, (rp.MARGIN_L, y - 0.03, 0.56), key, title="Key results", header=("quantity", "value"),
                width_chars=40)
    _versions_table(fig, (0.64, rp.CONTENT_TOP, 0.335), rec.get("versions", {}), rec.get("platform", ""))
    return fig


def _rig_load_page(res: RunResults, subtitle: str) -> Callable:
    tr = res.traces
    t = tr["t_s"].to_numpy(float)
    pre = float(res.record.get("info", {}).get("preload", {}).get("F_N", 0.0))
    load = res.record.get("info", {}).get("load", {})
    table = [(k, v) for k, v in load.items()]
    return load_page([(f"{Path(res.record.get('source', 'run')).stem}: {load.get('kind', '')}", t,
                       tr["F_N"].to_numpy(float), pre)], subtitle, table)


def _rig_traces_page(res: RunResults, subtitle: str):
    fig = rp.new_page("Traces: pore pressures P1–P4 and indenter travel V", subtitle)
    tr, ms = res.traces, res.measured
    t = tr["t_s"].to_numpy(float)
    meas = {}
    if ms is not None:
        meas = {c: (ms[c].to_numpy(float), None) for c in rp.CHANNELS if c in ms}
    rp.trace_panels(fig, (rp.MARGIN_L + 0.02, 0.13, rp.MARGIN_R - rp.MARGIN_L - 0.03, 0.71),
                    ms["t_s"].to_numpy(float) if ms is not None else t, meas, t,
                    {c: tr[c].to_numpy(float) for c in rp.CHANNELS if c in tr},
                    measured_label="virtual acquisition (measured.csv, with noise)",
                    model_label="physical trace (traces.csv)")
    return fig


def _contact_page(res: RunResults, subtitle: str):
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
    for col, lab in (("F_applied_N", "applied (preload + main)"), ("F_contact_disc_N", "contact on the disc"),
                     ("F_contact_meniscus_N", "contact on the meniscus"),
                     ("F_reaction_bottom_N", "reaction under the disc")):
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


def _solver_page(res: RunResults, subtitle: str):
    s = res.record.get("solver", {})
    fig = rp.new_page("Solver statistics", subtitle)
    counts = [(k, s.get(k)) for k in ("n_dofs", "steps", "newton_iterations", "factorizations", "solves",
                                      "cutbacks", "rejected_steps") if k in s]
    info = res.record.get("info", {})
    counts += [(k, v) for k, v in info.items() if k in ("n_elements", "characteristic_time_s",
                                                        "distinct_step_sizes")]
    y = rp.kv_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, 0.40), counts, title="Counts",
                    header=("statistic", "value"), width_chars=20)
    times = [(k, s.get(k)) for k in ("assembly_s", "factorization_s", "solve_s", "contact_s", "other_s",
                                     "wall_s", "total_wall_s") if k in s]
    y = rp.kv_table(fig, (rp.MARGIN_L, y - 0.03, 0.40), times, title="Wall time (s)",
                    header=("part", "seconds"), width_chars=20)
    notes = s.get("notes") or []
    rp.note(fig, rp.MARGIN_L, y - 0.03, "Notes: " + ("; ".join(map(str, notes)) if notes else
                                                     "none (no cut-backs or warnings recorded)"), width=80)
    ax = fig.add_axes((0.55, 0.15, 0.4, 0.65))
    parts = [(k.replace("_s", ""), s.get(k, 0.0) or 0.0) for k in ("assembly_s", "factorization_s", "solve_s",
                                                                     "contact_s", "other_s")]
    ax.barh([p for p, _ in parts], [v for _, v in parts], color=["C0", "C1", "C2", "C3", "C7"])
    ax.set_xlabel("wall time (s)")
    ax.set_title(f"Where the solver's {rp.fmt(s.get('wall_s'), 3)} s went")
    ax.invert_yaxis()
    ax.grid(True, axis="x", alpha=0.3)
    return fig


# ---------------------------------------------------------------------------------- verification

def _analytic_applies(cfg: dict) -> bool:
    m = cfg.get("material", {})
    return (cfg.get("kind") in VERIFICATION_KINDS and m.get("solid", "elastic") == "elastic"
            and m.get("permeability", "constant") == "constant")


def verification_reference(cfg: dict, t: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """The analytical solution of a verification scene at times ``t`` and each checked trace's
    scale (its equilibrium value), as the tests and benchmarks use them."""
    from vlab.scenes.verification import analytic_reference, analytic_scales

    ref = analytic_reference(cfg, t)
    cols = (("u_top_mm", "p_bottom_MPa", "sigma_top_MPa") if cfg["kind"] == "confined_compression"
            else ("F_N", "u_top_mm", "ur_edge_mm"))
    return {c: np.asarray(getattr(ref, c), float) for c in cols}, analytic_scales(cfg)


def _verification_errors(res: RunResults):
    cfg = res.record["config"]
    if not _analytic_applies(cfg):
        return None, None, {}
    t = res.traces["t_s"].to_numpy(float)
    ref, scales = verification_reference(cfg, t)
    errors = {c: float(np.max(np.abs(res.traces[c].to_numpy(float) - ref[c])) / s)
              for c, s in scales.items() if c in res.traces}
    return ref, scales, errors


def _verification_summary(res: RunResults, subtitle: str):
    cfg = res.record["config"]
    fig = rp.new_page("Summary: verification run", subtitle)
    sp, ld, sol = cfg.get("specimen", {}), cfg.get("load", {}), cfg.get("solver", {})
    items = _run_common(res) + [
        ("specimen", f"radius {rp.fmt(sp.get('radius_mm'))} mm, height {rp.fmt(sp.get('height_mm'))} mm"),
        ("material", _material_text(cfg.get("material", {}))),
        ("load", f"{ld.get('control')} control, target {rp.fmt(ld.get('target'))}, ramp "
                 f"{rp.fmt(ld.get('ramp_s'))} s, hold {rp.fmt(ld.get('hold_s'))} s"),
        ("solver", f"refine {sol.get('refine')}, {sol.get('time_integration')}")]
    y = rp.kv_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, 0.56), items, title="What was run", width_chars=82)
    _, scales, errors = _verification_errors(res)
    if errors:
        rows = [[c, rp.fmt(scales[c], 4), f"{100 * e:.3g} %"] for c, e in errors.items()]
        rp.draw_table(fig, (rp.MARGIN_L, y - 0.03, 0.56), ["trace", "scale (equilibrium value)",
                                                           "max |FE − analytical| / scale"], rows,
                      title="Error against the analytical solution, over the whole history")
    else:
        rp.note(fig, rp.MARGIN_L, y - 0.03, "No analytical solution applies to this material (the references "
                "are for an elastic solid with constant permeability).")
    _versions_table(fig, (0.64, rp.CONTENT_TOP, 0.335), res.record.get("versions", {}),
                    res.record.get("platform", ""))
    return fig


_VERIFICATION_NAMES = {"u_top_mm": "top displacement u_top (mm)", "p_bottom_MPa": "bottom pressure p (MPa)",
                       "sigma_top_MPa": "top stress σ_top (MPa)", "F_N": "axial force F (N)",
                       "ur_edge_mm": "rim displacement u_r (mm)"}


def _verification_traces_page(res: RunResults, subtitle: str, errors: bool):
    cfg = res.record["config"]
    ref, scales, errs = _verification_errors(res)
    tr = res.traces
    cols = [c for c in tr.columns if c != "t_s"]
    title = ("Error against the analytical solution" if errors
             else "Traces and the analytical solution")
    fig = rp.new_page(title, subtitle + f" — reference: vlab.physics.analytic ({cfg.get('kind')})")
    t = tr["t_s"].to_numpy(float)
    pos = t > 0
    gs = fig.add_gridspec(1, len(cols), left=rp.MARGIN_L + 0.02, right=rp.MARGIN_R, bottom=0.13, top=0.84,
                          wspace=0.32)
    for k, c in enumerate(cols):
        ax = fig.add_subplot(gs[0, k])
        label = _VERIFICATION_NAMES.get(c, c)
        if not errors:
            ax.plot(t[pos], tr[c].to_numpy(float)[pos], "o", ms=2.2, mfc="none", label="finite elements")
            if ref is not None and c in ref:
                ax.plot(t[pos], ref[c][pos], "-", color="k", lw=0.9, label="analytical")
            ax.set_ylabel(label)
        else:
            if ref is not None and c in ref and c in scales:
                e = 100 * (tr[c].to_numpy(float) - ref[c]) / scales[c]
                ax.plot(t[pos], e[pos], color="C3", lw=0.9,
                        label=f"(FE − analytical) / scale; max {100 * errs[c]:.2g} %")
                ax.axhline(0, color="k", lw=0.5)
            elif ref is not None and c in ref:
                ax.plot(t[pos], (tr[c].to_numpy(float) - ref[c])[pos], color="C3", lw=0.9,
                        label="FE − analytical (prescribed; no scale)")
            else:
                ax.text(0.5, 0.5, "no analytical reference", transform=ax.transAxes, ha="center")
            unit = c.rsplit("_", 1)[-1]
            ax.set_ylabel(f"error of {c} (% of its scale)" if c in scales else f"error of {c} ({unit})")
        ax.set_xscale("log")
        ax.set_xlabel("t (s)")
        ax.set_title(label)
        ax.grid(True, alpha=0.25)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best")
    return fig


__all__ = ["RunResults", "StudyResults", "build_report", "default_output", "read_run", "read_study",
           "source_kind", "verification_reference"]
