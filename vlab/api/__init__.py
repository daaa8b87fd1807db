"""The Python API: what the command line does, from a notebook or a script (the ``api`` layer,
above ``report``; it imports from every layer below it, and the command line imports it)::

    import vlab

    scene = vlab.load_scene("rig_configs/model_F.toml", overrides={"disc.E_MPa": 0.45})
    result = scene.run()              # a Result
    result.traces                     # a pandas DataFrame: t_s, F_N, P1_kPa .. P4_kPa, V_mm
    print(result.summary())           # what vlab run prints
    fig = result.plot()               # a matplotlib Figure
    result.save("runs/model_F")       # the folder vlab run --out writes
    fit = vlab.calibrate(scene, "measurements/B_1500mN_r1.csv", vary=["disc.E_MPa", "disc.k_mm4_Ns"])
    print(fit.report())
    fit.params                        # lmfit Parameters

The command line is a thin layer over these functions (``vlab run`` is :func:`load_scene` and
:meth:`Scene.run`, ``vlab calibrate`` :func:`calibrate`, ``vlab import`` :func:`import_csv`), so a
result from here equals the command's.  Results are immutable records: their tables are handed
out as new DataFrames, their configuration as a copy.  Nothing heavy is imported before it is used
(``import vlab`` stays light); pandas, lmfit and matplotlib come with the first result that needs
them.  Errors are the command line's: :class:`vlab.core.errors.ConfigError` and friends, naming the
file, the key and the allowed range.
"""

from vlab.api.scenes import Result, Scene, import_csv, load_scene, read_csv_trace, read_measurement
from vlab.api.workflows import CalibrationFit, StudyResult, SweepRun, calibrate, run_study, sweep

__all__ = [  # the same names as vlab.API (tests/test_api.py holds them equal)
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
]
