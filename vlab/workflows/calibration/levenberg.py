"""Levenberg--Marquardt with one solve per trial point, stopping at a fraction of a standard error.

The forward model gives the weighted residual and its Jacobian (the trace sensitivities) from
one solve, so a trial point costs one solve whether or not it is accepted.  MINPACK (lmfit's
``leastsq``) stops on relative changes of chi-square and of the parameters; on the rig's
forward map, which has small jumps (a contact node switching, a re-frozen step schedule), those
tolerances are met late or never: the elastic class on the shipped B wandered for 20 solves at
0.05 standard errors from its optimum.  :func:`minimize` stops instead once the Gauss--Newton
step left is at most ``step_se`` of every parameter's own standard error, tested before a trial
is solved: closer than that changes nothing a user reads.  The joint fit of the model classes
(:mod:`vlab.workflows.selection.joint`) uses it for both its stages, the single-level
calibration (:mod:`.methods`) for its approach and polish, before lmfit's last step that gives
its result; its profile intervals settle the other parameters by the same rule
(:func:`gauss_newton_within`).  Both step a modulus, a time or a factor (a linear-scale
parameter with a positive lower bound) in its logarithm (:func:`in_logarithms`).

After an accepted step the damping follows Nielsen's rule (H. B. Nielsen, "Damping parameter
in Marquardt's method", IMM-REP-1999-05, DTU): lambda is multiplied by max(1/3, 1 - (2 rho - 1)^3),
rho the achieved over the predicted decrease, where Marquardt's fixed /10 over-relaxed after a
good step and then spent rejected trials (each a solve) on a sloppy model's curved valley (a
two-exponential test problem took 38 and 99, the cap, trial points; now 19 and 35).  After a
rejected trial lambda is multiplied by 10 (Nielsen's doubling factor took two more rejections
to shrink a step to a jump of the forward map: the elastic class on B, 15 trial points instead
of 13), and again, without a solve, until the next step is at most half the rejected one's
length: where lambda was small against the normal matrix after good steps, a tenfold lambda
barely shortens the step, and the elastic class's polish on B solved three trials within 6 %
of the rejected step's length before one was short enough to tell a jump (the elastic class's
joint fit: 14 solves instead of 23, the same optimum; maxwell's, prony2's and layered_maxwell's
unchanged; our measurement).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

LAMBDA0, LAMBDA_MIN, LAMBDA_MAX = 1e-3, 1e-9, 1e8
MAX_ITERATIONS = 50
# a fit's first approach (on its start's steps) stops within START_SE standard errors and then
# takes the undamped step (:func:`last_step`), solved on the scene's own steps at its end
START_SE = 3.0
# after a rejected trial the next is at most this fraction of its step (:func:`_shorter`)
SHRINK = 0.5


def white_stderr(a: np.ndarray, chisqr: float, n: int) -> np.ndarray:
    """The white standard errors of the fit-scale parameters from the normal matrix ``a = J^T J``
    of n weighted residuals with sum of squares ``chisqr``."""
    cov = np.linalg.pinv(a) * chisqr / max(n - len(a), 1)
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


def gauss_newton_within(
    a: np.ndarray, g: np.ndarray, chisqr: float, n: int, z, lo, hi, step_se: float
) -> bool:
    """Whether the Gauss--Newton step from z (normal matrix ``a``, gradient ``g = J^T r``, clipped
    to the bounds ``lo``, ``hi``) is at most ``step_se`` of each parameter's white standard error
    there."""
    step = np.clip(z - np.linalg.pinv(a) @ g, lo, hi) - z
    return bool(np.all(np.abs(step) <= step_se * white_stderr(a, chisqr, n)))


def _stop(iterations: int, why: str, within_se: bool = False) -> dict:
    return {"iterations": iterations, "stop": why, "within_se": within_se}


def gauss_newton_point(r: np.ndarray, j: np.ndarray, z, lo, hi, ln_steps=None) -> np.ndarray:
    """The point of the undamped Gauss--Newton step from z (residual ``r``, Jacobian ``j``
    there), clipped to the bounds; the variables of ``ln_steps`` stepped in ln z, as
    :func:`minimize` steps them."""
    z = np.clip(np.asarray(z, float), lo, hi)
    m = np.zeros(z.size, bool) if ln_steps is None else np.asarray(ln_steps, bool)
    jw = j * np.where(m, z, 1.0)
    dw = -np.linalg.pinv(jw.T @ jw) @ (jw.T @ r)
    out = z + dw
    out[m] = z[m] * np.exp(dw[m])
    return np.clip(out, lo, hi)


def last_step(rj, z, lo, hi, stop: dict, ln_steps=None) -> np.ndarray | None:
    """The end of an approach's last, undamped Gauss--Newton step from z (where it ended, its
    solve ``rj(z)`` the cached one), if it stopped on that step being within its standard
    errors (``stop["within_se"]``); None after a stop on a jump of the forward map, a bound or a
    tolerance, where an undamped step is not to be trusted (prony2's flat valley once took one
    to a bound at about 200 times the chi-square)."""
    if not stop["within_se"]:
        return None
    r, j = rj(z)
    return gauss_newton_point(r, j, z, lo, hi, ln_steps)


def _damped_step(a, g, z, lo, hi, scale, lam: float) -> np.ndarray:
    """The Levenberg--Marquardt step from z at damping ``lam`` (Marquardt's scaling ``scale``),
    clipped to the bounds."""
    return np.clip(z - np.linalg.solve(a + lam * np.diag(scale), g), lo, hi) - z


def _shorter(a, g, z, lo, hi, scale, lam: float, rejected: np.ndarray) -> float:
    """The damping after a rejected trial: times 10 until the step is at most :data:`SHRINK` of
    the rejected one's length (in the damping's metric; no solve in between)."""
    d = np.sqrt(scale)
    limit = SHRINK * np.linalg.norm(rejected * d)
    while True:
        lam *= 10.0
        if lam > LAMBDA_MAX or np.linalg.norm(_damped_step(a, g, z, lo, hi, scale, lam) * d) <= limit:
            return lam


def minimize(
    rj: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    z: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    tol: float,
    step_se: float,
    ln_steps: np.ndarray | None = None,
) -> tuple[np.ndarray, dict]:
    """Minimise |r(z)|^2 within the bounds (steps clipped) from z; ``rj(z)`` is (r, dr/dz).

    Stops, before solving a trial, when the Gauss--Newton step is at most ``step_se`` standard
    errors; when a step damped after rejected trials is (chi-square rises across a jump of the
    forward map this close to z); when the model predicts a relative decrease of chi-square
    below ``tol`` or the step is below ``tol`` of z (MINPACK's ftol and xtol); at the damping's
    cap or after :data:`MAX_ITERATIONS`.  Returns (z, {"iterations", "stop", "within_se"}), the
    last True where it stopped on the Gauss--Newton step (the step from z is within ``step_se``).

    ``ln_steps`` (a mask, those z positive within their bounds) steps those variables in ln z
    instead of z: see :func:`in_logarithms`."""
    if ln_steps is not None and np.any(ln_steps):
        return in_logarithms(rj, z, lo, hi, tol, step_se, np.asarray(ln_steps, bool))
    z = np.clip(np.asarray(z, float), lo, hi)
    r, j = rj(z)
    chi, lam = float(r @ r), LAMBDA0
    for it in range(MAX_ITERATIONS):
        a, g = j.T @ j, j.T @ r
        if gauss_newton_within(a, g, chi, r.size, z, lo, hi, step_se):
            return z, _stop(it, f"Gauss-Newton step <= {step_se:g} SE", within_se=True)
        se = white_stderr(a, chi, r.size)
        scale = np.diag(a).copy()
        scale[scale <= 0] = 1.0
        while True:
            dz = _damped_step(a, g, z, lo, hi, scale, lam)
            predicted = chi - float(np.sum((r + j @ dz) ** 2))
            if predicted <= tol * chi or np.all(np.abs(dz) <= tol * (np.abs(z) + tol)):
                return z, _stop(it, f"predicted decrease or step below {tol:g}")
            if np.all(np.abs(dz) <= step_se * se):
                return z, _stop(it, f"damped step <= {step_se:g} SE (a jump ahead)")
            rn, jn = rj(z + dz)
            chin = float(rn @ rn)
            if chin < chi:
                break
            lam = _shorter(a, g, z, lo, hi, scale, lam, dz)
            if lam > LAMBDA_MAX:
                return z, _stop(it, "damping above its cap")
        rho = (chi - chin) / predicted  # the decrease achieved over the one predicted
        lam = max(lam * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3), LAMBDA_MIN)
        z, r, j, chi = z + dz, rn, jn, chin
    return z, _stop(MAX_ITERATIONS, "iteration cap")


def in_logarithms(rj, z, lo, hi, tol: float, step_se: float, mask: np.ndarray) -> tuple[np.ndarray, dict]:
    """:func:`minimize` with the variables of ``mask`` stepped in their logarithm w = ln z (the
    chain rule dr/dw = z dr/dz; the stop on standard errors is the same to first order).

    Why (ours): the rig's traces respond to a modulus E about as a power law (a compliance,
    1/E, is what the displacement is nearly linear in), so a Gauss--Newton step in E from below
    undershoots and converges over several solves; in ln E the response is much nearer linear.
    Measured: the calibration of E and k on the shipped B from E = 0.25 MPa took 4 approach
    steps in E and 3 in ln E (E 0.25 -> 0.41 -> 0.54 -> 0.574 -> 0.5775 against 0.25 -> 0.48
    -> 0.579 -> 0.5772)."""
    z = np.clip(np.asarray(z, float), lo, hi)
    if np.any(lo[mask] <= 0):
        raise ValueError("ln steps need lower bounds above zero")

    def to_z(w: np.ndarray) -> np.ndarray:
        out = w.copy()
        out[mask] = np.exp(w[mask])
        return out

    def to_w(x: np.ndarray) -> np.ndarray:
        out = np.array(x, float)
        out[mask] = np.log(out[mask])
        return out

    def rj_w(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        zw = to_z(w)
        r, j = rj(zw)
        return r, j * np.where(mask, zw, 1.0)

    w, info = minimize(rj_w, to_w(z), to_w(lo), to_w(hi), tol, step_se)
    return to_z(w), info
