"""vlab: a virtual laboratory for biphasic indentation of porous discs.

Library layers, upstream to downstream: :mod:`vlab.io.config` -> :mod:`vlab.scenes`
-> :mod:`vlab.physics.model` (mesh, dofs, operators) -> :mod:`vlab.solve.solver` -> traces.
"""

__version__ = "0.1.0"
