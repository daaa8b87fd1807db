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
The disc's material names a library *template* (``PU15``, ``PU15_maxwell``, ``PU15_prony2``):
its law is the class's, its values the start; the menisci use the template of the same law for
their concentration (``PU10_maxwell``; :mod:`.predict`).
"""

from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from vlab.core.errors import ConfigError

PRESET_FILE = Path(__file__).with_name("classes.toml")
CLASS_KEYS = ("preset", "description", "overrides", "vary")


@dataclass(frozen=True)
class ModelClass:
    """One candidate: scene overrides (dotted key -> value) and its varied parameters."""

    name: str
    overrides: dict = field(default_factory=dict)
    vary: tuple[str, ...] = ()
    description: str = ""

    @property
    def paths(self) -> list[str]:
        return [v.partition("=")[0].strip() for v in self.vary]

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "description": self.description,
            "overrides": dict(self.overrides),
            "vary": list(self.vary),
        }


@functools.cache
def presets() -> dict[str, ModelClass]:
    """The shipped classes (``classes.toml``), read once."""
    raw = tomllib.loads(PRESET_FILE.read_text(encoding="utf-8"))
    return {
        name: ModelClass(name, dict(t["overrides"]), tuple(t["vary"]), t.get("description", ""))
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
        out.append(
            ModelClass(
                name,
                {**base.overrides, **overrides},
                tuple(vary),
                str(t.get("description", base.description)),
            )
        )
    return out
