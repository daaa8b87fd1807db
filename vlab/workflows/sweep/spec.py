"""Sweep files: their schema, the parameters they vary and the checks of every dotted path
against the base scene.

A sweep file (TOML) names a base scene and the dotted scene paths to vary (the
paths of ``vlab run --set``), as grids or as seeded random samples::

    base = "../model_G.toml"          # relative to the sweep file
    mode = "factorial"                # "one_at_a_time" | "factorial" | "random"
    description = "..."               # optional
    scheduler = ""                    # optional: a Dask scheduler address ("tcp://host:8786")
    workers = 4                       # optional: local processes (default: the CPUs)

    [fixed]                           # optional: set in every run, not varied
    "load.t_end_s" = 12.0

    [parameters]                      # grids (one_at_a_time, factorial):
    "meniscus.E_MPa" = { factors = [0.5, 1.0, 2.0] }        # x the base value (or reference = ..)
    "meniscus.k_mm4_Ns" = { values = [12.25, 22.5, 45.0] }  # or a bare list [..]
    # random: { distribution = "lognormal", median = 0.4, cv = 0.1 } | "normal" (mean, sd)
    #         | "uniform" / "loguniform" (low, high) | "integers" (low, high, inclusive)

    [random]                          # mode = "random" only
    n = 50
    seed = 7

    [output]
    times_s = [0.8, 1.72, 2.5, 3.5, 5.0, 12.0]   # omitted: every output time of the runs
    format = "csv"                                # or "parquet" (needs pyarrow)

``one_at_a_time`` varies each parameter alone, the others at their reference
(base) values, the shared centre point once; ``factorial`` runs the full
product; ``random`` draws ``n`` samples, each parameter from its own stream
seeded by (seed, path), so adding a parameter leaves the others' samples as
they were.

Before anything runs, every dotted path is checked against the base scene, every grid value
and every draw against the scene's field at its path (type, allowed range), and the scenes of
the runs are resolved as their runs resolve them, nothing solved (every run of a sweep of up to
:data:`~.checks.MAX_RESOLVES` runs; of a larger one, runs that take every grid value, then the
first ones): a value the scene refuses is a ConfigError naming the sweep file, the parameter and
the scene's own message, and nothing runs.  A run whose solve fails (or, beyond the resolved
runs, whose values the scene refuses only together) is recorded as a failure, and the sweep goes
on.
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vlab.core.errors import ConfigError, ScenePathError
from vlab.io.config import Field, apply_overrides, display_path, get, override, read_toml, validate
from vlab.io.output import config_hash
from vlab.rig.library import scene_value
from vlab.workflows import runner
from vlab.workflows.sweep.checks import _check_representable, _check_runs, _check_times, _check_values
from vlab.workflows.sweep.design import draws

MODES = ("one_at_a_time", "factorial", "random")
FORMATS = ("csv", "parquet")
MAX_RUNS = 100_000  # runs of one sweep (each a part file; the shipped sweep has 25)
MAX_ROWS = 10_000_000  # rows of the results table: runs x output times


class _Scalars(Field):
    """A non-empty list of TOML scalars (numbers, strings, booleans): the values of a grid."""

    def allowed(self) -> str:
        return "a non-empty list of numbers, strings or booleans"

    def check(self, value: Any, source: str, key: str) -> Any:
        if value is None and self.nullable:
            return None
        if not isinstance(value, list) or not value:
            raise ConfigError(source, key, f"expected {self.allowed()}, got {value!r}")
        for i, v in enumerate(value):
            if not isinstance(v, (bool, int, float, str)):
                raise ConfigError(source, f"{key}[{i}]", f"expected a number, string or boolean, got {v!r}")
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(source, f"{key}[{i}]", f"expected a finite number, got {v!r}")
        return list(value)


SWEEP_SCHEMA = {
    "description": Field("str", "", doc="what the sweep is for"),
    "base": Field("str", doc="the base scene file, relative to the sweep file"),
    "mode": Field(
        "str", choices=MODES, doc="grids one at a time, the full factorial grid, or random samples"
    ),
    "scheduler": Field("str", "", doc="Dask scheduler address; empty: a local process pool"),
    "workers": Field(
        "int",
        None,
        lo=1,
        hi=4096,
        nullable=True,
        doc="local worker processes (default: the CPUs; 1: serial, in-process)",
    ),
    "fixed": Field("table", {}, doc="dotted scene path = value, set in every run"),
    "parameters": Field("table", doc="dotted scene path = a grid or a distribution"),
    "random": {
        "n": Field("int", None, lo=1, hi=10_000_000, nullable=True, doc="number of samples"),
        "seed": Field("int", 0, lo=0, doc="seed of the samples"),
    },
    "output": {
        "times_s": Field(
            "floats",
            None,
            lo=0.0,
            nullable=True,
            doc="times the table keeps (interpolated); default: every output time",
        ),
        "format": Field("str", "csv", choices=FORMATS, doc="table format ('parquet' needs pyarrow)"),
    },
}

GRID_SCHEMA = {
    "values": _Scalars("scalars", None, nullable=True, doc="the values"),
    "factors": Field(
        "floats", None, lo=0.0, lo_open=True, nullable=True, doc="multiples of the reference value"
    ),
    "reference": Field(
        "float", None, nullable=True, doc="the reference value (default: the base scene's value)"
    ),
}

_POSITIVE = Field("float", lo=0.0, lo_open=True)
DISTRIBUTIONS = {
    "lognormal": {
        "median": _POSITIVE,
        "cv": Field("float", lo=0.0, hi=10.0, lo_open=True, doc="coefficient of variation (sd / mean)"),
    },
    "normal": {"mean": Field("float"), "sd": _POSITIVE},
    "uniform": {"low": Field("float"), "high": Field("float")},
    "loguniform": {"low": _POSITIVE, "high": _POSITIVE},
    "integers": {"low": Field("int"), "high": Field("int")},
}
_SPEC_KEYS = {"values", "factors", "reference", "distribution"}


@dataclass(frozen=True)
class Parameter:
    """One varied dotted scene path: grid values, or a distribution with its arguments."""

    path: str
    values: tuple = ()
    distribution: str | None = None
    args: Mapping[str, Any] = field(default_factory=dict)
    reference: Any = None  # the value it keeps in the other lines of a one-at-a-time sweep

    def as_dict(self) -> dict:
        if self.distribution is not None:
            return {"distribution": self.distribution, **self.args}
        return {"values": list(self.values), "reference": self.reference}


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file."""

    source: str
    base: Path
    mode: str
    parameters: tuple[Parameter, ...]
    fixed: tuple[str, ...]  # ``--set`` items applied to every run
    times_s: tuple[float, ...] | None
    format: str
    n: int | None
    seed: int
    scheduler: str
    workers: int | None
    description: str
    base_config: dict  # the base scene resolved with the fixed settings
    base_label: str = ""  # the base scene's path as written into outputs (relative, as given)

    @property
    def paths(self) -> list[str]:
        return [p.path for p in self.parameters]

    @property
    def fingerprint(self) -> str:
        """What the part files of an output folder must share to be reused."""
        return config_hash(
            {
                "base": self.base_config,
                "paths": self.paths,
                "times_s": None if self.times_s is None else list(self.times_s),
            }
        )

    def as_dict(self) -> dict:
        return {
            "source": self.source,
            "base": self.base_label or display_path(self.base),
            "mode": self.mode,
            "description": self.description,
            "fixed": list(self.fixed),
            "parameters": {p.path: p.as_dict() for p in self.parameters},
            "random": {"n": self.n, "seed": self.seed} if self.mode == "random" else None,
            "output": {
                "times_s": None if self.times_s is None else list(self.times_s),
                "format": self.format,
            },
            "fingerprint": self.fingerprint,
        }


def _flatten(table: Mapping, prefix: str = "", is_leaf: Callable[[Any], bool] | None = None):
    for key, value in table.items():
        path = prefix + key
        if isinstance(value, dict) and value and not (is_leaf and is_leaf(value)):
            yield from _flatten(value, path + ".", is_leaf)
        else:
            yield path, value


def _is_spec(value: dict) -> bool:
    return bool(set(value) & _SPEC_KEYS) or not all(isinstance(v, dict) for v in value.values())


def _scene_value(cfg: dict, path: str, source: str, key: str, base: Path) -> Any:
    """The base scene's value at ``path`` (null ones from the named library material); a
    ConfigError naming the sweep key if ``path`` names no value of the scene."""
    if path == "kind":
        raise ConfigError(source, key, "the scene kind cannot be varied; make one sweep per kind")
    try:
        return scene_value(cfg, path)
    except ScenePathError as exc:
        if exc.problem == "table":
            raise ConfigError(source, key, str(exc)) from None
        raise ConfigError(
            source, key, f"unknown scene path {path!r} for {base.name}; allowed {exc.where}: {exc.allowed}"
        ) from None


def _normalise(value: Any, base_value: Any) -> Any:
    """An integer where the scene holds a float becomes that float (one literal per value)."""
    if isinstance(base_value, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def _grid_parameter(path: str, spec: dict, cfg: dict, sweep: dict, source: str, base: Path) -> Parameter:
    key = f'parameters."{path}"'
    if "distribution" in spec:
        raise ConfigError(
            source,
            f"{key}.distribution",
            f"distributions need mode = 'random'; mode {sweep['mode']!r} takes "
            "values = [...] or factors = [...]",
        )
    spec = validate(spec, GRID_SCHEMA, source, key + ".")
    default = _scene_value(cfg, path, source, key, base)
    base_value = get(cfg, path)  # the scene's own value: None where the library material gives it
    if (spec["values"] is None) == (spec["factors"] is None):
        raise ConfigError(source, key, "give either values = [...] or factors = [...] (not both)")
    reference = spec["reference"]
    if reference is None:
        reference = default
        if isinstance(reference, int) and not isinstance(reference, bool) and base_value is None:
            reference = float(reference)
    if spec["factors"] is not None:
        if not spec["factors"]:
            raise ConfigError(source, f"{key}.factors", "expected a non-empty list of numbers in (0, inf)")
        if not isinstance(reference, float):
            what = "null" if reference is None else repr(reference)
            raise ConfigError(
                source,
                f"{key}.factors",
                f"factors multiply a real-valued reference; the base scene's {path} is {what}: "
                "give reference = <number>, or values = [...]",
            )
        values = [reference * f for f in spec["factors"]]
    else:
        values = [_normalise(v, base_value) for v in spec["values"]]
    for i, v in enumerate(values):
        if v in values[:i]:
            raise ConfigError(source, key, f"duplicate value {v!r}")
    if sweep["mode"] == "one_at_a_time" and reference is None:
        raise ConfigError(
            source,
            f"{key}.reference",
            f"the base scene leaves {path} unset (null); one_at_a_time keeps each "
            "parameter at its reference in the other lines: give reference = <value>",
        )
    if reference is not None:
        reference = _normalise(reference, base_value)
    return Parameter(path, tuple(values), reference=reference)


def _random_parameter(path: str, spec: dict, cfg: dict, source: str, base: Path) -> Parameter:
    key = f'parameters."{path}"'
    if "distribution" not in spec:
        raise ConfigError(
            source, key, "mode = 'random' needs distribution = one of " + ", ".join(map(repr, DISTRIBUTIONS))
        )
    dist_field = Field("str", choices=tuple(DISTRIBUTIONS))
    dist = dist_field.check(spec["distribution"], source, f"{key}.distribution")
    args = validate(spec, {"distribution": dist_field, **DISTRIBUTIONS[dist]}, source, key + ".")
    args.pop("distribution")
    _scene_value(cfg, path, source, key, base)
    if "high" in args and not args["high"] > args["low"]:
        raise ConfigError(
            source,
            f"{key}.high",
            f"{args['high']!r} is outside the allowed range: a number above low = {args['low']!r}",
        )
    _check_representable(dist, args, source, key)
    return Parameter(path, distribution=dist, args=args)


def load_sweep(path: Path | str) -> Sweep:
    """Read and validate a sweep file, and check it against the base scene before anything runs:
    every path, every grid value and draw, the output times and the runs' scenes (module
    docstring); a ConfigError naming the file and the key if anything is refused."""
    path = Path(path)
    source = display_path(path)
    raw = read_toml(path)
    data = validate(raw, SWEEP_SCHEMA, source)
    mode = data["mode"]
    base_label = display_path(path.parent / data["base"])
    base = (path.parent / data["base"]).resolve()
    if not base.is_file():
        raise ConfigError(source, "base", f"{base_label}: file not found")
    if mode != "random" and "random" in raw:
        raise ConfigError(source, "random", f"[random] is for mode = 'random', not {mode!r}")
    if mode == "random" and data["random"]["n"] is None:
        raise ConfigError(
            source, "random.n", "missing required key for mode = 'random' (an integer in [1, inf))"
        )

    base_raw = read_toml(base)  # read once: the base, the fixed settings and the runs' checks
    base_cfg = runner.validate_scene(apply_overrides(base_raw, []), base_label)
    fixed: list[str] = []
    fixed_paths = []
    for fpath, value in _flatten(data["fixed"]):
        key = f'fixed."{fpath}"'
        _scene_value(base_cfg, fpath, source, key, base)
        try:
            fixed.append(override(fpath, value))
        except (TypeError, ConfigError):
            raise ConfigError(source, key, f"expected a TOML value, got {value!r}") from None
        fixed_paths.append(fpath)
    try:
        cfg = runner.validate_scene(apply_overrides(base_raw, fixed), base_label)
    except ConfigError as exc:
        if exc.key in fixed_paths:
            raise ConfigError(source, f'fixed."{exc.key}"', exc.message) from None
        raise

    specs = list(_flatten(data["parameters"], is_leaf=_is_spec))
    if not specs:
        raise ConfigError(source, "parameters", "no parameters to vary: give at least one dotted scene path")
    params = []
    for ppath, spec in specs:
        key = f'parameters."{ppath}"'
        if ppath in fixed_paths:
            raise ConfigError(source, key, "is also set in [fixed]: vary it or fix it, not both")
        if isinstance(spec, list):
            spec = {"values": spec}
        if not isinstance(spec, dict):
            raise ConfigError(
                source,
                key,
                "expected a table, e.g. { values = [...] }, { factors = [...] } "
                f"or {{ distribution = ... }}, got {spec!r}",
            )
        if mode == "random":
            params.append(_random_parameter(ppath, spec, cfg, source, base))
        else:
            params.append(_grid_parameter(ppath, spec, cfg, data, source, base))

    out = data["output"]
    times = out["times_s"]
    if times is not None:
        if not times:
            raise ConfigError(
                source, "output.times_s", "expected a non-empty list of times (or leave it out)"
            )
        for i, t in enumerate(times):
            if t in times[:i]:
                raise ConfigError(source, f"output.times_s[{i}]", f"duplicate time {t!r}")
        times = tuple(times)
    _check_size(source, mode, params, data, times, cfg, base_label)
    if out["format"] == "parquet" and importlib.util.find_spec("pyarrow") is None:
        raise ConfigError(
            source,
            "output.format",
            "'parquet' needs pyarrow, which is not installed: "
            "pip install 'vlab[parquet]', or use format = 'csv'",
        )
    drawn = draws(params, data["random"]["n"], data["random"]["seed"]) if mode == "random" else None
    _check_values(source, cfg, params, drawn, base_label)
    if times is not None:
        _check_times(source, times, cfg, params, base_label, drawn)
    _check_runs(source, base_raw, base_label, fixed, mode, params, drawn)
    return Sweep(
        source,
        base,
        mode,
        tuple(params),
        tuple(fixed),
        times,
        out["format"],
        data["random"]["n"],
        data["random"]["seed"],
        data["scheduler"],
        data["workers"],
        data["description"],
        cfg,
        base_label,
    )


def n_runs(mode: str, params: list[Parameter], n: int | None) -> int:
    """The runs a sweep plans, before they are expanded: the grid's product (factorial), the sum
    of the lines (one at a time: an upper bound, the shared centre counted per line), or ``n``."""
    if mode == "factorial":
        return math.prod(len(p.values) for p in params)
    if mode == "one_at_a_time":
        return sum(len(p.values) for p in params)
    return int(n or 0)


def _check_size(source, mode, params, data, times, cfg, base_label) -> None:
    """Refuse, before anything is expanded or run, a sweep of more than :data:`MAX_RUNS` runs or
    a results table of more than :data:`MAX_ROWS` rows, naming the keys and the estimate."""
    runs = n_runs(mode, params, data["random"]["n"])
    key = "random.n" if mode == "random" else "parameters"
    if runs > MAX_RUNS:
        what = (
            f"random.n = {runs}"
            if mode == "random"
            else " x ".join(f'{len(p.values)} values of "{p.path}"' for p in params)
        )
        raise ConfigError(
            source, key, f"{what}: {runs:.3g} runs; the budget is {MAX_RUNS:.0e} runs per sweep"
        )
    est = runner.check_budget(cfg, base_label)
    per_run = len(times) if times is not None else (est.samples if est is not None else 0)
    if runs * per_run > MAX_ROWS:
        raise ConfigError(
            source,
            f"{key}, output.times_s",
            f"{runs} runs x {per_run} output times = {runs * per_run:.3g} rows of results; the budget is "
            f"{MAX_ROWS:.0e} rows (give output.times_s, or fewer runs)",
        )
