"""Checks of a sweep file that need more than its schema, made before any run: distributions whose
draws would overflow, and output times outside the runs' record (:func:`.spec.load_sweep`).
"""

from __future__ import annotations

import copy
import itertools
import math
import sys

from vlab.core.errors import ConfigError
from vlab.io.config import get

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


def _record_span(cfg: dict) -> tuple[float, float, tuple[str, ...]] | None:
    """(first, last time, the keys that set them) of a run's record, for the scene kinds where
    the configuration alone says it: the rig samples [0, load.t_end_s] at instruments.rate_Hz
    (:func:`vlab.rig.instruments.sample_times`, as its runs do); the verification scenes run
    [0, load.ramp_s + load.hold_s], or their own output.times_s.  None for the other kinds (their
    runs check the times after solving)."""
    kind = cfg["kind"]
    if kind == "indentation_rig":
        from vlab.rig.instruments import sample_times

        t = sample_times(float(cfg["load"]["t_end_s"]), float(cfg["instruments"]["rate_Hz"]))
        return 0.0, float(t[-1]), ("load.t_end_s", "instruments.rate_Hz")
    if kind in ("confined_compression", "unconfined_compression"):
        own = cfg["output"].get("times_s")
        if own:
            return float(own[0]), float(own[-1]), ("output.times_s",)
        return 0.0, float(cfg["load"]["ramp_s"] + cfg["load"]["hold_s"]), ("load.ramp_s", "load.hold_s")
    return None


def _check_times(source, times, cfg, params, base_label) -> None:
    """Refuse output times outside the record of a run, before anything runs: of the base
    scene, and of every grid value of a varied path that sets the record's ends (a random one
    is checked by its runs)."""
    span = _record_span(cfg)
    if span is None:
        return
    varied = [p for p in params if p.path in span[2]]
    if any(p.distribution is not None for p in varied):
        return
    combos = itertools.islice(itertools.product(*(p.values for p in varied)), 1000)  # a few at most
    for combo in combos:
        point = dict(zip([p.path for p in varied], combo))
        run_cfg = copy.deepcopy(cfg)
        for vpath, v in point.items():
            node = run_cfg
            *head, last = vpath.split(".")
            for part in head:
                node = node[part]
            node[last] = v
        try:
            t0, t1, keys = _record_span(run_cfg)
        except (TypeError, ValueError, KeyError):
            continue  # a value the scene refuses: its run fails on it
        for i, t in enumerate(times):
            if not t0 <= t <= t1:  # as the runs check it (executors._at_times)
                at = ", ".join(f"{k} = {get(run_cfg, k)!r}" for k in keys)
                where = f"{base_label} ({at})"
                raise ConfigError(
                    source,
                    f"output.times_s[{i}]",
                    f"{t:g} s lies outside the record of the runs, [{t0:g}, {t1:g}] s in {where}; "
                    f"allowed: times in [{t0:g}, {t1:g}] s",
                )
