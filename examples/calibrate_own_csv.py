"""Calibrating your own trace: a plain CSV from another acquisition (other column names, Pa, um and
ms, sampled at 250 Hz instead of vlab's 100 Hz) read with declared columns and units, converted
into vlab's measurement format, and the disc's modulus and permeability fitted to it.

    python examples/calibrate_own_csv.py [OUT]         # default OUT: runs/examples/calibrate_own_csv

Here the "acquisition" is vlab's virtual rig on a disc of known E and k (with the instruments'
noise), so the fit can be checked against the truth; with your data, start from step 2.  The
record is 3 s long so that the example runs in seconds.
"""

from __future__ import annotations

import sys
from pathlib import Path

import vlab

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "rig_configs" / "model_F.toml"  # B's configuration, the documents' model class
CLASS = {"disc.material": "PU15", "load.model": "balance_arm"}  # elastic PU15 disc, the rig's arm
T_END_S = 3.0
TRUTH = {"disc.E_MPa": 0.30, "disc.k_mm4_Ns": 9.0}


def make_plain_csv(path: Path) -> None:
    """Step 1 (stands in for your acquisition): a noisy record at 250 Hz, written as a plain CSV."""
    truth = vlab.load_scene(SCENE, {**CLASS, **TRUTH, "load.t_end_s": T_END_S, "instruments.rate_Hz": 250.0})
    m = truth.run().measured
    plain = {
        "time_ms": 1e3 * m["t_s"],
        "gauge1_Pa": 1e3 * m["P1_kPa"],
        "gauge2_Pa": 1e3 * m["P2_kPa"],
        "gauge3_Pa": 1e3 * m["P3_kPa"],
        "lvdt_um": 1e3 * m["V_mm"],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    m.assign(**plain)[list(plain)].to_csv(path, index=False)  # no P4: a channel your rig lacks


def main(out: Path) -> dict:
    plain = out / "my_acquisition.csv"
    make_plain_csv(plain)
    # Step 2: read it with its columns and units declared, and keep it in vlab's format
    # (the command line: vlab import my_acquisition.csv --configuration B --level 1.5 --columns ... )
    columns = {"t": "time_ms", "P1": "gauge1_Pa", "P2": "gauge2_Pa", "P3": "gauge3_Pa", "V": "lvdt_um"}
    units = {"t": "ms", "P": "Pa", "V": "um"}
    measured = vlab.import_csv(
        plain, out / "B_1500mN_mine.csv", configuration="B", level_N=1.5, columns=columns, units=units
    )
    print(f"{len(measured.data)} samples at {measured.meta['rate_Hz']:g} Hz: {measured.meta['description']}")
    # Step 3: fit E and k of the disc (start: the library's PU15 values)
    scene = vlab.load_scene(SCENE, {**CLASS, "load.t_end_s": T_END_S})
    fit = vlab.calibrate(scene, measured, vary=["disc.E_MPa", "disc.k_mm4_Ns"], window=(0.0, T_END_S))
    print(fit.report())
    fit.params.pretty_print()  # lmfit Parameters, in the scene's units
    for path, true in TRUTH.items():
        print(f"{path}: fitted {fit.values[path]:.4g}, truth {true:.4g}")
    return {"values": fit.values, "stderr": fit.stderr, "truth": TRUTH}


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("runs/examples/calibrate_own_csv"))
