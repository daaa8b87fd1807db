"""Scene kinds: each has a configuration schema and a run function.

A scene kind turns a validated configuration into a :class:`RunResult`
(physical traces, solver statistics, extra tables, optional fields).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from vlab.scenes import indentation, verification
from vlab.scenes.common import RunResult


@dataclass(frozen=True)
class SceneKind:
    schema: dict
    run: Callable[[dict, str], RunResult]
    doc: str


KINDS: dict[str, SceneKind] = {
    "confined_compression": SceneKind(verification.CONFINED_SCHEMA, verification.run,
                                      "confined compression (Terzaghi) creep or relaxation"),
    "unconfined_compression": SceneKind(verification.UNCONFINED_SCHEMA, verification.run,
                                        "unconfined compression relaxation (Armstrong et al. 1984)"),
    "indentation_rig": SceneKind(indentation.SCHEMA, indentation.run, "the indentation rig: a virtual experiment"),
}

__all__ = ["KINDS", "RunResult", "SceneKind"]
