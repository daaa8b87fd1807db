"""Benchmark of the verification scenes: size, steps, wall time, error and where the time goes.

    .venv/bin/python benchmarks/bench_verification.py [--integrator bdf2|backward_euler]

For each scene in rig_configs/verification at refine 0, 1, 2 it prints degrees of freedom,
steps, factorisations, wall time (best of 3), the max error over the whole history against
the analytical solution (relative to the equilibrium value) and the fraction of the solver's
wall time spent outside sparse factorisation and solves.
"""

from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
from vlab.scenes.verification import analytic_errors as compute_errors  # noqa: E402
from vlab.workflows.runner import timed_run  # noqa: E402

SCENES = [
    "confined_creep.toml",
    "confined_ramp_creep.toml",
    "confined_relaxation.toml",
    "unconfined_relaxation.toml",
]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--integrator", default=None, choices=["bdf2", "backward_euler"])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(
        f"{'scene':28s} {'ref':>3s} {'dofs':>6s} {'steps':>6s} {'LUs':>4s} {'wall s':>8s} "
        f"{'max err':>9s} {'outside LU/solve':>16s}"
    )
    for scene in SCENES:
        for refine in (0, 1, 2):
            over = [f"solver.refine={refine}"]
            if args.integrator:
                over.append(f'solver.time_integration="{args.integrator}"')
            cfg, out, wall = timed_run(ROOT / "rig_configs" / "verification" / scene, over, args.repeat)
            st = out.stats
            err = max(compute_errors(cfg, out.traces).values())
            outside = 1 - (st.factorization_s + st.solve_s) / st.wall_s
            print(
                f"{scene:28s} {refine:3d} {out.info['n_dofs']:6d} {st.steps:6d} {st.factorizations:4d} "
                f"{wall:8.3f} {err:9.2e} {outside:16.1%}"
            )


if __name__ == "__main__":
    main()
