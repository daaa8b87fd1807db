"""Trace sensitivities along the solve (forward, tangent-linear) against central finite
differences of whole solves on the same time grid (the schedule and output times frozen to the
base run's, so that the comparison is of the same discrete map): agreement to 1e-4 of each
channel's sensitivity scale at every output time, through the undrained jump, viscoelastic
histories, Newton's method, the contact active set, the sphere's curvature and the meniscus."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, VERIFICATION

from vlab.cli import main
from vlab.core.errors import ConfigError
from vlab.rig.library import scene_value
from vlab.scenes.sensitivities import log_scaled
from vlab.workflows.runner import execute, resolve

REL_H = 1e-4  # relative finite-difference step of the whole-solve differences
TOL = 1e-4  # agreement, relative to each channel's largest sensitivity


def _list(paths):
    return "[" + ", ".join(f'"{p}"' for p in paths) + "]"


def check_against_finite_differences(scene, params, extra=()):
    extra = list(extra)
    cfg, src = resolve(scene, extra + [f"output.sensitivities={_list(params)}"])
    base = execute(cfg, src)
    tr, sens = base.traces, base.tables["sensitivities"]
    frozen = extra + [f"solver.step_times_s={list(map(float, base.step_times[1:]))!r}"]
    if cfg["kind"] != "indentation_rig":
        frozen.append(f"output.times_s={list(map(float, tr['t_s']))!r}")
    worst = {}
    for p in params:
        v = float(scene_value(cfg, p))
        h = REL_H * v
        plus, minus = (execute(*resolve(scene, frozen + [f"{p}={v + s * h!r}"])).traces for s in (1, -1))
        for ch in tr.columns[1:]:
            fd = (plus[ch].to_numpy() - minus[ch].to_numpy()) / (2 * h) * (v if log_scaled(p) else 1.0)
            an = sens[(sens["channel"] == ch) & (sens["parameter"] == p)]["value"].to_numpy()
            assert an.size == fd.size
            scale = max(np.abs(fd).max(), 1e-9 * max(np.abs(tr[ch]).max(), 1e-300))
            worst[(p, ch)] = float(np.abs(an - fd).max() / scale)
    bad = {k: v for k, v in worst.items() if v > TOL}
    assert not bad, f"sensitivities off: {bad}"
    return worst


@pytest.mark.parametrize(
    "scene,params,extra",
    [
        (
            "confined_creep.toml",
            ["material.E_MPa", "material.k_mm4_Ns", "material.nu"],
            [],
        ),  # a step: the jump
        (
            "confined_relaxation.toml",
            ["material.E_MPa", "material.k_mm4_Ns"],
            ['solver.time_integration="bdf2"'],
        ),
        pytest.param(  # 7 solves: ~2 s, the slow tier
            "unconfined_relaxation.toml",
            ["material.E_MPa", "material.nu", "material.k_mm4_Ns"],
            [],
            marks=pytest.mark.slow,
        ),
        pytest.param(  # 9 solves with a viscous branch: ~4 s, the slow tier
            "unconfined_relaxation.toml",
            ["material.E0_MPa", "material.E1_MPa", "material.tau1_s", "material.k_mm4_Ns"],
            [
                'material.solid="maxwell"',
                "material.E0_MPa=0.3",
                "material.E1_MPa=0.2",
                "material.tau1_s=50.0",
                'solver.time_integration="bdf2"',
            ],
            marks=pytest.mark.slow,
        ),
        pytest.param(
            "unconfined_relaxation.toml",
            [
                "material.E_inf_MPa",
                "material.E1_MPa",
                "material.tau1_s",
                "material.E2_MPa",
                "material.tau2_s",
            ],
            [
                'material.solid="prony2"',
                "material.E_inf_MPa=0.3",
                "material.E1_MPa=0.2",
                "material.tau1_s=20.0",
                "material.E2_MPa=0.1",
                "material.tau2_s=60.0",
            ],
            marks=pytest.mark.slow,  # 11 solves, the second branch's long time: ~30 s
        ),
        pytest.param(  # Newton's steps: ~8 s, the slow tier
            "confined_creep.toml",
            ["material.k_mm4_Ns", "material.M", "material.E_MPa"],
            ['material.permeability="exponential"', "material.M=5.0", 'solver.time_integration="bdf2"'],
            marks=pytest.mark.slow,
        ),
    ],
    ids=["creep-jump", "relaxation-bdf2", "unconfined", "maxwell", "prony2", "newton"],
)
def test_verification_sensitivities_match_finite_differences(scene, params, extra):
    check_against_finite_differences(VERIFICATION / scene, params, extra)


@pytest.mark.slow
@pytest.mark.parametrize(
    "model,params,extra",
    [
        # B's experiment (adhesive sliding base, draining rim, the balance arm) with an elastic disc
        ("model_B.toml", ["disc.E_MPa", "disc.k_mm4_Ns", "disc.nu"], ['disc.material="PU15"']),
        ("model_G.toml", ["disc.E_MPa", "meniscus.E_MPa", "meniscus.k_mm4_Ns", "meniscus.nu"], []),
        ("model_J.toml", ["disc.E0_MPa", "disc.E1_MPa", "disc.tau1_s", "disc.k_mm4_Ns"], []),
        (
            "model_B.toml",
            ["disc.layer_E_factor", "disc.layer_k_factor", "disc.E_MPa"],
            [
                'disc.material="PU15"',
                "disc.top_layer_mm=1.0",
                "disc.bottom_layer_mm=1.0",
                "disc.layer_E_factor=0.7",
                "disc.layer_k_factor=0.3",
            ],
        ),
    ],
    ids=["B", "G-meniscus", "J-maxwell", "B-layers"],
)
def test_rig_sensitivities_match_finite_differences(model, params, extra):
    check_against_finite_differences(
        ROOT / "rig_configs" / model, params, ["instruments.noise=false", *extra]
    )


@pytest.mark.slow
def test_the_contact_sensitivity_iteration_stops_within_its_tolerance(monkeypatch):
    """The curvature terms' fixed-point iteration stops on its estimated error: the contraction
    seen so far (times a safety factor) over one minus it, times the last pass's change.  Its
    result lies within SENSITIVITY_TOL of the largest sensitivity (per parameter) of the
    iteration run to 1e-13, on G's two sphere contacts (disc and meniscus), in fewer passes than
    the plain test (a pass that changes the sensitivities by at most the tolerance) takes."""
    from vlab.contact import sensitivity as contact
    from vlab.contact.solver import ContactStepSolver

    over = [
        "instruments.noise=false",
        "load.t_end_s=4.0",
        'output.sensitivities=["disc.E_MPa", "disc.k_mm4_Ns"]',
    ]
    cfg, src = resolve(ROOT / "rig_configs" / "model_G.toml", over)
    passes = {"inside": False, "n": 0}  # the solves of the sensitivity passes
    solve_set, sens_step = ContactStepSolver._solve_set, ContactStepSolver.solve_sensitivity

    def counting(self, *args):
        passes["n"] += passes["inside"]
        return solve_set(self, *args)

    def sensitivity(self, *args, **kwargs):
        passes["inside"] = True
        try:
            return sens_step(self, *args, **kwargs)
        finally:
            passes["inside"] = False

    monkeypatch.setattr(ContactStepSolver, "_solve_set", counting)
    monkeypatch.setattr(ContactStepSolver, "solve_sensitivity", sensitivity)
    fast = execute(cfg, src).tables["sensitivities"]
    n_fast, passes["n"], tol = passes["n"], 0, contact.SENSITIVITY_TOL
    monkeypatch.setattr(contact, "CONTRACTION_SAFETY", 0.0)  # the plain test: a change below the tolerance
    execute(cfg, src)
    n_plain, passes["n"] = passes["n"], 0
    monkeypatch.setattr(contact, "SENSITIVITY_TOL", 1e-13)
    tight = execute(cfg, src).tables["sensitivities"]
    for p in ("disc.E_MPa", "disc.k_mm4_Ns"):  # per parameter: their units differ
        sel = (tight["parameter"] == p).to_numpy()
        a, b = fast["value"].to_numpy()[sel], tight["value"].to_numpy()[sel]
        assert np.abs(a - b).max() <= tol * np.abs(b).max(), p
    assert n_fast < n_plain  # the estimate saves the passes that only confirmed the last one


def test_only_material_parameters_the_scene_uses(tmp_path, capsys):
    with pytest.raises(ConfigError, match="not a material parameter"):
        execute(
            *resolve(VERIFICATION / "confined_creep.toml", ['output.sensitivities=["specimen.height_mm"]'])
        )
    with pytest.raises(ConfigError, match="not a number the scene uses"):
        execute(*resolve(VERIFICATION / "confined_creep.toml", ['output.sensitivities=["material.E0_MPa"]']))
    rc = main(
        [
            "run",
            str(ROOT / "rig_configs" / "model_F.toml"),
            "--out",
            str(tmp_path / "o"),
            "--sensitivities",
            "meniscus.E_MPa",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "output.sensitivities[0]" in err and err.count("\n") == 1
    assert not (tmp_path / "o" / "traces.csv").exists()


def test_the_command_writes_a_tidy_table(tmp_path):
    out = tmp_path / "run"
    assert (
        main(
            [
                "run",
                str(VERIFICATION / "confined_creep.toml"),
                "--out",
                str(out),
                "--sensitivities",
                "material.E_MPa,material.k_mm4_Ns",
            ]
        )
        == 0
    )
    import pandas as pd

    tab = pd.read_csv(out / "sensitivities.csv")
    tr = pd.read_csv(out / "traces.csv")
    assert list(tab.columns) == ["t_s", "channel", "parameter", "per", "value", "unit"]
    assert len(tab) == len(tr) * (len(tr.columns) - 1) * 2
    assert set(tab["per"]) == {"d/d", "d/dln"}
    units = dict(zip(zip(tab["channel"], tab["parameter"]), tab["unit"]))
    assert units[("u_top_mm", "material.E_MPa")] == "mm/MPa"  # per MPa
    assert units[("p_bottom_MPa", "material.k_mm4_Ns")] == "MPa"  # per ln k: the channel's own
    # E -> lambda E with k -> k / lambda scales K and 1/H, S (S ~ 1/H_A) alike: the discrete
    # displacements scale by 1/lambda and the pressures stay, at every time; so
    # du/dlnE - du/dlnk = -u and dp/dlnE - dp/dlnk = 0 exactly
    e = 0.5  # the scene's E_MPa

    def col(ch, par):
        return tab[(tab["channel"] == ch) & (tab["parameter"] == par)]["value"].to_numpy()

    u, p = tr["u_top_mm"].to_numpy(), tr["p_bottom_MPa"].to_numpy()
    du = e * col("u_top_mm", "material.E_MPa") - col("u_top_mm", "material.k_mm4_Ns")
    dp = e * col("p_bottom_MPa", "material.E_MPa") - col("p_bottom_MPa", "material.k_mm4_Ns")
    assert np.max(np.abs(du + u)) < 1e-8 * np.abs(u).max()
    assert np.max(np.abs(dp)) < 1e-8 * np.abs(p).max()
