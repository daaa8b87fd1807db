"""Scene configuration: TOML files, ``extends`` inheritance, ``--set`` overrides, validation.

A scene file is TOML.  ``extends = "base.toml"`` (relative to the file) merges
the file over its base, table by table.  ``--set a.b=value`` overrides any key
by its dotted path before validation, so overrides get exactly the checks the
file gets.  Validation follows a declarative schema of :class:`Field` entries:
unknown keys, missing keys, wrong types and out-of-range values all raise one
:class:`ConfigError` that names the file, the key and the allowed range.

Every file vlab reads goes through :func:`read_text_file`: it must be a regular file (not a
FIFO, a device or a folder: opened without blocking), at most its stated size
(:data:`MAX_TOML_BYTES` for scene, sweep and study files, :data:`MAX_CSV_BYTES` for
measurement and force files) and UTF-8 text without NUL bytes; the error names the file and the
problem, never the content.  An ``extends`` chain is at most :data:`MAX_EXTENDS` files deep.
Paths in messages are as given, or relative to the working directory (:func:`display_path`).
"""

from __future__ import annotations

import copy
import json
import math
import numbers
import os
import stat
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vlab.core.errors import ConfigError, InputFileError
from vlab.core.ranges import Range

REQUIRED = object()

MAX_TOML_BYTES = 1 << 20  # 1 MiB: a scene, sweep or study file (the shipped ones are < 4 KiB)
MAX_CSV_BYTES = 64 << 20  # 64 MiB: a measurement or force file (12 s at 10 kHz in volts is ~15 MiB)
MAX_EXTENDS = 16  # files in an extends chain (the shipped scenes use 2)


def display_path(path: Path | str) -> str:
    """``path`` as vlab writes it into outputs and messages: as given when relative, else relative
    to the working directory (with ``..`` where it lies outside it); never absolute, so that no
    output names a folder of the user's machine (the one exception: a path on another drive of a
    Windows machine, which has no relative form)."""
    text = os.path.normpath(str(path))
    if os.path.isabs(text):
        try:
            return os.path.relpath(text)
        except ValueError:  # another drive (Windows)
            return text
    return text


def display_argument(arg: str) -> str:
    """A command-line argument as a record writes it: every absolute path in it (the whole
    argument, the value of ``KEY=VALUE`` or ``--opt=VALUE``, each item of a comma-separated
    list) by :func:`display_path`, the rest unchanged."""
    head, tail = "", arg
    if not os.path.isabs(arg) and "=" in arg:
        key, _, tail = arg.partition("=")
        head = key + "="
    parts = tail.split(",")
    if not any(os.path.isabs(p) for p in parts):
        return arg
    return head + ",".join(display_path(p) if os.path.isabs(p) else p for p in parts)


_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _not_regular(mode: int) -> str:
    what = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    return f"is {what}, not a regular file"


def read_text_file(
    path: Path | str, limit_bytes: int, what: str = "file", fail: Callable[[str], Exception] | None = None
) -> str:
    """The text of a regular file of at most ``limit_bytes`` bytes, UTF-8 without NUL bytes.

    Anything else raises ``fail(problem)`` (default :class:`InputFileError` naming the file):
    a missing or unreadable file, a FIFO, device or folder (opened without blocking, so a FIFO
    never hangs), a larger file, binary content.  The problem never quotes the content."""
    label = display_path(path)
    fail = fail or (lambda problem: InputFileError(f"{label}: {problem}"))
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise fail("file not found") from None
    except OSError as exc:
        raise fail(f"cannot read the file: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise fail(f"{_not_regular(st.st_mode)}; expected a {what}")
        if st.st_size > limit_bytes:
            raise fail(f"{st.st_size} bytes, more than the {limit_bytes} bytes allowed for a {what}")
        chunks, size = [], 0
        while size <= limit_bytes:
            chunk = os.read(fd, min(1 << 20, limit_bytes + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise fail(f"cannot read the file: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if size > limit_bytes:  # a file that grew, or a /proc-like file reporting size 0
        raise fail(f"more than the {limit_bytes} bytes allowed for a {what}")
    data = b"".join(chunks)
    if b"\0" in data:
        raise fail(f"binary content (NUL bytes); expected a {what} (UTF-8 text)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise fail(f"not UTF-8 text (byte {exc.start}); expected a {what}") from None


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


def read_toml(path: Path, _chain: tuple[tuple[Path, str], ...] = ()) -> dict:
    """Read a TOML file and resolve its ``extends`` chain (at most :data:`MAX_EXTENDS` files)."""
    path = Path(path)
    src = display_path(path)
    try:
        ident = path.resolve()
    except (OSError, RuntimeError):  # a symlink loop
        raise ConfigError(src, "", "cannot read the file: a symbolic link loop") from None
    if ident in [c[0] for c in _chain]:
        names = [c[1] for c in _chain] + [src]
        raise ConfigError(src, "extends", "circular extends chain: " + " -> ".join(names))
    if len(_chain) >= MAX_EXTENDS:
        raise ConfigError(
            src, "extends", f"the extends chain is longer than {MAX_EXTENDS} files (allowed: 1-{MAX_EXTENDS})"
        )
    text = read_text_file(path, MAX_TOML_BYTES, "TOML file", lambda problem: ConfigError(src, "", problem))
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(src, "", f"malformed TOML: {exc}") from None
    base_name = data.pop("extends", None)
    if base_name is None:
        return data
    if not isinstance(base_name, str) or not base_name:
        raise ConfigError(src, "extends", f"expected a file name, got {base_name!r}")
    base = read_toml(path.parent / base_name, _chain + ((ident, src),))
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
    """``--set`` items applied in order; an inline table (``meniscus={r_inner_mm=11.0}``) is
    merged key by key into the table it names, so the table's other keys stay as they were."""
    out = copy.deepcopy(data)
    for item in overrides:
        parts, value = parse_override(item)
        node = out
        for p in parts[:-1]:
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ConfigError("--set", ".".join(parts), f"{p!r} is not a table")
            node = nxt
        old = node.get(parts[-1])
        if isinstance(value, dict) and isinstance(old, dict):
            node[parts[-1]] = deep_merge(old, value)
        else:
            node[parts[-1]] = value
    return out


def schema_field(schema: Mapping, dotted: str) -> Field | None:
    """The :class:`Field` a schema declares at a dotted key (None where it declares none, or a
    table)."""
    node: Any = schema
    for part in dotted.split("."):
        node = node.get(part) if isinstance(node, Mapping) else None
    return node if isinstance(node, Field) else None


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
