"""Unit tests of the solver's pieces: the factorisation cache, the bordered update, the output
interpolant and the adaptive step control's lattice and dead band."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from vlab.core.errors import SolverError
from vlab.solve.adaptive import AdaptiveStepping
from vlab.solve.bordered import BorderedUpdate, constrained_matrix
from vlab.solve.integrate import LinearProbe, LinearSensitivityProbe, _PointValues
from vlab.solve.linear import FactorCache, TermSum
from vlab.solve.stats import SolverStats
from vlab.solve.stepper import interpolant, interpolate, interpolation_weights


def _spd(n: int, seed: int = 0) -> sp.csc_array:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n))
    return sp.csc_array(a @ a.T + n * np.eye(n))


def test_factor_cache_factorises_a_key_once_and_drops_the_least_recently_used():
    stats = SolverStats()
    cache = FactorCache(stats, size=2)
    mats = {k: _spd(6, k) for k in range(3)}
    b = np.arange(6.0)
    for k in (0, 0, 1, 0, 2, 0, 1):  # 2 evicts 1 (0 was used after 1); 1 comes back
        x = cache.solve(k, lambda k=k: mats[k], b)
        assert np.allclose(mats[k] @ x, b, rtol=0, atol=1e-12)
    assert stats.factorizations == 4 and stats.solves == 7


def test_factor_cache_of_size_zero_refactorises_every_solve():
    stats = SolverStats()
    cache = FactorCache(stats, size=0)
    m = _spd(5)
    for _ in range(3):
        cache.solve("k", lambda: m, np.ones(5))
    assert stats.factorizations == 3


def test_a_singular_matrix_is_a_solver_error():
    cache = FactorCache(SolverStats())
    with pytest.raises(SolverError, match="singular"):
        cache.solve("k", lambda: sp.csc_array(np.array([[1.0, 1.0], [1.0, 1.0]])), np.ones(2))


def test_bordered_update_solves_the_bordered_system():
    n, k = 12, 3
    a = _spd(n, 4)
    rng = np.random.default_rng(5)
    border = rng.normal(size=(n, k))
    r, s = rng.normal(size=n), rng.normal(size=k)
    lu = FactorCache(SolverStats())
    upd = BorderedUpdate.prepare(lambda rhs: lu.solve("a", lambda: a, rhs), border)
    z, nu = upd.solve(lu.solve("a", lambda: a, r), s)
    full = np.block([[a.toarray(), border], [border.T, np.zeros((k, k))]])
    ref = np.linalg.solve(full, np.concatenate([r, s]))
    assert np.allclose(np.concatenate([z, nu]), ref, rtol=1e-10, atol=1e-12)


def test_a_degenerate_border_is_refused():
    a = _spd(8, 1)
    col = np.random.default_rng(2).normal(size=(8, 1))
    lu = FactorCache(SolverStats())
    assert BorderedUpdate.prepare(lambda rhs: lu.solve("a", lambda: a, rhs), np.hstack([col, col])) is None


def _same_arrays(a, b) -> None:
    assert a.shape == b.shape
    for name in ("indptr", "indices", "data"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_term_sum_equals_scipys_term_by_term_sum_bit_for_bit():
    """The pattern-aligned sum gives SciPy's arrays exactly: the same sums in the same order, the
    stored zeros dropped (the factorisation's ordering depends on the pattern)."""
    rng = np.random.default_rng(3)
    mats = [sp.random_array((40, 40), density=0.15, format="csc", rng=rng) for _ in range(3)]
    mats[0].data[::5] = 0.0  # stored zeros in the first term
    mats[2] = mats[2] - mats[1]  # with coefficients (1, 1) most of M_1 cancels exactly
    mats.append(sp.csc_array((rng.standard_normal(mats[2].nnz), mats[2].indices, mats[2].indptr)))
    total = TermSum(mats)  # the last term shares the third's pattern (as branch stiffnesses do)
    assert total([1.0, 1.0, 0.0]).nnz < total.indices.size  # the cancelled entries are not stored
    for coefs in ([0.3, 0.0, 0.0], [0.0, -1.7, 0.4], [0.5, 2.0, -1.0], [1.0, 1.0, 0.0], [0.0, 0.0, 2.5]):
        ref = mats[0].copy()
        for k, m in zip(coefs, mats[1:]):
            if k:
                ref = ref + k * m
        _same_arrays(total(coefs), ref.tocsc())
    ref = mats[0].copy()
    _same_arrays(total([0.0, 0.0, 0.0]), ref)  # nothing added: the first term as stored
    assert total([0.0, 0.0, 0.0]).nnz == mats[0].nnz


@pytest.mark.parametrize("m", [0, 1, 5])
def test_constrained_matrix_equals_the_block_matrix(m):
    rng = np.random.default_rng(m)
    a = sp.random_array((30, 30), density=0.2, format="csc", rng=rng)
    a.data[::4] = 0.0  # stored zeros are kept, as block_array keeps them
    C = sp.random_array((m, 31), density=0.3, format="csr", rng=rng)
    a_ext = sp.block_array([[a, None], [None, sp.csr_array((1, 1))]], format="csr")
    ref = sp.block_array([[a_ext, -C.T], [-C, None]], format="csc") if m else a_ext.tocsc()
    _same_arrays(constrained_matrix(a, C), ref)


def _quadratic_history(m: int | None = None):
    rng = np.random.default_rng(3)
    ts = [0.0, 0.4, 1.0, 1.7]
    shape = (50,) if m is None else (50, m)
    c = rng.normal(size=(3, *shape))
    return [(t, c[0] + c[1] * t + c[2] * t**2, c[0] - c[2] * t) for t in ts], c


@pytest.mark.parametrize("t", [-0.1, 0.0, 0.2, 0.4, 0.77, 1.3, 1.7, 2.5])
def test_the_interpolant_read_in_part_is_the_whole_interpolant_bit_for_bit(t):
    hist, _ = _quadratic_history(3)
    whole = np.asarray(interpolant(hist, t, 2))
    idx = np.array([3, 17, 4, 49])
    assert np.array_equal(interpolant(hist, t, 2)[idx, 1], whole[idx, 1])
    assert np.array_equal(interpolant(hist, t, 2).column(2)[idx], whole[idx, 2])
    assert np.array_equal(interpolant(hist, t, 2)[5:9], whole[5:9])
    lazy = interpolant(hist, t, 1)
    assert lazy.shape == (50, 3) and len(lazy) == 50 and lazy.size == 150


def test_the_interpolant_is_exact_for_a_quadratic_between_the_third_point_and_the_last():
    hist, c = _quadratic_history()
    for t in (0.55, 1.0, 1.2, 1.69):  # quadratic through the point at or after t and two before
        exact = c[0] + c[1] * t + c[2] * t**2
        assert np.allclose(np.asarray(interpolant(hist, t)), exact, rtol=0, atol=1e-12)
    t = 0.3  # on the first step: linear between the first two points (not exact for a quadratic)
    w = 0.3 / 0.4
    assert np.allclose(np.asarray(interpolant(hist, t)), (1 - w) * hist[0][1] + w * hist[1][1], atol=1e-14)
    assert np.asarray(interpolant(hist, 9.0)) is hist[-1][1]  # at or after the last point: the last
    copy = np.array(interpolant(hist, 9.0))  # a copy asked for is one: a field never aliases the history
    copy[0] += 1.0
    assert copy[0] != hist[-1][1][0]


@pytest.mark.parametrize("t", [0.0, 0.2, 0.77, 1.3, 1.7, 2.5])
def test_linear_probes_interpolated_are_the_probes_of_the_interpolated_state(t):
    """The driver interpolates a linear probe's values at the history points; the same
    interpolant applied in the other order, so equal to round-off, and each point is read once."""
    hist, _ = _quadratic_history(3)
    hist = [(tt, x, s) for tt, x, s in hist]
    rng = np.random.default_rng(5)
    idx = np.array([2, 9, 31])
    gauge = LinearProbe(idx, rng.normal(size=3), 1000.0)
    travel = LinearProbe(np.array([7]), np.ones(1), 1.0, -0.25)
    states = [(tt, x[:, 0], s) for tt, x, s in hist]  # a 1-d state per point
    values = _PointValues([gauge, travel], 1)
    values.keep(states)
    got = values.at(states, interpolation_weights(states, t))
    x = interpolate(states, t)
    assert np.allclose(got, [gauge(x), travel(x)], rtol=1e-14, atol=1e-14)
    assert len(values._cache) <= 3  # only the points of the interpolant, each once
    offsets = rng.normal(size=3)
    sens = LinearSensitivityProbe(idx, gauge.weights, 1000.0, offsets)
    got_s = _PointValues([sens], 2).at(hist, interpolation_weights(hist, t))[0]
    s = interpolate(hist, t, 2)
    want = [sens(x, s[:, j], t, j) for j in range(3)]
    assert np.allclose(got_s, want, rtol=1e-14, atol=1e-14)
    assert np.allclose(want, 1000.0 * gauge.weights @ s[idx] - offsets, rtol=1e-14)


def test_adaptive_steps_live_on_a_lattice_of_doublings():
    ctl = AdaptiveStepping(1e-3, dt_first=0.01, dt_max=1.0)
    for h in (0.01, 0.015, 0.0199, 0.02, 0.05, 0.3):
        lat = ctl._lattice(h)
        k = np.log2(lat / 0.01)
        assert abs(k - round(k)) < 1e-12 and lat <= h * (1 + 1e-12)
    assert ctl._lattice(10.0) == 1.0  # capped at dt_max
    with pytest.raises(ValueError, match="tolerance"):
        AdaptiveStepping(1.0, 0.01, 1.0)


def test_adaptive_error_estimate_is_exact_for_a_quadratic_history():
    """Milne's device: for a state linear in time a BDF2 step's extrapolation is exact, so the
    estimate vanishes; a kink gives C_ERROR[2] times the jump, relative to the scale."""
    ctl = AdaptiveStepping(1e-3, 0.1, 1.0)
    hist = [(t, np.array([2.0 * t, 3.0 * t])) for t in (0.0, 0.1, 0.2)]
    assert ctl._error(hist, np.array([0.6, 0.9]), 0.3, n_u=1, n=2, order=2) == pytest.approx(0.0, abs=1e-12)
    err = ctl._error(hist, np.array([0.6 + 0.01, 0.9]), 0.3, n_u=1, n=2, order=2)
    assert err == pytest.approx(2.0 / 11.0 * 0.01 / 0.61 / 1e-3, rel=1e-9)


def test_a_load_jump_after_the_start_is_undrained_and_the_step_before_sees_the_old_load():
    """Confined creep with a second stress jump (x1.5) at t = 100 s: just before it nothing has
    jumped; at the jump the pore pressure rises by the stress increment at once (undrained, an
    incompressible mixture: the displacement does not move), as at t = 0."""
    from conftest import VERIFICATION

    from vlab.physics.loads import PiecewiseLinear
    from vlab.physics.model import NodalLoad
    from vlab.scenes.verification import build_model, scene_from_config
    from vlab.solve.integrate import integrate
    from vlab.solve.integrators import INTEGRATORS
    from vlab.solve.schedules import build_schedule
    from vlab.workflows.runner import resolve

    cfg, src = resolve(VERIFICATION / "confined_creep.toml", [])
    sc = scene_from_config(cfg, src)
    model, probes = build_model(sc, 0)
    hist = PiecewiseLinear((0.0, 0.0, 100.0, 100.0, 4000.0), (0.0, 1.0, 1.0, 1.5, 1.5))
    model.bcs.loads[0] = NodalLoad(model.bcs.loads[0].vector, hist)
    sched = build_schedule(hist.breakpoints(), hist.jumps(), 4000.0, 1.0, 8)
    t_out = np.array([0.0, 100.0 - 1e-6, 100.0, 200.0])
    for ti in ("backward_euler", "bdf2"):
        v = integrate(model, sched, INTEGRATORS[ti], probes, t_out).values
        u, p = v["u_top_mm"], v["p_bottom_MPa"]
        stress = sc.target
        assert p[0] == pytest.approx(stress, rel=1e-3)  # the first jump: p = sigma at 0+
        assert u[2] == pytest.approx(u[1], rel=1e-6)  # no displacement in zero time
        assert p[2] - p[1] == pytest.approx(0.5 * stress, rel=1e-3)  # the increment, undrained
        assert p[1] < p[0]  # before the jump the first load had been draining for 100 s


def _rig_step_matrices(monkeypatch) -> list[tuple[FactorCache, sp.csc_array]]:
    """The matrices model B's contact solver factorises over its load (Taylor-Hood,
    viscoelastic; bordered by the sphere's and the adhesive base's gap rows, the drained
    pressures' rows and the travel w), with the cache that factorised each."""
    from vlab.scenes import indentation as rig
    from vlab.workflows.runner import resolve

    seen = []
    factor = FactorCache._factor

    def spy(self, key, mat, fallback):
        seen.append((self, mat.copy()))
        return factor(self, key, mat, fallback)

    monkeypatch.setattr(FactorCache, "_factor", spy)
    config = Path(__file__).resolve().parents[1] / "rig_configs" / "model_B.toml"
    cfg, source = resolve(config, ["load.t_end_s=1.8", "instruments.noise=false"])
    rig.simulate(rig.scene_from_config(cfg, source), contact_table=False)
    return seen


@pytest.mark.slow
def test_saddle_ordering_puts_every_weak_pivot_after_its_neighbours_and_halves_the_fill(monkeypatch):
    """The step matrices' own ordering (vlab.solve.ordering): each pressure after the
    displacements it couples to, each constraint after its rows, the travel last.  SuperLU then
    pivots on the diagonal: L + U hold far fewer entries than under its own minimum degree
    (about half, on model B), and the solution is the same to round-off."""
    import scipy.sparse.linalg as spla

    from vlab.solve.linear import LU_OPTIONS, LU_ORDERED

    seen = _rig_step_matrices(monkeypatch)
    transient = [(cache, mat) for cache, mat in seen if mat.shape[0] > cache.ordering.n + 1]
    assert len(transient) >= 3
    for cache, mat in transient[1:3]:  # the first steps' matrices, after the drained preload's
        n = cache.ordering.n
        perm = cache.ordering.permutation(mat)
        assert np.array_equal(np.sort(perm), np.arange(mat.shape[0]))
        where = np.empty_like(perm)
        where[perm] = np.arange(perm.size)
        late = np.r_[cache.ordering.late, np.ones(mat.shape[0] - n, dtype=bool)]
        assert late[:n].sum() > 0  # the pressures the step couples to the displacements
        coo = sp.coo_array(mat)
        pair = late[coo.row] & ~late[coo.col]
        assert np.all(where[coo.row[pair]] > where[coo.col[pair]])  # after every sound neighbour
        border = (coo.row > n) & (coo.col < n)  # a constraint after every dof of its row
        assert np.all(where[coo.row[border]] > where[coo.col[border]])
        assert where[n] == perm.size - 1  # w enters only the constraint rows

        own = spla.splu(mat, **LU_OPTIONS)
        ordered = spla.splu(mat[perm][:, perm], **LU_ORDERED)
        assert ordered.L.nnz + ordered.U.nnz < 0.75 * (own.L.nnz + own.U.nnz)
        b = np.random.default_rng(0).normal(size=mat.shape[0])
        x_own = own.solve(b)
        x = np.empty_like(b)
        x[perm] = ordered.solve(b[perm])
        assert np.linalg.norm(mat @ x - b) <= 1e-12 * np.linalg.norm(b)
        assert np.max(np.abs(x - x_own)) <= 1e-10 * np.max(np.abs(x_own))


def test_factor_cache_solves_in_its_ordering_and_unpermutes():
    """A cache with an ordering returns mat^-1 b in the caller's numbering (one and two columns)."""
    from vlab.solve.ordering import SaddleOrdering

    a = _spd(9, 3)
    late = np.zeros(9, dtype=bool)
    late[[1, 4]] = True
    cache = FactorCache(SolverStats(), ordering=SaddleOrdering(a, late))
    b = np.arange(18.0).reshape(9, 2)
    assert np.allclose(a @ cache.solve("k", lambda: a, b), b, rtol=0, atol=1e-10)
    assert np.allclose(a @ cache.solve("k", lambda: a, b[:, 0]), b[:, 0], rtol=0, atol=1e-10)


def test_summing_matrix_sums_duplicates_in_place_and_keeps_its_transpose():
    """Entries with duplicates sum onto a fixed pattern (negative rows or columns dropped); a
    refill overwrites the same matrix; its transpose follows, and a product of the transpose with
    zeros on unselected rows equals, bit for bit, the product of the row selection's transpose."""
    from vlab.solve.summing import SummingMatrix

    rows = np.array([0, 2, 0, 1, -1, 2, 2])
    cols = np.array([1, 0, 1, 3, 2, -1, 3])
    m = SummingMatrix(rows, cols, 3, 4, transpose=True)
    rng = np.random.default_rng(12)
    for _ in range(2):
        vals = rng.standard_normal(rows.size)
        dense = np.zeros((3, 4))
        for r, c, v in zip(rows, cols, vals):
            if r >= 0 and c >= 0:
                dense[r, c] += v
        mat = m.set(vals)
        assert mat is m.mat  # the same object, refilled
        np.testing.assert_allclose(mat.toarray(), dense, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(m.t.toarray(), mat.toarray().T)
        act = np.array([0, 2])
        lam = rng.standard_normal((2, 2))
        full = np.zeros((3, 2))
        full[act] = lam
        np.testing.assert_array_equal(m.t @ full, mat[act].T.tocsr() @ lam)
        x = rng.standard_normal((4, 2))
        np.testing.assert_array_equal((mat @ x)[act], mat[act] @ x)


def _g_traces(monkeypatch, before_step=None) -> tuple[np.ndarray, int]:
    """G's traces over its load (two sphere contacts: the disc's and the meniscus') and the
    contact solver's corrections computed, with ``before_step(solver)`` run before every step
    (the solver's methods patched for this run only)."""
    with monkeypatch.context() as mp:
        return _g_run(mp, before_step)


def _g_run(mp, before_step) -> tuple[np.ndarray, int]:
    from vlab.contact.solver import ContactStepSolver
    from vlab.scenes import indentation as rig
    from vlab.workflows.runner import resolve

    solve, correction, calls = ContactStepSolver.solve, ContactStepSolver._correction, [0]

    def counted(self, *args):
        calls[0] += 1
        return correction(self, *args)

    def step(self, *args, **kwargs):
        if before_step is not None:
            before_step(self)
        return solve(self, *args, **kwargs)

    mp.setattr(ContactStepSolver, "_correction", counted)
    mp.setattr(ContactStepSolver, "solve", step)
    config = Path(__file__).resolve().parents[1] / "rig_configs" / "model_G.toml"
    cfg, source = resolve(config, ["load.t_end_s=2.5", "instruments.noise=false"])
    tr = rig.simulate(rig.scene_from_config(cfg, source), contact_table=False).table()
    return np.column_stack([np.asarray(tr[c]) for c in tr.columns]), calls[0]


@pytest.mark.slow
def test_a_contact_step_starts_from_the_last_ones_end_bit_for_bit(monkeypatch):
    """A step that starts where the last one ended reuses its chord correction and gaps: the
    traces equal, bit for bit, those of a run that recomputes them every step, and of a run that
    restores a snapshot before every step (a retried step starts from a copy, so it recomputes);
    fewer corrections are computed than without the reuse, and no fewer after a restore."""

    def forget(solver):
        solver._end = None

    def restore(solver):
        solver.restore(solver.snapshot())

    reused, n_reused = _g_traces(monkeypatch)
    recomputed, n_recomputed = _g_traces(monkeypatch, forget)
    restored, n_restored = _g_traces(monkeypatch, restore)
    np.testing.assert_array_equal(reused, recomputed)
    np.testing.assert_array_equal(reused, restored)
    assert n_reused < n_recomputed == n_restored  # a restored state is never taken for the cached one


@pytest.mark.parametrize("refine", [0, 1, 3])
@pytest.mark.parametrize("explicit", [False, True])
def test_count_steps_is_the_number_of_steps_make_schedule_makes(refine, explicit):
    """The budget check counts the steps without making them (an estimate built 5e7 steps in 28 s
    before refusing the run); the count must be the schedule's own, refined or explicit."""
    from vlab.physics.loads import PiecewiseLinear
    from vlab.solve.schedules import count_steps, make_schedule

    hist = PiecewiseLinear((0.0, 0.0, 100.0, 100.0, 250.0, 4000.0), (0.0, 1.0, 1.0, 1.5, 2.0, 2.0))
    cfg = {"time_refine": refine, "time_integration": "bdf2", "steps_per_level": 4, "dt_max_rel": 0.05}
    if explicit:
        cfg["step_times_s"] = [50.0, 100.0, 150.0, 1000.0, 4000.0]
    forced = [10.0, 333.0]
    made = make_schedule([hist], 4000.0, 900.0, cfg, 1e-3, forced=forced)
    assert count_steps([hist], 4000.0, 900.0, cfg, 1e-3, forced=forced) == made.n_steps
    if not explicit:  # the refined schedule: each step of the unrefined one split in 2^refine
        base = make_schedule([hist], 4000.0, 900.0, {**cfg, "time_refine": 0}, 1e-3, forced=forced)
        assert made.n_steps == base.n_steps * 2**refine > 2**refine
