"""Validation report PDFs of a run, calibration, study, sweep or characterisation folder:
``vlab report DIR [--out reports/NAME.pdf]``.

:func:`build_report` reads what a command wrote into its folder (:mod:`vlab.report.readers`;
the kind of folder is the record it holds, :data:`vlab.report.readers.SOURCE_RECORDS`) and lays it
out as a multi-page vector PDF (matplotlib's PdfPages, Agg, no window) that a reviewer reads
without running anything.  A study folder gets the study pages (:mod:`vlab.report.study_pages`),
a calibration folder those of :mod:`vlab.report.calibration_folder`, a sweep folder (``vlab
sweep``) those of :mod:`vlab.report.sweep_pages`.  A run folder gets the page set that its scene
kind names (``vlab.scenes.KINDS[kind].report``), looked up in :data:`PAGE_SETS`: ``"rig"``
(:mod:`vlab.report.rig_pages`) and ``"verification"`` (:mod:`vlab.report.verification_pages`) are
registered here, and so are the characterisation tests' ``"unconfined_steps"`` and
``"falling_head"`` (:mod:`vlab.report.characterisation_pages`, which also draws the folder of
``vlab characterise``); a kind that is not registered, or whose page set is not, or a record whose
config does not validate against its kind's schema (a record relabelled with another kind), is a
ConfigError naming the folder.  A new scene kind's pages are one ``PAGE_SETS.add(name, function)`` away.

The PDF's metadata carry the Title, Author ``vlab``, Subject and Keywords with the
configuration hash (a sweep's: its base configuration's).  ``--out`` is checked before anything
is read or drawn (not a folder, not inside the source folder, writable); the PDF is written
atomically (:func:`vlab.io.output.write_output_file`).
"""

from __future__ import annotations

import copy
import os
import warnings
from collections.abc import Callable
from pathlib import Path

import matplotlib

from vlab.core.errors import ConfigError, OutputError
from vlab.core.registry import Registry
from vlab.io.config import display_path, validate
from vlab.io.folders import check_output_file, write_output_file
from vlab.report import layout as rp
from vlab.report.calibration_folder import calibration_folder_pages
from vlab.report.characterisation_pages import (
    characterisation_pages,
    falling_head_pages,
    unconfined_steps_pages,
)
from vlab.report.readers import (
    RunFolder,
    folder_error,
    read_calibration,
    read_run,
    read_study,
    read_sweep_folder,
    source_kind,
)
from vlab.report.rig_pages import rig_pages
from vlab.report.selection_pages import selection_pages
from vlab.report.study_pages import study_pages
from vlab.report.sweep_pages import sweep_pages
from vlab.report.verification_pages import verification_pages
from vlab.scenes import KINDS

PageSet = Callable[[RunFolder], tuple[list[Callable], dict]]
"""A run folder -> (page builders, each returning one Figure; the PDF's metadata)."""

PAGE_SETS: Registry[PageSet] = Registry("report page set")
PAGE_SETS.add("rig", rig_pages)
PAGE_SETS.add("verification", verification_pages)
PAGE_SETS.add("unconfined_steps", unconfined_steps_pages)
PAGE_SETS.add("falling_head", falling_head_pages)
PAGE_SETS.add("selection", selection_pages)  # a study folder with candidate classes


def build_report(source_dir: Path | str, out_pdf: Path | str) -> Path:
    """Write the report of a run, calibration, study, sweep or characterisation folder to
    ``out_pdf`` (atomically); return its path."""
    source_dir = Path(source_dir)
    out_pdf = check_output_file(out_pdf, ("a PDF", b"%PDF"))  # an earlier report, nothing else
    src, dst = os.path.realpath(source_dir), os.path.realpath(out_pdf)
    if os.path.commonpath([src, dst]) == src:
        raise OutputError(
            f"{display_path(out_pdf)}: inside the folder {display_path(source_dir)}, whose files its "
            "record lists; write the report elsewhere"
        )
    pages, meta = _pages_of(source_dir)  # the folder read and checked before the file is begun
    return write_output_file(out_pdf, lambda tmp: _save(tmp, pages, meta))


def build_report_into(folder: Path | str, name: str, shown_as: str) -> Path:
    """The report of a folder being written (the staging folder of a transaction) as one of
    its own files, ``name``; the pages call the folder ``shown_as`` (the name it gets when the
    transaction ends, not the staging folder's).  The caller lists the file in the folder's
    record afterwards."""
    folder = Path(folder)
    pages, meta = _pages_of(folder, shown_as)
    return write_output_file(folder / name, lambda tmp: _save(tmp, pages, meta))


def _pages_of(source_dir: Path, shown_as: str | None = None) -> tuple[list[Callable], dict]:
    kind = source_kind(source_dir)
    if kind == "study":
        res = read_study(source_dir)
        return (PAGE_SETS["selection"] if "selection" in res.record else study_pages)(res)
    if kind == "characterisation":
        return characterisation_pages(source_dir, shown_as)
    if kind == "calibration":
        return calibration_folder_pages(read_calibration(source_dir))
    if kind == "sweep":
        return sweep_pages(read_sweep_folder(source_dir))
    return run_pages(read_run(source_dir))


def default_output(source_dir: Path | str) -> Path:
    """``reports/<folder name>.pdf``."""
    name = Path(source_dir).resolve().name or "report"
    return Path("reports") / f"{name}.pdf"


def _save(path: Path, builders: list[Callable], meta: dict) -> None:
    """Build the pages one at a time (each numbered ``page i of n``) into a PdfPages file."""
    from matplotlib.backends.backend_pdf import PdfPages

    info = {k: v for k, v in meta.items() if not k.startswith("_")}
    footer = f"vlab report · {meta['Title']} · configuration hash {meta['_hash']}"
    with matplotlib.rc_context(rp.RC), PdfPages(path, metadata=info) as pdf:
        for i, build in enumerate(builders, 1):
            try:
                fig = build()
            except (KeyError, IndexError, TypeError, ValueError) as exc:  # one bad page spoils no other
                warnings.warn(
                    f"report page {i} could not be drawn: {type(exc).__name__}: {exc}", stacklevel=2
                )
                fig = rp.new_page(f"Page {i}: could not be drawn", "the results lack what this page needs")
                rp.note(fig, rp.MARGIN_L, rp.CONTENT_TOP, f"{type(exc).__name__}: {exc}", fontsize=10)
            rp.add_footer(fig, footer, i, len(builders))
            pdf.savefig(fig)
            fig.clear()


def run_pages(res: RunFolder) -> tuple[list[Callable], dict]:
    """The pages of a run folder: the page set that its scene kind names."""
    kind = res.record["config"].get("kind")
    if not isinstance(kind, str) or kind not in KINDS:
        raise folder_error(
            res.folder,
            f"run.json: scene kind {kind!r} is not a registered scene kind "
            f"({', '.join(KINDS)}); no report for it",
        )
    try:  # a record's config validates against its own kind's schema; another kind's does not
        validate(copy.deepcopy(res.record["config"]), KINDS[kind].schema(), "run.json")
    except ConfigError as exc:
        raise folder_error(
            res.folder,
            f"run.json: its config is not a {kind!r} scene ({exc.key}: {exc.message}); no report for it",
        ) from None
    name = KINDS[kind].report
    if name not in PAGE_SETS:
        raise folder_error(
            res.folder,
            f"run.json: scene kind {kind!r} names the report page set {name!r}, "
            f"which is not registered ({', '.join(PAGE_SETS)}); no report for it",
        )
    return PAGE_SETS[name](res)


__all__ = ["PAGE_SETS", "PageSet", "build_report", "default_output", "run_pages"]
