"""Pieces shared by the scene kinds: schema sections, run results and schedule set-up."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from vlab.core.errors import ConfigError, ParameterError
from vlab.io.config import Field
from vlab.io.table import Table, as_table
from vlab.physics.laws import PERMEABILITIES, SOLIDS, all_params
from vlab.physics.loads import PiecewiseLinear
from vlab.physics.materials import Biphasic, from_parameters
from vlab.solve.integrators import INTEGRATORS
from vlab.solve.stats import SolverStats

# Bounds of ours (assumptions of vlab's, not from the documents) on every scene kind's lengths and
# times, generous around the rig and the test specimens (a 26 mm disc, a 3 x 1 mm specimen,
# records of seconds to hours), so that the solver's round-off stays far from the results: a hold
# of 1e300 s gave non-finite traces, a radius of 1e-300 mm inverted elements
MIN_SIZE_MM = 1e-3
MAX_SIZE_MM = 1e4
MAX_TIME_S = 1e8  # about three years


def law_fields(choice_defaults: bool = True) -> dict[str, Field]:
    """A nullable schema field for every parameter of every registered material law (the laws'
    own declarations: ranges, docs, choices), for scene sections that name their laws; without
    ``choice_defaults`` a choice is left empty too (a named library material fills it)."""
    out = {}
    for name, p in all_params().items():
        if p.kind == "choice" and choice_defaults:
            out[name] = Field("str", p.default, choices=p.choices, doc=p.doc, nullable=True)
        elif p.kind == "choice":
            out[name] = Field("str", None, choices=p.choices, nullable=True, doc=p.describe())
        else:
            r = p.range
            out[name] = Field(
                p.kind,
                None,
                lo=r.lo,
                hi=r.hi,
                lo_open=r.lo_open,
                hi_open=r.hi_open,
                nullable=True,
                doc=p.describe(),
            )
    return out


def material_schema() -> dict:
    """A ``[material]`` section: the solid and permeability laws by name and their parameters."""
    return {
        "solid": Field("str", "elastic", choices=SOLIDS.names(), doc="solid matrix law"),
        "permeability": Field(
            "str", "constant", choices=PERMEABILITIES.names(), doc="Darcy permeability law"
        ),
        **law_fields(),
    }


def material_from_config(params: dict, source: str, section: str = "material") -> Biphasic:
    """The scene's material, with law-level errors reported as ConfigError on the key."""
    try:
        return from_parameters(params)
    except ParameterError as exc:
        raise ConfigError(source, f"{section}.{exc.key}", str(exc)) from None


SOLVER_SCHEMA = {
    "refine": Field("int", 0, lo=0, hi=6, doc="mesh refinement level (element count x 2^refine)"),
    "time_integration": Field("str", "backward_euler", choices=tuple(INTEGRATORS), doc="implicit integrator"),
    "time_refine": Field("int", 0, lo=0, hi=10, doc="every step split into 2^time_refine equal steps"),
    "first_step_rel": Field(
        "float",
        None,
        lo=0.0,
        hi=1.0,
        lo_open=True,
        nullable=True,
        doc="first step after a load change, as a fraction of the characteristic time (default per scene)",
    ),
    "steps_per_level": Field(
        "int",
        None,
        lo=1,
        hi=1024,
        nullable=True,
        doc="equal steps before the step size doubles (default: "
        "8 for bdf2, 128 for backward_euler: about the same accuracy)",
    ),
    "dt_max_rel": Field(
        "float", 0.05, lo=0.0, lo_open=True, doc="largest step as a fraction of the characteristic time"
    ),
    "step_times_s": Field(
        "floats",
        None,
        lo=0.0,
        lo_open=True,
        nullable=True,
        doc="explicit step end times (increasing, ending at the end of the run); "
        "replaces the generated steps",
    ),
    "factor_cache": Field(
        "int", 8, lo=0, hi=64, doc="LU factorisations kept per linear system (0: every solve refactorises)"
    ),
    "max_border": Field(
        "int",
        16,
        lo=0,
        hi=256,
        doc="contact constraints a new active set may differ "
        "from a factorised one and still be solved by a "
        "bordered update (0: always refactorise)",
    ),
    "tolerance": Field(
        "float",
        None,
        lo=0.0,
        hi=1.0,
        lo_open=True,
        hi_open=True,
        nullable=True,
        doc="accuracy on request: the largest error over the whole history of every trace, relative "
        "to the trace's largest magnitude; the mesh level, steps and integrator are chosen to meet "
        "it at the least cost (off when not given; README, 'Accuracy on request')",
    ),
    "choose_integrator": Field(
        "bool",
        True,
        doc="with a tolerance: the integrator is chosen too (the cheaper one); false keeps time_integration",
    ),
    "budget_s": Field(
        "float",
        1800.0,
        lo=0.0,
        lo_open=True,
        doc="with a tolerance: the largest predicted cost (s); a tolerance needing more stops before solving",
    ),
    "local_tolerance": Field(
        "float",
        None,
        lo=0.0,
        hi=1.0,
        lo_open=True,
        hi_open=True,
        nullable=True,
        doc="step-size control by the local error per step, relative to the largest displacement "
        "and pressure (bounds no whole-history error; off when not given)",
    ),
}

OUTPUT_SCHEMA = {
    "n_times": Field("int", 200, lo=2, hi=100000, doc="output times (log-spaced after each load change)"),
    "fields": Field(
        "bool",
        False,
        doc="write displacement, pressure, stress and flux fields (XDMF time series for ParaView)",
    ),
    "n_field_times": Field("int", 20, lo=1, hi=10000, doc="how many of the output times carry fields"),
    "sensitivities": Field(
        "strs",
        [],
        doc="material parameters (dotted scene paths) whose trace "
        "sensitivities are computed along the solve "
        "(sensitivities.csv)",
    ),
    "equilibrium_only": Field(
        "bool", False, doc="only the final drained equilibrium: one drained solve instead of a time march"
    ),
}


class RunResult:
    """What a scene run produces: the physical ``traces``, the solver ``stats``, ``info`` for
    run.json, extra ``tables`` (``measured``, ``contact``, ...), ``fields`` (a
    :class:`~vlab.fem.fields.FieldSeries` or None) and the solver's ``step_times``.

    Tables are kept as light :class:`~vlab.io.table.Table` objects (:meth:`table`); ``traces``,
    ``tables`` and ``contact`` give them as pandas DataFrames (converted when first asked for).
    """

    def __init__(
        self,
        traces: Any,
        stats: SolverStats,
        info: dict[str, Any] | None = None,
        tables: dict[str, Any] | None = None,
        fields: Any = None,
        step_times: np.ndarray | None = None,
    ):
        self._raw: dict[str, Table] = {
            "traces": as_table(traces),
            **{k: as_table(v) for k, v in (tables or {}).items()},
        }
        self.stats = stats
        self.info = dict(info or {})
        self.fields = fields
        self.step_times = step_times
        self._frames: dict[str, Any] = {}

    def table(self, name: str = "traces") -> Table:
        """A table without pandas: ``traces`` or one of the extra tables."""
        return self._raw[name]

    @property
    def table_names(self) -> list[str]:
        """The extra tables (besides ``traces``)."""
        return [k for k in self._raw if k != "traces"]

    def _frame(self, name: str):
        if name not in self._frames:
            self._frames[name] = self._raw[name].to_pandas()
        return self._frames[name]

    @property
    def traces(self):
        return self._frame("traces")

    @property
    def tables(self) -> dict:
        return {k: self._frame(k) for k in self.table_names}

    @property
    def contact(self):
        """The rig's contact table, if the scene has one."""
        return self._frame("contact") if "contact" in self._raw else None

    @property
    def preload(self) -> dict | None:
        """The rig's preloaded equilibrium (force, indenter travel, contact radius), if any."""
        return self.info.get("preload")


@dataclass(frozen=True)
class Estimate:
    """What one run of a scene needs, estimated before anything is solved: the model's unknowns,
    the time steps over all repeats (None: chosen by error control as the run goes), the output
    rows over all repeats and the peak memory in bytes (of the model and its factorisations, and of
    the output); with the keys that set each."""

    dofs: int
    steps: int | None
    samples: int
    memory: tuple[float, float]
    mesh_keys: tuple[str, ...] = ("solver.refine",)
    step_keys: tuple[str, ...] = ()
    sample_keys: tuple[str, ...] = ()

    @property
    def memory_bytes(self) -> float:
        return sum(self.memory)


def peak_memory(
    dofs: int, samples: int, lu_bytes: tuple[float, float], bytes_per_sample: float
) -> tuple[float, float]:
    """Peak memory of a run, (model, output): the interpreter and libraries (:data:`BASE_BYTES`)
    with the model and its cached factorisations, ``a dofs^b`` with ``lu_bytes = (a, b)`` fitted to
    a kind's measured peaks; and the output, ``bytes_per_sample`` per output row."""
    a, b = lu_bytes
    return BASE_BYTES + a * float(dofs) ** b, bytes_per_sample * float(samples)


BASE_BYTES = 150e6  # python, numpy, scipy and vlab loaded (measured 77-132 MB at refine 0)


def dofs_at(mesh0, refine: int) -> int:
    """The unknowns of the model on ``mesh0`` (the refine-0 mesh) refined ``refine`` times,
    without building it: two displacements per node and a pressure per element corner (Taylor-Hood
    Q9/Q4), four times as many per level (an upper bound: boundary nodes only double)."""
    corners = np.unique(mesh0.cells[:, :4]).size
    return int((2 * mesh0.n_nodes + corners) * 4**refine)


def load_history(ramp_s: float, hold_s: float) -> PiecewiseLinear:
    return PiecewiseLinear.ramp_hold(ramp_s, hold_s)


def field_subset(t_out: np.ndarray, n: int) -> np.ndarray:
    """About ``n`` of the output times, evenly spread by index, always with the last."""
    if n >= t_out.size:
        return t_out
    idx = np.unique(np.round(np.linspace(0, t_out.size - 1, n)).astype(int))
    return t_out[idx]
