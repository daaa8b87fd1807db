"""The indentation rig's scene file: its schema (the material sections derive from the registered
laws) and the resolved configuration turned into a :class:`~vlab.rig.rig_model.RigScene`: geometry,
materials from the library with the scene's overrides, the load history and the preload.
"""

from __future__ import annotations

from pathlib import Path

from vlab.core.errors import ConfigError, GeometryError, MaterialLookupError, ParameterError
from vlab.io.config import Field
from vlab.physics.laws import all_params
from vlab.physics.materials import from_parameters, parameter_keys
from vlab.rig import instruments as ins
from vlab.rig import loading
from vlab.rig.geometry import Meniscus, RigGeometry
from vlab.rig.library import material_parameters
from vlab.rig.rig_model import (
    BASES,
    INDENTER_WEIGHT_N,
    MENISCUS_EXTRA_PRELOAD_N,
    RIMS,
    SEPARATED_FACES,
    RigScene,
    layer_parameters,
)
from vlab.scenes.common import (
    MAX_SIZE_MM,
    MAX_TIME_S,
    MIN_SIZE_MM,
    OUTPUT_SCHEMA,
    SOLVER_SCHEMA,
    law_fields,
)
from vlab.solve.integrators import INTEGRATORS

# the largest preload and main-load increment, N.  Ours (an assumption of vlab's, not from the
# documents): the rig's loads are ~1-3 N (0.25 N indenter, sand stream up to 2.25 N); 100 N is
# generous and keeps the solver's round-off far from the results (at 1e300 N the solve gives NaN)
MAX_LOAD_N = 100.0
# More bounds of ours, as generous (the sizes and times are every scene kind's, MAX_SIZE_MM and
# MAX_TIME_S): the sand flow in [1e-4, 1e4] N/s, around the 1.5 N step's 0.87 N/s (1.5 N in
# 1.72 s; a flow of 1e-300 N/s overflowed the stream's time), the balance arm's lever ratio (2 on
# the rig) within a factor 1e3 of 1.  (The surface layers' factors need none: the layers' moduli
# and permeability they give are checked against the laws' ranges.)
MIN_FLOW_N_S, MAX_FLOW_N_S = 1e-4, 1e4
MAX_LEVER_RATIO = 1e3
STEPS_PER_LEVEL = 4  # time error ~0.4 % of the P1 peak, 0.2 % of V (benchmarks/bench_rig.py)


def _material_section() -> dict:
    """A material by library name, and an override for every parameter a registered law declares
    (checked against the named material's law when the scene is built)."""
    return {
        "material": Field("str", "PU15_fitted", doc="a name from the material library"),
        **{k: f for k, f in law_fields().items() if f.type != "str"},
    }


def schema() -> dict:
    """The rig scene's schema (the material sections derive from the registered laws)."""
    return {
        "kind": Field("str", choices=("indentation_rig",)),
        "description": Field("str", ""),
        "seed": Field("int", 1, lo=0, doc="random seed of the instruments and of the repeats"),
        "repeats": Field("int", 1, lo=1, hi=100, doc="re-runs with run-to-run scatter in the sand flow"),
        "geometry": {
            "disc_radius_mm": Field("float", 26.0, lo=MIN_SIZE_MM, hi=MAX_SIZE_MM),
            "disc_height_mm": Field("float", 10.0, lo=MIN_SIZE_MM, hi=MAX_SIZE_MM),
            "indenter_radius_mm": Field("float", 30.0, lo=MIN_SIZE_MM, hi=MAX_SIZE_MM),
            "indenter_center_z_mm": Field("float", 40.0, lo=-2 * MAX_SIZE_MM, hi=2 * MAX_SIZE_MM),
        },
        "disc": {
            **_material_section(),
            "top_layer_mm": Field(
                "float", 0.0, lo=0.0, hi=MAX_SIZE_MM, doc="surface layer under the indenter"
            ),
            "bottom_layer_mm": Field(
                "float", 0.0, lo=0.0, hi=MAX_SIZE_MM, doc="surface layer on the foundation"
            ),
            "layer_E_factor": Field(
                "float",
                1.0,
                lo=0.0,
                lo_open=True,
                doc="surface layers' moduli / the core's",
            ),
            "layer_k_factor": Field(
                "float",
                1.0,
                lo=0.0,
                lo_open=True,
                doc="surface layers' permeability / the core's",
            ),
            "base": Field(
                "str",
                "bonded",
                choices=BASES,
                doc="the disc bottom on the container floor: bonded (u_r = u_z = 0, the documents' "
                "models), sliding (u_z = 0), unilateral (frictionless, lifts off and drains), adhesive "
                "(unilateral holding on up to base_tensile_MPa); see vlab.rig.rig_model.Support",
            ),
            "base_tensile_MPa": Field(
                "float", 0.0, lo=0.0, doc="adhesive base: tensile strength of the bond (ours, not given)"
            ),
            "rim": Field("str", "sealed", choices=RIMS, doc="draining: the bottom's outer ring drains"),
            "rim_width_mm": Field(
                "float", 2.0, lo=MIN_SIZE_MM, hi=MAX_SIZE_MM, doc="width of a draining rim"
            ),
        },
        "meniscus": {
            "present": Field("bool", False),
            **_material_section(),
            "r_inner_mm": Field("float", 10.0, lo=MIN_SIZE_MM, hi=MAX_SIZE_MM),
            "r_outer_mm": Field("float", 20.0, lo=MIN_SIZE_MM, hi=MAX_SIZE_MM),
            "inner_height_mm": Field(
                "float",
                None,
                lo=MIN_SIZE_MM,
                hi=MAX_SIZE_MM,
                nullable=True,
                doc="default: the indenter sphere's height at r_inner",
            ),
            "outer_height_mm": Field("float", None, lo=MIN_SIZE_MM, hi=MAX_SIZE_MM, nullable=True),
            "separated_faces": Field(
                "str",
                "draining",
                choices=SEPARATED_FACES,
                doc="meniscus and disc faces where they separate: draining into the bath (vlab) or "
                "impervious (DIANA's mixture-mixture contact, the documents' models, 000 §3.2)",
            ),
        },
        "load": {
            "model": Field("str", "balance_arm", choices=("balance_arm", "ramp", "csv")),
            "preload_N": Field(
                "float",
                None,
                lo=0.0,
                hi=MAX_LOAD_N,
                nullable=True,
                doc="default: indenter weight 0.25 N, plus 1 N with a meniscus",
            ),
            "level_N": Field("float", 1.5, lo=0.0, lo_open=True, hi=MAX_LOAD_N, doc="main-load increment"),
            "ramp_s": Field(
                "float",
                1.72,
                lo=0.0,
                lo_open=True,
                hi=MAX_TIME_S,
                doc="ramp duration (load.model = 'ramp'; the balance arm's stream time follows from "
                "load.flow_N_s and the level)",
            ),
            "flow_N_s": Field(
                "float",
                loading.REFERENCE_FLOW_N_S,
                lo=MIN_FLOW_N_S,
                hi=MAX_FLOW_N_S,
                doc="balance arm: constant sand flow as a weight rate at the indenter (default the "
                "1.5 N step's, 1.5 N in 1.72 s)",
            ),
            "t_end_s": Field("float", 12.0, lo=0.0, lo_open=True, hi=MAX_TIME_S, doc="end of the record"),
            "csv_file": Field(
                "str", "", doc="force history t_s, F_N (load.model = 'csv'), relative to the scene file"
            ),
            "lever_ratio": Field("float", 2.0, lo=1 / MAX_LEVER_RATIO, hi=MAX_LEVER_RATIO),
            "fall_height_mm": Field("float", 30.0, lo=0.0, hi=MAX_SIZE_MM),
            "open_s": Field("float", 0.05, lo=0.0, lo_open=True, hi=MAX_TIME_S),
            "close_s": Field("float", 0.05, lo=0.0, lo_open=True, hi=MAX_TIME_S),
            "counterweight_imbalance_N": Field("float", 0.0, lo=-MAX_LOAD_N, hi=MAX_LOAD_N),
            "flow_cv": Field("float", 0.03, lo=0.0, hi=0.2, doc="repeat scatter of the sand flow"),
            "mass_cv": Field("float", 0.01, lo=0.0, hi=0.2, doc="repeat scatter of the sand mass"),
        },
        "instruments": {
            "noise": Field("bool", True, doc="amplifier noise, interference and zero drift"),
            "rate_Hz": Field(
                "float",
                100.0,
                lo=0.0,
                lo_open=True,
                hi=10000.0,
                doc="sampling rate (not given in the documents; 100 Hz puts five samples "
                "on the 0.05 s end-of-stream spike)",
            ),
            "channels_r_mm": Field(
                "floats",
                None,
                lo=0.0,
                nullable=True,
                doc="gauge positions, one per registered gauge (default: the "
                "registry's, r = 0, 7, 14, 21 mm)",
            ),
            "channel_diameter_mm": Field(
                "float", 1.0, lo=0.0, lo_open=True, doc="opening of each channel (not given; assumed 1 mm)"
            ),
            "adc_bits": Field("int", 16, lo=2, hi=32),
            "adc_range_V": Field("float", 10.0, lo=0.0, lo_open=True),
        },
        "output": dict(OUTPUT_SCHEMA),
        "solver": {
            **SOLVER_SCHEMA,
            "time_integration": Field("str", "bdf2", choices=tuple(INTEGRATORS)),
            "steps_per_level": Field(
                "int", STEPS_PER_LEVEL, lo=1, hi=1024, doc="equal steps before the step size doubles"
            ),
        },
    }


def _material(cfg: dict, section: str, source: str) -> dict:
    sec = cfg[section]
    try:
        params = material_parameters(sec["material"])
    except MaterialLookupError as exc:
        raise ConfigError(source, f"{section}.material", str(exc)) from None
    used = parameter_keys(params)
    declared = all_params()
    overrides = {k: v for k, v in sec.items() if k in declared}
    for key, value in overrides.items():  # an override the material's law does not read would be ignored
        if value is not None and key not in used:
            raise ConfigError(
                source,
                f"{section}.{key}",
                f"material {sec['material']!r} is a {params.get('solid') or 'elastic'} solid "
                f"and does not use {key}; it takes {', '.join(used)}",
            )
    return material_parameters(sec["material"], overrides)


def balance_arm(ld: dict) -> loading.BalanceArm:
    """The balance arm of a resolved ``load`` section."""
    return loading.BalanceArm(
        level_N=ld["level_N"],
        flow_N_s=ld["flow_N_s"],
        lever_ratio=ld["lever_ratio"],
        fall_height_mm=ld["fall_height_mm"],
        open_s=ld["open_s"],
        close_s=ld["close_s"],
        counterweight_imbalance_N=ld["counterweight_imbalance_N"],
    )


def scene_from_config(cfg: dict, source: str) -> RigScene:
    g = cfg["geometry"]
    men = cfg["meniscus"]
    geo = RigGeometry(
        g["disc_radius_mm"],
        g["disc_height_mm"],
        g["indenter_radius_mm"],
        g["indenter_center_z_mm"],
        Meniscus(men["r_inner_mm"], men["r_outer_mm"], men["inner_height_mm"], men["outer_height_mm"])
        if men["present"]
        else None,
        cfg["disc"]["top_layer_mm"],
        cfg["disc"]["bottom_layer_mm"],
    )
    try:
        geo.validate()
    except GeometryError as exc:
        raise ConfigError(source, exc.key, str(exc)) from None
    inst = cfg["instruments"]
    gauges = ins.default_instruments().gauges
    radii = inst["channels_r_mm"] if inst["channels_r_mm"] is not None else [g.r_mm for g in gauges]
    if len(radii) != len(gauges):
        names = ", ".join(g.name for g in gauges)
        raise ConfigError(
            source, "instruments.channels_r_mm", f"expected {len(gauges)} radii ({names}), got {len(radii)}"
        )
    r_max = geo.disc_radius_mm - 0.5 * inst["channel_diameter_mm"]
    if r_max < 0:  # no opening fits under the disc: the disc (or the opening) is what is wrong
        raise ConfigError(
            source,
            "geometry.disc_radius_mm, instruments.channel_diameter_mm",
            f"a gauge channel's opening ({inst['channel_diameter_mm']:g} mm across) does not fit under "
            f"a disc of radius {geo.disc_radius_mm:g} mm; allowed: disc_radius_mm >= channel_diameter_mm / 2",
        )
    for i, r in enumerate(radii):
        if r > r_max:
            raise ConfigError(
                source,
                f"instruments.channels_r_mm[{i}]",
                f"{r:g} is outside the allowed range [0, {r_max:g}] (the opening must lie under the disc)",
            )
    ld = cfg["load"]
    arm = None
    if ld["model"] == "csv" and not ld["csv_file"]:
        raise ConfigError(source, "load.csv_file", "load.model = 'csv' needs a force history file")
    try:
        if ld["model"] == "ramp":
            hist = loading.ramp(ld["level_N"], ld["ramp_s"])
        elif ld["model"] == "balance_arm":
            arm = balance_arm(ld)
            hist = arm.history()
        else:
            path = Path(ld["csv_file"])
            if not path.is_absolute():
                path = Path(source).parent / path
            hist = loading.from_csv(path)
    except loading.LoadFileError as exc:
        raise ConfigError(source, "load.csv_file", str(exc)) from None
    except ValueError as exc:
        raise ConfigError(source, "load", str(exc)) from None
    if ld["model"] != "csv" and ld["t_end_s"] < hist.breakpoints[-1]:
        what = "load.ramp_s" if ld["model"] == "ramp" else "the stream's last landing"
        raise ConfigError(
            source,
            "load.t_end_s",
            f"{ld['t_end_s']:g} is outside the allowed range "
            f"[{what} = {hist.breakpoints[-1]:g}, inf): the record covers the whole load",
        )
    preload = ld["preload_N"]
    if preload is None:
        preload = INDENTER_WEIGHT_N + (MENISCUS_EXTRA_PRELOAD_N if men["present"] else 0.0)
    if arm is not None:
        preload += arm.preload_offset_N
    d = cfg["disc"]
    if d["base"] == "adhesive" and d["base_tensile_MPa"] <= 0.0:
        raise ConfigError(
            source, "disc.base_tensile_MPa", "an adhesive base needs a tensile strength > 0 MPa"
        )
    if d["rim"] == "draining" and d["rim_width_mm"] >= geo.disc_radius_mm:
        raise ConfigError(
            source,
            "disc.rim_width_mm",
            f"{d['rim_width_mm']:g} is outside the allowed range (0, {geo.disc_radius_mm:g}) "
            "(the disc radius)",
        )
    disc = _material(cfg, "disc", source)
    if d["top_layer_mm"] > 0 or d["bottom_layer_mm"] > 0:  # the layers' scaled moduli and k in range
        try:
            from_parameters(layer_parameters(disc, d["layer_E_factor"], d["layer_k_factor"]))
        except ParameterError as exc:
            key = "disc.layer_k_factor" if exc.key == "k_mm4_Ns" else "disc.layer_E_factor"
            raise ConfigError(source, key, f"the surface layers' {exc}") from None
    menp = _material(cfg, "meniscus", source) if men["present"] else None
    for name, params in (("disc", disc), ("meniscus", menp)):
        if params is None:
            continue
        try:
            mat = from_parameters(params)
        except ValueError as exc:
            raise ConfigError(source, f"{name}.material", str(exc)) from None
        if mat.permeability.strain_dependent:
            raise ConfigError(
                source,
                f"{name}.material",
                "a strain-dependent permeability is available in "
                "the verification scenes; the rig's contact solver needs a constant one",
            )
    return RigScene(cfg, source, geo, disc, menp, preload, hist, arm, ld["t_end_s"], tuple(radii))
