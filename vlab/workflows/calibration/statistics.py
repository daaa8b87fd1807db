"""Fit statistics of a calibration: information criteria and autocorrelation-robust errors.

:func:`information_criteria` is lmfit's AIC and BIC (``MinimizerResult``: -2 log-likelihood up
to a constant, n log(chi^2 / n)), used for both methods so that a two-point and a full fit
compare on one scale.  :func:`robust_stderr` is the Newey--West (HAC) sandwich: the sensors'
drift and interference make residuals 10 ms apart correlated, so the white-noise standard
errors of the least squares are optimistic (a fit with the wrong model class, as against the
synthetic measurements, also shows a reduced chi-square far above 1).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

CHISQR_FLOOR = 1e-250  # lmfit's floor of chi-square per data point (a perfect fit keeps a finite log)


def information_criteria(chisqr: float, n_data: int, n_varied: int) -> tuple[float, float]:
    """(AIC, BIC) of a least-squares fit as lmfit computes them: with -2 log L = n log(chi^2 / n),
    AIC = -2 log L + 2 k and BIC = -2 log L + log(n) k (k varied parameters, n data points)."""
    chisqr = max(chisqr, CHISQR_FLOOR * n_data)
    neg2_log_likel = n_data * np.log(chisqr / n_data)
    return float(neg2_log_likel + 2 * n_varied), float(neg2_log_likel + np.log(n_data) * n_varied)


def newey_west_covariance(
    jacobians: Mapping[str, np.ndarray], residuals: Mapping[str, np.ndarray]
) -> np.ndarray:
    """The sandwich covariance ``B^-1 M B^-1`` of the parameters: ``B = sum J^T J`` over the
    channels and ``M`` the channels' score covariances, each with Bartlett weights over lags up
    to a tenth of its record (at least 10).  ``jacobians[c]`` is (n, k), ``residuals[c]`` (n,)."""
    k = next(iter(jacobians.values())).shape[1]
    bread = np.zeros((k, k))
    meat = np.zeros((k, k))
    for c, j in jacobians.items():
        bread += j.T @ j
        sc = j * residuals[c][:, None]  # score contributions
        n = sc.shape[0]
        lags = min(n - 1, max(10, n // 10))
        meat += sc.T @ sc
        for lag in range(1, lags + 1):
            w = 1 - lag / (lags + 1)
            g = sc[lag:].T @ sc[:-lag]
            meat += w * (g + g.T)
    inv = np.linalg.inv(bread)
    return inv @ meat @ inv


def robust_stderr(
    varied: Sequence,
    values: Mapping[str, float],
    jacobians: Mapping[str, np.ndarray],
    residuals: Mapping[str, np.ndarray],
) -> dict[str, float]:
    """Standard errors that allow for correlated sensor errors (drift, interference): the
    Newey--West covariance of the fit's score at ``values`` from the weighted residuals'
    Jacobians per channel (``jacobians[c]`` (n, k) in the parameters' fit scale; ``varied``: the
    :class:`~vlab.workflows.calibration.varied.Varied` parameters); errors of log-scale
    parameters mapped back by the delta method."""
    cov = newey_west_covariance(dict(jacobians), residuals)
    out = {}
    for i, v in enumerate(varied):
        se = float(np.sqrt(max(cov[i, i], 0.0)))
        out[v.path] = se * math.log(10) * values[v.path] if v.log else se
    return out
