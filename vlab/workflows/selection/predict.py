"""A fitted class's predictions of the meniscus configurations, with their 95 % bands.

The meniscus (ours, as the study's rule, :mod:`vlab.workflows.correction_rules`): the 15 %
meniscus is the fitted disc core itself (no surface layers); a 10 % or 20 % meniscus is the
fitted core with every modulus scaled by E_char(meniscus) / E_char(reference) and the
permeability by k_char(meniscus) / k_char(reference), the reference the rule's 15 % disc
(``block_cut`` PU15, ``cast`` PU15_cast); relaxation times and nu are the core's.  Under ``none``
the meniscus is its characterisation (its equilibrium modulus the characterised E, k the
characterised k) and does not move with the fit.  Its law is the class's: the library template
of the meniscus' concentration with the disc template's suffix (``PU15_maxwell`` -> ``PU10_maxwell``).

Band (the parameters' uncertainty): the robust covariance C of the fit scale z propagated through
the trace sensitivities, var y(t) = g(t)^T C g(t), g = dy/dz the total derivative (the disc's
parameter and, through the rule, the meniscus' same parameter: one solve with both as sensitivity
paths); 95 % = +-1.96 sd.  The spread over the rules is a separate band (each rule one solve).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from vlab.io.config import override
from vlab.physics.laws import all_params
from vlab.physics.materials import from_parameters, parameter_keys
from vlab.rig import TRACE_CHANNELS
from vlab.rig.library import material_parameters
from vlab.rig.measurements import Measurement
from vlab.rig.repeats import check_scene, material_family
from vlab.scenes import indentation as rig
from vlab.scenes.sensitivities import log_scaled
from vlab.workflows.correction_rules import RULES, accuracy_of
from vlab.workflows.runner import resolve

Z95 = 1.959963984540054  # the two-sided 95 % normal quantile
K_KEY = "k_mm4_Ns"


def meniscus_template(disc_material: str, family: str) -> str:
    return family + disc_material[len(material_family(disc_material)) :]


def meniscus_parameters(
    core: dict, family: str, rule: str, reference_material: str = "PU15"
) -> tuple[dict[str, float], dict[str, float]]:
    """(the meniscus' law parameters, d(meniscus parameter)/d(core parameter) in the sensitivity
    scale: per unit, per ln for the permeability) from the fitted core's parameters."""
    keys = [k for k in parameter_keys(core) if isinstance(core.get(k), (int, float))]
    moduli = {k for k in keys if all_params()[k].modulus}
    if family == material_family(reference_material):
        s_e = s_k = 1.0
        coef = 1.0
    else:
        char = material_parameters(family)
        if RULES[rule] is None:
            s_e = char["E_MPa"] / from_parameters(core).solid.equilibrium_modulus_MPa
            s_k = char[K_KEY] / core[K_KEY]
            coef = 0.0  # the characterisation does not move with the fit
        else:
            ref = material_parameters(RULES[rule])
            s_e, s_k, coef = char["E_MPa"] / ref["E_MPa"], char[K_KEY] / ref[K_KEY], 1.0
    values, d = {}, {}
    for k in keys:
        s = s_e if k in moduli else s_k if k == K_KEY else 1.0
        values[k] = float(core[k]) * s
        d[k] = coef * (1.0 if k == K_KEY else s)
    return values, d


def prediction_overrides(
    cfg_disc: dict, family: str, rule: str, reference_material: str
) -> tuple[list[str], dict[str, float]]:
    """The meniscus' overrides for a resolved disc section, and the chain coefficients."""
    core = material_parameters(cfg_disc["material"], {k: v for k, v in cfg_disc.items() if k in all_params()})
    values, d = meniscus_parameters(core, family, rule, reference_material)
    over = [override("meniscus.material", meniscus_template(cfg_disc["material"], family))]
    over += [override(f"meniscus.{k}", v) for k, v in values.items()]
    return over, d


def predict(
    scene: Path | str,
    overrides: list[str],
    measured: Measurement,
    varied: list,
    values: dict[str, float],
    rule: str,
    reference_material: str,
    covariance_z: np.ndarray | None = None,
) -> dict:
    """The noise-free traces of a configuration at the fitted ``values`` under ``rule``, and with
    ``covariance_z`` the standard deviation of each channel from the parameters' uncertainty."""
    level = float(measured.meta["level_N"])
    fitted = [override(p, float(v)) for p, v in values.items()]
    base = [*overrides, *fitted, f"load.level_N={level!r}", "instruments.noise=false", "repeats=1"]
    cfg, source = resolve(scene, base)
    family = material_family(cfg["meniscus"]["material"]) if cfg["meniscus"]["present"] else None
    d = {}
    if family is not None:
        men, d = prediction_overrides(cfg["disc"], family, rule, reference_material)
        cfg, source = resolve(scene, base + men)
    check_scene(measured, cfg, source)
    paths = []
    if covariance_z is not None:
        for v in varied:
            key = v.path.partition(".")[2]
            paths.append(v.path)
            if d.get(key):
                paths.append(f"meniscus.{key}")
    run = rig.simulate(rig.scene_from_config(cfg, source), contact_table=False, sensitivities=paths)
    tr = run.table()
    t = np.asarray(tr["t_s"], float)
    out = {"t_s": t, "traces": {c: np.asarray(tr[c], float) for c in TRACE_CHANNELS}, "config": cfg}
    if covariance_z is None:
        return out
    sens = run.table("sensitivities")
    sd = {}
    for c in TRACE_CHANNELS:
        cols = []
        for v in varied:
            key = v.path.partition(".")[2]
            g = _sens(sens, c, v.path, t)
            if d.get(key):
                g = g + d[key] * _sens(sens, c, f"meniscus.{key}", t)
            value = float(values[v.path])
            if v.log:  # to d/dlog10(theta)
                g = g * math.log(10) * (1.0 if log_scaled(v.path) else value)
            elif log_scaled(v.path):
                g = g / value
            cols.append(g)
        gm = np.column_stack(cols)
        sd[c] = np.sqrt(np.clip(np.einsum("ti,ij,tj->t", gm, covariance_z, gm), 0.0, None))
    out["sd"] = sd
    return out


def _sens(sens, channel: str, path: str, t: np.ndarray) -> np.ndarray:
    sel = (sens["channel"] == channel) & (sens["parameter"] == path)
    return np.interp(t, np.asarray(sens["t_s"], float)[sel], np.asarray(sens["value"], float)[sel])


def band_frame(
    cls: str, conf: str, md: pd.DataFrame, pred: dict, under_rules: dict[str, dict]
) -> pd.DataFrame:
    """Per channel and measured sample: measured, predicted, the 95 % band and the rules' spread."""
    t = md["t_s"].to_numpy()
    rows = []
    for c in TRACE_CHANNELS:
        p = np.interp(t, pred["t_s"], pred["traces"][c])
        half = Z95 * np.interp(t, pred["t_s"], pred["sd"][c])
        rules = np.array([np.interp(t, u["t_s"], u["traces"][c]) for u in under_rules.values()] or [p])
        rows.append(
            pd.DataFrame(
                {
                    "class": cls,
                    "configuration": conf,
                    "channel": c,
                    "t_s": t,
                    "measured": md[c].to_numpy(),
                    "predicted": p,
                    "band_lo": p - half,
                    "band_hi": p + half,
                    "rules_lo": np.minimum(rules.min(axis=0), p),
                    "rules_hi": np.maximum(rules.max(axis=0), p),
                }
            )
        )
    return pd.concat(rows, ignore_index=True)


def coverage(bands: pd.DataFrame, reference: str = "measured") -> pd.DataFrame:
    """Per class, configuration and channel: the fraction of ``reference`` samples inside the 95 %
    band, inside the band widened by the sensor's accuracy, and inside the rules' spread."""
    rows = []
    for (cls, conf, ch), g in bands.groupby(["class", "configuration", "channel"], sort=False):
        y = g[reference].to_numpy()
        acc = accuracy_of(ch)
        rows.append(
            {
                "class": cls,
                "configuration": conf,
                "channel": ch,
                "coverage": float(np.mean((y >= g["band_lo"]) & (y <= g["band_hi"]))),
                "coverage_with_accuracy": float(
                    np.mean((y >= g["band_lo"] - acc) & (y <= g["band_hi"] + acc))
                ),
                "coverage_rules": float(np.mean((y >= g["rules_lo"]) & (y <= g["rules_hi"]))),
                "band_half_width_mean": float(np.mean(g["band_hi"] - g["band_lo"]) / 2),
            }
        )
    return pd.DataFrame(rows)
