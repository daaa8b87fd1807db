"""The page set of a verification run (``report = "verification"`` in the scene-kind registry:
confined and unconfined compression): summary; traces against the analytical solution
(:mod:`vlab.physics.analytic`); their error; solver statistics.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vlab.report import layout as rp
from vlab.report.common_pages import (
    material_text,
    run_common,
    run_metadata,
    run_subtitle,
    solver_page,
    versions_table,
)
from vlab.report.readers import RunFolder

# the traces that vlab.scenes.verification's analytical solution gives, per scene kind
REFERENCE_TRACES = {
    "confined_compression": ("u_top_mm", "p_bottom_MPa", "sigma_top_MPa"),
    "unconfined_compression": ("F_N", "u_top_mm", "ur_edge_mm"),
}


def verification_pages(res: RunFolder) -> tuple[list[Callable], dict]:
    subtitle = run_subtitle(res)
    pages = [lambda: _verification_summary(res, subtitle)]
    pages.append(lambda: _verification_traces_page(res, subtitle, errors=False))
    pages.append(lambda: _verification_traces_page(res, subtitle, errors=True))
    pages.append(lambda: solver_page(res, subtitle))
    return pages, run_metadata(res)


def _analytic_applies(cfg: dict) -> bool:
    m = cfg.get("material", {})
    return (
        cfg.get("kind") in REFERENCE_TRACES
        and m.get("solid", "elastic") == "elastic"
        and m.get("permeability", "constant") == "constant"
    )


def verification_reference(cfg: dict, t: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """The analytical solution of a verification scene at times ``t`` and each checked trace's
    scale (its equilibrium value), as the tests and benchmarks use them."""
    from vlab.scenes.verification import analytic_reference, analytic_scales

    ref = analytic_reference(cfg, t)
    return (
        {c: np.asarray(getattr(ref, c), float) for c in REFERENCE_TRACES[cfg["kind"]]},
        analytic_scales(cfg),
    )


def _verification_errors(res: RunFolder):
    cfg = res.record["config"]
    if not _analytic_applies(cfg):
        return None, None, {}
    t = res.traces["t_s"].to_numpy(float)
    ref, scales = verification_reference(cfg, t)
    errors = {
        c: float(np.max(np.abs(res.traces[c].to_numpy(float) - ref[c])) / s)
        for c, s in scales.items()
        if c in res.traces
    }
    return ref, scales, errors


def _verification_summary(res: RunFolder, subtitle: str):
    cfg = res.record["config"]
    fig = rp.new_page("Summary: verification run", subtitle)
    sp, ld, sol = cfg.get("specimen", {}), cfg.get("load", {}), cfg.get("solver", {})
    items = run_common(res) + [
        ("specimen", f"radius {rp.fmt(sp.get('radius_mm'))} mm, height {rp.fmt(sp.get('height_mm'))} mm"),
        ("material", material_text(cfg.get("material", {}))),
        (
            "load",
            f"{ld.get('control')} control, target {rp.fmt(ld.get('target'))}, ramp "
            f"{rp.fmt(ld.get('ramp_s'))} s, hold {rp.fmt(ld.get('hold_s'))} s",
        ),
        ("solver", f"refine {sol.get('refine')}, {sol.get('time_integration')}"),
    ]
    y = rp.kv_table(fig, (rp.MARGIN_L, rp.CONTENT_TOP, 0.56), items, title="What was run", width_chars=82)
    _, scales, errors = _verification_errors(res)
    if errors:
        rows = [[c, rp.fmt(scales[c], 4), f"{100 * e:.3g} %"] for c, e in errors.items()]
        rp.draw_table(
            fig,
            (rp.MARGIN_L, y - 0.03, 0.56),
            ["trace", "scale (equilibrium value)", "max |FE − analytical| / scale"],
            rows,
            title="Error against the analytical solution, over the whole history",
        )
    else:
        rp.note(
            fig,
            rp.MARGIN_L,
            y - 0.03,
            "No analytical solution applies to this material (the references "
            "are for an elastic solid with constant permeability).",
        )
    versions_table(
        fig, (0.64, rp.CONTENT_TOP, 0.335), res.record.get("versions", {}), res.record.get("platform", "")
    )
    return fig


_VERIFICATION_NAMES = {
    "u_top_mm": "top displacement u_top (mm)",
    "p_bottom_MPa": "bottom pressure p (MPa)",
    "sigma_top_MPa": "top stress σ_top (MPa)",
    "F_N": "axial force F (N)",
    "ur_edge_mm": "rim displacement u_r (mm)",
}


def _verification_traces_page(res: RunFolder, subtitle: str, errors: bool):
    cfg = res.record["config"]
    ref, scales, errs = _verification_errors(res)
    tr = res.traces
    cols = [c for c in tr.columns if c != "t_s"]
    title = "Error against the analytical solution" if errors else "Traces and the analytical solution"
    fig = rp.new_page(title, subtitle + f" — reference: vlab.physics.analytic ({cfg.get('kind')})")
    t = tr["t_s"].to_numpy(float)
    pos = t > 0
    gs = fig.add_gridspec(
        1, len(cols), left=rp.MARGIN_L + 0.02, right=rp.MARGIN_R, bottom=0.13, top=0.84, wspace=0.32
    )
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
                ax.plot(
                    t[pos],
                    e[pos],
                    color="C3",
                    lw=0.9,
                    label=f"(FE − analytical) / scale; max {100 * errs[c]:.2g} %",
                )
                ax.axhline(0, color="k", lw=0.5)
            elif ref is not None and c in ref:
                ax.plot(
                    t[pos],
                    (tr[c].to_numpy(float) - ref[c])[pos],
                    color="C3",
                    lw=0.9,
                    label="FE − analytical (prescribed; no scale)",
                )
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
