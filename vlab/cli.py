"""Command-line interface: a thin layer over :mod:`vlab.workflows.runner` and friends.

Errors a user can fix (command-line values, configuration, input files, output folder) print one
line naming the file, the key and the allowed range, and exit with status 2; every command-line
value is checked before any work.  A solve that stops prints one line and exits with status 1.
SIGINT and SIGTERM print one line and exit with 130 and 143: nothing is written (a sweep keeps
its finished runs and resumes).  On a terminal, long solves show a progress bar (tqdm).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from pathlib import Path

from vlab.core.errors import INPUT_ERRORS, ConfigError, Interrupted, SolverError

EXIT_USAGE = 2
EXIT_SOLVER = 1  # the input was valid but the solver stopped (a step failed after its cut-backs)
MAX_STARTS = 16  # --starts (as the study file's calibration.starts)
MAX_MAP = 25  # --map N: N x N forward solves (as the study file's calibration.chi2_map)


class UsageError(Exception):
    """A command-line value that argparse or a check here refuses (one line, exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one line (no usage block), raised to :func:`main`."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: {message}")


def _int_in(lo: int, hi: int, zero: bool = False):
    """An argparse type: an integer in [lo, hi] (or 0 with ``zero``)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or not (lo <= v <= hi or (zero and v == 0)):
            allowed = f"0 or an integer in [{lo}, {hi}]" if zero else f"an integer in [{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected {allowed}")
        return v

    return parse


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected a finite number > 0")
    return v


def _window(text: str) -> tuple[float, float]:
    try:
        t0, t1 = (float(v) for v in text.split(":"))
    except ValueError:
        t0 = t1 = math.nan
    if not (math.isfinite(t0) and math.isfinite(t1) and 0 <= t0 < t1):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected T0:T1 in seconds, 0 <= T0 < T1")
    return t0, t1


def _names(text: str) -> tuple[str, ...]:
    items = tuple(x.strip() for x in text.split(",") if x.strip())
    if not items:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected a comma-separated list")
    return items


def _add_run(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a scene file (a virtual experiment or a verification case)")
    p.add_argument("scene", type=Path, help="scene TOML file")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: runs/<scene name>)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scene key by its dotted path, e.g. --set material.E_MPa=0.4",
    )
    p.add_argument(
        "--sensitivities",
        default=None,
        metavar="PATH[,PATH...]",
        help="material parameters whose trace sensitivities are computed along the solve "
        "(sensitivities.csv), e.g. disc.E_MPa,disc.k_mm4_Ns",
    )
    p.set_defaults(func=_cmd_run)


def _cmd_run(args: argparse.Namespace) -> int:
    from vlab.workflows.runner import run_scene

    out = args.out or Path("runs") / args.scene.stem
    overrides = list(args.overrides)
    if args.sensitivities is not None:
        paths = [p.strip() for p in args.sensitivities.split(",") if p.strip()]
        overrides.append("output.sensitivities=[" + ", ".join(f'"{p}"' for p in paths) + "]")
    result = run_scene(args.scene, out, overrides)
    s = result.stats
    print(
        f"{args.scene}: {s.steps} steps, {s.factorizations} factorisations, "
        f"{s.wall_s:.3f} s solver wall time -> {out}/traces.csv, {out}/run.json"
    )
    return 0


def _add_sweep(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run a parameter study or ensemble of virtual experiments")
    p.add_argument("sweep", type=Path, help="sweep TOML file (base scene, parameters, output times)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default: runs/<sweep name>); rerunning into it resumes",
    )
    p.add_argument(
        "--workers",
        type=_int_in(1, 4096),
        default=None,
        help="local worker processes (default: the CPUs; 1 runs serially in-process)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run on a Dask distributed cluster, e.g. tcp://host:8786",
    )
    p.add_argument("--no-retry", action="store_true", help="do not rerun the runs that failed before")
    p.set_defaults(func=_cmd_sweep)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from vlab.workflows.sweep import run_sweep

    out = args.out or Path("runs") / args.sweep.stem
    res = run_sweep(
        args.sweep, out, workers=args.workers, scheduler=args.scheduler, retry_failed=not args.no_retry
    )
    c = res.record["counts"]
    rate = res.record["throughput_runs_per_min"]
    rate_s = f", {rate:.1f} runs/min" if rate else ""
    print(
        f"{args.sweep}: {c['planned']} runs: {c['already_done']} done before, {c['succeeded']} succeeded, "
        f"{c['failed']} failed ({res.record['wall_s']:.1f} s{rate_s}) -> {res.table_path}, "
        f"{out}/failures.csv, {out}/sweep.json"
    )
    return 1 if c["failures"] else 0


def _add_calibrate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="calibrate scene parameters against measured traces (lmfit)")
    p.add_argument("--scene", type=Path, required=True, help="rig scene TOML file")
    p.add_argument(
        "--measured",
        required=True,
        type=_names,
        help="measured file(s), comma-separated; repeats of one level are averaged",
    )
    p.add_argument(
        "--vary",
        required=True,
        type=_names,
        metavar="PATH[,PATH...]",
        help="dotted scene paths, each optionally PATH=initial:lower:upper[:log|:lin]",
    )
    p.add_argument("--method", choices=("full", "two-point"), default="full")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scene overrides applied before calibrating",
    )
    p.add_argument(
        "--channels",
        default=None,
        type=_names,
        help="channels in the fit (full method; default P1_kPa,P2_kPa,P3_kPa,P4_kPa,V_mm)",
    )
    p.add_argument(
        "--window",
        default=None,
        type=_window,
        metavar="T0:T1",
        help="time window of the fit, s (needed to fit a record shorter than the scene)",
    )
    p.add_argument(
        "--starts", type=_int_in(1, MAX_STARTS), default=1, help="multi-start: number of initial guesses"
    )
    p.add_argument("--ci", action="store_true", help="profile-likelihood confidence intervals")
    p.add_argument(
        "--map",
        type=_int_in(2, MAX_MAP, zero=True),
        default=0,
        metavar="N",
        help="chi-square map on an N x N grid (two --vary parameters)",
    )
    p.add_argument(
        "--offsets",
        action="store_true",
        help="fit each channel's zero offset as a nuisance parameter (sensor zero drift)",
    )
    p.add_argument("--out", type=Path, default=None, help="output folder (default: runs/calibration)")
    p.set_defaults(func=_cmd_calibrate)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from vlab.core.errors import CalibrationError
    from vlab.io.folders import OutputFolder
    from vlab.rig import TRACE_CHANNELS
    from vlab.workflows.calibration import Windows

    channels = args.channels or Windows.channels
    bad = [c for c in channels if c not in TRACE_CHANNELS]
    if bad:
        raise ConfigError(
            "--channels", ",".join(bad), f"unknown channel; allowed: {', '.join(TRACE_CHANNELS)}"
        )
    if args.method == "two-point":
        extra = [
            o for o, on in (("--starts", args.starts != 1), ("--ci", args.ci), ("--map", args.map)) if on
        ]
        extra += [o for o, on in (("--channels", args.channels), ("--offsets", args.offsets)) if on]
        if extra:
            raise ConfigError(
                "--method",
                "two-point",
                f"{', '.join(extra)} apply to --method full only (two-point matches V(12 s) and P1(T2))",
            )
    if args.map and len(args.vary) < 2:
        raise ConfigError("--map", str(args.map), "a chi-square map needs two --vary parameters")
    out = args.out or Path("runs") / "calibration"
    target = OutputFolder(out)  # checked before anything is read or solved; nothing made yet

    from vlab.rig.measurements import read_measurement
    from vlab.rig.repeats import average_repeats
    from vlab.workflows.calibration import Calibration, write_calibration

    meas = average_repeats([read_measurement(Path(f)) for f in args.measured])
    t0, t1 = args.window or (Windows.t_min_s, Windows.t_max_s)
    try:
        cal = Calibration(
            args.scene,
            meas,
            list(args.vary),
            Windows(channels, t0, t1, args.offsets),
            args.overrides,
            explicit_window=args.window is not None,
        )
        res = cal.two_point() if args.method == "two-point" else cal.fit(args.starts, args.ci, args.map)
    except CalibrationError as exc:
        raise ConfigError(str(args.scene), "--vary", str(exc)) from None
    with target.writing() as stage:
        text = write_calibration(stage, cal, res)
    print(text, end="")
    print(f"-> {out}/calibration.json, {out}/calibration_report.txt, {out}/calibration_traces.csv")
    return 0


def _add_study(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="calibrate on B, predict A, C, D and compare (the documents' study)")
    p.add_argument("study", type=Path, nargs="?", default=Path("rig_configs/study.toml"))
    p.add_argument("--out", type=Path, default=Path("runs/study"))
    p.set_defaults(func=_cmd_study)


def _cmd_study(args: argparse.Namespace) -> int:
    from vlab.workflows.study import run_study

    rec = run_study(args.study, args.out)
    if rec.get("kind") == "selection":  # candidate classes (vlab.workflows.selection)
        sel, t = rec["selection"], rec["timing_s"]["total"]
        print(f"{args.study}: picked {sel['pick']} ({sel['why']}). {sel['summary']} {t:.1f} s -> {args.out}")
        return 0
    cal = rec["calibration"]
    print(
        f"{args.study}: calibrated {', '.join(f'{k} = {v:.4g}' for k, v in cal['values'].items())} "
        f"({cal['forward_solves']} solves, {rec['timing_s']['calibration']:.1f} s); "
        f"study {rec['timing_s']['total']:.1f} s -> {args.out}/study.json"
    )
    for f in rec["facts"]:
        print(f"  {'holds' if f['holds'] else 'FAILS'}: {f['fact']} ({f['on']}: {f['value']})")
    return 0


def _add_characterise(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "characterise",
        help="the documents' material tests (unconfined step test, falling-head permeameter) run "
        "virtually on a material: E and k as 001 Table 1 has them",
    )
    p.add_argument(
        "--material", default=None, help="a library material, e.g. PU15 (or give disc.* with --set)"
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a test's key: disc.* (both), steps.* (step test), permeameter.*, solver.*",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default: runs/characterise_<material>)"
    )
    p.set_defaults(func=_cmd_characterise)


def _cmd_characterise(args: argparse.Namespace) -> int:
    from vlab.io.output import check_writable
    from vlab.workflows.characterise import characterise, configs_for, write_characterisation

    disc = {"material": args.material} if args.material else {}
    configs_for(disc, args.overrides)  # every check before anything is made or written
    out = check_writable(args.out or Path("runs") / f"characterise_{args.material or 'material'}")
    ch = characterise(disc, args.overrides)
    record = write_characterisation(out, ch)
    from vlab.report.build import build_report

    pdf = build_report(out, out / "characterisation.pdf")
    r = ch.record
    print(
        f"{r['label']}: E = {r['E_MPa']:.4g} MPa, k = {r['k_mm4_Ns']:.4g} +- {r['k_sd_mm4_Ns']:.2g} mm^4/Ns "
        f"({ch.wall_s:.1f} s) -> {record}, {pdf}"
    )
    return 0


def _add_synthesize(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "synthesize",
        help="generate the synthetic measurements (virtual rig on an invented "
        "truth; files say they are synthetic)",
    )
    p.add_argument(
        "--out", type=Path, default=Path("measurements"), help="output folder (default: measurements)"
    )
    p.add_argument("--configurations", default="ABCD", help="experiments, letters from ABCD (default: ABCD)")
    p.add_argument(
        "--levels",
        type=_positive_float,
        nargs="+",
        default=[0.75, 1.5, 2.25],
        metavar="N",
        help="main-load levels in N (default: 0.75 1.5 2.25)",
    )
    p.add_argument("--repeats", type=_int_in(1, 9), default=2, help="repeats per level (default: 2)")
    p.add_argument(
        "--t-end", dest="t_end_s", type=_positive_float, default=12.0, help="record length in s (default: 12)"
    )
    p.set_defaults(func=_cmd_synthesize)


def _cmd_synthesize(args: argparse.Namespace) -> int:
    from vlab.workflows.synthetic import generate

    paths = generate(
        args.out,
        args.configurations,
        args.levels,
        args.repeats,
        args.t_end_s,
        progress=lambda path: print(f"{path} (+ {path.with_suffix('.json').name})"),
    )
    print(f"{len(paths)} synthetic measurement files with JSON sidecars -> {args.out}")
    return 0


def _add_report(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="a multi-page PDF report of a run or study folder (nothing is solved)")
    p.add_argument("folder", type=Path, help="a run folder (run.json) or a study folder (study.json)")
    p.add_argument("--out", type=Path, default=None, help="output PDF (default: reports/<folder name>.pdf)")
    p.set_defaults(func=_cmd_report)


def _cmd_report(args: argparse.Namespace) -> int:
    from vlab.report.build import build_report, default_output

    out = build_report(args.folder, args.out or default_output(args.folder))  # checks --out first
    print(f"{args.folder} -> {out}")
    return 0


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks: run time against error, stress tests, skips, speed")
    p.add_argument("--out", type=Path, default=Path("runs/bench"))
    p.add_argument(
        "--configs",
        type=Path,
        default=Path("rig_configs"),
        metavar="DIR",
        help="the scene folder the benchmarks run (model_B/F/G.toml, study.toml, verification/; "
        "default: rig_configs in the working directory)",
    )
    p.add_argument(
        "--quick", action="store_true", help="a smaller sweep (about 3 minutes instead of 10 on 2 cores)"
    )
    p.add_argument(
        "--parts",
        default="pareto,stress,skips,speed",
        help="comma-separated subset of pareto, stress, skips, speed",
    )
    p.add_argument("--repeat", type=_int_in(1, 100), default=1, help="best of N timings")
    p.set_defaults(func=_cmd_bench)


def _cmd_bench(args: argparse.Namespace) -> int:
    from vlab.report.bench_pages import write_bench_report
    from vlab.workflows.bench import run_bench

    parts = tuple(x.strip() for x in args.parts.split(",") if x.strip())
    bad = [x for x in parts if x not in ("pareto", "stress", "skips", "speed")]
    if bad:
        raise ConfigError("--parts", ",".join(bad), "unknown part; allowed: pareto, stress, skips, speed")
    rec = run_bench(args.out, args.quick, parts, args.repeat, configs=args.configs)
    write_bench_report(args.out, rec)
    print(f"benchmarks done in {rec['wall_s']:.0f} s -> {args.out}/bench_report.pdf, {args.out}/*.csv")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="vlab", description="vlab: a virtual biphasic indentation laboratory")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run(sub)
    _add_sweep(sub)
    _add_calibrate(sub)
    _add_study(sub)
    _add_bench(sub)
    _add_synthesize(sub)
    _add_characterise(sub)
    _add_report(sub)
    return parser


def _on_sigterm(signum, frame):  # noqa: ARG001
    raise Interrupted(signum)


class _ProgressBar:
    """The solver's progress (:mod:`vlab.core.progress`) as one tqdm bar on the terminal: the
    simulated time of the current solve, shown once a solve has run for a second."""

    def __init__(self):
        self.bar = None
        self.last = 0.0
        self.solves = 0

    def __call__(self, t: float, t_end: float) -> None:
        from tqdm import tqdm

        if self.bar is None:
            self.bar = tqdm(
                total=t_end,
                desc="solve",
                file=sys.stderr,
                delay=1.0,
                leave=False,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| t = {n:.4g} of {total:.4g} s "
                "[{elapsed}<{remaining}]",
            )
        if t < self.last or t_end != self.bar.total:  # a new solve
            self.solves += 1
            self.bar.reset(total=t_end)
            self.bar.set_description(f"solve {self.solves + 1}", refresh=False)
            self.last = 0.0
        self.bar.update(max(0.0, t - self.last))
        self.last = t

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def main(argv: list[str] | None = None) -> int:
    """Run one command; the exit status: 0, 1 (a solve stopped), 2 (bad input), 130 / 143
    (interrupted by SIGINT / SIGTERM)."""
    from contextlib import ExitStack

    argv = list(sys.argv[1:] if argv is None else argv)
    in_main = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _on_sigterm) if in_main else None
    try:
        with ExitStack() as stack:
            from vlab.core import progress
            from vlab.io.output import command

            stack.enter_context(command(argv))
            if sys.stderr.isatty():
                bar = _ProgressBar()
                stack.callback(bar.close)
                stack.enter_context(progress.reporting(bar))
            args = build_parser().parse_args(argv)
            return args.func(args)
    except UsageError as exc:
        print(f"vlab: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except INPUT_ERRORS as exc:
        print(f"vlab: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except SolverError as exc:
        print(f"vlab: solver stopped, nothing written: {exc}", file=sys.stderr)
        return EXIT_SOLVER
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        note = getattr(exc, "note", "")
        print(f"vlab: interrupted, {note or 'nothing written'}", file=sys.stderr)
        return 128 + int(signum)
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":
    sys.exit(main())
