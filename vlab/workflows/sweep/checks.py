"""Checks of a sweep file that need more than its schema, made before any run: distributions whose
draws would overflow, and output times outside the runs' record (:func:`.spec.load_sweep`).
"""

from __future__ import annotations

import itertools
import math
import sys
from collections.abc import Sequence

from vlab.core.errors import ConfigError
from vlab.io.config import apply_overrides, get, override
from vlab.scenes import KINDS
from vlab.scenes.registry import RecordSpan

INT64 = (-(2**63), 2**63 - 1)  # the integers numpy draws
TAIL_SD = 40.0  # standard deviations beyond which no normal draw comes (float64: p < 1e-300)


def _check_representable(dist: str, args: dict, source: str, key: str) -> None:
    """Refuse a distribution whose draws (or the sampler's own arithmetic) overflow a float64 or
    an int64: numpy raises OverflowError or returns inf, after the sweep has started."""
    big = sys.float_info.max
    if dist == "uniform" and not math.isfinite(args["high"] - args["low"]):
        raise ConfigError(
            source,
            f"{key}.high",
            f"high - low = {args['high']!r} - {args['low']!r} overflows a float; allowed: "
            f"high - low <= {big:.4g}",
        )
    if dist == "normal" and not math.isfinite(abs(args["mean"]) + TAIL_SD * args["sd"]):
        raise ConfigError(
            source,
            f"{key}.sd",
            f"{args['sd']!r} is outside the allowed range: |mean| + {TAIL_SD:g} sd must stay below "
            f"{big:.4g} (the draws overflow)",
        )
    if dist == "lognormal":
        sigma = math.sqrt(math.log1p(args["cv"] ** 2))
        top = math.log(args["median"]) + TAIL_SD * sigma
        if top >= math.log(big):
            raise ConfigError(
                source,
                f"{key}.median",
                f"{args['median']!r} is outside the allowed range: with cv = {args['cv']!r} it must be "
                f"below {math.exp(math.log(big) - TAIL_SD * sigma):.4g} (the draws overflow)",
            )
    if dist == "integers":
        for end in ("low", "high"):
            if not INT64[0] <= args[end] <= INT64[1]:
                raise ConfigError(
                    source,
                    f"{key}.{end}",
                    f"{args[end]!r} is outside the allowed range [{INT64[0]}, {INT64[1]}] (64-bit integers)",
                )


def _record_span(cfg: dict) -> RecordSpan | None:
    """What the scene kind knows of a run's record from the configuration alone
    (:attr:`vlab.scenes.registry.SceneKind.record_span`); None for a kind that knows nothing (its
    runs check the times after solving)."""
    span = KINDS[cfg["kind"]].record_span
    return None if span is None else span(cfg)


def _sets(keys: Sequence[str], path: str) -> bool:
    """Whether ``path`` is one of ``keys`` or lies in a table among them."""
    return any(path == k or path.startswith(k + ".") for k in keys)


def _check_times(source, times, cfg, params, base_label) -> None:
    """Refuse output times outside the record of a run, before anything runs: of the base
    scene, and of every grid value of a varied path that sets the record's ends (a random one
    is checked by its runs)."""
    span = _record_span(cfg)
    if span is None:
        return
    varied = [p for p in params if _sets(span.keys, p.path)]
    if any(p.distribution is not None for p in varied):
        return
    combos = itertools.islice(itertools.product(*(p.values for p in varied)), 1000)  # a few at most
    for combo in combos:
        run_cfg = apply_overrides(cfg, [override(p.path, v) for p, v in zip(varied, combo)])
        try:
            t0, t1, keys, note = _record_span(run_cfg)
        except (TypeError, ValueError, KeyError, ArithmeticError):
            continue  # a value the scene refuses: its run fails on it
        for i, t in enumerate(times):
            if not t0 <= t <= t1:  # as the runs check it (executors._at_times)
                at = {k: f"{k} = {get(run_cfg, k)!r}" for k in keys if _is_value(run_cfg, k)}
                for p, v in zip(varied, combo):
                    at[p.path] = f"{p.path} = {v!r}"
                where = f"{base_label} ({', '.join(at.values())})" if at else base_label
                what = f"the record of the runs, [{t0:g}, {t1:g}] s in {where}"
                if note:
                    what = f"[{t0:g}, {t1:g}] s in {where}: {note}"
                raise ConfigError(
                    source,
                    f"output.times_s[{i}]",
                    f"{t:g} s lies outside {what}; allowed: times in [{t0:g}, {t1:g}] s",
                )


def _is_value(cfg: dict, key: str) -> bool:
    try:
        return not isinstance(get(cfg, key), dict) and get(cfg, key) is not None
    except (KeyError, TypeError):
        return False
