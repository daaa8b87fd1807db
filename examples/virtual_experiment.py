"""A virtual experiment and its plot: model B (no meniscus) loaded by the balance arm.

    python examples/virtual_experiment.py [OUT]        # default OUT: runs/examples/virtual_experiment

Shortened to 6 s (T1-T5 all inside) so that it runs in a few seconds; drop the override for the
documents' 12 s record.
"""

from __future__ import annotations

import sys
from pathlib import Path

import vlab

ROOT = Path(__file__).resolve().parents[1]


def main(out: Path) -> dict:
    scene = vlab.load_scene(ROOT / "rig_configs" / "model_B.toml", overrides={"load.t_end_s": 6.0})
    result = scene.run()
    print(result.summary())
    traces = result.traces  # a pandas DataFrame: t_s, F_N, P1_kPa .. P4_kPa, V_mm
    peak = traces.loc[traces["P1_kPa"].idxmax()]
    print(f"P1 peaks at {peak['P1_kPa']:.3f} kPa at t = {peak['t_s']:.2f} s")
    record = result.save(out, plot=True)  # traces.csv, measured.csv, contact.csv, traces.png, run.json
    print(f"-> {out} ({', '.join(sorted(record['files']))})")
    return {"P1_peak_kPa": float(peak["P1_kPa"]), "P1_peak_t_s": float(peak["t_s"]), "record": record}


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("runs/examples/virtual_experiment"))
