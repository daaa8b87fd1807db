"""Candidate model classes: a name, scene overrides and the parameters the class varies.

The presets (``elastic``, ``maxwell``, ``prony2``, ``layered``, ``layered_maxwell``) are the
entries of ``classes.toml`` beside this module, read once.  A study file lists its candidates as
``[classes.NAME]`` tables: an empty table (or ``preset = "maxwell"``) takes a preset, whose
``overrides`` a table may extend and whose ``vary`` it may replace; any other name defines a class
of the user's own (``overrides`` and ``vary`` required)::

    [classes.elastic]                      # the preset
    [classes.maxwell_bonded]               # the preset on a bonded base
    preset = "maxwell"
    overrides = { "disc.base" = "bonded" }
    [classes.mine]
    overrides = { "disc.material" = "PU15_maxwell" }
    vary = ["disc.E0_MPa=0.3:0.02:5", "disc.k_mm4_Ns=25:0.5:2000"]

``vary`` items are the calibration's ``--vary`` syntax, ``PATH=initial:lower:upper[:log|lin]``.

``start_from = "maxwell"`` starts the class's fit where the named class's fit ended (its
parameters of the same path, or of the path ``start_map`` gives, clipped to this class's
bounds; the others at their initial values), so the class runs after that one.  prony2 and
layered_maxwell start from maxwell: their shared parameters at maxwell's optimum, the second
branch (E2 0.1 MPa, tau2 10 s) and the layer factors (1.5, 0.7) at their initial values, not at
the values that would reduce them to maxwell.  On the shipped B data this halves their solves.
The presets' ``start_from`` applies when the named class is in the study; ``start_from = ""``
starts a class at its own initial values.

The disc's material names a library *template* (``PU15``, ``PU15_maxwell``, ``PU15_prony2``):
its law is the class's, its values the start; the menisci use the template of the same law for
their concentration (``PU10_maxwell``; :mod:`.predict`).
"""

from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from vlab.core.errors import ConfigError
from vlab.workflows.pool import prior_cycle

PRESET_FILE = Path(__file__).with_name("classes.toml")
CLASS_KEYS = ("preset", "description", "overrides", "vary", "start_from", "start_map")


@dataclass(frozen=True)
class ModelClass:
    """One candidate: scene overrides (dotted key -> value) and its varied parameters."""

    name: str
    overrides: dict = field(default_factory=dict)
    vary: tuple[str, ...] = ()
    description: str = ""
    start_from: str | None = None
    start_map: dict = field(default_factory=dict)  # this class's path -> the start class's path

    @property
    def paths(self) -> list[str]:
        return vary_paths(self.vary)

    def start(self, varied: list, fitted: dict[str, float] | None) -> dict[str, float] | None:
        """The fit's start from the values ``fitted`` by :attr:`start_from` (None without them):
        each varied parameter (:class:`~vlab.workflows.calibration.varied.Varied`) at the
        fitted value of its own path or its :attr:`start_map` path, clipped to its bounds, else
        at its initial value."""
        if fitted is None:
            return None
        out = {}
        for v in varied:
            src = self.start_map.get(v.path, v.path)
            x = fitted.get(src, v.initial)
            out[v.path] = float(min(max(x, v.lower), v.upper))
        return out

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "description": self.description,
            "overrides": dict(self.overrides),
            "vary": list(self.vary),
            "start_from": self.start_from,
            "start_map": dict(self.start_map),
        }


def vary_paths(vary) -> list[str]:
    """The dotted paths of ``vary`` items (``PATH=initial:lower:upper[:log|lin]``)."""
    return [v.partition("=")[0].strip() for v in vary]


@functools.cache
def presets() -> dict[str, ModelClass]:
    """The shipped classes (``classes.toml``), read once."""
    raw = tomllib.loads(PRESET_FILE.read_text(encoding="utf-8"))
    return {
        name: ModelClass(
            name,
            dict(t["overrides"]),
            tuple(t["vary"]),
            t.get("description", ""),
            t.get("start_from"),
            dict(t.get("start_map", {})),
        )
        for name, t in raw.items()
    }


def parse_classes(table: dict, source: str) -> list[ModelClass]:
    """The study file's ``classes`` table as model classes, in the file's order."""
    if not isinstance(table, dict) or not table:
        raise ConfigError(source, "classes", "expected at least one [classes.NAME] table")
    out = []
    for name, t in table.items():
        key = f"classes.{name}"
        if not isinstance(t, dict):
            raise ConfigError(source, key, f"expected a table, got {t!r}")
        unknown = sorted(set(t) - set(CLASS_KEYS))
        if unknown:
            raise ConfigError(source, f"{key}.{unknown[0]}", f"unknown key; allowed: {', '.join(CLASS_KEYS)}")
        preset_name = t.get("preset", name if name in presets() else None)
        if preset_name is not None and preset_name not in presets():
            raise ConfigError(
                source,
                f"{key}.preset",
                f"{preset_name!r} is not a preset; the presets: {', '.join(presets())}",
            )
        base = presets()[preset_name] if preset_name else ModelClass(name)
        overrides = t.get("overrides", {})
        vary = t.get("vary", list(base.vary))
        if not isinstance(overrides, dict):
            raise ConfigError(
                source, f"{key}.overrides", f"expected a table of dotted keys, got {overrides!r}"
            )
        if not isinstance(vary, list) or not vary or not all(isinstance(v, str) for v in vary):
            raise ConfigError(
                source,
                f"{key}.vary",
                "expected a non-empty list of 'PATH=initial:lower:upper[:log|lin]' strings",
            )
        if preset_name is None and not overrides:
            raise ConfigError(source, f"{key}.overrides", "a class of your own needs its scene overrides")
        start_from = t.get("start_from", base.start_from)
        if start_from is not None and not isinstance(start_from, str):
            raise ConfigError(source, f"{key}.start_from", f"expected a class name, got {start_from!r}")
        start_from = start_from or None  # "": its own initial values
        paths = vary_paths(vary)
        # a preset's map, for the paths the table still varies
        start_map = t.get("start_map", {k: v for k, v in base.start_map.items() if k in paths})
        if "start_map" in t and start_from is None:
            raise ConfigError(source, f"{key}.start_map", "a start_map needs a start_from class")
        if not isinstance(start_map, dict) or not all(
            isinstance(v, str) and k in paths for k, v in start_map.items()
        ):
            raise ConfigError(
                source,
                f"{key}.start_map",
                f"expected a table from this class's varied paths ({', '.join(paths)}) to paths "
                f"of the start_from class, got {start_map!r}",
            )
        out.append(
            ModelClass(
                name,
                {**base.overrides, **overrides},
                tuple(vary),
                str(t.get("description", base.description)),
                start_from,
                dict(start_map),
            )
        )
    return _resolve_starts(out, table, source)


def _resolve_starts(classes: list[ModelClass], table: dict, source: str) -> list[ModelClass]:
    """Check each ``start_from``: a class of the study other than itself, with no cycle, whose
    varied paths hold every ``start_map`` value; a preset's that names a class not in the study
    is dropped (the class starts at its own initial values)."""
    by_name = {c.name: c for c in classes}
    out = []
    for c in classes:
        if c.start_from is not None and c.start_from not in by_name:
            if "start_from" in table[c.name]:
                raise ConfigError(
                    source,
                    f"classes.{c.name}.start_from",
                    f"{c.start_from!r} is not a class of this study; its classes: "
                    f"{', '.join(sorted(by_name))}",
                )
            c = replace(c, start_from=None, start_map={})
        if c.start_from is not None:
            theirs = by_name[c.start_from].paths
            bad = sorted(v for v in c.start_map.values() if v not in theirs)
            if bad:
                raise ConfigError(
                    source,
                    f"classes.{c.name}.start_map",
                    f"{', '.join(bad)}: not varied by {c.start_from!r}; it varies {', '.join(theirs)}",
                )
        out.append(c)
    index = {c.name: i for i, c in enumerate(out)}
    cycle = prior_cycle([index.get(c.start_from) for c in out])
    if cycle is not None:
        c = out[cycle]
        key = f"classes.{c.name}.start_from"
        raise ConfigError(source, key, f"{c.start_from!r}: the starts form a cycle")
    return out
