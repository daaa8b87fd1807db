"""Benchmarks: run time against error, stability stress tests, and the cost of what is skipped.

``vlab bench [--quick] [--out DIR] [--configs rig_configs]`` runs the scene files of the configs
folder (the verification scenes in its ``verification/`` subfolder, models B, F and G and the
study) and writes, in DIR:

* ``pareto.csv``: wall time against error for the verification scenes
  (error against the analytical solutions) and for models F and G (error against a heavily
  refined reference run), over mesh levels x step counts x integrators and the
  accuracy-driven mode; the Pareto front and the default settings marked;
* ``stress.csv``: the stability stress tests and their outcomes;
* ``skips.csv``: each skip measured on and off in the same run;
* ``speed.csv``: the speed and memory goals of the issue, measured in fresh processes;
* ``bench.json`` (everything, with versions).

The command then draws ``bench_report.pdf`` (the tables and figure) and ``pareto.pdf`` from the
record with :mod:`vlab.report.bench_pages`: this module measures and draws nothing.

A benchmark measures; tests check correctness.  Times are best of ``repeat`` runs on
whatever machine runs it (see ``bench.json`` for the platform).
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from vlab.core.errors import ConfigError
from vlab.io.output import check_writable, versions, write_csv, write_json
from vlab.rig import P_CHANNELS
from vlab.scenes.verification import analytic_errors
from vlab.workflows.runner import execute, resolve, timed_run

CONFIGS = Path("rig_configs")  # the default scene folder, relative to the working directory
PARTS = ("pareto", "stress", "skips", "speed")


# ---------------------------------------------------------------- errors


def verification_error(cfg: dict, traces: pd.DataFrame) -> float:
    """Max error over the history against the analytical solution, relative to the equilibrium."""
    return max(analytic_errors(cfg, traces).values())


def rig_error(traces: pd.DataFrame, ref: pd.DataFrame) -> float:
    """Max error of P1-P4 (relative to the reference's P1 peak) and V (to its final value)."""
    p_scale = ref["P1_kPa"].abs().max()
    e = [np.max(np.abs(traces[c] - ref[c])) / p_scale for c in P_CHANNELS]
    e.append(np.max(np.abs(traces["V_mm"] - ref["V_mm"])) / abs(ref["V_mm"].iloc[-1]))
    return float(max(e))


# ---------------------------------------------------------------- Pareto sweep


def _sweep_settings(steps: tuple[int, ...], tols: tuple[float, ...]) -> list[tuple]:
    """(mode, override, value) triples: fixed step counts, tolerances and the default."""
    out = [("steps", f"solver.steps_per_level={s}", s) for s in steps]
    out += [("tolerance", f"solver.tolerance={tol}", tol) for tol in tols]
    return out + [("default", None, None)]


def _point(path: Path, case: str, refine: int, ti: str, setting: tuple, base: list[str], repeat: int,
           error, is_default: bool) -> dict:
    """One point of the Pareto sweep: run, time, measure its error."""
    mode, over, value = setting
    o = base + [f"solver.refine={refine}", f'solver.time_integration="{ti}"'] + ([over] if over else [])
    cfg, out, wall = timed_run(path, o, repeat)
    _progress(f"pareto {case} refine {refine} {ti} {mode} {value}: {wall:.2f} s")
    return {"case": case, "refine": refine, "integrator": ti, "mode": mode, "setting": value,
            "steps": out.stats.steps, "factorizations": out.stats.factorizations, "wall_s": wall,
            "error": error(cfg, out.traces), "default": mode == "default" and is_default}


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _pareto_scenes(quick: bool) -> list[str]:
    return (["confined_creep.toml", "unconfined_relaxation.toml"] if quick else
            ["confined_creep.toml", "confined_ramp_creep.toml", "confined_relaxation.toml",
             "unconfined_relaxation.toml"])


def pareto(quick: bool = False, repeat: int = 1, configs: Path = CONFIGS) -> pd.DataFrame:
    rows = []
    integrators = ("backward_euler", "bdf2")
    verification = configs / "verification"
    scenes = _pareto_scenes(quick)
    tols = (1e-3,) if quick else (1e-2, 1e-3, 1e-4)
    for scene in scenes:
        default_ti = cfg_default_integrator(scene, configs)
        for refine in (0, 1) if quick else (0, 1, 2):
            for ti in integrators:
                steps = (16, 128) if ti == "backward_euler" else (2, 8)
                for setting in _sweep_settings(steps, tols):
                    rows.append(_point(verification / scene, scene.removesuffix(".toml"), refine, ti, setting,
                                       [], repeat, verification_error, refine == 0 and ti == default_ti))
    for model in ("model_F.toml", "model_G.toml"):
        quiet = ["instruments.noise=false"]
        _, ref_out, _ = timed_run(configs / model, quiet + [f"solver.refine={1 if quick else 2}",
                                                         "solver.time_refine=2"])
        ref = ref_out.traces
        for refine in (0, 1):
            for ti in integrators:
                for setting in _sweep_settings((4,) if quick else (2, 8), tols[:2]):
                    rows.append(_point(configs / model, model.removesuffix(".toml"), refine, ti, setting,
                                       quiet, repeat, lambda cfg, tr, ref=ref: rig_error(tr, ref),
                                       refine == 0 and ti == "bdf2"))
    return mark_pareto(pd.DataFrame(rows))


def mark_pareto(df: pd.DataFrame) -> pd.DataFrame:
    """Add a ``pareto`` column: per case, True where no other point is at once faster and more
    accurate (walking the points by wall time, a point is on the front if it beats every faster one)."""
    df = df.copy()
    df["pareto"] = False
    for _, g in df.groupby("case"):
        best = np.inf
        for idx, r in g.sort_values("wall_s", kind="stable").iterrows():
            if r["error"] < best:
                df.loc[idx, "pareto"] = True
                best = r["error"]
    return df


def cfg_default_integrator(scene: str, configs: Path = CONFIGS) -> str:
    cfg, _ = resolve(configs / "verification" / scene, [])
    return cfg["solver"]["time_integration"]


# ---------------------------------------------------------------- stress tests


def _pressure_check(
    traces: pd.DataFrame, cols: list[str], bound_frac: float, cap: float | None
) -> tuple[bool, str]:
    vals = traces[cols].to_numpy()
    if not np.all(np.isfinite(vals)):
        return False, "non-finite outputs"
    peak = np.abs(vals).max()
    low = vals.min()
    msg = f"min/peak = {low / peak:+.2e}" if peak else "no pressure"
    ok = low >= -bound_frac * peak
    if cap is not None:
        over = vals.max() / cap - 1
        msg += f", max/applied - 1 = {over:+.2e}"
        ok &= over <= 1e-9
    return bool(ok), msg


def stress(quick: bool = False, configs: Path = CONFIGS) -> pd.DataFrame:
    rows = []

    def case(name: str, path: Path, over: list[str], check):
        t0 = time.perf_counter()
        try:
            cfg, out, _ = timed_run(path, over)
            ok, msg = check(cfg, out)
            outcome = "converged" if ok else "converged, bound violated"
        except Exception as exc:  # a clear diagnostic is an acceptable outcome; say which
            ok, msg, outcome = False, f"{type(exc).__name__}: {exc}", "stopped"
            out = None
        _progress(f"stress {name}: {outcome} ({msg})")
        rows.append(
            {
                "case": name,
                "overrides": " ".join(over),
                "outcome": outcome,
                "passes": ok,
                "detail": msg,
                "wall_s": time.perf_counter() - t0,
                "steps": out.stats.steps if out is not None else None,
            }
        )

    creep = configs / "verification" / "confined_creep.toml"
    for rel in (1e-8, 1e-6, 1e-4, 1e-2):
        case(
            f"first step {rel:g} Tc",
            creep,
            [f"solver.first_step_rel={rel}", 'solver.time_integration="bdf2"'],
            lambda cfg, out: _pressure_check(out.traces, ["p_bottom_MPa"], 0.01, cfg["load"]["target"]),
        )
    unconf = configs / "verification" / "unconfined_relaxation.toml"
    for k in (1e-4, 1e4) if quick else (1e-4, 1e-2, 1.0, 1e2, 1e4):
        case(
            f"permeability {k:g} (8 decades)",
            unconf,
            [f"material.k_mm4_Ns={k}", 'solver.time_integration="bdf2"'],
            lambda cfg, out: (
                bool(np.isfinite(out.traces.to_numpy()).all()),
                f"F end {out.traces['F_N'].iloc[-1]:.4g} N",
            ),
        )
    for nu in (0.0, 0.499) if quick else (0.0, 0.2, 0.45, 0.49, 0.499):
        case(
            f"nu = {nu}",
            unconf,
            [f"material.nu={nu}", 'solver.time_integration="bdf2"'],
            lambda cfg, out: (
                bool(np.isfinite(out.traces.to_numpy()).all()),
                f"F(0+) {out.traces['F_N'].iloc[0]:.4g} N",
            ),
        )
    g = configs / "model_G.toml"
    pcols = list(P_CHANNELS)
    for factor in (1000.0,) if quick else (0.1, 10.0, 100.0, 1000.0):
        case(
            f"meniscus / disc stiffness {factor:g}",
            g,
            [f"meniscus.E_MPa={0.4 * factor}", "instruments.noise=false"],
            lambda cfg, out: _pressure_check(out.traces, pcols, 0.05, None),
        )
    f = configs / "model_F.toml"
    for level in (15.0,) if quick else (5.0, 15.0):
        case(
            f"load {level:g} N (local strain)",
            f,
            [f"load.level_N={level}", "instruments.noise=false"],
            lambda cfg, out: _pressure_check(out.traces, pcols, 0.05, None),
        )
    for nu in (0.0, 0.49):
        case(
            f"rig nu = {nu}",
            f,
            [f"disc.nu={nu}", "instruments.noise=false"],
            lambda cfg, out: _pressure_check(out.traces, pcols, 0.05, None),
        )
    return pd.DataFrame(rows)


# ---------------------------------------------------------------- skips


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


# ---------------------------------------------------------------- speed and memory goals

# Peak memory from /proc/self/status VmHWM (this process's own address space): on Linux
# getrusage's ru_maxrss also counts the parent's memory at the fork before exec, which made
# every job look as big as the benchmark process itself (930 MB instead of 160 MB).
SPEED_SCRIPT = """
import resource, sys, time, json
t0 = time.perf_counter()
from vlab.cli import main
rc = main(sys.argv[1:])
wall = time.perf_counter() - t0
try:
    with open("/proc/self/status") as f:
        mb = next(int(l.split()[1]) for l in f if l.startswith("VmHWM")) / 1024
except (OSError, StopIteration):
    mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"rc": rc, "wall_s": wall, "max_rss_MB": mb}))
"""


def speed(out_dir: Path, quick: bool = False, configs: Path = CONFIGS) -> pd.DataFrame:
    jobs = [
        (
            "virtual experiment (model B)",
            ["run", str(configs / "model_B.toml"), "--out", str(out_dir / "B")],
            1.0,
            300,
        ),
        (
            "virtual experiment (model G)",
            ["run", str(configs / "model_G.toml"), "--out", str(out_dir / "G")],
            3.0,
            300,
        ),
    ]
    if not quick:
        jobs.append(
            (
                "study (calibration, 3 predictions)",
                ["study", str(configs / "study.toml"), "--out", str(out_dir / "study")],
                180.0,
                1024,
            )
        )
    rows = []
    for name, argv, goal_s, goal_mb in jobs:
        r = subprocess.run(
            [sys.executable, "-c", SPEED_SCRIPT, *argv],
            capture_output=True,
            text=True,
            env={**os.environ, "PYTHONHASHSEED": "0"},
        )
        try:
            rec = json.loads(r.stdout.strip().splitlines()[-1])
        except (IndexError, json.JSONDecodeError):
            rec = {
                "rc": r.returncode,
                "wall_s": float("nan"),
                "max_rss_MB": float("nan"),
                "error": r.stderr[-500:],
            }
        rows.append(
            {
                "job": name,
                "wall_s": rec["wall_s"],
                "goal_s": goal_s,
                "meets_time": rec["wall_s"] <= goal_s,
                "max_rss_MB": rec["max_rss_MB"],
                "goal_MB": goal_mb,
                "meets_memory": rec["max_rss_MB"] <= goal_mb,
                "exit": rec["rc"],
            }
        )
    return pd.DataFrame(rows)


# ---------------------------------------------------------------- the whole benchmark


def needed_scene_files(parts: tuple[str, ...], quick: bool = False) -> list[str]:
    """The files of the configs folder that ``parts`` run, relative to it."""
    need = {
        "pareto": [f"verification/{s}" for s in _pareto_scenes(quick)] + ["model_F.toml", "model_G.toml"],
        "stress": ["verification/confined_creep.toml", "verification/unconfined_relaxation.toml",
                   "model_G.toml", "model_F.toml"],
        "skips": ["model_F.toml", "model_G.toml", "verification/unconfined_relaxation.toml"],
        "speed": ["model_B.toml", "model_G.toml"] + ([] if quick else ["study.toml"]),
    }
    return list(dict.fromkeys(f for part in PARTS if part in parts for f in need[part]))


def check_configs(configs: Path | str, parts: tuple[str, ...], quick: bool = False) -> Path:
    """``configs`` if it is a folder holding every scene file ``parts`` need, else a ConfigError
    naming the folder and the missing files."""
    configs = Path(configs)
    files = needed_scene_files(parts, quick)
    if not files:
        return configs
    if not configs.is_dir():
        raise ConfigError(str(configs), "", "not a folder; the benchmarks run the scene files in it "
                          "(give the scene folder with --configs DIR)")
    missing = [f for f in files if not (configs / f).is_file()]
    if missing:
        raise ConfigError(str(configs), "", f"missing scene file(s) that the benchmark parts "
                          f"{', '.join(p for p in PARTS if p in parts)} run: {', '.join(missing)}")
    return configs


def run_bench(
    out_dir: Path | str,
    quick: bool = False,
    parts: tuple[str, ...] = PARTS,
    repeat: int = 1,
    configs: Path | str = CONFIGS,
) -> dict:
    """Run the benchmark ``parts`` on the scene files in ``configs``; write each part's CSV and
    ``bench.json`` into ``out_dir`` and return the record (``results``: each part's rows, also
    those of earlier runs of parts not rerun).  Draws nothing: :mod:`vlab.report.bench_pages`
    turns the record into ``bench_report.pdf`` and ``pareto.pdf``."""
    configs = check_configs(configs, parts, quick)
    out = check_writable(Path(out_dir))
    t0 = time.perf_counter()
    runners = {
        "pareto": lambda: pareto(quick, repeat, configs),
        "stress": lambda: stress(quick, configs),
        "skips": lambda: skips(repeat=max(repeat, 2), configs=configs),
        "speed": lambda: speed(out / "speed_runs", quick, configs),
    }
    results: dict[str, pd.DataFrame] = {}
    failures: dict[str, str] = {}
    for name in runners:
        if name in parts:
            try:  # each part is written when it is done; a failing part does not lose the others
                results[name] = runners[name]()
                write_csv(out / f"{name}.csv", results[name].fillna(""))
            except Exception as exc:
                failures[name] = f"{type(exc).__name__}: {exc}"
                _progress(f"part {name} failed: {failures[name]}")
        elif (out / f"{name}.csv").exists():  # earlier results of parts not rerun go into the report
            results[name] = pd.read_csv(out / f"{name}.csv")
    rec = {
        "versions": versions(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "quick": quick,
        "configs": str(configs),
        "wall_s": time.perf_counter() - t0,
        "results": {k: v.to_dict(orient="records") for k, v in results.items()},
        "failures": failures,
        "max_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    write_json(out / "bench.json", rec)
    return rec
