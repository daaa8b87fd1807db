"""Helpers the workflows share: the scene-path lookup (vlab.rig.library.scene_value) and the
process pool (vlab.workflows.pool)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from vlab.core.errors import ScenePathError
from vlab.rig.library import material_parameters, scene_value
from vlab.workflows.pool import pmap
from vlab.workflows.runner import resolve

MODEL_B = Path(__file__).resolve().parents[1] / "rig_configs" / "model_B.toml"


@pytest.fixture(scope="module")
def cfg() -> dict:
    return resolve(MODEL_B, ['disc.material="PU15"', "disc.E_MPa=0.3"])[0]  # an elastic disc


def test_scene_value_reads_the_scene_then_the_library(cfg):
    assert scene_value(cfg, "disc.E_MPa") == 0.3  # set in the scene
    assert cfg["disc"]["k_mm4_Ns"] is None  # left null: the named material's value
    assert scene_value(cfg, "disc.k_mm4_Ns") == material_parameters(cfg["disc"]["material"])["k_mm4_Ns"]
    assert scene_value(cfg, "kind") == "indentation_rig"


@pytest.mark.parametrize(
    "path,level,where",
    [
        ("disc.G_MPa", "disc", "in [disc]"),
        ("disk.E_MPa", "", "at the top level"),
    ],
)
def test_scene_value_unknown_path_names_the_allowed_keys(cfg, path, level, where):
    with pytest.raises(ScenePathError) as err:
        scene_value(cfg, path)
    e = err.value
    assert (e.path, e.problem, e.level, e.where) == (path, "unknown", level, where)
    section = cfg["disc"] if level else cfg
    assert e.keys == tuple(section) and e.allowed == ", ".join(sorted(section))
    assert str(e) == f"unknown scene path {path!r}; allowed {where}: {e.allowed}"
    assert isinstance(e, KeyError) and isinstance(e, ValueError)


def test_scene_value_below_a_value_or_at_a_table(cfg):
    with pytest.raises(ScenePathError) as err:
        scene_value(cfg, "disc.E_MPa.x")
    assert err.value.keys is None and err.value.allowed == "nothing (a value)"
    with pytest.raises(ScenePathError) as err:
        scene_value(cfg, "disc")
    assert err.value.problem == "table" and err.value.keys == tuple(cfg["disc"])
    assert "is a table of the scene, not a value; e.g. disc." in str(err.value)


def _pid_and_square(x: int) -> tuple[int, int]:
    return os.getpid(), x * x


@pytest.mark.parametrize("start_method", ["fork", "spawn"])
def test_pmap_keeps_the_order_and_runs_serially_for_one_worker(start_method):
    items = list(range(7))
    serial = pmap(_pid_and_square, items, 1, start_method)
    assert [r[1] for r in serial] == [x * x for x in items] and {r[0] for r in serial} == {os.getpid()}
    pooled = pmap(_pid_and_square, items, 2, start_method)
    assert [r[1] for r in pooled] == [x * x for x in items]
    assert os.getpid() not in {r[0] for r in pooled}
    assert pmap(_pid_and_square, [3], 4, start_method) == [(os.getpid(), 9)]  # one item: no pool


def _blas_threads(_x) -> list[int]:
    import numpy  # noqa: F401  (its BLAS loaded in a spawned worker too)
    from threadpoolctl import threadpool_info

    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


@pytest.mark.parametrize("start_method", ["fork", "spawn"])
def test_a_pool_worker_runs_its_blas_on_one_thread(start_method):
    """The pool's processes fill the cores; each worker's BLAS is limited to one thread (its
    own threads contended for the cores: vlab.workflows.pool.WORKER_BLAS_THREADS)."""
    from vlab.workflows.pool import WORKER_BLAS_THREADS

    for threads in pmap(_blas_threads, [0, 1], 2, start_method):
        assert threads and set(threads) == {WORKER_BLAS_THREADS}
