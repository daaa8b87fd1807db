"""The documents' study done properly: calibrate the 15 % PU on the femur-tibia test (B),
derive the 10 % and 20 % materials by a stated rule, predict A, C and D, and compare.

The study file (TOML, ``rig_configs/study.toml``) names the calibration (scene, measured
files, varied parameters, method) and the predictions.  The rule for the other materials is
vlab's own (the documents never fitted them, 001 §4): the 15 % fit's correction factors
E_fit / E_ref and k_fit / k_ref applied to the 10 % and 20 % characterisation values, with the
reference a choice (``calibration.rule``: block-cut 15 % disc, cast 15 % disc, or no
correction; :mod:`vlab.workflows.correction_rules`).  Every prediction is also run under the
other rules and their spread reported; its errors stand beside B's own fit residual (the same
measure at the same times) in per cent and in units of the sensors' accuracy.  Outputs, all in
the study folder:

* ``calibration.json`` / ``calibration_report.txt`` / ``calibration_traces.csv``;
* ``predictions.csv``: per configuration, channel and comparison time T1-T5 (and V at
  12 s) the measured mean and scatter, the prediction and the error;
* ``prediction_traces.csv``: measured and predicted traces of every configuration;
* ``study.json``: the resolved study, derived materials, the resolved configuration of every
  scene it ran (``scenes``: B, the calibration scene with its overrides, and each prediction
  with its derived materials; each with its path as the study file gives it), errors, the
  documents' qualitative facts checked on measurement and prediction, timings, versions.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from vlab.core import progress
from vlab.core.errors import ConfigError
from vlab.io.config import display_path, override, read_toml
from vlab.io.folders import OutputFolder, write_record
from vlab.io.output import config_hash, recorded_command, versions, write_csv, write_json
from vlab.rig import COMPARISON_TIMES, TRACE_CHANNELS, V_TIME_S
from vlab.rig.library import material_parameters
from vlab.rig.measurements import read_measurement
from vlab.rig.repeats import average_repeats, check_scene
from vlab.scenes import indentation as rig
from vlab.workflows.calibration import Calibration, Windows, write_calibration
from vlab.workflows.correction_rules import RULE_STATEMENT, RULES, accuracy_of, rule_factors
from vlab.workflows.pool import default_workers, pmap
from vlab.workflows.runner import resolve
from vlab.workflows.study_file import (
    _measured,
    _override_list,
    _prediction_jobs,
    load_study,
    measured_files,
)

# the documents' qualitative facts (001 §2.5)
DOCUMENT_P1_RATIO_BA = 2.5
DOCUMENT_V_RATIO_BA = 3.5


def _at(df: pd.DataFrame, col: str, t: float) -> float:
    return float(np.interp(t, df["t_s"], df[col]))


def _key_values(df: pd.DataFrame) -> dict[str, float]:
    """The documents' two calibration targets: P1 at T2 and V at 12 s."""
    return {"P1_T2": _at(df, "P1_kPa", COMPARISON_TIMES["T2"]), "V_end": _at(df, "V_mm", V_TIME_S)}


def run_study(path: Path | str, out_dir: Path | str) -> dict:
    if "classes" in read_toml(Path(path)):  # candidate classes: the model-selection study
        from vlab.workflows.selection.study import run_selection

        return run_selection(path, out_dir)
    t_start = time.perf_counter()
    cfg, source = load_study(path)
    base = Path(path).parent
    target = OutputFolder(out_dir)  # checked now, written as one transaction at the end
    cal_cfg = cfg["calibration"]
    measured_b, files_b = _measured(cal_cfg["measured"], base, source, "calibration.measured")
    measured = {
        n: _measured(p["measured"], base, source, f"prediction.{n}.measured")
        for n, p in cfg["prediction"].items()
    }
    cal_over = _override_list(cal_cfg["overrides"], source, "calibration.overrides", base / cal_cfg["scene"])
    # every prediction checked before any solve (the fit takes 10-60 s): its scene with its
    # overrides and meniscus material, resolved with the reference material's disc (the fitted
    # values are not known yet) and compared with its measured files
    ref0 = material_parameters(cal_cfg["reference_material"])
    _prediction_jobs(cfg, source, base, measured, ref0["E_MPa"], ref0["k_mm4_Ns"], {})
    char, start = None, []
    if cal_cfg["start"] == "characterised":  # characterise -> calibrate -> predict
        from vlab.workflows.characterise import characterise_truths

        check_scene(measured_b, *resolve(base / cal_cfg["scene"], cal_over))  # before characterising
        pred_files = {n: files for n, (_, files) in measured.items()}
        with progress.stage("study: virtual characterisation of the materials"):
            char = characterise_truths(files_b, pred_files, source)
        d = char["materials"]["disc"]
        start = [override("disc.E_MPa", float(d["E_MPa"])), override("disc.k_mm4_Ns", float(d["k_mm4_Ns"]))]
    cal = Calibration(
        base / cal_cfg["scene"],
        measured_b,
        cal_cfg["vary"].split(","),
        Windows(offsets=cal_cfg["fit_offsets"]),
        cal_over + start,
    )
    # every scene the study runs, resolved, with its path as the study file gives it
    scenes = {"B": {"config": cal.config, "source": cal_cfg["scene"]}}
    if cal_cfg["method"] == "full":
        result = cal.fit(
            starts=cal_cfg["starts"], ci=cal_cfg["confidence_intervals"], chi2_map=cal_cfg["chi2_map"]
        )
    else:
        result = cal.two_point()
    t_cal = time.perf_counter() - t_start
    # ---- the rule (ours): the fit's correction applied to each characterisation value
    ref = material_parameters(cal_cfg["reference_material"])
    if char:
        ref = {**ref, **{k: char["materials"]["disc"][k] for k in ("E_MPa", "k_mm4_Ns")}}
    e_fit = result.values.get("disc.E_MPa", ref["E_MPa"])
    k_fit = result.values.get("disc.k_mm4_Ns", ref["k_mm4_Ns"])
    rule = cal_cfg["rule"]
    f_e, f_k = rule_factors(rule, e_fit, k_fit, ref if char else None)
    # a virtual characterisation's values replace the library's (disc and each meniscus)
    char_of = {
        n: {"disc": char["materials"]["disc"], "meniscus": char["materials"][n]}
        for n in (char["materials"] if char else {})
        if n != "disc"
    }
    rows, trace_rows, summary = [], [], {}
    b_fit = result.fitted
    summary["B"] = {"measured": _key_values(measured_b.data), "predicted": _key_values(b_fit)}
    rows += _rows("B", "fit residual", measured_b.data, b_fit, {})
    # every forward run after the fit (the predictions under each rule, the convergence
    # evidence) is independent of the others: resolved here, solved together on the cores
    jobs, pred_scenes, derived = _prediction_jobs(cfg, source, base, measured, e_fit, k_fit, char_of)
    scenes.update(pred_scenes)
    plans = [(name, *measured[name]) for name in cfg["prediction"]]
    fitted = [override(path, float(v)) for path, v in result.values.items()]
    fitted_over = cal_over + fitted
    for key, extra in CONVERGENCE_RUNS.items():
        jobs[("convergence", key)] = resolve(
            base / cal_cfg["scene"], fitted_over + ["instruments.noise=false", *extra]
        )
    level_files = _level_files(base, cal_cfg)
    for level in level_files:
        jobs[("level", level)] = resolve(
            base / cal_cfg["scene"], fitted_over + [f"load.level_N={level}", "instruments.noise=false"]
        )
    outs = _solve_all(jobs, first=("convergence", "fine_mesh"))
    for name, meas, files in plans:
        preds = {r: outs[(name, r)] for r in RULES}
        pred = preds[rule]
        md = meas.data
        rows += _rows(name, "prediction", md, pred, preds)
        for c in TRACE_CHANNELS:
            trace_rows.append(
                pd.DataFrame(
                    {
                        "configuration": name,
                        "channel": c,
                        "t_s": md["t_s"],
                        "measured": md[c],
                        "measured_sd": md.get(f"{c}_sd", pd.Series(0.0, index=md.index)),
                        "predicted": np.interp(md["t_s"], pred["t_s"], pred[c]),
                    }
                )
            )
        summary[name] = {
            "measured": _key_values(md),
            "predicted": _key_values(pred),
            "files": [display_path(f) for f in files],
        }
    facts = _facts(summary) + _level_facts(level_files, {lv: outs[("level", lv)] for lv in level_files})
    convergence = _convergence({k: outs[("convergence", k)] for k in CONVERGENCE_RUNS})
    table = pd.DataFrame(rows)
    traces = pd.concat(trace_rows, ignore_index=True) if trace_rows else pd.DataFrame()
    # ---- write (all computed first), as one transaction: study.json, last, lists every file
    rec = {
        "vlab_study": 1,
        "source": display_path(source),
        "command": recorded_command(),
        "config": cfg,
        "config_hash": config_hash(cfg),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "versions": versions(),
        "calibration": {**result.as_dict(), "measured_files": [display_path(f) for f in files_b]},
        "rule": {
            "ours": True,
            "rule": rule,
            "reference": RULES[rule],
            "choices": dict(RULES),
            "E_factor": f_e,
            "k_factor": f_k,
            "statement": RULE_STATEMENT,
        },
        "derived_materials": derived,
        **({"characterisation": char} if char else {}),
        "scenes": scenes,
        "summary": summary,
        "facts": facts,
        "errors": _error_summary(table),
        "timing_s": {"calibration": t_cal, "total": time.perf_counter() - t_start},
    }
    with target.writing() as out:
        write_calibration(out, cal, result)
        write_csv(out / "predictions.csv", table.fillna(0.0))
        if not traces.empty:
            write_csv(out / "prediction_traces.csv", traces)
        write_json(out / "convergence.json", convergence)
        rec = write_record(out, "study.json", rec)
    return rec


def _rows(name: str, kind: str, md: pd.DataFrame, pred: pd.DataFrame, preds: dict) -> list[dict]:
    """The error table's rows of one configuration: model - measured at T1-T5 (P) and 12 s (V), in
    the channel's unit, in per cent of the measured value and in units of the sensor's accuracy,
    with the spread of the prediction over the correction rules (``preds``; empty for B's fit)."""
    rows = []
    for label, t in [*COMPARISON_TIMES.items(), ("V_end", V_TIME_S)]:
        channels = ["V_mm"] if label == "V_end" else [c for c in TRACE_CHANNELS if c != "V_mm"]
        for c in channels:
            mv, pv = _at(md, c, t), _at(pred, c, t)
            sd = _at(md, f"{c}_sd", t) if f"{c}_sd" in md else 0.0
            under = [_at(tr, c, t) for tr in preds.values()] or [pv]
            rows.append(
                {
                    "configuration": name,
                    "kind": kind,
                    "channel": c,
                    "time": label,
                    "t_s": t,
                    "measured": mv,
                    "measured_sd": sd,
                    "predicted": pv,
                    "error": pv - mv,
                    "relative_error": (pv - mv) / mv if mv else math.nan,
                    "error_percent": 100.0 * (pv - mv) / mv if mv else math.nan,
                    "error_accuracy_units": (pv - mv) / accuracy_of(c),
                    "rules_min": min(under),
                    "rules_max": max(under),
                }
            )
    return rows


LEVELS = ((0.75, 750), (1.5, 1500), (2.25, 2250))  # (N, the measured files' mN)


def _level_files(base: Path, cal_cfg: dict) -> dict[float, list[Path]]:
    """B's measured files at each of :data:`LEVELS` (empty if a level has none)."""
    files = {}
    for level, mn in LEVELS:
        try:
            files[level] = measured_files(cal_cfg["measured"].replace("1500mN", f"{mn:04d}mN"), base, "", "")
        except ConfigError:  # no file at this level
            return {}
    return files


def _level_facts(by_level: dict[float, list[Path]], traces: dict[float, pd.DataFrame]) -> list[dict]:
    """The documents' level facts (001 App. A) and B's negative P4 (000 §4.2.1), on B's measured
    files at 0.75, 1.5 and 2.25 N (:func:`_level_files`) and on the calibrated model at the same
    levels (``traces``)."""
    if not by_level:
        return []
    peaks, p4 = {}, {}
    for level, files in by_level.items():
        md = average_repeats([read_measurement(f) for f in files]).data
        tr = traces[level]
        p1 = md["P1_kPa"].rolling(5, center=True, min_periods=1).mean()
        peaks[level] = {"measured": float(p1.max()), "predicted": float(np.max(tr["P1_kPa"]))}
        if level == 1.5:
            m4 = md["P4_kPa"].rolling(11, center=True, min_periods=1).mean()
            early = (md["t_s"] > 0.1) & (md["t_s"] < 2.0)
            zero = float(md.loc[md["t_s"] <= 0.05, "P4_kPa"].mean())
            p4 = {"measured": float(m4[early].min()) - zero, "predicted": float(np.min(tr["P4_kPa"][:201]))}
    out = []
    for which in ("measured", "predicted"):
        up_low = peaks[1.5][which] / peaks[0.75][which] - 1.0
        up_high = peaks[2.25][which] / peaks[1.5][which] - 1.0
        out.append(
            {
                "fact": "B: P1's peak rises much more from 0.75 to 1.5 N than to 2.25 N (rises in %)",
                "on": which,
                "value": [100 * up_low, 100 * up_high],
                "documents": "much higher / much smaller difference (001 App. A)",
                "holds": bool(up_low > 0.15 and up_high > 0.0 and up_low > 1.5 * up_high),
            }
        )
        out.append(
            {
                "fact": "B: P4 starts negative (kPa, below its zero)",
                "on": which,
                "value": p4[which],
                "documents": "negative (000 §4.2.1)",
                "holds": bool(p4[which] < -0.017),
            }
        )
    return out


def _solve_all(jobs: dict, first) -> dict:
    """The traces of every resolved rig scene in ``jobs`` (name -> (config, source)), solved on
    the cores, ``first`` (the longest) first; jobs that resolve to the same scene are solved once
    (the 1.5 N level run is the convergence record's default run)."""
    unique: dict[tuple, tuple[dict, str]] = {}
    key_of = {}
    for name in sorted(jobs, key=lambda k: k != first):
        cfg, src = jobs[name]
        key_of[name] = (config_hash(cfg), src)
        unique.setdefault(key_of[name], (cfg, src))
    with progress.stage(
        f"study: {len(unique)} forward runs (predictions under every rule, convergence, levels)"
    ):
        traces = dict(zip(unique, pmap(_traces_of, list(unique.values()), default_workers())))
    return {name: traces[key] for name, key in key_of.items()}


def _traces_of(job: tuple[dict, str]) -> pd.DataFrame:
    """The traces of a resolved rig scene (``(config, source)``), without the contact table."""
    cfg, src = job
    return rig.simulate(rig.scene_from_config(cfg, src), contact_table=False).traces


# the calibrated model B at the default mesh and steps, once refined and with halved time steps
CONVERGENCE_RUNS = {"default": [], "fine_mesh": ["solver.refine=1"], "fine_time": ["solver.time_refine=1"]}


def _convergence(traces: dict[str, pd.DataFrame]) -> dict:
    """Convergence evidence of the calibrated model: P1-P4 at T2 and V(12 s) at the default
    mesh and time steps against one mesh refinement and against halved time steps
    (``traces`` of :data:`CONVERGENCE_RUNS`)."""

    def key_values(tr: pd.DataFrame) -> dict[str, float]:
        out = {f"{c} at T2": _at(tr, c, COMPARISON_TIMES["T2"]) for c in TRACE_CHANNELS if c != "V_mm"}
        out["V at 12 s"] = _at(tr, "V_mm", V_TIME_S)
        return out

    base, fine_mesh, fine_time = (key_values(traces[k]) for k in ("default", "fine_mesh", "fine_time"))
    return {
        "description": "relative difference of the default run from a once-refined mesh and from "
        "halved time steps (calibrated model B)",
        "mesh refine 0 vs 1": {k: base[k] / fine_mesh[k] - 1 for k in base},
        "time steps default vs halved": {k: base[k] / fine_time[k] - 1 for k in base},
        "values": base,
    }


def _facts(summary: dict) -> list[dict]:
    out = []
    if "A" in summary and "B" in summary:
        for which in ("measured", "predicted"):
            a, b = summary["A"][which], summary["B"][which]
            out.append(
                {
                    "fact": "the meniscus lowers P1 at T2 about 2.5x (B/A)",
                    "on": which,
                    "value": b["P1_T2"] / a["P1_T2"],
                    "documents": DOCUMENT_P1_RATIO_BA,
                    "holds": bool(1.5 < b["P1_T2"] / a["P1_T2"] < 4.0),
                }
            )
            out.append(
                {
                    "fact": "the meniscus lowers V(12 s) about 3.5x (B/A)",
                    "on": which,
                    "value": b["V_end"] / a["V_end"],
                    "documents": DOCUMENT_V_RATIO_BA,
                    "holds": bool(2.0 < b["V_end"] / a["V_end"] < 5.0),
                }
            )
    if all(k in summary for k in "ACD"):
        for which in ("measured", "predicted"):
            s = {k: summary[k][which] for k in "ACD"}
            for q in ("P1_T2", "V_end"):
                out.append(
                    {
                        "fact": f"C above A above D in {q}",
                        "on": which,
                        "value": [s["C"][q], s["A"][q], s["D"][q]],
                        "documents": "C > A > D",
                        "holds": bool(s["C"][q] > s["A"][q] > s["D"][q]),
                    }
                )
    return out


def _error_summary(table: pd.DataFrame) -> dict:
    """Per configuration and channel: the largest error (unit, per cent, accuracy units) and the RMS
    in accuracy units over the compared times; B's rows are its own fit residual (like with like)."""
    out = {}
    for (cfg_name, ch), g in table.groupby(["configuration", "channel"]):
        out.setdefault(cfg_name, {})[ch] = {
            "kind": str(g["kind"].iloc[0]),
            "max_abs_error": float(g["error"].abs().max()),
            "max_relative_error": float(g["relative_error"].abs().max()),
            "max_abs_error_percent": float(g["error_percent"].abs().max()),
            "rms_error_accuracy_units": float(np.sqrt(np.mean(g["error_accuracy_units"] ** 2))),
            "rules_spread": float((g["rules_max"] - g["rules_min"]).max()),
        }
    return out
