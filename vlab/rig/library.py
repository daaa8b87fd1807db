"""The rig's material library: named parameter sets, overridable per scene.

The library is the TOML file ``materials.toml`` beside this module; each entry
cites where its numbers come from.  :func:`material_parameters` returns an
entry with a scene's overrides applied (:func:`vlab.physics.materials.from_parameters` makes the law).
"""

from __future__ import annotations

import tomllib
from functools import cache
from pathlib import Path

from vlab.core.errors import MaterialLookupError, ParameterError, ScenePathError
from vlab.physics.materials import check_keys, from_parameters

LIBRARY = Path(__file__).with_name("materials.toml")


@cache
def library(path: Path = LIBRARY) -> dict[str, dict]:
    """The library's entries, each checked against the laws it names: every key must be a
    parameter of its solid or permeability law and the material must build."""
    with open(path, "rb") as f:
        entries = tomllib.load(f)
    for name, params in entries.items():
        try:
            check_keys(params)
            from_parameters(params)
        except ParameterError as exc:
            raise ParameterError(exc.key, f"{path.name}: [{name}] {exc}") from None
    return entries


def library_value(cfg: dict, path: str):
    """The value behind a scene key left null because it comes from the section's named library
    material (``disc.E_MPa`` with ``disc.material = "PU15"``); None if there is no such value."""
    parent, _, leaf = path.rpartition(".")
    section = cfg
    for part in parent.split(".") if parent else []:
        section = section.get(part, {}) if isinstance(section, dict) else {}
    if not isinstance(section, dict) or not isinstance(section.get("material"), str):
        return None
    try:
        return material_parameters(section["material"]).get(leaf)
    except MaterialLookupError:
        return None


def scene_value(cfg: dict, path: str):
    """The value at dotted ``path`` of a resolved scene configuration; a key the scene leaves null
    comes from the section's named library material (:func:`library_value`; None if that has
    none either).  Raises :class:`~vlab.core.errors.ScenePathError` if ``path`` is not a key of
    the scene (carrying the keys allowed where it left the scene) or names a table."""
    parts = path.split(".")
    node = cfg
    for i, part in enumerate(parts):
        if not isinstance(node, dict) or part not in node:
            raise ScenePathError(
                path, "unknown", ".".join(parts[:i]), tuple(node) if isinstance(node, dict) else None
            )
        node = node[part]
    if isinstance(node, dict):
        raise ScenePathError(path, "table", path, tuple(node))
    return library_value(cfg, path) if node is None else node


def material_parameters(name: str, overrides: dict | None = None) -> dict:
    """The library entry ``name`` with ``overrides`` (non-None values) applied."""
    lib = library()
    if name not in lib:
        raise MaterialLookupError(f"unknown material {name!r}; the library has: {', '.join(sorted(lib))}")
    params = dict(lib[name])
    params.update({k: v for k, v in (overrides or {}).items() if v is not None})
    return params
