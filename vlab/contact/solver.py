"""A step solver for bodies in contact with a force-driven rigid indenter.

The unknowns of a step are the free degrees of freedom, the indenter travel ``w`` and one multiplier
per active constraint.  A primal-dual active-set iteration, with a chord iteration for the sphere's
curvature, finds the active set; each new set is solved by a bordered update of a factorised base
system instead of a new factorisation.  Unconverged steps raise
:class:`~vlab.core.errors.StepFailure`, which the time integrator answers by halving the step.
Saddle-point system, active-set and cycle-hold rules, bordered update: docs/theory/contact.md.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from vlab.contact.sensitivity import ContactSensitivities
from vlab.contact.surfaces import ContactState, InterfaceSet, SphereContact
from vlab.core.errors import SolverError, StepFailure
from vlab.physics.model import BiphasicModel
from vlab.solve.bordered import BorderedUpdate, constrained_matrix
from vlab.solve.linear import FactorCache, LinearSystem, SolverSettings
from vlab.solve.ordering import SaddleOrdering
from vlab.solve.stats import SolverStats

MAX_ITERATIONS = 60
GAP_TOL_MM = 1e-9  # mean gap over a node's hat, for a closed contact
FORCE_TOL = 1e-7  # force residual of the chord iteration, relative to the indenter force
# An active-set cycle (a node closing with penetration, then releasing with tension, ...) is
# broken by holding the cycling nodes closed; the step is accepted only if their tension stays
# below this fraction of the indenter force (far below the discretisation error, ~1e-3).
HELD_TENSION_TOL = 1e-4

ConstraintId = tuple  # ("c", contact, node) | ("d", p_dof) | ("t", p_upper, p_lower)


@dataclass
class _Base:
    """A factorised system: the step matrix with one set of constraint rows."""

    key: tuple
    ids: list
    index: dict = field(default_factory=dict)
    bordered: dict = field(default_factory=dict)  # (removed, added) -> BorderedUpdate

    def __post_init__(self) -> None:
        self.index = {cid: i for i, cid in enumerate(self.ids)}


class ContactStepSolver(ContactSensitivities):
    """Steps (transient) or equilibria (drained) of a model in contact with a rigid indenter."""

    def __init__(
        self,
        model: BiphasicModel,
        stats: SolverStats,
        interfaces: InterfaceSet,
        indenter_force: Callable[[float], float],
        drained: bool = False,
        state: ContactState | None = None,
        settings: SolverSettings | None = None,
    ):
        self.model = model
        self.settings = settings or SolverSettings()
        self.stats = stats
        self.interfaces = interfaces
        self.indenter_force = indenter_force
        self.drained = drained
        n = model.dofs.n
        if drained:
            self.free, self.fixed = model.u_free, model.u_fixed
            K = model.K
            self._a0 = K[self.free][:, self.free].tocsc()
            self._a0_fc = K[self.free][:, self.fixed].tocsr()
            self.cache = FactorCache(stats, self.settings.factor_cache, SaddleOrdering(self._a0))
        else:
            self._linear = LinearSystem(model, stats, settings=self.settings)
            self.free, self.fixed = self._linear.free, self._linear.fixed
            self.cache = self._linear.cache  # its factorisations (in its order) serve the bordered systems
        self.n_y = self.free.size + 1  # free dofs and w
        self.pos = np.full(n + 1, -1, dtype=int)  # global dof (or n for w) -> unknown index
        self.pos[self.free] = np.arange(self.free.size)
        self.pos[n] = self.free.size
        col = np.arange(2 * model.mesh.n_nodes + 1)
        self._u_pos = self.pos[np.where(col == model.dofs.n_u, n, col)]  # (u-dofs, w) -> unknowns
        self._u_kept = np.nonzero(self._u_pos >= 0)[0]
        self._mapped = {c.name: self._rows(c.G0) for c in interfaces.all()}
        self._row_cache: dict[ConstraintId, sp.csr_array] = {}
        self._init_sensitivities()
        self._bases: dict[tuple, _Base] = {}
        self.state = state or interfaces.initial_state(model.mesh)
        self.w = 0.0
        self._x_last: np.ndarray | None = None
        self._end: tuple | None = None  # (x, w, state, correction, raw gaps) at the last step's end
        stats.n_dofs = int(self.n_y)

    def snapshot(self):
        """The contact state, so that a rejected step can be retried from it."""
        x_last = None if self._x_last is None else self._x_last.copy()
        return (self.state.copy(), self.w, x_last, list(self._sens_history))

    def restore(self, snap) -> None:
        self.state, self.w, self._x_last = snap[0].copy(), snap[1], snap[2]
        self._sens_history = list(snap[3])

    def start_from(self, x: np.ndarray, w: float | None = None) -> None:
        """Start the first step from the model state ``x`` (and indenter travel ``w``), e.g. the
        preloaded equilibrium."""
        self._x_last = np.array(x, float)
        if w is not None:
            self.w = float(w)

    # ------------------------------------------------------------------ layout of the extra state
    def extra(self) -> np.ndarray:
        """[w, lambda of every contact surface] appended to the model state."""
        return np.concatenate([[self.w]] + [self.state.lam[c.name] for c in self.interfaces.all()])

    def extra_slices(self) -> dict[str, slice]:
        n = self.model.dofs.n
        out = {"w": slice(n, n + 1)}
        k = n + 1
        for c in self.interfaces.all():
            out[c.name] = slice(k, k + c.n)
            k += c.n
        return out

    # ------------------------------------------------------------------ constraints
    def _rows(self, mat: sp.csr_array) -> sp.csr_array:
        """Map a constraint matrix over (u-dofs, w) columns to the unknowns."""
        coo = mat.tocoo()
        p = self._u_pos[coo.col]
        keep = p >= 0
        return sp.csr_array((coo.data[keep], (coo.row[keep], p[keep])), shape=(mat.shape[0], self.n_y))

    def _ids(self, state: ContactState, fluid: bool) -> list[ConstraintId]:
        """The constraints of an active set: contact nodes, then drainage, then ties."""
        ids: list[ConstraintId] = []
        for c in self.interfaces.all():
            ids += [("c", c.name, int(i)) for i in np.nonzero(state.active[c.name])[0]]
        if not fluid:
            return ids
        drained = {d.p_dof for d in self.interfaces.drainage if not state.active[d.contact][d.index]}
        ties = []
        for t in self.interfaces.ties:
            if not state.active[t.contact][t.index]:
                continue
            up_fixed = self.pos[t.p_upper] < 0 or t.p_upper in drained
            low_fixed = self.pos[t.p_lower] < 0 or t.p_lower in drained
            if up_fixed and not low_fixed:
                drained.add(t.p_lower)  # continuity with a drained face drains the other
            elif low_fixed and not up_fixed:
                drained.add(t.p_upper)
            elif not (up_fixed or low_fixed):
                ties.append(("t", t.p_upper, t.p_lower))
        ids += [("d", p) for p in sorted(drained) if self.pos[p] >= 0]
        return ids + ties

    def _row(self, cid: ConstraintId) -> sp.csr_array:
        if cid not in self._row_cache:
            if cid[0] == "c":
                row = self._mapped[cid[1]][[cid[2]]]
            else:
                terms = [(cid[1], 1.0)] if cid[0] == "d" else [(cid[1], 1.0), (cid[2], -1.0)]
                cols = [self.pos[d] for d, _ in terms]
                row = sp.csr_array(([v for _, v in terms], ([0] * len(terms), cols)), shape=(1, self.n_y))
            self._row_cache[cid] = row
        return self._row_cache[cid]

    def _stack(self, ids: list[ConstraintId]) -> sp.csr_array:
        """The rows of ``ids`` stacked: ``sp.vstack`` of the rows (their arrays concatenated), which
        cost 2 ms per factorisation through SciPy's generic stacking, 0.2 ms here."""
        if not ids:
            return sp.csr_array((0, self.n_y))
        rows = [self._row(cid) for cid in ids]
        counts = np.fromiter((r.indices.size for r in rows), dtype=np.int64, count=len(rows))
        small = max(int(counts.sum()), self.n_y) < np.iinfo(np.int32).max
        idx = np.int32 if small and all(r.indices.dtype == np.int32 for r in rows) else np.int64  # vstack's
        indptr = np.zeros(len(rows) + 1, dtype=idx)
        np.cumsum(counts, out=indptr[1:])
        indices = np.concatenate([r.indices for r in rows]).astype(idx, copy=False)
        data = np.concatenate([r.data for r in rows])
        return sp.csr_array((data, indices, indptr), shape=(len(ids), self.n_y))

    # ------------------------------------------------------------------ linear algebra
    def _matrix(self, c: float, dt: float | None, C: sp.csr_array) -> sp.csc_array:
        a = self._a0 if self.drained else self._linear.matrix(c, dt)
        return constrained_matrix(a, C)

    def _solve_set(
        self,
        c: float,
        dt: float | None,
        fluid: bool,
        ids: list[ConstraintId],
        y_rhs: np.ndarray,
        d: dict[ConstraintId, float],
    ) -> tuple[np.ndarray, dict[ConstraintId, float]]:
        """Solve the saddle system for the constraint set ``ids`` with offsets d (C y = d); with a
        (n_y, m) right-hand side the offsets are (m,) arrays and so are the multipliers."""
        bkey = (("drained",) if self.drained else self._linear.key(c, dt), fluid)
        base = self._bases.get(bkey)
        in_s = set(ids)
        if base is not None:
            removed = tuple(cid for cid in base.ids if cid not in in_s)
            added = tuple(cid for cid in ids if cid not in base.index)
            if len(removed) + len(added) > self.settings.max_border:
                base = None
        if base is None:
            base = _Base((bkey, len(self._bases), time.perf_counter()), list(ids))
            self._bases[bkey] = base
            removed, added = (), ()
        factor_key = base.key

        def build():
            return self._matrix(c, dt, self._stack(base.ids))

        cols_shape = y_rhs.shape[1:]
        rows = np.zeros((len(base.ids), *cols_shape))
        for cid, v in d.items():  # C y = d: the base's rows of this set carry -d (others 0)
            if cid in in_s and cid in base.index:
                rows[base.index[cid]] = -v
        r = np.concatenate([y_rhs, rows])
        if not removed and not added:
            z = self.cache.solve(factor_key, build, r)
            nu = np.zeros(0)
        else:
            bk = (removed, added)
            if bk not in base.bordered:
                n0 = self.n_y + len(base.ids)
                cols = []
                for cid in added:
                    col = np.zeros(n0)
                    col[: self.n_y] = -self._row(cid).toarray().ravel()
                    cols.append(col)
                for cid in removed:
                    col = np.zeros(n0)
                    col[self.n_y + base.index[cid]] = 1.0
                    cols.append(col)
                upd = BorderedUpdate.prepare(
                    lambda rhs: self.cache.solve(factor_key, build, rhs), np.column_stack(cols)
                )
                if upd is None:  # the bordered system is degenerate: factorise this set directly
                    del self._bases[bkey]
                    return self._solve_set(c, dt, fluid, ids, y_rhs, d)
                base.bordered[bk] = upd
            z_r = self.cache.solve(factor_key, build, r)
            s = np.zeros((len(added) + len(removed), *cols_shape))
            for k, cid in enumerate(added):
                s[k] = -d.get(cid, 0.0)
            z, nu = base.bordered[bk].solve(z_r, s)
        mult = {cid: z[self.n_y + base.index[cid]] for cid in ids if cid in base.index}
        for k, cid in enumerate(added):
            mult[cid] = nu[k]
        return z[: self.n_y], mult

    # ------------------------------------------------------------------ the step
    def solve(
        self, c: float, b_full: np.ndarray, t: float, dt: float | None = None, undrained: bool = False
    ) -> np.ndarray:
        """Solve the step ending at t; returns [model state, w, contact pressures]."""
        if undrained:
            raise SolverError(
                "a load jump on a contact problem is not supported; use a ramp "
                "(the rig's loads are continuous)"
            )
        t_start = time.perf_counter()
        m = self.model
        nu = m.dofs.n_u
        x = m.dirichlet_values(t)
        xc = x[self.fixed]
        if self.drained:
            rhs0 = b_full[self.free] - (self._a0_fc @ xc if xc.any() else 0.0)
        else:
            rhs0 = self._linear.rhs(c, b_full, xc, dt)
        rhs0 = np.concatenate([rhs0, [self.indenter_force(t)]])
        fluid = not self.drained
        state = self.state.copy()
        x_k = (self._x_last if self._x_last is not None else x).copy()
        x_k[self.fixed] = xc
        w = self.w
        force_scale = max(abs(self.indenter_force(t)), 1e-12)
        end = self._end  # the last step's end: its correction and gaps, if this step starts there
        same = end is not None and end[0] is self._x_last and end[2] is self.state and end[1] == self.w
        if same and np.array_equal(x_k, end[0]):
            corr, raw_gaps = end[3], end[4]
        else:
            corr, raw_gaps = self._correction(x_k, w, state), {}
        contacts = self.interfaces.all()
        held = {cc.name: np.zeros(cc.n, dtype=bool) for cc in contacts}
        visited = {state.signature()}
        for _ in range(MAX_ITERATIONS):
            ids = self._ids(state, fluid)
            u_k = x_k[:nu].reshape(-1, 2)
            y_k = np.concatenate([x_k[self.free], [w]])
            d: dict[ConstraintId, float] = {}
            for cobj in contacts:
                act = np.nonzero(state.active[cobj.name])[0]
                if not act.size:
                    continue
                if isinstance(cobj, SphereContact):  # linearised exact gap, reference gradient (all rows)
                    g_k = raw_gaps[cobj.name] if cobj.name in raw_gaps else cobj.gaps(u_k, w)
                    dv = (self._mapped[cobj.name] @ y_k)[act] - g_k[act]
                else:  # linear: G0 y + (prescribed part) = 0
                    dv = -self._fixed_part(cobj.G0, x)[act]
                d.update({("c", cobj.name, int(i)): float(v) for i, v in zip(act, dv)})
            self.stats.contact_s += time.perf_counter() - t_start
            try:
                y, mult = self._solve_set(c, dt, fluid, ids, rhs0 + corr, d)
            except SolverError as exc:
                raise StepFailure(f"at t = {t:.6g} s: {exc}") from None
            t_start = time.perf_counter()
            self.stats.newton_iterations += 1
            x_new = x.copy()
            x_new[self.free] = y[:-1]
            w_new = float(y[-1])
            u_new = x_new[:nu].reshape(-1, 2)
            new_state = ContactState({cc.name: np.zeros(cc.n) for cc in contacts}, {})
            for cid, v in mult.items():
                if cid[0] == "c":
                    new_state.lam[cid[1]][cid[2]] = v
            changed, gaps_closed = False, True
            gaps = {}
            raw_gaps = {cc.name: cc.gaps(u_new, w_new) for cc in contacts}  # the next pass's start
            for cc in contacts:
                gap = gaps[cc.name] = raw_gaps[cc.name] / cc.w  # mean gap over each hat (mm)
                act = state.active[cc.name]
                lam = new_state.lam[cc.name]
                # a node lets go when it pulls: below zero, or below an adhesive surface's strength
                release = act & (lam < -getattr(cc, "tension_limit", 0.0)) & ~held[cc.name]
                close = ~act & (gap < -GAP_TOL_MM)
                new_state.active[cc.name] = (act & ~release) | close
            if new_state.signature() in visited - {state.signature()}:
                for cc in contacts:  # a cycle: hold the nodes that keep switching closed
                    held[cc.name] |= new_state.active[cc.name] != state.active[cc.name]
                    new_state.active[cc.name] |= held[cc.name]
            visited.add(new_state.signature())
            for cc in contacts:
                act, new_act = state.active[cc.name], new_state.active[cc.name]
                changed |= bool(np.any(new_act != act))
                gaps_closed &= not np.any(np.abs(gaps[cc.name][act & new_act]) > GAP_TOL_MM)
                new_state.lam[cc.name][~new_act] = 0.0
            corr_new = self._correction(x_new, w_new, new_state)
            force_residual = np.abs(corr_new - corr).max() / force_scale
            x_k, w, state, corr = x_new, w_new, new_state, corr_new
            if not changed and gaps_closed and force_residual <= FORCE_TOL:
                break
        else:
            self.stats.contact_s += time.perf_counter() - t_start
            raise StepFailure(f"contact did not converge in {MAX_ITERATIONS} iterations at t = {t:.6g} s")
        if not np.all(np.isfinite(x_k)):
            raise StepFailure(f"non-finite solution at t = {t:.6g} s")
        if any(h.any() for h in held.values()):
            limit = {cc.name: getattr(cc, "tension_limit", 0.0) for cc in contacts}  # an adhesive's pull
            tension = (
                max(
                    float(np.max(-state.lam[name][h] - limit[name], initial=0.0))
                    for name, h in held.items()
                    if h.any()
                )
                / force_scale
            )
            if tension > HELD_TENSION_TOL:
                self.stats.contact_s += time.perf_counter() - t_start
                raise StepFailure(
                    f"contact active set cycles at t = {t:.6g} s: holding the cycling "
                    f"nodes closed leaves a tension of {tension:.1e} of the load "
                    f"(allowed {HELD_TENSION_TOL:g})"
                )
            self.stats.contact_cycles_held += 1
            self.stats.held_tension_rel = max(self.stats.held_tension_rel, tension)
        self.state, self.w, self._x_last = state, w, x_k
        self._end = (x_k, w, state, corr, raw_gaps)
        self.stats.contact_s += time.perf_counter() - t_start
        return np.concatenate([x_k, self.extra()])

    def _correction(self, x: np.ndarray, w: float, state: ContactState) -> np.ndarray:
        """(G(x) - G0)^T lambda over the unknowns: the chord iteration's force-direction term."""
        nu = self.model.dofs.n_u
        u = x[:nu].reshape(-1, 2)
        f = np.zeros(2 * self.model.mesh.n_nodes + 1)
        for c in self.interfaces.spheres:
            lam = state.lam[c.name]
            if lam.any():
                f += c.force(u, w, lam) - c.force(u, w, lam, reference=True)
        out = np.zeros(self.n_y)
        out[self._u_pos[self._u_kept]] = f[self._u_kept]  # one unknown per kept coordinate
        return out

    def _fixed_part(self, G: sp.csr_array, x: np.ndarray) -> np.ndarray:
        """Constraint contribution of the prescribed dofs (G's columns at fixed dofs)."""
        nu = self.model.dofs.n_u
        fixed_u = self.fixed[self.fixed < nu]
        if fixed_u.size == 0 or not x[fixed_u].any():
            return np.zeros(G.shape[0])
        return G[:, fixed_u] @ x[fixed_u]
