"""Trace sensitivities of a scene: which parameters may be differentiated, and the model
derivatives of a set of them (``output.sensitivities``).

A parameter is a dotted scene path to a material parameter (``material.E_MPa`` in a
verification scene; ``disc.k_mm4_Ns``, ``meniscus.E_MPa``, ``disc.layer_E_factor`` in the rig).
Its derivative is taken through the scene's own rule from configuration to region materials, so
what the scene derives from it (surface layers scaled from the core, a library material's
overrides) is differentiated too.  Permeabilities are reported per ln(k) (``d/dln``), the rest
per unit of the parameter (``d/d``), as the calibration scales them.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np

from vlab.core.errors import ConfigError, ScenePathError
from vlab.io.table import Table
from vlab.physics.laws import all_params
from vlab.physics.materials import Biphasic
from vlab.physics.model import BiphasicModel
from vlab.physics.sensitivity import ModelDerivative, model_derivative
from vlab.rig.library import scene_value

REL_STEP = 1e-6  # central-difference step of the material matrices, relative to the parameter
LOG_SUFFIXES = ("k_mm4_Ns",)  # parameters reported (and calibrated) per ln(value)


def log_scaled(path: str) -> bool:
    return path.endswith(LOG_SUFFIXES)


def check_parameters(
    cfg: dict, source: str, sections: tuple[str, ...], extra: tuple[str, ...] = ()
) -> list[str]:
    """The scene's ``output.sensitivities``, each a numeric material parameter of one of
    ``sections`` (or one of the ``extra`` section.key paths); a ConfigError otherwise."""
    paths = list(cfg["output"].get("sensitivities") or [])
    allowed = set(all_params())
    for i, path in enumerate(paths):
        key = f"output.sensitivities[{i}]"
        section, _, name = path.partition(".")
        if path not in extra and not (section in sections and name in allowed):
            raise ConfigError(
                source,
                key,
                f"{path!r} is not a material parameter of the scene; allowed: "
                + ", ".join([f"{s}.<{'|'.join(sorted(allowed))}>" for s in sections] + list(extra)),
            )
        try:
            value = scene_value(cfg, path)
        except ScenePathError as exc:
            raise ConfigError(source, key, str(exc)) from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, key, f"{path} = {value!r} is not a number the scene uses")
    if len(set(paths)) != len(paths):
        raise ConfigError(source, "output.sensitivities", "a parameter is named twice")
    return paths


def _with(cfg: dict, path: str, value: float) -> dict:
    out = copy.deepcopy(cfg)
    node = out
    parts = path.split(".")
    for p in parts[:-1]:
        node = node[p]
    node[parts[-1]] = value
    return out


def derivatives(
    model: BiphasicModel, cfg: dict, paths: list[str], materials: Callable[[dict], dict[str, Biphasic]]
) -> list[ModelDerivative]:
    """The model derivative of each parameter path, per unit of the parameter, or per ln of it
    for a log-scaled one; ``materials(cfg)`` is the scene's rule from a configuration to its
    region materials."""
    out = []
    for path in paths:
        value = float(scene_value(cfg, path))
        h = REL_STEP * (abs(value) if value else 1.0)
        d = model_derivative(
            model, path, materials(_with(cfg, path, value + h)), materials(_with(cfg, path, value - h)), h
        )
        if log_scaled(path):  # d/dln(theta) = theta d/dtheta
            d = ModelDerivative(
                d.name,
                value * d.dK,
                value * d.dS,
                None if d.dH is None else value * d.dH,
                tuple(value * k for k in d.dK_branches),
                value * d.dtau,
                d.laws,
                d.h / value,
            )
        out.append(d)
    return out


# the units a name's suffix carries (vlab's naming rule); a name without one is dimensionless
UNIT_SUFFIXES = (
    ("_mm4_Ns", "mm^4/(N s)"),
    ("_kPa", "kPa"),
    ("_MPa", "MPa"),
    ("_mm", "mm"),
    ("_N", "N"),
    ("_s", "s"),
)


def unit_of(name: str) -> str:
    """The unit in a channel's or a parameter's name (``P1_kPa`` -> ``kPa``), ``1`` if none."""
    return next((u for suffix, u in UNIT_SUFFIXES if name.endswith(suffix)), "1")


def sensitivity_unit(channel: str, path: str) -> str:
    """The unit of d(channel)/d(parameter): the channel's per the parameter's, or the channel's
    alone per ln(parameter) or per a dimensionless one."""
    per = unit_of(path.rsplit(".", 1)[-1])
    return unit_of(channel) if log_scaled(path) or per == "1" else f"{unit_of(channel)}/{per}"


def sensitivity_table(t, sensitivities: dict[str, np.ndarray], paths: list[str]) -> Table:
    """The tidy table of ``sensitivities.csv``: one row per output time, channel and parameter:
    ``t_s, channel, parameter, per, value, unit`` (``per``: ``d/d`` or ``d/dln``; ``unit``: the
    value's, :func:`sensitivity_unit`)."""
    t = np.asarray(t, float)
    rows: dict[str, list] = {k: [] for k in ("t_s", "channel", "parameter", "per", "value", "unit")}
    for channel, values in sensitivities.items():
        for j, path in enumerate(paths):
            for key, v in (
                ("t_s", t),
                ("channel", channel),
                ("parameter", path),
                ("per", "d/dln" if log_scaled(path) else "d/d"),
                ("value", values[:, j]),
                ("unit", sensitivity_unit(channel, path)),
            ):
                rows[key].append(v if isinstance(v, np.ndarray) else np.full(t.size, v, dtype=object))
    return Table({k: np.concatenate(v) for k, v in rows.items()})
