"""Calibration of scene parameters against measured rig traces, with lmfit.

Two methods:

* ``full`` -- weighted least squares over chosen channels and time windows, each
  channel weighted by its sensor's standard deviation (001 App. E), lmfit's
  Levenberg--Marquardt with bounds; permeabilities vary on a log10 scale.
* ``two-point`` -- the documents' procedure (001 §3.2, 000 §4.2.2): E and k are
  adjusted until V(12 s) and P1(T2) equal the measured values exactly.

A fit reports values, standard errors, correlations, chi-square, reduced
chi-square, AIC and BIC, the number of forward solves and the wall time; it can
be repeated from spread initial guesses (multi-start), profile-likelihood
confidence intervals come from lmfit's ``conf_interval``, and a chi-square map
over the two main parameters shows how identifiable they are.

Standard errors assume independent residuals; samples 10 ms apart share the
sensors' drift and interference, so they are optimistic (a fit with the wrong
model class, as against the synthetic measurements, also shows a reduced
chi-square far above 1).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import lmfit
import numpy as np
import pandas as pd
from scipy.optimize import root

from vlab.core.errors import CalibrationError, ConfigError, ScenePathError
from vlab.io.config import get, override
from vlab.io.output import write_csv, write_json, write_text
from vlab.rig import COMPARISON_TIMES, TRACE_CHANNELS, V_TIME_S
from vlab.rig.instruments import sensor_sd
from vlab.rig.library import scene_value
from vlab.rig.measurements import Measurement, check_scene
from vlab.scenes import indentation as rig
from vlab.workflows.pool import pmap
from vlab.workflows.runner import resolve

EPSFCN = 1e-6  # finite-difference step ~ sqrt(EPSFCN) = 1e-3 relative: above the solver's tolerance
LOG_SUFFIXES = ("k_mm4_Ns",)
CI_SIGMAS = (1,)  # profile-likelihood intervals at 1 sigma (each level costs ~100 forward solves)


@dataclass(frozen=True)
class Varied:
    """One calibrated parameter: a dotted scene path, its start value and bounds."""

    path: str
    initial: float
    lower: float
    upper: float
    log: bool

    @property
    def name(self) -> str:
        """The lmfit parameter name (log10_ prefix for log-scale parameters)."""
        base = self.path.replace(".", "__")
        return f"log10_{base}" if self.log else base

    def to_param(self, value: float) -> float:
        return math.log10(value) if self.log else value

    def from_param(self, p: float) -> float:
        return 10.0**p if self.log else p


def _scene_value(cfg: dict, path: str) -> float | None:
    """A parameter's value in a resolved rig configuration; material overrides left empty
    come from the named library material."""
    try:
        v = scene_value(cfg, path)
    except ScenePathError as exc:
        if exc.problem != "table":
            raise CalibrationError(f"{path}: not a key of the scene") from None
        v = get(cfg, path)  # a table: not a number (below)
    if v is not None and not isinstance(v, (int, float)):
        raise CalibrationError(f"{path}: {v!r} is not a number and cannot be calibrated")
    return None if v is None else float(v)


def parse_vary(items: list[str], cfg: dict) -> list[Varied]:
    """``PATH`` or ``PATH=initial:lower:upper`` (any part may be empty); ``:log``/``:lin`` appended
    chooses the scale (default log for permeabilities).  Default bounds: initial / 10 .. x 10."""
    out = []
    for item in items:
        path, _, spec = item.partition("=")
        path = path.strip()
        parts = [p.strip() for p in spec.split(":")] if spec else []
        scale = None
        if parts and parts[-1] in ("log", "lin"):
            scale = parts.pop()
        current = _scene_value(cfg, path)
        try:
            nums = [float(p) if p else None for p in parts] + [None] * (3 - len(parts))
        except ValueError:
            raise CalibrationError(f"--vary {item}: expected PATH=initial:lower:upper, numbers") from None
        initial = nums[0] if nums[0] is not None else current
        if initial is None:
            raise CalibrationError(f"--vary {item}: {path} has no value in the scene; give an initial value")
        log = path.endswith(LOG_SUFFIXES) if scale is None else scale == "log"
        lower = nums[1] if nums[1] is not None else (initial / 10 if initial > 0 else initial - 1)
        upper = nums[2] if nums[2] is not None else (initial * 10 if initial > 0 else initial + 1)
        if not lower < upper or not lower <= initial <= upper:
            raise CalibrationError(f"--vary {item}: need lower <= initial <= upper and lower < upper, "
                                   f"got {lower:g} <= {initial:g} <= {upper:g}")
        if log and lower <= 0:
            raise CalibrationError(f"--vary {item}: a log-scale parameter needs positive bounds")
        out.append(Varied(path, initial, lower, upper, log))
    if not out:
        raise CalibrationError("nothing to calibrate: give at least one --vary PATH")
    return out


class ForwardModel:
    """The rig scene as a function of the varied parameters: noise-free traces at given times."""

    def __init__(self, scene_path: Path | str, base_overrides: list[str], times: np.ndarray):
        self.scene_path = Path(scene_path)
        self.base = list(base_overrides) + ["instruments.noise=false", "repeats=1"]
        self.times = np.asarray(times, float)
        self.n_solves = 0
        cfg, _ = resolve(self.scene_path, self.base)
        if cfg["kind"] != "indentation_rig":
            raise CalibrationError(f"{scene_path}: calibration needs an indentation_rig scene")
        self._cache: dict[tuple, pd.DataFrame] = {}

    def traces(self, values: dict[str, float]) -> pd.DataFrame:
        key = tuple(sorted((p, float(v)) for p, v in values.items()))
        if key in self._cache:
            return self._cache[key]
        over = self.base + [override(p, float(v)) for p, v in values.items()]
        cfg, source = resolve(self.scene_path, over)
        tr = rig.simulate(rig.scene_from_config(cfg, source), contact_table=False).traces
        self.n_solves += 1
        out = pd.DataFrame({"t_s": self.times, **{c: np.interp(self.times, tr["t_s"], tr[c])
                                                   for c in TRACE_CHANNELS}})
        self._cache[key] = out
        return out


@dataclass(frozen=True)
class Windows:
    """Which channels and time windows enter the fit, and whether each channel's zero offset is
    a nuisance parameter (the sensors' stated accuracy includes zero drift, 001 App. E; a
    constant offset per channel is then profiled out of the least squares exactly).

    Fitting offsets makes the inference right when the model class is right (the truth then
    lies within a few standard errors; without them the sensors' zero errors bias E and k by
    10-15 standard errors).  When the model class is wrong the offsets absorb model error
    instead (in the synthetic study P1's offset comes out at 24 sensor sd), so they are off by
    default and their fitted values are reported as a diagnostic."""

    channels: tuple[str, ...] = TRACE_CHANNELS
    t_min_s: float = 0.0
    t_max_s: float = V_TIME_S
    offsets: bool = False

    def mask(self, t: np.ndarray) -> np.ndarray:
        return (t >= self.t_min_s) & (t <= self.t_max_s)


@dataclass(frozen=True)
class StartResult:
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

    def as_dict(self) -> dict:
        return {
            "method": self.method, "scene": self.scene, "measured": self.measured,
            "varied": [{"path": v.path, "initial": v.initial, "lower": v.lower, "upper": v.upper,
                        "log_scale": v.log} for v in self.varied],
            "values": self.values, "stderr": self.stderr, "correlation": self.correlation,
            "chisqr": self.chisqr, "redchi": self.redchi, "aic": self.aic, "bic": self.bic,
            "n_data": self.n_data, "forward_solves": self.n_solves, "wall_s": self.wall_s,
            "s_per_solve": self.wall_s / max(self.n_solves, 1), "success": self.success,
            "message": self.message,
            "multistart": {"starts": [s.__dict__ for s in self.starts], "all_agree": self.starts_agree},
            "confidence_intervals": self.ci, "chi2_map": self.chi2_map, "targets": self.targets,
            "stderr_robust": self.stderr_robust, "offsets": self.offsets,
        }


class Calibration:
    """A calibration problem: forward model, measured data, weights and varied parameters."""

    def __init__(self, scene_path: Path | str, measured: Measurement, vary: list[str],
                 windows: Windows = Windows(), base_overrides: list[str] | None = None):
        self.scene_path = Path(scene_path)
        self.measured = measured
        base = list(base_overrides or [])
        self.base_overrides = base
        cfg, source = resolve(self.scene_path, base)
        check_scene(measured, cfg, source)
        data = measured.data
        mask = windows.mask(data["t_s"].to_numpy())
        if mask.sum() < 2:
            raise CalibrationError(f"no measured samples in the window [{windows.t_min_s:g}, "
                                   f"{windows.t_max_s:g}] s")
        self.data = data[mask].reset_index(drop=True)
        self.windows = windows
        try:
            self.varied = parse_vary(vary, cfg)
        except CalibrationError as exc:
            raise ConfigError(source, "--vary", str(exc)) from None
        self.forward = ForwardModel(self.scene_path, base, self.data["t_s"].to_numpy())
        sd = sensor_sd(list(windows.channels))
        n_rep = int(measured.meta.get("n_repeats", 1))
        # each channel weighted by its sensor's accuracy; the mean of n repeats by sqrt(n) less
        self.sigma = {c: sd[c] / math.sqrt(n_rep) for c in windows.channels}

    # ------------------------------------------------------------------ lmfit plumbing
    def parameters(self, start: dict[str, float] | None = None) -> lmfit.Parameters:
        ps = lmfit.Parameters()
        for v in self.varied:
            x0 = (start or {}).get(v.path, v.initial)
            ps.add(v.name, value=v.to_param(x0), min=v.to_param(v.lower), max=v.to_param(v.upper))
        return ps

    def minimizer(self, start: dict[str, float] | None = None) -> lmfit.Minimizer:
        """The least-squares problem from ``start``; the finite-difference step is the
        Minimizer's own setting, so conf_interval's profile refits use it too."""
        return lmfit.Minimizer(self.residual, self.parameters(start), epsfcn=EPSFCN)

    def values_of(self, params: lmfit.Parameters) -> dict[str, float]:
        return {v.path: float(v.from_param(params[v.name].value)) for v in self.varied}

    def channel_residuals(self, values: dict[str, float]) -> dict[str, np.ndarray]:
        """(model - measured) / sigma per channel, minus its mean when offsets are fitted."""
        model = self.forward.traces(values)
        out = {}
        for c in self.windows.channels:
            r = (model[c].to_numpy() - self.data[c].to_numpy()) / self.sigma[c]
            out[c] = r - r.mean() if self.windows.offsets else r
        return out

    def residual(self, params: lmfit.Parameters) -> np.ndarray:
        return np.concatenate(list(self.channel_residuals(self.values_of(params)).values()))

    def chisqr(self, values: dict[str, float]) -> float:
        return float(sum(np.sum(r**2) for r in self.channel_residuals(values).values()))

    def offsets(self, values: dict[str, float]) -> dict[str, float]:
        """The fitted zero offsets, measured - model, per channel (0 when not fitted)."""
        model = self.forward.traces(values)
        return {c: float(np.mean(self.data[c].to_numpy() - model[c].to_numpy())) if self.windows.offsets
                else 0.0 for c in self.windows.channels}

    def robust_stderr(self, values: dict[str, float]) -> dict[str, float]:
        """Standard errors that allow for correlated sensor errors (drift, interference):
        the Newey--West (HAC) sandwich covariance, per channel with Bartlett weights over
        lags up to a tenth of the record, of the fit's score; the Jacobian by central
        differences in the parameters' own scale."""
        theta = np.array([v.to_param(values[v.path]) for v in self.varied])
        step = 1e-3 * np.maximum(np.abs(theta), 1e-3)
        jac = {c: [] for c in self.windows.channels}
        for i in range(len(self.varied)):
            cols = []
            for sgn in (1, -1):
                th = theta.copy()
                th[i] += sgn * step[i]
                point = {w.path: w.from_param(t) for w, t in zip(self.varied, th)}
                cols.append(self.channel_residuals(point))
            for c in self.windows.channels:
                jac[c].append((cols[0][c] - cols[1][c]) / (2 * step[i]))
        r = self.channel_residuals(values)
        k = len(self.varied)
        bread = np.zeros((k, k))
        meat = np.zeros((k, k))
        for c in self.windows.channels:
            j = np.array(jac[c]).T  # (n, k)
            bread += j.T @ j
            sc = j * r[c][:, None]  # score contributions
            n = sc.shape[0]
            lags = min(n - 1, max(10, n // 10))
            meat += sc.T @ sc
            for lag in range(1, lags + 1):
                w = 1 - lag / (lags + 1)
                g = sc[lag:].T @ sc[:-lag]
                meat += w * (g + g.T)
        inv = np.linalg.inv(bread)
        cov = inv @ meat @ inv
        out = {}
        for i, v in enumerate(self.varied):
            se = float(np.sqrt(max(cov[i, i], 0.0)))
            out[v.path] = se * math.log(10) * values[v.path] if v.log else se
        return out

    # ------------------------------------------------------------------ methods
    @property
    def spec(self) -> tuple:
        """What a worker process needs to rebuild this problem."""
        return (self.scene_path, self.measured, [_vary_item(v) for v in self.varied], self.windows,
                self.base_overrides)

    def fit(self, starts: int = 1, ci: bool = False, chi2_map: int = 0,
            workers: int | None = None) -> CalibrationResult:
        """Weighted least squares (method ``full``) from ``starts`` initial guesses.

        Independent work -- the starts, the profile of each parameter, the chi-square
        map -- runs on ``workers`` processes (default: up to the machine's cores)."""
        t0 = time.perf_counter()
        workers = workers or min(os.cpu_count() or 1, MAX_WORKERS)
        guesses = spread_starts(self.varied, starts)
        outs = pmap(_task_fit, [(self.spec, g) for g in guesses], workers)
        runs = [o[0] for o in outs]
        solves = sum(o[2] for o in outs)
        best, res = min(((o[0], o[1]) for o in outs), key=lambda o: o[0].chisqr)
        agree = None
        if len(runs) > 1:
            agree = all(all(abs(math.log(r.values[p] / best.values[p])) < 0.01 for p in r.values)
                        for r in runs)
        values = self.values_of(res.params)  # the best start's own result carries the covariance
        intervals: dict = {}
        if ci and res.errorbars:
            outs = pmap(_task_ci, [(self.spec, res, v.name) for v in self.varied], workers)
            for v, (pts, n) in zip(self.varied, outs):
                solves += n
                intervals[v.path] = (pts if isinstance(pts, str)
                                     else [(s, v.from_param(val)) for s, val in pts])
        stderr = {}
        for v in self.varied:
            p = res.params[v.name]
            if p.stderr is None:
                stderr[v.path] = None
            else:  # delta method for the log scale
                stderr[v.path] = float(p.stderr * math.log(10) * values[v.path]) if v.log else float(p.stderr)
        corr = {v.path: {w.path: (1.0 if v is w else float(res.params[v.name].correl.get(w.name, np.nan))
                                  if res.params[v.name].correl else float("nan"))
                         for w in self.varied} for v in self.varied}
        cmap = None
        if chi2_map and len(self.varied) >= 2:
            cmap, n = self.chi2_map(values, chi2_map, workers)
            solves += n
        fitted = self.forward.traces(values)
        robust = self.robust_stderr(values)
        return CalibrationResult("full", str(self.scene_path), _label(self.measured), tuple(self.varied),
                                 values, stderr, corr, float(res.chisqr), float(res.redchi),
                                 float(res.aic), float(res.bic), int(res.ndata),
                                 solves + self.forward.n_solves, time.perf_counter() - t0,
                                 bool(res.success), str(res.message), tuple(runs), agree, intervals,
                                 cmap, {}, fitted, robust, self.offsets(values))

    def chi2_map(self, center: dict[str, float], n: int, workers: int = 1,
                 span: float = 2.0) -> tuple[dict, int]:
        """chi-square on an n x n grid over the first two parameters, factors 1/span..span of
        the optimum; returns the map and the forward solves it took."""
        a, b = self.varied[0], self.varied[1]
        va = center[a.path] * np.geomspace(1 / span, span, n)
        vb = center[b.path] * np.geomspace(1 / span, span, n)
        points = [{**center, a.path: float(x), b.path: float(y)} for x in va for y in vb]
        outs = pmap(_task_chi2, [(self.spec, pt) for pt in points], workers)
        grid = np.array([o[0] for o in outs]).reshape(n, n)
        return ({"x_path": a.path, "y_path": b.path, "x": va.tolist(), "y": vb.tolist(),
                 "chisqr": grid.tolist(), "optimum": [center[a.path], center[b.path]]},
                sum(o[1] for o in outs))

    def two_point(self, e_path: str | None = None, k_path: str | None = None) -> CalibrationResult:
        """Match V(12 s) and P1(T2) exactly by adjusting one modulus and one permeability."""
        t0 = time.perf_counter()
        if len(self.varied) != 2:
            raise CalibrationError("two-point needs exactly two varied parameters (a modulus and a "
                                   "permeability)")
        data = self.measured.data
        t_end = float(data["t_s"].iloc[-1])
        t_v = min(V_TIME_S, t_end)
        targets = {"V_mm": float(np.interp(t_v, data["t_s"], data["V_mm"])),
                   "P1_kPa": float(np.interp(COMPARISON_TIMES["T2"], data["t_s"], data["P1_kPa"]))}
        fwd = ForwardModel(self.scene_path, self.base_overrides, np.array([COMPARISON_TIMES["T2"], t_v]))

        def equations(z):
            vals = {v.path: v.from_param(zi) for v, zi in zip(self.varied, z)}
            tr = fwd.traces(vals)
            return [tr["V_mm"].iloc[1] / targets["V_mm"] - 1.0,
                    tr["P1_kPa"].iloc[0] / targets["P1_kPa"] - 1.0]

        z0 = [v.to_param(v.initial) for v in self.varied]
        sol = root(equations, z0, method="hybr", options={"xtol": 1e-10, "eps": EPSFCN})
        values = {v.path: float(v.from_param(zi)) for v, zi in zip(self.varied, sol.x)}
        fitted = self.forward.traces(values)
        chi = self.chisqr(values)
        n = int(sum(len(self.data) for _ in self.windows.channels))
        k = len(self.varied)
        log_l = n * math.log(max(chi, 1e-300) / n)  # as lmfit: -2 log-likelihood up to a constant
        aic = log_l + 2 * k
        bic = log_l + math.log(n) * k
        tr = fwd.traces(values)
        achieved = {"V_mm": float(tr["V_mm"].iloc[1]), "P1_kPa": float(tr["P1_kPa"].iloc[0])}
        return CalibrationResult("two-point", str(self.scene_path), _label(self.measured),
                                 tuple(self.varied), values, {p: None for p in values},
                                 {}, chi, chi / max(n - k, 1), aic, bic, n,
                                 fwd.n_solves + self.forward.n_solves, time.perf_counter() - t0,
                                 bool(sol.success), str(sol.message),
                                 targets={**{f"target_{c}": v for c, v in targets.items()},
                                          **{f"model_{c}": v for c, v in achieved.items()}},
                                 fitted=fitted)


MAX_WORKERS = 4


def _vary_item(v: Varied) -> str:
    return f"{v.path}={v.initial!r}:{v.lower!r}:{v.upper!r}:{'log' if v.log else 'lin'}"


def _task_fit(args) -> tuple[StartResult, lmfit.minimizer.MinimizerResult, int]:
    spec, start = args
    cal = Calibration(*spec)
    res = cal.minimizer(start).minimize(method="leastsq")
    found = StartResult(start, cal.values_of(res.params), float(res.chisqr), int(res.nfev))
    return found, res, cal.forward.n_solves


def _task_ci(args) -> tuple[list | str, int]:
    """lmfit's profile-likelihood interval of one parameter around the fit's optimum ``res``."""
    spec, res, name = args
    cal = Calibration(*spec)
    mini = cal.minimizer({v.path: v.from_param(res.params[v.name].value) for v in cal.varied})
    try:
        raw = lmfit.conf_interval(mini, res, p_names=[name], sigmas=CI_SIGMAS)
        return [(float(s), float(v)) for s, v in raw[name]], cal.forward.n_solves
    except (lmfit.MinimizerException, ValueError) as exc:
        return f"no interval: {exc}", cal.forward.n_solves


def _task_chi2(args) -> tuple[float, int]:
    spec, point = args
    cal = Calibration(*spec)
    return cal.chisqr(point), cal.forward.n_solves


def _label(m: Measurement) -> str:
    """The measured file, or the files behind an average of repeats."""
    if m.path is not None:
        return str(m.path)
    return " + ".join(str(s) for s in getattr(m, "sources", ())) or "(averaged repeats)"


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


def report(res: CalibrationResult) -> str:
    """A readable text report of a calibration."""
    lines = [f"[[Calibration]] method {res.method}", f"    scene     {res.scene}",
             f"    measured  {res.measured}",
             f"    forward solves {res.n_solves}, wall time {res.wall_s:.1f} s "
             f"({res.wall_s / max(res.n_solves, 1):.2f} s per solve)",
             f"    success {res.success}: {res.message}", "[[Fit statistics]]",
             f"    data points      = {res.n_data}", f"    chi-square       = {res.chisqr:.6g}",
             f"    reduced chi-sq   = {res.redchi:.6g}", f"    Akaike info crit = {res.aic:.6g}",
             f"    Bayesian info crit = {res.bic:.6g}", "[[Parameters]]"]
    for v in res.varied:
        val = res.values[v.path]
        se = res.stderr.get(v.path)
        se_s = f"+/- {se:.4g} ({100 * se / abs(val):.2f} %)" if se else "(no error estimate)"
        rob = res.stderr_robust.get(v.path)
        if rob:
            se_s += f", robust +/- {rob:.4g}"
        lines.append(f"    {v.path:24s} = {val:.6g} {se_s}  (start {v.initial:g}, bounds "
                     f"[{v.lower:g}, {v.upper:g}]{', log scale' if v.log else ''})")
    if res.stderr_robust:
        lines.append("    (robust: Newey-West errors allowing for the sensors' correlated drift and noise)")
    if res.offsets and any(res.offsets.values()):
        lines.append("[[Fitted zero offsets (measured - model)]]")
        for c, v in res.offsets.items():
            lines.append(f"    {c:8s} {v:+.4g}")
    if res.correlation:
        lines.append("[[Correlations]]")
        paths = [v.path for v in res.varied]
        for i, a in enumerate(paths):
            for b in paths[i + 1:]:
                lines.append(f"    C({a}, {b}) = {res.correlation[a][b]:+.4f}")
    if res.targets:
        lines.append("[[Two-point targets]]")
        for k, v in res.targets.items():
            lines.append(f"    {k:16s} = {v:.6g}")
    if res.starts:
        lines.append(f"[[Multi-start]] {len(res.starts)} starts; all reach the same optimum: "
                     f"{res.starts_agree}")
        for s in res.starts:
            lines.append("    from " + ", ".join(f"{k}={v:.4g}" for k, v in s.initial.items())
                         + " -> " + ", ".join(f"{k}={v:.5g}" for k, v in s.values.items())
                         + f"  chi2={s.chisqr:.6g} ({s.nfev} solves)")
    if res.ci:
        lines.append("[[Profile-likelihood confidence intervals]]")
        for path, pts in res.ci.items():
            if isinstance(pts, str):
                lines.append(f"    {path}: {pts}")
                continue
            vals = sorted(v for _, v in pts)
            level = max(s for s, _ in pts)
            lines.append(f"    {path}: [{vals[0]:.6g}, {vals[-1]:.6g}] at {100 * level:.1f} % "
                         f"(best {res.values[path]:.6g})")
    return "\n".join(lines) + "\n"


def write_calibration(out: Path, cal: Calibration, res: CalibrationResult) -> str:
    """Write ``calibration.json``, ``calibration_report.txt`` and ``calibration_traces.csv``
    (measured beside fitted, ``*_model``) into ``out``; return the report text."""
    text = report(res)
    write_json(out / "calibration.json", res.as_dict())
    write_text(out / "calibration_report.txt", text)
    fitted = res.fitted.rename(columns={c: f"{c}_model" for c in TRACE_CHANNELS}).drop(columns="t_s")
    write_csv(out / "calibration_traces.csv",
              pd.concat([cal.data[["t_s", *TRACE_CHANNELS]].reset_index(drop=True), fitted], axis=1))
    return text
