"""The runs of a sweep: its grids expanded, or its distributions sampled, each point once with
a stable id (the hash of its override list, so that a rerun finds the runs already done)."""

from __future__ import annotations

import hashlib
import itertools
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from vlab.core.errors import ConfigError
from vlab.io.config import override

if TYPE_CHECKING:  # spec's checks expand points with this module's functions
    from vlab.workflows.sweep.spec import Parameter, Sweep

RUN_ID_LENGTH = 12  # hex digits of the sha256 of the sorted override list


@dataclass(frozen=True)
class Run:
    """One virtual experiment of a sweep: its values by dotted path, and its id."""

    run_id: str
    values: Mapping[str, Any]
    overrides: tuple[str, ...]  # the varied values as ``--set`` items


def run_id(overrides: Iterable[str]) -> str:
    """A stable id of a run: the sha256 of its sorted override list."""
    text = "\n".join(sorted(overrides))
    return hashlib.sha256(text.encode()).hexdigest()[:RUN_ID_LENGTH]


def _path_stream(seed: int, path: str) -> np.random.Generator:
    """The random stream of one parameter: seeded by (seed, the path)."""
    salt = int.from_bytes(hashlib.sha256(path.encode()).digest()[:8], "little")
    return np.random.default_rng([seed, salt])


def sample(param: Parameter, n: int, seed: int) -> list:
    """``n`` draws of a random parameter (plain Python numbers)."""
    rng = _path_stream(seed, param.path)
    a = param.args
    d = param.distribution
    if d == "lognormal":
        sigma = math.sqrt(math.log1p(a["cv"] ** 2))
        x = a["median"] * np.exp(sigma * rng.standard_normal(n))
    elif d == "normal":
        x = rng.normal(a["mean"], a["sd"], n)
    elif d == "uniform":
        x = rng.uniform(a["low"], a["high"], n)
    elif d == "loguniform":
        x = np.exp(rng.uniform(math.log(a["low"]), math.log(a["high"]), n))
    elif d == "integers":
        return [int(v) for v in rng.integers(a["low"], a["high"], size=n, endpoint=True)]
    else:
        raise ValueError(f"unknown distribution {d!r}")
    return [float(v) for v in x]


def draws(params: Sequence[Parameter], n: int, seed: int) -> dict[str, list]:
    """The ``n`` draws of every random parameter, by path."""
    return {p.path: sample(p, n, seed) for p in params if p.distribution is not None}


def points(mode: str, params: Sequence[Parameter], drawn: Mapping[str, list] | None = None) -> Iterator[dict]:
    """The points of a sweep (values by path) in run order, made as they are asked for; a repeated
    point (the centre of a one-at-a-time sweep) comes once per line.  ``drawn``: the random
    parameters' :func:`draws`."""
    paths = [p.path for p in params]
    if mode == "factorial":
        for combo in itertools.product(*(p.values for p in params)):
            yield dict(zip(paths, combo))
    elif mode == "one_at_a_time":
        centre = {p.path: p.reference for p in params}
        for p in params:
            for v in p.values:
                yield {**centre, p.path: v}
    else:
        n = len(drawn[paths[0]]) if paths else 0
        for i in range(n):
            yield {path: drawn[path][i] for path in paths}


def overrides(source: str, point: Mapping[str, Any]) -> tuple[str, ...]:
    """A point's values as ``--set`` items (a ConfigError naming the sweep's key for a value that
    does not survive the formatting)."""
    try:
        return tuple(override(path, v) for path, v in point.items())
    except ConfigError as exc:
        raise ConfigError(source, f'parameters."{exc.key}"', exc.message) from None


def expand(sweep: Sweep) -> list[Run]:
    """The runs of a sweep, each once (a repeated point, like the centre of a one-at-a-time
    sweep, is one run), in a deterministic order."""
    drawn = draws(sweep.parameters, sweep.n, sweep.seed) if sweep.mode == "random" else None
    runs, seen = [], set()
    for point in points(sweep.mode, sweep.parameters, drawn):
        items = overrides(sweep.source, point)
        rid = run_id(items)
        if rid not in seen:
            seen.add(rid)
            runs.append(Run(rid, point, items))
    return runs
