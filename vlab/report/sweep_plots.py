"""The figure of a parameter sweep's results table (:mod:`vlab.workflows.sweep` runs the sweep and
writes the table): one panel per trace column against a varied path, one line per value of a
grouping path.  :func:`sweep_panel` draws one panel; :func:`plot_sweep` (the study report's
meniscus sweep, ``vlab.sweep(...).plot``) and the pages of a sweep folder's report
(:mod:`vlab.report.sweep_pages`) draw with it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

MAX_VALUE_TICKS = 12  # a log axis is ticked at the x values when there are no more of them


def plot_sweep(
    table: pd.DataFrame,
    path_x: str,
    path_y: str | Sequence[str],
    *,
    t_s: float | Sequence[float],
    group: str | None = None,
    logx: bool = False,
    labels: Mapping[str, Mapping[str, Any]] | None = None,
    title: str | None = None,
):
    """One panel per ``path_y`` (a trace column at time ``t_s``) against ``path_x`` (a varied
    path), one line per value of ``group``; ``labels`` names points, e.g. ``{"H": {"meniscus.E_MPa":
    0.2, "meniscus.k_mm4_Ns": 45.0}}``.  Returns a matplotlib Figure (Agg canvas, no window)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ys = [path_y] if isinstance(path_y, str) else list(path_y)
    ts = list(t_s) if isinstance(t_s, Sequence) else [t_s] * len(ys)
    if len(ts) != len(ys):
        raise ValueError("give one t_s per path_y")
    for col in [path_x, *ys, *([group] if group else [])]:
        if col not in table.columns:
            raise KeyError(f"{col!r} is not a column of the table; it has {list(table.columns)}")
    fig = Figure(figsize=(4.6 * len(ys), 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(ys), squeeze=False)[0]
    for ax, y, t in zip(axes, ys, ts):
        at = table[table["t_s"] == t]
        if at.empty:
            raise ValueError(f"no rows at t_s = {t!r}; the table has t_s = {sorted(table['t_s'].unique())}")
        sweep_panel(ax, at, path_x, y, t_s=t, group=group, logx=logx, labels=labels)
    if title:
        fig.suptitle(title)
    return fig


def sweep_panel(
    ax,
    at: pd.DataFrame,
    path_x: str,
    y: str,
    *,
    t_s: float,
    group: str | None = None,
    lines: bool = True,
    logx: bool = False,
    labels: Mapping[str, Mapping[str, Any]] | None = None,
    legend: bool = True,
    markersize: float | None = None,
) -> None:
    """One panel on ``ax``: the column ``y`` of ``at`` (the table's rows at the output time
    ``t_s``) against ``path_x``, one series per value of ``group`` (sorted by x); joined by
    lines, or markers alone (``lines=False``: where a line through the points would mean
    nothing, e.g. random samples); ``labels`` names points as in :func:`plot_sweep`."""
    groups = [(None, at)] if group is None else list(at.groupby(group, sort=True))
    for i, (g, sub) in enumerate(groups):  # markers and dashes tell overlapping lines apart
        sub = sub.sort_values(path_x)
        ax.plot(
            sub[path_x],
            sub[y],
            marker="os^vD"[i % 5],
            linestyle=("-", "--", ":", "-.")[i % 4] if lines else "none",
            markerfacecolor="none",
            markersize=markersize,
            label=None if group is None else f"{group} = {_value(g)}",
        )
    for name, point in (labels or {}).items():
        hit = at
        for k, v in point.items():
            hit = hit[hit[k] == v]
        for _, row in hit.iterrows():
            ax.annotate(name, (row[path_x], row[y]), textcoords="offset points", xytext=(5, 5))
    if logx:
        xs = sorted(at[path_x].unique())
        if len(xs) <= MAX_VALUE_TICKS:
            ax.set_xscale("log", base=2)
            ax.set_xticks(xs, [f"{x:g}" for x in xs])
            ax.minorticks_off()
        else:  # many values (random samples): a decade axis, its own ticks
            ax.set_xscale("log")
    ax.margins(x=0.08, y=0.12)
    ax.set_xlabel(path_x)
    ax.set_ylabel(f"{y} at t = {t_s:g} s")
    ax.grid(True, alpha=0.3)
    if group is not None and legend:
        ax.legend(fontsize="small")


def _value(v) -> str:
    """A group's value in a legend: numbers as ``:g``, anything else as written."""
    try:
        return f"{v:g}"
    except (TypeError, ValueError):
        return str(v)


__all__ = ["MAX_VALUE_TICKS", "plot_sweep", "sweep_panel"]
