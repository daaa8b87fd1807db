"""The benchmark's PDFs, drawn from what :func:`vlab.workflows.bench.run_bench` measured:

* ``bench_report.pdf``: the run-time-against-error figure, the Pareto front and defaults, the
  stability stress tests, the skips (on / off) and the speed and memory goals, as ruled tables;
* ``pareto.pdf``: the figure alone.

The benchmark measures and writes its tables (CSV, ``bench.json``); this module only draws them.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from vlab.io.output import atomic_write, check_writable
from vlab.report import layout as rp

MAX_TABLE_ROWS = 35  # what one page holds
PARETO_COLUMNS = ["case", "refine", "integrator", "mode", "setting", "steps", "wall_s", "error", "default"]
TOLERANCE_COLUMNS = [
    *("case", "integrator", "setting", "wall_s", "error", "estimated_error", "choice", "front_ratio")
]
STRESS_COLUMNS = ["case", "outcome", "passes", "detail", "wall_s"]


def pareto_figure(df: pd.DataFrame) -> Figure:
    """Wall time against error, one panel per case: the points by integrator and mode, the Pareto
    front and the default settings circled."""
    cases = list(dict.fromkeys(df["case"]))
    n = len(cases)
    cols = 3
    fig = Figure(figsize=(11.7, 8.3))
    FigureCanvasAgg(fig)
    axes = fig.subplots((n + cols - 1) // cols, cols, squeeze=False)
    markers = {"steps": "o", "tolerance": "^", "default": "s"}
    colors = {"backward_euler": "tab:blue", "bdf2": "tab:orange"}
    for ax, case in zip(axes.ravel(), cases):
        g = df[df["case"] == case]
        for (ti, mode), h in g.groupby(["integrator", "mode"]):
            ax.scatter(
                h["wall_s"],
                h["error"],
                marker=markers[mode],
                color=colors[ti],
                alpha=0.7,
                label=f"{ti}, {mode}",
            )
        if "estimated_error" in g:  # a run to a tolerance: its estimate joined to the error reached
            t = g[(g["mode"] == "tolerance") & pd.to_numeric(g["estimated_error"], errors="coerce").notna()]
            for _, r in t.iterrows():
                est = float(r["estimated_error"])
                ax.plot([r["wall_s"]] * 2, [est, r["error"]], color=colors[r["integrator"]], lw=0.8)
                ax.scatter([r["wall_s"]], [est], marker="_", color=colors[r["integrator"]], s=60)
        front = g[g["pareto"]].sort_values("wall_s")
        ax.plot(front["wall_s"], front["error"], "k-", lw=1, label="Pareto front")
        d = g[g["default"]]
        ax.scatter(d["wall_s"], d["error"], s=160, facecolors="none", edgecolors="red", lw=2, label="default")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel("max error (relative)")
        ax.set_title(case)
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower right", fontsize=7)
    fig.suptitle(
        "Run time against error (markers: mesh level / step count / tolerance variants; "
        "a tolerance run's estimate is the dash its line ends at)"
    )
    fig.tight_layout()
    return fig


SPEED_TITLE = "Speed and memory goals (whole commands in fresh processes, bytecode cached)"


def _table_page(pdf: PdfPages, title: str, df: pd.DataFrame) -> None:
    """``df`` as ruled tables (the report's own table layout), as many pages as it takes."""
    rows = [[rp.fmt(v, 3) for v in r] for r in df.itertuples(index=False)]
    pages = range(0, max(len(rows), 1), MAX_TABLE_ROWS)
    for i, start in enumerate(pages):
        fig = rp.new_page(title if len(pages) == 1 else f"{title} ({i + 1}/{len(pages)})")
        rp.draw_table(
            fig,
            (rp.MARGIN_L, rp.CONTENT_TOP, rp.MARGIN_R - rp.MARGIN_L),
            list(df.columns),
            rows[start : start + MAX_TABLE_ROWS],
        )
        pdf.savefig(fig)


def _frames(results: Mapping) -> dict[str, pd.DataFrame]:
    """The benchmark's tables as frames (``bench.json`` holds them as lists of records)."""
    return {k: v if isinstance(v, pd.DataFrame) else pd.DataFrame(v) for k, v in results.items()}


def write_bench_report(out_dir: Path | str, record: Mapping) -> list[Path]:
    """Write ``bench_report.pdf`` (and ``pareto.pdf`` when the Pareto sweep is in the results) into
    ``out_dir`` from a benchmark record (:func:`vlab.workflows.bench.run_bench`'s return value or
    its ``bench.json``); return the paths written."""
    out = check_writable(Path(out_dir))
    results = _frames(record.get("results", {}))
    fig = pareto_figure(results["pareto"]) if "pareto" in results else None

    def pdf_writer(path):
        with (
            matplotlib.rc_context(rp.RC),
            PdfPages(path, metadata={"Title": "vlab benchmarks", "Author": "vlab"}) as pdf,
        ):
            if fig is not None:
                pdf.savefig(fig)
                par = results["pareto"]
                front = par[par["pareto"] | par["default"]]
                _table_page(pdf, "Pareto front and defaults", front[PARETO_COLUMNS])
                tol = par[par["mode"] == "tolerance"].reindex(columns=TOLERANCE_COLUMNS)
                if len(tol):
                    _table_page(pdf, "Tolerance mode: error reached, estimate, choice, time / front's", tol)
            if "stress" in results:
                _table_page(pdf, "Stability stress tests", results["stress"][STRESS_COLUMNS])
            if "skips" in results:
                _table_page(pdf, "Skipping what a scene does not need (on / off)", results["skips"])
            if "speed" in results:
                _table_page(pdf, SPEED_TITLE, results["speed"])

    atomic_write(out / "bench_report.pdf", pdf_writer)
    written = [out / "bench_report.pdf"]
    if fig is not None:
        atomic_write(out / "pareto.pdf", lambda p: fig.savefig(p, format="pdf"))
        written.append(out / "pareto.pdf")
    return written


__all__ = ["pareto_figure", "write_bench_report"]
