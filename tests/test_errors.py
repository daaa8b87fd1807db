"""Exceptions cross process pools intact (calibration starts, profiles and sweeps run in workers)."""

from __future__ import annotations

import inspect
import pickle

from vlab.core import errors

EXAMPLES = {
    "ConfigError": ("scene.toml", "disc.E_MPa", "must be > 0"),
    "Interrupted": (15, "nothing written"),
    "ParameterError": ("E_MPa", "must be > 0"),
    "GeometryError": ("disc.thickness_mm", "must be > 0"),
    "ScenePathError": ("disc.Q", "unknown", "disc", ("E_MPa", "nu")),
}


def test_every_error_with_its_own_arguments_survives_pickling():
    own = [
        c
        for c in vars(errors).values()
        if inspect.isclass(c) and issubclass(c, BaseException) and "__init__" in vars(c)
    ]
    assert {c.__name__ for c in own} == set(EXAMPLES)  # a new one needs an example here
    for cls in own:
        exc = cls(*EXAMPLES[cls.__name__])
        back = pickle.loads(pickle.dumps(exc))
        assert type(back) is cls and str(back) == str(exc) and vars(back) == vars(exc)
