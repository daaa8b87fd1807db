"""Parameter studies and ensembles: many virtual experiments from one sweep file -- the file and
its checks (:mod:`.spec`, which documents the format), its runs (:mod:`.design`), where they
execute (:mod:`.executors`: serial, a local process pool or Dask) and the output folder that
:func:`run_sweep` fills and resumes (:mod:`.store`).  Figures of the table are drawn by
:func:`vlab.report.sweep_plots.plot_sweep`.
"""

from vlab.workflows.sweep.design import RUN_ID_LENGTH, Run, expand, run_id, sample
from vlab.workflows.sweep.executors import (
    DASK_CONNECT_TIMEOUT_S,
    START_METHOD,
    DaskExecutor,
    ProcessExecutor,
    SerialExecutor,
    error_message,
    make_executor,
    run_one,
)
from vlab.workflows.sweep.spec import (
    DISTRIBUTIONS,
    FORMATS,
    GRID_SCHEMA,
    MODES,
    SWEEP_SCHEMA,
    Parameter,
    Sweep,
    load_sweep,
)
from vlab.workflows.sweep.store import (
    PART_VERSION,
    SweepResult,
    assemble,
    part_path,
    read_parts,
    read_sweep,
    read_table,
    run_sweep,
    write_table,
)

__all__ = [
    "DASK_CONNECT_TIMEOUT_S",
    "DISTRIBUTIONS",
    "FORMATS",
    "GRID_SCHEMA",
    "MODES",
    "PART_VERSION",
    "RUN_ID_LENGTH",
    "START_METHOD",
    "SWEEP_SCHEMA",
    "DaskExecutor",
    "Parameter",
    "ProcessExecutor",
    "Run",
    "SerialExecutor",
    "Sweep",
    "SweepResult",
    "assemble",
    "error_message",
    "expand",
    "load_sweep",
    "make_executor",
    "part_path",
    "read_parts",
    "read_sweep",
    "read_table",
    "run_id",
    "run_one",
    "run_sweep",
    "sample",
    "write_table",
]
