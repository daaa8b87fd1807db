"""Speed and memory goals, measured in fresh processes (whole commands)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd

from vlab.workflows.bench.common import CONFIGS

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
