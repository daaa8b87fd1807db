"""What the benchmark parts share: the scene folder, the error measures and progress lines."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from vlab.rig import P_CHANNELS
from vlab.scenes.verification import analytic_errors

CONFIGS = Path("rig_configs")  # the default scene folder, relative to the working directory


def progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def verification_error(cfg: dict, traces: pd.DataFrame) -> float:
    """Max error over the history against the analytical solution, each trace relative to its
    largest magnitude, worst trace (the norm of ``solver.tolerance``)."""
    return max(analytic_errors(cfg, traces, peak=True).values())


def rig_error(traces: pd.DataFrame, ref: pd.DataFrame) -> float:
    """Max error over the history of P1-P4 and V against the reference, each relative to the
    reference's largest magnitude of that channel, worst channel (the norm of ``solver.tolerance``)."""
    return float(
        max(np.max(np.abs(traces[c] - ref[c])) / np.max(np.abs(ref[c])) for c in (*P_CHANNELS, "V_mm"))
    )
