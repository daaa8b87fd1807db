"""Accuracy on request (``solver.tolerance``), the parts that need no full solve: the Richardson
estimator and the planner on a family with a known error expansion, the meshes and the schedules
of the family, the refusal of a tolerance that cannot be met, the run record.  The scenes' own
contract (actual error against analytical solutions and the stored rig reference) is checked in
tests/test_accuracy_scenes.py."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import VERIFICATION

from vlab import cli
from vlab.core.errors import MeshError
from vlab.fem.mesh import Block, BoundaryLayer
from vlab.scenes import verification as ver
from vlab.scenes.accuracy import TimeFamily
from vlab.scenes.common import load_history
from vlab.solve import accuracy as acc
from vlab.solve.schedules import make_schedule
from vlab.workflows.runner import resolve

T = np.linspace(0.0, 5.0, 201)
EXACT = {"a": np.sin(T) + 2.0, "b": np.exp(-T), "fixed": np.ones_like(T)}


class Synthetic:
    """y(L, r) = exact + S(t) 2^(-q L) + E_i(t) 2^(-p_i r): Richardson is exact for it."""

    def __init__(self, space=1e-3, time=None, q=2.0, orders=None, dofs=10, growth=4.0):
        self.space, self.q = space, q
        self.time = time or {"first": 1e-2, "second": 1e-2}
        self.orders = orders or {"first": 1.0, "second": 2.0}
        self.dofs, self.growth = dofs, growth
        self.calls: list[acc.Member] = []

    def error(self, m: acc.Member) -> dict[str, np.ndarray]:
        es = self.space * 2.0 ** (-self.q * m.level)
        et = self.time[m.integrator] * 2.0 ** (-self.orders[m.integrator] * m.r)
        return {
            "a": es * np.cos(3 * T) * 3.0 + et * np.sin(T) * 3.0,
            "b": es * T * np.exp(-T) + et * np.exp(-2 * T),
            "fixed": 0.0 * T,
        }

    def run(self, m: acc.Member) -> acc.Sample:
        self.calls.append(m)
        e = self.error(m)
        steps = int(100 * 2.0**m.r)
        n = int(self.dofs * self.growth**m.level)
        return acc.Sample(m, {c: EXACT[c] + e[c] for c in EXACT}, steps, steps, 5, n, 0.0)

    def family(self, integrators=("first", "second"), budget_s=1800.0) -> acc.Family:
        return acc.Family(
            self.run,
            {i: int(100 * 2.0**-3) for i in integrators},
            {i: -3 for i in integrators},
            integrators,
            {"space": self.q, **{i: self.orders[i] for i in integrators}},
            (-2, 6),
            self.growth,
            pilot_level=-1,
            budget_s=budget_s,
        )

    def true_error(self, m: acc.Member) -> dict[str, float]:
        e = self.error(m)
        return {c: float(np.max(np.abs(e[c])) / np.max(np.abs(EXACT[c] + e[c]))) for c in ("a", "b")}


def test_richardson_estimates_a_known_expansion_exactly():
    syn = Synthetic()
    fam = syn.family()
    m = acc.Member("second", 1, 1)
    for x in acc.certificate(fam, m):
        fam.samples[x] = syn.run(x)
    est = acc.Estimates(fam)
    est.update()
    e = est.of(m)
    truth = syn.true_error(m)
    for c in ("a", "b"):
        assert e.total[c] == pytest.approx(truth[c], rel=1e-9)
        assert e.space.order[c] == pytest.approx(2.0, rel=1e-9)  # observed from the second neighbour
        assert e.time.order[c] == pytest.approx(2.0, rel=1e-9)
    assert "fixed" not in e.channels or e.total["fixed"] == 0.0
    assert e.space.observed and e.time.observed


def test_observed_orders_below_the_schemes_widen_the_estimate():
    """A channel converging at half the scheme's order (pre-asymptotic, or a kink) gets the observed
    order, so its estimate is 1/(sqrt 2 - 1) times the last difference, not 1/3 of it."""
    assert acc.observed_order(4.0, 1.0, 2.0) == pytest.approx(2.0)
    assert acc.observed_order(2.0, 1.0, 2.0) == pytest.approx(1.0)
    assert acc.observed_order(1.0, 1.0, 2.0) == pytest.approx(1.0)  # floor: half the order
    assert acc.observed_order(100.0, 1.0, 2.0) == pytest.approx(2.0)  # ceiling: the scheme's
    syn = Synthetic(q=1.0)  # the family converges at order 1 in space; the scheme claims 2
    fam = syn.family()
    fam.orders["space"] = 2.0
    m = acc.Member("second", 1, 1)
    for x in acc.certificate(fam, m):
        fam.samples[x] = syn.run(x)
    est = acc.Estimates(fam)
    est.update()
    space = est.of(m).space
    es_true = syn.space * 2.0**-1 * 3.0 / np.max(np.abs(fam.samples[m].channels["a"]))
    assert space.order["a"] == pytest.approx(1.0)
    assert space.relative["a"] == pytest.approx(es_true, rel=1e-9)


@pytest.mark.parametrize("tol", [3e-3, 1e-4, 1e-6])
def test_the_planner_delivers_the_tolerance_where_the_error_is(tol):
    """Delivered estimate = true error <= tol; a member one level coarser in space or in time
    would miss the planning target (the choice is not wasteful); the other integrator's pilot is
    made only when the plan is costly."""
    syn = Synthetic()
    fam = syn.family(("first", "second"))
    out = acc.solve_to_tolerance(fam, tol)
    m = out.member
    truth = syn.true_error(m)
    assert max(truth.values()) <= tol
    for c in truth:
        assert out.estimate.total[c] == pytest.approx(truth[c], rel=1e-9)
    for coarser in (m.coarser(d_level=1), m.coarser(d_r=1)):
        e = syn.error(coarser)
        bound = max(
            np.max(np.abs(e[c])) / np.max(np.abs(EXACT[c] + e[c])) for c in ("a", "b")
        )  # the sum of the parts' maxima is at least this
        assert bound > 0.5 * acc.TARGET * tol or not fam.valid(coarser)
    if tol <= 1e-4:  # a costly plan: the second-order integrator was tried and chosen
        assert m.integrator == "second"


def test_space_dominated_and_time_dominated_errors_move_different_knobs():
    space_heavy = acc.solve_to_tolerance(
        Synthetic(space=1e-1, time={"first": 1e-6, "second": 1e-6}).family(), 1e-4
    )
    time_heavy = acc.solve_to_tolerance(
        Synthetic(space=1e-6, time={"first": 1e-1, "second": 1e-1}).family(), 1e-4
    )
    assert space_heavy.member.level > time_heavy.member.level
    assert space_heavy.member.r < time_heavy.member.r


def test_the_configured_integrator_is_kept_when_not_chosen():
    syn = Synthetic()
    out = acc.solve_to_tolerance(syn.family(("first",)), 1e-4)
    assert out.member.integrator == "first"
    assert max(syn.true_error(out.member).values()) <= 1e-4
    assert all(m.integrator == "first" for m in syn.calls)


def test_an_unreachable_tolerance_stops_after_the_pilots_with_what_it_needs():
    syn = Synthetic()
    with pytest.raises(acc.ToleranceUnreachable) as exc:
        acc.solve_to_tolerance(syn.family(), 1e-12)
    msg = str(exc.value)
    assert "cannot be met within the limits" in msg and "would need mesh level" in msg
    assert "smallest tolerance within them is about" in msg and "\n" not in msg
    pilots = {m for m in syn.calls}
    assert all(m.level <= 0 and m.r <= 0 for m in pilots)  # nothing but the cheap pilots ran
    # a budget too small for the member the tolerance needs: refused too, naming the budget
    syn = Synthetic()
    with pytest.raises(acc.ToleranceUnreachable, match="budget_s = 0.01 s"):
        acc.solve_to_tolerance(syn.family(budget_s=0.01), 1e-6)


# ----------------------------------------------------------------------------- meshes and schedules


def test_mesh_levels_coarsen_and_refine_along_chosen_axes():
    b = Block(((0, 0), (1, 0), (1, 1), (0, 1)), 8, 4, BoundaryLayer(0.01), 1.0)
    assert (b.refined(-1).nx, b.refined(-1).ny) == (4, 2)
    assert (b.refined(2, "x").nx, b.refined(2, "x").ny) == (32, 4)
    assert (b.refined(-2, "x").nx, b.refined(-2, "x").ny) == (2, 4)
    with pytest.raises(MeshError, match="cannot be coarsened"):
        b.refined(-3)
    # refining y alone keeps the x positions (boundary layer included), and conversely
    assert np.allclose(b.refined(1, "y").points()[::1, ::2], b.points())
    assert np.allclose(b.refined(1, "x").refined(1, "y").points(), b.refined(1).points())
    # the boundary layer coarsens with the elements: a coarsened level-1 mesh is the level-0 one
    assert np.allclose(b.refined(1).refined(-1).points(), b.points())


def _scene(name: str, *overrides: str):
    cfg, src = resolve(VERIFICATION / name, list(overrides))
    return cfg, ver.scene_from_config(cfg, src)


@pytest.mark.parametrize("name", ["confined_ramp_creep.toml", "unconfined_relaxation.toml"])
def test_one_element_across_the_constant_direction_is_exact(name):
    """The tolerance mode refines only the direction the solution varies in; refining the other
    one changes no trace (to round-off)."""
    cfg, sc = _scene(name, "load.hold_s=200.0", 'solver.time_integration="bdf2"')
    hist = load_history(sc.ramp_s, sc.hold_s)
    sched = make_schedule([hist], sc.t_end, sc.characteristic_time_s, cfg["solver"], ver.STEP_FIRST_REL)
    other = "x" if ver.varying_axis(sc) == "y" else "y"
    base = ver._solve(sc, cfg, "", 0, "xy", sched, "bdf2").table()
    more = ver._solve(sc, cfg, "", 2, other, sched, "bdf2").table()
    for c in base.columns:
        scale = max(np.max(np.abs(base[c])), 1e-300)
        assert np.max(np.abs(more[c] - base[c])) / scale < 1e-9, c


def test_time_levels_split_every_step_and_land_on_forced_times():
    cfg, sc = _scene("confined_ramp_creep.toml")
    hist = load_history(sc.ramp_s, sc.hold_s)
    fam = TimeFamily([hist], sc.t_end, sc.characteristic_time_s, ver.STEP_FIRST_REL, (55.5, 1234.5))
    a, b = (fam.schedule(cfg["solver"], "bdf2", r).times for r in (0, 1))
    assert b.size - 1 == 2 * (a.size - 1)
    assert np.allclose(b[::2], a, rtol=1e-13, atol=0)  # every second step time is a coarser one
    for t in (55.5, 1234.5, 200.0):  # forced times and the ramp's end are step times
        assert np.min(np.abs(a - t)) < 1e-9
    # r = 0 has about the default schedule's steps (the family's base is one step per doubling)
    default = make_schedule(
        [hist],
        sc.t_end,
        sc.characteristic_time_s,
        {**cfg["solver"], "time_integration": "bdf2"},
        ver.STEP_FIRST_REL,
    )
    assert 0.7 < (a.size - 1) / default.n_steps < 1.4


# ----------------------------------------------------------------------------- the command line


def test_a_tolerance_that_cannot_be_met_is_one_line_and_nothing_is_written(tmp_path, capsys):
    out = tmp_path / "run"
    code = cli.main(
        [
            "run",
            str(VERIFICATION / "confined_creep.toml"),
            "--out",
            str(out),
            "--set",
            "solver.tolerance=1e-12",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1
    assert "solver.tolerance" in err and "would need mesh level" in err and "confined_creep.toml" in err
    assert not (out / "run.json").exists() and not (out / "traces.csv").exists()


def test_run_json_records_the_estimate_the_choice_and_the_cost(tmp_path):
    out = tmp_path / "run"
    code = cli.main(
        [
            "run",
            str(VERIFICATION / "confined_creep.toml"),
            "--out",
            str(out),
            "--set",
            "solver.tolerance=1e-2",
            "--set",
            "load.hold_s=1000.0",
        ]
    )
    assert code == 0
    rec = json.loads((out / "run.json").read_text())
    a = rec["info"]["accuracy"]
    assert a["tolerance"] == 1e-2 and "max over the output times" in a["norm"]
    assert set(a["estimated_error"]) == {"u_top_mm", "p_bottom_MPa", "sigma_top_MPa"}
    assert a["estimated_error"]["sigma_top_MPa"] == 0.0  # the applied stress: the same in every run
    assert max(a["estimated_bound"].values()) <= 1e-2
    for key in ("integrator", "mesh_level", "time_level", "steps", "n_dofs"):
        assert key in a["choice"]
    assert a["cost"]["members"] == len(a["members"]) >= 4
    assert a["cost"]["wall_s"] >= a["cost"]["delivered_wall_s"] > 0
    assert a["cost"]["predicted_s"] > 0 and a["cost"]["cpu_s"] > 0
