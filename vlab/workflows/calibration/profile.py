"""Profile-likelihood intervals of a :class:`~.problem.Calibration`'s parameters, lmfit's
definition (the F-test level of ``conf_interval``), each end found by Gauss--Newton on the
profile (:func:`profile_bound`, a worker task of :func:`.methods.fit`)."""

from __future__ import annotations

import math

import numpy as np

from vlab.workflows.calibration import levenberg
from vlab.workflows.calibration.problem import Calibration
from vlab.workflows.calibration.varied import fit_bounds

CI_PROBABILITY = 0.6826894921370859  # profile-likelihood intervals at 1 sigma, erf(1 / sqrt 2)
PROFILE_ITERATIONS = 20  # points (one solve each) of one end of a profile interval (2-5; a jump more)
PROFILE_XTOL = 1e-2  # a bracket this narrow (in standard errors) ends the search at a jump
PROFILE_TOL = 1e-3  # the end's chi-square within this fraction of the interval's chi-square rise
# an end's other parameters are settled at a Gauss-Newton step of this many standard errors
# (chi-square then within about PROFILE_SE^2 of a reduced chi-square of the profile's: 1e-4 of
# the interval's rise, a tenth of PROFILE_TOL)
PROFILE_SE = 0.01


def profile_bound(args) -> tuple[float | str, int]:
    """One end of a parameter's profile-likelihood interval (lmfit's definition: the value where
    the F-test probability of the profile's chi-square against the optimum's reaches
    :data:`CI_PROBABILITY`); the value in the fit's scale, or why there is none; and the forward
    solves it took.

    Gauss--Newton on the profile, one solve per point: at each point (the parameter at z, the
    others where the last step put them) the residuals' linear model gives the others'
    conditional optimum at any z, so the profile's chi-square as a quadratic in z, whose root on
    the level is the next z, with the others moved to their predicted optimum there.  The end is
    a point whose profile chi-square is within :data:`PROFILE_TOL` of the level's rise and where
    the others' Gauss--Newton step is at most :data:`PROFILE_SE` of their standard errors (as a
    refit to that tolerance would leave them).  Where the linear model has no root, or its root
    leaves a bracket's middle 80 %, the search doubles its step or bisects; a bracket narrower
    than :data:`PROFILE_XTOL` standard errors is a jump of the forward map, and its middle the
    end."""
    from scipy.stats import f as f_dist

    spec, res, name, side = args
    cal = Calibration(*spec)
    i = next(k for k, v in enumerate(cal.varied) if v.name == name)
    target = res.chisqr * (1.0 + f_dist.ppf(CI_PROBABILITY, 1, res.nfree) / res.nfree)
    gap = target - res.chisqr
    lo, hi = res.params[name].min, res.params[name].max
    z_all = np.array([res.params[v.name].value for v in cal.varied])
    free = np.array([k for k in range(len(cal.varied)) if k != i], dtype=int)
    f_lo, f_hi = (b[free] for b in fit_bounds(cal.varied))
    z_best = res.params[name].value
    se = res.params[name].stderr or 1e-3 * max(abs(z_best), 1.0)
    # the first point one standard error out, the others shifted along the optimum's covariance
    cov = getattr(res, "covar", None)
    z = min(max(z_best + side * se, lo), hi)
    if free.size and cov is not None:
        order = [list(res.var_names).index(v.name) for v in cal.varied]
        along = cov[np.ix_(order, order)][:, i] / cov[order[i], order[i]]
        z_all[free] = np.clip(z_all[free] + along[free] * (z - z_best), f_lo, f_hi)
    inside, outside = z_best, None  # the profile below the level at inside, above it at outside
    for _ in range(PROFILE_ITERATIONS):
        z_all[i] = z
        r, jac = cal.stacked(z_all)
        ji = jac[:, i]
        if free.size:  # the others' conditional optimum, linearised: z_f + step + shift * dz
            jf = jac[:, free]
            step = np.linalg.lstsq(jf, -r, rcond=None)[0]
            shift = -np.linalg.lstsq(jf, ji, rcond=None)[0]
            pr, pji = r + jf @ step, ji + jf @ shift  # orthogonal to the others' columns
            a_f = jf.T @ jf
            settled = levenberg.gauss_newton_within(
                a_f, jf.T @ r, float(r @ r), r.size, z_all[free], f_lo, f_hi, PROFILE_SE
            )
        else:
            step = shift = np.zeros(0)
            pr, pji, settled = r, ji, True
        chi_p = float(pr @ pr)  # the profile's chi-square at z
        g = chi_p - target
        if settled and abs(g) <= PROFILE_TOL * gap:
            return z, cal.forward.n_solves
        if g < 0:
            inside = z
            if z in (lo, hi):
                return f"no interval: the profile stays below the 1-sigma level up to the bound {z:g}", (
                    cal.forward.n_solves
                )
        else:
            outside = z
        if outside is not None and abs(outside - inside) <= PROFILE_XTOL * se:
            # the profile jumps across the level here (a contact node switching): the end is
            # the jump, known to a hundredth of a standard error
            return 0.5 * (inside + outside), cal.forward.n_solves
        # the level of the linearised profile chi_p + 2 b dz + c dz^2, on this side
        b, c = float(pr @ pji), float(pji @ pji)
        disc = b * b - c * g
        newton = z + (-b + side * math.sqrt(disc)) / c if c > 0 and disc >= 0 else None
        if outside is None:  # not yet past the level: to the linear model's end, or double the step
            ok = newton is not None and (newton - z) * side >= 0
            z_new = newton if ok else z + (z - z_best)
        else:  # bracketed: the linear model's end inside the bracket's middle 80 %, else bisect
            lo_b, hi_b = sorted((inside, outside))
            ok = newton is not None and lo_b + 0.1 * (hi_b - lo_b) < newton < hi_b - 0.1 * (hi_b - lo_b)
            z_new = newton if ok else 0.5 * (lo_b + hi_b)
        z_new = min(max(z_new, lo), hi)
        if free.size:
            z_all[free] = np.clip(z_all[free] + step + shift * (z_new - z), f_lo, f_hi)
        z = z_new
    return f"no interval: the profile search did not converge in {PROFILE_ITERATIONS} points", (
        cal.forward.n_solves
    )
