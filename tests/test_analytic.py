"""Independent verification of the analytical biphasic solutions in :mod:`vlab.physics.analytic`.

The references never re-evaluate the series of the implementation:

* method of lines: second-order finite differences of the governing 1-D PDEs
  on two grids (h and h/2), integrated in time by ``solve_ivp`` (BDF) and
  Richardson-extrapolated, so the discretisation error is O(h^4);
* numerical inversion of the Laplace-domain solutions (fixed Talbot contour,
  complex ``cosh``/``tanh`` and ``scipy.special.ive``); ramps by superposing
  inversions of F(s)/s^2 at t and t - t_r;
* closed-form limits (undrained t = 0+, drained t -> inf, small-time
  asymptotics of the Laplace transforms) and convergence of partial sums of
  the series identities the implementation relies on.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import optimize, sparse, special
from scipy.integrate import solve_ivp

from vlab.physics import analytic as an

# ----------------------------------------------------------------------------
# references
# ----------------------------------------------------------------------------


def talbot(F, t: float, M: int = 20) -> float:
    """Fixed-Talbot inversion of F(s) at t > 0 (Abate & Valko 2004)."""
    r = 2.0 * M / (5.0 * t)
    theta = np.arange(1, M) * np.pi / M
    cot = 1.0 / np.tan(theta)
    s = r * theta * (cot + 1j)
    sigma = theta + (theta * cot - 1.0) * cot
    total = 0.5 * np.exp(r * t) * np.real(F(np.array([r + 0j]))[0])
    total += np.sum(np.real(np.exp(t * s) * F(s) * (1.0 + 1j * sigma)))
    return r / M * total


def ramp_talbot(F, T: float, Tr: float) -> float:
    """Response to r(T) (ramp over Tr, step if Tr == 0) of a system with step transform F."""
    if Tr == 0.0:
        return talbot(F, T)
    G = lambda s: F(s) / s  # noqa: E731  (time integral of the step response)
    if T <= Tr:
        return talbot(G, T) / Tr
    return (talbot(G, T) - talbot(G, T - Tr)) / Tr


def talbot_tolerance(Tr: float) -> float:
    """Accuracy of ramp_talbot for O(1) responses: ~1e-13 per inversion (M = 20), and the
    ramp takes a difference of two inversions divided by Tr."""
    return 5e-13 if Tr == 0.0 else 5e-13 + 2e-13 / Tr


# Laplace-domain step responses, dimensionless (H = c = 1; unit load), q = sqrt(s).


def creep_u_bar(s):
    q = np.sqrt(s)
    e = np.exp(-2 * q)
    return (1 - e) / (1 + e) / (q * s)  # tanh(q)/(q s)


def creep_p_bar(z: float):
    def f(s):
        q = np.sqrt(s)
        return (1 - np.exp(q * (z - 1)) * (1 + np.exp(-2 * q * z)) / (1 + np.exp(-2 * q))) / s

    return f  # (1 - cosh(qz)/cosh(q))/s


def relax_sigma_bar(s):
    q = np.sqrt(s)
    e = np.exp(-2 * q)
    return q * (1 + e) / (1 - e) / s  # q coth(q)/s


def relax_p_bar(z: float):
    def f(s):
        q = np.sqrt(s)
        e = np.exp(-2 * q)
        return q * ((1 + e) - np.exp(q * (z - 1)) * (1 + np.exp(-2 * q * z))) / (1 - e) / s

    return f  # q (cosh q - cosh qz)/(sinh q s)


def unconfined_bar(kind: str, HA: float, mu: float, rho: float = 0.0):
    """Armstrong et al. (1984) transforms (a = c = 1), per unit compressive strain."""

    def f(s):
        x = np.sqrt(s)
        R = special.ive(1, x) / special.ive(0, x)  # I1/I0
        D = HA - 2 * mu * R / x  # (H_A I0 - 2 mu I1/x)/I0
        if kind == "F":
            return (3 * mu - 2 * mu**2 * (R / x) / D) / s  # F / (pi a^2)
        if kind == "u":
            return (0.5 - mu * (R / x) / D) / s  # u_r(a) / a
        ratio = special.ive(0, x * rho) / special.ive(0, x) * np.exp(x.real * (rho - 1))
        return HA * mu * (1 - ratio) / D / s  # p

    return f


def _integrate(A, forcing, y0, T_out, Tr):
    """y' = A y + forcing(T), split at the kink T = Tr of the load."""
    T_out = np.asarray(T_out, float)
    Y = np.empty((y0.size, T_out.size))
    y, a = y0, 0.0
    for b in ([Tr] if 0 < Tr < T_out.max() else []) + [T_out.max()]:
        sel = (T_out > a) & (T_out <= b)
        t_eval = np.union1d(T_out[sel], [b])
        sol = solve_ivp(
            lambda T, y: A @ y + forcing(T),
            (a, b),
            y,
            method="BDF",
            jac=A,
            t_eval=t_eval,
            rtol=1e-10,
            atol=1e-13,
        )
        assert sol.success
        Y[:, sel] = sol.y[:, np.searchsorted(t_eval, T_out[sel])]
        y, a = sol.y[:, -1], b
    return Y


def _ramp(T, Tr):
    T = np.atleast_1d(np.asarray(T, float))
    return np.minimum(T / Tr, 1.0) if Tr > 0 else np.ones(T.size)


def _ramp_rate(T, Tr):
    return 1.0 / Tr if Tr > 0 and T < Tr else 0.0


def mol_creep(N, T_out, Tr, z_out):
    """p_T = p_zz + r'(T), p_z(0) = 0, p(1) = 0 (p = 1 at T = 0+ for a step); u = int (r - p)."""
    h = 1.0 / N
    A = sparse.diags([np.ones(N - 1), -2 * np.ones(N), np.ones(N - 1)], [-1, 0, 1], format="lil")
    A[0, 1] = 2.0  # ghost node for p_z(0) = 0
    A = (A / h**2).tocsr()
    P = _integrate(A, lambda T: _ramp_rate(T, Tr), np.zeros(N) if Tr > 0 else np.ones(N), T_out, Tr)
    z = np.linspace(0.0, 1.0, N + 1)
    P = np.vstack([P, np.zeros(len(T_out))])
    u = _ramp(T_out, Tr) - np.trapezoid(P, z, axis=0)
    return np.column_stack([u, np.array([np.interp(z_out, z, col) for col in P.T])])


def mol_relaxation(N, T_out, Tr, z_out):
    """w = v + z r(T): v_T = v_zz - z r'(T), v(0) = v(1) = 0; sigma = w_z(1), p = sigma - w_z."""
    h = 1.0 / N
    z = np.linspace(0.0, 1.0, N + 1)
    n = N - 1
    A = (sparse.diags([np.ones(n - 1), -2 * np.ones(n), np.ones(n - 1)], [-1, 0, 1]) / h**2).tocsr()
    V = _integrate(A, lambda T: -z[1:-1] * _ramp_rate(T, Tr), np.zeros(n), T_out, Tr)
    V = np.vstack([np.zeros(len(T_out)), V, np.zeros(len(T_out))])
    wz = np.gradient(V, h, axis=0, edge_order=2) + _ramp(T_out, Tr)
    p = wz[-1] - wz
    return np.column_stack([wz[-1], np.array([np.interp(z_out, z, col) for col in p.T])])


def mol_unconfined(N, T_out, Tr, HA, mu, rho_out):
    """Dilatation e(r, T): e_T = e_rr + e_r/r on [0, 1] (a = c = 1), compressive strain r(T).

    Edge: p(1) = 0 and sigma_rr(1) = 0 give H_A e(1) = mu e_zz + 2 mu int_0^1 r e dr
    (e_zz = -r(T)); then p = H_A (e - e(1)), F/(pi a^2) = 3 mu r + 2 mu int r e dr,
    u_r(1) = int r e dr + r/2.
    """
    h = 1.0 / N
    rad = np.linspace(0.0, 1.0, N + 1)
    wts = np.full(N + 1, h)
    wts[[0, -1]] = h / 2  # trapezoid rule
    L = sparse.lil_matrix((N, N + 1))
    L[0, 0], L[0, 1] = -4 / h**2, 4 / h**2  # 2 e_rr on the axis
    for i in range(1, N):
        L[i, i - 1] = 1 / h**2 - 1 / (2 * h * rad[i])
        L[i, i] = -2 / h**2
        L[i, i + 1] = 1 / h**2 + 1 / (2 * h * rad[i])
    L = L.tocsc()
    den = HA - 2 * mu * wts[-1]
    g = 2 * mu * wts[:-1] * rad[:-1] / den  # e_N = g.e + mu e_zz / den
    last = L[:, [N]].toarray().ravel()
    A = (L[:, :N] + sparse.csc_matrix(np.outer(last, g))).tocsr()
    b = last * mu / den
    Y = _integrate(A, lambda T: -b * _ramp(T, Tr)[0], np.zeros(N), T_out, Tr)
    ezz = -_ramp(T_out, Tr)
    e = np.vstack([Y, g @ Y + mu * ezz / den])
    integral = (wts * rad) @ e
    p = HA * (e - e[-1])
    return np.column_stack(
        [
            3 * mu * (-ezz) + 2 * mu * integral,
            integral - ezz / 2,
            np.array([np.interp(rho_out, rad, col) for col in p.T]),
        ]
    )


def richardson(f, *args, cells: int = 200):
    """Fourth-order estimate from second-order solutions on N and 2N cells."""
    return (4 * f(2 * cells, *args) - f(cells, *args)) / 3


# ----------------------------------------------------------------------------
# confined compression
# ----------------------------------------------------------------------------

H, HA, K = 1.5, 0.6, 2e-3  # mm, MPa, mm^4/(N s)
TC = H**2 / (HA * K)  # s
SIGMA0, EPS0 = 0.02, 0.1


def creep(T, Tr, z=(0.0, 0.4, 0.8, 1.0)):
    s = an.confined_creep(
        np.asarray(T) * TC,
        height_mm=H,
        HA_MPa=HA,
        k_mm4_Ns=K,
        stress_MPa=SIGMA0,
        ramp_s=Tr * TC,
        z_mm=np.asarray(z) * H,
    )
    return np.column_stack([s.u_top_mm * HA / (SIGMA0 * H), s.p_MPa / SIGMA0]), s


def relaxation(T, Tr, z=(0.0, 0.4, 0.8, 1.0)):
    s = an.confined_relaxation(
        np.asarray(T) * TC,
        height_mm=H,
        HA_MPa=HA,
        k_mm4_Ns=K,
        strain=EPS0,
        ramp_s=Tr * TC,
        z_mm=np.asarray(z) * H,
    )
    return np.column_stack([s.sigma_top_MPa, s.p_MPa]) / (HA * EPS0), s


@pytest.mark.parametrize("Tr", [0.0, 0.3])
def test_confined_creep_matches_method_of_lines(Tr):
    T = np.array([0.005, 0.05, 0.2, 0.3, 0.6, 1.5])
    z = [0.0, 0.4, 0.8, 1.0]
    got, _ = creep(T, Tr, z)
    ref = richardson(mol_creep, T, Tr, z)
    # reference error O(h^4): 3e-9 at T = 0.005 (thin layer at the top), 25x less on refinement
    assert np.max(np.abs(got - ref)) < 1e-8


def test_confined_relaxation_matches_method_of_lines():
    T = np.array([0.005, 0.05, 0.2, 0.3, 0.6, 1.5])
    z = [0.0, 0.4, 0.8, 1.0]
    got, _ = relaxation(T, 0.3, z)
    ref = richardson(mol_relaxation, T, 0.3, z, cells=400)
    # reference error O(h^4) from the one-sided w_z: 2e-9 at T = 0.005, 15x less per halving of h
    assert np.max(np.abs(got - ref)) < 1e-8


CONFINED_TIMES = [1e-9, 1e-6, 1e-4, 0.01, 0.1, 0.2499999, 0.25, 0.2500001, 0.4, 1.0, 3.0]


@pytest.mark.parametrize("Tr", [0.0, 1e-3, 0.1, 0.4, 2.0])
def test_confined_creep_matches_laplace_inversion(Tr):
    T = np.array(CONFINED_TIMES + ([Tr * (1 + 1e-3), Tr + 0.01, Tr + 0.26, Tr + 1.0] if Tr else []))
    z = [0.0, 0.3, 0.9, 1.0]
    got, _ = creep(T, Tr, z)
    ref = np.array(
        [[ramp_talbot(creep_u_bar, Ti, Tr)] + [ramp_talbot(creep_p_bar(zj), Ti, Tr) for zj in z] for Ti in T]
    )
    assert np.max(np.abs(got - ref)) < talbot_tolerance(Tr)


@pytest.mark.parametrize("Tr", [1e-3, 0.1, 0.4, 2.0])
def test_confined_relaxation_matches_laplace_inversion(Tr):
    T = np.array(CONFINED_TIMES + [Tr * (1 + 1e-3), Tr + 0.01, Tr + 0.26, Tr + 1.0])
    z = [0.0, 0.3, 0.9, 1.0]
    got, _ = relaxation(T, Tr, z)
    ref = np.array(
        [
            [ramp_talbot(relax_sigma_bar, Ti, Tr)] + [ramp_talbot(relax_p_bar(zj), Ti, Tr) for zj in z]
            for Ti in T
        ]
    )
    assert np.max(np.abs(got - ref)) < talbot_tolerance(Tr)


@pytest.mark.parametrize(
    ("response", "Tr"), [(creep, 0.0), (creep, 0.1), (creep, 0.5), (relaxation, 0.1), (relaxation, 0.5)]
)
def test_confined_short_and_long_time_forms_join_continuously(response, Tr):
    """The image (T < 1/4) and Fourier (T >= 1/4) forms are independent exact expansions.

    Switch points: the step response or the ramp integral at T = 1/4, the
    held-load formula at T - Tr = 1/4.
    """
    for T0 in (0.25, Tr + 0.25):
        vals, _ = response(T0 * np.array([1 - 1e-14, 1 + 1e-14]), Tr)
        assert np.max(np.abs(vals[1] - vals[0])) < 1e-12


def test_confined_creep_limits():
    _, s = creep([0.0, 1e-4, 1e-3], 0.0)
    p0 = s.p_MPa[0]
    assert s.u_top_mm[0] == 0.0
    np.testing.assert_allclose(p0[:-1], SIGMA0, rtol=1e-15)  # undrained: p = sigma0 ...
    assert p0[-1] == 0.0  # ... except on the drained top
    # small time: u_top = (sigma0 H/H_A) 2 sqrt(T/pi) up to terms ~ exp(-1/T)
    T = np.array([1e-4, 1e-3])
    np.testing.assert_allclose(s.u_top_mm[1:], SIGMA0 * H / HA * 2 * np.sqrt(T / np.pi), rtol=1e-13)
    np.testing.assert_allclose(s.p_bottom_MPa[1:], SIGMA0, rtol=1e-13)
    # drained equilibrium; slowest mode exp(-pi^2 T / 4)
    _, s = creep([60.0], 0.5)
    u_inf = an.confined_creep_equilibrium_u_top_mm(H, HA, SIGMA0)
    assert u_inf == pytest.approx(SIGMA0 * H / HA, rel=1e-15)
    assert s.u_top_mm[0] == pytest.approx(u_inf, rel=1e-14)
    assert np.max(np.abs(s.p_MPa)) < 1e-30
    np.testing.assert_allclose(s.sigma_top_MPa, SIGMA0)


def test_confined_relaxation_limits():
    Tr = 0.5
    _, s = relaxation([0.0, 1e-8, 1e-6, 40.0], Tr)
    assert s.sigma_top_MPa[0] == 0.0 and np.all(s.p_MPa[0] == 0.0)
    # early in the ramp: sigma = H_A eps0 (2/Tr) sqrt(T/pi) (half-space), carried by the fluid
    T = np.array([1e-8, 1e-6])
    np.testing.assert_allclose(s.sigma_top_MPa[1:3], HA * EPS0 * 2 / Tr * np.sqrt(T / np.pi), rtol=1e-12)
    np.testing.assert_allclose(s.p_bottom_MPa[1:3], s.sigma_top_MPa[1:3], rtol=1e-12)
    assert s.sigma_top_MPa[3] == pytest.approx(
        an.confined_relaxation_equilibrium_stress_MPa(HA, EPS0), rel=1e-14
    )
    assert np.max(np.abs(s.p_MPa[3])) < 1e-30
    np.testing.assert_allclose(s.u_top_mm, EPS0 * H * np.minimum(np.array(s.t_s) / (Tr * TC), 1.0))


def test_confined_near_step_ramp_tends_to_step():
    """(1/Tr) int_{T-Tr}^T S = S(T - Tr/2) + O(Tr^2 S''): the exact ramp formula against the step."""
    Tr = 2e-6
    T = np.array([2e-3, 0.02, 0.1])  # Tr/T >= 1e-5: exact ramp formula
    ramp, _ = creep(T, Tr)
    step, _ = creep(T - Tr / 2, 0.0)
    assert np.max(np.abs(ramp - step)) < 1e-8  # Tr^2 |S''|/24 < 1e-9 here
    assert np.max(np.abs(ramp - creep(T, 0.0)[0])) > 1e-7  # ... while the shift itself matters
    # below Tr = 1e-5 T the midpoint value is used: the two evaluations agree where they meet
    vals, _ = creep(Tr / 1e-5 * np.array([1 - 1e-14, 1 + 1e-14]), Tr)
    assert np.max(np.abs(vals[1] - vals[0])) < 1e-10


def test_confined_series_identities_used_in_closed_form():
    """Partial sums converge to the closed-form constants of the time-integrated series."""
    z = np.linspace(0.0, 1.0, 11)
    m = np.arange(200000)
    M = (2 * m + 1) * np.pi / 2
    np.testing.assert_allclose(np.sum(2 / M**4), 1 / 3, rtol=1e-14)
    creep_sum = np.sum(2 * (-1.0) ** m[:, None] * np.cos(np.outer(M, z)) / M[:, None] ** 3, axis=0)
    np.testing.assert_allclose(creep_sum, (1 - z**2) / 2, atol=1e-11)
    n = np.arange(1, 200001)
    relax_sum = np.sum(
        2 * (1 - (-1.0) ** n[:, None] * np.cos(np.outer(n * np.pi, z))) / (n[:, None] * np.pi) ** 2, axis=0
    )
    np.testing.assert_allclose(relax_sum, (1 - z**2) / 2, atol=1e-5)  # tail ~ 4/(pi^2 N)


# ----------------------------------------------------------------------------
# unconfined compression
# ----------------------------------------------------------------------------

A_MM, H_MM, E, K_U, EPS_U = 1.5, 1.2, 0.7, 1.5e-3, 0.08


def unconfined(T, Tr, nu, rho=(0.0, 0.5, 0.9, 1.0)):
    m = an.elastic_moduli(E, nu)
    tc = A_MM**2 / (m.HA_MPa * K_U)
    s = an.unconfined_relaxation(
        np.asarray(T) * tc,
        radius_mm=A_MM,
        height_mm=H_MM,
        E_MPa=E,
        nu=nu,
        k_mm4_Ns=K_U,
        strain=EPS_U,
        ramp_s=Tr * tc,
        r_mm=np.asarray(rho) * A_MM,
    )
    return np.column_stack([s.F_N / (np.pi * A_MM**2), s.ur_edge_mm / A_MM, s.p_MPa]) / EPS_U, s, m


@pytest.mark.parametrize("nu", [-0.5, 0.0, 0.3, 0.49])
@pytest.mark.parametrize("Tr", [0.0, 1e-3, 0.2])
def test_unconfined_matches_laplace_inversion(nu, Tr):
    rho = [0.0, 0.5, 0.95, 1.0]
    T = [1e-7, 1e-5, 1e-3, 0.05, 0.3, 1.0] + ([Tr * (1 + 1e-4), Tr + 1e-3, Tr + 0.1] if Tr else [])
    got, _, m = unconfined(T, Tr, nu, rho)
    fs = [unconfined_bar("F", m.HA_MPa, m.mu_MPa), unconfined_bar("u", m.HA_MPa, m.mu_MPa)] + [
        unconfined_bar("p", m.HA_MPa, m.mu_MPa, r) for r in rho
    ]
    ref = np.array([[ramp_talbot(f, Ti, Tr) for f in fs] for Ti in T])
    scale = np.array([3 * m.mu_MPa, 0.5] + [m.mu_MPa] * len(rho))  # instantaneous values
    assert np.max(np.abs(got - ref) / scale) < talbot_tolerance(Tr)


@pytest.mark.parametrize("Tr", [0.0, 0.1])
def test_unconfined_matches_method_of_lines(Tr):
    nu = 0.3
    rho = [0.0, 0.5, 1.0]
    T = np.array([0.01, 0.05, 0.1, 0.3, 1.0])
    got, _, m = unconfined(T, Tr, nu, rho)
    ref = richardson(mol_unconfined, T, Tr, m.HA_MPa, m.mu_MPa, rho)
    assert np.max(np.abs(got - ref) / m.mu_MPa) < 2e-9  # measured 1e-9


@pytest.mark.parametrize("nu", [-0.9, 0.0, 0.25, 0.499])
def test_unconfined_roots(nu):
    kappa = (1 - nu) / (1 - 2 * nu)
    alpha = an.unconfined_roots(nu, 400)
    # interlacing with the Bessel zeros: j1_{n-1} < alpha_n < j0_n
    assert np.all(alpha < special.jn_zeros(0, 400))
    assert np.all(alpha[1:] > special.jn_zeros(1, 399))
    resid = special.j1(alpha) - kappa * alpha * special.j0(alpha)
    slope = np.abs(kappa * (special.j0(alpha) - alpha * special.j1(alpha)) - special.jvp(1, alpha))
    assert np.max(np.abs(resid) / slope / alpha) < 1e-13  # relative root error

    # independent search: sign changes of J1 - kappa a J0 on a fine grid, then brentq
    def f(a):
        return special.j1(a) - kappa * a * special.j0(a)

    grid = np.linspace(1e-3, special.jn_zeros(0, 60)[-1], 20000)
    idx = np.flatnonzero(np.sign(f(grid[:-1])) != np.sign(f(grid[1:])))
    found = np.array([optimize.brentq(f, grid[i], grid[i + 1], xtol=1e-15) for i in idx])
    assert found.size == 60  # one root below each J0 zero
    np.testing.assert_allclose(alpha[:60], found, rtol=1e-13)
    assert an.unconfined_roots(nu, 1)[0] == alpha[0]


@pytest.mark.parametrize("nu", [-0.5, 0.0, 0.3, 0.45])
def test_unconfined_residue_coefficients_converge_to_laplace_limits(nu):
    """Partial sums of the residue coefficients against s -> 0 / s -> inf limits of the transforms."""
    m = an.elastic_moduli(E, nu)
    HA, mu = m.HA_MPa, m.mu_MPa
    alpha = an.unconfined_roots(nu, 16384)
    # coefficients in the form of Armstrong et al. (1984), eq. for the force
    c = m.E_MPa * (1 - nu) * (1 - 2 * nu) / (1 + nu) / ((1 - nu) ** 2 * alpha**2 - (1 - 2 * nu))
    partial = np.cumsum(c)
    target = 3 * mu - m.E_MPa  # F(0+) - F(inf)
    for N in (100, 1000, 16384):
        # c_n ~ C/alpha_n^2 with alpha_n ~ n pi, so the tail is c_N alpha_N/pi (1 - O(1/N))
        tail = target - partial[N - 1]
        assert 1 - 1 / N < tail / (c[N - 1] * alpha[N - 1] / np.pi) < 1
    # sum c_n/alpha_n^2 = G'(0) from the small-s expansion of the transform (numerically here)
    Gbar = lambda s: unconfined_bar("F", HA, mu)(s) * s  # noqa: E731
    ds = 1e-4
    slope = np.real(Gbar(np.array([ds + 0j]))[0] - Gbar(np.array([-ds + 0j]))[0]) / (2 * ds)
    np.testing.assert_allclose(np.sum(c / alpha**2), slope, rtol=1e-7)


def test_unconfined_limits():
    nu = 0.3
    vals, s, m = unconfined([0.0, 1e-8, 1e-7, 1e-6, 60.0], 0.0, nu, rho=[0.0, 0.7, 1.0])
    inst = an.unconfined_instantaneous(radius_mm=A_MM, E_MPa=E, nu=nu, strain=EPS_U)
    eq = an.unconfined_equilibrium(radius_mm=A_MM, E_MPa=E, nu=nu, strain=EPS_U)
    mu, HA = m.mu_MPa, m.HA_MPa
    # t = 0: undrained, isochoric solid: 3 mu (incompressible Young's modulus), u = eps a/2, p = mu eps
    assert inst.F_N == pytest.approx(3 * mu * EPS_U * np.pi * A_MM**2, rel=1e-15)
    assert s.F_N[0] == pytest.approx(inst.F_N, rel=1e-15)
    assert s.ur_edge_mm[0] == pytest.approx(EPS_U * A_MM / 2, rel=1e-15)
    np.testing.assert_allclose(s.p_MPa[0], [mu * EPS_U, mu * EPS_U, 0.0], rtol=1e-15)
    # t -> 0+: F/(pi a^2 eps) = 3 mu - (4 mu^2/(H_A sqrt(pi))) sqrt(tau) + O(tau) (large-s expansion)
    tau = np.array([1e-8, 1e-7, 1e-6])
    dev_F = (3 * mu - vals[1:4, 0]) / (4 * mu**2 / (HA * np.sqrt(np.pi)) * np.sqrt(tau)) - 1
    dev_u = (0.5 - vals[1:4, 1]) / (2 * mu / (HA * np.sqrt(np.pi)) * np.sqrt(tau)) - 1
    assert np.all(np.abs(dev_F) < np.sqrt(tau)) and np.all(np.abs(dev_u) < np.sqrt(tau))
    # interior (e = 0, p = -H_A e(a)): p/(mu eps) = 1 + (4 mu/(H_A sqrt(pi))) sqrt(tau) + O(tau)
    dev_p = (vals[1:4, 2:4] / mu - 1) / (4 * mu / (HA * np.sqrt(np.pi)) * np.sqrt(tau))[:, None] - 1
    assert np.all(np.abs(dev_p) < np.sqrt(tau)[:, None])
    np.testing.assert_allclose(s.p_MPa[1:4, 1], s.p_MPa[1:4, 0], rtol=1e-13)  # flat core
    # t -> inf: drained (E, nu)
    assert eq.F_N == pytest.approx(m.E_MPa * EPS_U * np.pi * A_MM**2, rel=1e-15)
    assert s.F_N[-1] == pytest.approx(eq.F_N, rel=1e-14)
    assert s.ur_edge_mm[-1] == pytest.approx(nu * EPS_U * A_MM, rel=1e-14)
    assert np.max(np.abs(s.p_MPa[-1])) < 1e-20
    np.testing.assert_allclose(s.u_top_mm, EPS_U * H_MM)
    np.testing.assert_allclose(s.p_center_MPa, s.p_MPa[:, 0])


def test_unconfined_below_the_root_cap():
    """tau < 1.5e-8 needs more than the 16384 roots used: documented accuracy there."""
    nu = 0.3
    rho = [0.0, 0.5, 0.99]
    for T, Tr in ((1e-12, 0.0), (3e-14, 1e-13), (1e-13, 1e-13), (3e-11, 1e-10)):
        got, _, m = unconfined([T], Tr, nu, rho)
        fs = [unconfined_bar("F", m.HA_MPa, m.mu_MPa), unconfined_bar("u", m.HA_MPa, m.mu_MPa)] + [
            unconfined_bar("p", m.HA_MPa, m.mu_MPa, r) for r in rho
        ]
        ref = np.array([ramp_talbot(f, T, Tr) for f in fs])
        err = np.abs(got[0] - ref) / (np.array([3 * m.mu_MPa, 0.5] + [m.mu_MPa] * 3) * _ramp(T, Tr))
        assert np.all(err[:2] < 2e-5)  # F and u_r(a)
        assert np.all(err[2:] < (1e-2 if Tr == 0.0 else 2e-5))  # p: slow alternating series


def test_unconfined_near_step_ramp_tends_to_step():
    T = np.array([1e-3, 0.05, 0.5])
    Tr = 1e-8
    step, _, _ = unconfined(T, 0.0, 0.2)
    ramp, _, _ = unconfined(T + Tr / 2, Tr, 0.2)
    assert np.max(np.abs(ramp - step)) < 1e-9


# ----------------------------------------------------------------------------
# API
# ----------------------------------------------------------------------------


def test_solution_containers():
    s = an.confined_creep(10.0, height_mm=1.0, HA_MPa=1.0, k_mm4_Ns=1e-3, stress_MPa=0.1)
    assert s.t_s.shape == s.u_top_mm.shape == s.p_bottom_MPa.shape == (1,)
    assert s.p_MPa is None and s.z_mm is None
    assert s.time_constant_s == an.confined_time_constant_s(1.0, 1.0, 1e-3) == pytest.approx(1e3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.u_top_mm = np.zeros(1)
    with pytest.raises(ValueError):
        s.u_top_mm[0] = 1.0  # arrays are read-only
    u = an.unconfined_relaxation(
        [0.0, 1.0, 2.0],
        radius_mm=1.0,
        height_mm=1.0,
        E_MPa=1.0,
        nu=0.3,
        k_mm4_Ns=1e-3,
        strain=0.1,
        r_mm=[0.0, 0.5],
    )
    assert u.p_MPa.shape == (3, 2) and u.F_N.shape == (3,)
    m = an.elastic_moduli(1.0, 0.3)
    assert u.time_constant_s == pytest.approx(1.0 / (m.HA_MPa * 1e-3))
    assert m.HA_MPa == pytest.approx(m.lambda_MPa + 2 * m.mu_MPa)
    assert m.E_MPa == pytest.approx(m.mu_MPa * (3 * m.lambda_MPa + 2 * m.mu_MPa) / (m.lambda_MPa + m.mu_MPa))


CONF = dict(height_mm=1.0, HA_MPa=1.0, k_mm4_Ns=1e-3)
UNC = dict(radius_mm=1.0, height_mm=1.0, E_MPa=1.0, nu=0.3, k_mm4_Ns=1e-3, strain=0.1)


@pytest.mark.parametrize(
    "call",
    [
        lambda: an.confined_creep([-1.0], **CONF, stress_MPa=0.1),
        lambda: an.confined_creep([np.nan], **CONF, stress_MPa=0.1),
        lambda: an.confined_creep([[1.0]], **CONF, stress_MPa=0.1),
        lambda: an.confined_creep([1.0], **{**CONF, "height_mm": 0.0}, stress_MPa=0.1),
        lambda: an.confined_creep([1.0], **{**CONF, "HA_MPa": -1.0}, stress_MPa=0.1),
        lambda: an.confined_creep([1.0], **{**CONF, "k_mm4_Ns": 0.0}, stress_MPa=0.1),
        lambda: an.confined_creep([1.0], **CONF, stress_MPa=0.1, ramp_s=-1.0),
        lambda: an.confined_creep([1.0], **CONF, stress_MPa=0.1, z_mm=[1.5]),
        lambda: an.confined_creep([1.0], **CONF, stress_MPa=np.inf),
        lambda: an.confined_relaxation([1.0], **CONF, strain=0.1, ramp_s=0.0),
        lambda: an.confined_relaxation([1.0], **CONF, strain=0.1, ramp_s=1.0, z_mm=[-0.1]),
        lambda: an.unconfined_relaxation([1.0], **{**UNC, "nu": 0.5}),
        lambda: an.unconfined_relaxation([1.0], **{**UNC, "nu": -1.0}),
        lambda: an.unconfined_relaxation([1.0], **{**UNC, "E_MPa": 0.0}),
        lambda: an.unconfined_relaxation([1.0], **{**UNC, "radius_mm": -1.0}),
        lambda: an.unconfined_relaxation([1.0], **{**UNC, "height_mm": 0.0}),
        lambda: an.unconfined_relaxation([1.0], **UNC, r_mm=[1.01]),
        lambda: an.unconfined_relaxation([-0.1], **UNC),
        lambda: an.unconfined_roots(0.3, 0),
    ],
)
def test_invalid_inputs_raise(call):
    with pytest.raises(ValueError):
        call()
