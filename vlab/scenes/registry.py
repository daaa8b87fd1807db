"""The registry of scene kinds: what a scene file's ``kind`` may name.

A kind is one :class:`SceneKind` added to :data:`KINDS` by the module that implements it (one
registration line); the runner validates a scene against ``kind.schema()``, runs
``kind.run(config, source)`` and the report draws the page set named ``kind.report``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from vlab.core.registry import Registry

if TYPE_CHECKING:
    from vlab.scenes.common import Estimate, RunResult


@dataclass(frozen=True)
class SceneKind:
    """A scene kind: ``name`` (the ``kind`` key), ``schema`` (a function returning the
    configuration schema, derived from the registries when called, so that a law or instrument
    registered later is part of it), ``run`` (validated configuration and its source name ->
    :class:`~vlab.scenes.common.RunResult`), ``report`` (the name of the report's page set for a
    run of this kind), a one-line ``doc`` and ``estimate`` (validated configuration and source ->
    :class:`~vlab.scenes.common.Estimate` of the unknowns, steps and samples a run needs, computed
    without solving; the runner refuses a run beyond its budgets; None: not estimated) and
    ``record_span`` (validated configuration -> (first, last time of a run's record, the keys that
    set them), so that a sweep's output times are checked before it runs; None: known only after
    the run)."""

    name: str
    schema: Callable[[], dict]
    run: Callable[[dict, str], RunResult]
    report: str
    doc: str
    estimate: Callable[[dict, str], Estimate] | None = None
    record_span: Callable[[dict], tuple[float, float, tuple[str, ...]]] | None = None


KINDS: Registry[SceneKind] = Registry("scene kind")


def register(kind: SceneKind) -> SceneKind:
    return KINDS.add(kind.name, kind)
