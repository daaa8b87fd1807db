"""The report of a ``vlab sweep`` folder: what was swept and how it ran, the runs with their varied
values and status, the results at the output times (one panel per trace column that varies
across the runs, against the first varied path) and the failed runs with their errors.

The pages read a :class:`~vlab.report.readers.SweepFolder` (:func:`read_sweep_folder`); the
panels are drawn by :func:`vlab.report.sweep_plots.sweep_panel`, as :func:`plot_sweep` draws
them.  A sweep may hold up to 10^5 runs and many output times: the runs and the failures pages
show a page-full each and say how many more there are and in which file; the result pages draw
at most :data:`MAX_TIME_PAGES` output times (the first, the last and evenly spaced ones) and
name the others.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vlab.report import layout as rp
from vlab.report.common_pages import metadata, mtime, now, versions_table
from vlab.report.readers import SweepFolder
from vlab.report.sweep_plots import MAX_VALUE_TICKS, sweep_panel

MAX_TIME_PAGES = 6  # output times drawn (each on one page, or more if it has > 6 panels)
PANELS_PER_PAGE = 6
LEGEND_COLUMNS = 6
SAME = 1e-8  # a column varying less than this, relative to its size, is the same in every run
MAX_PARAMETER_ROWS = 8  # varied parameters listed on the summary page
MAX_TABLE_ROWS = 200  # rows of a runs table laid out (a page holds fewer)
ROW_STYLE = rp.TableStyle(fontsize=7.0, line_in=0.135, pad_in=0.04)
VIRTUAL = (
    "These traces are model outputs of vlab's finite-element solver (virtual experiments, one per "
    "run), not measurements."
)
CENTRE = "centre (all at reference)"
VARIED = "varied path"  # the grouping column of a one-at-a-time sweep's panels


def sweep_pages(res: SweepFolder) -> tuple[list[Callable], dict]:
    """The pages (and the PDF's metadata) of a sweep folder read by
    :func:`vlab.report.readers.read_sweep_folder`."""
    sw = res.sweep
    plan = result_plan(res)
    pages: list[Callable] = [lambda: summary_page(res, plan), lambda: runs_page(res)]
    for t, cols, _ in plan.drawn:
        for i in range(0, len(cols), PANELS_PER_PAGE):
            pages.append(lambda t=t, i=i: result_page(res, plan, t, i))
    if len(res.failures):
        pages.append(lambda: failures_page(res))
    kind = (res.record.get("base_config") or {}).get("kind", "?")
    meta = metadata(
        f"vlab sweep report: {res.folder.name}",
        f"{sw.get('mode', '?')} sweep of {', '.join(res.paths)} on {sw.get('base', '?')}",
        str(res.record.get("base_config_hash", "unknown")),
        f"sweep; {sw.get('mode', '?')}; {kind}; virtual experiments",
    )
    return pages, meta


# ---------------------------------------------------------------------------------- what to draw


def select_times(times: Sequence[float], k: int = MAX_TIME_PAGES) -> list[float]:
    """At most ``k`` of ``times`` (sorted): all of them, or the first, the last and evenly spaced."""
    times = sorted(times)
    if len(times) <= k:
        return list(times)
    return [times[i] for i in np.unique(np.round(np.linspace(0, len(times) - 1, k)).astype(int))]


@dataclass(frozen=True)
class ResultPlan:
    """The output times of the result pages: ``drawn`` (each with the trace columns that vary
    across the runs there, and those that do not), the times ``left_out`` of the selection,
    the times at which nothing varies (``flat``) and those that only one run holds (``single``:
    runs without common output times, ``output.times_s`` not given)."""

    drawn: list[tuple[float, list[str], list[str]]]
    left_out: list[float]
    flat: list[float]
    single: list[float]

    def notes(self, table_name: str) -> list[str]:
        """What the result pages leave out, one sentence each."""
        out = []
        if self.left_out:
            out.append(
                f"Output times not drawn: {_times_text(self.left_out)} ({table_name} holds every time)."
            )
        if self.flat:
            out.append(f"No trace column varies across the runs at {_times_text(self.flat)}.")
        if self.single:
            out.append(
                f"{len(self.single)} output times are held by one run each, so there is nothing to compare "
                "there (the runs' own output times differ: give output.times_s in the sweep file)."
            )
        return out


def result_plan(res: SweepFolder) -> ResultPlan:
    """Which output times the result pages draw, and with which panels (:class:`ResultPlan`).

    A column varies at a time if its spread over the runs there exceeds :data:`SAME` of its size
    (the solver's rounding differs from run to run).  Vectorised over the times: a sweep without
    ``output.times_s`` may hold millions of them, most of one run each."""
    table, cols = res.table, res.trace_columns
    if table.empty:
        return ResultPlan([], [], [], [])
    by_t = table.groupby("t_s", sort=True)
    runs = by_t["run_id"].nunique()
    if cols:
        spread = by_t[cols].max() - by_t[cols].min()
        varies = spread > SAME * table[cols].abs().groupby(table["t_s"]).max()
    else:
        varies = pd.DataFrame(index=runs.index)
    shared = runs.index[runs.to_numpy() >= 2]
    some = varies.loc[shared].any(axis=1).to_numpy(bool)
    times = [float(t) for t in shared[some]]
    drawn = set(select_times(times))
    return ResultPlan(
        [
            (t, [c for c in cols if varies.at[t, c]], [c for c in cols if not varies.at[t, c]])
            for t in sorted(drawn)
        ],
        [t for t in times if t not in drawn],
        [float(t) for t in shared[~some]],
        [float(t) for t in runs.index[runs.to_numpy() < 2]],
    )


def how_drawn(res: SweepFolder) -> tuple[str | None, bool, str]:
    """(the grouping column, lines or markers alone, the sentence that says so)."""
    mode, paths = res.sweep.get("mode"), res.paths
    x = paths[0]
    if mode == "factorial" and len(paths) <= 2:
        if len(paths) == 1:
            return None, True, f"x = {x}; one line through the runs."
        return paths[1], True, f"x = {x}; one line per value of {paths[1]}."
    if mode == "one_at_a_time" and len(paths) == 1:
        return None, True, f"x = {x}; one line through the runs."
    if mode == "factorial":
        return (
            paths[1],
            False,
            f"x = {x}; markers per value of {paths[1]}, no lines: with {len(paths)} varied paths the "
            f"runs at one x differ also in {', '.join(paths[2:])}, so a line would join unlike runs.",
        )
    if mode == "one_at_a_time":
        return (
            VARIED,
            False,
            f"x = {x}; markers by the path that each run moves off its reference, no lines: the other "
            "paths' runs stand at the reference of x.",
        )
    return None, False, f"x = {x}; markers alone, no lines: random samples have no order to join."


def _logx(values: pd.Series) -> bool:
    """A log x axis for positive numbers spanning a factor of 4 or more: ticked at the values
    when there are few (a grid), else only over two decades or more (decade ticks)."""
    x = pd.to_numeric(values, errors="coerce").to_numpy(float)
    if not (x.size and np.isfinite(x).all() and x.min() > 0):
        return False
    few = np.unique(x).size <= MAX_VALUE_TICKS
    return bool(x.max() / x.min() >= (4 if few else 100))


def _with_varied(res: SweepFolder, at: pd.DataFrame) -> pd.DataFrame:
    """``at`` with the column :data:`VARIED`: the path a one-at-a-time run moves off its reference."""
    refs = {p: spec.get("reference") for p, spec in res.sweep["parameters"].items()}

    moved = np.full(len(at), CENTRE, dtype=object)
    for p in reversed(res.paths):  # the first path off its reference names the run
        moved[(at[p] != refs[p]).to_numpy(bool)] = p
    return at.assign(**{VARIED: moved})


# ---------------------------------------------------------------------------------- pages


def _subtitle(res: SweepFolder) -> str:
    sw = res.sweep
    kind = (res.record.get("base_config") or {}).get("kind", "?")
    base = Path(str(sw.get("base", "?"))).name
    return (
        f"{sw.get('mode', '?')} sweep {res.folder.name} on {base} ({kind}): model outputs of virtual "
        "experiments, not measurements"
    )


def _times_text(times: Sequence[float], limit: int = 40) -> str:
    times = sorted(times)
    if len(times) <= limit:
        return ", ".join(f"{t:g}" for t in times) + " s"
    return f"{len(times)} times from {times[0]:g} to {times[-1]:g} s"


def _short(text: str, n: int = 400) -> str:
    return text if len(text) <= n else text[: n - 1] + "…"


def _parameter_rows(res: SweepFolder) -> list[list[str]]:
    rows = []
    for path, spec in res.sweep["parameters"].items():
        if "distribution" in spec:
            args = ", ".join(f"{k} = {rp.fmt(v, 6)}" for k, v in spec.items() if k != "distribution")
            rows.append([path, rp.wrap(f"{spec['distribution']}: {args}", 70), "—"])
        else:
            values = _short(", ".join(rp.fmt(v, 6) for v in spec.get("values", [])), 280)
            rows.append([path, rp.wrap(values, 70), rp.fmt(spec.get("reference"), 6)])
    return rows


def summary_page(res: SweepFolder, plan: ResultPlan | None = None):
    rec, sw = res.record, res.sweep
    c = rec.get("counts") or {}
    plan = plan or result_plan(res)
    fig = rp.new_page("Summary: parameter sweep", _subtitle(res))
    y = rp.note(fig, rp.MARGIN_L, rp.CONTENT_TOP, VIRTUAL, width=110, fontsize=9, weight="bold")
    rows = _parameter_rows(res)
    more = len(rows) - MAX_PARAMETER_ROWS
    y = rp.draw_table(
        fig,
        (rp.MARGIN_L, y - 0.015, 0.62),
        ["varied path", "values / distribution", "reference"],
        rows[:MAX_PARAMETER_ROWS] if more > 0 else rows,
        title="Varied parameters",
        col_widths=[26, 72, 12],
    )
    if more > 0:
        y = rp.note(fig, rp.MARGIN_L, y - 0.005, f"… and {more} more varied paths (sweep.json lists them)")
    mode = sw.get("mode")
    rnd = sw.get("random") or {}
    times = (sw.get("output") or {}).get("times_s")
    n_times = res.table["t_s"].nunique() if len(res.table) else 0
    ok, failed = res.table["run_id"].nunique(), len(res.failures)
    not_run = (c.get("planned") or 0) - ok - failed
    walls = rec.get("run_wall_s") or {}
    ex = rec.get("executor") or {}
    drawn = " ".join(
        [
            f"t = {_times_text([t for t, _, _ in plan.drawn])}." if plan.drawn else "none.",
            *plan.notes(res.table_name),
        ]
    )
    items = [
        ("sweep file", sw.get("source")),
        ("description", _short(str(sw.get("description") or "—"))),
        ("base scene (kind)", f"{sw.get('base')} ({(rec.get('base_config') or {}).get('kind', '?')})"),
        ("mode", f"random: n = {rnd.get('n')}, seed = {rnd.get('seed')}" if mode == "random" else mode),
        ("fixed settings", _short("; ".join(sw.get("fixed") or [])) or "none"),
        (
            "output times",
            _times_text(times)
            if times
            else f"not given: every output time of each run ({n_times} distinct times in the table)",
        ),
        ("status", rec.get("status")),
        (
            "runs",
            f"{c.get('planned', '?')} planned: {ok} succeeded, {failed} failed"
            + (f", {not_run} not run (the sweep was interrupted)" if not_run > 0 else ""),
        ),
        (
            "last invocation",
            f"{c.get('executed', 0)} executed ({c.get('succeeded', 0)} succeeded, {c.get('failed', 0)} "
            f"failed); {c.get('already_done', 0)} already done before, {c.get('retried_failures', 0)} "
            f"earlier failures retried, {c.get('skipped_failures', 0)} skipped",
        ),
        (
            "executor",
            ", ".join([str(ex.get("kind", "?")), *(f"{k} = {v}" for k, v in ex.items() if k != "kind")]),
        ),
        (
            "wall time",
            f"{rp.fmt(rec.get('wall_s'), 3)} s (running the runs {rp.fmt(rec.get('execution_wall_s'), 3)} s; "
            f"per run {rp.fmt(walls.get('mean'), 3)} s on average, {rp.fmt(walls.get('total'), 3)} s in all)",
        ),
        ("throughput", f"{rp.fmt(rec.get('throughput_runs_per_min'), 3)} runs/min"),
        ("base configuration hash, seed", f"{rec.get('base_config_hash', '—')}, {rp.fmt(rec.get('seed'))}"),
        ("command", _short(" ".join(map(str, rec.get("command", []))))),
        (
            "tables",
            f"{res.table_name} ({len(res.table)} rows: {ok} runs, {n_times} distinct output times), "
            f"failures.csv ({failed} rows), parts/ (one record per finished run)",
        ),
        ("result pages", drawn),
        ("sweep written, report built", f"{mtime(res.folder / 'sweep.json')}, {now()}"),
    ]
    rp.kv_table(fig, (rp.MARGIN_L, y - 0.025, 0.62), items, title="What was swept", width_chars=88)
    versions_table(fig, (0.70, rp.CONTENT_TOP, 0.275), rec.get("versions", {}), rec.get("platform", ""))
    return fig


def _runs(res: SweepFolder) -> pd.DataFrame:
    """One row per run in the folder: run_id, the varied values, status, error (sorted by value)."""
    ok = res.table.drop_duplicates("run_id")[["run_id", *res.paths]].assign(status="ok", error="")
    failed = res.failures[["run_id", *res.paths, "error"]].assign(status="failed")
    runs = pd.concat([ok, failed], ignore_index=True) if len(failed) else ok
    try:
        return runs.sort_values([*res.paths, "run_id"], kind="mergesort", ignore_index=True)
    except TypeError:  # values of mixed types: by run_id
        return runs.sort_values("run_id", kind="mergesort", ignore_index=True)


def _fit(rows: list[list[str]], room: float, style: rp.TableStyle = ROW_STYLE) -> int:
    """How many of ``rows`` (after a header row) fit in ``room`` (figure fraction of height)."""
    height = style.line_in + style.pad_in + 0.25  # the header and the table's title, inches
    for n, row in enumerate(rows):
        height += max(len(str(c).split("\n")) for c in row) * style.line_in + style.pad_in
        if height > room * rp.PAGE_SIZE_IN[1]:
            return n
    return len(rows)


def _run_table_page(res: SweepFolder, title: str, runs: pd.DataFrame, status: bool, more: str):
    fig = rp.new_page(title, _subtitle(res))
    err_width = max(30, 120 - 14 * len(res.paths))
    header = ["run_id", *res.paths, "status" if status else "error"]
    cells = []
    for _, r in runs.head(MAX_TABLE_ROWS).iterrows():  # more than a page holds
        last = (
            ("ok" if r["status"] == "ok" else rp.wrap(f"failed: {r['error']}", err_width))
            if status
            else rp.wrap(str(r["error"]), err_width)
        )
        cells.append([r["run_id"], *(rp.fmt(r[p], 6) for p in res.paths), last])
    n, total = _fit(cells, rp.CONTENT_TOP - rp.CONTENT_BOTTOM - 0.05), len(runs)
    chars = [
        max(len(line) for cell in col for line in str(cell).split("\n")) + 3
        for col in zip(header, *cells[:n])
    ]
    width = min(rp.MARGIN_R - rp.MARGIN_L, sum(chars) * rp.CHAR_IN / rp.PAGE_SIZE_IN[0])
    y = rp.draw_table(
        fig,
        (rp.MARGIN_L, rp.CONTENT_TOP, width),
        header,
        cells[:n],
        title=f"{total} {'' if status else 'failed '}run{'s' if total != 1 else ''}"
        + (f" (the first {n} shown)" if n < total else ""),
        col_widths=chars,
        style=ROW_STYLE,
    )
    if n < total:
        rp.note(fig, rp.MARGIN_L, y - 0.01, f"… and {total - n} more {more}", width=160)
    return fig


def runs_page(res: SweepFolder):
    return _run_table_page(
        res,
        "Runs: varied values and status",
        _runs(res),
        True,
        f"runs, not shown: {res.table_name} lists the succeeded ones (one row per output time), "
        "failures.csv the failed ones with their errors",
    )


def failures_page(res: SweepFolder):
    runs = _runs(res)
    return _run_table_page(
        res,
        "Failed runs",
        runs[runs["status"] == "failed"],
        False,
        "failed runs, not shown: failures.csv lists them all with their errors",
    )


def result_page(res: SweepFolder, plan: ResultPlan, t: float, first: int = 0):
    """The panels of the trace columns ``first`` .. ``first + 5`` that vary across the runs at
    the output time ``t`` (one of ``plan.drawn``)."""
    varying, constant = next((v, c) for tt, v, c in plan.drawn if tt == t)
    cols = varying[first : first + PANELS_PER_PAGE]
    pages = math.ceil(len(varying) / PANELS_PER_PAGE)
    part = f" ({first // PANELS_PER_PAGE + 1} of {pages})" if pages > 1 else ""
    fig = rp.new_page(f"Results at t = {t:g} s{part}", _subtitle(res))
    at = res.table[res.table["t_s"] == t]
    group, lines, sentence = how_drawn(res)
    if group == VARIED:
        at = _with_varied(res, at)
    x = res.paths[0]
    logx = _logx(at[x])
    nrow, ncol = (1, max(2, len(cols))) if len(cols) <= 3 else (2, 3)  # one panel: half the width
    gs = fig.add_gridspec(
        nrow,
        ncol,
        left=rp.MARGIN_L + 0.035,
        right=rp.MARGIN_R - 0.01,
        bottom=0.30,
        top=0.84,
        wspace=0.3,
        hspace=0.45,
    )
    axes = []
    for k, c in enumerate(cols):
        ax = fig.add_subplot(gs[k // ncol, k % ncol])
        sweep_panel(
            ax,
            at,
            x,
            c,
            t_s=t,
            group=group,
            lines=lines,
            logx=logx,
            legend=False,
            markersize=3 if len(at) > 100 else None,
        )
        ax.set_xlabel(rp.axis_label(x))
        ax.set_ylabel(rp.axis_label(c))
        ax.set_title(f"{c} at t = {t:g} s")
        axes.append(ax)
    y = 0.225
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:  # one legend for the page's panels, below them
        ncol = min(len(handles), LEGEND_COLUMNS)
        fig.legend(
            handles, labels, loc="upper left", bbox_to_anchor=(rp.MARGIN_L, y), ncol=ncol, frameon=False
        )
        y -= math.ceil(len(handles) / ncol) * 0.024 + 0.012
    text = [f"{at['run_id'].nunique()} runs at t = {t:g} s. {sentence}"]
    if constant:
        values = ", ".join(f"{c} = {rp.fmt(float(at[c].iloc[0]), 6)}" for c in constant)
        same = f"to 1 part in 10^{round(-math.log10(SAME))}"
        text.append(f"The same in every run at this time ({same}; not drawn): {values}.")
    text += plan.notes(res.table_name)
    for line in text:
        y = rp.note(fig, rp.MARGIN_L, y, line, width=175)
    return fig


__all__ = [
    "MAX_TIME_PAGES",
    "PANELS_PER_PAGE",
    "ResultPlan",
    "failures_page",
    "how_drawn",
    "result_page",
    "result_plan",
    "runs_page",
    "select_times",
    "summary_page",
    "sweep_pages",
]
