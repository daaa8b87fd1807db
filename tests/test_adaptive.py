"""Local error step control (solver.local_tolerance): the time error follows the local tolerance."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, run_scene

from vlab.scenes import indentation as rig
from vlab.workflows.runner import resolve


@pytest.mark.parametrize("integrator,order", [("backward_euler", 1), ("bdf2", 2)])
def test_time_error_follows_the_tolerance(integrator, order):
    """Local error control per step: the global time error scales as tol^(p/(p+1))."""
    ref = (
        run_scene("unconfined_relaxation.toml", 'solver.time_integration="bdf2"', "solver.time_refine=4")[1]
        .traces["F_N"]
        .to_numpy()
    )
    errs, steps = [], []
    for tol in (1e-3, 1e-5):
        out = run_scene(
            "unconfined_relaxation.toml",
            f'solver.time_integration="{integrator}"',
            f"solver.local_tolerance={tol}",
        )[1]
        errs.append(np.max(np.abs(out.traces["F_N"].to_numpy() - ref)) / np.abs(ref).max())
        steps.append(out.stats.steps)
    slope = np.log10(errs[0] / errs[1]) / 2.0
    print(integrator, "errors", errs, "steps", steps, "observed exponent", slope)
    assert abs(slope - order / (order + 1)) < 0.15
    assert steps[1] > steps[0]


@pytest.mark.slow
def test_rig_steps_land_on_the_comparison_times():
    cfg, src = resolve(ROOT / "rig_configs" / "model_F.toml", ["solver.local_tolerance=1e-3"])
    scene = rig.scene_from_config(cfg, src)
    r = rig.simulate(scene)
    assert rig.scene_times(scene)["T2"] == 1.72
    for ti in rig.scene_times(scene).values():
        assert np.min(np.abs(r.step_times - ti)) < 1e-9
    t = r.traces["t_s"].to_numpy()
    # and the answer agrees with the fixed schedule's
    fixed = rig.simulate(rig.scene_from_config(*resolve(ROOT / "rig_configs" / "model_F.toml", [])))
    p1 = np.interp(1.72, t, r.traces["P1_kPa"])
    assert p1 == pytest.approx(np.interp(1.72, fixed.traces["t_s"], fixed.traces["P1_kPa"]), rel=0.01)
