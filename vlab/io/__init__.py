"""Input and output that know nothing of the physics: scene configuration (TOML, ``extends``,
``--set`` overrides, schema validation, bounded reading of every input file), result files
(atomic writes, run records) and result folders as one transaction with their file lists.

May import: ``core``.  The rig's acquisition files are read in :mod:`vlab.rig.measurements`:
their columns and calibrations belong to the rig's instruments, which sit above this layer.
"""
