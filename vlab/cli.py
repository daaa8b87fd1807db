"""Command-line interface: a thin layer over :mod:`vlab.runner` and friends.

Errors a user can fix (configuration, input files, output folder) print one
line naming the file, the key and the allowed range, and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vlab.config import ConfigError
from vlab.output import OutputError

EXIT_USAGE = 2


def _add_run(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a scene file (a virtual experiment or a verification case)")
    p.add_argument("scene", type=Path, help="scene TOML file")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: runs/<scene name>)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key by its dotted path, e.g. --set material.E_MPa=0.4")
    p.set_defaults(func=_cmd_run)


def _cmd_run(args: argparse.Namespace) -> int:
    from vlab.runner import run_scene

    out = args.out or Path("runs") / args.scene.stem
    result = run_scene(args.scene, out, args.overrides)
    s = result.stats
    print(f"{args.scene}: {s.steps} steps, {s.factorizations} factorisations, "
          f"{s.wall_s:.3f} s solver wall time -> {out}/traces.csv, {out}/run.json")
    return 0


def _add_sweep(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run a parameter study or ensemble of virtual experiments")
    p.add_argument("sweep", type=Path, help="sweep TOML file (base scene, parameters, output times)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: runs/<sweep name>); rerunning into it resumes")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: the CPUs; 1 runs serially in-process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on a Dask distributed cluster, e.g. tcp://host:8786")
    p.add_argument("--no-retry", action="store_true", help="do not rerun the runs that failed before")
    p.set_defaults(func=_cmd_sweep)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from vlab.sweep import run_sweep

    out = args.out or Path("runs") / args.sweep.stem
    res = run_sweep(args.sweep, out, workers=args.workers, scheduler=args.scheduler,
                    retry_failed=not args.no_retry)
    c = res.record["counts"]
    rate = res.record["throughput_runs_per_min"]
    rate_s = f", {rate:.1f} runs/min" if rate else ""
    print(f"{args.sweep}: {c['planned']} runs: {c['already_done']} done before, {c['succeeded']} succeeded, "
          f"{c['failed']} failed ({res.record['wall_s']:.1f} s{rate_s}) -> {res.table_path}, "
          f"{out}/failures.csv, {out}/sweep.json")
    return 1 if c["failures"] else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vlab",
                                     description="vlab: a virtual biphasic indentation laboratory")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run(sub)
    _add_sweep(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, OutputError) as exc:
        print(f"vlab: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
