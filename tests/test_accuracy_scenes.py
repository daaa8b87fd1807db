"""Accuracy on request (``solver.tolerance``) in the scenes: the whole-history error of every
trace, relative to the trace's largest magnitude, is at most twice the tolerance, and the
estimate recorded in run.json is within a factor 3 of it.

Verification kinds with parameters of their own (not the shipped scenes'), against the analytical
solutions; the rig's models F, G and A against the stored references (refine 2, a step at every
sample time: ``python -m tests.rig_reference.reference``).  The matrix of cases is in the slow
tier; a representative subset in the quick one."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, VERIFICATION

from tests.rig_reference import reference
from vlab.core.errors import ConfigError
from vlab.scenes import indentation as rig
from vlab.scenes.verification import analytic_errors
from vlab.workflows.runner import execute, resolve

CONFINED = ["specimen.height_mm=2.0", "specimen.radius_mm=2.0", "material.E_MPa=0.8", "material.nu=0.2"]
CASES = {  # scene file, overrides: geometry, material and load of the tests' own
    "creep": (
        "confined_creep.toml",
        [*CONFINED, "material.k_mm4_Ns=4e-3", "load.target=0.05", "load.hold_s=2000.0"],
    ),
    "ramp_creep": (
        "confined_ramp_creep.toml",
        [*CONFINED, "material.k_mm4_Ns=4e-3", "load.target=0.05", "load.ramp_s=150.0", "load.hold_s=2000.0"],
    ),
    "relaxation": (
        "confined_relaxation.toml",
        [
            "specimen.height_mm=1.5",
            "material.E_MPa=0.6",
            "material.nu=0.15",
            "material.k_mm4_Ns=2e-3",
            "load.target=0.04",
            "load.ramp_s=300.0",
            "load.hold_s=2500.0",
        ],
    ),
    "unconfined": (
        "unconfined_relaxation.toml",
        [
            "specimen.height_mm=1.5",
            "specimen.radius_mm=2.5",
            "material.E_MPa=0.3",
            "material.nu=0.25",
            "material.k_mm4_Ns=2e-2",
            "load.target=0.03",
            "load.ramp_s=50.0",
            "load.hold_s=1500.0",
        ],
    ),
}
TOLERANCES = (1e-2, 1e-3, 1e-4, 1e-5)
QUICK = {("creep", "bdf2", 1e-3), ("unconfined", "backward_euler", 1e-2), ("relaxation", "bdf2", 1e-2)}


def check_contract(actual: dict[str, float], accuracy: dict, tol: float) -> None:
    """Actual <= 2 tol in every channel; estimate within a factor 3 of the actual in every channel
    whose error is above round-off (a prescribed trace is exact in every run)."""
    est = accuracy["estimated_error"]
    print(
        "actual", {c: f"{v:.2e}" for c, v in actual.items()}, "estimated", est, "choice", accuracy["choice"]
    )
    assert max(actual.values()) <= 2 * tol, actual
    assert max(accuracy["estimated_bound"].values()) <= tol
    for c, a in actual.items():
        if max(a, est[c]) > 1e-9:
            assert a / 3 <= est[c] <= 3 * a, (c, a, est[c])


def _verification(case: str, integrator: str, tol: float, *more: str):
    name, overrides = CASES[case]
    cfg, src = resolve(
        VERIFICATION / name,
        [*overrides, f'solver.time_integration="{integrator}"', f"solver.tolerance={tol}", *more],
    )
    out = execute(cfg, src)
    return analytic_errors(cfg, out.traces, peak=True), out.info["accuracy"]


def _marks(case, integrator, tol):
    return () if (case, integrator, tol) in QUICK else (pytest.mark.slow,)


@pytest.mark.parametrize(
    "case,integrator,tol",
    [
        pytest.param(c, i, t, marks=_marks(c, i, t))
        for c in CASES
        for i in ("backward_euler", "bdf2")
        for t in TOLERANCES
    ],
)
def test_verification_meets_the_tolerance(case, integrator, tol):
    """Configured integrator either; the mode may choose the other one where it is cheaper."""
    actual, acc = _verification(case, integrator, tol)
    check_contract(actual, acc, tol)
    assert acc["choice"]["configured_integrator"] == integrator


@pytest.mark.parametrize(
    "case,tol",
    [
        pytest.param(c, t, marks=() if (c, t) == ("unconfined", 1e-2) else (pytest.mark.slow,))
        for c in CASES
        for t in (1e-2, 1e-3)
    ],
)
def test_backward_euler_kept_meets_the_tolerance(case, tol):
    """With choose_integrator = false the configured backward Euler is used, first-order
    estimates and all."""
    actual, acc = _verification(case, "backward_euler", tol, "solver.choose_integrator=false")
    check_contract(actual, acc, tol)
    assert acc["choice"]["integrator"] == "backward_euler"
    assert all(m["integrator"] == "backward_euler" for m in acc["members"])


@pytest.mark.slow
def test_backward_euler_kept_refuses_what_it_cannot_reach():
    """1e-5 with backward Euler needs ~1e7 steps: one line saying so, before the large solve."""
    with pytest.raises(ConfigError, match=r"solver.tolerance: 1e-05 cannot be met .* backward_euler steps"):
        _verification("creep", "backward_euler", 1e-5, "solver.choose_integrator=false")


# ----------------------------------------------------------------------------- the rig


# CPU time of each case on 2 cores: F and G at 1e-2 about 5 s (run with the slow tier); F at 3e-3
# 40 s, A (the layered viscoelastic truth with its meniscus) at 1e-2 260 s: those run on request,
# `pytest -m reference` (the default run leaves them out, pyproject.toml)
RIG_CASES = [
    pytest.param(
        model,
        tol,
        marks=[pytest.mark.slow] + ([] if tol == 1e-2 and model != "model_A" else [pytest.mark.reference]),
    )
    for model in ("model_F", "model_G", "model_A")
    for tol in (1e-2, 3e-3)
]


@pytest.mark.parametrize("model,tol", RIG_CASES)
def test_rig_meets_the_tolerance_against_the_stored_reference(model, tol):
    ref = reference.load(model)
    cfg, src = resolve(
        ROOT / "rig_configs" / f"{model}.toml", ["instruments.noise=false", f"solver.tolerance={tol}"]
    )
    scene = rig.scene_from_config(cfg, src)
    out = rig.simulate(scene, contact_table=False)
    tr = out.table()
    assert np.allclose(tr["t_s"], ref["t_s"])
    actual = {c: float(np.max(np.abs(tr[c] - ref[c])) / np.max(np.abs(ref[c]))) for c in ref if c != "t_s"}
    acc = out.info["accuracy"]
    check_contract(actual, acc, tol)
    for t in rig.scene_times(scene).values():  # every member's steps land on the scene's T1-T5
        assert np.min(np.abs(out.step_times - t)) < 1e-9
