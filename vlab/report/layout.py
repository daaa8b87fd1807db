"""Drawing helpers of the report PDFs (:mod:`vlab.report.build`): pages, ruled tables and the figures
that study and single-run reports share.

Everything draws on plain :class:`matplotlib.figure.Figure` objects with an Agg canvas (no
pyplot, no window); nothing here reads files or runs a solve.  Pages are A4 landscape; text
uses TrueType (Type 42) fonts so that the PDF's text can be searched and extracted.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from vlab.rig import COMPARISON_TIMES, TRACE_CHANNELS, V_TIME_S
from vlab.rig.instruments import INSTRUMENTS

PAGE_SIZE_IN = (11.69, 8.27)  # A4 landscape
RC = {
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "font.size": 8,
    "axes.titlesize": 9,
    "axes.labelsize": 8,
    "legend.fontsize": 7,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "svg.fonttype": "none",
}
MARGIN_L, MARGIN_R = 0.045, 0.975  # content area, figure fractions
CONTENT_TOP, CONTENT_BOTTOM = 0.885, 0.07
COLOURS = {i.column: i.colour for i in INSTRUMENTS.values()}
HOLDS_BG, FAILS_BG, HEADER_BG = "#d8f0d8", "#f6d5d5", "#e4e4e4"


def channel_label(col: str) -> str:
    """``P1_kPa`` -> ``P1 (kPa)``."""
    name, _, unit = col.partition("_")
    return f"{name} ({unit})" if unit else name


def fmt(v, digits: int = 4) -> str:
    """A number for a table cell (``—`` for missing values)."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return "—" if math.isnan(v) else ("inf" if v > 0 else "-inf")
        return f"{v:.{digits}g}"
    if isinstance(v, (list, tuple)):
        return ", ".join(fmt(x, digits) for x in v)
    return str(v)


def pct(v, digits: int = 3) -> str:
    if v is None or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
        return "—"
    return f"{100 * v:+.{digits}g} %"


def wrap(text: str, width: int) -> str:
    return "\n".join(textwrap.wrap(str(text), width)) or ""


# ---------------------------------------------------------------------------------- pages


def new_page(title: str, subtitle: str = "") -> Figure:
    """An empty report page with its title (the page number is added when the report is saved)."""
    fig = Figure(figsize=PAGE_SIZE_IN)
    FigureCanvasAgg(fig)
    fig.text(MARGIN_L, 0.965, title, fontsize=15, weight="bold", va="top")
    if subtitle:
        fig.text(MARGIN_L, 0.925, wrap(subtitle, 190), fontsize=8.5, va="top", color="0.25")
    return fig


def add_footer(fig: Figure, left: str, number: int, total: int) -> None:
    fig.add_artist(_rule(fig, 0.045))
    fig.text(MARGIN_L, 0.025, left, fontsize=7, color="0.35", va="bottom")
    fig.text(MARGIN_R, 0.025, f"page {number} of {total}", fontsize=8, ha="right", va="bottom")


def _rule(fig: Figure, y: float):
    from matplotlib.lines import Line2D

    return Line2D([MARGIN_L, MARGIN_R], [y, y], transform=fig.transFigure, color="0.6", lw=0.5)


def note(fig: Figure, x: float, y: float, text: str, width: int = 120, **kw) -> float:
    """Wrapped text at (x, y) (top left, figure fractions); returns the y below it."""
    lines = wrap(text, width).split("\n")
    size = kw.pop("fontsize", 8)
    fig.text(x, y, "\n".join(lines), fontsize=size, va="top", **kw)
    return y - len(lines) * size * 1.45 / 72 / PAGE_SIZE_IN[1]


# ---------------------------------------------------------------------------------- tables


@dataclass(frozen=True)
class TableStyle:
    fontsize: float = 7.5
    line_in: float = 0.145  # height of one text line at 7.5 pt, inches
    pad_in: float = 0.05  # vertical padding per row, inches
    min_fontsize: float = 5.0  # a table too wide for its place is set smaller, down to this


CHAR_IN = 0.058  # mean glyph width of DejaVu Sans at 7.5 pt, inches
CELL_PAD_IN = 0.06  # horizontal padding each side of a cell's text


def _lines(cell: str) -> list[str]:
    return str(cell).split("\n")


def draw_table(
    fig: Figure,
    rect: tuple[float, float, float],
    header: Sequence[str],
    rows: Sequence[Sequence],
    *,
    title: str = "",
    col_widths: Sequence[float] | None = None,
    colours: Mapping[tuple[int, int], str] | None = None,
    style: TableStyle = TableStyle(),
) -> float:
    """A ruled table with a shaded header at ``rect = (left, top, width)`` (figure fractions).

    Column widths follow ``col_widths`` (relative) or the longest text of each column; the font
    shrinks (to ``style.min_fontsize``) where a column's text would not fit.  Rows are sized to
    their number of text lines; ``colours`` maps (row, column) of the body to a background.
    Returns the y (figure fraction) just below the table.
    """
    left, top, width = rect
    rows = [[str(c) for c in r] for r in rows]
    header = [str(h) for h in header]
    if title:
        fig.text(left, top, title, fontsize=9.5, weight="bold", va="top")
        top -= 0.25 / PAGE_SIZE_IN[1]
    if not rows:
        rows = [["(none)"] + [""] * (len(header) - 1)]
    ncol = len(header)
    chars = [
        max(len(line) for cell in [header[j], *(r[j] for r in rows)] for line in _lines(cell))
        for j in range(ncol)
    ]
    if col_widths is None:
        col_widths = [c + 2 for c in chars]
    total = float(sum(col_widths))
    widths = [w / total for w in col_widths]
    width_in = width * PAGE_SIZE_IN[0]
    scale = min(
        1.0, *[(widths[j] * width_in - 2 * CELL_PAD_IN) / max(chars[j] * CHAR_IN, 1e-9) for j in range(ncol)]
    )
    fs = max(style.min_fontsize, style.fontsize * scale)
    line_in = style.line_in * fs / style.fontsize
    lines = [1] + [max(len(_lines(c)) for c in r) for r in rows]
    heights_in = [n * line_in + style.pad_in for n in lines]
    height = sum(heights_in) / PAGE_SIZE_IN[1]
    ax = fig.add_axes((left, top - height, width, height))
    ax.axis("off")
    tab = ax.table(
        cellText=rows, colLabels=header, colWidths=widths, cellLoc="left", loc="upper left", bbox=(0, 0, 1, 1)
    )
    tab.auto_set_font_size(False)
    tab.set_fontsize(fs)
    for (i, j), cell in tab.get_celld().items():
        cell.set_height(heights_in[i])
        cell.set_linewidth(0.5)
        cell.set_edgecolor("0.45")
        cell.PAD = min(0.45, CELL_PAD_IN / max(widths[j] * width_in, 1e-3))
        if i == 0:
            cell.set_facecolor(HEADER_BG)
            cell.get_text().set_weight("bold")
        elif colours and (i - 1, j) in colours:
            cell.set_facecolor(colours[(i - 1, j)])
    return top - height


def kv_table(
    fig: Figure,
    rect: tuple[float, float, float],
    items: Sequence[tuple[str, object]],
    *,
    title: str = "",
    header: tuple[str, str] = ("item", "value"),
    width_chars: int = 70,
    style: TableStyle = TableStyle(),
) -> float:
    rows = [[k, wrap(fmt(v), width_chars)] for k, v in items]
    key_w = max([len(k) for k, _ in items] + [len(header[0])]) + 2
    return draw_table(fig, rect, header, rows, title=title, col_widths=[key_w, width_chars + 2], style=style)


# ---------------------------------------------------------------------------------- figures


def mark_times(ax, times: Mapping[str, float] = COMPARISON_TIMES, labels: bool = True) -> None:
    """Dotted vertical lines at T1-T5, labelled along the top of the axes (call it after the data
    are plotted and the x limits set)."""
    lo, hi = ax.get_xlim()
    for name, t in times.items():
        ax.axvline(t, color="0.55", lw=0.6, ls=":", zorder=0)
        if labels and lo <= t <= hi:
            ax.text(
                t,
                1.0,
                name,
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="bottom",
                fontsize=6.5,
                color="0.3",
            )


def draw_mesh(ax, mesh, geometry, channels_r_mm: Sequence[float], channel_d_mm: float, title: str) -> dict:
    """The rig's elements (disc and meniscus), the indenter sphere and the gauges P1-P4.

    Returns element and node counts per body for a table."""
    body_colour = {"disc": "#cfe0f3", "meniscus": "#f7d9b5"}
    counts = {}
    for ib, body in enumerate(mesh.bodies):
        cells = mesh.cells[mesh.cell_body == ib]
        # corners and edge midpoints in order: curved edges are drawn through their midpoints
        order = [0, 4, 1, 5, 2, 6, 3, 7]
        polys = mesh.points[cells[:, order]]
        ax.add_collection(
            PolyCollection(
                polys,
                facecolors=body_colour.get(body, "0.9"),
                edgecolors="0.25",
                linewidths=0.3,
                label=f"{body} elements ({len(cells)})",
            )
        )
        counts[body] = {"elements": int(len(cells)), "nodes": int(np.unique(cells).size)}
    g = geometry
    reach = np.arcsin(min(0.98, (g.disc_radius_mm + 2) / g.indenter_radius_mm))
    theta = np.linspace(-np.pi / 2, -np.pi / 2 + reach, 200)
    xs = g.indenter_radius_mm * np.cos(theta)
    zs = g.indenter_center_z_mm + g.indenter_radius_mm * np.sin(theta)
    ax.plot(xs, zs, color="k", lw=1.4, label=f"indenter sphere R = {g.indenter_radius_mm:g} mm (rigid)")
    ax.fill_between(xs, zs, zs.max() + 1.5, color="0.85", alpha=0.6, lw=0)
    ax.plot([0], [g.indenter_center_z_mm - g.indenter_radius_mm], marker="v", color="k", ms=4, ls="none")
    for i, r in enumerate(channels_r_mm):
        ax.add_patch(
            Rectangle(
                (r - channel_d_mm / 2, -0.9),
                channel_d_mm,
                0.9,
                color="C3",
                label="pressure gauges P1–P4" if i == 0 else None,
            )
        )
        ax.annotate(
            f"P{i + 1}\nr = {r:g}",
            (r, -0.9),
            xytext=(0, -4),
            textcoords="offset points",
            ha="center",
            va="top",
            fontsize=7,
            color="C3",
        )
    ax.axhline(0.0, color="0.3", lw=1.0)
    ax.set_xlim(-1.0, g.disc_radius_mm + 2.0)
    ax.set_ylim(-4.5, min(g.disc_height_mm + 10.0, g.indenter_center_z_mm))
    ax.set_aspect("equal")
    ax.set_xlabel("r (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=6.5)
    return counts


def trace_panels(
    fig: Figure,
    box: tuple[float, float, float, float],
    t_meas,
    measured: Mapping[str, tuple],
    t_model,
    model: Mapping[str, np.ndarray],
    *,
    measured_label: str = "measured",
    model_label: str = "model",
    band_label: str = "± 1 sd",
) -> list:
    """P1-P4 and V against time in a 2 x 3 grid; ``measured[c] = (mean, sd or None)``."""
    left, bottom, width, height = box
    axes = []
    gs = fig.add_gridspec(
        2, 3, left=left, right=left + width, bottom=bottom, top=bottom + height, wspace=0.28, hspace=0.42
    )
    for k, c in enumerate(TRACE_CHANNELS):
        ax = fig.add_subplot(gs[k // 3, k % 3])
        col = COLOURS[c]
        if c in measured:
            mean, sd = measured[c]
            ax.plot(t_meas, mean, color="0.35", lw=0.8, label=measured_label)
            if sd is not None and np.any(np.asarray(sd) > 0):
                ax.fill_between(t_meas, mean - sd, mean + sd, color="0.6", alpha=0.35, lw=0, label=band_label)
        if c in model:
            ax.plot(t_model, model[c], color=col, lw=1.4, label=model_label)
        mark_times(ax)
        ax.axhline(0, color="0.7", lw=0.5)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(channel_label(c))
        ax.set_title(
            channel_label(c).split(" ")[0] + (" (LVDT)" if c == "V_mm" else " (pore pressure)"), pad=12
        )
        axes.append(ax)
    leg = fig.add_subplot(gs[1, 2])
    leg.axis("off")
    handles, labels = [], []
    for ax in axes:
        for hnd, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(hnd)
                labels.append(lab)
    leg.legend(
        handles,
        labels,
        loc="center",
        fontsize=8,
        frameon=True,
        title="legend (model lines in each channel's colour)",
        title_fontsize=8,
    )
    return axes


def five_time_bars(
    fig: Figure,
    box: tuple[float, float, float, float],
    values: Mapping[str, Mapping],
    labels: Sequence[str],
    sds: Mapping[str, Mapping] | None = None,
) -> list:
    """The documents' comparison: per channel P1-P4 one panel with bars at T1-T5 for each series
    (``values[series][channel][time]``), plus one panel of V at 12 s.  ``sds`` (same shape) adds
    error bars."""
    left, bottom, width, height = box
    gs = fig.add_gridspec(
        2, 3, left=left, right=left + width, bottom=bottom, top=bottom + height, wspace=0.28, hspace=0.42
    )
    axes = []
    names = list(COMPARISON_TIMES)
    n = len(labels)
    w = 0.8 / n
    hatches = ["", "///", "..", "xx"]
    for k, c in enumerate(TRACE_CHANNELS):
        ax = fig.add_subplot(gs[k // 3, k % 3])
        keys = ["V_end"] if c == "V_mm" else names
        x = np.arange(len(keys))
        for i, s in enumerate(labels):
            vals = [values[s].get(c, {}).get(key, np.nan) for key in keys]
            err = None
            if sds and s in sds:
                err = [sds[s].get(c, {}).get(key, 0.0) for key in keys]
                if not np.any(np.nan_to_num(np.asarray(err, float)) > 0):
                    err = None  # no scatter known: no error bars
            ax.bar(
                x + (i - (n - 1) / 2) * w,
                vals,
                w,
                yerr=err,
                capsize=2,
                label=s,
                color=COLOURS[c] if i == n - 1 else "0.7",
                hatch=hatches[i % 4],
                edgecolor="0.2",
                lw=0.5,
                error_kw={"lw": 0.7},
            )
        if c == "V_mm":
            ax.set_xticks(x, [f"V at {V_TIME_S:g} s"])
            ax.set_xlim(-1.5, 1.5)
        else:
            ax.set_xticks(x, [f"{k}\n{COMPARISON_TIMES[k]:g} s" for k in keys])
        ax.axhline(0, color="0.4", lw=0.6)
        ax.set_ylabel(channel_label(c))
        ax.set_xlabel("comparison time" if c != "V_mm" else "")
        ax.set_title(
            f"{channel_label(c).split(' ')[0]} at T1–T5"
            if c != "V_mm"
            else f"V at the end of the record ({V_TIME_S:g} s)"
        )
        ax.legend()
        axes.append(ax)
    return axes


def chi2_contour(
    ax, cmap: Mapping, optimum: Mapping[str, float], reference: Mapping[str, tuple] | None = None
):
    """Contours of chi-square over the map's two parameters (log axes for geometric grids), the
    grid points and the optimum."""
    x = np.asarray(cmap["x"], float)
    y = np.asarray(cmap["y"], float)
    z = np.asarray(cmap["chisqr"], float)  # z[i, j] at x[i], y[j]
    zz = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    positive = zz[np.isfinite(zz)]
    if positive.size and positive.max() / positive.min() > 20:
        levels = np.geomspace(positive.min(), positive.max(), 14)
        norm = LogNorm(positive.min(), positive.max())
    else:
        levels, norm = 14, None
    cs = ax.contourf(x, y, zz.T, levels=levels, norm=norm, cmap="viridis_r")
    cs.vlab_levels = levels
    ax.contour(x, y, zz.T, levels=levels, colors="k", linewidths=0.3, alpha=0.5)
    xx, yy = np.meshgrid(x, y, indexing="ij")
    ax.plot(xx.ravel(), yy.ravel(), ".", color="w", ms=2.5, label="grid points (forward solves)")
    xp, yp = cmap["x_path"], cmap["y_path"]
    if xp in optimum and yp in optimum:
        ax.plot(
            optimum[xp],
            optimum[yp],
            marker="*",
            color="r",
            ms=13,
            mec="k",
            mew=0.6,
            ls="none",
            label=f"optimum ({optimum[xp]:.4g}, {optimum[yp]:.4g})",
        )
    for name, (px, py) in (reference or {}).items():
        if x.min() <= px <= x.max() and y.min() <= py <= y.max():
            ax.plot(px, py, marker="D", color="orange", ms=6, mec="k", mew=0.5, ls="none", label=name)
    from matplotlib.ticker import NullFormatter

    for vals, scale, ticks in ((x, ax.set_xscale, ax.set_xticks), (y, ax.set_yscale, ax.set_yticks)):
        if vals.min() > 0 and vals.max() / vals.min() > 3:
            scale("log")
        ticks(vals, [f"{v:.3g}" for v in vals])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(axis_label(xp))
    ax.set_ylabel(axis_label(yp))
    ax.legend(loc="upper right", fontsize=6.5)
    return cs


def axis_label(path: str) -> str:
    """``disc.E_MPa`` -> ``disc.E_MPa (MPa)`` and so on, for parameter paths and table columns
    (``P1_kPa`` -> ``P1_kPa (kPa)``)."""
    units = {
        "MPa": "MPa",
        "kPa": "kPa",
        "Pa": "Pa",
        "mm4_Ns": "mm^4/(N s)",
        "mm": "mm",
        "s": "s",
        "N": "N",
        "Hz": "Hz",
    }
    leaf = path.rsplit(".", 1)[-1]
    for suffix, unit in units.items():
        if leaf.endswith("_" + suffix):
            return f"{path} ({unit})"
    return path


def series_at(t: np.ndarray, y: np.ndarray, times: Mapping[str, float]) -> dict[str, float]:
    return {k: float(np.interp(v, t, y)) for k, v in times.items() if t.size and v <= t[-1] + 1e-9}


def frame_values(df: pd.DataFrame, col: str, times: Mapping[str, float]) -> dict[str, float]:
    return series_at(df["t_s"].to_numpy(float), df[col].to_numpy(float), times)
