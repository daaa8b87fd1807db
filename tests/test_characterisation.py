"""The documents' characterisation tests as scenes (issue 16): the unconfined step test and the
falling-head permeameter, verified against closed forms, a conservation law and a convergence
study; bad input refused with one line.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vlab.cli import main
from vlab.physics.analytic.characterisation import (
    falling_head,
    falling_head_time_constant_s,
    line_fit,
    ramp_averaged,
    series_permeability,
    step_test_stress,
)
from vlab.scenes.reservoir import permeameter_model, steady_flow_factor
from vlab.scenes.specimen import disc_from_config
from vlab.scenes.unconfined_steps import protocol
from vlab.workflows.runner import execute, resolve

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "rig_configs" / "characterisation"
STEPS, HEAD = SCENES / "unconfined_steps.toml", SCENES / "falling_head.toml"


def _run(scene: Path, *overrides: str):
    cfg, source = resolve(scene, list(overrides))
    return cfg, execute(cfg, source)


def _boltzmann(cfg: dict, G) -> np.ndarray:
    """The readings of a drained solid of relaxation modulus G (the closed form)."""
    st, h = cfg["steps"], cfg["disc"]["height_mm"]
    _, starts, t_read = protocol(st)
    times = np.concatenate([[0.0], starts])
    increments = np.concatenate([[st["initial_mm"]], np.full(starts.size, st["step_mm"])]) / h
    return step_test_stress(t_read, G, times, increments, st["ramp_s"])


# ------------------------------------------------------------------------------- the step test


@pytest.mark.parametrize(
    "material", [("0.25", "0.38", "84.1"), ("0.4", "0.3", "22.5"), ("0.08", "0.38", "510.2")]
)
def test_step_test_returns_E_of_an_elastic_disc(material):
    """Homogeneous linear elastic, constant k: the readings 270 s after each step are drained,
    uniaxial (frictionless plates), so the fit returns the material's own E."""
    e, nu, k = material
    cfg, out = _run(STEPS, 'disc.material="PU15"', f"disc.E_MPa={e}", f"disc.nu={nu}", f"disc.k_mm4_Ns={k}")
    fit = out.info["fit"]
    assert fit["E_MPa"] == pytest.approx(float(e), rel=1e-3)
    assert abs(fit["intercept_MPa"]) < 1e-3 * float(e) * 0.15
    rd = out.table("readings")
    assert np.allclose(rd["strain"], [0.07, 0.09, 0.11, 0.13, 0.15])


def test_step_test_of_a_viscoelastic_solid_against_its_relaxation_modulus():
    """A drained Maxwell solid (very permeable disc): every reading is the Boltzmann superposition
    of the analytic relaxation modulus over the displacement history; each step's own modulus is
    G at the reading time after its (ramped) step when the hold has relaxed the steps before it,
    while the documents' line through the readings returns the long-time modulus E0 (each
    reading carries the same unrelaxed part of its own step, which the intercept takes)."""
    e0, e1, tau = 0.3, 0.2, 20.0

    def G(t):
        return e0 + e1 * np.exp(-np.asarray(t, float) / tau)

    cfg, out = _run(
        STEPS,
        'disc.solid="maxwell"',
        f"disc.E0_MPa={e0}",
        f"disc.E1_MPa={e1}",
        f"disc.tau1_s={tau}",
        "disc.nu=0.38",
        "disc.k_mm4_Ns=1e5",
        "steps.read_s=20.0",
    )
    rd = out.table("readings")
    ref = _boltzmann(cfg, G)
    assert np.max(np.abs(rd["stress_MPa"] / ref - 1)) < 1e-4
    g_read = float(ramp_averaged(G, np.array([20.0]), cfg["steps"]["ramp_s"])[0])
    assert g_read > 1.2 * e0  # the reading time matters: G(20 s) is far from E0
    assert np.allclose(rd["step_modulus_MPa"], g_read, rtol=1e-2)
    e_ref, _ = line_fit(rd["strain"], ref)
    assert out.info["fit"]["E_MPa"] == pytest.approx(e_ref, rel=1e-4)
    assert out.info["fit"]["E_MPa"] == pytest.approx(e0, rel=1e-2)


def test_step_test_of_the_documents_maxwell_solid_reads_its_modulus_at_270_s():
    """The documents' 3-parameter solid (E0 0.3, E1 0.2, lambda1 1.7 s) under the documents'
    protocol: the readings are the superposition of G, and E = G(270 s) (= E0 to 1e-60), not the
    instantaneous 0.5 MPa."""

    def G(t):
        return 0.3 + 0.2 * np.exp(-np.asarray(t, float) / 1.7)

    cfg, out = _run(STEPS, 'disc.material="PU15_maxwell"', "disc.k_mm4_Ns=1e4")
    assert np.max(np.abs(out.table("readings")["stress_MPa"] / _boltzmann(cfg, G) - 1)) < 1e-4
    assert out.info["fit"]["E_MPa"] == pytest.approx(float(G(270.0)), rel=1e-3)


def test_step_test_of_a_transversely_isotropic_disc_reads_the_axial_modulus():
    """Fibres along z: uniaxial stress along the fibres, so E = E_L (E_T across them)."""
    _, out = _run(
        STEPS,
        'disc.solid="transversely_isotropic"',
        "disc.E_L_MPa=0.6",
        "disc.E_T_MPa=0.2",
        "disc.nu_L=0.3",
        "disc.nu_T=0.3",
        'disc.fibre_axis="z"',
        "disc.G_L_MPa=0.1",
        "disc.k_mm4_Ns=200.0",
    )
    assert out.info["fit"]["E_MPa"] == pytest.approx(0.6, rel=1e-3)


# ------------------------------------------------------------------------------- the permeameter


def test_permeameter_head_of_a_rigid_disc_decays_exponentially():
    """Sealed rim (1-D flow), a rigid disc: h = h0 exp(-t / tau), tau = d^2 L / (D^2 k rho g) (Darcy
    through the disc and the tube's continuity), and the documents' formula returns k."""
    cfg, out = _run(HEAD, 'permeameter.rim="sealed"', "disc.E_MPa=1000.0", "permeameter.repeats=2")
    tr = out.table()
    tau = falling_head_time_constant_s(84.1, 10.0, 20.0, 10.0, out.info["rho_g_N_mm3"])
    assert tau == pytest.approx(out.info["head_time_constant_s"])
    exact = falling_head(tr["t_repeat_s"], 1000.0, tau)
    assert np.max(np.abs(tr["h_mm"] / exact - 1)) < 1e-4
    assert out.info["permeability"]["k_mm4_Ns"] == pytest.approx(84.1, rel=1e-4)
    assert out.info["steady_flow_factor"] == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("material", ["PU15", "PU10", "PU20"])
def test_permeameter_returns_k_of_a_compliant_elastic_disc(material):
    """Homogeneous linear elastic, constant k, the flow one-dimensional: k within 1 % of the
    material's own (the disc's compliance shifts only the first pair after each fill, by its
    seepage compaction), and the quasi-steady compaction is P L / (2 H_A)."""
    cfg, out = _run(HEAD, f'disc.material="{material}"', 'permeameter.rim="sealed"', "permeameter.repeats=2")
    disc = disc_from_config(cfg["disc"], "test")
    k = out.info["permeability"]["k_mm4_Ns"]
    assert k == pytest.approx(disc.core.permeability.k_mm4_Ns, rel=1e-2)
    tr = out.table()
    last = -1
    P = tr["h_mm"][last] * out.info["rho_g_N_mm3"]
    ha = disc.core.solid.aggregate_modulus_MPa
    assert tr["u_top_mm"][last] == pytest.approx(P * 10.0 / (2 * ha), rel=1e-2)


def test_permeameter_of_a_layered_disc_returns_the_series_permeability():
    """Less permeable surface layers (1 mm, k x 0.4, moduli x 1.25): one-dimensional flow reads the
    layers' harmonic mean, L / sum(L_i / k_i), not the core's k."""
    _, out = _run(
        HEAD,
        'permeameter.rim="sealed"',
        "disc.top_layer_mm=1.0",
        "disc.bottom_layer_mm=1.0",
        "disc.layer_k_factor=0.4",
        "disc.layer_E_factor=1.25",
        "permeameter.repeats=2",
    )
    series = series_permeability([1.0, 8.0, 1.0], [0.4 * 84.1, 84.1, 0.4 * 84.1])
    assert series < 0.8 * 84.1
    assert out.info["permeability"]["k_mm4_Ns"] == pytest.approx(series, rel=1e-2)


def test_permeameter_conserves_the_oil():
    """Every step: the oil leaving the tube = the oil leaving through the filter + the oil drawn by
    the disc's deformation (the sum of the discrete mass balance over every pressure row)."""
    _, out = _run(HEAD, "permeameter.repeats=2")
    tr = out.table()
    q, qf, dv = tr["q_tube_mm3_s"], tr["q_filter_mm3_s"], tr["dV_mm3_s"]
    assert np.max(np.abs(q - qf - dv)) < 1e-8 * np.max(np.abs(q))
    assert np.max(np.abs(dv[-20:])) < 0.01 * np.max(np.abs(qf[-20:]))  # compliance: small late on


def test_clamped_rim_reads_a_higher_k_by_the_steady_flow_factor():
    """Under a clamped rim the flow spreads through the disc beyond the opening, so the documents'
    formula (which divides by the opening's area) reads more than the material's k; the transient
    run reads k0 times the steady Darcy flow factor of the same mesh (within the disc's compliance)."""
    cfg, out = _run(HEAD, "permeameter.repeats=1")
    factor = out.info["steady_flow_factor"]
    assert factor > 1.3
    assert out.info["permeability"]["k_mm4_Ns"] == pytest.approx(84.1 * factor, rel=5e-3)


def test_clamped_flow_factor_converges_under_mesh_refinement():
    """The steady flow factor of the clamped permeameter under two refinements: the differences
    shrink at an observed order above 1 (the flux is singular at the edge of the opening), and
    refine 0 is within 1 % of the extrapolated limit."""
    cfg, _ = resolve(HEAD, [])
    disc = disc_from_config(cfg["disc"], "test")
    f = [
        steady_flow_factor(
            permeameter_model(disc, 20.0, "clamped", "impervious", "frictionless", 1.0, r), 84.1, 20.0, 10.0
        )
        for r in range(3)
    ]
    order = np.log2((f[0] - f[1]) / (f[1] - f[2]))
    print("flow factors", f, "observed order", order)
    assert order > 1.0
    limit = f[2] - (f[1] - f[2]) / (2**order - 1)
    assert abs(f[0] / limit - 1) < 1e-2


def test_permeameter_with_strain_dependent_permeability_reads_below_k0_rising_as_the_head_falls():
    """Lai-Mow k = k0 exp(M e): the seepage compacts the disc towards the filter, so every pair
    reads less than k0, and less at a higher head (more compaction)."""
    _, out = _run(
        HEAD,
        'permeameter.rim="sealed"',
        'disc.permeability="exponential"',
        "disc.M=20.0",
        'disc.material="PU10"',
        "permeameter.repeats=1",
    )
    k = np.asarray(out.table("readings")["k_mm4_Ns"])
    assert np.all(k < 510.2)
    assert np.all(np.diff(k[1:]) > 0)  # after the first pair (the fill's compaction)
    assert out.stats.newton_iterations > 0


# ------------------------------------------------------------------------------- the command


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize(
    "cmd, key",
    [
        (["run", str(HEAD), "--set", "permeameter.h_end_mm=-10"], "permeameter.h_end_mm"),
        (["run", str(HEAD), "--set", "permeameter.h_start_mm=0"], "permeameter.h_start_mm"),
        (["run", str(HEAD), "--set", "permeameter.h_end_mm=1200"], "permeameter.h_end_mm"),
        (["run", str(STEPS), "--set", "steps.step_mm=2.0"], "steps.step_mm"),
        (["run", str(STEPS), "--set", "steps.read_s=301"], "steps.read_s"),
        (["characterise", "--material", "PU15", "--set", "steps.read_s=400"], "steps.read_s"),
        (["characterise", "--material", "PU15", "--set", "permeameter.h_end_mm=-1"], "permeameter.h_end_mm"),
        (["characterise", "--material", "PU15", "--set", "steps.n_steps=60"], "steps.step_mm"),
        (["characterise", "--material", "NOPE"], "disc.material"),
        (["characterise", "--material", "PU15", "--set", "load.level_N=1"], "load.level_N"),
    ],
)
def test_bad_input_is_one_line_naming_the_key(cmd, key, tmp_path, capsys):
    out = tmp_path / "out"
    assert main([*cmd, "--out", str(out)]) == 2
    line = _error_line(capsys)
    assert key in line
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.slow
def test_characterise_writes_the_record_and_its_page(tmp_path, capsys):
    out = tmp_path / "char"
    assert (
        main(["characterise", "--material", "PU15", "--set", "permeameter.repeats=2", "--out", str(out)]) == 0
    )
    rec = json.loads((out / "characterisation.json").read_text())
    assert rec["synthetic"] is True and "NOT A LABORATORY" in rec["notice"]
    assert rec["E_MPa"] == pytest.approx(0.25, rel=1e-3)
    doc = rec["documents"]
    assert (doc["E_MPa"], doc["k_mm4_Ns"], doc["k_sd_mm4_Ns"]) == (0.25, 84.1, 3.2)  # 001 Table 1
    assert len(rec["E"]["strain"]) == 5 and len(rec["k"]["k_readings_mm4_Ns"]) == 10
    assert rec["k_mm4_Ns"] == pytest.approx(np.mean(rec["k"]["k_readings_mm4_Ns"]))
    for kind in ("unconfined_steps", "falling_head"):
        assert (out / kind / "run.json").is_file() and (out / kind / "readings.csv").is_file()
    assert (out / "characterisation.pdf").stat().st_size > 10_000
    pdf = tmp_path / "again.pdf"
    assert main(["report", str(out), "--out", str(pdf)]) == 0
    for kind in ("unconfined_steps", "falling_head"):
        assert main(["report", str(out / kind), "--out", str(tmp_path / f"{kind}.pdf")]) == 0
    pymupdf = pytest.importorskip("pymupdf")
    for name in ("again", "unconfined_steps", "falling_head"):
        with pymupdf.open(tmp_path / f"{name}.pdf") as doc:
            for i, page in enumerate(doc, 1):
                pix = page.get_pixmap(dpi=40)
                img = np.frombuffer(pix.samples, np.uint8).reshape(pix.height, pix.width, pix.n)
                assert np.mean(np.any(img[..., :3] < 200, axis=-1)) > 0.02, f"{name} page {i} is nearly empty"
    with pymupdf.open(out / "characterisation.pdf") as doc:  # built in the staging folder
        text = doc[0].get_text()
    assert "char: virtual characterisation" in text and ".vlab-" not in text  # named as the folder it became
