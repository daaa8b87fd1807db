"""Virtual-experiment speed: models F and G (and B, A) at default accuracy.

    .venv/bin/python benchmarks/bench_rig.py [--repeat 3]

Prints, best of N, the wall time of one virtual experiment (preload + load + hold to 12 s)
and its split between assembly, factorisation, solves, contact logic and the rest.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from vlab.workflows.runner import timed_run

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(
        f"{'model':8s} {'dofs':>6s} {'steps':>6s} {'iters':>6s} {'LUs':>4s} {'wall s':>7s} "
        f"{'assembly':>9s} {'factor':>7s} {'solve':>7s} {'contact':>8s} {'other':>7s}"
    )
    for name in ("model_F", "model_G", "model_B", "model_A", "model_J"):
        _, out, wall = timed_run(ROOT / "rig_configs" / f"{name}.toml", [], args.repeat)
        s = out.stats.as_dict()
        other = wall - s["assembly_s"] - s["factorization_s"] - s["solve_s"] - s["contact_s"]
        print(
            f"{name:8s} {s['n_dofs']:6d} {s['steps']:6d} {s['newton_iterations']:6d} "
            f"{s['factorizations']:4d} {wall:7.3f} {s['assembly_s']:9.3f} {s['factorization_s']:7.3f} "
            f"{s['solve_s']:7.3f} {s['contact_s']:8.3f} {other:7.3f}"
        )


if __name__ == "__main__":
    main()
