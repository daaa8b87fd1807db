"""The documents' study done properly: calibrate the 15 % PU on the femur-tibia test (B),
derive the 10 % and 20 % materials by a stated rule, predict A, C and D, and compare.

The study file (TOML, ``rig_configs/study.toml``) names the calibration (scene, measured
files, varied parameters, method) and the predictions.  The rule for the other materials
is the documents' situation (001 §4: only the 15 % material was fitted): the fit's
correction factors of the 15 % material, E_fit / E_char and k_fit / k_char, are applied to
the 10 % and 20 % characterisation values.  Outputs, all in the study folder:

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
from vlab.io.config import Field, display_path, override, read_toml, validate
from vlab.io.folders import OutputFolder, write_record
from vlab.io.output import config_hash, recorded_command, versions, write_csv, write_json
from vlab.rig import COMPARISON_TIMES, TRACE_CHANNELS, V_TIME_S
from vlab.rig.library import material_parameters
from vlab.rig.measurements import read_measurement
from vlab.rig.repeats import average_repeats, check_scene
from vlab.scenes import indentation as rig
from vlab.workflows.calibration import Calibration, Windows, write_calibration
from vlab.workflows.runner import resolve

# the documents' qualitative facts (001 §2.5)
DOCUMENT_P1_RATIO_BA = 2.5
DOCUMENT_V_RATIO_BA = 3.5

SCHEMA = {
    "description": Field("str", ""),
    "calibration": {
        "scene": Field("str"),
        "overrides": Field("table", {}, doc="dotted key -> value for the calibration scene"),
        "measured": Field("str", doc="glob of the measured files (repeats are averaged)"),
        "vary": Field("str", "disc.E_MPa,disc.k_mm4_Ns"),
        "method": Field("str", "full", choices=("full", "two-point")),
        "starts": Field("int", 3, lo=1, hi=16),
        "confidence_intervals": Field("bool", True),
        "chi2_map": Field("int", 5, lo=0, hi=25),
        "fit_offsets": Field("bool", False, doc="fit each channel's zero offset (see calibration.Windows)"),
        "reference_material": Field("str", "PU15", doc="characterisation values the fit corrects"),
        "start": Field(
            "str",
            "scene",
            choices=("scene", "characterised"),
            doc="start from the scene's values, or characterise the measurements' (synthetic) truth "
            "materials virtually (vlab.workflows.characterise) and start there; the rule then uses "
            "the characterised values",
        ),
    },
    "prediction": Field("table", {}, doc="name -> {scene, measured, meniscus_material}"),
}


def _override_list(table: dict) -> list[str]:
    return [override(k, v) for k, v in table.items()]


def load_study(path: Path | str) -> tuple[dict, str]:
    source = str(path)
    cfg = validate(read_toml(Path(path)), SCHEMA, source)
    for name, p in cfg["prediction"].items():
        for key in ("scene", "measured"):
            if key not in p:
                raise ConfigError(source, f"prediction.{name}.{key}", "missing required key")
    return cfg, source


def _measured(pattern: str, base: Path, source: str, key: str):
    files = sorted(base.glob(pattern))
    if not files:
        raise ConfigError(source, key, f"no measured file matches {pattern!r} (in {base})")
    return average_repeats([read_measurement(f) for f in files]), files


def _at(df: pd.DataFrame, col: str, t: float) -> float:
    return float(np.interp(t, df["t_s"], df[col]))


def _key_values(df: pd.DataFrame) -> dict[str, float]:
    """The documents' two calibration targets: P1 at T2 and V at 12 s."""
    return {"P1_T2": _at(df, "P1_kPa", COMPARISON_TIMES["T2"]), "V_end": _at(df, "V_mm", V_TIME_S)}


def run_study(path: Path | str, out_dir: Path | str) -> dict:
    t_start = time.perf_counter()
    cfg, source = load_study(path)
    base = Path(path).parent
    target = OutputFolder(out_dir)  # checked now, written as one transaction at the end
    cal_cfg = cfg["calibration"]
    measured_b, files_b = _measured(cal_cfg["measured"], base, source, "calibration.measured")
    char, start = None, []
    if cal_cfg["start"] == "characterised":  # characterise -> calibrate -> predict
        from vlab.workflows.characterise import characterise_truths

        globbed = {n: sorted(base.glob(p["measured"])) for n, p in cfg["prediction"].items()}
        pred_files = {n: f for n, f in globbed.items() if f}  # no files: _measured says so below
        with progress.stage("study: virtual characterisation of the materials"):
            char = characterise_truths(files_b, pred_files, source)
        d = char["materials"]["disc"]
        start = [override("disc.E_MPa", float(d["E_MPa"])), override("disc.k_mm4_Ns", float(d["k_mm4_Ns"]))]
    cal = Calibration(
        base / cal_cfg["scene"],
        measured_b,
        cal_cfg["vary"].split(","),
        Windows(offsets=cal_cfg["fit_offsets"]),
        _override_list(cal_cfg["overrides"]) + start,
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
    # ---- the rule: the reference material's correction applied to each characterisation
    ref = material_parameters(cal_cfg["reference_material"])
    if char:
        ref = {**ref, **{k: char["materials"]["disc"][k] for k in ("E_MPa", "k_mm4_Ns")}}
    e_fit = result.values.get("disc.E_MPa", ref["E_MPa"])
    k_fit = result.values.get("disc.k_mm4_Ns", ref["k_mm4_Ns"])
    f_e, f_k = e_fit / ref["E_MPa"], k_fit / ref["k_mm4_Ns"]
    derived = {}
    disc_over = [
        override("disc.material", cal_cfg["reference_material"]),
        override("disc.E_MPa", float(e_fit)),
        override("disc.k_mm4_Ns", float(k_fit)),
    ]
    rows, trace_rows, summary = [], [], {}
    b_fit = result.fitted
    summary["B"] = {"measured": _key_values(measured_b.data), "predicted": _key_values(b_fit)}
    for name, p in cfg["prediction"].items():
        meas, files = _measured(p["measured"], base, source, f"prediction.{name}.measured")
        mat_name = p.get("meniscus_material", cal_cfg["reference_material"])
        char_m = material_parameters(mat_name)
        if char:
            char_m = {**char_m, **{k: char["materials"][name][k] for k in ("E_MPa", "k_mm4_Ns")}}
        men = {"E_MPa": char_m["E_MPa"] * f_e, "k_mm4_Ns": char_m["k_mm4_Ns"] * f_k, "nu": char_m["nu"]}
        derived[name] = {"meniscus_material": mat_name, **men}
        over = disc_over + [
            override("meniscus.material", mat_name),
            override("meniscus.E_MPa", float(men["E_MPa"])),
            override("meniscus.k_mm4_Ns", float(men["k_mm4_Ns"])),
            "instruments.noise=false",
        ]
        scfg, ssrc = resolve(base / p["scene"], over)
        scenes[name] = {"config": scfg, "source": p["scene"]}
        check_scene(meas, scfg, ssrc)
        with progress.stage(f"study: prediction of {name}"):
            pred = rig.simulate(rig.scene_from_config(scfg, ssrc), contact_table=False).traces
        md = meas.data
        for label, t in [*COMPARISON_TIMES.items(), ("V_end", V_TIME_S)]:
            channels = ["V_mm"] if label == "V_end" else [c for c in TRACE_CHANNELS if c != "V_mm"]
            for c in channels:
                mv, pv = _at(md, c, t), _at(pred, c, t)
                sd = _at(md, f"{c}_sd", t) if f"{c}_sd" in md else 0.0
                rows.append(
                    {
                        "configuration": name,
                        "channel": c,
                        "time": label,
                        "t_s": t,
                        "measured": mv,
                        "measured_sd": sd,
                        "predicted": pv,
                        "error": pv - mv,
                        "relative_error": (pv - mv) / mv if mv else math.nan,
                    }
                )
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
    facts = _facts(summary)
    convergence = _convergence(
        base / cal_cfg["scene"],
        _override_list(cal_cfg["overrides"]) + [override(p, float(v)) for p, v in result.values.items()],
    )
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
            "reference_material": cal_cfg["reference_material"],
            "E_factor": f_e,
            "k_factor": f_k,
            "statement": "the reference material's fit correction (E_fit/E_char, k_fit/k_char) "
            "applied to each meniscus material's characterisation values",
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


def _convergence(scene: Path, overrides: list[str]) -> dict:
    """Convergence evidence of the calibrated model: P1-P4 at T2 and V(12 s) at the default
    mesh and time steps against one mesh refinement and against halved time steps."""

    def key_values(extra: list[str]) -> dict[str, float]:
        cfg, src = resolve(scene, overrides + ["instruments.noise=false"] + extra)
        tr = rig.simulate(rig.scene_from_config(cfg, src), contact_table=False).traces
        out = {f"{c} at T2": _at(tr, c, COMPARISON_TIMES["T2"]) for c in TRACE_CHANNELS if c != "V_mm"}
        out["V at 12 s"] = _at(tr, "V_mm", V_TIME_S)
        return out

    base = key_values([])
    fine_mesh = key_values(["solver.refine=1"])
    fine_time = key_values(["solver.time_refine=1"])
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
    out = {}
    for (cfg_name, ch), g in table.groupby(["configuration", "channel"]):
        out.setdefault(cfg_name, {})[ch] = {
            "max_abs_error": float(g["error"].abs().max()),
            "max_relative_error": float(g["relative_error"].abs().max()),
        }
    return out
