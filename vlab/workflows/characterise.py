"""Virtual characterisation: the documents' two material tests run on any material, and the
Table-1-like record of what they read (``vlab characterise``).

001 App. C characterised each PU solution by an unconfined step test (E, Tabel C1) and a
falling-head permeameter (k, Tabel C3); Table 1 holds the results, and the study's puzzle is that
the fitted values differ (15 %: E 0.25 -> 0.4 MPa, k 84.1 -> 22.5).  :func:`characterise` runs
the scene kinds ``unconfined_steps`` and ``falling_head`` with the documents' protocols (their
schema defaults) on one disc, so that what a characterisation would have read on a material can
be put beside the material's own values and beside the fit.

``--set`` overrides go to the test(s) whose schema has the key: ``disc.*`` and ``solver.refine``
to both, ``steps.*`` to the step test, ``permeameter.*`` to the permeameter.  Results, all
computed before anything is written (``write_characterisation``): ``characterisation.json`` (the
record), and each test's run folder (``unconfined_steps/``, ``falling_head/``: traces.csv,
readings.csv, run.json).  The PDF page is drawn by the report layer (``vlab report DIR``).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from vlab.core.errors import ConfigError
from vlab.io.config import apply_overrides, parse_override, validate
from vlab.io.folders import write_record
from vlab.io.output import config_hash, recorded_command, versions
from vlab.rig.library import library
from vlab.scenes import KINDS, RunResult
from vlab.scenes import falling_head as fh
from vlab.scenes import unconfined_steps as us
from vlab.workflows.pool import default_workers, pmap
from vlab.workflows.runner import write_results

TESTS = ("unconfined_steps", "falling_head")
# the tests by their run time, longest first, so that a pool of several materials' tests ends
# together (the 15 % PU: falling head 4.3 s, unconfined steps 0.9 s)
SLOWEST_FIRST = ("falling_head", "unconfined_steps")
SOURCE = "vlab characterise"
RECORD = "characterisation.json"
NOTICE = (
    "VIRTUAL CHARACTERISATION -- NOT A LABORATORY MEASUREMENT: the documents' unconfined step test and "
    "falling-head permeameter (001 App. C) run by vlab's finite-element scenes on the material below."
)
# 001 Table 1 (Tabel C1, C3): the characterised values are the library's entries of these names;
# the permeameter's scatter (+- over 5 repeats) is Tabel C3's
DOCUMENT_ENTRIES = {"PU10": 17.9, "PU15": 3.2, "PU15_cast": None, "PU20": 2.8}
DOCUMENTS_FIT = "PU15_fitted"  # the 15 % material fitted to test B (001 Table 3, model F)


@dataclass
class Characterisation:
    """The two tests' configurations and results and the record."""

    configs: dict[str, dict]
    results: dict[str, RunResult]
    record: dict
    wall_s: float


def _applies(schema: dict, parts: list[str]) -> bool:
    node = schema
    for p in parts:
        if not isinstance(node, dict) or p not in node:
            return False
        node = node[p]
    return True


def configs_for(disc: dict, overrides: list[str] | tuple = ()) -> dict[str, dict]:
    """The validated configuration of each test: the documents' protocol, the ``disc`` section,
    the overrides routed to the tests that have the key; every check that needs no solve done."""
    raws = {
        kind: {
            "kind": kind,
            "description": f"virtual characterisation: {KINDS[kind].doc}",
            "disc": dict(disc),
        }
        for kind in TESTS
    }
    routed: dict[str, list[str]] = {kind: [] for kind in TESTS}
    for item in overrides:
        parts, _ = parse_override(item)
        hits = [kind for kind in TESTS if _applies(KINDS[kind].schema(), parts)]
        if not hits:
            raise ConfigError(
                "--set",
                ".".join(parts),
                "not a key of either test; the sections are disc (both), steps (unconfined_steps), "
                "permeameter (falling_head) and solver",
            )
        for kind in hits:
            routed[kind].append(item)
    out = {}
    for kind in TESTS:
        src = f"{SOURCE} ({kind})"
        out[kind] = validate(apply_overrides(raws[kind], routed[kind]), KINDS[kind].schema(), src)
    us.prepare(out["unconfined_steps"], f"{SOURCE} (unconfined_steps)")
    fh.prepare(out["falling_head"], f"{SOURCE} (falling_head)")
    return out


def documents_row(material: str | None) -> dict | None:
    """001 Table 1's row of a library material the documents characterised (None otherwise)."""
    if material not in DOCUMENT_ENTRIES:
        return None
    e = library()[material]
    return {
        "E_MPa": e["E_MPa"],
        "k_mm4_Ns": e["k_mm4_Ns"],
        "k_sd_mm4_Ns": DOCUMENT_ENTRIES[material],
        "source": "001 Table 1 (Tabel C1, Tabel C3)",
    }


def documents_pair() -> dict:
    """The documents' own characterised -> fitted pair of the 15 % PU (001 Table 1 -> Table 3)."""
    char, fit = library()["PU15"], library()[DOCUMENTS_FIT]
    return {
        "characterised": {"E_MPa": char["E_MPa"], "k_mm4_Ns": char["k_mm4_Ns"]},
        "fitted": {"E_MPa": fit["E_MPa"], "k_mm4_Ns": fit["k_mm4_Ns"]},
        "source": "001 Table 1 and Table 3 (model F): adjusted until V(12 s) and P1(T2) matched test B",
    }


def characterise(disc: dict, overrides: list[str] | tuple = (), label: str | None = None) -> Characterisation:
    """Run both tests on the disc section ``disc`` (``{"material": "PU15"}``, or a rig scene's disc
    with its surface layers) and make the record."""
    t0 = time.perf_counter()
    cfgs = configs_for(disc, overrides)
    results = {kind: _run_test((cfgs, kind)) for kind in TESTS}
    return _characterisation(cfgs, results, overrides, label, time.perf_counter() - t0)


def _run_test(job: tuple[dict, str]) -> RunResult:
    """One test (``kind``) of a characterisation's configurations (a pool task)."""
    cfgs, kind = job
    return KINDS[kind].run(cfgs[kind], f"{SOURCE} ({kind})")


def _characterisation(
    cfgs: dict, results: dict[str, RunResult], overrides, label: str | None, wall_s: float
) -> Characterisation:
    """The record of both tests' results."""
    steps, perm = results["unconfined_steps"], results["falling_head"]
    fit, k = steps.info["fit"], perm.info["permeability"]
    material = cfgs["unconfined_steps"]["disc"].get("material")
    rd_s = steps.table("readings")
    rd_k = perm.table("readings")
    record = {
        "vlab_characterisation": 1,
        "synthetic": True,
        "notice": NOTICE,
        "label": label or material or "the scene's own material",
        "material": material,
        "disc": cfgs["unconfined_steps"]["disc"],
        "E_MPa": fit["E_MPa"],
        "E": {**fit, "strain": list(rd_s["strain"]), "stress_MPa": list(rd_s["stress_MPa"])},
        "k_mm4_Ns": k["k_mm4_Ns"],
        "k_sd_mm4_Ns": k["k_sd_mm4_Ns"],
        "k": {
            **k,
            "h1_mm": list(rd_k["h1_mm"]),
            "k_readings_mm4_Ns": list(rd_k["k_mm4_Ns"]),
            "repeat": list(rd_k["repeat"]),
        },
        "own_values": steps.info["material"],
        "boundary_conditions": {
            key: cfgs["falling_head"]["permeameter"][key] for key in ("rim", "edge", "filter")
        },
        "documents": documents_row(material),
        "documents_pair": documents_pair(),
        "runs": {kind: {"folder": kind, "config_hash": config_hash(cfgs[kind])} for kind in TESTS},
        "overrides": list(overrides),
    }
    return Characterisation(cfgs, results, record, wall_s)


def write_characterisation(folder: Path | str, ch: Characterisation) -> Path:
    """Each test's run folder, then the record listing the files (last, so a complete record
    means a complete folder), into ``folder``: the staging folder of an
    :class:`~vlab.io.folders.OutputFolder`, which puts the whole folder in place at once."""
    out = Path(folder)
    for kind in TESTS:
        sub = out / kind
        sub.mkdir()
        write_results(
            sub, ch.configs[kind], f"{SOURCE} ({kind})", ch.results[kind], ch.results[kind].stats.wall_s
        )
    rec = {
        **ch.record,
        "command": recorded_command(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "versions": versions(),
        "wall_s": ch.wall_s,
    }
    write_record(out, RECORD, rec)
    return out / RECORD


# ---------------------------------------------------------------------------------- the study's start


def _truth_section(path: Path, role: str, source: str) -> dict:
    """The material section (``disc`` or ``meniscus``) of the truth a synthetic measurement file's
    sidecar records, reduced to the keys of a characterisation disc."""
    sidecar = Path(path).with_suffix(".json")
    try:
        truth = json.loads(sidecar.read_text(encoding="utf-8"))["truth"]["scene"][role]
    except (OSError, ValueError, KeyError, TypeError):
        raise ConfigError(
            source,
            "calibration.start",
            f"'characterised' characterises the materials the measurements were made of, read from the "
            f"truth in their sidecars; {sidecar.name} has no truth.scene.{role} (a laboratory measurement "
            "needs a characterisation of its own)",
        ) from None
    keys = set(us.schema()["disc"]) - {"radius_mm", "height_mm"}
    return {k: v for k, v in truth.items() if k in keys and v is not None}


def characterise_truths(
    calibration_files: list[Path], predictions: dict[str, list[Path]], source: str
) -> dict:
    """Characterise, virtually, the materials behind a study's synthetic measurements: the disc of
    the calibration's files and the meniscus of each prediction's; the calibration starts from
    the disc's values, and the rule for the menisci uses theirs (what the documents did with the
    real discs, 001 App. C and §4)."""
    sections = {"disc": _truth_section(calibration_files[0], "disc", source)}
    for name, files in predictions.items():
        sections[name] = _truth_section(files[0], "meniscus", source)
    keys = {role: json.dumps(sec, sort_keys=True) for role, sec in sections.items()}
    distinct = {key: sections[role] for role, key in keys.items()}  # a material shared is done once
    cfgs = {key: configs_for(sec) for key, sec in distinct.items()}
    # every material's tests on the cores, the longest first: 4 materials on 2 cores 24.8 -> 14.4 s,
    # the same records as in sequence
    jobs = [(key, kind) for kind in SLOWEST_FIRST for key in distinct]
    outs = pmap(_run_test, [(cfgs[key], kind) for key, kind in jobs], default_workers())
    results: dict[str, dict[str, RunResult]] = {key: {} for key in distinct}
    for (key, kind), res in zip(jobs, outs):
        results[key][kind] = res
    done = {}
    for key, sec in distinct.items():
        rec = _characterisation(cfgs[key], results[key], (), None, 0.0).record
        layered = " (layered)" if sec.get("top_layer_mm") or sec.get("bottom_layer_mm") else ""
        done[key] = {
            "label": rec["label"] + layered,
            "disc": sec,
            "E_MPa": rec["E_MPa"],
            "k_mm4_Ns": rec["k_mm4_Ns"],
            "k_sd_mm4_Ns": rec["k_sd_mm4_Ns"],
            "own_values": rec["own_values"],
            "E_statement": rec["E"]["statement"],
            "k_statement": rec["k"]["statement"],
            "boundary_conditions": rec["boundary_conditions"],
        }
    materials = {role: done[key] for role, key in keys.items()}
    return {
        "materials": materials,
        "documents_pair": documents_pair(),
        "source": "the truth recorded in the measurements' sidecars (synthetic data)",
        "statement": "The calibration starts at the disc's characterised E and k; the menisci's values "
        "for the rule are their characterised E and k (nu from the library material).",
    }
