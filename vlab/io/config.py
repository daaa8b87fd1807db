"""Scene configuration: TOML files, ``extends`` inheritance, ``--set`` overrides, validation.

A scene file is TOML.  ``extends = "base.toml"`` (relative to the file) merges
the file over its base, table by table.  ``--set a.b=value`` overrides any key
by its dotted path before validation, so overrides get exactly the checks the
file gets.  Validation follows a declarative schema of :class:`Field` entries:
unknown keys, missing keys, wrong types and out-of-range values all raise one
:class:`ConfigError` that names the file, the key and the allowed range.
"""

from __future__ import annotations

import copy
import json
import math
import numbers
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vlab.core.errors import ConfigError
from vlab.core.ranges import Range

REQUIRED = object()


@dataclass(frozen=True)
class Field:
    """One configuration key: its type, default, allowed range or choices and meaning."""

    type: str  # "float", "int", "bool", "str", "floats" (list of float), "strs" (list of str), "table"
    default: Any = REQUIRED
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple | None = None
    doc: str = ""
    nullable: bool = False

    @property
    def range(self) -> Range:
        return Range(self.lo, self.hi, self.lo_open, self.hi_open)

    def allowed(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if not self.range.bounded:
            return {
                "float": "a number",
                "int": "an integer",
                "bool": "true or false",
                "str": "a string",
                "floats": "a list of numbers",
                "strs": "a list of strings",
                "table": "a table",
            }.get(self.type, self.type)
        kind = "an integer" if self.type == "int" else "a number"
        return f"{kind} in {self.range.interval()}"

    def check(self, value: Any, source: str, key: str) -> Any:
        if value is None and self.nullable:
            return None
        t = self.type
        if t == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(source, key, f"expected {self.allowed()}, got {value!r}")
            value = float(value)
            if not math.isfinite(value):
                raise ConfigError(source, key, f"expected a finite number, got {value!r}")
            self._range(value, source, key)
        elif t == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(source, key, f"expected {self.allowed()}, got {value!r}")
            self._range(value, source, key)
        elif t == "bool":
            if not isinstance(value, bool):
                raise ConfigError(source, key, f"expected true or false, got {value!r}")
        elif t == "str":
            if not isinstance(value, str):
                raise ConfigError(source, key, f"expected {self.allowed()}, got {value!r}")
        elif t == "floats":
            if not isinstance(value, list) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
            ):
                raise ConfigError(source, key, f"expected a list of numbers, got {value!r}")
            value = [float(v) for v in value]
            for i, v in enumerate(value):
                if not math.isfinite(v):
                    raise ConfigError(source, f"{key}[{i}]", f"expected a finite number, got {v!r}")
                self._range(v, source, f"{key}[{i}]")
        elif t == "strs":
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise ConfigError(source, key, f"expected a list of strings, got {value!r}")
            value = list(value)
        elif t == "table":
            if not isinstance(value, dict):
                raise ConfigError(source, key, f"expected a table, got {value!r}")
        if self.choices is not None and value not in self.choices:
            raise ConfigError(source, key, f"{value!r} is not allowed; expected {self.allowed()}")
        return value

    def _range(self, v: float, source: str, key: str) -> None:
        if v not in self.range:
            raise ConfigError(source, key, f"{v!r} is outside the allowed range: {self.allowed()}")


Schema = Mapping[str, "Field | Schema"]


def validate(data: Mapping[str, Any], schema: Schema, source: str, prefix: str = "") -> dict:
    """Check ``data`` against ``schema``; return it with defaults filled in."""
    out: dict[str, Any] = {}
    for key in data:
        if key not in schema:
            path = prefix + key
            known = ", ".join(sorted(schema))
            raise ConfigError(source, path, f"unknown key; allowed here: {known}")
    for key, spec in schema.items():
        path = prefix + key
        if isinstance(spec, Field):
            if key in data:
                out[key] = spec.check(data[key], source, path)
            elif spec.default is REQUIRED:
                raise ConfigError(source, path, f"missing required key ({spec.allowed()})")
            else:
                out[key] = copy.deepcopy(spec.default)
        else:
            sub = data.get(key, {})
            if not isinstance(sub, dict):
                raise ConfigError(source, path, f"expected a table [{path}], got {sub!r}")
            out[key] = validate(sub, spec, source, path + ".")
    return out


def deep_merge(base: dict, over: Mapping) -> dict:
    """``over`` merged into a copy of ``base``, table by table."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def read_toml(path: Path, _chain: tuple[Path, ...] = ()) -> dict:
    """Read a TOML file and resolve its ``extends`` chain."""
    path = Path(path)
    src = str(path)
    if path.resolve() in _chain:
        raise ConfigError(
            src,
            "extends",
            "circular extends chain: " + " -> ".join(str(p) for p in _chain + (path.resolve(),)),
        )
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(src, "", "file not found") from None
    except OSError as exc:
        raise ConfigError(src, "", f"cannot read the file: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(src, "", f"malformed TOML: {exc}") from None
    base_name = data.pop("extends", None)
    if base_name is None:
        return data
    if not isinstance(base_name, str):
        raise ConfigError(src, "extends", f"expected a file name, got {base_name!r}")
    base = read_toml(path.parent / base_name, _chain + (path.resolve(),))
    return deep_merge(base, data)


def parse_override(item: str) -> tuple[list[str], Any]:
    """``a.b.c=value`` -> (["a", "b", "c"], value); the value is read as TOML, else a string."""
    if "=" not in item:
        raise ConfigError("--set", item, "expected KEY=VALUE with a dotted key, e.g. material.E_MPa=0.4")
    key, raw = item.split("=", 1)
    key = key.strip()
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise ConfigError("--set", key, "empty key or empty part in the dotted path")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return parts, value


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    out = copy.deepcopy(data)
    for item in overrides:
        parts, value = parse_override(item)
        node = out
        for p in parts[:-1]:
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ConfigError("--set", ".".join(parts), f"{p!r} is not a table")
            node = nxt
        node[parts[-1]] = value
    return out


def get(data: Mapping, dotted: str) -> Any:
    node: Any = data
    for p in dotted.split("."):
        node = node[p]
    return node


def toml_literal(value: Any) -> str:
    """``value`` as a TOML literal that :func:`vlab.config.parse_override` reads back exactly."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string: JSON's escapes are TOML's
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as a TOML value")


def override(path: str, value: Any) -> str:
    """A ``--set`` item for ``path = value``, checked to read back as exactly ``value``."""
    item = f"{path}={toml_literal(value)}"
    back = parse_override(item)[1]
    if back != value or type(back) is not type(value):
        raise ConfigError("", path, f"the value {value!r} does not survive --set formatting ({item!r})")
    return item
