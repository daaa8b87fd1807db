"""Information criteria with correlated residuals, and the identifiability flags.

The sensors' drift and interference, and above all a model class's misfit, make the weighted
residuals of samples 10 ms apart strongly correlated, so the n samples carry the information of
far fewer independent ones.  vlab's handling (ours): each series (one channel at one load level)
counts as the AR(1) effective sample size

    n_eff = n (1 - rho1) / (1 + rho1),

rho1 its residuals' lag-1 autocorrelation (clipped to [0, 1): a negative rho1 is counted as white),
summed over the series, and the criteria are lmfit's with that n: -2 log L = n_eff log(chi^2 / n)
(the mean square per sample unchanged, the number of independent samples n_eff), AIC = -2 log L + 2
k, BIC = -2 log L + k log(n_eff).  With n_eff = n they are lmfit's own
(:func:`vlab.workflows.calibration.information_criteria`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from vlab.workflows.calibration.statistics import CHISQR_FLOOR

EFFECTIVE_N_STATEMENT = (
    "ours: each series (one channel at one load level) counts as its AR(1) effective sample size "
    "n (1 - rho1) / (1 + rho1), rho1 the lag-1 autocorrelation of its weighted residuals (clipped to "
    "[0, 1)), summed over the series; -2 log L = n_eff log(chi2 / n), AIC = -2 log L + 2 k, "
    "BIC = -2 log L + k log(n_eff)"
)
REL_SE_BOUND = 0.5  # a parameter whose robust standard error exceeds half its value is flagged
CORR_BOUND = 0.99  # and one correlated beyond this with another


def lag1_autocorrelation(r: np.ndarray) -> float:
    """The lag-1 autocorrelation of a series about its mean (0 for a constant series)."""
    r = np.asarray(r, float)
    d = r - r.mean()
    den = float(d @ d)
    return float(d[1:] @ d[:-1]) / den if den > 0 else 0.0


def effective_n(r: np.ndarray) -> float:
    """The AR(1) effective sample size of one residual series, n (1 - rho1) / (1 + rho1), rho1
    clipped to [0, 1 - 1e-12]; at least 1."""
    rho = min(max(lag1_autocorrelation(r), 0.0), 1.0 - 1e-12)
    return max(1.0, len(r) * (1.0 - rho) / (1.0 + rho))


def effective_n_total(series: Mapping) -> float:
    """The effective sample size of several independent series (their sum)."""
    return float(sum(effective_n(r) for r in series.values()))


def criteria(chisqr: float, n_data: int, n_varied: int, n_eff: float | None = None) -> dict[str, float]:
    """AIC and BIC (and -2 log L) with ``n_eff`` independent samples (default n_data)."""
    n_eff = float(n_data if n_eff is None else n_eff)
    chisqr = max(chisqr, CHISQR_FLOOR * n_data)
    neg2 = n_eff * math.log(chisqr / n_data)
    return {"neg2_log_likelihood": neg2, "aic": neg2 + 2 * n_varied, "bic": neg2 + math.log(n_eff) * n_varied}


def relative_se(se_z: np.ndarray, log: list[bool], z: np.ndarray) -> np.ndarray:
    """Standard errors relative to the parameter's value from errors in the fit scale z (log10 for
    log-scale parameters: relative error ln(10) se_z)."""
    out = []
    for s, lg, zi in zip(se_z, log, z):
        out.append(s * math.log(10) if lg else s / abs(zi) if zi else math.inf)
    return np.asarray(out)


def identifiability(
    paths: list[str],
    rel_se: np.ndarray,
    corr: np.ndarray,
    rel_se_bound: float = REL_SE_BOUND,
    corr_bound: float = CORR_BOUND,
) -> dict[str, list[str]]:
    """Why each parameter the data cannot identify is flagged: relative standard error above
    ``rel_se_bound``, or |correlation| with another above ``corr_bound`` (empty list: identified)."""
    out = {}
    for i, p in enumerate(paths):
        why = []
        if not np.isfinite(rel_se[i]) or rel_se[i] > rel_se_bound:
            why.append(f"relative standard error {rel_se[i]:.3g} > {rel_se_bound:g}")
        for j, q in enumerate(paths):
            if j != i and abs(corr[i, j]) > corr_bound:
                why.append(f"|correlation| with {q} {abs(corr[i, j]):.4f} > {corr_bound:g}")
        out[p] = why
    return out
