"""Pressure oscillations and mass conservation (issue 2)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import VERIFICATION

from vlab.core.errors import StepFailure
from vlab.physics.model import BiphasicModel
from vlab.scenes.common import load_history
from vlab.scenes.verification import build_model, scene_from_config
from vlab.solve.integrate import integrate
from vlab.solve.integrators import INTEGRATORS
from vlab.solve.schedules import adaptive_control, make_schedule
from vlab.solve.stats import SolverStats
from vlab.solve.step_solvers import StepSolver
from vlab.workflows.runner import resolve


def _all_states(
    first_step_rel: float,
    integrator: str = "backward_euler",
    alpha: float | None = None,
    scene: str = "confined_creep.toml",
    *overrides: str,
):
    cfg, source = resolve(VERIFICATION / scene, [f"solver.first_step_rel={first_step_rel}", *overrides])
    sc = scene_from_config(cfg, source)
    model, _ = build_model(sc, cfg["solver"]["refine"])
    if alpha is not None:
        model = BiphasicModel(model.mesh, model.materials, model.bcs, stabilization=alpha)
    hist = load_history(sc.ramp_s, sc.hold_s)
    sched = make_schedule([hist], sc.t_end, sc.characteristic_time_s, cfg["solver"], first_step_rel)
    res = integrate(model, sched, INTEGRATORS[integrator], {}, sched.times, field_times=sched.times)
    return cfg, sc, model, sched, res


@pytest.mark.parametrize("integrator", ["backward_euler", "bdf2"])
@pytest.mark.parametrize("first_step_rel", [1e-8, 1e-6, 1e-4])
@pytest.mark.slow
def test_step_load_pressure_is_monotone(first_step_rel, integrator):
    """A step load with tiny first steps: p never exceeds the applied stress, never goes negative."""
    cfg, sc, model, sched, res = _all_states(first_step_rel, integrator)
    sigma = cfg["load"]["target"]
    p = np.array([x[model.dofs.n_u :] for _, x in res.fields])
    print(
        f"first step {first_step_rel:g} Tc: max p/sigma - 1 = {p.max() / sigma - 1:.2e}, "
        f"min p/sigma = {p.min() / sigma:.2e}"
    )
    assert p.max() <= sigma * (1 + 1e-9)
    assert p.min() >= -0.01 * sigma


def test_unstabilised_taylor_hood_overshoots():
    """The check above can fail: plain Taylor--Hood overshoots next to the drained top."""
    cfg, sc, model, sched, res = _all_states(1e-8, alpha=0.0)
    sigma = cfg["load"]["target"]
    p_max = max(x[model.dofs.n_u :].max() for _, x in res.fields)
    assert p_max > 1.05 * sigma


@pytest.mark.parametrize("scene", ["confined_ramp_creep.toml", "unconfined_relaxation.toml"])
def test_expelled_fluid_equals_solid_volume_change(scene):
    """Backward Euler: the flux leaving through drained pressure nodes, summed over the steps,
    equals the volume change of the solid, int div u dV; for confined compression both equal
    pi a^2 u_top."""
    cfg, sc, model, sched, res = _all_states(1e-5, "backward_euler", None, scene)
    nu = model.dofs.n_u
    drained = np.concatenate(model.bcs.drained_p) - nu
    Qt = model.Q.T.tocsr()
    expelled = [0.0]
    states = [x for _, x in res.fields]
    for x0, x1, dt in zip(states[:-1], states[1:], np.diff(sched.times)):
        # Q^T du + dt H p + S dp = -(volume leaving through the node in the step): the
        # residual of the mass balance at the drained nodes is the outflow there
        r = Qt @ (x1[:nu] - x0[:nu]) + dt * (model.H @ x1[nu:]) + model.S @ (x1[nu:] - x0[nu:])
        expelled.append(expelled[-1] - r[drained].sum())
    expelled = np.array(expelled)
    dv = np.array([-model.solid_volume_change(x) for x in states])  # compaction positive
    scale = np.abs(dv).max()
    assert np.max(np.abs(expelled - dv)) < 1e-10 * scale
    if scene.startswith("confined"):
        top = model.mesh.boundary_nodes("top")
        u_top = np.array([-x[2 * top[0] + 1] for x in states])
        assert np.allclose(dv, np.pi * sc.radius_mm**2 * u_top, rtol=1e-9, atol=1e-12 * scale)
    assert dv[-1] > 0.5 * scale  # fluid really left: the check is not vacuous


class Fragile(StepSolver):
    """Refuses steps longer than a limit, as a contact iteration might."""

    limit = 40.0

    def solve(self, c, b, t, dt=None, undrained=False):
        if dt is not None and dt > self.limit:
            raise StepFailure(f"step of {dt:g} s refused")
        return super().solve(c, b, t, dt, undrained)


def test_failed_steps_are_cut_back_and_recorded():
    """A step whose nonlinear solve fails is halved and retried; the run says so and still
    reaches the same answer (only the failing steps change)."""
    cfg, source = resolve(VERIFICATION / "confined_ramp_creep.toml", ['solver.time_integration="bdf2"'])
    sc = scene_from_config(cfg, source)
    model, probes = build_model(sc, 0)
    hist = load_history(sc.ramp_s, sc.hold_s)
    sched = make_schedule([hist], sc.t_end, sc.characteristic_time_s, cfg["solver"], 1e-5)
    assert sched.dts.max() > Fragile.limit
    t_out = np.array([100.0, 1000.0, sc.t_end])
    stats = SolverStats()
    res = integrate(
        model, sched, INTEGRATORS["bdf2"], probes, t_out, step_solver=Fragile(model, stats), stats=stats
    )
    ref = integrate(model, sched, INTEGRATORS["bdf2"], probes, t_out)
    assert stats.cutbacks > 0 and any("cut back" in n for n in stats.notes)
    assert stats.steps > sched.n_steps
    assert np.allclose(res.values["u_top_mm"], ref.values["u_top_mm"], rtol=2e-3)


def test_solver_stats_of_repeats_add_up():
    """Repeats report their summed effort; the worst held contact tension; one mesh size."""
    from vlab.solve.stats import SolverStats

    a = SolverStats(
        steps=3,
        rejected_steps=1,
        contact_cycles_held=1,
        held_tension_rel=2e-7,
        wall_s=0.5,
        n_dofs=10,
        notes=["a"],
    )
    b = SolverStats(
        steps=4,
        rejected_steps=2,
        contact_cycles_held=0,
        held_tension_rel=1e-7,
        wall_s=0.25,
        n_dofs=10,
        notes=["b"],
    )
    a.add(b)
    assert (a.steps, a.rejected_steps, a.contact_cycles_held, a.n_dofs) == (7, 3, 1, 10)
    assert a.held_tension_rel == 2e-7 and a.wall_s == 0.75 and a.notes == ["a", "b"]


def test_outputs_inside_cut_back_adaptive_steps_follow_the_substeps():
    """With error control, steps grow until the step solver refuses them and they are cut back
    into many substeps; output times inside such a step are interpolated between its substeps
    (they were extrapolated from its last two, 17 % off), and agree with an unhindered run."""
    cfg, source = resolve(
        VERIFICATION / "confined_ramp_creep.toml",
        ['solver.time_integration="bdf2"', "solver.local_tolerance=1e-3"],
    )
    sc = scene_from_config(cfg, source)
    model, probes = build_model(sc, 0)
    sched = make_schedule(
        [load_history(sc.ramp_s, sc.hold_s)], sc.t_end, sc.characteristic_time_s, cfg["solver"], 1e-5
    )
    t_out = np.array([1.0, 5.0, 10.0, 20.0, 50.0, 80.0, 100.0, 150.0, 200.0, 1000.0])

    def run(step_solver=None, stats=None):
        control = adaptive_control(cfg["solver"], sc.characteristic_time_s, 1e-5, sc.t_end)
        return integrate(
            model,
            sched,
            INTEGRATORS["bdf2"],
            probes,
            t_out,
            step_solver=step_solver,
            stats=stats,
            adaptive=control,
        )

    stats = SolverStats()
    fragile = Fragile(model, stats)
    fragile.limit = 5.0
    res, ref = run(fragile, stats), run()
    assert stats.cutbacks > 100  # the hindered run really is made of cut-back steps
    assert np.all(np.diff(res.step_times) > 0)
    assert np.allclose(res.values["u_top_mm"], ref.values["u_top_mm"], rtol=2e-3)
