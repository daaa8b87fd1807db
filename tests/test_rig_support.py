"""The disc's base (bonded, sliding, unilateral, adhesive), its rim and separated faces; the balance
arm's stream at each level.  Which base gives the negative P4 of experiment B (001 §4.1, 000 §4.2.1)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from vlab.contact.surfaces import BaseContact
from vlab.fem.mesh import Block, build_mesh
from vlab.physics.materials import from_parameters
from vlab.rig.rig_model import Support, build_rig_model
from vlab.scenes import indentation as rig
from vlab.workflows.runner import resolve

CONFIGS = Path(__file__).resolve().parents[1] / "rig_configs"
ACCURACY_P_KPA = 0.06  # the gauges' accuracy (001 App. E)


def scene(name: str, *overrides: str) -> rig.RigScene:
    cfg, source = resolve(CONFIGS / name, ["instruments.noise=false", *overrides])
    return rig.scene_from_config(cfg, source)


@cache
def traces(name: str, *overrides: str):
    return rig.simulate(scene(name, *overrides), contact_table=True)


# ----------------------------------------------------------------------------- quick: the surface


def test_base_gap_is_the_weighted_lift_and_its_force_the_integrated_pressure():
    mesh = build_mesh([Block(((0, 0), (3, 0), (3, 1), (0, 1)), 6, 2, names={"bottom": "bottom"})])
    base = BaseContact("base", mesh, mesh.boundary_edges("bottom"), 0.0)
    u = np.zeros((mesh.n_nodes, 2))
    u[:, 1] = 0.25  # the whole body lifted by 0.25 mm
    u[:, 0] = 0.7  # radial sliding does not open the gap
    np.testing.assert_allclose(base.gaps(u, 0.0), 0.25 * base.w, rtol=1e-12)
    assert base.w.sum() == pytest.approx(np.pi * 3.0**2, rel=1e-12)  # the hats integrate to the area
    assert base.force_z_N(np.full(base.n, 0.01)) == pytest.approx(0.01 * np.pi * 9.0, rel=1e-12)
    with pytest.raises(ValueError, match="tension_limit_MPa"):
        BaseContact("base", mesh, mesh.boundary_edges("bottom"), -1.0)


def test_support_choices_set_the_boundary_conditions():
    geo = scene("model_G.toml").geometry  # no surface layers
    pu = from_parameters({"E_MPa": 0.4, "nu": 0.38, "k_mm4_Ns": 22.5})

    def build(**kw):
        return build_rig_model(geo, pu, pu, {"P1": 0.0}, 1.0, support=Support(**kw))

    b, s, u = build(base="bonded"), build(base="sliding"), build(base="unilateral")
    n_bottom = b.bottom_uz.size
    # u_r freed on every bottom node but the one on the axis (u_r = 0 there anyway)
    assert int(s.model.constrained.sum()) == int(b.model.constrained.sum()) - (n_bottom - 1)
    assert len(u.interfaces.bases) == 1 and u.bottom_uz.size == 0
    assert {d.contact for d in u.interfaces.drainage} >= {"base"}  # a lifted bottom drains
    imp = build(separated="impervious")
    assert not any(d.contact == "meniscus_bottom" for d in imp.interfaces.drainage)
    assert any(d.contact == "meniscus_bottom" for d in b.interfaces.drainage)
    assert len(imp.interfaces.ties) == len(b.interfaces.ties)  # in contact the pressure is continuous
    rim = build(rim="draining", rim_width_mm=2.0)
    assert int(rim.model.constrained.sum()) > int(b.model.constrained.sum())
    with pytest.raises(ValueError, match="Support.base"):
        Support(base="glued")


# ----------------------------------------------------------------------------- slow: rig solves


@pytest.mark.slow
def test_negative_P4_of_B_needs_a_held_down_frictionless_base():
    """Bonded (the documents' models): P4 stays positive, as in their model F (001 §4.1).  Held
    down but free to slide radially (sliding, or adhesive below its strength): the disc bends and
    the edge pulls on the fluid, P4 starts negative -- the documents' explanation.  Unilateral: the
    edge lifts off and drains, P4 reads the bath's zero, never negative."""
    elastic = ['disc.material="PU15_fitted"', "disc.top_layer_mm=0.0", "disc.bottom_layer_mm=0.0"]
    p4 = {
        base: traces("model_B.toml", *elastic, 'disc.rim="sealed"', f'disc.base="{base}"').traces["P4_kPa"]
        for base in ("bonded", "sliding", "unilateral")
    }
    early = slice(0, 201)  # the first 2 s
    assert p4["bonded"][early].min() >= 0.0
    assert p4["sliding"][early].min() < -0.5 * ACCURACY_P_KPA
    assert p4["unilateral"][early].min() > -1e-9
    strong = traces(
        "model_B.toml", *elastic, 'disc.rim="sealed"', 'disc.base="adhesive"', "disc.base_tensile_MPa=1.0"
    )
    np.testing.assert_allclose(strong.traces["P4_kPa"], p4["sliding"], atol=1e-9)  # never pulled loose


@pytest.mark.slow
@pytest.mark.parametrize("base", ["sliding", "unilateral", "adhesive"])
def test_every_base_carries_the_load(base):
    """Applied force = reaction of the floor at every sample (the base contact's integrated pressure)."""
    c = traces("model_B.toml", f'disc.base="{base}"').contact
    assert np.max(np.abs(c["F_reaction_bottom_N"] - c["F_applied_N"])) < 1e-6 * c["F_applied_N"].max()


@pytest.mark.slow
def test_experiment_B_shows_the_negative_P4():
    """The shipped experiment B (model_B.toml, the lab-like rig) starts with a negative P4 (000 §4.2.1:
    "the initial negative value of P4"), deeper than twice a gauge's per-run zero offset (0.008 kPa,
    vlab.rig.instruments) though shallower than the gauges' whole-range accuracy (its size is not in
    the documents; measurements/README.md says what deepens it and what that costs)."""
    tr = traces("model_B.toml").traces
    assert tr["P4_kPa"][:201].min() < -2 * 0.008


@pytest.mark.slow
@pytest.mark.parametrize("level", [0.75, 1.5, 2.25])
def test_P1_peaks_at_the_end_of_the_stream(level):
    """The documents' "sudden peak ... at t = 1.72 s" and their calibration on the maximum pressure
    at the end of the load step (001 §2.5.1, 000 §4.2.2): the momentum flux of the landing sand
    lasts until the gate's closing reaches the tray, so P1 peaks there, at every level (its stream
    time 0.86 / 1.72 / 2.58 s), to within the gate's closing time; T2 sits on the peak."""
    sc = scene("model_B.toml", f"load.level_N={level}")
    end = sc.history.end_of_step_s
    assert end == pytest.approx(level / 1.5 * 1.72, rel=1e-12)
    r = rig.simulate(sc, at_steps=True, contact_table=False).traces
    t, p1 = r["t_s"], r["P1_kPa"]
    t_peak = float(t[np.argmax(p1)])
    assert end - 1e-9 <= t_peak <= end + sc.arm.close_s, (t_peak, end)
    assert float(np.interp(end, t, p1)) > 0.99 * float(p1.max())


@pytest.mark.slow
def test_levels_of_the_virtual_experiment_show_the_documents_level_facts():
    """001 App. A on noise-free traces of experiment B: 0.75 N much lower than 1.5 N, 2.25 N only
    slightly higher and flatter (constant sand flow: the same rise, held for a shorter or longer
    time, while the outflow catches up)."""
    runs = {lv: traces("model_B.toml", f"load.level_N={lv}").traces for lv in (0.75, 1.5, 2.25)}
    pk = {lv: float(np.max(tr["P1_kPa"])) for lv, tr in runs.items()}
    up_low, up_high = pk[1.5] / pk[0.75] - 1.0, pk[2.25] / pk[1.5] - 1.0
    assert up_low > 0.15 and up_high > 0.0 and up_low > 1.5 * up_high

    def time_near_peak(tr):
        p = tr["P1_kPa"]
        return float(np.sum(p > 0.9 * p.max())) * 0.01

    assert time_near_peak(runs[2.25]) > 1.2 * time_near_peak(runs[1.5])
    # before the lowest level's stream ends the runs are one and the same test: with local error
    # control of the steps (the default fixed schedule differs between levels early in the rise, by
    # ~2 % of the 0.75 N peak, because its steps are laid out between different breakpoints)
    acc = {
        lv: traces("model_B.toml", f"load.level_N={lv}", "solver.local_tolerance=1e-3").traces
        for lv in (0.75, 2.25)
    }
    early = acc[0.75]["t_s"] < 0.8
    np.testing.assert_allclose(
        acc[2.25]["P1_kPa"][early], acc[0.75]["P1_kPa"][early], rtol=0, atol=1e-3 * pk[0.75]
    )
