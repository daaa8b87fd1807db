"""Command-line interface: a thin layer over the Python API (:mod:`vlab.api`) and the workflows.

Errors a user can fix (command-line values, configuration, input files, output folder) print one
line naming the file, the key and the allowed range, and exit with status 2; every command-line
value is checked before any work.  A solve that stops prints one line and exits with status 1.
SIGINT and SIGTERM print one line and exit with 130 and 143: nothing is written (a sweep keeps
its finished runs and resumes).  On a terminal, long solves show a progress bar (tqdm);
otherwise each stage of a long command (a fit, a prediction, a sweep's run, a benchmark part)
prints one line with its elapsed time on standard error.  ``run`` and ``calibrate`` are
:func:`vlab.api.load_scene` / :meth:`vlab.api.Scene.run` and :func:`vlab.api.calibrate`.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from vlab.cli_args import UsageError, _int_in, _names, _Parser, _positive_float, _window
from vlab.core.errors import INPUT_ERRORS, ConfigError, Interrupted, SolverError
from vlab.core.ranges import CHI2_MAP, STARTS

EXIT_USAGE = 2
EXIT_SOLVER = 1  # the input was valid but the solver stopped (a step failed after its cut-backs)


def _add_set(p: argparse.ArgumentParser, help: str) -> None:
    """The repeatable ``--set KEY=VALUE`` of the commands that take scene overrides."""
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=help)


def _add_run(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a scene file (a virtual experiment or a verification case)")
    p.add_argument("scene", type=Path, help="scene TOML file")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: runs/<scene name>)")
    _add_set(p, "override a scene key by its dotted path, e.g. --set material.E_MPa=0.4")
    p.add_argument(
        "--sensitivities",
        default=None,
        type=_names,
        metavar="PATH[,PATH...]",
        help="material parameters whose trace sensitivities are computed along the solve "
        "(sensitivities.csv), e.g. disc.E_MPa,disc.k_mm4_Ns",
    )
    p.add_argument("--plot", action="store_true", help="also draw the traces into traces.png")
    p.set_defaults(func=_cmd_run)


def _cmd_run(args: argparse.Namespace) -> int:
    from vlab.api import load_scene

    out = args.out or Path("runs") / args.scene.stem
    sens = None
    if args.sensitivities is not None:
        sens = list(args.sensitivities)
    result = load_scene(args.scene, args.overrides).run(out, plot=args.plot, sensitivities=sens)
    print(f"{args.scene}:")
    print(result.summary(), end="")
    files = ", ".join(
        f"{out}/{n}" for n in ("traces.csv", *(["traces.png"] if args.plot else []), "run.json")
    )
    print(f"-> {files}")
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
    _add_set(p, "scene overrides applied before calibrating")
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
        "--starts",
        type=_int_in(int(STARTS.lo), int(STARTS.hi)),
        default=1,
        help="multi-start: number of initial guesses",
    )
    p.add_argument("--ci", action="store_true", help="profile-likelihood confidence intervals")
    p.add_argument(
        "--map",
        type=_int_in(int(CHI2_MAP.lo), int(CHI2_MAP.hi), zero=True),
        default=0,
        metavar="N",
        help="chi-square map on an N x N grid (two --vary parameters)",
    )
    p.add_argument(
        "--offsets",
        action="store_true",
        help="fit each channel's zero offset as a nuisance parameter (sensor zero drift)",
    )
    p.add_argument(
        "--columns",
        default=None,
        help="read --measured as plain CSV: vlab name=file column, e.g. t=time,P1=p1,V=lvdt "
        "(configuration and level from the scene)",
    )
    p.add_argument("--units", default=None, help="plain CSV units, e.g. P=Pa,V=um,t=ms or kPa,mm")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: runs/calibration)")
    p.set_defaults(func=_cmd_calibrate)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from vlab.api import calibrate

    out = args.out or Path("runs") / "calibration"
    columns = _pairs(args.columns, "--columns") if args.columns else None
    units = _pairs(args.units, "--units") if args.units else None
    fit = calibrate(
        args.scene,
        list(args.measured),
        list(args.vary),
        method=args.method,
        overrides=args.overrides,
        channels=args.channels,
        window=args.window,
        starts=args.starts,
        ci=args.ci,
        chi2_map=args.map,
        offsets=args.offsets,
        columns=columns,
        units=units,
        out=out,
    )
    print(fit.report(), end="")
    print(f"-> {out}/calibration.json, {out}/calibration_report.txt, {out}/calibration_traces.csv")
    return 0


def _pairs(text: str, option: str) -> dict[str, str]:
    from vlab.core.errors import MeasurementFileError
    from vlab.rig.imports import parse_pairs

    try:
        return parse_pairs(text, option)
    except MeasurementFileError as exc:
        raise ConfigError(option, text, str(exc)) from None


def _add_import(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "import", help="convert a plain CSV from another acquisition into vlab's measurement format"
    )
    p.add_argument("csv", type=Path, help="the CSV: a header row of column names, then numbers")
    p.add_argument("--configuration", required=True, choices=("A", "B", "C", "D"), help="the experiment")
    p.add_argument("--level", type=_positive_float, required=True, metavar="N", help="main-load level, N")
    p.add_argument("--columns", default=None, help="vlab name=file column, e.g. t=time,P1=p1,V=lvdt")
    p.add_argument("--units", default=None, help="the file's units, e.g. P=Pa,V=um,t=ms or kPa,mm")
    p.add_argument("--rate", type=_positive_float, default=None, metavar="HZ", help="resample to HZ")
    p.add_argument("--t0", type=float, default=0.0, metavar="S", help="the main load's start in the file, s")
    p.add_argument("--repeat", type=_int_in(1, 999), default=1)
    p.add_argument("--description", default="", help="free text kept in the header")
    p.add_argument("--out", type=Path, required=True, help="the measurement file to write")
    p.set_defaults(func=_cmd_import)


def _cmd_import(args: argparse.Namespace) -> int:
    from vlab.api import import_csv
    from vlab.io.folders import check_output_file
    from vlab.rig.measurements import MEASUREMENT_SIGNATURE

    check_output_file(args.out, ("a vlab measurement file", MEASUREMENT_SIGNATURE))  # never the input
    m = import_csv(
        args.csv,
        args.out,
        configuration=args.configuration,
        level_N=args.level,
        columns=_pairs(args.columns, "--columns") if args.columns else None,
        units=_pairs(args.units, "--units") if args.units else None,
        rate_Hz=args.rate,
        t0_s=args.t0,
        repeat=args.repeat,
        description=args.description,
    )
    chans = ", ".join(c for c in m.data.columns if c != "t_s")
    print(
        f"{args.csv}: {len(m.data)} samples at {m.meta['rate_Hz']:g} Hz, {chans}, configuration "
        f"{args.configuration}, {args.level:g} N -> {args.out}"
    )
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
    _add_set(p, "override a test's key: disc.* (both), steps.* (step test), permeameter.*, solver.*")
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default: runs/characterise_<material>)"
    )
    p.set_defaults(func=_cmd_characterise)


def _cmd_characterise(args: argparse.Namespace) -> int:
    from vlab.io.config import display_path
    from vlab.io.folders import OutputFolder, seal
    from vlab.workflows.characterise import RECORD, characterise, configs_for, write_characterisation

    disc = {"material": args.material} if args.material else {}
    configs_for(disc, args.overrides)  # every check before anything is made or written
    out = args.out or Path("runs") / f"characterise_{args.material or 'material'}"
    target = OutputFolder(out)
    ch = characterise(disc, args.overrides)
    from vlab.report.build import build_report_into

    with target.writing() as stage:  # the tests' folders, the record and the page: one transaction
        write_characterisation(stage, ch)
        build_report_into(stage, "characterisation.pdf", Path(out).resolve().name)
        seal(stage, RECORD)
    r = ch.record
    print(
        f"{r['label']}: E = {r['E_MPa']:.4g} MPa, k = {r['k_mm4_Ns']:.4g} +- {r['k_sd_mm4_Ns']:.2g} mm^4/Ns "
        f"({ch.wall_s:.1f} s) -> {display_path(out / RECORD)}, {display_path(out / 'characterisation.pdf')}"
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
    p = sub.add_parser(
        "report",
        help="a multi-page PDF report of a run, calibration, study, sweep or characterisation folder "
        "(nothing is solved)",
    )
    p.add_argument(
        "folder",
        type=Path,
        help="a folder of vlab run, calibrate, study, sweep or characterise "
        "(run.json, calibration.json, study.json, sweep.json, characterisation.json)",
    )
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
        "--quick", action="store_true", help="a smaller sweep (about 2 minutes instead of 10 on 2 cores)"
    )
    p.add_argument(
        "--parts",
        default="pareto,stress,skips,speed",
        help="comma-separated subset of pareto, stress, skips, speed ('' redraws the report of the "
        "parts an earlier bench left in --out)",
    )
    p.add_argument("--repeat", type=_int_in(1, 100), default=1, help="best of N timings")
    p.set_defaults(func=_cmd_bench)


def _cmd_bench(args: argparse.Namespace) -> int:
    from vlab.io.config import display_path
    from vlab.report.bench_pages import write_bench_report
    from vlab.workflows.bench import PARTS, run_bench

    parts = tuple(x.strip() for x in args.parts.split(",") if x.strip())
    bad = [x for x in parts if x not in PARTS]
    if bad:
        raise ConfigError("--parts", ",".join(bad), f"unknown part; allowed: {', '.join(PARTS)}")
    if not parts and not any((args.out / f"{p}.csv").is_file() for p in PARTS):
        raise ConfigError(
            "--parts",
            "",
            f"empty, and {display_path(args.out)} holds no earlier parts to report; "
            f"allowed: {', '.join(PARTS)}",
        )
    rec = run_bench(args.out, args.quick, parts, args.repeat, configs=args.configs, report=write_bench_report)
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
    _add_import(sub)
    return parser


def _on_sigterm(signum, frame):  # noqa: ARG001
    raise Interrupted(signum)


def main(argv: list[str] | None = None) -> int:
    """Run one command; the exit status: 0, 1 (a solve stopped), 2 (bad input), 130 / 143
    (interrupted by SIGINT / SIGTERM)."""
    from contextlib import ExitStack

    argv = list(sys.argv[1:] if argv is None else argv)
    in_main = threading.current_thread() is threading.main_thread()
    old_term = None
    try:  # the handler inside: once SIGTERM is caught, a Ctrl-C is too (the tests wait for it)
        if in_main:
            old_term = signal.signal(signal.SIGTERM, _on_sigterm)
        with ExitStack() as stack:
            from vlab.core import progress
            from vlab.io.output import command

            stack.enter_context(command(argv))
            if sys.stderr.isatty():  # a bar on a terminal, else one line per stage
                bar = progress.TerminalBar()
                stack.callback(bar.close)
                stack.enter_context(progress.reporting(bar, bar))
            else:
                stack.enter_context(progress.reporting(None, progress.StageLines()))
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
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":
    from vlab.__main__ import exit_as_module

    exit_as_module(main())
