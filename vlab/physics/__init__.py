"""The physics of the mixture: material laws (solid and permeability, each declared once in a
registry: ``laws``, ``solids``, ``permeability``, ``materials``), viscoelastic histories, load
histories (``loads``), the discrete biphasic model with its operators and boundary conditions
(``model``) and the analytical reference solutions (``analytic``).

May import: ``core``, ``io``, ``fem``.
"""
