"""Calibration (issue 5): parameter recovery, the two-point method, bad inputs."""

from __future__ import annotations

import json
import re
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from vlab.cli import main
from vlab.io.config import override, parse_override
from vlab.rig.measurements import read_measurement, write_measurement
from vlab.workflows.calibration import Calibration, Windows, parse_vary, report
from vlab.workflows.calibration.problem import ForwardModel
from vlab.workflows.runner import execute, resolve

pytestmark = pytest.mark.slow  # every test here runs full rig solves or fits

ROOT = Path(__file__).resolve().parents[1]
# the README's calibration scene: B's configuration with the documents' model class (model F's
# elastic bonded disc) under the rig's balance-arm load; model_B itself is the virtual experiment
CAL_SCENE = ROOT / "rig_configs" / "model_F.toml"
CLASS = ['disc.material="PU15"', 'load.model="balance_arm"']
CLASS_ARGS = [a for s in CLASS for a in ("--set", s)]
SHORT = ["load.t_end_s=5.0"]  # a shorter record keeps each forward solve ~0.3 s
TRUTH = {"disc.E_MPa": 0.4, "disc.k_mm4_Ns": 22.5}


@cache
def synthetic_b(tmp: str, noise: bool) -> Path:
    """A B measurement made by the fitted model class itself (elastic E, constant k)."""
    over = (
        SHORT
        + CLASS
        + [f"{k}={v!r}" for k, v in TRUTH.items()]
        + [f"instruments.noise={str(noise).lower()}", "seed=11"]
    )
    cfg, src = resolve(CAL_SCENE, over)
    out = execute(cfg, src)
    m = out.tables["measured"] if noise else out.traces
    data = m[["t_s", "P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa", "V_mm"]]
    meta = {
        "vlab_measurement": 1,
        "configuration": "B",
        "meniscus": "none",
        "level_N": 1.5,
        "repeat": 1,
        "units": "engineering",
        "rate_Hz": 100.0,
        "synthetic": True,
        "description": "made by the fitted model class for a recovery test",
    }
    path = Path(tmp) / f"B_{'noisy' if noise else 'clean'}.csv"
    write_measurement(path, meta, data)
    return path


def _calibration(path: Path, offsets: bool = False) -> Calibration:
    return Calibration(
        CAL_SCENE,
        read_measurement(path),
        ["disc.E_MPa", "disc.k_mm4_Ns"],
        Windows(t_max_s=5.0, offsets=offsets),
        SHORT + CLASS,
    )


@pytest.fixture(scope="module")
def tmpdir_module(tmp_path_factory):
    return str(tmp_path_factory.mktemp("cal"))


def test_recovers_the_truth_from_noise_free_traces(tmpdir_module):
    """Start from the characterisation values (0.25 MPa, 84.1); reach the truth within 0.5 %;
    two starts agree."""
    cal = _calibration(synthetic_b(tmpdir_module, noise=False))
    res = cal.fit(starts=2, workers=2)
    print(report(res))
    for path, truth in TRUTH.items():
        assert res.values[path] == pytest.approx(truth, rel=5e-3), path
    assert res.starts_agree is True
    assert res.redchi < 1.0  # noise-free data: the fit is exact up to the solver's tolerance
    assert res.n_solves > 10


def test_a_single_start_fits_the_same_with_its_approach_in_a_worker(tmpdir_module):
    """With two workers a single start's coarse approach runs in a worker while lmfit loads
    here (vlab.workflows.calibration.methods.fit); the fit is the in-process one exactly:
    values, chi-square, standard errors and the solves counted (the worker's included)."""
    path = synthetic_b(tmpdir_module, noise=True)
    here = _calibration(path).fit(starts=1, workers=1)
    there = _calibration(path).fit(starts=1, workers=2)
    assert there.values == here.values and there.chisqr == here.chisqr
    assert there.stderr == here.stderr
    assert there.n_solves == here.n_solves and there.starts[0].nfev == here.starts[0].nfev > 2


@pytest.fixture(scope="module")
def noisy_fit(tmpdir_module):
    """The fit of the noisy record with offsets, profile intervals and a 3 x 3 chi-square map."""
    cal = _calibration(synthetic_b(tmpdir_module, noise=True), offsets=True)
    return cal, cal.fit(starts=1, ci=True, chi2_map=3, workers=2)


def test_truth_within_three_standard_errors_with_the_rig_noise(noisy_fit):
    """The rig's sensor errors are correlated (zero offset, drift, band-limited interference):
    with the offsets fitted and the autocorrelation-robust errors the truth lies within 3 SE;
    the white-noise errors alone would be several times too small."""
    cal, res = noisy_fit
    print(report(res))
    for path, truth in TRUTH.items():
        se = res.stderr_robust[path]
        assert se > res.stderr[path] > 0
        assert abs(res.values[path] - truth) < 3 * se, (path, res.values[path], se)
    # the profile interval brackets the estimate; the chi-square map is smallest at its centre
    for path, pts in res.ci.items():
        vals = sorted(v for _, v in pts)
        assert vals[0] < res.values[path] < vals[-1]
    grid = np.array(res.chi2_map["chisqr"])
    assert np.unravel_index(np.argmin(grid), grid.shape) == (1, 1)
    assert 0.5 < res.redchi < 3.0  # the sensor model weights the noise it made
    assert abs(res.offsets["V_mm"]) < 0.01  # mm: the LVDT's zero, not a trend


@pytest.mark.slow  # a fit and twice 8 map solves: ~16 s
def test_the_chi2_maps_centre_is_the_fits_own_solve(tmpdir_module, monkeypatch):
    """An odd map's centre is the optimum, which the fit has solved: the map reads its
    chi-square there (the fit's, exactly) and solves only the other n^2 - 1 points."""
    from vlab.workflows.calibration import methods

    solved = []
    task = methods._task_chi2
    monkeypatch.setattr(methods, "_task_chi2", lambda args: solved.append(args[1]) or task(args))
    cal = _calibration(synthetic_b(tmpdir_module, noise=True))
    res = cal.fit(starts=1, chi2_map=3, workers=1)  # one process: the counter sees every task
    assert len(solved) == 8 and res.values not in solved
    n = cal.forward.n_solves
    assert np.array(res.chi2_map["chisqr"])[1, 1] == cal.chisqr(res.values)
    assert cal.forward.n_solves == n  # read from the fit's own solve, not solved again
    again, solves = cal.chi2_map(res.values, 3)  # the map alone, after the fit: the same reuse
    assert solves == 8 and len(solved) == 16 and again["chisqr"] == res.chi2_map["chisqr"]


def test_reported_optimum_is_settled(noisy_fit):
    """lmfit's leastsq stops on chi-square's relative change (1e-4); the fit reports its result
    only where the Gauss--Newton step left is at most a tenth of every standard error (a result
    short of that is polished and refitted).  The check reads the solve the fit made there."""
    from vlab.workflows.calibration import levenberg
    from vlab.workflows.calibration.methods import FIT_SE
    from vlab.workflows.calibration.varied import fit_bounds, fit_scale

    cal, res = noisy_fit
    n_before = cal.forward.n_solves
    z = fit_scale(cal.varied, res.values)
    r, j = cal.stacked(z)
    assert cal.forward.n_solves == n_before  # the fit's own solve at its result
    a, g = j.T @ j, j.T @ r
    lo, hi = fit_bounds(cal.varied)
    se = levenberg.white_stderr(a, float(r @ r), r.size)
    step_se = (np.clip(z - np.linalg.solve(a, g), lo, hi) - z) / se  # the step left, in SE
    assert levenberg.gauss_newton_within(a, g, float(r @ r), r.size, z, lo, hi, FIT_SE), step_se
    assert "not settled" not in res.message


def _refit_at(cal: Calibration, res, name: str, value: float):
    """The profile at one value of ``name``: the other parameters refitted with it held."""
    import lmfit

    mini = cal.minimizer(res.values)
    best = mini.minimize(method="leastsq", ftol=1e-6, xtol=1e-6)
    params = best.params.copy()
    params[name].set(value=value, vary=False)
    prof = lmfit.Minimizer(cal.residual, params, Dfun=cal.jacobian).minimize(
        method="leastsq", ftol=1e-6, xtol=1e-6
    )
    return best, prof


def test_profile_interval_ends_lie_on_the_level(noisy_fit):
    """At each end of E's interval the profile chi-square (k refitted with E held, independently
    of the search) is the 1-sigma F-test level of lmfit's conf_interval."""
    from scipy.stats import f as f_dist

    cal, res = noisy_fit
    other = Calibration(*cal.spec)
    ours = res.ci["disc.E_MPa"]
    assert ours[0][1] < res.values["disc.E_MPa"] < ours[2][1]
    for _, end in (ours[0], ours[2]):
        best, prof = _refit_at(other, res, "disc__E_MPa", end)
        level = best.chisqr * (1.0 + f_dist.ppf(ours[0][0], 1, best.nfree) / best.nfree)
        # the search stops within 1e-3 of the rise; the independent refit adds its own tolerance
        assert abs(prof.chisqr - level) < 5e-3 * (level - best.chisqr), (prof.chisqr, level)


@pytest.mark.reference  # lmfit's brute-force profile: ~40 more solves, run with -m reference
def test_profile_interval_ends_are_lmfits(noisy_fit):
    """The ends found by Newton's method on the profile are those of lmfit's own conf_interval
    (same F-test level, stepping and interpolation) to 2 % of the half-width."""
    import lmfit

    cal, res = noisy_fit
    other = Calibration(*cal.spec)
    mini = other.minimizer(res.values)
    best = mini.minimize(method="leastsq", ftol=1e-6, xtol=1e-6)
    theirs = lmfit.conf_interval(mini, best, p_names=["disc__E_MPa"], sigmas=(1,))["disc__E_MPa"]
    ours = res.ci["disc.E_MPa"]
    half = ours[2][1] - ours[0][1]
    for (_, mine), (_, lm) in zip(ours, theirs):
        assert abs(mine - lm) < 0.02 * half, (mine, lm)


def test_two_point_reproduces_its_targets(tmpdir_module):
    cal = _calibration(synthetic_b(tmpdir_module, noise=False))
    res = cal.two_point()
    t = res.targets
    assert res.success
    assert t["model_V_mm"] == pytest.approx(t["target_V_mm"], rel=1e-6)
    assert t["model_P1_kPa"] == pytest.approx(t["target_P1_kPa"], rel=1e-6)
    # from a model-class measurement the two points recover the truth too
    for path, truth in TRUTH.items():
        assert res.values[path] == pytest.approx(truth, rel=1e-3)
    # the values go on as scene overrides (the study's predictions): they must read back exactly
    for path, v in res.values.items():
        assert parse_override(override(path, v))[1] == v
    # the fitted traces come from the equations' last solve: they are the scene's own solve at
    # the values on the frozen steps, as a forward model of the fit's times makes it
    fresh = ForwardModel(cal.scene_path, cal.base_overrides, cal.forward.times, cal.varied)
    fresh.step_override = cal.forward.step_override
    again = fresh.traces(res.values)
    assert fresh.n_solves == 1
    for c in again.columns:
        np.testing.assert_allclose(res.fitted[c], again[c], rtol=1e-12, atol=0.0, err_msg=c)


def test_vary_specification():
    cfg, _ = resolve(CAL_SCENE, CLASS)
    e, k = parse_vary(["disc.E_MPa", "disc.k_mm4_Ns=50:10:200"], cfg)
    assert (e.initial, e.lower, e.upper, e.log) == (0.25, 0.025, 2.5, False)
    assert (k.initial, k.lower, k.upper, k.log) == (50.0, 10.0, 200.0, True)


def test_cli_calibrate_and_bad_inputs(tmpdir_module, tmp_path, capsys):
    good = synthetic_b(tmpdir_module, noise=False)
    out = tmp_path / "cal"
    argv = [
        "calibrate",
        "--scene",
        str(CAL_SCENE),
        "--measured",
        str(good),
        "--vary",
        "disc.E_MPa,disc.k_mm4_Ns",
        "--method",
        "two-point",
        "--out",
        str(out),
        "--set",
        "load.t_end_s=5.0",
        *CLASS_ARGS,
        *[a for k, v in TRUTH.items() for a in ("--set", f"{k}={v!r}")],  # start at the truth
        "--window",
        "0:5",  # the shortened scene ends before the default window (12 s): say so
    ]
    assert main(argv) == 0
    rec = json.loads((out / "calibration.json").read_text())
    # the scene's own material is the truth: the equations hold at the start (one solve, with
    # their Jacobian from the sensitivities, which gives the fitted traces too)
    assert rec["method"] == "two-point" and rec["forward_solves"] == 1
    assert rec["values"]["disc.E_MPa"] == pytest.approx(0.4, rel=1e-9)
    assert (out / "calibration_report.txt").read_text().startswith("[[Calibration]]")
    assert (
        rec["measured_synthetic"] is True
        and rec["versions"]["vlab"]
        and rec["config"]["kind"] == "indentation_rig"
    )
    assert rec["fitted_solve"]["solver"]["steps"] > 0 and rec["config_hash"] and "seed" in rec
    assert "SYNTHETIC measurements" in (out / "calibration_report.txt").read_text()
    first, header = (out / "calibration_traces.csv").read_text().splitlines()[:2]
    assert first.startswith("# SYNTHETIC: ") and header.startswith("t_s,")  # the table says it too
    pdf = tmp_path / "cal.pdf"  # the folder's report: summary, traces, parameters, multi-start
    assert main(["report", str(out), "--out", str(pdf)]) == 0
    pymupdf = pytest.importorskip("pymupdf")
    with pymupdf.open(pdf) as doc:
        titles = [page.get_text() for page in doc]
    assert len(titles) == 4 and "Summary: calibration" in titles[0] and "SYNTHETIC" in titles[0]
    assert "Traces: measured and fitted" in titles[1]
    for name in ("calibration.json", "calibration_report.txt"):  # paths given absolute: relative
        text = (out / name).read_text()
        for folder in (ROOT, tmpdir_module, tmp_path):  # "../../tmp/x" holds "/tmp/x": not after ".."
            assert not re.search(r"(?<![\w.])" + re.escape(str(folder)), text), (name, folder)
    capsys.readouterr()
    # a scene that does not match the file's configuration (a meniscus where B has none)
    bad_out = tmp_path / "bad"
    assert (
        main(
            [
                "calibrate",
                "--scene",
                str(ROOT / "rig_configs" / "model_A.toml"),
                "--measured",
                str(good),
                "--vary",
                "disc.E_MPa",
                "--out",
                str(bad_out),
            ]
        )
        == 2
    )
    assert "meniscus.present" in capsys.readouterr().err
    # a missing channel, an unknown parameter
    broken = tmp_path / "broken.csv"
    broken.write_text(good.read_text().replace("P4_kPa", "P9_kPa"))
    assert (
        main(
            [
                "calibrate",
                "--scene",
                str(CAL_SCENE),
                "--measured",
                str(broken),
                "--vary",
                "disc.E_MPa",
                "--out",
                str(bad_out),
                *CLASS_ARGS,
            ]
        )
        == 2
    )
    assert str(broken) in capsys.readouterr().err
    assert (
        main(
            [
                "calibrate",
                "--scene",
                str(CAL_SCENE),
                "--measured",
                str(good),
                "--vary",
                "disc.G_MPa",
                "--out",
                str(bad_out),
                "--set",
                "load.t_end_s=5.0",
                *CLASS_ARGS,
                "--window",
                "0:5",
            ]
        )
        == 2
    )
    assert "disc.G_MPa" in capsys.readouterr().err


def test_information_criteria_are_lmfits():
    """Both methods take AIC/BIC from one function; on a toy fit it reproduces lmfit's own."""
    import lmfit

    from vlab.workflows.calibration import information_criteria

    x = np.linspace(0.0, 3.0, 41)
    y = 2.0 * np.exp(-1.3 * x) + 0.01 * np.sin(17 * x)  # not exactly the model: chi-square > 0

    def residual(p):
        return p["a"].value * np.exp(-p["b"].value * x) - y

    params = lmfit.Parameters()
    params.add("a", value=1.0)
    params.add("b", value=1.0, min=0.0)
    params.add("c", value=0.5, vary=False)  # fixed: not counted
    res = lmfit.minimize(residual, params)
    assert res.nvarys == 2 and res.chisqr > 0
    assert information_criteria(res.chisqr, res.ndata, res.nvarys) == (res.aic, res.bic)
    assert information_criteria(float(res.chisqr), len(x), 2) == (res.aic, res.bic)
    # a perfect fit: lmfit's floor of chi-square keeps the logarithm finite
    aic, bic = information_criteria(0.0, 10, 1)
    assert np.isfinite(aic) and bic - aic == pytest.approx(np.log(10) - 2)
