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
