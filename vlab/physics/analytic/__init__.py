"""Analytical solutions of linear biphasic test problems, used to verify the finite-element solver.

Linear biphasic theory (Mow et al. 1980; Biot consolidation with intrinsically incompressible
constituents): small strain, isotropic linear elastic solid matrix, Darcy flow with constant
permeability ``k``.

* Units N, mm, s, MPa; ``k`` in mm^4/(N s).  Compression is positive (stress, strain, downward
  top displacement, axial force); pore pressure is positive when pressurised; the radial edge
  displacement of the unconfined problem is positive outward.
* Loading histories r(t) rise linearly from 0 to 1 over ``ramp_s`` and are then held;
  ``ramp_s = 0`` is a step, whose value at t = 0 is the instantaneous (t = 0+) one.
* :mod:`.confined`: confined creep and relaxation (Terzaghi; Mow et al. 1980), on
  :mod:`.series` (image and Fourier series of 1-D diffusion); :mod:`.unconfined`: unconfined
  relaxation (Armstrong, Lai & Mow 1984); :mod:`.moduli`: H_A, mu, lambda from E and nu.

Equations, assumptions, the short/long-time hybrid, the ramp superposition and the truncation
errors: docs/theory/analytic.md.
"""

from vlab.physics.analytic.confined import (
    ConfinedSolution,
    confined_creep,
    confined_creep_equilibrium_u_top_mm,
    confined_relaxation,
    confined_relaxation_equilibrium_stress_MPa,
    confined_time_constant_s,
)
from vlab.physics.analytic.moduli import ElasticModuli, elastic_moduli
from vlab.physics.analytic.unconfined import (
    UnconfinedLimit,
    UnconfinedSolution,
    unconfined_equilibrium,
    unconfined_instantaneous,
    unconfined_relaxation,
    unconfined_roots,
    unconfined_time_constant_s,
)

__all__ = [
    "ConfinedSolution",
    "ElasticModuli",
    "UnconfinedLimit",
    "UnconfinedSolution",
    "confined_creep",
    "confined_creep_equilibrium_u_top_mm",
    "confined_relaxation",
    "confined_relaxation_equilibrium_stress_MPa",
    "confined_time_constant_s",
    "elastic_moduli",
    "unconfined_equilibrium",
    "unconfined_instantaneous",
    "unconfined_relaxation",
    "unconfined_roots",
    "unconfined_time_constant_s",
]
