"""Accuracy on request: whole-history error estimates of a run's traces in space and time, and
the mesh level, steps and integrator that meet a tolerance at the least cost
(docs/theory/accuracy.md derives and motivates all of it).

The norm: per trace channel, ``max_t |y(t) - y*(t)| / max_t |y(t)|`` over the output times.
The family: members ``(integrator, level, r)``: mesh level (each halves the element size) and
time level (every step of a base schedule split into ``2 ** (r + log2 spl)``; r = 0 the scene's
default density, r + 1 halves every step).  The estimator: Richardson extrapolation from the
member one mesh level coarser on the same steps and the one with half the steps on the same mesh,
orders observed from a second coarser neighbour.  The planner: per-channel error models from the
estimates made so far; the member predicted to meet ``TARGET`` tol whose runs still to be made
cost least (a cost model from counts, so the choices are reproducible); delivery once a member's
own estimate is at most the tolerance; a refusal with what it would need when no member within
the limits can.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

TARGET = 0.6  # plans aim at this fraction of the tolerance (the estimate of the member decides)
ORDER_FLOOR = 0.5  # observed orders are kept at or above this fraction of the scheme's order
MAX_DOFS = 1_000_000  # memory: the factorisations of a larger mesh do not fit a workstation
MAX_STEPS = 1_000_000
MAX_RUNS = 40  # members made by one run to a tolerance
OTHER_PILOT = 3.0  # another integrator is tried when the plan costs more than this times its pilot
ROUND_OFF = 1e-13  # differences below this fraction of a channel's scale are round-off


class ToleranceUnreachable(ValueError):
    """The tolerance cannot be met within the limits; the message says what it would need."""


# ----------------------------------------------------------------------------- members and samples


@dataclass(frozen=True, order=True)
class Member:
    """One discretisation of the family: integrator name, mesh level, time level."""

    integrator: str
    level: int
    r: int

    def coarser(self, d_level: int = 0, d_r: int = 0) -> Member:
        return Member(self.integrator, self.level - d_level, self.r - d_r)

    def describe(self) -> dict:
        return {"integrator": self.integrator, "mesh_level": self.level, "time_level": self.r}


@dataclass(frozen=True)
class CostModel:
    """The predicted cost (seconds of process time on the reference 2-core machine) of a run from
    its counts: per run, per step, per solve and unknown, per factorisation and unknown^1.5 (sparse
    LU on 2-D meshes), per unknown (assembly).  Counts, not timings, so that the choices are
    reproducible; each scene kind declares its constants (fitted to its members' process times:
    ``vlab bench`` records the predicted and the measured cost of every run to a tolerance)."""

    run: float = 0.03
    step: float = 2e-5
    solve: float = 1e-7
    factorization: float = 2e-8
    dof: float = 1.5e-5

    def __call__(self, steps: float, solves: float, factorizations: float, n_dofs: float) -> float:
        return (
            self.run
            + steps * self.step
            + solves * self.solve * n_dofs
            + factorizations * self.factorization * n_dofs**1.5
            + self.dof * n_dofs
        )


@dataclass
class Sample:
    """A member's run: its trace channels at the output times, the counts of its effort and what
    the scene returned (``result``)."""

    member: Member
    channels: dict[str, np.ndarray]
    steps: int
    solves: int
    factorizations: int
    n_dofs: int
    wall_s: float
    result: Any = None

    def work_s(self, cost: CostModel) -> float:
        return cost(self.steps, self.solves, self.factorizations, self.n_dofs)


# ----------------------------------------------------------------------------- the estimator


def scales(channels: dict[str, np.ndarray]) -> dict[str, float]:
    """Each channel's scale: its largest magnitude over the history."""
    return {k: float(np.max(np.abs(v))) if v.size else 0.0 for k, v in channels.items()}


def observed_order(d_coarse: float, d_fine: float, order: float) -> float:
    """log2 of the ratio of successive differences, kept in [ORDER_FLOOR * order, order]; the
    scheme's order when the differences are round-off."""
    lo = ORDER_FLOOR * order
    if not (d_fine > 0 and d_coarse > 0):
        return order
    return float(min(order, max(lo, math.log2(d_coarse / d_fine))))


@dataclass
class Part:
    """One part (space or time) of a member's error estimate, per channel: the error estimate at
    every output time (absolute), its maximum relative to the scale, and the order used."""

    error: dict[str, np.ndarray]
    relative: dict[str, float]
    order: dict[str, float]
    observed: bool


def richardson_part(
    fine: Sample, coarse: Sample, coarser: Sample | None, order: float, scale: dict[str, float]
) -> Part:
    """-(fine - coarse) / (2^q - 1) per channel, q observed from ``coarser`` if given."""
    err, rel, used = {}, {}, {}
    for c, y in fine.channels.items():
        d = y - coarse.channels[c]
        s = scale[c]
        dmax = float(np.max(np.abs(d))) if d.size else 0.0
        q = order
        if coarser is not None:
            d2 = float(np.max(np.abs(coarse.channels[c] - coarser.channels[c])))
            if s > 0 and dmax > ROUND_OFF * s and d2 > ROUND_OFF * s:
                q = observed_order(d2, dmax, order)
        e = -d / (2.0**q - 1.0)
        err[c] = e
        rel[c] = float(np.max(np.abs(e))) / s if s > 0 else 0.0
        used[c] = q
    return Part(err, rel, used, coarser is not None)


@dataclass
class Estimate:
    """A member's error estimate: the space and time parts, their pointwise sum (the estimate of
    the error per channel) and the sum of their maxima (a bound, which decides delivery)."""

    member: Member
    space: Part
    time: Part
    scale: dict[str, float]

    @property
    def channels(self) -> list[str]:
        return [c for c, s in self.scale.items() if s > 0]

    @property
    def total(self) -> dict[str, float]:
        return {
            c: float(np.max(np.abs(self.space.error[c] + self.time.error[c]))) / self.scale[c]
            for c in self.channels
        }

    @property
    def bound(self) -> dict[str, float]:
        return {c: self.space.relative[c] + self.time.relative[c] for c in self.channels}

    @property
    def worst(self) -> float:
        return max(self.bound.values(), default=0.0)

    def record(self) -> dict:
        r = lambda d: {c: float(f"{d[c]:.4g}") for c in self.channels}  # noqa: E731
        return {
            "estimated_error": r(self.total),
            "estimated_bound": r(self.bound),
            "estimated_space": r(self.space.relative),
            "estimated_time": r(self.time.relative),
            "space_order": r(self.space.order),
            "time_order": r(self.time.order),
            "orders_observed": {"space": self.space.observed, "time": self.time.observed},
        }


# ----------------------------------------------------------------------------- the problem


@dataclass
class Family:
    """What the planner needs to know of a scene's family of discretisations.

    ``run(member)`` makes a member (a :class:`Sample`); ``base_steps`` the steps of each
    integrator's base schedule (time level ``r_min``: a member has ``base * 2^(r - r_min)``);
    ``integrators`` the candidates, the configured one first; ``orders`` the schemes' orders
    (``"space"`` and one per integrator); ``levels`` the mesh levels the scene can build (lowest,
    highest); ``growth`` the factor of unknowns per mesh level; ``pilot_level`` the mesh level of
    the first members; ``budget_s`` the largest predicted cost.
    """

    run: Callable[[Member], Sample]
    base_steps: dict[str, int]
    r_min: dict[str, int]
    integrators: Sequence[str]
    orders: dict[str, float]
    levels: tuple[int, int]
    growth: float
    pilot_level: int = 0  # the coarsest level whose estimate can be made: lowest + 1
    budget_s: float = 1800.0
    cost: CostModel = CostModel()
    samples: dict[Member, Sample] = field(default_factory=dict)

    def valid(self, m: Member) -> bool:
        return self.levels[0] <= m.level <= self.levels[1] and m.r >= self.r_min[m.integrator]

    def steps(self, m: Member) -> float:
        return self.base_steps[m.integrator] * 2.0 ** (m.r - self.r_min[m.integrator])


def certificate(fam: Family, m: Member) -> list[Member]:
    """The member and the neighbours its estimate needs, with the second coarser ones when the
    family has them (they give the observed orders); empty if it has no coarser neighbours."""
    need = [m, m.coarser(d_r=1), m.coarser(d_level=1)]
    if not all(fam.valid(x) for x in need):
        return []
    return need + [x for x in (m.coarser(d_r=2), m.coarser(d_level=2)) if fam.valid(x)]


class Estimates:
    """The space and time parts of every member whose neighbours have been made."""

    def __init__(self, fam: Family):
        self.fam = fam
        self.space: dict[Member, Part] = {}
        self.time: dict[Member, Part] = {}
        self.scale: dict[Member, dict[str, float]] = {}

    def update(self) -> None:
        """Add the parts the samples allow; a part made before its second coarser neighbour
        existed is remade with the observed orders."""
        s, fam = self.fam.samples, self.fam
        for m, fine in s.items():
            sc = self.scale.setdefault(m, scales(fine.channels))
            for parts, d, order in (
                (self.time, "d_r", fam.orders[m.integrator]),
                (self.space, "d_level", fam.orders["space"]),
            ):
                c1, c2 = m.coarser(**{d: 1}), m.coarser(**{d: 2})
                if c1 in s and (m not in parts or (not parts[m].observed and c2 in s)):
                    parts[m] = richardson_part(fine, s[c1], s.get(c2), order, sc)

    def of(self, m: Member) -> Estimate | None:
        if m in self.space and m in self.time and set(certificate(self.fam, m)) <= set(self.fam.samples):
            return Estimate(m, self.space[m], self.time[m], self.scale[m])
        return None

    def certified(self, tol: float) -> list[Estimate]:
        out = [self.of(m) for m in self.fam.samples]
        return [e for e in out if e is not None and e.worst <= tol]


# ----------------------------------------------------------------------------- the planner


@dataclass
class Models:
    """Per channel error models: the space part at the finest mesh made (then the most steps),
    the time part per integrator at its finest mesh (then the most steps)."""

    space: tuple[Member, Part] | None
    time: dict[str, tuple[Member, Part]]

    @classmethod
    def of(cls, est: Estimates) -> Models:
        key = lambda kv: (kv[0].level, kv[0].r)  # noqa: E731
        space = max(est.space.items(), key=key) if est.space else None
        time = {}
        for m, part in sorted(est.time.items(), key=key):
            time[m.integrator] = (m, part)
        return cls(space, time)

    def space_error(self, level: int) -> dict[str, float]:
        m, part = self.space
        return {c: v * 2.0 ** (-part.order[c] * (level - m.level)) for c, v in part.relative.items()}

    def time_error(self, integrator: str, r: int) -> dict[str, float]:
        m, part = self.time[integrator]
        return {c: v * 2.0 ** (-part.order[c] * (r - m.r)) for c, v in part.relative.items()}

    def predict(self, m: Member) -> float | None:
        """The predicted bound (worst channel) of a member."""
        if self.space is None or m.integrator not in self.time:
            return None
        es, et = self.space_error(m.level), self.time_error(m.integrator, m.r)
        return max((es[c] + et.get(c, 0.0) for c in es), default=0.0)


def predicted_work(fam: Family, m: Member) -> tuple[float, float]:
    """(cost proxy, unknowns) of a member: its own counts if made, else the nearest member's (same
    integrator preferred) scaled by the mesh growth, with the member's own number of steps."""
    if m in fam.samples:
        s = fam.samples[m]
        return s.work_s(fam.cost), s.n_dofs
    ref = min(
        fam.samples.values(),
        key=lambda s: (
            s.member.integrator != m.integrator,
            abs(s.member.level - m.level),
            abs(s.member.r - m.r),
        ),
    )
    n = ref.n_dofs * fam.growth ** (m.level - ref.member.level)
    steps = fam.steps(m)
    return fam.cost(steps, ref.solves / max(ref.steps, 1) * steps, ref.factorizations, n), n


@dataclass
class Plan:
    member: Member
    missing: list[Member]
    cost_s: float
    predicted: float


def _candidates(fam: Family, mdl: Models):
    """Per integrator and mesh level, the members in order of time level, while within the
    unknowns and steps limits: (rank of the integrator, member, its predicted bound)."""
    for rank, i in enumerate(fam.integrators):
        if i not in mdl.time:
            continue
        for level in range(fam.levels[0] + 1, fam.levels[1] + 1):
            for r in range(fam.r_min[i] + 1, fam.r_min[i] + 60):
                m = Member(i, level, r)
                if fam.steps(m) > MAX_STEPS or predicted_work(fam, m)[1] > MAX_DOFS:
                    break
                yield rank, m, mdl.predict(m)


def plan(fam: Family, mdl: Models, tol: float, failed: set[Member], spent_s: float) -> Plan | None:
    """The member predicted to meet TARGET * tol whose runs still to be made cost least (ties: the
    configured integrator, then the coarser mesh); None if none is within the limits."""
    best, done = None, set()
    for rank, m, pred in _candidates(fam, mdl):
        if (m.integrator, m.level) in done or m in failed or pred is None or pred > TARGET * tol:
            continue
        done.add((m.integrator, m.level))  # the first time level meeting the target is the cheapest
        missing = [x for x in certificate(fam, m) if x not in fam.samples]
        cost = sum(predicted_work(fam, x)[0] for x in missing)
        if spent_s + cost > fam.budget_s:
            continue
        key = (cost, rank, m.level)
        if best is None or key < best[0]:
            missing.sort(key=lambda x: predicted_work(fam, x)[0])
            best = (key, Plan(m, missing, cost, pred))
    return None if best is None else best[1]


def reachable(fam: Family, mdl: Models) -> float:
    """The smallest tolerance a member within the limits (budget included) is predicted to meet."""
    best = math.inf
    for _, m, pred in _candidates(fam, mdl):
        if pred is not None and predicted_work(fam, m)[0] <= fam.budget_s:
            best = min(best, pred / TARGET)
    return best


def needs(fam: Family, mdl: Models, tol: float) -> str:
    """What the tolerance would need per the models (half of the target for each part): the mesh
    level and unknowns, the steps, the predicted cost of the cheapest integrator."""
    if mdl.space is None or not mdl.time:
        return "finer meshes and steps than the pilot runs can predict"
    goal = 0.5 * TARGET * tol
    level = next((lv for lv in range(fam.levels[0], 80) if max(mdl.space_error(lv).values()) <= goal), 80)
    ref = max(fam.samples.values(), key=lambda s: (s.member.level, s.member.r))
    n = ref.n_dofs * fam.growth ** (level - ref.member.level)
    out = []
    for i in mdl.time:
        r = next(
            (rr for rr in range(fam.r_min[i], 400) if max(mdl.time_error(i, rr).values(), default=0) <= goal),
            400,
        )
        steps = fam.steps(Member(i, level, r))
        w = fam.cost(steps, steps * ref.solves / max(ref.steps, 1), ref.factorizations, n)
        out.append(
            (
                w,
                f"mesh level {level} (about {n:.1e} unknowns) and about {steps:.1e} {i} steps, "
                f"a predicted {w:.1e} s",
            )
        )
    return min(out)[1]


@dataclass
class Outcome:
    """The delivered member, its estimate, every member made (in order) and those whose estimate
    missed the tolerance."""

    member: Member
    estimate: Estimate
    made: list[Member]
    failed: list[Member]


def pilot(fam: Family, integrator: str) -> Member:
    """The first member of an integrator: the coarsest whose estimate can be made, with the time
    order observed (two coarser time levels)."""
    return Member(integrator, fam.pilot_level, fam.r_min[integrator] + 2)


def solve_to_tolerance(fam: Family, tol: float, key: str = "solver.tolerance") -> Outcome:
    """Make members until one is certified to meet ``tol`` (see the module docstring); raise
    :class:`ToleranceUnreachable` with what it would need when no member within the limits can.

    The configured integrator's pilot (its first member and neighbours) comes first; another
    integrator's pilot (its time part on the pilot mesh) is made when the configured one's plan
    would cost more than OTHER_PILOT times that pilot."""
    made: list[Member] = []
    est = Estimates(fam)
    failed: set[Member] = set()

    def make(m: Member) -> None:
        fam.samples[m] = fam.run(m)
        made.append(m)
        est.update()

    for m in sorted(certificate(fam, pilot(fam, fam.integrators[0])), key=lambda x: (x.level, x.r)):
        make(m)
    others = list(fam.integrators[1:])
    while len(made) < MAX_RUNS:
        for m in fam.samples:
            e = est.of(m)
            if e is not None and e.worst > tol:
                failed.add(m)
        done = est.certified(tol)
        if done:
            best = min(done, key=lambda e: (e.worst, -e.member.level))
            return Outcome(best.member, best, made, sorted(failed))
        mdl = Models.of(est)
        p = plan(fam, mdl, tol, failed, sum(fam.samples[m].work_s(fam.cost) for m in made))
        if others:
            o = pilot(fam, others[0])
            trio = [o.coarser(d_r=2), o.coarser(d_r=1), o]
            if p is None or p.cost_s > OTHER_PILOT * sum(predicted_work(fam, x)[0] for x in trio):
                others.pop(0)
                for m in trio:
                    make(m)
                continue
        if p is None:
            raise ToleranceUnreachable(_refusal(fam, mdl, tol, key))
        make(p.missing[0])
    raise ToleranceUnreachable(f"{key} = {tol:g}: no run met it within {MAX_RUNS} runs")


def _refusal(fam: Family, mdl: Models, tol: float, key: str) -> str:
    best = reachable(fam, mdl)
    reach = f"; the smallest tolerance within them is about {best:.1g}" if math.isfinite(best) else ""
    return (
        f"{tol:g} cannot be met within the limits (mesh level <= {fam.levels[1]}, <= {MAX_DOFS:.0e} "
        f"unknowns, <= {MAX_STEPS:.0e} steps, a predicted cost <= solver.budget_s = {fam.budget_s:g} s): "
        f"it would need {needs(fam, mdl, tol)}{reach}"
    )
