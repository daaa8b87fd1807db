"""The report of a ``vlab calibrate`` folder: what was fitted to what, the measured traces beside the
fitted model, then the study report's own calibration pages (parameters and fit statistics with
the residuals; the multi-start and the chi-square map).
"""

from __future__ import annotations

from collections.abc import Callable

from vlab.report import layout as rp
from vlab.report.calibration_pages import calibration_map_page, calibration_page
from vlab.report.common_pages import metadata, versions_table
from vlab.report.readers import StudyFolder
from vlab.rig import TRACE_CHANNELS

SOLVER_KEYS = ("steps", "newton_iterations", "factorizations", "n_dofs", "wall_s")


def calibration_folder_pages(res: StudyFolder) -> tuple[list[Callable], dict]:
    """The pages (and PDF metadata) of a calibration folder read by
    :func:`vlab.report.readers.read_calibration`."""
    cal = res.record["calibration"]
    subject = (
        f"{cal.get('method', '?')} calibration of {', '.join(cal.get('values', {}))} on {cal.get('measured')}"
    )
    pages = [lambda: _summary_page(res), lambda: _traces_page(res), lambda: calibration_page(res)]
    pages.append(lambda: calibration_map_page(res))
    meta = metadata(
        f"vlab calibration report: {res.folder.name}",
        subject,
        str(cal.get("config_hash", "unknown")),
        "calibration; synthetic measurements" if cal.get("measured_synthetic") else "calibration",
    )
    return pages, meta


def _subtitle(res: StudyFolder) -> str:
    cal = res.record["calibration"]
    synthetic = "SYNTHETIC measurements (the files say a model made them)"
    return f"calibration {res.folder.name}: " + (
        synthetic if cal.get("measured_synthetic") else "measured data"
    )


def _summary_page(res: StudyFolder):
    cal = res.record["calibration"]
    fig = rp.new_page("Summary: calibration", _subtitle(res))
    stderr = cal.get("stderr", {})
    rows = [
        ("scene", cal.get("scene")),
        ("measured", cal.get("measured")),
        ("synthetic measurements", bool(cal.get("measured_synthetic"))),
        ("command", " ".join(cal.get("command", []))),
        ("method", cal.get("method")),
        *((p, f"{rp.fmt(v, 6)} ± {rp.fmt(stderr.get(p), 3)}") for p, v in cal.get("values", {}).items()),
        ("chi-square χ² (reduced)", f"{rp.fmt(cal.get('chisqr'), 7)} ({rp.fmt(cal.get('redchi'), 5)})"),
        ("data points", cal.get("n_data")),
        ("forward solves, wall time", f"{cal.get('forward_solves')}, {rp.fmt(cal.get('wall_s'), 3)} s"),
        ("converged", f"{cal.get('success')}: {cal.get('message')}"),
        ("configuration hash, seed", f"{cal.get('config_hash', '—')}, {cal.get('seed', '—')}"),
    ]
    solver = (cal.get("fitted_solve") or {}).get("solver") or {}
    rows += [(f"fitted solve: {k}", solver[k]) for k in SOLVER_KEYS if k in solver]
    y = rp.kv_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, 0.62), rows, title="What was fitted", width_chars=60)
    del y
    versions_table(fig, (0.70, rp.CONTENT_TOP, 0.27), cal.get("versions", {}), cal.get("platform", ""))
    return fig


def _traces_page(res: StudyFolder):
    ct = res.calibration_traces
    fig = rp.new_page(
        "Traces: measured and fitted",
        _subtitle(res) + "; the measured mean of the repeats and the model at the fitted values",
    )
    chans = [c for c in TRACE_CHANNELS if c in ct and f"{c}_model" in ct]
    t = ct["t_s"].to_numpy(float)
    rp.trace_panels(
        fig,
        (rp.MARGIN_L + 0.02, 0.13, rp.MARGIN_R - rp.MARGIN_L - 0.03, 0.71),
        t,
        {c: (ct[c].to_numpy(float), None) for c in chans},
        t,
        {c: ct[f"{c}_model"].to_numpy(float) for c in chans},
        model_label="model (fitted)",
    )
    return fig
