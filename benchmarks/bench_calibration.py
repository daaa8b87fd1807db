"""Calibration speed: E and k of the 15 % disc on model B against the synthetic B measurements.

    .venv/bin/python benchmarks/bench_calibration.py [--workers 1]

One start, no intervals or map: the calibration itself.  Prints forward solves, wall time and
seconds per solve.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from vlab.rig.measurements import read_measurement
from vlab.rig.repeats import average_repeats
from vlab.workflows.calibration import Calibration

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    meas = average_repeats([read_measurement(ROOT / "measurements" / f"B_1500mN_r{i}.csv") for i in (1, 2)])
    t0 = time.perf_counter()
    cal = Calibration(
        ROOT / "rig_configs" / "model_F.toml",  # the documents' model class, with the rig's load
        meas,
        ["disc.E_MPa", "disc.k_mm4_Ns"],
        base_overrides=['disc.material="PU15"', 'load.model="balance_arm"'],
    )
    res = cal.fit(starts=1, workers=args.workers)
    wall = time.perf_counter() - t0
    print(
        f"E = {res.values['disc.E_MPa']:.4g} MPa, k = {res.values['disc.k_mm4_Ns']:.4g} mm^4/Ns: "
        f"{res.n_solves} forward solves, {wall:.1f} s, {wall / res.n_solves:.2f} s per solve"
    )


if __name__ == "__main__":
    main()
