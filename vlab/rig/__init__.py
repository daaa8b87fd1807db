"""The rig layer: geometry, loading, instruments, the material library, the rig's discrete
model, its experiment (preload, main load, probes) and the acquisition files.

May import: ``core``, ``io``, ``fem``, ``physics``, ``solve``, ``contact``.

The names every layer above shares (traces, calibration, study, reports) are derived here once
from the instrument registry (:data:`vlab.rig.instruments.INSTRUMENTS`).
"""

from vlab.rig.instruments import INSTRUMENTS
from vlab.rig.loading import DOCUMENT_COMPARISON_TIMES_S, comparison_times  # noqa: F401

GAUGES = tuple(i.name for i in INSTRUMENTS.values() if i.quantity == "pore_pressure")  # P1-P4, centre out
P_CHANNELS = tuple(i.column for i in INSTRUMENTS.values() if i.quantity == "pore_pressure")
TRACE_CHANNELS = tuple(i.column for i in INSTRUMENTS.values())  # what a trace carries besides t_s and F_N
COMPARISON_TIMES = dict(DOCUMENT_COMPARISON_TIMES_S)  # 001 Fig. 12 (the 1.5 N step; comparison_times)
V_TIME_S = 12.0  # the documents compare the indentation at the end of the 12 s record
