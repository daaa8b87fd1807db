"""Speed and memory goals of the speed issue, measured as a user meets them: whole commands in
fresh processes (interpreter start, imports, work, exit), the median wall time of several runs
and the peak memory of the slowest.

Besides the whole-command times two ratios are measured, because the machine's load scales
them less than the wall times: the cost of trace sensitivities (CPU time of a run with
``--sensitivities`` for n parameters over a plain run of the same scene, start-up included in
both; expectation 1 + 0.3 n) and a calibration's cost in *forward-solve equivalents* (its CPU
time beyond start-up, process-pool workers included, over that of one plain run of the same
scene; goal 8).

A first row measures the machine's floor as the speed issue defines it, a fresh Python that
imports numpy and scipy.sparse.linalg and does nothing else (about 0.5 s on the 2-core machine
the goals were set on), so that a table from another machine can be read against the goals.

The commands run as under a default Python: with their bytecode cached (the package is compiled
once before the first measurement, and ``PYTHONDONTWRITEBYTECODE`` is dropped from the children's
environment).  Where that variable is set, as on the machine these goals were measured on, every
start compiles vlab's modules from source again: about 0.15 s more per command.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

from vlab.workflows.bench.common import CONFIGS

# Peak memory of the largest process: the command's own from /proc/self/status VmHWM (on
# Linux its getrusage ru_maxrss also counts the benchmark's memory at the fork before exec,
# which made every job look as big as the benchmark process itself: 930 MB instead of 160 MB),
# or its largest pool worker's (ru_maxrss of the waited-for children: a forked worker's
# includes the pages it shares with the command, so it is never below what it inherited),
# whichever is larger; the study solves its biggest mesh on a worker.  The script is what
# the ``vlab`` entry point runs; the wall time is taken outside the process.
SPEED_SCRIPT = """
import json, resource, sys
from vlab.cli import main
try:
    rc = main(sys.argv[1:])
except SystemExit as exc:  # --help exits through argparse
    rc = exc.code or 0
try:
    with open("/proc/self/status") as f:
        mb = next(int(l.split()[1]) for l in f if l.startswith("VmHWM")) / 1024
except (OSError, StopIteration):
    mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
mb = max(mb, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)  # its pool workers
who = (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)  # pool workers count too
cpu = sum(r.ru_utime + r.ru_stime for r in map(resource.getrusage, who))
print(json.dumps({"rc": rc, "max_rss_MB": mb, "cpu_s": cpu}))
"""

# the floor: the same record as SPEED_SCRIPT's, of a process that only imports what any solve needs
FLOOR_SCRIPT = SPEED_SCRIPT.replace("from vlab.cli import main", "import numpy, scipy.sparse.linalg").replace(
    "rc = main(sys.argv[1:])", "rc = 0"
)
FLOOR_JOB = "floor: python, numpy, scipy.sparse.linalg (0.5 s where the goals were set)"
HELP_COMMANDS = ("run", "calibrate", "study", "sweep", "report", "bench", "synthesize", "characterise")
SENSITIVITY_PARAMETERS = "disc.E_MPa,disc.k_mm4_Ns"
CALIBRATION_SET = ['disc.material="PU15"', 'load.model="balance_arm"']  # the README's calibration


def _environment() -> dict[str, str]:
    """The children's environment: the caller's, with bytecode caching as Python's default."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    return {**env, "PYTHONHASHSEED": "0"}


def compile_package() -> None:
    """Write vlab's bytecode cache (what the first import of a default Python does)."""
    import vlab

    subprocess.run(
        [sys.executable, "-m", "compileall", "-q", str(Path(vlab.__file__).parent)],
        env=_environment(),
        capture_output=True,
    )


def _measure(argv: list[str], repeats: int, script: str = SPEED_SCRIPT) -> dict:
    """Median wall time (s) of ``repeats`` fresh processes running ``vlab argv`` (or another
    ``script`` with the same record); the largest peak memory (MB) and the median CPU time (s);
    the last exit status and error text."""
    return _measure_together([argv], repeats, script)[0]


def _measure_together(argvs: list[list[str]], repeats: int, script: str = SPEED_SCRIPT) -> list[dict]:
    """:func:`_measure` of several commands with their runs interleaved (a, b, a, b, ...), so
    that a change of the machine's load while they run reaches all of them alike; the ratios
    of their CPU times are what the sensitivity and solve-equivalent goals compare.  Each dict
    also holds ``cpu_runs``, the CPU time of every run in order."""
    runs: list[dict] = [{"walls": [], "cpus": [], "mbs": [], "rec": {"rc": None}, "err": ""} for _ in argvs]
    for _ in range(repeats):
        for argv, acc in zip(argvs, runs):
            if acc["err"]:
                continue
            t0 = time.perf_counter()
            r = subprocess.run(
                [sys.executable, "-c", script, *argv],
                capture_output=True,
                text=True,
                env=_environment(),
            )
            wall = time.perf_counter() - t0
            try:
                acc["rec"] = json.loads(r.stdout.strip().splitlines()[-1])
            except (IndexError, json.JSONDecodeError):
                acc["rec"], acc["err"] = {"rc": r.returncode}, r.stderr[-300:]
                continue
            acc["walls"].append(wall)
            acc["cpus"].append(acc["rec"]["cpu_s"])
            acc["mbs"].append(acc["rec"]["max_rss_MB"])
    nan = float("nan")
    return [
        {
            "wall_s": statistics.median(a["walls"]) if a["walls"] and not a["err"] else nan,
            "cpu_s": statistics.median(a["cpus"]) if a["cpus"] and not a["err"] else nan,
            "max_rss_MB": max(a["mbs"]) if a["mbs"] and not a["err"] else nan,
            "exit": a["rec"]["rc"],
            "error": a["err"],
            "cpu_runs": a["cpus"],
        }
        for a in runs
    ]


def _median_ratio(a: list[float], b: list[float], minus: float = 0.0) -> float:
    """The median over rounds of (a - minus) / (b - minus), runs paired by round."""
    pairs = [(x - minus) / (y - minus) for x, y in zip(a, b)]
    return statistics.median(pairs) if pairs else float("nan")


def _row(job: str, m: dict, goal_s: float | None = None, goal_mb: float | None = None, **extra) -> dict:
    return {
        "job": job,
        "wall_s": m["wall_s"],
        "goal_s": goal_s,
        "meets_time": None if goal_s is None else bool(m["wall_s"] <= goal_s),
        "cpu_s": m["cpu_s"],
        "max_rss_MB": m["max_rss_MB"],
        "goal_MB": goal_mb,
        "meets_memory": None if goal_mb is None else bool(m["max_rss_MB"] <= goal_mb),
        "exit": m["exit"],
        **extra,
    }


def speed(out_dir: Path, quick: bool = False, configs: Path = CONFIGS) -> pd.DataFrame:
    """One row per goal (whole process: median of 3 runs, 1 in quick mode and for the studies)."""
    n = 1 if quick else 3
    out_dir.mkdir(parents=True, exist_ok=True)
    compile_package()
    start = _measure(["--help"], n)  # the interpreter and vlab.cli
    rows = [_row(FLOOR_JOB, _measure([], n, FLOOR_SCRIPT)), _row("vlab --help", start, 0.25)]
    helps = [_measure([c, "--help"], n) for c in HELP_COMMANDS]
    slowest = max(helps, key=lambda m: m["wall_s"])
    rows.append(_row("every vlab COMMAND --help (slowest)", slowest, 0.25))
    scenes = {
        "F": configs / "model_F.toml",
        "B": configs / "model_B.toml",
        "verification": configs / "verification" / "confined_creep.toml",
    }
    goals = {"F": 1.0, "B": 1.2, "verification": 0.7}
    for name, path in scenes.items():
        folder = out_dir / f"run_{name}"
        m = _measure(["run", str(path), "--out", str(folder)], n)
        rows.append(_row(f"vlab run {path.name}", m, goals[name]))
    # the README's calibration scene: plain, with sensitivities, and the calibration itself, their
    # runs interleaved; the ratios are medians over the rounds of the ratios within a round
    over = [a for s in CALIBRATION_SET for a in ("--set", s)]
    plain_argv = ["run", str(scenes["F"]), "--out", str(out_dir / "run_F_cal"), *over]
    sens_argv = [*plain_argv[:3], str(out_dir / "run_F_sens"), *over]
    sens_argv += ["--sensitivities", SENSITIVITY_PARAMETERS]
    meas = configs.parent / "measurements"
    files = [meas / "B_1500mN_r1.csv", meas / "B_1500mN_r2.csv"]
    cal_folder = out_dir / "calibrate"
    cal_argv = ["calibrate", "--scene", str(scenes["F"]), "--measured", ",".join(map(str, files))]
    cal_argv += ["--vary", SENSITIVITY_PARAMETERS, *over, "--out", str(cal_folder)]
    calibrate = all(f.exists() for f in files)
    measured = _measure_together([plain_argv, sens_argv, *([cal_argv] if calibrate else [])], n)
    plain, sens = measured[0], measured[1]
    rows.append(
        _row(
            "vlab run (calibration scene) --sensitivities E, k",
            sens,
            ratio_to_plain=_median_ratio(sens["cpu_runs"], plain["cpu_runs"]),
            expected_ratio=1 + 0.3 * 2,
        )
    )
    start_cpu = start["cpu_s"]
    if calibrate:
        m = measured[2]
        extra = {}
        if (cal_folder / "calibration.json").exists():
            rec = json.loads((cal_folder / "calibration.json").read_text())
            extra = {
                "forward_solves": rec["forward_solves"],
                "solve_equivalents": _median_ratio(m["cpu_runs"], plain["cpu_runs"], start_cpu),
                "goal_equivalents": 8,
            }
        rows.append(_row("vlab calibrate E, k on B (two repeats)", m, 5.0, **extra))
    if not quick:
        study = out_dir / "study"
        rows.append(
            _row(
                "vlab study study.toml",
                _measure(["study", str(configs / "study.toml"), "--out", str(study)], 1),
                30.0,
                600,
            )
        )
        report = ["report", str(study), "--out", str(out_dir / "study.pdf")]
        rows.append(_row("vlab report (study)", _measure(report, 1), 15.0))
        classes = configs / "study_classes.toml"  # the model-class study (issue 14), once: ~1.5 min
        if classes.exists():
            argv = ["study", str(classes), "--out", str(out_dir / "study_classes")]
            rows.append(_row("vlab study study_classes.toml (four classes)", _measure(argv, 1), 90.0))
    report = ["report", str(out_dir / "run_B"), "--out", str(out_dir / "run_B.pdf")]
    rows.append(_row("vlab report (run of B)", _measure(report, n), 5.0))
    return pd.DataFrame(rows)
