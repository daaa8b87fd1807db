"""Golden traces: the regression guard of refactors that must not change the physics.

The traces (and, for the rig, ``contact.csv`` and ``measured.csv``) of models B, G, J and K and
of every shipped verification scene are stored in ``tests/golden/*.npz`` (one compressed file per scene, one
float64 array per column).  ``tests/test_golden.py`` recomputes them and compares to
:data:`REL_TOL` of each column's largest magnitude.

When the physics changes on purpose, regenerate them and say why in the commit message::

    .venv/bin/python -m tests.golden.goldens
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
RIG = ("model_B", "model_G", "model_J", "model_K")
VERIFICATION = ("confined_creep", "confined_ramp_creep", "confined_relaxation", "unconfined_relaxation")
_V = ROOT / "rig_configs" / "verification"
# name -> (scene file, --set overrides); the variants cover the adaptive step control, Newton's
# method (strain-dependent permeability) and a viscoelastic solid in a verification kind
SCENES: dict[str, tuple[Path, list[str]]] = {
    **{name: (ROOT / "rig_configs" / f"{name}.toml", []) for name in RIG},
    **{name: (_V / f"{name}.toml", []) for name in VERIFICATION},
    "model_F_adaptive": (ROOT / "rig_configs" / "model_F.toml", ["solver.local_tolerance=1e-2"]),
    "confined_creep_adaptive": (
        _V / "confined_creep.toml",
        ["solver.local_tolerance=1e-3", 'solver.time_integration="bdf2"'],
    ),
    "confined_creep_newton": (
        _V / "confined_creep.toml",
        ['material.permeability="exponential"', "material.M=5.0", 'solver.time_integration="bdf2"'],
    ),
    "unconfined_maxwell_adaptive": (
        _V / "unconfined_relaxation.toml",
        [
            'material.solid="maxwell"',
            "material.E0_MPa=0.3",
            "material.E1_MPa=0.2",
            "material.tau1_s=50.0",
            'solver.time_integration="bdf2"',
            "solver.local_tolerance=1e-3",
        ],
    ),
}
# The tolerance covers the round-off of the BLAS kernels a CPU selects (SuperLU and numpy's
# contractions call them), not any change of the computation.  Measured, with the same code and
# packages (numpy 2.4.6, scipy 1.17.1): the goldens passed at 1e-12 on the machines of the
# earlier sessions, which made them; on an AMD EPYC (AVX2) they differ by up to 1.7e-12 of a
# column's scale with OpenBLAS's Haswell and Zen kernels, 2.7e-12 with Sandybridge's and 2.4e-12
# with Nehalem's (OPENBLAS_CORETYPE=...).  1e-12 failed there (model B's P4,
# confined_creep_newton's u_top); 1e-10 is 40x the largest of those and still 10^7 below the
# discretisation error, so a changed step, tolerance or formula (1e-8 and up) is caught.
REL_TOL = 1e-10


def compute(name: str) -> dict[str, np.ndarray]:
    """The golden arrays of one scene: ``traces/<column>`` and ``contact/<column>``."""
    from vlab.workflows.runner import execute, resolve

    path, overrides = SCENES[name]
    cfg, source = resolve(path, overrides)
    run = execute(cfg, source)
    tables = {"traces": run.traces}
    for extra in ("contact", "measured"):  # the rig's contact table and its acquisition (seeded noise)
        if extra in run.tables:
            tables[extra] = run.tables[extra]
    out = {}
    for table, df in tables.items():
        for col in df.columns:
            out[f"{table}/{col}"] = df[col].to_numpy(dtype=float)
    return out


def path_of(name: str) -> Path:
    return HERE / f"{name}.npz"


def load(name: str) -> dict[str, np.ndarray]:
    with np.load(path_of(name)) as z:
        return {k: z[k] for k in z.files}


def main(argv: list[str]) -> int:
    names = argv or list(SCENES)
    for name in names:
        np.savez_compressed(path_of(name), **compute(name))
        print(f"{path_of(name).relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
