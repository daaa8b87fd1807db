"""The model-selection study: which class, calibrated on B, predicts the meniscus configurations?

A study file with ``[classes.NAME]`` tables (``rig_configs/study_classes.toml``; ``vlab study``
runs it) names the calibration scene and B's files at every level (``[selection]``), the
candidate classes (:mod:`.classes`) and the predictions (``[prediction.NAME]``, as the study's).
Each class is fitted on B jointly over the levels (:mod:`.joint`), ranked by AIC, BIC (effective
sample size, :mod:`.criteria`) and the leave-one-level-out predictive check, and predicts every
configuration with its 95 % band and the rules' spread (:mod:`.predict`).  The class picked is
the best by ``selection.criterion`` (default ``predictive``); with ``selection.parsimony =
"one_se"`` (our choice of tie rule, the shipped study's), the class with the fewest parameters
whose predictive error is within one standard error of the best one's.  Each class's fit and
each of its predictions (one solve per configuration and rule) are tasks on one process pool
(:func:`task_graph`): a fit waits on the fit of its ``start_from`` class (:mod:`.classes`), a
prediction on its class's fit.

Outputs: ``study.json`` (the record: classes, fits, ranking, the pick and why, coverage, timing),
``ranking.csv``, ``bands.csv`` (every class's prediction and bands per configuration, channel and
measured sample), ``coverage.csv``, ``predictions.csv`` (errors at T1-T5 and V at 12 s per class,
beside B's own residual) and ``fits.csv`` (every class's fitted B traces at each level).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from vlab.core.errors import ConfigError
from vlab.io.config import Field, display_path, override, read_toml, validate
from vlab.io.folders import OutputFolder, write_record
from vlab.io.output import config_hash, recorded_command, versions, write_csv
from vlab.rig import TRACE_CHANNELS
from vlab.rig.measurements import read_measurement
from vlab.rig.repeats import average_repeats, material_family
from vlab.workflows.correction_rules import RULE_STATEMENT, RULES
from vlab.workflows.pool import default_workers, pmap_after
from vlab.workflows.runner import resolve
from vlab.workflows.selection import criteria as crit
from vlab.workflows.selection.classes import ModelClass, parse_classes
from vlab.workflows.selection.joint import JointFit
from vlab.workflows.selection.predict import band_frame, coverage, meniscus_template, predict
from vlab.workflows.study import _rows
from vlab.workflows.study_file import (
    _material,
    _override_list,
    _prediction_scene,
    measured_files,
    prediction_table,
)

CRITERIA = ("predictive", "aic", "bic")
PARSIMONY = ("none", "one_se")
SCHEMA = {
    "description": Field("str", ""),
    "selection": {
        "scene": Field("str", doc="the calibration scene (B's rig)"),
        "overrides": Field("table", {}, doc="dotted key -> value for every scene of the study"),
        "measured": Field("str", doc="glob of B's files at every level (grouped by level, repeats averaged)"),
        "criterion": Field("str", "predictive", choices=CRITERIA, doc="the criterion that picks the class"),
        "loo": Field("str", "linearised", choices=("linearised", "refit"), doc="leave-one-level-out method"),
        "parsimony": Field(
            "str",
            "none",
            choices=PARSIMONY,
            doc="'one_se': the fewest parameters within one standard error (over the held-out "
            "levels) of the best predictive error (our choice: the one-standard-error rule); "
            "with criterion = 'predictive' only",
        ),
        "rule": Field("str", "block_cut", choices=tuple(RULES), doc="the correction rule drawn (ours)"),
        "reference_material": Field("str", "PU15"),
        "fit_offsets": Field(
            "bool",
            True,
            doc="fit each channel's zero offset per level (default: the sensors' zero errors are "
            "constant over a record, which the robust covariance's lag window cannot see; without "
            "them a right class's bands miss its own truth)",
        ),
        "rel_se_bound": Field("float", crit.REL_SE_BOUND, lo=0.0, lo_open=True),
        "corr_bound": Field("float", crit.CORR_BOUND, lo=0.0, hi=1.0, lo_open=True),
        "workers": Field("int", 0, lo=0, hi=16, doc="processes (0: the machine's cores, at most 4)"),
    },
    "classes": Field("table", doc="name -> {preset, description, overrides, vary}"),
    "prediction": Field("table", {}, doc="name -> {scene, measured, overrides}"),
}
# each [prediction.NAME] table (the meniscus material is the scene's: the classes override the disc)
PREDICTION_SCHEMA = {
    "scene": Field("str", doc="the configuration's scene file (relative to the study file)"),
    "measured": Field("str", doc="glob of its measured files, of one level (repeats are averaged)"),
    "overrides": Field("table", {}, doc="dotted key -> value for the configuration's scene"),
}


def by_level(files: list[Path]) -> dict[float, object]:
    """Measurement files grouped by their level, each group's repeats averaged."""
    groups: dict[float, list] = {}
    for f in files:
        m = read_measurement(f)
        groups.setdefault(float(m.meta["level_N"]), []).append(m)
    return {lv: average_repeats(ms) for lv, ms in sorted(groups.items())}


def class_overrides(cls: ModelClass, sel: dict, configuration: dict | None = None) -> list[str]:
    """The study's overrides of every scene, then the class's, then a predicted configuration's
    own (its ``[prediction.NAME] overrides``)."""
    over = [override(k, v) for k, v in {**sel["overrides"], **cls.overrides}.items()]
    return over + [override(k, v) for k, v in (configuration or {}).items()]


def fit_class(args, prior: dict | None = None) -> dict:
    """Fit one class on B's levels and rank it (a worker task): the joint fit, its statistics,
    the fitted B traces and the leave-one-level-out check; ``prior``: the hand-off
    (:func:`_handoff`) of the class it starts from (:attr:`ModelClass.start_from`)."""
    cls, sel, scene, measured_b, levels = args
    t0 = time.perf_counter()
    joint = JointFit(scene, measured_b, list(cls.vary), class_overrides(cls, sel), sel["fit_offsets"])
    start = cls.start(joint.varied, None if prior is None else prior["values"])
    values = joint.fit(start)
    stats = joint.statistics(values, sel["rel_se_bound"], sel["corr_bound"])
    fits, b_rows = [], []  # B's own fit residual at the predictions' levels, beside them (like with like)
    for lv, cal in joint.cals.items():
        tr = cal.forward.traces(values)
        fits.append(
            pd.DataFrame(
                {"class": cls.name, "level_N": lv, "t_s": tr["t_s"], **{c: tr[c] for c in TRACE_CHANNELS}}
            )
        )
        if lv in levels:
            b_rows += [{"class": cls.name, **r} for r in _rows("B", "fit residual", cal.data, tr, {})]
    n_fit, fit_stops = joint.n_solves(), list(joint.stops)
    loo = joint.leave_one_out(values, sel["loo"])
    return {
        "class": cls,
        "varied": joint.varied,
        "values": values,
        "statistics": stats,
        "loo": loo,
        "fits": pd.concat(fits, ignore_index=True),
        "b_rows": b_rows,
        "fit_stages": fit_stops,
        "start": {"from": cls.start_from if start else None, "values": start},
        "n_fit": n_fit,
        "n_loo": joint.n_solves() - n_fit,
        "wall_s": time.perf_counter() - t0,
    }


def predict_class(args, fitted: dict) -> dict:
    """One configuration predicted by a fitted class under one rule (a worker task; one solve):
    with ``band``, the traces' standard deviations from the robust covariance."""
    cls, sel, _configuration, (pscene, meas, pover), rule, band = args
    t0 = time.perf_counter()
    over = class_overrides(cls, sel, pover)
    cov = np.asarray(fitted["covariance_z"]) if band else None
    ref = sel["reference_material"]
    out = predict(pscene, over, meas, fitted["varied"], fitted["values"], rule, ref, cov)
    return {**out, "wall_s": time.perf_counter() - t0}


def _task(item, prior):
    kind, args = item
    return fit_class(args, prior) if kind == "fit" else predict_class(args, prior)


def _handoff(entry: dict) -> dict:
    """What a task that waits on a class's fit needs of it (not the whole entry, which is pickled
    to its worker): a class that starts from it its values, a prediction also the covariance."""
    return {
        "values": entry["values"],
        "varied": entry["varied"],
        "covariance_z": entry["statistics"]["covariance_robust_z"],
    }


def prediction_rules(cls: ModelClass, sel: dict, pscene: Path, pover: dict) -> list[str]:
    """The rules a class predicts a configuration under: the study's rule, and the others too
    for a meniscus of another concentration than the rule's reference (their spread)."""
    cfg, _ = resolve(pscene, class_overrides(cls, sel, pover))
    if not cfg["meniscus"]["present"]:
        return [sel["rule"]]
    template = meniscus_template(cfg["disc"]["material"], material_family(cfg["meniscus"]["material"]))
    if template.startswith(sel["reference_material"]):
        return [sel["rule"]]
    return [sel["rule"], *(r for r in RULES if r != sel["rule"])]


def _cost_guess(cls: ModelClass) -> float:
    layered = any(
        k.endswith(("top_layer_mm", "bottom_layer_mm")) and isinstance(v, (int, float)) and v > 0
        for k, v in cls.overrides.items()
    )
    return (1 + len(cls.vary)) * (2 if layered else 1)


def task_graph(classes: list[ModelClass], sel: dict, scene: Path, measured_b: dict, predictions: dict):
    """The study's tasks in the order of their priority, each task's prior (the index of the fit
    it waits on, or None) and each prediction's (class, configuration, rule).

    A class's fit waits on the fit of its ``start_from`` class; each of its predictions (one per
    configuration and rule) on its own fit, so that a class that others start from hands over as
    soon as its fit ends and the predictions fill the workers around the fits.  Priority: the
    fits that others wait on, then the costliest fits (the cost is our guess: the sensitivities
    per solve, doubled by surface layers, whose mesh is finer), then the predictions, the
    costliest class's first.  Measured on the shipped four-class study, back to back on 2 cores:
    94.7-95.9 s against 100.6-102.1 s with one task per class (its fit, then its predictions),
    where the classes that start from maxwell waited for maxwell's predictions too (both before
    the workers' BLAS ran on one thread, :data:`vlab.workflows.pool.WORKER_BLAS_THREADS`)."""
    waited_on = {c.start_from for c in classes}
    by_cost = sorted(classes, key=lambda c: (c.name not in waited_on, -_cost_guess(c)))
    levels = {float(m.meta["level_N"]) for _, m, _ in predictions.values()}
    items = [("fit", (c, sel, scene, measured_b, levels)) for c in by_cost]
    fit_of = {c.name: k for k, c in enumerate(by_cost)}
    after = [fit_of.get(c.start_from) for c in by_cost]
    keys = []
    for c in sorted(classes, key=lambda c: -_cost_guess(c)):
        for name, p in predictions.items():
            for r in prediction_rules(c, sel, p[0], p[2]):
                items.append(("predict", (c, sel, name, p, r, r == sel["rule"])))
                after.append(fit_of[c.name])
                keys.append((c.name, name, r))
    return items, after, keys


def assemble(classes: list[ModelClass], fitted: list[dict], predicted: dict, predictions: dict, sel: dict):
    """Each class's entry, in the study file's order: its fit and its predictions' bands and
    errors (``predicted``: (class, configuration, rule) -> the prediction)."""
    by_name = {e["class"].name: e for e in fitted}
    entries = []
    for cls in classes:
        e = dict(by_name[cls.name])
        bands, errors, preds, wall = [], [], {}, e["wall_s"]
        for name, (_, meas, _) in predictions.items():
            under = {r: p for (c, conf, r), p in predicted.items() if c == cls.name and conf == name}
            wall += sum(p["wall_s"] for p in under.values())
            main = under[sel["rule"]]
            bands.append(band_frame(cls.name, name, meas.data, main, under))
            preds[name] = {"level_N": float(meas.meta["level_N"]), "rules": list(under)}
            errors.append((name, meas.data, main, under))
        e.update(
            bands=pd.concat(bands, ignore_index=True) if bands else pd.DataFrame(),
            errors=errors,
            predictions=preds,
            forward_solves={
                "fit": e["n_fit"],
                "total": e["n_fit"] + e["n_loo"] + sum(len(p["rules"]) for p in preds.values()),
            },
            wall_s=wall,  # the class's tasks, summed (its fit and its predictions)
        )
        entries.append(e)
    return entries


def criterion_value(entry: dict, criterion: str) -> float:
    if criterion == "predictive":
        return float(entry["loo"]["error"])
    return float(entry["statistics"]["effective"][criterion])


def predictive_se(loo: dict) -> float:
    """The standard error of a leave-one-level-out error (the mean over the held-out levels):
    the levels' sample standard deviation over sqrt(levels); NaN with fewer than two levels."""
    errs = [float(o["rms_accuracy_units"]) for o in loo.get("levels", {}).values()]
    return float(np.std(errs, ddof=1) / np.sqrt(len(errs))) if len(errs) >= 2 else math.nan


def rank(entries: list[dict], criterion: str, parsimony: str = "none") -> tuple[pd.DataFrame, str, str]:
    """The ranking table (sorted by the criterion), the class picked and why.

    ``parsimony = "one_se"`` (criterion ``predictive``): among the classes whose predictive error
    is at most the best one's plus its standard error (:func:`predictive_se`), the one with the
    fewest parameters (then the lower error); two nested classes that predict alike then give the
    simpler one, however the sloppier one's fit happened to end."""
    rows = []
    for e in entries:
        s = e["statistics"]
        flagged = {p: w for p, w in s["flags"].items() if w}
        rows.append(
            {
                "class": e["class"].name,
                "n_parameters": s["n_varied"],
                "chisqr": s["chisqr"],
                "redchi": s["redchi"],
                "n_data": s["n_data"],
                "n_eff": s["n_eff"],
                "aic": s["effective"]["aic"],
                "bic": s["effective"]["bic"],
                "aic_white": s["white"]["aic"],
                "bic_white": s["white"]["bic"],
                "predictive_error": e["loo"]["error"],
                "predictive_se": predictive_se(e["loo"]),
                "flagged": "; ".join(f"{p}: {', '.join(w)}" for p, w in flagged.items()),
                "n_flagged": len(flagged),
            }
        )
    table = pd.DataFrame(rows)
    col = {"predictive": "predictive_error", "aic": "aic", "bic": "bic"}[criterion]
    table = table.sort_values(col, kind="stable").reset_index(drop=True)
    best = table.iloc[0]
    if parsimony != "one_se" or not np.isfinite(best["predictive_se"]):
        why = f"lowest {criterion} ({col} {best[col]:.4g}"
        if len(table) > 1:
            why += f"; next {table.iloc[1]['class']} {table.iloc[1][col]:.4g}"
        why += ")"
    else:
        bound = best[col] + best["predictive_se"]
        within = table[table[col] <= bound].sort_values(["n_parameters", col], kind="stable")
        chosen = within.iloc[0]
        why = (
            f"the fewest parameters ({chosen['n_parameters']}) within one standard error of the lowest "
            f"predictive error (our one-standard-error rule, selection.parsimony = 'one_se'): "
            f"{best['class']} {best[col]:.4g} + SE {best['predictive_se']:.3g} (over the held-out "
            f"levels) = {bound:.4g}; {chosen['class']} {chosen[col]:.4g}"
        )
        others = [str(c) for c in within["class"] if c != chosen["class"]]
        if others:
            why += f"; also within it: {', '.join(others)}"
        best = chosen
    if best["n_flagged"]:
        why += f"; its parameters flagged as not identified: {best['flagged']}"
    return table, str(best["class"]), why


def _error_rows(cls: str, errors: list) -> list[dict]:
    out = []
    for name, md, _main, under in errors:
        tr = {r: pd.DataFrame({"t_s": u["t_s"], **u["traces"]}) for r, u in under.items()}
        first = next(iter(tr.values()))
        out += [{"class": cls, **r} for r in _rows(name, "prediction", md, first, tr)]
    return out


def run_selection(path: Path | str, out_dir: Path | str) -> dict:
    t_start = time.perf_counter()
    source = str(path)
    cfg = validate(read_toml(Path(path)), SCHEMA, source)
    classes: list[ModelClass] = parse_classes(cfg["classes"], source)
    base = Path(path).parent
    target = OutputFolder(out_dir)
    sel = cfg["selection"]
    if sel["parsimony"] == "one_se" and sel["criterion"] != "predictive":
        raise ConfigError(
            source,
            "selection.parsimony",
            f"'one_se' needs criterion = 'predictive' (the standard error is the predictive check's); "
            f"got criterion = {sel['criterion']!r}: use parsimony = 'none' or criterion = 'predictive'",
        )
    _material(sel["reference_material"], source, "selection.reference_material", rule_keys=False)
    _override_list(sel["overrides"], source, "selection.overrides", base / sel["scene"])
    files_b = measured_files(sel["measured"], base, source, "selection.measured")
    measured_b = by_level(files_b)
    predictions, pred_files = {}, {}
    for name in cfg["prediction"]:
        key = f"prediction.{name}"
        p = prediction_table(cfg, name, PREDICTION_SCHEMA, source)
        _override_list(p["overrides"], source, f"{key}.overrides", base / p["scene"])
        files = measured_files(p["measured"], base, source, f"{key}.measured")
        groups = by_level(files)
        if len(groups) != 1:
            raise ConfigError(source, f"{key}.measured", "expected the files of one level")
        meas = next(iter(groups.values()))
        # the scene checked against its files now, not in a worker after the fits (predict
        # resolves it at the measured level with the fitted disc, a meniscus of the same family)
        level = override("load.level_N", float(meas.meta["level_N"]))
        over = [*_override_list(sel["overrides"]), *_override_list(p["overrides"]), level]
        _prediction_scene(name, p, over, meas, base, source)
        predictions[name] = (base / p["scene"], meas, dict(p["overrides"]))
        pred_files[name] = [display_path(f) for f in files]
    workers = default_workers(sel["workers"])
    items, after, keys = task_graph(classes, sel, base / sel["scene"], measured_b, predictions)
    done = pmap_after(_task, items, after, workers, prior_of=_handoff)
    entries = assemble(classes, done[: len(classes)], dict(zip(keys, done[len(classes) :])), predictions, sel)
    table, pick, why = rank(entries, sel["criterion"], sel["parsimony"])
    bands = pd.concat([e["bands"] for e in entries], ignore_index=True)
    cover = coverage(bands) if not bands.empty else pd.DataFrame()
    errors = pd.DataFrame(
        [r for e in entries for r in e["b_rows"] + _error_rows(e["class"].name, e["errors"])]
    )
    fits = pd.concat([e["fits"] for e in entries], ignore_index=True)
    chosen = next(e for e in entries if e["class"].name == pick)
    rec = {
        "vlab_study": 1,
        "kind": "selection",
        "source": display_path(source),
        "command": recorded_command(),
        "config": cfg,
        "config_hash": config_hash(cfg),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "versions": versions(),
        "synthetic_measurements": any(m.meta.get("synthetic") for m in measured_b.values()),
        "measured_files": {"B": [display_path(f) for f in files_b], **pred_files},
        "levels_N": list(measured_b),
        "calibration": {"class": pick, "values": chosen["values"], **_fit_summary(chosen)},
        "selection": {
            "criterion": sel["criterion"],
            "parsimony": sel["parsimony"],
            "pick": pick,
            "why": why,
            "ranking": table.to_dict(orient="records"),
            "effective_n": crit.EFFECTIVE_N_STATEMENT,
            "band": "95 %: robust (Newey-West) covariance through the trace sensitivities; the rules' "
            "spread separately (vlab.workflows.selection.predict)",
            "rule": {"ours": True, "rule": sel["rule"], "statement": RULE_STATEMENT},
            "summary": summary_sentence(pick, cover, errors),
        },
        "classes": {
            e["class"].name: {
                **e["class"].as_dict(),
                **_fit_summary(e),
                "leave_one_out": e["loo"],
                "forward_solves": e["forward_solves"],
                "fit_stages": e["fit_stages"],
                "start": e["start"],
                "wall_s": e["wall_s"],
            }
            for e in entries
        },
        "coverage": cover.to_dict(orient="records"),
        "timing_s": {"total": time.perf_counter() - t_start},
    }
    with target.writing() as out:
        write_csv(out / "ranking.csv", table)
        write_csv(out / "bands.csv", bands)
        write_csv(out / "coverage.csv", cover)
        write_csv(out / "predictions.csv", errors.fillna(0.0))
        write_csv(out / "fits.csv", fits)
        rec = write_record(out, "study.json", rec)
    return rec


def _fit_summary(e: dict) -> dict:
    s = e["statistics"]
    keep = (
        "values",
        "stderr_robust",
        "relative_stderr_robust",
        "correlation_robust",
        "flags",
        "chisqr",
        "redchi",
        "n_data",
        "n_eff",
        "white",
        "effective",
        "chisqr_by_level",
        "covariance_robust_z",
        "log_scale",
    )
    return {k: s[k] for k in keep}


def summary_sentence(pick: str, cover: pd.DataFrame, errors: pd.DataFrame) -> str:
    """Which class predicts within the sensors' accuracy (|error| <= 1 accuracy unit at every
    compared time), if any, and where the picked one fails."""
    if errors.empty:
        return f"{pick} is picked; no configuration was predicted."
    errors = errors[errors["kind"] == "prediction"]
    within = [
        c for c, g in errors.groupby("class", sort=False) if (g["error_accuracy_units"].abs() <= 1).all()
    ]
    g = errors[(errors["class"] == pick) & (errors["error_accuracy_units"].abs() > 1)]
    fails = ", ".join(
        f"{conf} {ch.split('_')[0]} at {', '.join(sorted(set(gg['time'])))}"
        for (conf, ch), gg in g.groupby(["configuration", "channel"])
    )
    head = (
        f"{', '.join(within)} predict{'s' if len(within) == 1 else ''} every compared value within "
        "the sensors' accuracy"
        if within
        else "No class predicts every compared value within the sensors' accuracy"
    )
    where = f"{pick} (picked) misses it at {fails}" if fails else f"{pick} (picked) misses it nowhere"
    cov = cover[cover["class"] == pick] if not cover.empty else pd.DataFrame()
    tail = ""
    if len(cov):
        tail = (
            f"; {pick}'s 95 % bands (the parameters' uncertainty only) hold "
            f"{100 * cov['coverage'].mean():.0f} % of the measured samples, "
            f"{100 * cov['coverage_with_accuracy'].mean():.0f} % within the sensors' accuracy of the band"
        )
    return f"{head}; {where}{tail}."
