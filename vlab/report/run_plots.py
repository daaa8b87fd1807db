"""One figure of a run's traces: what ``vlab run --plot`` writes as ``traces.png`` and
:meth:`vlab.api.Result.plot` returns.

* The rig: the pore pressures P1-P4 (left axis, kPa) and the indenter travel V (right axis, mm)
  against time, the comparison times T1-T5 marked; the measured (noisy) channels, when given,
  as thin lines behind the traces.
* A verification scene: each trace in its own panel with the analytical solution dashed.
* Any other kind: each trace in its own panel.

A plain :class:`matplotlib.figure.Figure` on an Agg canvas (no pyplot, no window); a notebook
shows it as the cell's value.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from vlab.rig import COMPARISON_TIMES, V_TIME_S
from vlab.rig.instruments import INSTRUMENTS

ANALYTIC_KINDS = ("confined_compression", "unconfined_compression")


def _columns(table) -> dict[str, np.ndarray]:
    return {str(c): np.asarray(table[c], float) for c in table}


def _rig(fig: Figure, tr: dict, measured: dict | None, title: str) -> None:
    ax = fig.add_subplot(1, 1, 1)
    ax2 = ax.twinx()
    t = tr["t_s"]
    for ins in INSTRUMENTS.values():
        if ins.column not in tr:
            continue
        target = ax2 if ins.quantity == "indenter_travel" else ax
        if measured is not None and ins.column in measured:
            target.plot(measured["t_s"], measured[ins.column], color=ins.colour, lw=0.4, alpha=0.35)
        target.plot(t, tr[ins.column], color=ins.colour, lw=1.5, label=ins.column)
    for name, ti in COMPARISON_TIMES.items():
        if ti <= t[-1]:
            ax.axvline(ti, color="0.7", lw=0.7, ls=":")
            ax.text(ti, 1.0, name, transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=8)
    if V_TIME_S <= t[-1]:
        ax.axvline(V_TIME_S, color="0.7", lw=0.7, ls=":")
    ax.set_xlabel("t (s), from the start of the main load")
    ax.set_ylabel("pore pressure P1-P4 (kPa)")
    ax2.set_ylabel("indenter travel V (mm)")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    handles, labels = lines[0] + lines2[0], lines[1] + lines2[1]
    if measured is not None:  # one legend entry for the faint noisy lines: what they are
        handles += ax.plot([], [], color="0.5", lw=0.6, alpha=0.6)
        labels.append("virtual acquisition (synthetic noise)")
    ax.legend(handles, labels, loc="center right", fontsize=8)
    ax.set_title(title, fontsize=10, pad=14)


def _panels(fig: Figure, tr: dict, ref, title: str) -> None:
    names = [c for c in tr if c != "t_s"]
    t = tr["t_s"]
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    for ax, c in zip(axes, names):
        ax.plot(t, tr[c], lw=1.5, label="vlab")
        a = getattr(ref, c, None) if ref is not None else None
        if a is not None:
            ax.plot(t, np.broadcast_to(np.asarray(a, float), t.shape), "k--", lw=1.0, label="analytical")
            ax.legend(fontsize=8)
        ax.set_ylabel(c, fontsize=8)
        if t[0] > 0 and t[-1] / t[0] > 100:
            ax.set_xscale("log")
    axes[-1].set_xlabel("t (s)")
    axes[0].set_title(title, fontsize=10)


def plot_run(cfg: dict, traces, measured=None, title: str = "") -> Figure:
    """A figure of a run's traces (module docstring).

    Parameters
    ----------
    cfg : dict
        The resolved scene configuration (its ``kind`` chooses the layout).
    traces : mapping of str to array-like
        The run's traces (a :class:`~vlab.io.table.Table` or a :class:`pandas.DataFrame`).
    measured : mapping of str to array-like, optional
        The rig's acquisition (drawn thin behind the traces).
    title : str
        The figure's title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    tr = _columns(traces)
    if cfg["kind"] == "indentation_rig":
        fig = Figure(figsize=(8.0, 4.5), layout="constrained")
        FigureCanvasAgg(fig)
        _rig(fig, tr, None if measured is None else _columns(measured), title)
        return fig
    ref = None
    if cfg["kind"] in ANALYTIC_KINDS:
        from vlab.scenes.verification import analytic_reference

        ref = analytic_reference(cfg, tr["t_s"])
    n = max(1, len(tr) - 1)
    fig = Figure(figsize=(7.0, 1.2 + 1.8 * n), layout="constrained")
    FigureCanvasAgg(fig)
    _panels(fig, tr, ref, title)
    return fig
