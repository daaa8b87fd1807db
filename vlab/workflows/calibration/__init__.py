"""Calibration of scene parameters against measured rig traces, with lmfit: the problem (varied
parameters, forward model, windows, sensor-weighted residuals; :mod:`.problem`), the methods that
solve it (``full``, lmfit's weighted least squares with multi-start, profile-likelihood intervals
and a chi-square map, :mod:`.methods`, the intervals' profile search in :mod:`.profile`, and the
documents' ``two-point`` match of V(12 s) and P1(T2), :mod:`.two_point`),
the fit statistics (AIC/BIC as lmfit defines them for both methods, and Newey--West errors, since
samples 10 ms apart share the sensors' drift and interference and the white-noise errors are
optimistic; :mod:`.statistics`), and the text report and output files (:mod:`.report`).
"""

from vlab.scenes.sensitivities import LOG_SUFFIXES
from vlab.workflows.calibration.methods import (
    CI_PROBABILITY,
    CalibrationResult,
    StartResult,
    chi2_map,
    fit,
    spread_starts,
)
from vlab.workflows.calibration.problem import Calibration, ForwardModel, Windows
from vlab.workflows.calibration.statistics import information_criteria, newey_west_covariance, robust_stderr
from vlab.workflows.calibration.text_report import report, write_calibration
from vlab.workflows.calibration.two_point import two_point
from vlab.workflows.calibration.varied import Varied, parse_vary

__all__ = [
    "CI_PROBABILITY",
    "LOG_SUFFIXES",
    "Calibration",
    "CalibrationResult",
    "ForwardModel",
    "StartResult",
    "Varied",
    "Windows",
    "chi2_map",
    "fit",
    "information_criteria",
    "newey_west_covariance",
    "parse_vary",
    "report",
    "robust_stderr",
    "spread_starts",
    "two_point",
    "write_calibration",
]
