"""A meniscus sweep and its plot: model G's meniscus modulus at 0.5, 1 and 2 times its value,
and what P1 and V do at T2 (the end of the load ramp) and at 5 s.

    python examples/meniscus_sweep.py [OUT]            # default OUT: runs/examples/meniscus_sweep

A small version of ``rig_configs/sweeps/meniscus_study.toml`` (9 runs of 12 s): 3 runs of 5 s,
serially in this process, so that it runs in seconds.  Rerunning into the same folder resumes
(nothing is rerun).
"""

from __future__ import annotations

import sys
from pathlib import Path

import vlab

ROOT = Path(__file__).resolve().parents[1]

SWEEP = f"""
base = "{(ROOT / "rig_configs" / "model_G.toml").as_posix()}"
mode = "one_at_a_time"
description = "model G's meniscus E x 0.5, 1, 2 (a short record)"

[fixed]
"load.t_end_s" = 5.0

[parameters]
"meniscus.E_MPa" = {{ factors = [0.5, 1.0, 2.0] }}

[output]
times_s = [1.72, 5.0]
format = "csv"
"""


def main(out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    spec = out.parent / f"{out.name}.toml"
    spec.write_text(SWEEP, encoding="utf-8")
    run = vlab.sweep(spec, out / "sweep", workers=1)
    table = run.table.sort_values(["meniscus.E_MPa", "t_s"])  # one row per run and output time
    print(table[["meniscus.E_MPa", "t_s", "P1_kPa", "V_mm"]].to_string(index=False))
    fig = run.plot("meniscus.E_MPa", ["P1_kPa", "V_mm"], t_s=[1.72, 5.0], title="model G: meniscus E")
    fig.savefig(out / "meniscus_sweep.png", dpi=110)
    print(f"-> {out / 'meniscus_sweep.png'}")
    return {"table": table, "counts": run.record["counts"]}


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("runs/examples/meniscus_sweep"))
