"""Scene kinds: each turns a validated scene configuration into a run's traces and records.

Holds the registry of kinds (:data:`KINDS`), the verification kinds (confined and unconfined
compression) and the indentation rig.  May import: ``core``, ``io``, ``fem``, ``physics``,
``solve``, ``contact``, ``rig``.
"""

from vlab.scenes import falling_head, indentation, unconfined_steps, verification  # noqa: F401 (each registers)
from vlab.scenes.common import RunResult
from vlab.scenes.registry import KINDS, SceneKind

__all__ = ["KINDS", "RunResult", "SceneKind"]
