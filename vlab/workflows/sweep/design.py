"""The runs of a sweep: its grids expanded, or its distributions sampled, each point once with
a stable id (the hash of its override list, so that a rerun finds the runs already done)."""

from __future__ import annotations

import hashlib
import itertools
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vlab.core.errors import ConfigError
from vlab.io.config import override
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


def expand(sweep: Sweep) -> list[Run]:
    """The runs of a sweep, each once (a repeated point, like the centre of a one-at-a-time
    sweep, is one run), in a deterministic order."""
    params = sweep.parameters
    if sweep.mode == "factorial":
        points = [dict(zip(sweep.paths, combo)) for combo in itertools.product(*(p.values for p in params))]
    elif sweep.mode == "one_at_a_time":
        centre = {p.path: p.reference for p in params}
        points = [{**centre, p.path: v} for p in params for v in p.values]
    else:
        draws = {p.path: sample(p, sweep.n, sweep.seed) for p in params}
        points = [{path: draws[path][i] for path in sweep.paths} for i in range(sweep.n)]
    runs, seen = [], set()
    for point in points:
        try:
            items = tuple(override(path, v) for path, v in point.items())
        except ConfigError as exc:
            raise ConfigError(sweep.source, f'parameters."{exc.key}"', exc.message) from None
        rid = run_id(items)
        if rid not in seen:
            seen.add(rid)
            runs.append(Run(rid, point, items))
    return runs
