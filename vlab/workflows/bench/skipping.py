"""The cost of what a scene does not need: each skip measured on and off in the same run."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

from vlab.workflows.bench.common import CONFIGS
from vlab.workflows.runner import execute, resolve, timed_run


def skips(repeat: int = 3, configs: Path = CONFIGS) -> pd.DataFrame:
    from vlab.rig import instruments as ins

    rows = []

    def measure(name, on, off, note):
        t_on = min(on() for _ in range(repeat))
        t_off = min(off() for _ in range(repeat))
        rows.append(
            {
                "skip": name,
                "on_s": t_on,
                "off_s": t_off,
                "saving": 1 - t_on / t_off if t_off else 0,
                "note": note,
            }
        )

    def run(path, over):
        return lambda: timed_run(path, over)[2]

    f, g = configs / "model_F.toml", configs / "model_G.toml"
    quiet = ["instruments.noise=false"]
    measure(
        "no meniscus: no meniscus mesh or contact",
        run(f, quiet),
        run(g, quiet),
        "off = the same disc with the meniscus built (model G): its mesh, two more contact surfaces",
    )
    measure(
        "elastic solid: no history",
        run(f, quiet),
        run(f, quiet + ['disc.material="PU15_maxwell"', "disc.E0_MPa=0.4", "disc.E1_MPa=1e-12"]),
        "off = a Maxwell solid with a negligible branch (same answer) carries its branch state",
    )

    measure(
        "an unchanged matrix is factorised once",
        run(f, quiet),
        run(f, quiet + ["solver.factor_cache=0", "solver.max_border=0"]),
        "off = every solve refactorises (no cache, no bordered updates)",
    )

    measure(
        "a changed contact set is a bordered update",
        run(f, quiet),
        run(f, quiet + ["solver.max_border=0"]),
        "off = every new active set is factorised",
    )
    creep = configs / "verification" / "unconfined_relaxation.toml"
    measure(
        "equilibrium only: one drained solve",
        run(creep, ["output.equilibrium_only=true"]),
        run(creep, ["load.hold_s=50000.0"]),
        "off = march the consolidation to equilibrium",
    )
    measure(
        "outputs only at requested times keep no fields",
        run(f, quiet),
        run(f, quiet + ["output.fields=true", "output.n_field_times=1201"]),
        "off = keep and convert the full state at every output time",
    )
    cfg, src = resolve(f, quiet)
    tr = execute(cfg, src).traces
    gauges, lvdt = ins.default_instruments()
    adc = ins.Adc()

    def acq(noise):
        def go():
            t0 = time.perf_counter()
            ins.acquire(tr, gauges, lvdt, adc, np.random.default_rng(1) if noise else None, noise=noise)
            return time.perf_counter() - t0

        return go

    measure("instruments off generate no noise", acq(False), acq(True), "the acquisition step alone")
    return pd.DataFrame(rows)
