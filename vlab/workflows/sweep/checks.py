"""Checks of a sweep file that need more than its schema, made before any run
(:func:`.spec.load_sweep`): distributions whose draws would overflow, grid values and draws the
scene refuses, the scenes of the runs themselves (resolved, not solved), and output times outside
the runs' record.  What a run's solve does is not checked: a run that fails there is a recorded
failure of the sweep.
"""

from __future__ import annotations

import itertools
import math
import sys
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from vlab.core.errors import ConfigError
from vlab.io.config import apply_overrides, get, schema_field
from vlab.scenes import KINDS
from vlab.scenes.registry import RecordSpan
from vlab.workflows import runner
from vlab.workflows.sweep.design import overrides, points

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


# At most this many runs' scenes are resolved before a sweep starts.  One resolve (validation and
# the kind's estimate, which builds the mesh: nothing solved) takes 6-10 ms on the rig's and the
# characterisation scenes and 3-6 ms on the verification ones (measured on the 2-core reference
# machine), so the check costs at most about 2.5 s (a 3000-run grid on model_G: 1.6-2 s), against
# the minutes to hours a sweep of that many runs solves.  It buys: every run of a sweep of up to
# this many runs resolved exactly as the run resolves it; in a larger one, every grid value in at
# least one run (as many runs as the longest grid, :func:`_covering`), then the runs in their order
# up to the bound.  Every value and draw is checked against its field's type and range besides
# (:func:`_check_values`, microseconds each).  A run beyond the bound whose values are refused only
# together (two geometry keys, say) is found when it runs: a recorded failure.
MAX_RESOLVES = 256


def _check_values(
    source: str, cfg: dict, params: Sequence, drawn: Mapping[str, list], base_label: str
) -> None:
    """Every grid value and every draw against the field the scene's schema declares at its path
    (type and allowed range): the check a run's validation makes of that key, whatever the other
    values are.  A draw outside is refused naming the distribution and how many fell outside."""
    schema = KINDS[cfg["kind"]].schema()
    for p in params:
        spec = schema_field(schema, p.path)
        if spec is None:  # no field of its own (a key of a free table): the resolves check it
            continue
        key = f'parameters."{p.path}"'
        if p.distribution is None:
            for v in p.values:
                try:
                    spec.check(v, base_label, p.path)
                except ConfigError as exc:
                    raise ConfigError(source, key, f"{exc.message} (in {base_label})") from None
            continue
        values = drawn[p.path]
        bad, first = 0, None
        plain = {"float": float, "int": int}.get(spec.type) if spec.choices is None else None
        inside = spec.range
        for i, v in enumerate(values):
            if type(v) is plain and v in inside:  # what check accepts, at a tenth of its cost
                continue
            try:
                spec.check(v, base_label, p.path)
            except ConfigError as exc:
                bad += 1
                first = first or (i, exc.message)
        if bad:
            args = ", ".join(f"{k} = {v!r}" for k, v in p.args.items())
            raise ConfigError(
                source,
                f"{key}.distribution",
                f"{bad} of the {len(values)} draws of {p.distribution}({args}) fall outside what "
                f"{base_label} allows at {p.path}, {spec.allowed()} (draw {first[0]}: {first[1]}); "
                "choose a distribution whose draws stay inside (e.g. lognormal or loguniform for a "
                "positive value), or narrow it",
            )


def _covering(mode: str, params: Sequence) -> Iterator[dict]:
    """Runs of a factorial grid that take every value at least once: as many as the longest grid,
    the j-th taking each parameter's (j mod its length)-th value.  None for the other modes: each
    run of a one-at-a-time sweep is one value, and random samples are each their own run."""
    if mode != "factorial":
        return
    for j in range(max(len(p.values) for p in params)):
        yield {p.path: p.values[j % len(p.values)] for p in params}


def _check_runs(
    source: str,
    base_raw: dict,
    base_label: str,
    fixed: Sequence[str],
    mode: str,
    params: Sequence,
    drawn: Mapping[str, list] | None,
    limit: int | None = None,
) -> int:
    """Resolve the scenes of the runs as each run resolves its own (the base scene with the fixed
    settings and the run's values; ``base_raw``: the base file as read, :func:`read_toml`;
    :func:`vlab.workflows.runner.validate_scene`; nothing solved):
    first runs that take every grid value (:func:`_covering`), then the runs in their order, at
    most ``limit`` of them (default :data:`MAX_RESOLVES`).  A refused one is a ConfigError naming the
    sweep's key and the scene's own message.  Returns how many were resolved."""
    limit = MAX_RESOLVES if limit is None else limit
    seen: set[tuple[str, ...]] = set()
    for point in itertools.chain(_covering(mode, params), points(mode, params, drawn)):
        if len(seen) >= limit:
            break
        items = overrides(source, point)
        if items in seen:
            continue
        seen.add(items)
        try:
            runner.validate_scene(apply_overrides(base_raw, [*fixed, *items]), base_label)
        except ConfigError as exc:
            raise _refused(source, point, exc) from None
    return len(seen)


def _refused(source: str, point: Mapping[str, Any], exc: ConfigError) -> ConfigError:
    """The sweep's error for a run whose scene refuses it: the parameter whose key the scene names
    (with the run's other values), else every parameter of the run; the scene's own message."""
    named = [path for path in point if path == exc.key]
    if named:
        others = ", ".join(f"{k} = {v!r}" for k, v in point.items() if k not in named)
        where = f"in {exc.source}" + (f", the run with {others}" if others else "")
        return ConfigError(source, f'parameters."{named[0]}"', f"{exc.message} ({where})")
    run = ", ".join(f"{k} = {v!r}" for k, v in point.items())
    keys = ", ".join(f'parameters."{k}"' for k in point)
    return ConfigError(source, keys, f"the run with {run} is refused: {exc}")


def _record_span(cfg: dict) -> RecordSpan | None:
    """What the scene kind knows of a run's record from the configuration alone
    (:attr:`vlab.scenes.registry.SceneKind.record_span`); None for a kind that knows nothing (its
    runs check the times after solving)."""
    span = KINDS[cfg["kind"]].record_span
    return None if span is None else span(cfg)


def _sets(keys: Sequence[str], path: str) -> bool:
    """Whether ``path`` is one of ``keys`` or lies in a table among them."""
    return any(path == k or path.startswith(k + ".") for k in keys)


def _check_times(source, times, cfg, params, base_label, drawn: Mapping[str, list] | None = None) -> None:
    """Refuse output times outside the record of a run, before anything runs: of the base scene,
    and of every grid value of a varied path that sets the record's ends (combinations of them, a
    few at most); a random one at its smallest and largest draw (the record's end follows each
    key one way: the smallest drawn end is the shortest record)."""
    span = _record_span(cfg)
    if span is None:
        return
    varied = [p for p in params if _sets(span.keys, p.path)]
    choices = [
        p.values if p.distribution is None else sorted({min(drawn[p.path]), max(drawn[p.path])})
        for p in varied
    ]
    for combo in itertools.islice(itertools.product(*choices), 1000):
        point = {p.path: v for p, v in zip(varied, combo)}
        run_cfg = apply_overrides(cfg, list(overrides(source, point)))
        try:
            t0, t1, keys, note = _record_span(run_cfg)
        except (TypeError, ValueError, KeyError, ArithmeticError):
            continue  # a value the scene refuses: the checks of the runs name it
        for i, t in enumerate(times):
            if not t0 <= t <= t1:  # as the runs check it (executors._at_times)
                at = {k: f"{k} = {get(run_cfg, k)!r}" for k in keys if _is_value(run_cfg, k)}
                for p, v in zip(varied, combo):
                    at[p.path] = f"{p.path} = {v!r}"
                    if p.distribution is not None:
                        end = "smallest" if v == min(drawn[p.path]) else "largest"
                        at[p.path] += f" (the {end} of its {len(drawn[p.path])} draws)"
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
