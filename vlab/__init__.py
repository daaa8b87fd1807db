"""vlab: a virtual laboratory for biphasic indentation of porous discs.

Packages are layers; data flows one way, and each layer imports only from the layers before it
in :data:`LAYERS` (checked by ``tests/test_layering.py``):

``core`` (exceptions, ranges, registries) -> ``io`` (configuration, output files) -> ``fem``
(elements, meshes, assembly, fields) -> ``physics`` (material laws, loads, the biphasic model,
analytical solutions) -> ``solve`` (linear systems, step solvers, the time stepper) ->
``contact`` (surfaces and the contact step solver) -> ``rig`` (geometry, loading, instruments,
material library, the rig's model and probes, acquisition files) -> ``scenes`` (scene kinds) ->
``workflows`` (runner, calibration, study, sweeps, synthetic measurements, benchmarks) ->
``report`` (PDF reports) -> ``cli``.
"""

__version__ = "0.1.0"

LAYERS = ("core", "io", "fem", "physics", "solve", "contact", "rig", "scenes", "workflows", "report", "cli")
