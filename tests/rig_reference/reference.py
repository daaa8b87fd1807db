"""Stored reference traces of the rig for the accuracy tests of ``solver.tolerance``.

Models F, G and A at mesh level 2 (16 times the elements of level 0) with BDF2 steps forced onto
every sample time of the 100 Hz acquisition (0.01 s steps, so no output value is interpolated; at
refine 0, halving them changes no channel by more than 2e-4 of its largest magnitude: the contact
set's switching makes the rig's time error first order), noise off.  Made once (5 to 25 minutes
per model on the 2-core machine) and stored in ``tests/rig_reference/<model>.npz``: one float32
array per trace column and ``meta`` (the settings, as JSON text), about 25 kB each.  Regenerate
with::

    .venv/bin/python -m tests.rig_reference.reference            # all, or name some: model_F
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
MODELS = ("model_F", "model_G", "model_A")
REFINE = 2
COLUMNS = ("t_s", "P1_kPa", "P2_kPa", "P3_kPa", "P4_kPa", "V_mm")


def compute(name: str) -> dict[str, np.ndarray]:
    from vlab.rig.instruments import sample_times
    from vlab.scenes import indentation as rig
    from vlab.workflows.runner import resolve

    cfg, source = resolve(
        ROOT / "rig_configs" / f"{name}.toml",
        ["instruments.noise=false", f"solver.refine={REFINE}", 'solver.time_integration="bdf2"'],
    )
    t = sample_times(cfg["load"]["t_end_s"], cfg["instruments"]["rate_Hz"])
    cfg["solver"]["step_times_s"] = [float(x) for x in t[1:]]
    t0 = time.perf_counter()
    res = rig.simulate(rig.scene_from_config(cfg, source), contact_table=False)
    wall = time.perf_counter() - t0
    tr = res.table()
    meta = {
        "model": name,
        "refine": REFINE,
        "time_integration": "bdf2",
        "steps": "every sample time (0.01 s)",
        "n_steps": int(res.stats.steps),
        "n_dofs": int(res.stats.n_dofs),
        "wall_s": round(wall, 1),
        "command": "python -m tests.rig_reference.reference " + name,
    }
    # float32: 7 digits, far below the reference's own error (~1e-3 of each channel)
    return {**{c: np.asarray(tr[c], np.float32) for c in COLUMNS}, "meta": np.array(json.dumps(meta))}


def path_of(name: str) -> Path:
    return HERE / f"{name}.npz"


def load(name: str) -> dict[str, np.ndarray]:
    """The stored reference of a model: its trace columns as float64 (``meta`` left out)."""
    with np.load(path_of(name)) as z:
        return {k: z[k].astype(float) for k in z.files if k != "meta"}


def main(argv: list[str]) -> int:
    for name in argv or MODELS:
        np.savez_compressed(path_of(name), **compute(name))
        print(path_of(name).relative_to(ROOT), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
