"""Verification of the biphasic solver against analytical solutions (issue 2).

Accuracy at the default refinement, observed convergence orders in space and time,
and the drained / undrained limits.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import VERIFICATION, compute_errors, moduli, run_scene

from vlab.physics import analytic
from vlab.scenes.common import load_history
from vlab.scenes.verification import STEP_FIRST_REL, build_model, scene_from_config
from vlab.solve.integrate import drained_solve, integrate
from vlab.solve.integrators import INTEGRATORS
from vlab.solve.schedules import make_schedule
from vlab.workflows.runner import resolve

SCENES = [
    "confined_creep.toml",
    "confined_ramp_creep.toml",
    "confined_relaxation.toml",
    "unconfined_relaxation.toml",
]


@pytest.mark.parametrize("integrator", ["backward_euler", "bdf2"])
@pytest.mark.parametrize("scene", SCENES)
def test_default_accuracy_below_half_percent(scene, integrator):
    """At refine = 0 every trace is within 0.5 % of its equilibrium value over the whole history."""
    cfg, out = run_scene(scene, f'solver.time_integration="{integrator}"')
    errors = compute_errors(cfg, out.traces)
    print(scene, integrator, {k: f"{v:.2e}" for k, v in errors.items()})
    assert max(errors.values()) < 5e-3, errors


def _solve_at(scene: str, t_eval: float, *overrides: str):
    """Model and state of a shipped scene at one time (fields kept there)."""
    cfg, source = resolve(VERIFICATION / scene, list(overrides))
    sc = scene_from_config(cfg, source)
    model, probes = build_model(sc, cfg["solver"]["refine"])
    hist = load_history(sc.ramp_s, sc.hold_s)
    sched = make_schedule([hist], sc.t_end, sc.characteristic_time_s, cfg["solver"], STEP_FIRST_REL)
    res = integrate(
        model,
        sched,
        INTEGRATORS[cfg["solver"]["time_integration"]],
        probes,
        np.array([t_eval]),
        field_times=np.array([t_eval]),
    )
    return cfg, sc, model, res


def _confined_profile_errors(cfg, sc, model, x, t):
    """Relative L2 errors of p(z) and u_z(z) against Terzaghi's series at time t."""
    ha, _, k = moduli(cfg)
    b = model.basis
    z_g = b.x[..., 1].ravel()
    sigma = cfg["load"]["target"]
    zf = np.linspace(0.0, sc.height_mm, 20001)
    ref = analytic.confined_creep(
        np.array([t]),
        height_mm=sc.height_mm,
        HA_MPa=ha,
        k_mm4_Ns=k,
        stress_MPa=sigma,
        ramp_s=sc.ramp_s,
        z_mm=zf,
    )
    p_f = ref.p_MPa[0]
    s_t = sigma * min(t / sc.ramp_s, 1.0) if sc.ramp_s else sigma
    # u_z(z) = int_0^z (p - sigma(t)) / H_A dz'  (bottom fixed)
    du = (p_f - s_t) / ha
    u_f = np.concatenate([[0.0], np.cumsum(0.5 * (du[1:] + du[:-1]) * np.diff(zf))])
    p_ex = np.interp(z_g, zf, p_f)
    u_ex = np.interp(z_g, zf, u_f)
    cells = model.mesh.cells
    p_h = np.einsum("gj,ej->eg", b.M, x[model.dofs.cell_p(cells)]).ravel()
    uz = x[2 * cells + 1]
    u_h = np.einsum("gk,ek->eg", b.N, uz).ravel()
    w = b.dV.ravel()
    ep = np.sqrt(np.sum(w * (p_h - p_ex) ** 2) / np.sum(w * p_ex**2))
    eu = np.sqrt(np.sum(w * (u_h - u_ex) ** 2) / np.sum(w * u_ex**2))
    return ep, eu


@pytest.mark.slow  # three mesh levels at time_refine 3: 8-9 s
def test_mesh_convergence_orders():
    """L2 errors of p(z) and u_z(z) fall as O(h^2) (ramp creep at the ramp end).

    O(h^2) is the Q1 pressure's rate; in the coupled problem the Q2 displacement is bound
    to it (u_z' = (p - sigma) / H_A), so it converges at the same rate, as does the
    O(h^2)-consistent pressure stabilisation.
    """
    errs = []
    for r in (0, 1, 2):
        cfg, sc, model, res = _solve_at(
            "confined_ramp_creep.toml",
            200.0,
            f"solver.refine={r}",
            'solver.time_integration="bdf2"',
            "solver.time_refine=3",
        )
        errs.append(_confined_profile_errors(cfg, sc, model, res.fields[0][1], 200.0))
    errs = np.array(errs)
    orders = np.log2(errs[:-1] / errs[1:])
    print("L2 errors p, u:", errs.tolist(), "observed orders p:", orders[:, 0], "u:", orders[:, 1])
    assert np.all(orders[:, 0] > 1.8), orders
    assert np.all(orders[:, 1] > 1.8), orders


@pytest.mark.parametrize("integrator,order", [("backward_euler", 1), ("bdf2", 2)])
@pytest.mark.parametrize(
    "scene",
    [
        "confined_ramp_creep.toml",
        pytest.param("unconfined_relaxation.toml", marks=pytest.mark.slow),  # 5 s each
    ],
)
def test_time_step_convergence_order(scene, integrator, order):
    """Halving every step reduces the time error by 2^order (reference: 64x finer steps)."""
    key = "u_top_mm" if scene.startswith("confined") else "F_N"
    base = [f'solver.time_integration="{integrator}"', "solver.steps_per_level=2"]
    runs = {
        tr: run_scene(scene, *base, f"solver.time_refine={tr}")[1].traces[key].to_numpy()
        for tr in (1, 2, 3, 7)
    }
    ref = runs[7]
    e = np.array([np.max(np.abs(runs[tr] - ref)) for tr in (1, 2, 3)])
    observed = np.log2(e[:-1] / e[1:])
    print(scene, integrator, "time errors", e, "observed orders", observed)
    assert np.all(np.abs(observed - order) < 0.3), observed


def test_equilibrium_equals_drained_elastic_solution():
    """At the end of a long hold the transient state is the drained elastic one (p -> 0)."""
    cfg, sc, model, res = _solve_at("confined_creep.toml", 40000.0, "load.hold_s=40000.0")
    x_eq = drained_solve(model, 40000.0)
    x = res.fields[0][1]
    nu = model.dofs.n_u
    assert np.max(np.abs(x[:nu] - x_eq[:nu])) < 1e-6 * np.max(np.abs(x_eq[:nu]))
    assert np.max(np.abs(x[nu:])) < 1e-6 * cfg["load"]["target"]
    ha, _, _ = moduli(cfg)
    u_top = -x_eq[1 + 2 * model.mesh.boundary_nodes("top")]
    assert np.allclose(u_top, cfg["load"]["target"] * sc.height_mm / ha, rtol=1e-10)


def test_unconfined_equilibrium_force_and_rim():
    """Drained unconfined compression: F = E eps pi a^2 and u_r(a) = nu eps a."""
    cfg, sc, model, res = _solve_at("unconfined_relaxation.toml", 5100.0)
    x = drained_solve(model, 5100.0)
    m, ld, a = cfg["material"], cfg["load"], sc.radius_mm
    top = model.mesh.boundary_nodes("top")
    force = -np.sum(model.reaction(x, 5100.0, 2 * top + 1))
    rim = top[np.argmax(model.mesh.points[top, 0])]
    assert force == pytest.approx(m["E_MPa"] * ld["target"] * np.pi * a**2, rel=1e-10)
    assert x[2 * rim] == pytest.approx(m["nu"] * ld["target"] * a, rel=1e-10)


def test_instantaneous_response_is_incompressible_elastic():
    """A step strain: F(0+) = 3 mu eps pi a^2 (incompressible solid), u_r(a) = eps a / 2."""
    cfg, out = run_scene("unconfined_relaxation.toml", "load.ramp_s=0.0")
    _, mu, _ = moduli(cfg)
    eps, a = cfg["load"]["target"], cfg["specimen"]["radius_mm"]
    first = out.traces.iloc[0]
    assert first["t_s"] == 0.0
    assert first["F_N"] == pytest.approx(3 * mu * eps * np.pi * a**2, rel=1e-10)
    assert first["ur_edge_mm"] == pytest.approx(0.5 * eps * a, rel=1e-10)


def test_confined_step_starts_undrained():
    """Step creep at t = 0+: no settlement yet, the pore pressure carries the whole load."""
    cfg, out = run_scene("confined_creep.toml")
    first = out.traces.iloc[0]
    assert abs(first["u_top_mm"]) < 1e-12
    assert first["p_bottom_MPa"] == pytest.approx(cfg["load"]["target"], rel=1e-10)
