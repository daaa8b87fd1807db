"""Units of the model-selection study: the effective sample size and the criteria against hand
computation and lmfit, the identifiability flags, the class tables (quick tier: no solve)."""

from __future__ import annotations

import lmfit
import numpy as np
import pytest

from vlab.core.errors import ConfigError
from vlab.workflows.selection import criteria as crit
from vlab.workflows.selection.classes import parse_classes, presets
from vlab.workflows.selection.predict import meniscus_parameters, meniscus_template


def test_lag1_autocorrelation_and_effective_n_by_hand():
    r = np.array([1.0, 2.0, 3.0, 4.0])  # deviations -1.5 -0.5 0.5 1.5: (0.75 - 0.25 + 0.75) / 5
    assert crit.lag1_autocorrelation(r) == pytest.approx(0.25, abs=1e-15)
    assert crit.effective_n(r) == pytest.approx(4 * 0.75 / 1.25, abs=1e-12)
    alternating = np.array([1.0, -1.0] * 10)  # rho1 < 0 counts as white
    assert crit.effective_n(alternating) == 20
    assert crit.effective_n(np.ones(7)) == 7  # a constant series has no autocorrelation


def test_effective_n_of_ar1_noise():
    rng = np.random.default_rng(1401)
    n, rho = 40000, 0.8
    e = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = e[0]
    for i in range(1, n):
        x[i] = rho * x[i - 1] + np.sqrt(1 - rho**2) * e[i]
    assert crit.effective_n(x) == pytest.approx(n * (1 - rho) / (1 + rho), rel=0.05)
    white = rng.standard_normal(n)
    assert crit.effective_n(white) == pytest.approx(n, rel=0.03)
    assert crit.effective_n_total({"a": x, "b": white}) == pytest.approx(
        crit.effective_n(x) + crit.effective_n(white)
    )


def test_criteria_with_all_samples_are_lmfits():
    rng = np.random.default_rng(1402)
    t = np.linspace(0, 1, 300)
    y = 2.0 * np.exp(-t / 0.3) + 0.05 * rng.standard_normal(t.size)
    ps = lmfit.Parameters()
    ps.add("a", 1.0)
    ps.add("tau", 0.5, min=0.01)
    res = lmfit.minimize(lambda p: (p["a"] * np.exp(-t / p["tau"]) - y) / 0.05, ps)
    c = crit.criteria(res.chisqr, res.ndata, res.nvarys)
    assert c["aic"] == pytest.approx(res.aic, rel=1e-12)
    assert c["bic"] == pytest.approx(res.bic, rel=1e-12)
    ce = crit.criteria(res.chisqr, res.ndata, res.nvarys, n_eff=75.0)  # by hand
    neg2 = 75.0 * np.log(res.chisqr / res.ndata)
    assert ce["aic"] == pytest.approx(neg2 + 2 * 2, rel=1e-12)
    assert ce["bic"] == pytest.approx(neg2 + np.log(75.0) * 2, rel=1e-12)


def test_identifiability_flags():
    rel = np.array([0.01, 0.8, 0.02])
    corr = np.array([[1.0, 0.2, 0.995], [0.2, 1.0, 0.1], [0.995, 0.1, 1.0]])
    flags = crit.identifiability(["a", "b", "c"], rel, corr)
    assert flags["a"] and "|correlation| with c" in flags["a"][0]
    assert flags["b"] and "relative standard error" in flags["b"][0]
    assert flags["c"] and "|correlation| with a" in flags["c"][0]
    assert not any(crit.identifiability(["a", "b"], np.array([0.1, 0.2]), np.eye(2)).values())
    assert crit.relative_se(np.array([0.01, 0.02]), [True, False], np.array([1.3, 0.5])) == pytest.approx(
        [0.01 * np.log(10), 0.04]
    )


def test_class_tables():
    assert set(presets()) == {"elastic", "maxwell", "prony2", "layered", "layered_maxwell"}
    cls = parse_classes(
        {
            "elastic": {},
            "mx_bonded": {"preset": "maxwell", "overrides": {"disc.base": "bonded"}},
            "mine": {"overrides": {"disc.material": "PU15"}, "vary": ["disc.E_MPa=0.3:0.1:1"]},
        },
        "s.toml",
    )
    assert [c.name for c in cls] == ["elastic", "mx_bonded", "mine"]
    assert cls[1].overrides["disc.base"] == "bonded" and cls[1].vary == presets()["maxwell"].vary
    assert cls[2].paths == ["disc.E_MPa"]
    for bad, key in (
        ({"x": {"preset": "nope"}}, "classes.x.preset"),
        ({"x": {"vary": ["disc.E_MPa"]}}, "classes.x.overrides"),
        ({"elastic": {"bounds": 1}}, "classes.elastic.bounds"),
        ({"elastic": {"vary": []}}, "classes.elastic.vary"),
    ):
        with pytest.raises(ConfigError) as exc:
            parse_classes(bad, "s.toml")
        assert exc.value.key == key


def test_a_class_starts_from_another_class_fit():
    """start_from: the shared (or mapped) parameters start at the other class's fitted values,
    clipped to this class's bounds, the rest at their initial values; a preset's start_from
    lapses when its class is not in the study; a user's must name a class of the study, and
    the starts may not form a cycle."""
    from vlab.workflows.calibration.varied import Varied

    cls = {c.name: c for c in parse_classes({"maxwell": {}, "prony2": {}, "layered_maxwell": {}}, "s.toml")}
    assert cls["prony2"].start_from == "maxwell" and cls["layered_maxwell"].start_from == "maxwell"
    assert cls["maxwell"].start_from is None
    varied = []
    for item in cls["prony2"].vary:  # PATH=initial:lower:upper[:log]
        path, _, spec = item.partition("=")
        x0, lo, hi = (float(p) for p in spec.split(":")[:3])
        varied.append(Varied(path, x0, lo, hi, spec.endswith(":log")))
    fitted = {"disc.E0_MPa": 0.44, "disc.E1_MPa": 0.40, "disc.tau1_s": 500.0, "disc.k_mm4_Ns": 29.0}
    start = cls["prony2"].start(varied, fitted)
    initial = {v.path: v.initial for v in varied}
    assert start["disc.E_inf_MPa"] == 0.44  # mapped from E0
    assert start["disc.E1_MPa"] == 0.40 and start["disc.k_mm4_Ns"] == 29.0
    assert start["disc.tau1_s"] == 100.0  # clipped to prony2's upper bound
    assert start["disc.E2_MPa"] == initial["disc.E2_MPa"] and start["disc.tau2_s"] == initial["disc.tau2_s"]
    assert cls["prony2"].start(varied, None) is None
    alone = parse_classes({"prony2": {}}, "s.toml")[0]
    assert alone.start_from is None  # maxwell is not in the study: prony2 starts on its own
    own = parse_classes({"maxwell": {}, "prony2": {"start_from": ""}}, "s.toml")[1]
    assert own.start_from is None  # "": its own initial values
    kept = parse_classes({"maxwell": {}, "prony2": {"vary": list(cls["prony2"].vary[:2])}}, "s.toml")[1]
    assert kept.start_map == {"disc.E_inf_MPa": "disc.E0_MPa"}  # a replaced vary keeps the map's varied paths
    mine = {"overrides": {"disc.material": "PU15"}, "vary": ["disc.E_MPa=0.3:0.1:1"]}
    for bad, key in (
        ({"prony2": {"start_from": "maxwell"}}, "classes.prony2.start_from"),
        ({"a": {**mine, "start_from": "b"}, "b": {**mine, "start_from": "a"}}, "classes.a.start_from"),
        ({"a": {**mine, "start_from": "a"}}, "classes.a.start_from"),
        ({"a": {**mine, "start_map": {"disc.k_mm4_Ns": "disc.k_mm4_Ns"}}}, "classes.a.start_map"),
        ({"a": {**mine, "start_map": {"disc.E_MPa": "disc.E_MPa"}}}, "classes.a.start_map"),  # no start_from
        (
            {
                "maxwell": {},
                "a": {**mine, "start_from": "maxwell", "start_map": {"disc.E_MPa": "disc.E_MPa"}},
            },
            "classes.a.start_map",
        ),  # maxwell varies no disc.E_MPa
        ({"maxwell": {}, "a": {**mine, "start_from": 0}}, "classes.a.start_from"),
    ):
        with pytest.raises(ConfigError) as exc:
            parse_classes(bad, "s.toml")
        assert exc.value.key == key


def _after_task(item, prior):
    return (item, prior)


@pytest.mark.parametrize("workers", [1, 2])
def test_pmap_after_hands_each_item_its_prior(workers):
    """Items run after their priors and get their results; the results come in the items' order."""
    from vlab.workflows.pool import pmap_after

    out = pmap_after(_after_task, ["a", "b", "c", "d"], [None, 2, None, 1], workers)
    assert out[0] == ("a", None) and out[2] == ("c", None)
    assert out[1] == ("b", ("c", None))
    assert out[3] == ("d", ("b", ("c", None)))
    first = pmap_after(_after_task, ["a", "b"], [None, 0], workers, prior_of=lambda r: r[0])
    assert first[1] == ("b", "a")  # what prior_of takes of the prior's result
    for bad in ([None, 5], [1, 0], [0]):
        with pytest.raises(ValueError):
            pmap_after(_after_task, ["a", "b"][: len(bad)], bad, workers)


def test_meniscus_by_the_rule():
    core = {"solid": "maxwell", "E0_MPa": 0.4, "E1_MPa": 0.2, "tau1_s": 1.5, "nu": 0.38, "k_mm4_Ns": 20.0}
    same, d = meniscus_parameters(core, "PU15", "block_cut")
    assert same == {k: v for k, v in core.items() if k != "solid"} and set(d.values()) == {1.0}
    men, d = meniscus_parameters(core, "PU10", "block_cut")  # PU10 0.08 / PU15 0.25, 510.2 / 84.1
    assert men["E0_MPa"] == pytest.approx(0.4 * 0.08 / 0.25) and men["E1_MPa"] == pytest.approx(0.2 * 0.32)
    assert men["k_mm4_Ns"] == pytest.approx(20.0 * 510.2 / 84.1) and men["tau1_s"] == 1.5
    assert d["E0_MPa"] == pytest.approx(0.32) and d["k_mm4_Ns"] == 1.0
    none, d = meniscus_parameters(core, "PU20", "none")  # the characterisation: E_inf 0.33, k 33.2
    assert none["E0_MPa"] == pytest.approx(0.33) and none["k_mm4_Ns"] == pytest.approx(33.2)
    assert not any(d.values())
    assert (
        meniscus_template("PU15_maxwell", "PU10") == "PU10_maxwell"
        and meniscus_template("PU15", "PU20") == "PU20"
    )


def test_a_bad_selection_study_is_refused_before_solving(tmp_path):
    from vlab.workflows.study import run_study

    def refused(text: str) -> ConfigError:
        f = tmp_path / "s.toml"
        f.write_text(text, encoding="utf-8")
        with pytest.raises(ConfigError) as exc:
            run_study(f, tmp_path / "out")
        assert not (tmp_path / "out").exists()
        return exc.value

    head = '[selection]\nscene = "model_B.toml"\nmeasured = "B_*.csv"\n'
    assert refused(head + 'criterion = "best"\n[classes.elastic]\n').key == "selection.criterion"
    assert refused(head + '[classes.x]\npreset = "nope"\n').key == "classes.x.preset"
    assert refused(head + "[classes.elastic]\n").key == "selection.measured"  # no file matches


def test_the_fit_stops_within_a_fraction_of_a_standard_error():
    """On a linear least-squares problem the Gauss--Newton step from z is exactly the way to the
    optimum: within ``step_se`` standard errors of it the stopping rule holds, outside it does not,
    and a bound that holds the step back counts the step as clipped."""
    from vlab.workflows.calibration.levenberg import gauss_newton_within

    rng = np.random.default_rng(1402)
    x = np.column_stack([np.ones(200), np.linspace(0, 1, 200)])
    y = x @ np.array([1.0, 2.0]) + 0.1 * rng.standard_normal(200)
    best = np.linalg.lstsq(x, y, rcond=None)[0]
    chi = float(np.sum((y - x @ best) ** 2))
    se = np.sqrt(np.diag(np.linalg.inv(x.T @ x)) * chi / 198)
    lo, hi = np.full(2, -10.0), np.full(2, 10.0)

    def within(z, step_se, lo=lo, hi=hi):
        r = x @ z - y
        return gauss_newton_within(x.T @ x, x.T @ r, float(r @ r), 200, z, lo, hi, step_se)

    assert within(best, 1e-9)
    off = best + np.array([0.5, 0.0]) * se
    assert not within(off, 0.1) and within(off, 1.0)
    # the same point against a lower bound just above the optimum: the clipped step is tiny
    assert within(off, 0.1, lo=np.array([best[0] + 0.49 * se[0], -10.0]))


def _exponential_sum_problem():
    """A sloppy problem like the Prony classes': two decaying exponentials and a constant, rates on
    a log scale, 400 samples with white noise of 0.002."""
    t = np.linspace(0.0, 12.0, 400)
    truth = np.array([0.3, 0.4, 0.25, 1.1, 0.5])  # amplitude, log10 time, amplitude, log10 time, constant

    def model(z):
        return z[4] + z[0] * np.exp(-t / 10 ** z[1]) + z[2] * np.exp(-t / 10 ** z[3])

    def jacobian(z):
        e1, e2 = np.exp(-t / 10 ** z[1]), np.exp(-t / 10 ** z[3])
        ln10 = np.log(10.0)
        return np.column_stack(
            [e1, z[0] * e1 * t / 10 ** z[1] * ln10, e2, z[2] * e2 * t / 10 ** z[3] * ln10, np.ones_like(t)]
        )

    data = model(truth) + 0.002 * np.random.default_rng(7).standard_normal(t.size)
    return model, jacobian, data


@pytest.mark.parametrize("start", [[0.1, 0.0, 0.1, 1.5, 0.3], [0.5, 0.8, 0.05, 0.5, 0.8]])
def test_levenberg_marquardt_reaches_the_least_squares_optimum_of_a_sloppy_problem(start):
    """From two starts the minimiser ends at the optimum near the truth, where SciPy's trust-region
    least squares started at the truth ends (to 2 % of a standard error; its own rule stops at
    1 %), by its Gauss--Newton rule, within its iteration cap: the damping follows the
    achieved over the predicted decrease after an accepted step (Nielsen's rule; the fixed /10
    it replaced ran into the cap from the second start)."""
    from scipy.optimize import least_squares

    from vlab.workflows.calibration.levenberg import MAX_ITERATIONS, minimize, white_stderr

    model, jacobian, data = _exponential_sum_problem()
    calls = []

    def rj(z):
        calls.append(z)
        return (model(z) - data) / 0.002, jacobian(z) / 0.002

    lo, hi = np.array([0.0, -2.0, 0.0, -2.0, -5.0]), np.array([5.0, 3.0, 5.0, 3.0, 5.0])
    z, stop = minimize(rj, np.array(start), lo, hi, 1e-12, 0.01)
    truth = np.array([0.3, 0.4, 0.25, 1.1, 0.5])
    ref = least_squares(lambda z: rj(z)[0], truth, jac=lambda z: rj(z)[1], bounds=(lo, hi), xtol=1e-15)
    r, j = rj(ref.x)
    se = white_stderr(j.T @ j, float(r @ r), r.size)
    assert stop["stop"].startswith("Gauss-Newton step"), stop

    def canonical(z):  # the two exponentials in the order of their times (the model is symmetric)
        return z if z[1] <= z[3] else z[[2, 3, 0, 1, 4]]

    assert np.all(np.abs(canonical(z) - canonical(ref.x)) <= 0.02 * se), (z, ref.x)
    assert stop["iterations"] < MAX_ITERATIONS


def test_steps_in_logarithms_reach_the_same_optimum_of_a_compliance_model_in_fewer_solves():
    """A displacement that is linear in the compliance (y = F t^a / E, the thin disc's law) from
    a modulus 4x too small: Levenberg--Marquardt stepped in ln E ends at the same optimum as in E
    (to 2 % of a standard error), in fewer trial points, every one inside the bounds; a mask
    over a variable whose lower bound is not positive is refused."""
    from vlab.workflows.calibration.levenberg import minimize, white_stderr

    t = np.linspace(0.1, 12.0, 200)
    truth = np.array([0.58, 0.4])

    def model(z):
        return 1.5 * t ** z[1] / z[0]

    data = model(truth) + 0.01 * np.random.default_rng(3).standard_normal(t.size)
    lo, hi = np.array([0.02, 0.0]), np.array([5.0, 1.0])

    def solver(calls):
        def rj(z):
            assert np.all(z >= lo) and np.all(z <= hi), z
            calls.append(z)
            y = model(z)
            return (y - data) / 0.01, np.column_stack([-y / z[0], y * np.log(t)]) / 0.01

        return rj

    in_e, in_ln, start = [], [], np.array([0.145, 0.3])
    z_e, stop_e = minimize(solver(in_e), start, lo, hi, 1e-12, 0.01)
    z_ln, stop_ln = minimize(solver(in_ln), start, lo, hi, 1e-12, 0.01, np.array([True, False]))
    r, j = solver([])(z_e)
    se = white_stderr(j.T @ j, float(r @ r), r.size)
    assert stop_e["stop"].startswith("Gauss-Newton") and stop_ln["stop"].startswith("Gauss-Newton")
    assert np.all(np.abs(z_ln - z_e) <= 0.02 * se), (z_ln, z_e, se)
    assert len(in_ln) < len(in_e), (len(in_ln), len(in_e))
    with pytest.raises(ValueError, match="lower bounds above zero"):
        minimize(solver([]), start, lo, hi, 1e-12, 0.01, np.array([False, True]))


def test_the_gauss_newton_point_solves_a_linear_problem_and_one_linear_in_ln_z_in_one_step():
    """The undamped step of the approach's end: exact (to round-off) for residuals linear in z,
    and, with the mask, for residuals linear in ln z (a power law); clipped to the bounds."""
    from vlab.workflows.calibration.levenberg import gauss_newton_point

    rng = np.random.default_rng(5)
    a, b = rng.standard_normal((30, 2)), rng.standard_normal(30)
    best = np.linalg.lstsq(a, b, rcond=None)[0]
    z0 = np.array([3.0, -2.0])
    lo, hi = np.full(2, -10.0), np.full(2, 10.0)
    assert np.allclose(gauss_newton_point(a @ z0 - b, a, z0, lo, hi), best, rtol=1e-12, atol=1e-12)
    # r = A ln z - b: linear in ln z, so one step in ln z lands on exp(best)
    y0, lo_p, hi_p = np.array([0.2, 7.0]), np.full(2, 1e-3), np.full(2, 1e3)
    j = a / y0  # dr/dz at y0
    step = gauss_newton_point(a @ np.log(y0) - b, j, y0, lo_p, hi_p, np.array([True, True]))
    assert np.allclose(step, np.exp(best), rtol=1e-12)
    tight = gauss_newton_point(-b, a, np.zeros(2), np.full(2, -0.01), np.full(2, 0.01))
    assert np.allclose(tight, np.clip(best, -0.01, 0.01), rtol=1e-12, atol=1e-15)


def _entry(name: str, k: int, level_errors: list[float]) -> dict:
    """A ranked class as run_class returns it, with what rank() reads."""
    from types import SimpleNamespace

    stats = {
        "n_varied": k,
        "chisqr": 1.0,
        "redchi": 1.0,
        "n_data": 100,
        "n_eff": 50.0,
        "effective": {"aic": 10.0 + k, "bic": 12.0 + k},
        "white": {"aic": 10.0 + k, "bic": 12.0 + k},
        "flags": {},
    }
    levels = {f"{i}": {"rms_accuracy_units": e} for i, e in enumerate(level_errors)}
    return {
        "class": SimpleNamespace(name=name),
        "statistics": stats,
        "loo": {"levels": levels, "error": float(np.mean(level_errors))},
    }


def test_the_one_standard_error_rule_picks_the_simplest_class_within_the_best_ones_error():
    """Best: 'big' (6 parameters, errors 0.18/0.48/0.22, mean 0.293, SE 0.0945 over the levels).
    'mid' (4) at 0.303 is within 0.293 + 0.0945 and is picked; 'small' (2) at 1.3 is not; without
    the rule the lowest error wins.  A class just outside the bound is not picked."""
    from vlab.workflows.selection.study import predictive_se, rank

    big = _entry("big", 6, [0.18, 0.48, 0.22])
    mid = _entry("mid", 4, [0.18, 0.51, 0.22])
    small = _entry("small", 2, [0.66, 1.24, 2.1])
    se = predictive_se(big["loo"])
    assert se == pytest.approx(np.std([0.18, 0.48, 0.22], ddof=1) / np.sqrt(3), rel=1e-12)
    assert rank([small, mid, big], "predictive")[1] == "big"
    table, pick, why = rank([small, mid, big], "predictive", "one_se")
    assert pick == "mid" and "one-standard-error" in why and "big" in why
    assert list(table["class"]) == ["big", "mid", "small"]  # the table keeps the criterion's order
    far = _entry("far", 4, [0.18, 0.48, 0.22 + 3 * se + 0.01])  # mean: best + SE + 0.0033
    assert far["loo"]["error"] > big["loo"]["error"] + se
    assert rank([far, big], "predictive", "one_se")[1] == "big"
    assert np.isnan(predictive_se({"levels": {"0": {"rms_accuracy_units": 0.3}}}))  # one level: no SE


def test_the_one_standard_error_rule_needs_the_predictive_check(tmp_path):
    from vlab.workflows.study import run_study

    f = tmp_path / "s.toml"
    f.write_text(
        '[selection]\nscene = "model_B.toml"\nmeasured = "B_*.csv"\ncriterion = "aic"\n'
        'parsimony = "one_se"\n[classes.elastic]\n',
        encoding="utf-8",
    )
    with pytest.raises(ConfigError) as exc:
        run_study(f, tmp_path / "out")
    assert exc.value.key == "selection.parsimony" and not (tmp_path / "out").exists()


def test_a_rejected_trial_is_followed_by_one_at_most_half_its_length():
    """A residual with a jump between the start and the Gauss--Newton point: after the rejected
    trial, the damping grows (without a solve) until the next trial is at most SHRINK of the
    rejected one's length, so no trial repeats a rejected one's point; it stops on a damped step
    within its standard errors (a jump ahead), at the start, the lower side of the jump.  (A
    tenfold damping alone tried 0.999, 0.99, 0.91 and 0.5 of the step.)"""
    from vlab.workflows.calibration.levenberg import SHRINK, minimize

    t = np.linspace(0.0, 1.0, 50)
    trials = []

    def rj(z):  # the optimum at z = 1 (SE 0.14), a jump of the residual past z = 0.001
        trials.append(float(z[0]))
        r = (z[0] - 1.0) * np.ones_like(t) + (30.0 if z[0] > 0.001 else 0.0) + 0.01 * np.sin(40 * t)
        return r, np.ones((t.size, 1))

    z, stop = minimize(rj, np.array([0.0]), np.array([-5.0]), np.array([5.0]), 1e-12, 0.1)
    steps = np.abs(np.array(trials[1:]) - trials[0])  # every trial from the start: all rejected
    assert steps[0] == pytest.approx(1.0, rel=1e-2)  # the Gauss--Newton step, barely damped
    assert np.all(steps[1:] <= SHRINK * steps[:-1] * (1 + 1e-12)), steps
    assert "a jump ahead" in stop["stop"] and z[0] == 0.0


class _LinearJoint:
    """A joint fit over three levels whose residuals are linear in z, each level with its own
    optimum (the joint one their mean): JointFit's fitting logic on a stand-in for its solves."""

    def __init__(self):
        from types import SimpleNamespace

        from vlab.workflows.calibration.varied import Varied
        from vlab.workflows.selection.joint import JointFit

        rng = np.random.default_rng(11)
        self.x = np.column_stack([np.ones(100), np.linspace(0.0, 1.0, 100)])
        self.targets = {0.75: np.array([0.9, 1.2]), 1.5: np.array([1.0, 1.5]), 2.25: np.array([1.1, 1.8])}
        self.noise = {lv: 0.01 * rng.standard_normal(100) for lv in self.targets}
        joint = object.__new__(JointFit)
        joint.levels = sorted(self.targets)
        joint.varied = [Varied("a", 0.2, -10.0, 10.0, False), Varied("b", 0.2, -10.0, 10.0, False)]
        frozen = SimpleNamespace(freeze_at=lambda values: False)  # the steps never change
        joint.cals = {lv: SimpleNamespace(forward=frozen) for lv in self.targets}
        joint.stops = []
        self.solved: list[tuple] = []  # the levels of each trial point
        joint._rj = self._rj
        self.joint = joint

    def _rj(self, z, levels):
        self.solved.append(tuple(levels))
        r = [self.x @ (z - self.targets[lv]) + self.noise[lv] for lv in levels]
        return np.concatenate(r), np.vstack([self.x] * len(levels))


def test_a_cold_start_approaches_first_on_the_middle_level_then_on_every_level():
    """From the class's initial values the approach starts on the middle level alone (a third of
    the solves per trial point), then goes on over every level, as the polish does, and the fit
    ends at the joint optimum (within the polish's 0.1 standard errors), not the middle level's;
    from a given start (a class that starts from another's fit) every trial solves every level."""
    from vlab.workflows.calibration.levenberg import white_stderr

    lin = _LinearJoint()
    fitted = lin.joint.fit()
    levels = tuple(lin.joint.levels)
    first_all = lin.solved.index(levels)
    assert first_all >= 1 and set(lin.solved[:first_all]) == {(1.5,)}
    assert set(lin.solved[first_all:]) == {levels}
    r, j = lin._rj(np.array([fitted["a"], fitted["b"]]), levels)
    best = np.linalg.lstsq(j, -r, rcond=None)[0] + np.array([fitted["a"], fitted["b"]])
    se = white_stderr(j.T @ j, float(r @ r), r.size)
    assert np.all(np.abs(np.array([fitted["a"], fitted["b"]]) - best) <= 0.1 * se)
    assert np.abs(best - np.mean(list(lin.targets.values()), axis=0)).max() < 0.01  # not the middle one's
    warm = _LinearJoint()
    warm.joint.fit({"a": 0.95, "b": 1.4})
    assert set(warm.solved) == {levels}


def test_pmap_after_gives_a_freed_worker_the_first_ready_item_in_the_items_order():
    """b waits on a; once a has finished, b goes before c and d, which were ready before it."""
    from vlab.workflows.pool import pmap_after

    ran = []

    def task(item, prior):
        ran.append(item)
        return item

    pmap_after(task, ["a", "b", "c", "d"], [None, 0, None, None], 1)
    assert ran == ["a", "b", "c", "d"]


def test_the_selection_tasks_wait_on_the_fits_they_need():
    """The shipped four-class study as tasks: maxwell's fit first (prony2's and layered_maxwell's
    fits start from it), every prediction after its class's fit; the 15 % meniscus (A) under the
    study's rule only, the 10 % and 20 % menisci (C, D) under every rule, the study's rule with
    the band."""
    from pathlib import Path

    from vlab.io.config import read_toml, validate
    from vlab.workflows.correction_rules import RULES
    from vlab.workflows.selection import study as st

    path = Path(__file__).parents[1] / "rig_configs" / "study_classes.toml"
    cfg = validate(read_toml(path), st.SCHEMA, str(path))
    classes = parse_classes(cfg["classes"], str(path))
    sel = cfg["selection"]
    meas = type("M", (), {"meta": {"level_N": 1.5}})()
    predictions = {n: (path.parent / p["scene"], meas, {}) for n, p in cfg["prediction"].items()}
    items, after, keys = st.task_graph(classes, sel, path.parent / sel["scene"], {}, predictions)
    fits = [args[0].name for kind, args in items if kind == "fit"]
    assert fits[0] == "maxwell" and sorted(fits) == sorted(c.name for c in classes)
    assert all(kind == "fit" for kind, _ in items[: len(fits)])  # the fits before the predictions
    for i, (kind, args) in enumerate(items):
        cls = args[0]
        if kind == "fit":
            assert after[i] == (fits.index(cls.start_from) if cls.start_from else None)
        else:
            assert items[after[i]][0] == "fit" and items[after[i]][1][0] is cls  # its class's fit
            assert args[5] == (args[4] == sel["rule"])  # the band with the study's rule only
    for c in classes:
        rules = {conf: [r for (cn, cf, r) in keys if cn == c.name and cf == conf] for conf in predictions}
        assert rules == {
            "A": [sel["rule"]],
            "C": [sel["rule"], *(r for r in RULES if r != sel["rule"])],
            "D": [sel["rule"], *(r for r in RULES if r != sel["rule"])],
        }
