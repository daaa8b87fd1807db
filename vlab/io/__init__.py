"""Input and output that know nothing of the physics: scene configuration (TOML, ``extends``,
``--set`` overrides, schema validation) and result files (atomic writes, run records).

May import: ``core``.  The rig's acquisition files are read in :mod:`vlab.rig.measurements`:
their columns and calibrations belong to the rig's instruments, which sit above this layer.
"""
