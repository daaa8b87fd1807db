"""The registry of scene kinds: what a scene file's ``kind`` may name.

A kind is one :class:`SceneKind` added to :data:`KINDS` by the module that implements it (one
registration line); the runner validates a scene against ``kind.schema()``, runs
``kind.run(config, source)`` and the report draws the page set named ``kind.report``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from vlab.core.registry import Registry

if TYPE_CHECKING:
    from vlab.scenes.common import Estimate, RunResult


class RecordSpan(NamedTuple):
    """The times a run's record covers, known from its configuration alone: [first, last] s and
    the keys (or tables, whose every key counts) that set them.  ``note`` is empty where these are
    the record's own ends; else it says what they are instead (bounds: a kind whose record ends at
    an event of the solve, the falling-head permeameter's last fill, knows only where the end
    lies at the latest), and a time between them may still lie outside the record."""

    first: float
    last: float
    keys: tuple[str, ...]
    note: str = ""


@dataclass(frozen=True)
class SceneKind:
    """A scene kind: ``name`` (the ``kind`` key), ``schema`` (a function returning the
    configuration schema, derived from the registries when called, so that a law or instrument
    registered later is part of it), ``run`` (validated configuration and its source name ->
    :class:`~vlab.scenes.common.RunResult`), ``report`` (the name of the report's page set for a
    run of this kind), a one-line ``doc`` and ``estimate`` (validated configuration and source ->
    :class:`~vlab.scenes.common.Estimate` of the unknowns, steps and samples a run needs, computed
    without solving; the runner refuses a run beyond its budgets; None: not estimated) and
    ``record_span`` (validated configuration -> :class:`RecordSpan`, the times a run's record
    covers as far as they are known before it runs, so that a sweep's output times are checked
    before anything runs; None: known only after the run)."""

    name: str
    schema: Callable[[], dict]
    run: Callable[[dict, str], RunResult]
    report: str
    doc: str
    estimate: Callable[[dict, str], Estimate] | None = None
    record_span: Callable[[dict], RecordSpan] | None = None


KINDS: Registry[SceneKind] = Registry("scene kind")


def register(kind: SceneKind) -> SceneKind:
    return KINDS.add(kind.name, kind)
