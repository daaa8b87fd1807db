"""Golden traces: models B, G, J, K and every verification scene reproduce their stored traces
(and contact tables) to 1e-10 of each column's scale (the spread of BLAS kernels' round-off between
CPUs is up to 3e-12: ``goldens.REL_TOL``).  A refactor must leave them untouched; a
deliberate change of the physics regenerates them (``python -m tests.golden.goldens``)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.golden import goldens


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.slow) if goldens.SCENES[n][0].parent.name == "rig_configs" else n
        for n in goldens.SCENES
    ],
)  # the rig's (full rig solves) in the slow tier, the verification scenes' in the quick one
def test_traces_match_the_goldens(name):
    stored = goldens.load(name)
    now = goldens.compute(name)
    assert sorted(now) == sorted(stored), "the set of trace columns changed"
    for key, ref in stored.items():
        got = now[key]
        assert got.shape == ref.shape, key
        scale = max(float(np.max(np.abs(ref))), 1e-300)
        err = float(np.max(np.abs(got - ref))) / scale
        assert err <= goldens.REL_TOL, f"{name}: {key} differs by {err:.2e} of its scale"
