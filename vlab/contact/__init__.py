"""Frictionless contact: a rigid sphere on biphasic surfaces and sliding between two bodies
(``surfaces``: weighted gaps, drainage rules, pressure ties) and the contact step solver
(``solver``: primal-dual active sets, the chord iteration, bordered updates).

May import: ``core``, ``io``, ``fem``, ``physics``, ``solve``.
"""
