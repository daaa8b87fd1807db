"""Benchmark of sweeps: throughput with 1 and 2 workers, and the overhead per run over a bare solve.

    .venv/bin/python benchmarks/bench_sweep.py [--no-dask] [--t-end 2.0]

A 4 x 3 x 2 factorial sweep of the rig without meniscus (model F, record cut to ``--t-end`` s so
that one run takes a fraction of a second and the sweep's own cost shows) is run

* bare: ``resolve`` + ``execute`` of the same 24 experiments in this process, nothing written;
* serially in-process (``--workers 1``), with a process pool of 2 and on a local Dask cluster
  of 2 worker processes (cluster start-up not counted), each into a fresh folder;

best of ``--repeat`` (the machine may be shared).

Overhead per run = (wall x workers / runs) - bare solve per run: the core time a run costs
beyond its solve (resolving, interpolation, part file, pool start-up, scheduling, tables).
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

from vlab.workflows.runner import execute, resolve
from vlab.workflows.sweep import ProcessExecutor, SerialExecutor, expand, load_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[1]

SWEEP = """
base = "{base}"
mode = "factorial"
[fixed]
"load.t_end_s" = {t_end!r}
[parameters]
"disc.E_MPa" = {{ factors = [0.5, 0.75, 1.0, 1.5] }}
"disc.k_mm4_Ns" = {{ factors = [0.5, 1.0, 2.0] }}
"load.level_N" = [1.5, 2.25]
[output]
times_s = [0.8, 1.72]
"""


def bare(sweep) -> float:
    runs = expand(sweep)
    cfg, src = resolve(sweep.base, [*sweep.fixed, *runs[0].overrides])
    execute(cfg, src)  # warm-up (imports, caches)
    t0 = time.perf_counter()
    for r in runs:
        cfg, src = resolve(sweep.base, [*sweep.fixed, *r.overrides])
        execute(cfg, src)
    return (time.perf_counter() - t0) / len(runs)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask cluster row")
    ap.add_argument("--t-end", type=float, default=2.0, help="record length of each run, s")
    ap.add_argument("--repeat", type=int, default=2, help="best of this many")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        path = tmp / "bench.toml"
        path.write_text(
            SWEEP.format(base=(ROOT / "rig_configs" / "model_F.toml").as_posix(), t_end=args.t_end)
        )
        sweep = load_sweep(path)
        n = len(expand(sweep))
        t_bare = min(bare(sweep) for _ in range(args.repeat))
        rows = [("bare solve (in-process)", 1, n * t_bare, None)]

        def best(label: str, workers: int, run) -> None:
            trials = []
            for k in range(args.repeat):
                t0 = time.perf_counter()
                res = run(tmp / f"{label}-{k}".replace(" ", "_"))
                trials.append((time.perf_counter() - t0, res))
            wall, res = min(trials, key=lambda tr: tr[0])
            rows.append((label, workers, wall, res))

        best(
            "sweep, serial (--workers 1)",
            1,
            lambda out: run_sweep(sweep, out, executor=SerialExecutor(), progress=False),
        )
        best(
            "sweep, process pool of 2",
            2,
            lambda out: run_sweep(sweep, out, executor=ProcessExecutor(2), progress=False),
        )
        if not args.no_dask:
            from dask.distributed import LocalCluster

            with LocalCluster(
                n_workers=2,
                processes=True,
                threads_per_worker=1,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            ) as cluster:
                best(
                    "sweep, Dask LocalCluster of 2",
                    2,
                    lambda out: run_sweep(sweep, out, scheduler=cluster.scheduler_address, progress=False),
                )

    print(f"{n} runs of model F to t = {args.t_end:g} s; bare solve {1000 * t_bare:.0f} ms per run\n")
    print(
        f"{'how':32s} {'workers':>7s} {'wall s':>7s} {'runs/min':>9s} {'s/run':>7s} "
        f"{'mean run s':>10s} {'overhead/run ms':>15s}"
    )
    for label, workers, wall, res in rows:
        mean_run = "" if res is None else f"{res.record['run_wall_s']['mean']:.3f}"
        overhead = "" if res is None else f"{1000 * (wall * workers / n - t_bare):.0f}"
        if res is not None:
            assert res.record["counts"]["succeeded"] == n, res.record["counts"]
        print(
            f"{label:32s} {workers:7d} {wall:7.2f} {60 * n / wall:9.1f} {wall / n:7.3f} "
            f"{mean_run:>10s} {overhead:>15s}"
        )
    print(
        "\nmean run s: resolve + solve + interpolation as timed in the worker (slower than the bare "
        "solve when the workers share the cores)"
    )


if __name__ == "__main__":
    main()
