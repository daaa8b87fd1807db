"""SYNTHETIC test data for the model-selection tests: vlab's rig run on a truth of the test's
choosing (a member of a candidate class), written as acquisition files.  The truth's menisci
follow the study's own rule from the truth disc (an assumption of these tests, so that a class
containing the truth can cover A, C and D)."""

from __future__ import annotations

from pathlib import Path

from vlab.io.config import override
from vlab.rig import TRACE_CHANNELS
from vlab.rig.measurements import CONFIGURATION_MENISCUS, volts_columns, write_measurement
from vlab.scenes import indentation as rig
from vlab.workflows.runner import resolve
from vlab.workflows.selection.predict import prediction_overrides

CONFIGS = Path(__file__).resolve().parents[1] / "rig_configs"
SCENES = {"A": "model_A.toml", "B": "model_B.toml", "C": "model_C.toml", "D": "model_D.toml"}


def truth_config(conf: str, level: float, truth: list[str], reduced: list[str], seed: int, noise: bool):
    base = [
        *reduced,
        *truth,
        f"load.level_N={level!r}",
        f"seed={seed}",
        f"instruments.noise={str(noise).lower()}",
    ]
    cfg, src = resolve(CONFIGS / SCENES[conf], base)
    if cfg["meniscus"]["present"]:
        men, _ = prediction_overrides(
            cfg["disc"], cfg["meniscus"]["material"].split("_")[0], "block_cut", "PU15"
        )
        cfg, src = resolve(CONFIGS / SCENES[conf], base + men)
    return cfg, src


def write_files(
    folder: Path, conf: str, level: float, truth: list[str], reduced: list[str], seed: int, noise: bool
):
    """One SYNTHETIC file of ``conf`` at ``level``; returns (path, the noise-free traces)."""
    cfg, src = truth_config(conf, level, truth, reduced, seed, noise)
    result = rig.run(cfg, src)
    meta = {
        "vlab_measurement": 1,
        "configuration": conf,
        "meniscus": CONFIGURATION_MENISCUS[conf],
        "level_N": level,
        "repeat": 1,
        "units": "volts",
        "rate_Hz": cfg["instruments"]["rate_Hz"],
        "synthetic": True,
        "description": "SYNTHETIC test data (tests/selection_data.py)",
    }
    if noise:
        data = result.tables["measured"][list(volts_columns())].reset_index(drop=True)
    else:  # the noise-free traces themselves, in engineering units
        meta["units"] = "engineering"
        data = result.traces[["t_s", *TRACE_CHANNELS]].reset_index(drop=True)
    path = write_measurement(folder / f"{conf}_{int(round(level * 1000)):04d}mN_r1.csv", meta, data)
    return path, result.traces


def scene_overrides(items: dict) -> list[str]:
    return [override(k, v) for k, v in items.items()]
