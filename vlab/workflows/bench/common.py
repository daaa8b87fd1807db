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
    """Max error over the history against the analytical solution, relative to the equilibrium."""
    return max(analytic_errors(cfg, traces).values())


def rig_error(traces: pd.DataFrame, ref: pd.DataFrame) -> float:
    """Max error of P1-P4 (relative to the reference's P1 peak) and V (to its final value)."""
    p_scale = ref["P1_kPa"].abs().max()
    e = [np.max(np.abs(traces[c] - ref[c])) / p_scale for c in P_CHANNELS]
    e.append(np.max(np.abs(traces["V_mm"] - ref["V_mm"])) / abs(ref["V_mm"].iloc[-1]))
    return float(max(e))
