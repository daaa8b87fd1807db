"""vlab: a virtual laboratory for biphasic indentation of porous discs.

Library layers, upstream to downstream: :mod:`vlab.config` -> :mod:`vlab.scenes`
-> :mod:`vlab.model` (mesh, dofs, operators) -> :mod:`vlab.solver` -> traces.
"""

__version__ = "0.1.0"
