"""Pages and page parts that the study and the run reports share: PDF metadata, the versions
table, the rig's geometry and mesh, load histories, five-time bars, a run's "what was run" rows
and its solver statistics.  Nothing here reads files (:mod:`vlab.report.readers` does) or runs a
solve: meshes and load histories are rebuilt from configurations.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from vlab.report import layout as rp
from vlab.report.readers import RunFolder


def metadata(title: str, subject: str, cfg_hash: str, extra: str = "") -> dict:
    """PDF metadata (keys starting with ``_`` are the report's own, not written to the PDF)."""
    return {
        "Title": title,
        "Author": "vlab",
        "Subject": subject,
        "Keywords": f"vlab; config_hash {cfg_hash}; {extra}".strip("; "),
        "Creator": "vlab.report.build (matplotlib PdfPages)",
        "_hash": cfg_hash,
    }


def mtime(path: Path) -> str:
    try:
        return _dt.datetime.fromtimestamp(path.stat().st_mtime).strftime("%Y-%m-%d %H:%M")
    except OSError:
        return "unknown"


def now() -> str:
    return _dt.datetime.now().strftime("%Y-%m-%d %H:%M")


def versions_table(fig, rect, versions: Mapping, platform: str = "") -> float:
    items = [(k, v) for k, v in versions.items()]
    if platform:
        items.append(("platform", platform))
    return rp.kv_table(fig, rect, items, title="Versions", header=("package", "version"), width_chars=28)


def _scene_geometry(cfg: dict, source: str):
    """(scene, mesh) of a rig configuration; nothing is solved."""
    from vlab.rig.geometry import rig_mesh
    from vlab.scenes.indentation import scene_from_config

    cfg = {**cfg, "load": {**cfg["load"], "model": "ramp"}}  # the geometry needs no load file
    scene = scene_from_config(cfg, source)
    return scene, rig_mesh(scene.geometry, cfg["solver"]["refine"])


def geometry_page(scenes: list[tuple[str, dict, str]], subtitle: str) -> Callable:
    """Mesh of each (label, config, source): disc and meniscus elements, indenter, gauges."""

    def build():
        fig = rp.new_page("Geometry and mesh of the rig", subtitle)
        n = len(scenes)
        rows = []
        width = (rp.MARGIN_R - rp.MARGIN_L) / n
        for i, (label, cfg, source) in enumerate(scenes):
            scene, mesh = _scene_geometry(cfg, source)
            inst = cfg["instruments"]
            ax = fig.add_axes((rp.MARGIN_L + i * width + 0.03, 0.36, width - 0.05, 0.52))
            counts = rp.draw_mesh(
                ax, mesh, scene.geometry, scene.channels_r_mm, inst["channel_diameter_mm"], label
            )
            for body, c in counts.items():
                rows.append([label, body, c["elements"], c["nodes"], cfg["solver"]["refine"]])
        rp.draw_table(
            fig,
            (rp.MARGIN_L, 0.27, 0.45),
            ["configuration", "body", "elements (Q2/Q1, 9-node)", "nodes", "refine level"],
            rows,
            title="Mesh",
        )
        g = scenes[0][1]["geometry"]
        inst = scenes[0][1]["instruments"]
        radii = _scene_geometry(scenes[0][1], scenes[0][2])[0].channels_r_mm
        facts = [
            (
                "disc",
                f"r 0–{g['disc_radius_mm']:g} mm, z 0–{g['disc_height_mm']:g} mm, bottom fixed and "
                "impervious, p = 0 on free surfaces",
            ),
            (
                "indenter",
                f"rigid impervious sphere R = {g['indenter_radius_mm']:g} mm, centre z = "
                f"{g['indenter_center_z_mm']:g} mm; frictionless contact",
            ),
            (
                "gauges P1–P4",
                f"at r = {', '.join(f'{r:g}' for r in radii)} mm under the "
                f"disc, openings {inst['channel_diameter_mm']:g} mm",
            ),
            ("meniscus", "wedge r 10–20 mm on the disc, top on the indenter sphere (where present)"),
        ]
        rp.kv_table(fig, (0.53, 0.27, 0.445), facts, title="Rig (001 Fig. 4, App. F)", width_chars=62)
        return fig

    return build


def load_page(
    histories: list[tuple[str, np.ndarray, np.ndarray, float]],
    subtitle: str,
    table: list[tuple[str, object]] | None = None,
) -> Callable:
    """Force on the indenter against time: the main-load increment (with a zoom on the end of
    the stream) and the total with the preload; ``table`` lists the load record beside them."""

    def build():
        fig = rp.new_page("Load history", subtitle)
        right = 0.60 if table else rp.MARGIN_R
        w = right - rp.MARGIN_L - 0.04
        ax1 = fig.add_axes((rp.MARGIN_L + 0.03, 0.53, w * 0.66, 0.32))
        zoom = fig.add_axes((rp.MARGIN_L + 0.03 + w * 0.76, 0.53, w * 0.24, 0.32))
        ax2 = fig.add_axes((rp.MARGIN_L + 0.03, 0.12, w, 0.30))
        styles = ["-", "--", "-.", ":"]
        for i, (label, t, f, pre) in enumerate(histories):
            for ax in (ax1, zoom):
                ax.plot(t, f, ls=styles[i % 4], lw=1.3, label=label)
            ax2.plot(t, f + pre, ls=styles[i % 4], lw=1.3, label=f"{label} (preload {pre:.3g} N)")
        zoom.set_xlim(1.3, 2.1)
        fmax = max(float(np.max(f)) for _, _, f, _ in histories) if histories else 1.0
        zoom.set_ylim(0.85 * fmax, 1.03 * fmax)
        for ax in (ax1, ax2, zoom):
            rp.mark_times(ax)
            ax.set_xlabel("t (s), from the start of the main load")
            ax.grid(True, alpha=0.25)
        ax1.legend(loc="lower right")
        ax2.legend(loc="lower right")
        zoom.set_xlabel("t (s)")
        zoom.set_ylabel("F (N)")
        zoom.set_title("End of the stream (T2)", pad=12)
        ax1.set_ylabel("main-load increment F (N)")
        ax1.set_title("Balance-arm force on the indenter (main load, T1–T5 marked)", pad=12)
        ax2.set_ylabel("total force on the indenter (N)")
        ax2.set_title("Preload + main load", pad=12)
        if table:
            rp.kv_table(fig, (0.63, rp.CONTENT_TOP, 0.345), table, title="Load record", width_chars=50)
        return fig

    return build


def history_from_config(cfg: dict, source: str, t: np.ndarray):
    from vlab.scenes.indentation import scene_from_config

    scene = scene_from_config(cfg, source)
    return scene.history(t), scene.preload_N


def bars_page(title: str, subtitle: str, values: Mapping, labels: list[str], sds: Mapping | None) -> Callable:
    def build():
        fig = rp.new_page(title, subtitle)
        rp.five_time_bars(
            fig, (rp.MARGIN_L + 0.02, 0.13, rp.MARGIN_R - rp.MARGIN_L - 0.03, 0.71), values, labels, sds
        )
        return fig

    return build


def run_common(res: RunFolder) -> list[tuple[str, object]]:
    rec = res.record
    return [
        ("scene file", rec.get("source")),
        ("command", " ".join(map(str, rec.get("command", [])))),
        ("kind", rec["config"].get("kind")),
        ("description", rec["config"].get("description")),
        ("configuration hash", rec.get("config_hash")),
        ("seed", rec.get("seed")),
        ("run written", mtime(res.folder / "run.json")),
        ("report built", now()),
    ]


def material_text(sec: dict) -> str:
    """A material section's set values, ``key = value unit``: the names, then every parameter a
    registered law declares (in declaration order), with its unit."""
    from vlab.physics.laws import all_params

    params = all_params()
    items = [(k, "") for k in ("material", "solid", "permeability") if sec.get(k) is not None]
    items += [(k, p.unit) for k, p in params.items() if sec.get(k) is not None]
    return ", ".join(f"{k} = {rp.fmt(sec[k])}{' ' + u if u else ''}" for k, u in items)


def solver_page(res: RunFolder, subtitle: str):
    s = res.record.get("solver", {})
    fig = rp.new_page("Solver statistics", subtitle)
    counts = [
        (k, s.get(k))
        for k in (
            "n_dofs",
            "steps",
            "newton_iterations",
            "factorizations",
            "solves",
            "cutbacks",
            "rejected_steps",
        )
        if k in s
    ]
    info = res.record.get("info", {})
    counts += [
        (k, v) for k, v in info.items() if k in ("n_elements", "characteristic_time_s", "distinct_step_sizes")
    ]
    y = rp.kv_table(
        fig,
        (rp.MARGIN_L, rp.CONTENT_TOP, 0.40),
        counts,
        title="Counts",
        header=("statistic", "value"),
        width_chars=20,
    )
    times = [
        (k, s.get(k))
        for k in (
            "assembly_s",
            "factorization_s",
            "solve_s",
            "contact_s",
            "other_s",
            "wall_s",
            "total_wall_s",
        )
        if k in s
    ]
    y = rp.kv_table(
        fig,
        (rp.MARGIN_L, y - 0.03, 0.40),
        times,
        title="Wall time (s)",
        header=("part", "seconds"),
        width_chars=20,
    )
    notes = s.get("notes") or []
    rp.note(
        fig,
        rp.MARGIN_L,
        y - 0.03,
        "Notes: " + ("; ".join(map(str, notes)) if notes else "none (no cut-backs or warnings recorded)"),
        width=80,
    )
    ax = fig.add_axes((0.55, 0.15, 0.4, 0.65))
    parts = [
        (k.replace("_s", ""), s.get(k, 0.0) or 0.0)
        for k in ("assembly_s", "factorization_s", "solve_s", "contact_s", "other_s")
    ]
    ax.barh([p for p, _ in parts], [v for _, v in parts], color=["C0", "C1", "C2", "C3", "C7"])
    ax.set_xlabel("wall time (s)")
    ax.set_title(f"Where the solver's {rp.fmt(s.get('wall_s'), 3)} s went")
    ax.invert_yaxis()
    ax.grid(True, axis="x", alpha=0.3)
    return fig


def run_subtitle(res: RunFolder) -> str:
    """The subtitle of every page of a run report: kind, folder, scene file, description."""
    cfg = res.record["config"]
    return (
        f"{cfg.get('kind', '?')} run {res.folder.name} of {res.record.get('source', '?')}: "
        f"{cfg.get('description', '')}"
    )


def run_name(res: RunFolder) -> str:
    """The run's scene name (the scene file's stem, else the folder's name)."""
    return Path(res.record.get("source", res.folder.name)).stem


def run_metadata(res: RunFolder) -> dict:
    cfg = res.record["config"]
    kind = cfg.get("kind", "?")
    return metadata(
        f"vlab run report: {res.folder.name}",
        f"{kind}: {cfg.get('description', '')}",
        str(res.record.get("config_hash", "unknown")),
        f"run; {kind}; {run_name(res)}",
    )
