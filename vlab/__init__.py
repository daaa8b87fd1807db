"""vlab: a virtual laboratory for biphasic indentation of porous discs.

Packages are layers; data flows one way, and each layer imports only from the layers before it
in :data:`LAYERS` (checked by ``tests/test_layering.py``):

``core`` (exceptions, ranges, registries) -> ``io`` (configuration, output files) -> ``fem``
(elements, meshes, assembly, fields) -> ``physics`` (material laws, loads, the biphasic model,
analytical solutions) -> ``solve`` (linear systems, step solvers, the time stepper) ->
``contact`` (surfaces and the contact step solver) -> ``rig`` (geometry, loading, instruments,
material library, the rig's model and probes, acquisition files) -> ``scenes`` (scene kinds) ->
``workflows`` (runner, calibration, study, sweeps, synthetic measurements, benchmarks) ->
``report`` (PDF reports) -> ``api`` (the Python API) -> ``cli``.

The API's functions are available here too, imported when first used (PEP 562), so that
``import vlab`` stays light: :func:`load_scene`, :func:`calibrate`, :func:`run_study`,
:func:`sweep`, :func:`import_csv`, :func:`read_csv_trace`, :func:`read_measurement`
(:mod:`vlab.api`).
"""

__version__ = "0.1.0"

LAYERS = (
    "core",
    "io",
    "fem",
    "physics",
    "solve",
    "contact",
    "rig",
    "scenes",
    "workflows",
    "report",
    "api",
    "cli",
)

API = (
    "CalibrationFit",
    "Result",
    "Scene",
    "StudyResult",
    "SweepRun",
    "calibrate",
    "import_csv",
    "load_scene",
    "read_csv_trace",
    "read_measurement",
    "run_study",
    "sweep",
)


def __getattr__(name: str):
    """``vlab.load_scene`` and the rest of :data:`API`, from :mod:`vlab.api` when first asked for
    (the package itself is the bottom layer; its namespace re-exports the top one lazily)."""
    if name in API:
        import importlib

        return getattr(importlib.import_module("vlab.api"), name)
    raise AttributeError(f"module 'vlab' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *API])
