"""The varied parameters of a calibration: their parsing and checks (``--vary PATH=initial:lower:upper``;
each path once, with trace sensitivities, inside the range its scene allows) and the fit's
variables (log10 where a parameter is on a log scale).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from vlab.core.errors import CalibrationError, ConfigError, ScenePathError
from vlab.core.ranges import Range
from vlab.io.config import get, schema_field
from vlab.rig.library import scene_value
from vlab.scenes import KINDS
from vlab.scenes import indentation as rig
from vlab.scenes.sensitivities import LOG_SUFFIXES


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


def fit_scale(varied: list[Varied], values: dict[str, float]) -> np.ndarray:
    """The varied parameters' values in the fit's variables z (log10 where a parameter is log)."""
    return np.array([v.to_param(values.get(v.path, v.initial)) for v in varied])


def scene_values(varied: list[Varied], z) -> dict[str, float]:
    """The values in the scene's units at the fit's variables z."""
    return {v.path: float(v.from_param(zi)) for v, zi in zip(varied, z)}


def fit_bounds(varied: list[Varied]) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) bounds of the fit's variables."""
    return fit_scale(varied, {v.path: v.lower for v in varied}), fit_scale(
        varied, {v.path: v.upper for v in varied}
    )


def ln_steps(varied: list[Varied]) -> np.ndarray:
    """Which fit variables vlab's Levenberg--Marquardt steps in ln z
    (:func:`.levenberg.in_logarithms`): those on a linear scale with a positive lower bound (a
    modulus, a time, a factor); the log-scale ones are already logarithms."""
    return np.array([not v.log and v.lower > 0 for v in varied], bool)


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


def _allowed_range(cfg: dict, path: str) -> Range:
    """The range the scene's schema allows at ``path`` (a material parameter's is its law's
    declaration, :func:`vlab.scenes.common.law_fields`); unbounded where the schema has none."""
    spec = schema_field(KINDS[cfg["kind"]].schema(), path)
    return spec.range if spec is not None else Range()


def _inside(value: float, allowed: Range) -> float:
    """``value`` moved into ``allowed``: onto a closed end, or a millionth of the end's size
    (1e-6 at 0) inside an open one."""
    if value in allowed:
        return value
    lo, hi = allowed.lo, allowed.hi
    if lo is not None and value <= lo:
        return lo + 1e-6 * max(abs(lo), 1.0) if allowed.lo_open else lo
    if hi is not None and value >= hi:
        return hi - 1e-6 * max(abs(hi), 1.0) if allowed.hi_open else hi
    return value


def _check_sensitive(out: list[Varied], cfg: dict, source: str) -> None:
    """The fit's Jacobian is the trace sensitivities, so each varied path must be a parameter the
    scene differentiates (:func:`vlab.scenes.indentation.check_rig_parameters`); checked before
    any solve, naming the allowed ones."""
    probe = copy.deepcopy(cfg)
    probe["output"]["sensitivities"] = [v.path for v in out]
    try:
        rig.check_rig_parameters(rig.scene_from_config(probe, source))
    except ConfigError as exc:
        if not exc.key.startswith("output.sensitivities["):
            raise
        i = int(exc.key[len("output.sensitivities[") : -1])
        raise CalibrationError(
            f"--vary {out[i].path}: {exc.message} (the fit needs its trace sensitivities)"
        ) from None


def parse_vary(items: list[str], cfg: dict, source: str = "") -> list[Varied]:
    """``PATH`` or ``PATH=initial:lower:upper`` (any part may be empty); ``:log``/``:lin`` appended
    chooses the scale (default log for permeabilities).  Default bounds: initial / 10 .. x 10,
    moved inside the range the scene allows (:func:`_inside`: nu's default upper bound is just
    below 0.5).

    Each path must be named once and be a parameter with trace sensitivities, and its initial
    value and bounds must lie in the range the scene allows there; all checked before any solve."""
    out = []
    for item in items:
        path, _, spec = item.partition("=")
        path = path.strip()
        if path in [v.path for v in out]:
            raise CalibrationError(f"--vary {item}: {path} is varied twice; name each path once")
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
        allowed = _allowed_range(cfg, path)
        # default bounds initial / 10 .. x 10, kept inside the range the scene allows (nu < 0.5)
        lower = (
            nums[1] if nums[1] is not None else _inside(initial / 10 if initial > 0 else initial - 1, allowed)
        )
        upper = (
            nums[2] if nums[2] is not None else _inside(initial * 10 if initial > 0 else initial + 1, allowed)
        )
        if not lower < upper or not lower <= initial <= upper:
            raise CalibrationError(
                f"--vary {item}: need lower <= initial <= upper and lower < upper, "
                f"got {lower:g} <= {initial:g} <= {upper:g}"
            )
        if log and lower <= 0:
            raise CalibrationError(f"--vary {item}: a log-scale parameter needs positive bounds")
        for what, value, given in (
            ("initial", initial, nums[0]),
            ("lower", lower, nums[1]),
            ("upper", upper, nums[2]),
        ):
            if value not in allowed:
                how = "" if given is not None or what == "initial" else " (the default)"
                raise CalibrationError(
                    f"--vary {item}: {what} = {value:g}{how} is outside {path}'s allowed range "
                    f"{allowed.interval()}"
                )
        out.append(Varied(path, initial, lower, upper, log))
    if not out:
        raise CalibrationError("nothing to calibrate: give at least one --vary PATH")
    _check_sensitive(out, cfg, source)
    return out


def _vary_item(v: Varied) -> str:
    """``v`` as a ``--vary`` item that :func:`parse_vary` reads back exactly."""
    return f"{v.path}={v.initial!r}:{v.lower!r}:{v.upper!r}:{'log' if v.log else 'lin'}"
