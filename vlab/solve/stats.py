"""The solver's counters and timers, recorded in every run's ``run.json``."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field


@dataclass
class SolverStats:
    """Effort of a run: ``steps`` (accepted, including cut-back substeps), ``newton_iterations``
    (Newton or contact iterations), ``factorizations`` and ``solves`` (sparse LU), ``cutbacks``
    and ``rejected_steps`` (error control), the wall time split into ``assembly_s``,
    ``factorization_s``, ``solve_s``, ``contact_s`` and ``wall_s`` in all, ``n_dofs`` (unknowns of a
    step), the contact cycles held closed and their largest tension, and free-text ``notes``."""

    steps: int = 0
    newton_iterations: int = 0
    factorizations: int = 0
    solves: int = 0
    cutbacks: int = 0
    rejected_steps: int = 0
    assembly_s: float = 0.0
    factorization_s: float = 0.0
    solve_s: float = 0.0
    contact_s: float = 0.0
    wall_s: float = 0.0
    n_dofs: int = 0
    contact_cycles_held: int = 0  # steps whose contact active-set cycle was broken by holding nodes closed
    held_tension_rel: float = 0.0  # largest tension at a held node, relative to the indenter force
    notes: list[str] = field(default_factory=list)

    def add(self, other: SolverStats) -> None:
        """Accumulate another run's effort (repeats of one scene): counts and times add, the
        held tension is the worst of both, the mesh size is the same."""
        for f in dataclasses.fields(self):
            if f.name == "held_tension_rel":
                self.held_tension_rel = max(self.held_tension_rel, other.held_tension_rel)
            elif f.name != "n_dofs":
                setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["other_s"] = max(
            0.0, self.wall_s - self.assembly_s - self.factorization_s - self.solve_s - self.contact_s
        )
        return d
