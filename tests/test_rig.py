"""The indentation rig (issue 3): equilibrium, contact, drainage, trends of the documents, inputs."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vlab.cli import main
from vlab.contact.solver import ContactStepSolver
from vlab.rig.library import material_parameters
from vlab.rig.rig_model import model_for
from vlab.scenes import indentation as rig
from vlab.scenes.common import RunResult
from vlab.solve.stats import SolverStats
from vlab.workflows.runner import resolve

pytestmark = pytest.mark.slow  # every test here runs full rig solves or fits

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "rig_configs"


def scene(name: str, *overrides: str) -> rig.RigScene:
    cfg, source = resolve(CONFIGS / name, list(overrides))
    return rig.scene_from_config(cfg, source)


@cache
def run_at_steps(name: str, *overrides: str) -> RunResult:
    return rig.simulate(scene(name, *overrides), at_steps=True)


@cache
def summary(name: str, *overrides: str) -> dict:
    tr = rig.simulate(scene(name, "instruments.noise=false", *overrides)).traces
    return {
        "T2": {c: float(np.interp(1.72, tr["t_s"], tr[c])) for c in tr.columns},
        "V_end": float(tr["V_mm"].iloc[-1]),
        "traces": tr,
    }


@pytest.mark.parametrize("name", ["model_F.toml", "model_G.toml", "model_J.toml", "model_K.toml"])
def test_global_equilibrium_at_every_step(name):
    """Applied force = integrated contact pressure = reaction at the disc bottom."""
    c = run_at_steps(name).contact
    f = c["F_applied_N"].to_numpy()
    contact = (c["F_contact_disc_N"] + c["F_contact_meniscus_N"]).to_numpy()
    reaction = c["F_reaction_bottom_N"].to_numpy()
    assert np.max(np.abs(contact - f)) < 1e-6 * f.max()
    assert np.max(np.abs(reaction - f)) < 1e-6 * f.max()


@pytest.mark.parametrize("name", ["model_F.toml", "model_G.toml"])
def test_equilibrium_indentation_is_the_drained_solve(name):
    """After a long hold the indenter sits where one drained elastic solve puts it."""
    sc = scene(name, "load.t_end_s=400.0")
    r = rig.simulate(sc, at_steps=True)
    w_transient = r.preload["w_mm"] + r.traces["V_mm"].iloc[-1]
    drained = model_for(sc, 0, transient=False)
    model = drained.model
    solver = ContactStepSolver(
        model, SolverStats(), drained.interfaces, lambda t: sc.preload_N + sc.history.final_N, drained=True
    )
    solver.solve(0.0, np.zeros(model.dofs.n), 0.0)
    assert w_transient == pytest.approx(solver.w, rel=1e-6)
    p = r.traces[[f"P{i}_kPa" for i in range(1, 5)]].iloc[-1].abs().max()
    assert p < 1e-6 * summary(name)["T2"]["P1_kPa"]


def test_model_F_pressure_pattern():
    """P1 > P2 > P3 > P4 at T2; pressures nearly gone by 10-12 s (001 §2.5.1, §3.3.1)."""
    s = summary("model_F.toml")
    p = [s["T2"][f"P{i}_kPa"] for i in range(1, 5)]
    assert p[0] > p[1] > p[2] > p[3] > 0
    tr = s["traces"]
    late = tr[tr["t_s"] >= 10.0]
    assert late[[f"P{i}_kPa" for i in range(1, 5)]].abs().max().max() < 0.02 * p[0]


def test_meniscus_lowers_pressure_and_indentation():
    """G vs F: lower P1 at T2 and lower V(12 s); a stiffer meniscus lowers both (I < G < H)."""
    f, g, h, i = (summary(m) for m in ("model_F.toml", "model_G.toml", "model_H.toml", "model_I.toml"))
    assert g["T2"]["P1_kPa"] < f["T2"]["P1_kPa"] and g["V_end"] < f["V_end"]
    assert i["T2"]["P1_kPa"] < g["T2"]["P1_kPa"] < h["T2"]["P1_kPa"]
    assert i["V_end"] < g["V_end"] < h["V_end"]


def test_documents_factors_between_B_and_A():
    """The meniscus lowers P1(T2) about 2.5x and V(12 s) about 3.5x (001 §2.5.1): within 30 %."""
    a, b = summary("model_A.toml"), summary("model_B.toml")
    p_ratio = b["T2"]["P1_kPa"] / a["T2"]["P1_kPa"]
    v_ratio = b["V_end"] / a["V_end"]
    print(f"P1(T2) B/A = {p_ratio:.2f}, V(12) B/A = {v_ratio:.2f}")
    assert 2.5 / 1.3 < p_ratio < 2.5 * 1.3
    assert 3.5 / 1.3 < v_ratio < 3.5 * 1.3


def test_experiment_order_C_A_D():
    """Softer meniscus, higher P1 and V: C (10 %) above A (15 %) above D (20 %) (001 §2.5.2)."""
    a, c, d = (summary(m) for m in ("model_A.toml", "model_C.toml", "model_D.toml"))
    assert c["T2"]["P1_kPa"] > a["T2"]["P1_kPa"] > d["T2"]["P1_kPa"]
    assert c["V_end"] > a["V_end"] > d["V_end"]


def test_contact_radius_grows_with_load_and_no_penetration():
    r = run_at_steps("model_F.toml")
    c = r.contact
    ramp = c[c["t_s"] <= 1.72]
    radius = ramp["contact_radius_mm"].to_numpy()
    assert radius[-1] > 1.5 * r.preload["contact_radius_mm"]
    assert np.all(np.diff(radius) >= -1e-9)  # never shrinks while the load rises


def test_no_penetration_and_meniscus_slides_outward():
    sc = scene("model_G.toml")
    rm = model_for(sc, 0)
    res = rig.simulate(sc, at_steps=True, field_output=False)
    assert res.contact["F_contact_meniscus_N"].iloc[-1] > 0
    # re-run one step solve to inspect the final state's gaps and the meniscus slide
    state = _final_state(sc)
    x, w = state
    u = x[: rm.model.dofs.n_u].reshape(-1, 2)
    for c in rm.interfaces.all():
        gap = c.gaps(u, w) / c.w
        assert gap.min() > -1e-8, c.name
    flat = rm.interfaces.flats[0]
    slide = u[flat.quad.nodes, 0] - u[flat.partner, 0]
    assert np.median(slide) > 0  # the meniscus moves outward relative to the disc


def test_soft_meniscus_contact_cycle_is_held_closed_with_negligible_tension(monkeypatch):
    """A meniscus ten times softer than the disc makes one meniscus-disc node cycle (closed with
    tension, open with penetration: opening drains both faces, which lets it close again). The
    solver holds it closed; the run converges with force balance and no penetration, and the
    tension left at the held node is far below the load. Without the allowance the step fails
    with a diagnostic instead of an unconverged result."""
    import vlab.contact.solver as cs
    from vlab.core.errors import SolverError

    soft = ("model_G.toml", "meniscus.E_MPa=0.04", "instruments.noise=false")
    r = rig.simulate(scene(*soft), at_steps=True)
    assert r.stats.contact_cycles_held >= 1
    assert 0.0 < r.stats.held_tension_rel <= cs.HELD_TENSION_TOL
    c = r.contact
    f = c["F_applied_N"].to_numpy()
    assert np.max(np.abs(c["F_contact_disc_N"] + c["F_contact_meniscus_N"] - f)) < 1e-6 * f.max()
    assert np.all(np.isfinite(r.traces.to_numpy()))
    monkeypatch.setattr(cs, "HELD_TENSION_TOL", 0.0)
    with pytest.raises(SolverError, match="active set cycles"):
        rig.simulate(scene(*soft), at_steps=True)


def test_a_stopped_solver_is_one_message_and_writes_nothing(tmp_path, capsys, monkeypatch):
    import vlab.contact.solver as cs

    monkeypatch.setattr(cs, "HELD_TENSION_TOL", 0.0)
    out = tmp_path / "out"
    rc = main(
        [
            "run",
            str(CONFIGS / "model_G.toml"),
            "--out",
            str(out),
            "--set",
            "meniscus.E_MPa=0.04",
            "--set",
            "load.t_end_s=2.0",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 1
    assert "solver stopped" in err and "cut-backs" in err and "Traceback" not in err
    assert not list(out.glob("*.csv")) and not (out / "run.json").exists()


@pytest.mark.parametrize("E_MPa,hint", [(1e-4, True), (0.04, False)])
def test_a_solve_failing_on_a_disc_too_soft_for_its_load_says_so(tmp_path, capsys, monkeypatch, E_MPa, hint):
    """model F's disc at 1e-4 MPa cannot carry the rig's load in a small-strain model: the
    preload's contact does not converge, and the message says the disc is too soft, with Hertz's
    indentation (161 mm under 1.75 N) against the disc's 10 mm.  A failure on a disc that can
    carry the load (forced here: no contact iteration converges) gets no such hint."""
    import vlab.contact.solver as cs

    if not hint:
        monkeypatch.setattr(cs, "MAX_ITERATIONS", 1)
    out = tmp_path / "out"
    rc = main(["run", str(CONFIGS / "model_F.toml"), "--out", str(out), "--set", f"disc.E_MPa={E_MPa}"])
    err = capsys.readouterr().err
    assert rc == 1 and "solver stopped" in err and "Traceback" not in err and err.count("\n") == 1
    assert ("too soft for the load" in err) == hint
    if hint:
        assert "is 161 mm, more than its height of 10 mm" in err
    assert not out.exists() or not any(out.iterdir())


def _final_state(sc):
    """State at the end of the record (the rig's step solver keeps its last state)."""
    from vlab.scenes.indentation import simulate

    captured = {}
    orig = ContactStepSolver.solve

    def spy(self, c, b, t, dt=None, undrained=False):
        out = orig(self, c, b, t, dt, undrained)
        captured["x"], captured["w"] = out[: self.model.dofs.n].copy(), self.w
        return out

    ContactStepSolver.solve = spy
    try:
        simulate(sc, at_steps=True)
    finally:
        ContactStepSolver.solve = orig
    return captured["x"], captured["w"]


def test_drainage_follows_contact():
    """Out of contact the disc top drains (p = 0); under the indenter it is impervious (p > 0)."""
    sc = scene("model_F.toml", "load.t_end_s=1.72")
    rm = model_for(sc, 0)
    x, w = _final_state(sc)
    disc = rm.interfaces.spheres[0]
    lam_active = disc.gaps(x[: rm.model.dofs.n_u].reshape(-1, 2), w) / disc.w < 1e-8
    dofs = rm.model.dofs
    p_nodes = [(i, dofs.p([nd])) for i, nd in enumerate(disc.quad.nodes)]
    inside = [x[p[0]] for i, p in p_nodes if p.size and lam_active[i] and disc.r[i] < 3.0]
    outside = [x[p[0]] for i, p in p_nodes if p.size and not lam_active[i]]
    assert min(inside) > 0.1e-3  # MPa: pressurised under the indenter
    assert np.max(np.abs(outside)) < 1e-12 * max(inside)  # drained, to round-off


def test_traces_start_at_the_preloaded_equilibrium(tmp_path):
    out = tmp_path / "B"
    assert main(["run", str(CONFIGS / "model_B.toml"), "--out", str(out)]) == 0
    tr = pd.read_csv(out / "traces.csv")
    assert list(tr.columns) == ["t_s", "F_N", "P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa", "V_mm"]
    assert tr.iloc[0].abs().max() == 0.0  # t = 0: no main load, no travel, no pressure yet
    assert np.allclose(np.diff(tr["t_s"]), 0.01)  # 100 Hz
    m = pd.read_csv(out / "measured.csv", comment="#")
    notice = (out / "measured.csv").read_text().splitlines()[0]  # the acquisition says it is virtual
    assert notice.startswith("# SYNTHETIC: vlab's virtual acquisition") and "not a laboratory" in notice
    rec = json.loads((out / "run.json").read_text())
    assert rec["notices"] == {"measured.csv": notice[2:]}
    # the config names its disc by material (E, k null there): the record has the values solved with
    assert rec["config"]["disc"]["k_mm4_Ns"] is None and rec["config"]["disc"]["material"] == "PU15_truth"
    assert rec["info"]["materials"]["disc"] == material_parameters("PU15_truth")
    assert rec["info"]["materials"]["meniscus"] is None and rec["info"]["materials"]["preload_N"] > 0
    assert "SYNTHETIC" not in (out / "traces.csv").read_text()  # the model's own traces: no notice line
    assert list(m.columns) == [
        "t_s",
        "P1_V",
        "P2_V",
        "P3_V",
        "P4_V",
        "V_V",
        "P1_kPa",
        "P2_kPa",
        "P3_kPa",
        "P4_kPa",
        "V_mm",
    ]
    rec = json.loads((out / "run.json").read_text())
    assert rec["info"]["preload"]["F_N"] == 0.25
    assert rec["info"]["load"]["kind"] == "balance_arm"
    assert {"preload", "at_T2", "at_end"} <= set(rec["info"]["contact_radius_mm"])
    assert rec["info"]["meniscus_load_percent"]["at_T2"] == 0.0
    assert (out / "contact.csv").exists()


def test_instruments_noise_switch_and_seed(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    common = ["run", str(CONFIGS / "model_B.toml"), "--set", "load.t_end_s=3.0"]
    assert main(common + ["--out", str(a)]) == 0
    assert main(common + ["--out", str(b)]) == 0
    assert main(common + ["--out", str(c), "--set", "instruments.noise=false"]) == 0
    ma, mb, mc = (pd.read_csv(p / "measured.csv", comment="#") for p in (a, b, c))
    pd.testing.assert_frame_equal(ma, mb)  # same seed, same record
    tr = pd.read_csv(c / "traces.csv")
    for ch in ("P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa"):
        assert np.max(np.abs(mc[ch] - tr[ch])) < 0.001  # quantisation only
        assert np.std(ma[ch] - tr[ch]) > 0.003  # the noise is there when asked for


def test_load_model_switch_and_repeats(tmp_path):
    ramp = summary("model_B.toml", "load.model=ramp")["traces"]
    arm = summary("model_B.toml")["traces"]
    # the balance arm peaks before 1.72 s (the end-of-stream spike), the ramp exactly at 1.72 s
    assert arm["F_N"].max() > 1.5 * 1.02 and ramp["F_N"].max() == pytest.approx(1.5)
    out = tmp_path / "rep"
    assert (
        main(
            [
                "run",
                str(CONFIGS / "model_B.toml"),
                "--out",
                str(out),
                "--set",
                "repeats=3",
                "--set",
                "load.t_end_s=2.0",
                "--set",
                "solver.refine=0",
            ]
        )
        == 0
    )
    reps = pd.read_csv(out / "traces_repeats.csv")
    assert sorted(reps["repeat"].unique()) == [1, 2, 3]
    finals = reps.groupby("repeat")["F_N"].last()
    assert finals.nunique() == 3 and np.all(np.abs(finals / 1.5 - 1) < 0.1)


def test_csv_force_history(tmp_path):
    t = np.linspace(0, 1.72, 50)
    pd.DataFrame({"t_s": t, "F_N": 1.5 * t / 1.72}).to_csv(tmp_path / "f.csv", index=False)
    s_csv = summary("model_F.toml", "load.model=csv", f"load.csv_file={tmp_path / 'f.csv'}")
    s_ramp = summary("model_F.toml")
    assert s_csv["T2"]["P1_kPa"] == pytest.approx(s_ramp["T2"]["P1_kPa"], rel=1e-3)


@pytest.mark.parametrize(
    "setting,key",
    [
        ("geometry.indenter_center_z_mm=39.0", "geometry.indenter_center_z_mm"),
        ("meniscus.outer_height_mm=7.0", "meniscus.outer_height_mm"),
        ("meniscus.inner_height_mm=2.5", "meniscus.inner_height_mm"),
        ("load.level_N=-1.0", "load.level_N"),
        ("load.preload_N=-0.5", "load.preload_N"),
        ("instruments.channels_r_mm=[0.0, 7.0, 14.0, 30.0]", "instruments.channels_r_mm[3]"),
        ('disc.material="PU99"', "disc.material"),
        ('load.model="csv"', "load.csv_file"),
    ],
)
def test_bad_rig_input(tmp_path, capsys, setting, key):
    out = tmp_path / "o"
    argv = ["run", str(CONFIGS / "model_G.toml"), "--out", str(out), "--set", setting]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert key in err and err.count("model_G.toml") == 1 and err.count("\n") == 1
    assert not out.exists() or not any(out.iterdir())


def test_malformed_force_csv(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,F_N\n0,0\n1,0.5\n0.5,1.0\n")
    out = tmp_path / "o"
    assert (
        main(
            [
                "run",
                str(CONFIGS / "model_F.toml"),
                "--out",
                str(out),
                "--set",
                "load.model=csv",
                "--set",
                f"load.csv_file={bad}",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert str(bad) in err and "t_s" in err
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["model_F.toml", "model_G.toml"])
def test_mesh_convergence_default_within_one_percent(name):
    """V(12 s) and P1-P4 at T2 of the default mesh and steps are within 1 % of the twice-refined
    mesh with fine steps (the stored reference of tests/rig_reference, made by that solve)."""
    from tests.rig_reference import reference

    s0 = summary(name)
    ref = reference.load(name.removesuffix(".toml"))
    t = np.asarray(ref["t_s"], float)
    for k in ("P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa"):
        assert s0["T2"][k] == pytest.approx(float(np.interp(1.72, t, ref[k])), rel=0.01), k
    assert s0["V_end"] == pytest.approx(float(ref["V_mm"][-1]), rel=0.01)
