"""What a run showed, in a few lines of text: what ``vlab run`` prints and
:meth:`vlab.api.Result.summary` returns.

* The rig: P1-P4 at the comparison times T1-T5 and V at 12 s (a small table; the values are the
  traces interpolated linearly at those times, as the study compares them), then the preload
  equilibrium and the solver's cost on one line each.
* The verification scenes: each trace's final value beside the analytical solution's, and the
  largest error over the whole history relative to the equilibrium scale
  (:func:`vlab.scenes.verification.analytic_errors`).
* Any other kind: the final values and the solver's cost.

Nothing here imports pandas: the run's light tables are read directly.
"""

from __future__ import annotations

import numpy as np

from vlab.rig import COMPARISON_TIMES, V_TIME_S
from vlab.scenes import RunResult

ANALYTIC_KINDS = ("confined_compression", "unconfined_compression")


def key_values(traces) -> dict[str, dict[str, float]]:
    """The rig's numbers the summary shows: ``{"T1": {"t_s", "P1_kPa", ...}, ..., "V": {"t_s",
    "V_mm"}}``, the traces interpolated at T1-T5 (those inside the record) and V at 12 s (or at
    the record's end, if it is shorter)."""
    t = np.asarray(traces["t_s"], float)
    gauges = [c for c in traces if c.endswith("_kPa")]
    out: dict[str, dict[str, float]] = {}
    for name, ti in COMPARISON_TIMES.items():
        if ti <= t[-1]:
            out[name] = {"t_s": ti, **{c: float(np.interp(ti, t, traces[c])) for c in gauges}}
    tv = min(V_TIME_S, float(t[-1]))
    out["V"] = {"t_s": tv, "V_mm": float(np.interp(tv, t, traces["V_mm"]))}
    return out


def _cost(result: RunResult) -> str:
    s = result.stats
    return (
        f"solver: {s.steps} steps, {s.newton_iterations} Newton iterations, {s.factorizations} "
        f"factorisations, {s.wall_s:.3f} s"
    )


def _rig(result: RunResult) -> list[str]:
    kv = key_values(result.table())
    gauges = [c for c in result.table().columns if c.endswith("_kPa")]
    head = f"{'':10s}" + "".join(f"{c.removesuffix('_kPa') + ' kPa':>10s}" for c in gauges)
    lines = [head]
    for name, row in kv.items():
        if name == "V":
            continue
        lines.append(f"{name} {row['t_s']:5.2f} s" + "".join(f"{row[c]:10.4f}" for c in gauges))
    v = kv["V"]
    lines.append(f"V at {v['t_s']:g} s = {v['V_mm']:.5f} mm (indenter travel since the preload)")
    pre = result.preload or {}
    if pre:
        lines.append(
            f"preload equilibrium: F = {pre['F_N']:.4g} N, indenter w = {pre['w_mm']:.5g} mm, "
            f"contact radius = {pre['contact_radius_mm']:.4g} mm"
        )
    lines.append(_cost(result))
    return lines


def _verification(cfg: dict, result: RunResult) -> list[str]:
    from vlab.scenes.verification import analytic_errors, analytic_reference

    tr = result.table()
    t = np.asarray(tr["t_s"], float)
    ref = analytic_reference(cfg, t[-1:])
    errors = analytic_errors(cfg, tr)
    lines = [f"{'trace':16s}{'final':>14s}{'analytic':>14s}{'max error':>12s}  (t = {t[-1]:g} s)"]
    for c in tr.columns[1:]:
        a = getattr(ref, c, None)
        a_s = f"{float(np.atleast_1d(a)[-1]):14.6g}" if a is not None else f"{'-':>14s}"
        e_s = f"{100 * errors[c]:11.3g}%" if c in errors else f"{'-':>12s}"
        lines.append(f"{c:16s}{float(tr[c][-1]):14.6g}{a_s}{e_s}")
    lines.append("(max error: over the whole history, relative to the equilibrium value)")
    lines.append(_cost(result))
    return lines


def _other(result: RunResult) -> list[str]:
    tr = result.table()
    t = tr["t_s"]
    cols = [c for c in tr.columns if c != "t_s" and tr[c].dtype.kind == "f"]
    lines = [f"final values at t = {float(t[-1]):g} s:"]
    lines += [f"  {c:20s} {float(tr[c][-1]):.6g}" for c in cols]
    lines.append(_cost(result))
    return lines


def summary_lines(cfg: dict, result: RunResult) -> list[str]:
    """The summary of a run of the resolved scene ``cfg`` (module docstring), line by line."""
    if cfg["kind"] == "indentation_rig":
        return _rig(result)
    if cfg["kind"] in ANALYTIC_KINDS:
        return _verification(cfg, result)
    return _other(result)


def summary(cfg: dict, result: RunResult) -> str:
    """The summary of a run as text (ends with a newline)."""
    return "\n".join(summary_lines(cfg, result)) + "\n"
