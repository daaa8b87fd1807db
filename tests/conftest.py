"""Shared helpers: shipped scenes, runs through the library API, errors against analytic solutions."""

from __future__ import annotations

from pathlib import Path

import pytest

from vlab.scenes.verification import analytic_errors as compute_errors  # noqa: F401
from vlab.scenes.verification import analytic_reference as reference  # noqa: F401
from vlab.scenes.verification import moduli  # noqa: F401
from vlab.workflows.runner import execute, resolve

ROOT = Path(__file__).resolve().parents[1]
VERIFICATION = ROOT / "rig_configs" / "verification"

# the small sweep of the sweep and sweep-report tests: 2 x 2 runs of the confined ramp creep
CREEP_SWEEP_SCENE = VERIFICATION / "confined_ramp_creep.toml"
CREEP_SWEEP_TIMES = [10.0, 150.0, 200.0, 1000.0, 4200.0]  # the ramp ends at 200 s, the record at 4200 s
CREEP_SWEEP = f"""
base = "{CREEP_SWEEP_SCENE.as_posix()}"
mode = "factorial"
description = "E and k of the confined creep"
[fixed]
"output.n_times" = 50
[parameters]
"material.E_MPa" = {{ values = [0.4, 0.5] }}
"material.k_mm4_Ns" = {{ factors = [1.0, 2.0] }}
[output]
times_s = {CREEP_SWEEP_TIMES}
"""


# the failing sweep of the sweep and sweep-report tests: one at a time in nu; the run at
# FAILING_NU is made to fail in its solve (input the scene refuses stops a sweep before any run)
FAILING_NU = 0.45
CREEP_FAILING_SWEEP = f"""
base = "{CREEP_SWEEP_SCENE.as_posix()}"
mode = "one_at_a_time"
[fixed]
"output.n_times" = 50
[parameters]
"material.nu" = [0.1, 0.3, {FAILING_NU}]
[output]
times_s = [200.0, 4200.0]
"""


def failing_at_nu(execute):
    """``runner.execute`` whose confined-compression solve fails at nu = FAILING_NU."""
    from vlab.core.errors import SolverError

    def diverging(cfg, source):
        if cfg["kind"] == "confined_compression" and cfg["material"]["nu"] == FAILING_NU:
            raise SolverError("no convergence at t = 12 s")
        return execute(cfg, source)

    return diverging


def run_scene(name: str, *overrides: str):
    """Run a shipped verification scene with ``--set``-style overrides; return (config, output)."""
    cfg, source = resolve(VERIFICATION / name, list(overrides))
    return cfg, execute(cfg, source)


@pytest.fixture
def tmp_out(tmp_path: Path) -> Path:
    return tmp_path / "out"


def pytest_collection_modifyitems(config, items):
    """Tests marked ``reference`` (minutes each) run only when asked for: ``-m reference``."""
    if "reference" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="minutes on 2 cores (a reference check): run with -m reference")
    for item in items:
        if item.get_closest_marker("reference") is not None:
            item.add_marker(skip)
