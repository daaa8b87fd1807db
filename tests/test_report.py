"""Report PDFs (vlab.report.build): pages, their titles, labels and units, metadata, and rendered pages
that are not empty; for a real single run of model F, a verification run, and a small fake study
folder written here (the real study takes minutes)."""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vlab.cli import main
from vlab.io.config import display_path
from vlab.io.folders import seal
from vlab.report.build import build_report, default_output

pymupdf = pytest.importorskip("pymupdf")
# a page that cannot be drawn becomes a placeholder page and a warning: here that is a failure
pytestmark = pytest.mark.filterwarnings("error:report page")

ROOT = Path(__file__).resolve().parents[1]
TIMES = {"T1": 0.8, "T2": 1.72, "T3": 2.5, "T4": 3.5, "T5": 5.0}
CHANNELS = ("P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa", "V_mm")
PEAKS = {
    "B": (2.6, 1.9, 1.0, 0.3, 0.36),
    "A": (1.1, 0.95, 0.65, 0.25, 0.10),
    "C": (1.5, 1.2, 0.8, 0.3, 0.16),
    "D": (0.9, 0.8, 0.55, 0.2, 0.08),
}
FACTS = [
    {
        "fact": "the meniscus lowers P1 at T2 about 2.5x (B/A)",
        "on": "measured",
        "value": 2.36,
        "documents": 2.5,
        "holds": True,
    },
    {
        "fact": "the meniscus lowers V(12 s) about 3.5x (B/A)",
        "on": "measured",
        "value": 3.6,
        "documents": 3.5,
        "holds": True,
    },
    {
        "fact": "the meniscus lowers P1 at T2 about 2.5x (B/A)",
        "on": "predicted",
        "value": 1.31,
        "documents": 2.5,
        "holds": False,
    },
    {
        "fact": "C above A above D in V_end",
        "on": "predicted",
        "value": [0.16, 0.1, 0.08],
        "documents": "C > A > D",
        "holds": True,
    },
]


# ------------------------------------------------------------------------------- fixtures


def _shape(t: np.ndarray, peak: float, tau: float) -> np.ndarray:
    return np.where(t < 1.72, peak * t / 1.72, peak * np.exp(-(t - 1.72) / tau))


def _v(t: np.ndarray, end: float) -> np.ndarray:
    return np.where(t < 1.72, 0.9 * end * t / 1.72, end * (0.9 + 0.1 * (1 - np.exp(-(t - 1.72) / 3.0))))


def _traces(name: str, t: np.ndarray, model: bool, rng) -> dict[str, np.ndarray]:
    f = 1.08 if model else 1.0
    tau = 1.8 if model else 1.4
    out = {c: _shape(t, f * p, tau) for c, p in zip(CHANNELS[:4], PEAKS[name])}
    out["V_mm"] = _v(t, PEAKS[name][4] * (0.97 if model else 1.0))
    if not model:
        out = {c: v + rng.normal(0, 0.01, t.size) for c, v in out.items()}
    return out


def write_fake_study(folder: Path, convergence: bool = True, sweep: bool = True) -> dict:
    """A study folder as vlab.workflows.study writes it, with plausible (invented) numbers."""
    rng = np.random.default_rng(6)
    folder.mkdir(parents=True, exist_ok=True)
    t = np.round(np.arange(0, 1201) * 0.01, 10)
    meas, mod = _traces("B", t, False, rng), _traces("B", t, True, rng)
    cal = pd.DataFrame({"t_s": t, **meas, **{f"{c}_model": v for c, v in mod.items()}})
    cal.to_csv(folder / "calibration_traces.csv", index=False)
    tp = t[::5]
    rows, trows = [], []
    for name in "ACD":
        m, p = _traces(name, tp, False, rng), _traces(name, tp, True, rng)
        for c in CHANNELS:
            trows.append(
                pd.DataFrame(
                    {
                        "configuration": name,
                        "channel": c,
                        "t_s": tp,
                        "measured": m[c],
                        "measured_sd": 0.03 * np.abs(m[c]) + 0.005,
                        "predicted": p[c],
                    }
                )
            )
            keys = {"V_end": 12.0} if c == "V_mm" else TIMES
            for label, ti in keys.items():
                mv, pv = float(np.interp(ti, tp, m[c])), float(np.interp(ti, tp, p[c]))
                rows.append(
                    {
                        "configuration": name,
                        "channel": c,
                        "time": label,
                        "t_s": ti,
                        "measured": mv,
                        "measured_sd": 0.02,
                        "predicted": pv,
                        "error": pv - mv,
                        "relative_error": (pv - mv) / mv,
                    }
                )
    pred = pd.DataFrame(rows)
    pred.to_csv(folder / "predictions.csv", index=False)
    pd.concat(trows).to_csv(folder / "prediction_traces.csv", index=False)
    x, y = np.geomspace(0.2, 0.8, 5), np.geomspace(11.0, 44.0, 5)
    chi = [
        [float(1e3 * (40 * np.log(a / 0.41) ** 2 + 8 * np.log(b / 21.7) ** 2 + 0.5)) for b in y] for a in x
    ]
    errors = {}
    for (name, c), g in pred.groupby(["configuration", "channel"]):
        errors.setdefault(name, {})[c] = {
            "max_abs_error": float(g["error"].abs().max()),
            "max_relative_error": float(g["relative_error"].abs().max()),
        }
    rec = {
        "vlab_study": 1,
        "source": str(ROOT / "rig_configs" / "study.toml"),
        "config": {
            "description": "fake study for the report tests",
            "calibration": {
                "scene": "model_B.toml",
                "overrides": {},
                "measured": "B_*.csv",
                "vary": "disc.E_MPa,disc.k_mm4_Ns",
                "method": "full",
                "starts": 3,
                "confidence_intervals": True,
                "chi2_map": 5,
                "reference_material": "PU15",
            },
            "prediction": {
                n: {"scene": f"model_{n}.toml", "measured": f"{n}_*.csv", "meniscus_material": m}
                for n, m in (("A", "PU15"), ("C", "PU10"), ("D", "PU20"))
            },
        },
        "config_hash": "fakehash0123abcd",
        "versions": {
            "python": "3.11.7",
            "vlab": "0.1.0",
            "numpy": "2.0",
            "scipy": "1.14",
            "pandas": "2.2",
            "matplotlib": "3.9",
            "lmfit": "1.3.2",
            "meshio": "5.3.5",
        },
        "calibration": {
            "method": "full",
            "scene": "rig_configs/model_B.toml",
            "measured": "B (2 repeats)",
            "varied": [
                {"path": "disc.E_MPa", "initial": 0.25, "lower": 0.025, "upper": 2.5, "log_scale": False},
                {"path": "disc.k_mm4_Ns", "initial": 84.1, "lower": 8.41, "upper": 841.0, "log_scale": True},
            ],
            "values": {"disc.E_MPa": 0.41, "disc.k_mm4_Ns": 21.7},
            "stderr": {"disc.E_MPa": 0.0012, "disc.k_mm4_Ns": 0.08},
            "correlation": {
                "disc.E_MPa": {"disc.E_MPa": 1.0, "disc.k_mm4_Ns": -0.62},
                "disc.k_mm4_Ns": {"disc.E_MPa": -0.62, "disc.k_mm4_Ns": 1.0},
            },
            "chisqr": 5321.4,
            "redchi": 0.887,
            "aic": -712.3,
            "bic": -698.1,
            "n_data": 6005,
            "forward_solves": 41,
            "wall_s": 33.2,
            "s_per_solve": 0.81,
            "success": True,
            "message": "Fit succeeded.",
            "multistart": {
                "starts": [
                    {
                        "initial": {"disc.E_MPa": 0.25, "disc.k_mm4_Ns": 84.1},
                        "values": {"disc.E_MPa": 0.41, "disc.k_mm4_Ns": 21.7},
                        "chisqr": 5321.4,
                        "nfev": 15,
                    },
                    {
                        "initial": {"disc.E_MPa": 0.5, "disc.k_mm4_Ns": 42.05},
                        "values": {"disc.E_MPa": 0.41, "disc.k_mm4_Ns": 21.7},
                        "chisqr": 5321.4,
                        "nfev": 12,
                    },
                ],
                "all_agree": True,
            },
            "confidence_intervals": {
                "disc.E_MPa": [
                    [0.9545, 0.4076],
                    [0.6827, 0.4088],
                    [0.0, 0.41],
                    [0.6827, 0.4112],
                    [0.9545, 0.4124],
                ],
                "disc.k_mm4_Ns": [
                    [0.9545, 21.54],
                    [0.6827, 21.62],
                    [0.0, 21.7],
                    [0.6827, 21.78],
                    [0.9545, None],
                ],
            },
            "chi2_map": {
                "x_path": "disc.E_MPa",
                "y_path": "disc.k_mm4_Ns",
                "x": x.tolist(),
                "y": y.tolist(),
                "chisqr": chi,
            },
            "targets": {},
            "measured_files": ["measurements/B_1500mN_r1.csv", "measurements/B_1500mN_r2.csv"],
        },
        "rule": {
            "reference_material": "PU15",
            "E_factor": 1.64,
            "k_factor": 0.258,
            "statement": "the reference material's fit correction (E_fit/E_char, k_fit/k_char) "
            "applied to each meniscus material's characterisation values",
        },
        "derived_materials": {
            n: {"meniscus_material": m, "E_MPa": e, "k_mm4_Ns": k, "nu": 0.38}
            for n, m, e, k in (
                ("A", "PU15", 0.41, 21.7),
                ("C", "PU10", 0.131, 131.6),
                ("D", "PU20", 0.541, 8.57),
            )
        },
        "summary": {
            n: {
                "measured": {"P1_T2": PEAKS[n][0], "V_end": PEAKS[n][4]},
                "predicted": {"P1_T2": 1.08 * PEAKS[n][0], "V_end": 0.97 * PEAKS[n][4]},
            }
            for n in "BACD"
        },
        "facts": FACTS,
        "errors": errors,
        "timing_s": {"calibration": 33.9, "total": 41.2},
    }
    (folder / "study.json").write_text(json.dumps(rec, indent=1))
    (folder / "calibration_report.txt").write_text("[[Calibration]] method full\n")
    if convergence:
        (folder / "convergence.json").write_text(
            json.dumps(
                {
                    "mesh": {"P1_T2": 0.0041, "V_end": 0.0012},
                    "time": {"P1_T2": 0.0023, "V_end": 0.0004},
                    "settings": {"refine": [0, 1], "note": "refine 1 against refine 0"},
                }
            )
        )
    if sweep:
        srows = []
        for e in (0.2, 0.4, 0.8):
            for k in (12.25, 22.5, 45.0):
                for ti in (0.8, 1.72, 2.5, 3.5, 5.0, 12.0):
                    srows.append(
                        {
                            "run_id": f"r{e}{k}",
                            "meniscus.E_MPa": e,
                            "meniscus.k_mm4_Ns": k,
                            "t_s": ti,
                            "F_N": 1.5,
                            "V_mm": 0.05 / e * (1 + 0.1 * np.log(k / 22.5)),
                            "P1_kPa": 1.2 / e**0.3 * np.exp(-ti / 3) * (1 - 0.1 * np.log(k / 22.5)),
                            "P2_kPa": 0.9,
                            "P3_kPa": 0.5,
                            "P4_kPa": 0.1,
                        }
                    )
        (folder / "meniscus_study").mkdir(exist_ok=True)
        pd.DataFrame(srows).to_csv(folder / "meniscus_study" / "results.csv", index=False)
        sweep_rec = {"vlab_sweep": 1, "status": "complete", "outputs": {"table": "results.csv"}}
        (folder / "meniscus_study" / "sweep.json").write_text(json.dumps(sweep_rec))
        seal(folder / "meniscus_study", "sweep.json")
    return seal(folder, "study.json")  # the record lists every file, as vlab writes it


@pytest.fixture(scope="module")
def run_f(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "model_F"
    assert main(["run", str(ROOT / "rig_configs" / "model_F.toml"), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def study_pdf(tmp_path_factory) -> tuple[Path, dict]:
    base = tmp_path_factory.mktemp("study")
    rec = write_fake_study(base / "fake_study")
    pdf = base / "fake_study.pdf"
    assert main(["report", str(base / "fake_study"), "--out", str(pdf)]) == 0
    return pdf, rec


# ------------------------------------------------------------------------------- helpers


def _pages(pdf: Path) -> list[str]:
    with pymupdf.open(pdf) as doc:
        return [p.get_text() for p in doc]


def _render(pdf: Path) -> list[np.ndarray]:
    images = []
    with pymupdf.open(pdf) as doc:
        for page in doc:
            pix = page.get_pixmap(dpi=50)
            images.append(np.frombuffer(pix.samples, np.uint8).reshape(pix.height, pix.width, pix.n))
    return images


def _check_rendered(pdf: Path) -> None:
    images = _render(pdf)
    digests = set()
    for i, img in enumerate(images, 1):
        ink = np.mean(np.any(img[..., :3] < 200, axis=-1))
        assert ink > 0.02, f"page {i} is nearly empty ({100 * ink:.2f} % non-white)"
        digests.add(hashlib.sha256(img.tobytes()).hexdigest())
    assert len(digests) == len(images), "two pages render identically"


def _check_page(text: str, number: int, total: int, title: str, *labels: str) -> None:
    assert title in text, f"page {number}: title {title!r} missing"
    assert f"page {number} of {total}" in text
    for lab in labels:
        assert lab in text, f"page {number} ({title}): {lab!r} missing"


# ------------------------------------------------------------------------------- single run


@pytest.mark.slow
def test_single_run_report(run_f: Path, tmp_path: Path):
    pdf = build_report(run_f, tmp_path / "F.pdf")
    assert pdf == tmp_path / "F.pdf"
    rec = json.loads((run_f / "run.json").read_text())
    texts = _pages(pdf)
    expected = [
        (
            "Summary: virtual experiment",
            "What was run",
            "Versions",
            rec["config_hash"],
            "numpy",
            "P1 (kPa)",
            "T2 (1.72 s)",
            "V at the end (mm)",
            "contact radius",
        ),
        (
            "Geometry and mesh of the rig",
            "r (mm)",
            "z (mm)",
            "disc elements",
            "indenter sphere R = 30 mm",
            "P1",
            "P4",
            "r = 21",
        ),
        ("Load history", "main-load increment F (N)", "t (s)", "T1", "T5", "preload"),
        (
            "Traces: pore pressures P1–P4 and indenter travel V",
            "P1 (kPa)",
            "P4 (kPa)",
            "V (mm)",
            "t (s)",
            "physical trace",
            "virtual acquisition",
        ),
        (
            "Five-time values of the model",
            "P1 (kPa)",
            "P3 (kPa)",
            "T2",
            "1.72 s",
            "V (mm)",
            "V at 12 s",
            "model",
        ),
        (
            "Contact: radius, meniscus load share and force balance",
            "contact radius on the disc (mm)",
            "meniscus load share (%)",
            "force (N)",
            "reaction under the disc",
        ),
        ("Solver statistics", "factorizations", "newton_iterations", "wall time (s)"),
    ]
    assert len(texts) == len(expected)
    for i, (text, (title, *labels)) in enumerate(zip(texts, expected), 1):
        _check_page(text, i, len(texts), title, *labels)
    # the numbers on the summary are the run's
    t2 = rec["info"]["summary"]["T2"]["P1_kPa"]
    assert f"{t2:.4g}" in texts[0]
    with pymupdf.open(pdf) as doc:
        meta = doc.metadata
    assert meta["author"] == "vlab"
    assert meta["title"] == f"vlab run report: {run_f.name}"
    assert "indentation_rig" in meta["subject"]
    assert rec["config_hash"] in meta["keywords"]
    _check_rendered(pdf)


@pytest.mark.slow
def test_verification_run_report(tmp_path: Path):
    out = tmp_path / "creep"
    scene = ROOT / "rig_configs" / "verification" / "confined_creep.toml"
    assert main(["run", str(scene), "--out", str(out), "--set", "output.n_times=40"]) == 0
    pdf = build_report(out, tmp_path / "creep.pdf")
    texts = _pages(pdf)
    assert len(texts) == 4
    _check_page(
        texts[0],
        1,
        4,
        "Summary: verification run",
        "confined_compression",
        "max |FE − analytical| / scale",
        "u_top_mm",
        "p_bottom_MPa",
    )
    _check_page(
        texts[1],
        2,
        4,
        "Traces and the analytical solution",
        "analytical",
        "finite elements",
        "t (s)",
        "top displacement u_top (mm)",
        "bottom pressure p (MPa)",
    )
    _check_page(texts[2], 3, 4, "Error against the analytical solution", "% of its scale")
    _check_page(texts[3], 4, 4, "Solver statistics", "steps")
    _check_rendered(pdf)


# ------------------------------------------------------------------------------- study

STUDY_PAGES = [
    (
        "Summary: validation study",
        "What was run",
        "Versions",
        "fakehash0123abcd",
        "disc.E_MPa",
        "disc.k_mm4_Ns",
        "std error",
        "reduced chi-square",
        "Facts: holds / fails",
        "the meniscus lowers P1 at T2",
        "C > A > D",
    ),
    (
        "Geometry and mesh of the rig",
        "r (mm)",
        "z (mm)",
        "disc elements",
        "meniscus elements",
        "indenter sphere",
        "P1",
        "P4",
    ),
    (
        "Load history",
        "main-load increment F (N)",
        "total force on the indenter (N)",
        "t (s)",
        "T2",
        "B:",
        "A:",
    ),
    ("Traces: B (calibration)", "P1 (kPa)", "P4 (kPa)", "V (mm)", "t (s)", "measured", "model (calibrated)"),
    ("Traces: A (prediction)", "P1 (kPa)", "V (mm)", "± 1 sd", "model (prediction)"),
    ("Traces: C (prediction)", "P2 (kPa)", "V (mm)"),
    ("Traces: D (prediction)", "P3 (kPa)", "V (mm)"),
    ("Five-time comparison: B (calibration)", "P1 (kPa)", "T1", "T5", "V at 12 s", "measured", "model"),
    ("Five-time comparison: A (prediction)", "P4 (kPa)", "T2", "measured", "model"),
    ("Five-time comparison: C (prediction)", "P2 (kPa)"),
    ("Five-time comparison: D (prediction)", "P3 (kPa)"),
    (
        "Calibration: parameters and fit statistics",
        "disc.E_MPa",
        "disc.k_mm4_Ns",
        "std error",
        "lower bound",
        "upper bound",
        "start",
        "Correlation matrix",
        "-0.62",
        "chi-square χ²",
        "reduced chi-square",
        "AIC",
        "BIC",
        "forward solves",
        "wall time (s)",
        "Profile-likelihood confidence intervals",
    ),
    (
        "Calibration: multi-start and χ² map",
        "Multi-start",
        "optimum reached",
        "disc.E_MPa (MPa)",
        "disc.k_mm4_Ns (mm^4/(N s))",
        "optimum",
        "chi-square χ²",
    ),
    (
        "Errors like with like: B's fit residual beside the predictions of A, C and D",
        "Configuration A",
        "Configuration C",
        "Configuration D",
        "T2 (1.72 s)",
        "V(12 s)",
        "kPa",
        "mm",
        "max |error|",
    ),
    ("Prediction errors: relative errors", "relative error (%)", "A: prediction", "D: prediction", "V 12 s"),
    ("Convergence evidence", "quantity", "relative difference", "mesh / P1_T2", "time / V_end"),
    ("Meniscus study: E and k around model G", "meniscus E (MPa)", "P1 (kPa) at T2", "V (mm) at 12 s"),
]


@pytest.mark.slow
def test_study_report_pages_and_text(study_pdf):
    pdf, rec = study_pdf
    texts = _pages(pdf)
    assert len(texts) == len(STUDY_PAGES)
    for i, (text, (title, *labels)) in enumerate(zip(texts, STUDY_PAGES), 1):
        _check_page(text, i, len(texts), title, *labels)
    # the calibrated values and their errors come from the data
    assert "0.41" in texts[0] and "0.0012" in texts[0] and "21.7" in texts[0]
    # the prediction table's cells are the data's errors
    pr = pd.read_csv(pdf.parent / "fake_study" / "predictions.csv")
    row = pr[(pr["configuration"] == "C") & (pr["channel"] == "P1_kPa") & (pr["time"] == "T2")].iloc[0]
    assert f"{row['error']:+.3g} (" in texts[13]  # the cell: error (per cent, accuracy units)


@pytest.mark.slow  # the study PDF fixture takes ~6 s
def test_study_facts_hold_or_fail_from_the_data(study_pdf):
    pdf, rec = study_pdf
    with pymupdf.open(pdf) as doc:
        page = doc[0]
        words = page.get_text("words")
        header = [w for w in words if w[4] == "outcome"]
        assert header, "no outcome column"
        y0 = header[0][3]  # below the table's header: the table's rows, top to bottom
        outcomes = sorted((w for w in words if w[4] in ("holds", "fails") and w[1] > y0), key=lambda w: w[1])
        assert all(w[0] > header[0][0] - 40 for w in outcomes), "an outcome outside the outcome column"
    assert [w[4] for w in outcomes] == ["holds" if f["holds"] else "fails" for f in rec["facts"]]


@pytest.mark.slow  # the study PDF fixture: 15-20 s on two cores
def test_study_metadata_and_rendering(study_pdf):
    pdf, _ = study_pdf
    with pymupdf.open(pdf) as doc:
        meta = doc.metadata
        assert doc.page_count == len(STUDY_PAGES)
    assert meta["title"] == "vlab study report: fake_study"
    assert meta["author"] == "vlab"
    assert "calibration" in meta["subject"]
    assert "fakehash0123abcd" in meta["keywords"]
    _check_rendered(pdf)


@pytest.mark.slow
def test_study_without_convergence_or_sweep(tmp_path: Path):
    write_fake_study(tmp_path / "bare", convergence=False, sweep=False)
    pdf = build_report(tmp_path / "bare", tmp_path / "bare.pdf")
    texts = _pages(pdf)
    assert len(texts) == len(STUDY_PAGES) - 1
    assert "Convergence evidence" in texts[-1] and "convergence.json is" in texts[-1]
    assert not any("Meniscus study" in t for t in texts)


@pytest.mark.slow
def test_pdf_is_vector(study_pdf):
    pdf, _ = study_pdf
    with pymupdf.open(pdf) as doc:
        assert all(not page.get_images() for page in doc), "a page embeds raster images"
        assert all(page.get_drawings() for page in doc)


@pytest.mark.slow
def test_a_parameter_without_an_interval_is_reported_with_its_reason(tmp_path: Path):
    """The profile search may find no end (a bound, no convergence): the page says why, and the
    other parameters' intervals are drawn as usual."""
    rec = write_fake_study(tmp_path / "noci", convergence=False, sweep=False)
    ci = rec["calibration"]["confidence_intervals"]
    first = next(iter(ci))
    ci[first] = "no interval: the profile stays below the 1-sigma level up to the bound 4.5"
    (tmp_path / "noci" / "study.json").write_text(json.dumps(rec))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no page may fail
        pdf = build_report(tmp_path / "noci", tmp_path / "noci.pdf")
    text = " ".join(" ".join(_pages(pdf)).split())
    assert f"{first}: no interval: the profile stays below the 1-sigma level up to the bound 4.5" in text
    assert "Profile-likelihood confidence intervals" in text and len(ci) > 1


@pytest.mark.slow
def test_a_page_that_cannot_be_drawn_spoils_no_other(tmp_path: Path):
    rec = write_fake_study(tmp_path / "odd", convergence=False, sweep=False)
    rec["calibration"]["chi2_map"]["chisqr"] = [[1.0, 2.0]]  # not the grid's shape
    (tmp_path / "odd" / "study.json").write_text(json.dumps(rec))
    with pytest.warns(UserWarning, match="report page 13 could not be drawn"):
        pdf = build_report(tmp_path / "odd", tmp_path / "odd.pdf")
    texts = _pages(pdf)
    assert len(texts) == len(STUDY_PAGES) - 1
    assert "Page 13: could not be drawn" in texts[12]
    assert "Errors like with like" in texts[13]


# ------------------------------------------------------------------------------- CLI and errors


def test_default_output_name():
    assert default_output("runs/study") == Path("reports") / "study.pdf"


def test_bad_folders_exit_2(tmp_path: Path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "run.json").write_text("{ not json")
    for folder in (empty, tmp_path / "missing", tmp_path / "broken"):
        out = tmp_path / "x.pdf"
        assert main(["report", str(folder), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert display_path(folder) in err and err.startswith("vlab: error:")
        assert not out.exists()


@pytest.mark.slow  # draws a run's report: 4.5 s, the quick tier's longest test
def test_out_replaces_an_earlier_pdf_but_no_other_file(run_f: Path, tmp_path: Path, capsys):
    pdf = tmp_path / "again.pdf"
    earlier = b"%PDF-1.4\n% an earlier report\n"  # what the check reads of a PDF: its magic bytes
    pdf.write_bytes(earlier)
    assert main(["report", str(run_f), "--out", str(pdf)]) == 0  # an earlier report: replaced
    now = pdf.read_bytes()
    assert now[:4] == b"%PDF" and now != earlier and b"%%EOF" in now[-32:]
    data = tmp_path / "data.csv"  # a measurement under a report's name: refused, untouched
    data.write_text("t_s,P1_kPa\n0,1\n")
    capsys.readouterr()
    assert main(["report", str(run_f), "--out", str(data)]) == 2
    err = capsys.readouterr().err
    assert "is not a PDF; it is not replaced" in err and err.count("\n") == 1
    assert data.read_text() == "t_s,P1_kPa\n0,1\n"


@pytest.mark.parametrize("edit", ["text", "nan", "drop"])
def test_a_table_edited_and_sealed_again_is_refused_not_drawn(run_f: Path, tmp_path: Path, capsys, edit):
    import shutil

    folder = tmp_path / "edited"
    shutil.copytree(run_f, folder)
    tr = pd.read_csv(folder / "traces.csv")
    if edit == "drop":  # a rig run without the LVDT channel
        tr = tr.drop(columns=["V_mm"])
    else:
        tr["P2_kPa"] = tr["P2_kPa"].astype(object)
        tr.loc[3, "P2_kPa"] = "abc" if edit == "text" else float("nan")
    tr.to_csv(folder / "traces.csv", index=False)
    seal(folder, "run.json")  # the record matches the edited files: only the tables' check catches it
    capsys.readouterr()
    assert main(["report", str(folder), "--out", str(tmp_path / "x.pdf")]) == 2
    err = capsys.readouterr().err
    want = (
        "has no column 'V_mm'"
        if edit == "drop"
        else "column 'P2_kPa' holds a non-numeric or non-finite value (row 4)"
    )
    assert want in err and err.count("\n") == 1 and not (tmp_path / "x.pdf").exists()
