"""Workflows: what vlab does with scenes -- run one (:mod:`.runner`: resolve, validate, solve,
write), calibrate a rig scene against measured traces (:mod:`.calibration`), the documents'
study of calibrating on B and predicting A, C, D (:mod:`.study`), parameter sweeps and ensembles
serially, on a process pool or on Dask (:mod:`.sweep`), the synthetic measurements the virtual
rig makes on an invented truth (:mod:`.synthetic`), the performance bench (:mod:`.bench`) and
the process pool the calibration and the sweep share (:mod:`.pool`).  The package may import
from the layers below it (core, io, fem, physics, solve, contact, rig, scenes), never from
report or the command line above it.
"""
