"""The methods that solve a :class:`~.problem.Calibration`.

* :func:`fit` -- method ``full``: Levenberg--Marquardt from one or more spread starting points
  (multi-start), with the residuals' Jacobian from the trace sensitivities: vlab's
  (:mod:`.levenberg`) approaches on the start's steps to within three standard errors, takes
  the Gauss--Newton step from there onto the scene's own steps and approaches on those to within
  one, and lmfit's ``leastsq`` takes the last step and gives the result; where the
  Gauss--Newton step left there is above a tenth of a standard error, vlab polishes and lmfit
  runs again (twice at most; a result still short of that says so in its message);
  optionally profile-likelihood confidence intervals (lmfit's definition, each end found by
  Gauss--Newton on the profile, one solve per point: :mod:`.profile`) and a chi-square map over
  the two main parameters, which shows how identifiable they are; the starts, the interval ends
  and the map's points are independent and run on a process pool
  (:func:`vlab.workflows.pool.pmap`, one problem rebuilt per task from
  :attr:`Calibration.spec <.problem.Calibration.spec>`); a single start's first approach runs
  in a worker while this process loads lmfit (0.4-1.8 s of imports, most of them scipy.stats);
* :func:`.two_point.two_point` -- the documents' procedure (001 §3.2, 000 §4.2.2): one modulus
  and one permeability adjusted until V(12 s) and P1(T2) equal the measured values exactly.

Either gives a :class:`CalibrationResult`: values, standard errors, correlations, chi-square,
reduced chi-square, AIC and BIC, the number of forward solves and the wall time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from vlab.core import progress
from vlab.io.config import display_path
from vlab.rig.measurements import Measurement
from vlab.workflows.calibration import levenberg
from vlab.workflows.calibration.problem import Calibration
from vlab.workflows.calibration.profile import CI_PROBABILITY, profile_bound
from vlab.workflows.calibration.statistics import information_criteria
from vlab.workflows.calibration.varied import Varied, fit_bounds, fit_scale, ln_steps, scene_values
from vlab.workflows.pool import default_workers, pmap, process_pool

# A fit approaches the optimum on the start's steps to within levenberg.START_SE standard errors
# (vlab.workflows.calibration.levenberg: the Gauss--Newton step against the standard errors, or
# MINPACK's ftol and xtol at the *_TOL) and takes the undamped Gauss--Newton step from there; the
# point it reaches is solved on its own (the scene's) steps, which stay frozen for the rest of
# the fit, so the approach's last trial is the first solve on the result's steps (a re-frozen
# approach to one standard error solved its end point twice).  vlab approaches on those steps to
# within APPROACH_SE (usually no further trial), then runs lmfit's leastsq from there, whose
# result (values, errors, correlations) is the one reported.  At RESULT_TOL lmfit stops on
# chi-square's relative change, after one trial point from within a standard error; where the
# Gauss--Newton step left there is above FIT_SE (the trial's solve has the Jacobian), vlab polishes
# to FIT_SE and lmfit runs again from there, MAX_POLISHES times at most (then the message says so).
FIT_TOL = 1e-6  # relative changes far below a standard error (~1e-3); lmfit's alone when the
# steps are not frozen
APPROACH_TOL = 1e-4
APPROACH_SE, FIT_SE = 1.0, 0.1
RESULT_TOL = 1e-4
MAX_POLISHES = 2


@dataclass(frozen=True)
class StartResult:
    """One start of a multi-start fit: where it began and ended; ``nfev`` its forward solves
    (lmfit's evaluations that the forward model's cache answered are not counted)."""

    initial: dict[str, float]
    values: dict[str, float]
    chisqr: float
    nfev: int


@dataclass(frozen=True)
class CalibrationResult:
    """Everything a calibration found (values in the scene's units, not lmfit's log scale)."""

    method: str
    scene: str
    measured: str
    varied: tuple[Varied, ...]
    values: dict[str, float]
    stderr: dict[str, float | None]
    correlation: dict[str, dict[str, float]]
    chisqr: float
    redchi: float
    aic: float
    bic: float
    n_data: int
    n_solves: int
    wall_s: float
    success: bool
    message: str
    starts: tuple[StartResult, ...] = ()
    starts_agree: bool | None = None
    ci: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    chi2_map: dict | None = None
    targets: dict[str, float] = field(default_factory=dict)
    fitted: pd.DataFrame | None = None
    stderr_robust: dict[str, float] = field(default_factory=dict)
    offsets: dict[str, float] = field(default_factory=dict)
    fitted_solve: dict | None = None  # the fitted traces' solve: its resolved config and statistics
    measured_synthetic: bool = False  # the measured files say they were made by a model

    def as_dict(self) -> dict:
        return {
            "method": self.method,
            "scene": self.scene,
            "measured": self.measured,
            "varied": [
                {"path": v.path, "initial": v.initial, "lower": v.lower, "upper": v.upper, "log_scale": v.log}
                for v in self.varied
            ],
            "values": self.values,
            "stderr": self.stderr,
            "correlation": self.correlation,
            "chisqr": self.chisqr,
            "redchi": self.redchi,
            "aic": self.aic,
            "bic": self.bic,
            "n_data": self.n_data,
            "forward_solves": self.n_solves,
            "wall_s": self.wall_s,
            "s_per_solve": self.wall_s / max(self.n_solves, 1),
            "success": self.success,
            "message": self.message,
            "multistart": {"starts": [s.__dict__ for s in self.starts], "all_agree": self.starts_agree},
            "confidence_intervals": self.ci,
            "chi2_map": self.chi2_map,
            "targets": self.targets,
            "stderr_robust": self.stderr_robust,
            "offsets": self.offsets,
            "fitted_solve": self.fitted_solve,
            "measured_synthetic": self.measured_synthetic,
        }


def fit(
    cal: Calibration, starts: int = 1, ci: bool = False, chi2_map: int = 0, workers: int | None = None
) -> CalibrationResult:
    """Weighted least squares (method ``full``) from ``starts`` initial guesses.

    Independent work -- the starts, the profile of each parameter, the chi-square
    map -- runs on ``workers`` processes (default: up to the machine's cores)."""
    t0 = time.perf_counter()
    workers = default_workers(workers)
    guesses = spread_starts(cal.varied, starts)
    # the starts take about equally long: one process each (up to twice the workers) finishes
    # them together, where rounds of ``workers`` leave cores idle (3 starts on 2 cores: 1.5
    # start-times instead of 2)
    start_workers = len(guesses) if 1 < workers and len(guesses) <= 2 * workers else workers
    with progress.stage(f"calibration: least-squares fit from {len(guesses)} start(s)"):
        if len(guesses) == 1 and workers > 1 and cal.forward.frozen:
            with process_pool(1) as pool:  # the first approach in a worker, lmfit loading here
                future = pool.submit(_task_approach, (cal.spec, guesses[0]))
                import lmfit  # noqa: F401  (0.4-1.8 s, most of it scipy.stats: overlaps the approach)

                approached = future.result()
            outs = [_task_fit((cal.spec, guesses[0]), approached)]
        else:
            # loaded here once, before the workers fork, instead of once in each (0.4-0.55 s of
            # CPU each); the shipped study back to back, 5 pairs: median 31.6 s against 32.6 s
            import lmfit  # noqa: F401

            outs = pmap(_task_fit, [(cal.spec, g) for g in guesses], start_workers)
    runs = [o[0] for o in outs]
    solves = sum(r.nfev for r in runs)
    best, res, steps, entry = min(outs, key=lambda o: o[0].chisqr)
    if steps != cal.forward.step_override:  # the best start's steps, frozen at its optimum
        cal.forward.step_override = steps
        cal.forward._cache.clear()
    cal.forward.seed(best.values, entry)  # its solve at the optimum (traces, Jacobian)
    agree = None
    if len(runs) > 1:
        agree = all(all(abs(math.log(r.values[p] / best.values[p])) < 0.01 for p in r.values) for r in runs)
    values = cal.values_of(res.params)  # the best start's own result carries the covariance
    intervals: dict = {}
    # the interval ends and the map's points are independent of each other: one pool for both,
    # the ends (several solves each) first, the map's single solves filling the cores' tails
    ends = (
        [(cal.spec, res, v.name, side) for v in cal.varied for side in (-1, 1)]
        if ci and res.errorbars
        else []
    )
    grid = _map_grid(cal, values, chi2_map) if chi2_map and len(cal.varied) >= 2 else None
    points = grid[2] if grid else []
    known = _known(cal, points)
    todo = [pt for i, pt in enumerate(points) if i not in known]
    jobs = [(profile_bound, e) for e in ends] + [(_task_chi2, (cal.spec, pt)) for pt in todo]
    what = [f"profile-likelihood intervals of {len(cal.varied)} parameter(s)"] if ends else []
    what += [f"the chi-square map on {chi2_map} x {chi2_map} points"] if grid else []
    outs = []
    if jobs:
        with progress.stage(f"calibration: {' and '.join(what)}"):
            outs = pmap(_task_of, jobs, workers)
    if ends:
        for i, v in enumerate(cal.varied):
            (lo, n_lo), (hi, n_hi) = outs[2 * i], outs[2 * i + 1]
            solves += n_lo + n_hi
            bad = next((b for b in (lo, hi) if isinstance(b, str)), None)
            best_z = res.params[v.name].value
            intervals[v.path] = bad or [
                (CI_PROBABILITY, v.from_param(lo)),
                (0.0, v.from_param(best_z)),
                (CI_PROBABILITY, v.from_param(hi)),
            ]
    stderr = {}
    for v in cal.varied:
        p = res.params[v.name]
        if p.stderr is None:
            stderr[v.path] = None
        else:  # delta method for the log scale
            stderr[v.path] = float(p.stderr * math.log(10) * values[v.path]) if v.log else float(p.stderr)
    corr = {
        v.path: {
            w.path: (
                1.0
                if v is w
                else float(res.params[v.name].correl.get(w.name, np.nan))
                if res.params[v.name].correl
                else float("nan")
            )
            for w in cal.varied
        }
        for v in cal.varied
    }
    cmap = None
    if grid:
        map_outs = _merged(len(points), known, outs[len(ends) :])
        cmap = _map_record(cal, grid, values, [o[0] for o in map_outs])
        solves += sum(o[1] for o in map_outs)
    robust = cal.robust_stderr(values)
    fitted = cal.forward.traces(values)
    aic, bic = information_criteria(res.chisqr, res.ndata, res.nvarys)
    return CalibrationResult(
        "full",
        display_path(cal.scene_path),
        _label(cal.measured, cal.rate_note),
        tuple(cal.varied),
        values,
        stderr,
        corr,
        float(res.chisqr),
        float(res.redchi),
        aic,
        bic,
        int(res.ndata),
        solves + cal.forward.n_solves,
        time.perf_counter() - t0,
        bool(res.success),
        str(res.message),
        tuple(runs),
        agree,
        intervals,
        cmap,
        {},
        fitted,
        robust,
        cal.offsets(values),
        cal.forward.solve_record(values),
        _synthetic(cal.measured),
    )


def _map_grid(cal: Calibration, center: dict[str, float], n: int, span: float = 2.0) -> tuple:
    """(x values, y values, points) of an n x n grid over the first two parameters, factors
    1/span..span of the optimum, x slowest."""
    a, b = cal.varied[0], cal.varied[1]
    va = center[a.path] * np.geomspace(1 / span, span, n)
    vb = center[b.path] * np.geomspace(1 / span, span, n)
    return va, vb, [{**center, a.path: float(x), b.path: float(y)} for x in va for y in vb]


def _map_record(cal: Calibration, grid: tuple, center: dict[str, float], chisqr: list[float]) -> dict:
    """The map's record from the grid (:func:`_map_grid`) and chi-square at its points."""
    a, b = cal.varied[0], cal.varied[1]
    va, vb, _ = grid
    return {
        "x_path": a.path,
        "y_path": b.path,
        "x": va.tolist(),
        "y": vb.tolist(),
        "chisqr": np.array(chisqr).reshape(va.size, vb.size).tolist(),
        "optimum": [center[a.path], center[b.path]],
    }


def chi2_map(
    cal: Calibration, center: dict[str, float], n: int, workers: int = 1, span: float = 2.0
) -> tuple[dict, int]:
    """chi-square on an n x n grid over the first two parameters, factors 1/span..span of
    the optimum; returns the map and the forward solves it took."""
    grid = _map_grid(cal, center, n, span)
    known = _known(cal, grid[2])
    outs = pmap(_task_chi2, [(cal.spec, pt) for i, pt in enumerate(grid[2]) if i not in known], workers)
    outs = _merged(len(grid[2]), known, outs)
    return _map_record(cal, grid, center, [o[0] for o in outs]), sum(o[1] for o in outs)


def _known(cal: Calibration, points: list[dict[str, float]]) -> dict[int, tuple[float, int]]:
    """The map's points solved here already (an odd map's centre, the optimum, after a fit):
    (chi-square, 0 solves) read from that solve."""
    return {i: (cal.chisqr(pt), 0) for i, pt in enumerate(points) if cal.forward.cached(pt) is not None}


def _merged(n: int, known: dict[int, tuple], outs: list) -> list:
    """The map's n (chi-square, solves) in order: the ``known`` ones, and ``outs`` (the others',
    in order) between them."""
    solved = iter(outs)
    return [known[i] if i in known else next(solved) for i in range(n)]


def spread_starts(varied: list[Varied], n: int) -> list[dict[str, float]]:
    """n initial guesses: the given one, then corners of a box of factor 2 around it (in the
    parameters' own scale), clipped to the bounds."""
    base = {v.path: v.initial for v in varied}
    out = [base]
    k = 1
    while len(out) < n:
        guess = {}
        for i, v in enumerate(varied):
            up = (k >> i) & 1
            f = 2.0 if up else 0.5
            guess[v.path] = float(np.clip(v.initial * f, v.lower, v.upper))
        out.append(guess)
        k += 1
        if k > 2 ** len(varied) + n:
            break
    return out[:n]


def _synthetic(m: Measurement) -> bool:
    """Whether the measured files say they are synthetic (any of the averaged repeats)."""
    return bool(m.meta.get("synthetic", False))


def _label(m: Measurement, note: str | None = None) -> str:
    """The measured file, or the files behind an average of repeats (with how its rate was
    matched to the model's, if it differs)."""
    if m.path is not None:
        text = display_path(m.path)
    else:
        text = " + ".join(display_path(s) for s in getattr(m, "sources", ())) or "(averaged repeats)"
    return f"{text} ({note})" if note else text


# ----------------------------------------------------------------------------- worker tasks
# Each rebuilds the problem from its spec (a forked or spawned worker shares no state).


def _approach(cal: Calibration, start: dict[str, float], tol: float, step_se: float) -> tuple[dict, dict]:
    """Levenberg--Marquardt (:func:`.levenberg.minimize`) of every parameter from ``start`` to
    within ``step_se`` standard errors of the optimum, on the forward model's current steps:
    (the values reached, how it stopped)."""
    lo, hi = fit_bounds(cal.varied)
    z0 = fit_scale(cal.varied, start)
    z, stop = levenberg.minimize(cal.stacked, z0, lo, hi, tol, step_se, ln_steps(cal.varied))
    return scene_values(cal.varied, z), stop


def _last_step(cal: Calibration, values: dict[str, float], stop: dict) -> dict[str, float]:
    """Where the approach that ended at ``values`` (stopping as ``stop`` says) takes its last
    step (:func:`.levenberg.last_step`): ``values`` itself if it takes none."""
    lo, hi = fit_bounds(cal.varied)
    z = levenberg.last_step(cal.stacked, fit_scale(cal.varied, values), lo, hi, stop, ln_steps(cal.varied))
    return values if z is None else scene_values(cal.varied, z)


def _settled(cal: Calibration, values: dict[str, float]) -> bool:
    """Whether the Gauss--Newton step left at ``values`` is at most :data:`FIT_SE` standard
    errors (the solve there, with its Jacobian, is the forward model's cached one)."""
    z = fit_scale(cal.varied, values)
    r, j = cal.stacked(z)
    lo, hi = fit_bounds(cal.varied)
    return levenberg.gauss_newton_within(j.T @ j, j.T @ r, float(r @ r), r.size, z, lo, hi, FIT_SE)


def _first_approach(cal: Calibration, start: dict[str, float]) -> dict[str, float]:
    """Approach on the start's steps to within :data:`.levenberg.START_SE`; where its last step
    goes."""
    cal.forward.freeze_at({**{v.path: v.initial for v in cal.varied}, **start})
    return _last_step(cal, *_approach(cal, start, APPROACH_TOL, levenberg.START_SE))


def _task_approach(args) -> tuple[dict[str, float], int]:
    """A worker's :func:`_first_approach`: (where it ends, the solves it took)."""
    spec, start = args
    cal = Calibration(*spec)
    return _first_approach(cal, start), cal.forward.n_solves


def _task_fit(args, approached: tuple[dict[str, float], int] | None = None) -> tuple:
    """One start's fit; ``approached``: its first approach made elsewhere (end, solves)."""
    spec, start = args
    cal = Calibration(*spec)
    frozen = cal.forward.frozen
    tol = RESULT_TOL if frozen else FIT_TOL
    n_before = 0
    if frozen:
        start, n_before = approached or (_first_approach(cal, start), 0)
        cal.forward.freeze_at(start)  # the scene's own steps at the point the last step reaches
        start = _approach(cal, start, APPROACH_TOL, APPROACH_SE)[0]
    res = cal.minimizer(start).minimize(method="leastsq", ftol=tol, xtol=tol)
    for k in range(MAX_POLISHES + 1):  # lmfit stopped on chi-square's change: polish if a step is left
        if not frozen or _settled(cal, cal.values_of(res.params)):
            break
        if k == MAX_POLISHES:  # reported, and said so
            res.message = f"{res.message}; not settled: a step above {FIT_SE:g} SE is left after {k} polishes"
            break
        start = _approach(cal, cal.values_of(res.params), FIT_TOL, FIT_SE)[0]
        res = cal.minimizer(start).minimize(method="leastsq", ftol=tol, xtol=tol)
    values = cal.values_of(res.params)
    found = StartResult(args[1], values, float(res.chisqr), n_before + cal.forward.n_solves)
    return found, res, cal.forward.step_override, cal.forward.cached(values)


def _task_of(job: tuple) -> object:
    """A (task, argument) pair of a pool that runs several kinds of task."""
    task, arg = job
    return task(arg)


def _task_chi2(args) -> tuple[float, int]:
    spec, point = args
    cal = Calibration(*spec)
    return cal.chisqr(point), cal.forward.n_solves
