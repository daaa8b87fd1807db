"""Constitutive laws (issue 4): viscoelastic solid, strain-dependent permeability,
transverse isotropy, layered disc, parameter checks."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, VERIFICATION, run_scene
from scipy.integrate import solve_ivp
from scipy.sparse import diags

from vlab.cli import main
from vlab.core.errors import ConfigError, ParameterError
from vlab.physics.materials import TransverselyIsotropic, from_parameters, isotropic_d
from vlab.scenes import indentation as rig
from vlab.scenes.common import load_history
from vlab.scenes.verification import STEP_FIRST_REL, build_model, scene_from_config
from vlab.solve.integrate import drained_solve, integrate
from vlab.solve.integrators import INTEGRATORS
from vlab.solve.schedules import make_schedule
from vlab.solve.stats import SolverStats
from vlab.solve.step_solvers import NewtonStepSolver
from vlab.workflows.runner import resolve

PRONY = [
    'material.solid="prony"',
    "material.E_inf_MPa=0.3",
    "material.branch_E_MPa=[0.2, 0.1]",
    "material.branch_tau_s=[1.7, 20.0]",
]


def _prony_modulus(t):
    return 0.3 + 0.2 * np.exp(-t / 1.7) + 0.1 * np.exp(-t / 20.0)


def test_viscoelastic_drained_limit_is_prony_relaxation():
    """Very permeable disc, step strain: after the (fast) drainage F(t) = pi a^2 eps E(t)."""
    cfg, out = run_scene(
        "unconfined_relaxation.toml",
        *PRONY,
        "material.nu=0.3",
        "material.k_mm4_Ns=1e5",
        "load.ramp_s=0.0",
        "load.hold_s=100.0",
        'solver.time_integration="bdf2"',
        "solver.first_step_rel=1e-6",
    )
    tr = out.traces
    a, eps = cfg["specimen"]["radius_mm"], cfg["load"]["target"]
    late = tr[tr["t_s"] > 5e-3]  # the drainage time a^2 / (H_A k) is 2e-4 s
    exact = np.pi * a**2 * eps * _prony_modulus(late["t_s"].to_numpy())
    err = np.max(np.abs(late["F_N"] - exact)) / exact.max()
    print("Prony drained limit: max error", err)
    assert err < 2e-3


def test_viscoelastic_instantaneous_and_equilibrium_moduli():
    """Step strain: F(0+) is the incompressible response with the instantaneous modulus,
    the long-time force the drained response with the equilibrium modulus."""
    cfg, out = run_scene(
        "unconfined_relaxation.toml", *PRONY, "material.nu=0.3", "load.ramp_s=0.0", "load.hold_s=40000.0"
    )
    tr = out.traces
    a, eps, nu = cfg["specimen"]["radius_mm"], cfg["load"]["target"], 0.3
    e_inst, e_inf = 0.6, 0.3
    mu_inst = e_inst / (2 * (1 + nu))
    assert tr["F_N"].iloc[0] == pytest.approx(3 * mu_inst * eps * np.pi * a**2, rel=1e-8)
    assert tr["F_N"].iloc[-1] == pytest.approx(e_inf * eps * np.pi * a**2, rel=1e-4)


@pytest.mark.slow
def test_maxwell_time_step_convergence_order():
    """Viscoelastic ramp creep: the exact exponential update keeps BDF2 second order."""
    base = [
        'material.solid="maxwell"',
        "material.E0_MPa=0.3",
        "material.E1_MPa=0.2",
        "material.tau1_s=300.0",
        "material.nu=0.1",
        'solver.time_integration="bdf2"',
        "solver.steps_per_level=2",
    ]
    u = {
        tr: run_scene("confined_ramp_creep.toml", *base, f"solver.time_refine={tr}")[1]
        .traces["u_top_mm"]
        .to_numpy()
        for tr in (1, 2, 3, 7)
    }
    e = np.array([np.max(np.abs(u[k] - u[7])) for k in (1, 2, 3)])
    orders = np.log2(e[:-1] / e[1:])
    print("Maxwell BDF2 time errors", e, "orders", orders)
    assert np.all(np.abs(orders - 2) < 0.3)


@pytest.mark.slow
def test_model_J_creeps_after_the_pressure_has_gone():
    """001 §3.3.3: with the viscoelastic disc the indenter still moves once the pressures are
    nearly gone; with the elastic disc (F) the rest of the consolidation moves it far less."""
    growth = {}
    for name in ("model_J.toml", "model_F.toml"):
        cfg, src = resolve(ROOT / "rig_configs" / name, ["load.t_end_s=30.0", "instruments.noise=false"])
        tr = rig.simulate(rig.scene_from_config(cfg, src)).traces
        p = tr[[f"P{i}_kPa" for i in range(1, 5)]].abs().max(axis=1)
        t_gone = tr["t_s"][p < 0.1 * p.max()].loc[lambda s: s > 1.72].iloc[0]
        v = tr["V_mm"]
        growth[name] = (v.iloc[-1] - np.interp(t_gone, tr["t_s"], v)) / v.iloc[-1]
    print("indentation growth after P < 10 % of peak:", growth)
    assert growth["model_J.toml"] > 0.02
    assert growth["model_J.toml"] > 3 * growth["model_F.toml"]  # the solid creeps, not the fluid


@pytest.mark.slow
def test_rig_maxwell_overrides_and_a_vanishing_branch_is_elastic():
    """The rig takes E0/E1/tau1 overrides for a Maxwell disc; with E1 -> 0 it is the elastic disc
    of modulus E0 (same traces as model F with E = E0), and an override the law does not read
    is refused rather than ignored."""

    def traces(*over):
        cfg, src = resolve(ROOT / "rig_configs" / "model_F.toml", ["instruments.noise=false", *over])
        return rig.simulate(rig.scene_from_config(cfg, src)).traces

    ve = traces(
        'disc.material="PU15_maxwell"',
        "disc.E0_MPa=0.4",
        "disc.E1_MPa=1e-12",
        "disc.nu=0.38",
        "disc.k_mm4_Ns=22.5",
    )
    el = traces("disc.E_MPa=0.4", "disc.nu=0.38", "disc.k_mm4_Ns=22.5")
    for c in ("P1_kPa", "V_mm"):
        scale = np.abs(el[c]).max()
        assert np.max(np.abs(ve[c] - el[c])) < 1e-8 * scale
    stiff = traces(
        'disc.material="PU15_maxwell"',
        "disc.E0_MPa=0.4",
        "disc.E1_MPa=0.4",
        "disc.nu=0.38",
        "disc.k_mm4_Ns=22.5",
        "disc.tau1_s=100.0",
    )
    assert stiff["V_mm"].iloc[-1] < 0.8 * el["V_mm"].iloc[-1]  # a slow branch stiffens the 12 s test
    with pytest.raises(ConfigError, match="disc.E_MPa.*maxwell.*E0_MPa"):
        cfg, src = resolve(ROOT / "rig_configs" / "model_J.toml", ["disc.E_MPa=0.5"])
        rig.scene_from_config(cfg, src)


# ---------------------------------------------------------------- strain-dependent permeability


def _reference_1d(law, sigma0, ramp_s, t_eval, H=1.0, HA=None, n=400):
    """Nonlinear 1-D consolidation by the method of lines: de/dt = d/dz (k(e) H_A de/dz),
    e = -sigma/H_A at the drained top, de/dz = 0 at the bottom (e the dilatation)."""
    dz = H / n
    z = (np.arange(n) + 0.5) * dz

    def sig(t):
        return sigma0 * min(t / ramp_s, 1.0) if ramp_s else sigma0

    def rhs(t, e):
        e_top = -sig(t) / HA
        ext = np.concatenate([[e[0]], e, [2 * e_top - e[-1]]])  # mirror bottom, Dirichlet top
        k, _ = law.k(ext)
        kf = 0.5 * (k[1:] + k[:-1])
        flux = kf * HA * np.diff(ext) / dz
        return np.diff(flux) / dz

    jac_sparsity = diags([1.0, 1.0, 1.0], [-1, 0, 1], shape=(n, n))
    sol = solve_ivp(
        rhs,
        (0, t_eval[-1]),
        np.zeros(n),
        method="BDF",
        t_eval=t_eval,
        rtol=1e-9,
        atol=1e-12,
        jac_sparsity=jac_sparsity,
        max_step=ramp_s / 50 if ramp_s else np.inf,
    )
    e = sol.y
    u_top = -e.sum(axis=0) * dz
    p_bottom = HA * (1.5 * e[0] - 0.5 * e[1]) + np.array([sig(t) for t in t_eval])
    return u_top, p_bottom, z


@pytest.mark.parametrize(
    "law,params",
    [
        ("exponential", ["material.M=20.0"]),
        ("holmes_mow", ["material.M=5.0", "material.kappa=2.0", "material.solid_fraction=0.15"]),
        ("porosity", ["material.porosity=0.3"]),
    ],
)
@pytest.mark.slow
def test_strain_dependent_permeability_against_1d_reference(law, params):
    """10 % strain, k changing several-fold: settlement and bottom pressure within 1 %."""
    over = [
        f'material.permeability="{law}"',
        *params,
        "load.target=0.05",
        'solver.time_integration="bdf2"',
        "solver.refine=1",
    ]
    cfg, out = run_scene("confined_ramp_creep.toml", *over)
    tr = out.traces
    mat = from_parameters(cfg["material"])
    ha = mat.solid.aggregate_modulus_MPa
    e_end = -0.05 / ha
    k0 = mat.permeability.k(np.array([0.0]))[0][0]
    k_end = mat.permeability.k(np.array([e_end]))[0][0]
    assert max(k0 / k_end, k_end / k0) > 1.5  # a real contrast
    t = tr["t_s"].to_numpy()
    u_ref, p_ref, _ = _reference_1d(mat.permeability, 0.05, cfg["load"]["ramp_s"], t, HA=ha)
    u_eq = 0.05 / ha
    eu = np.max(np.abs(tr["u_top_mm"] - u_ref)) / u_eq
    ep = np.max(np.abs(tr["p_bottom_MPa"] - p_ref)) / 0.05
    print(law, f"k contrast {k0 / k_end:.2f}: max errors u {eu:.2e}, p {ep:.2e}")
    assert eu < 0.01 and ep < 0.01


@pytest.mark.slow
def test_newton_converges_quadratically():
    cfg, source = resolve(
        VERIFICATION / "confined_ramp_creep.toml",
        [
            'material.permeability="exponential"',
            "material.M=20.0",
            "load.target=0.05",
            'solver.time_integration="bdf2"',
        ],
    )
    sc = scene_from_config(cfg, source)
    model, probes = build_model(sc, 0)
    stats = SolverStats()
    newton = NewtonStepSolver(model, stats)
    hist = load_history(sc.ramp_s, sc.hold_s)
    sched = make_schedule([hist], sc.t_end, sc.characteristic_time_s, cfg["solver"], STEP_FIRST_REL)
    integrate(
        model, sched, INTEGRATORS["bdf2"], probes, np.array([sc.t_end]), step_solver=newton, stats=stats
    )
    iters = [len(r) - 1 for r in newton.residuals]
    assert max(iters) <= 5
    pairs = [(a, b) for r in newton.residuals for a, b in zip(r[:-1], r[1:]) if b > 1e-12 and a < 0.1]
    assert pairs, "no iterations to judge"
    assert all(b <= 50 * a * a for a, b in pairs), pairs
    print(f"Newton: {np.mean(iters):.2f} iterations per step, max {max(iters)}")


def test_zero_strain_coefficient_equals_constant_permeability():
    bdf2 = 'solver.time_integration="bdf2"'
    a = run_scene("confined_ramp_creep.toml", 'material.permeability="exponential"', "material.M=0.0", bdf2)[
        1
    ]
    b = run_scene("confined_ramp_creep.toml", bdf2)[1]
    assert np.max(np.abs(a.traces["u_top_mm"] - b.traces["u_top_mm"])) < 1e-10


# ---------------------------------------------------------------- transverse isotropy


def test_transverse_isotropy_isotropic_limit():
    ti = TransverselyIsotropic(0.5, 0.5, 0.3, 0.3, "theta")
    assert np.allclose(ti.d_matrix(), isotropic_d(0.5, 0.3), rtol=1e-12)
    for axis in ("r", "z"):
        ti = TransverselyIsotropic(0.5, 0.5, 0.3, 0.3, axis, G_L_MPa=0.5 / 2.6)
        assert np.allclose(ti.d_matrix(), isotropic_d(0.5, 0.3), rtol=1e-12)
    iso = run_scene("unconfined_relaxation.toml", "material.nu=0.3")[1].traces
    lim = run_scene(
        "unconfined_relaxation.toml",
        'material.solid="transversely_isotropic"',
        "material.E_L_MPa=0.5",
        "material.E_T_MPa=0.5",
        "material.nu_L=0.3",
        "material.nu_T=0.3",
    )[1].traces
    assert np.max(np.abs(iso["F_N"] - lim["F_N"])) < 1e-10 * iso["F_N"].abs().max()


def _ti_unconfined_equilibrium(d, a, eps):
    """Drained unconfined compression of a cylindrically orthotropic disc (fibres along theta):
    u_r = alpha r + beta r^k, k = sqrt(C_tt / C_rr) (Lekhnitskii), traction-free rim."""
    c11, c12, c13 = d[0, 0], d[0, 1], d[0, 2]
    c22, c23, c33 = d[1, 1], d[1, 2], d[2, 2]
    ez = -eps
    k = np.sqrt(c33 / c11)
    alpha = -(c12 - c23) * ez / (c11 - c33)
    beta = (-(c11 + c13) * alpha - c12 * ez) / ((c11 * k + c13) * a ** (k - 1))
    ur = alpha * a + beta * a**k
    force_t = np.pi * a**2 * ((c12 + c23) * alpha + c22 * ez) + 2 * np.pi * beta * (c12 * k + c23) * a ** (
        k + 1
    ) / (k + 1)
    return -force_t, ur


@pytest.mark.parametrize("axis", ["z", "theta"])
def test_transverse_isotropy_unconfined_equilibrium(axis):
    """Drained unconfined equilibrium against the analytical transversely isotropic solution."""
    over = [
        'material.solid="transversely_isotropic"',
        "material.E_L_MPa=5.0",
        "material.E_T_MPa=0.5",
        "material.nu_L=0.2",
        "material.nu_T=0.3",
        f'material.fibre_axis="{axis}"',
        "material.G_L_MPa=0.3",
    ]
    cfg, source = resolve(VERIFICATION / "unconfined_relaxation.toml", over)
    sc = scene_from_config(cfg, source)
    model, probes = build_model(sc, 0)
    x = drained_solve(model, sc.t_end)
    F, ur = probes["F_N"](x, sc.t_end), probes["ur_edge_mm"](x, sc.t_end)
    a, eps = sc.radius_mm, sc.target
    if axis == "z":  # uniaxial stress along the fibres
        F_ex, ur_ex = 5.0 * eps * np.pi * a**2, 0.2 * eps * a
    else:
        F_ex, ur_ex = _ti_unconfined_equilibrium(sc.material.solid.d_matrix(), a, eps)
    print(axis, F, F_ex, ur, ur_ex)
    assert F == pytest.approx(F_ex, rel=1e-6)
    assert ur == pytest.approx(ur_ex, rel=1e-6)


# ---------------------------------------------------------------- layered disc


@pytest.mark.slow
def test_layered_disc():
    """Layers of the core's own material change nothing beyond mesh error; less permeable
    surface layers hold the pressure longer."""

    def t2_t5(*over):
        cfg, src = resolve(ROOT / "rig_configs" / "model_F.toml", ["instruments.noise=false", *over])
        tr = rig.simulate(rig.scene_from_config(cfg, src)).traces
        return tuple(float(np.interp(t, tr["t_s"], tr["P1_kPa"])) for t in (1.72, 5.0))

    hom = t2_t5()
    same = t2_t5("disc.top_layer_mm=1.0", "disc.bottom_layer_mm=1.0")
    tight = t2_t5("disc.top_layer_mm=1.0", "disc.bottom_layer_mm=1.0", "disc.layer_k_factor=0.1")
    assert same[0] == pytest.approx(hom[0], rel=0.01) and same[1] == pytest.approx(hom[1], rel=0.01)
    assert tight[1] > 2 * hom[1]


# ---------------------------------------------------------------- bad parameters


@pytest.mark.parametrize(
    "over,key",
    [
        (
            ['material.solid="maxwell"', "material.E0_MPa=0.3", "material.E1_MPa=0.2", "material.tau1_s=0.0"],
            "material.tau1_s",
        ),
        (
            [
                'material.solid="maxwell"',
                "material.E0_MPa=-0.3",
                "material.E1_MPa=0.2",
                "material.tau1_s=1.0",
            ],
            "material.E0_MPa",
        ),
        (
            [
                'material.solid="prony"',
                "material.E_inf_MPa=0.3",
                "material.branch_E_MPa=[0.2]",
                "material.branch_tau_s=[1.0, 2.0]",
            ],
            "material.branch_tau_s",
        ),
        (
            [
                'material.solid="transversely_isotropic"',
                "material.E_L_MPa=1.0",
                "material.E_T_MPa=10.0",
                "material.nu_L=0.5",
                "material.nu_T=0.3",
            ],
            "material.nu_L",
        ),
        (
            [
                'material.solid="transversely_isotropic"',
                "material.E_L_MPa=1.0",
                "material.E_T_MPa=0.0",
                "material.nu_L=0.1",
                "material.nu_T=0.3",
            ],
            "material.E_T_MPa",
        ),
        (
            ['material.permeability="holmes_mow"', "material.M=1.0", "material.kappa=1.0"],
            "material.solid_fraction",
        ),
        (['material.permeability="exponential"', "material.M=-1.0"], "material.M"),
        (["material.nu=0.5"], "material.nu"),
    ],
)
def test_bad_material_parameters(tmp_path, capsys, over, key):
    argv = ["run", str(VERIFICATION / "unconfined_relaxation.toml"), "--out", str(tmp_path / "o")]
    for o in over:
        argv += ["--set", o]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert key in err and err.count("\n") == 1, err


def test_parameter_error_names_the_key():
    with pytest.raises(ParameterError) as info:
        from_parameters(
            {"solid": "maxwell", "E0_MPa": 0.3, "E1_MPa": 0.2, "tau1_s": -1.0, "nu": 0.3, "k_mm4_Ns": 1.0}
        )
    assert info.value.key == "tau1_s"
