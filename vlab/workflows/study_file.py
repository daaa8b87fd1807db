"""The study file (``rig_configs/study.toml``): its schema, and every check that can be made
before any solve -- the calibration's and each prediction's keys, materials, measured files and
resolved scenes -- so that a bad file is refused before a calibration of 10-60 s, with one line
naming the file and the key.  :func:`vlab.workflows.study.run_study` runs what it loads.
"""

from __future__ import annotations

import glob
import math
from pathlib import Path

from vlab.core.errors import ConfigError
from vlab.core.ranges import CHI2_MAP, STARTS
from vlab.io.config import Field, display_path, override, read_toml, schema_field, validate
from vlab.rig.library import library
from vlab.rig.measurements import read_measurement
from vlab.rig.repeats import average_repeats, check_scene
from vlab.scenes import KINDS
from vlab.workflows.correction_rules import RULES, derived_meniscus
from vlab.workflows.runner import resolve

# the chi-square map's grid: 0 (none) or N x N points, N in [MAP_MIN, MAP_MAX], as the CLI's --map
MAP_MIN, MAP_MAX = int(CHI2_MAP.lo), int(CHI2_MAP.hi)

SCHEMA = {
    "description": Field("str", ""),
    "calibration": {
        "scene": Field("str"),
        "overrides": Field("table", {}, doc="dotted key -> value for the calibration scene"),
        "measured": Field("str", doc="glob of the measured files (repeats are averaged)"),
        "vary": Field("str", "disc.E_MPa,disc.k_mm4_Ns"),
        "method": Field("str", "full", choices=("full", "two-point")),
        "starts": Field("int", 3, lo=STARTS.lo, hi=STARTS.hi),  # as the CLI's --starts
        "confidence_intervals": Field("bool", True),
        # 0 or N in [MAP_MIN, MAP_MAX], as the command line's --map (checked in load_study)
        "chi2_map": Field(
            "int", 5, doc=f"0 (none) or N in [{MAP_MIN}, {MAP_MAX}]: the chi-square map's N x N grid"
        ),
        "fit_offsets": Field("bool", False, doc="fit each channel's zero offset (see calibration.Windows)"),
        "reference_material": Field("str", "PU15", doc="the material the fit starts from (the 15 %)"),
        "start": Field(
            "str",
            "scene",
            choices=("scene", "characterised"),
            doc="start from the scene's values, or characterise the measurements' (synthetic) truth "
            "materials virtually (vlab.workflows.characterise) and start there; the rule then uses "
            "the characterised values",
        ),
        "rule": Field(
            "str",
            "block_cut",
            choices=tuple(RULES),
            doc="vlab's correction rule's reference (ours): block_cut 15 % (0.25 MPa), cast 15 % "
            "(0.13 MPa) or none; with start = characterised the reference is the disc's virtual "
            "characterisation",
        ),
    },
    "prediction": Field(
        "table", {}, doc="name -> {scene, measured, meniscus_material, overrides (dotted key -> value)}"
    ),
}
# each [prediction.NAME] table
PREDICTION_SCHEMA = {
    "scene": Field("str", doc="the configuration's scene file (relative to the study file)"),
    "measured": Field("str", doc="glob of its measured files (repeats are averaged)"),
    "meniscus_material": Field(
        "str",
        None,
        nullable=True,
        doc="the meniscus's library material (default: calibration.reference_material)",
    ),
    "overrides": Field("table", {}, doc="dotted key -> value for the configuration's scene"),
}
# what the rule needs of a reference or meniscus material (correction_rules.derived_meniscus)
RULE_KEYS = ("E_MPa", "k_mm4_Ns", "nu")


def _override_list(table: dict, source: str = "", key: str = "", scene: Path | None = None) -> list[str]:
    """``--set`` items of a table of overrides; a value that is not a finite number or does not
    survive ``--set`` formatting is refused naming ``source`` and ``key.<dotted key>`` (with the
    scene key's allowed range when ``scene`` is given)."""
    out = []
    for k, v in table.items():
        where = f"{key}.{k}" if key else k
        if isinstance(v, float) and not math.isfinite(v):
            allowed = _scene_allowed(scene, k) if scene is not None else None
            raise ConfigError(
                source, where, f"expected a finite number{f' ({allowed})' if allowed else ''}, got {v!r}"
            )
        try:
            out.append(override(k, v))
        except ConfigError as exc:
            raise ConfigError(source, where, exc.message) from None
    return out


def _scene_allowed(scene: Path, dotted: str) -> str | None:
    """What the scene file's schema allows at ``dotted`` (None if that cannot be told)."""
    try:
        spec = schema_field(KINDS[read_toml(scene)["kind"]].schema(), dotted)
    except (ConfigError, KeyError, TypeError):
        return None
    return spec.allowed() if spec is not None else None


def _material(name: str, source: str, key: str, rule_keys: bool = True) -> None:
    """Refuse a material not in the library or (``rule_keys``) without the E, k and nu the
    correction rule needs, naming ``source``, ``key`` and the materials allowed."""
    lib = library()
    usable = sorted(n for n, p in lib.items() if all(k in p for k in RULE_KEYS)) if rule_keys else sorted(lib)
    if name not in lib:
        raise ConfigError(source, key, f"unknown material {name!r}; allowed: {', '.join(usable)}")
    if name not in usable:
        raise ConfigError(
            source,
            key,
            f"{name!r} ({lib[name].get('solid', 'elastic')} solid) has no {', '.join(RULE_KEYS)} for the "
            f"correction rule; allowed: {', '.join(usable)}",
        )


def prediction_table(cfg: dict, name: str, schema: dict, source: str) -> dict:
    """``[prediction.NAME]`` of a study file validated against ``schema`` (a table, its keys
    known), stored back into ``cfg`` and returned."""
    key, p = f"prediction.{name}", cfg["prediction"][name]
    if not isinstance(p, dict):
        raise ConfigError(source, key, f"expected a table [{key}] with keys {', '.join(schema)}, got {p!r}")
    cfg["prediction"][name] = validate(p, schema, source, key + ".")
    return cfg["prediction"][name]


def load_study(path: Path | str) -> tuple[dict, str]:
    source = str(path)
    cfg = validate(read_toml(Path(path)), SCHEMA, source)
    cal = cfg["calibration"]
    if cal["chi2_map"] != 0 and not MAP_MIN <= cal["chi2_map"] <= MAP_MAX:
        raise ConfigError(
            source,
            "calibration.chi2_map",
            f"{cal['chi2_map']!r} is not allowed; expected 0 or an integer in [{MAP_MIN}, {MAP_MAX}]",
        )
    _material(cal["reference_material"], source, "calibration.reference_material")
    for name in cfg["prediction"]:
        key = f"prediction.{name}"
        p = prediction_table(cfg, name, PREDICTION_SCHEMA, source)
        if p["meniscus_material"] is None:
            p["meniscus_material"] = cal["reference_material"]
        _material(p["meniscus_material"], source, f"{key}.meniscus_material")
    return cfg, source


def measured_files(pattern: str, base: Path, source: str, key: str) -> list[Path]:
    """The files a study file's glob ``pattern`` matches, relative to ``base`` (the study file's
    folder) or absolute; refused naming ``source`` and ``key`` if it matches none."""
    try:
        if Path(pattern).is_absolute():
            files = sorted(Path(f) for f in glob.glob(pattern, recursive=True))
        else:
            files = sorted(base.glob(pattern))
    except (ValueError, NotImplementedError) as exc:
        raise ConfigError(source, key, f"{pattern!r} is not a usable glob: {exc}") from None
    if not files:
        raise ConfigError(source, key, f"no measured file matches {pattern!r} (in {display_path(base)})")
    return files


def _measured(pattern: str, base: Path, source: str, key: str):
    files = measured_files(pattern, base, source, key)
    return average_repeats([read_measurement(f) for f in files]), files


def _prediction_scene(name: str, p: dict, over: list[str], meas, base: Path, source: str):
    """A prediction's scene resolved with ``over`` and checked against its measured files; an
    error names the study file and the prediction's key (and the scene's own)."""
    key = f"prediction.{name}"
    try:
        scfg, ssrc = resolve(base / p["scene"], over)
    except ConfigError as exc:
        if exc.key in p["overrides"]:
            raise ConfigError(
                source, f"{key}.overrides.{exc.key}", f"{exc.message} (in {exc.source})"
            ) from None
        raise ConfigError(source, f"{key}.scene", str(exc)) from None
    try:
        check_scene(meas, scfg, ssrc)
    except ConfigError as exc:
        raise ConfigError(source, key, f"the scene does not match its measured files: {exc}") from None
    return scfg, ssrc


def _prediction_jobs(
    cfg: dict, source: str, base: Path, measured: dict, e_disc: float, k_disc: float, char_of: dict
):
    """Every prediction resolved under every rule with the disc at ``e_disc``, ``k_disc``: (jobs
    (name, rule) -> (config, source), the chosen rule's scenes, the derived materials)."""
    cal_cfg = cfg["calibration"]
    ref_name, rule = cal_cfg["reference_material"], cal_cfg["rule"]
    disc_over = [
        override("disc.material", ref_name),
        override("disc.E_MPa", float(e_disc)),
        override("disc.k_mm4_Ns", float(k_disc)),
    ]
    jobs, scenes, derived = {}, {}, {}
    for name, p in cfg["prediction"].items():
        meas = measured[name][0]
        mat_name = p["meniscus_material"]
        own = _override_list(p["overrides"], source, f"prediction.{name}.overrides", base / p["scene"])
        under = {}
        for r in RULES:  # the chosen rule predicts; the others give the spread
            men = derived_meniscus(r, mat_name, e_disc, k_disc, ref_name, char_of.get(name))
            over = (
                own
                + disc_over
                + [
                    override("meniscus.material", mat_name),
                    override("meniscus.E_MPa", float(men["E_MPa"])),
                    override("meniscus.k_mm4_Ns", float(men["k_mm4_Ns"])),
                    "instruments.noise=false",
                ]
            )
            scfg, ssrc = _prediction_scene(name, p, over, meas, base, source)
            if r == rule:
                scenes[name] = {"config": scfg, "source": p["scene"]}
                derived[name] = {"meniscus_material": mat_name, "rule": rule, **men}
            jobs[(name, r)] = (scfg, ssrc)
            under[r] = men
        derived[name]["under_rules"] = under
    return jobs, scenes, derived
