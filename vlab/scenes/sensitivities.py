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


def sensitivity_table(t, sensitivities: dict[str, np.ndarray], paths: list[str]) -> Table:
    """The tidy table of ``sensitivities.csv``: one row per output time, channel and parameter:
    ``t_s, channel, parameter, per, value`` (``per``: ``d/d`` or ``d/dln``)."""
    t = np.asarray(t, float)
    rows_t, rows_c, rows_p, rows_per, rows_v = [], [], [], [], []
    for channel, values in sensitivities.items():
        for j, path in enumerate(paths):
            rows_t.append(t)
            rows_c.append(np.full(t.size, channel, dtype=object))
            rows_p.append(np.full(t.size, path, dtype=object))
            rows_per.append(np.full(t.size, "d/dln" if log_scaled(path) else "d/d", dtype=object))
            rows_v.append(values[:, j])
    return Table(
        {
            "t_s": np.concatenate(rows_t),
            "channel": np.concatenate(rows_c),
            "parameter": np.concatenate(rows_p),
            "per": np.concatenate(rows_per),
            "value": np.concatenate(rows_v),
        }
    )
