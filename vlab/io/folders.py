"""Result folders as one transaction, their file lists, and the checks of a folder against them.

A command's result folder is written as one transaction (:class:`OutputFolder`): every file goes
into a fresh hidden sibling folder, the record (``run.json``, ``study.json``,
``calibration.json``, ``sweep.json``, ``bench.json``, ``characterisation.json``:
:data:`RECORDS`) last, listing every file
with its size and sha256 (:func:`write_record`); then the sibling is swapped in for the folder
with one rename (an atomic exchange where the system has one) and the old folder removed.  A
failure or an interruption before the swap removes the sibling: the folder is as it was, and no
empty folder is left.  A reused folder is replaced as a whole, so no file of an earlier run stays
beside the new ones; only a folder that vlab wrote (every file listed in its record) or an empty
one is ever replaced, anything else is refused before any work.  Readers check a folder against
its record (:func:`verify_folder`) and refuse one whose files do not match.

Single output files (a report PDF) are checked before any work (:func:`check_output_file`) and
written atomically (:func:`write_output_file`); files added to a shared folder (``vlab
synthesize``) are moved in together (:class:`FilesInto`).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import secrets
import shutil
import signal
import stat
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from vlab.core.errors import ConfigError, OutputError
from vlab.io.config import display_path, read_text_file
from vlab.io.output import DIR_MODE, atomic_write, write_json

RECORDS = ("run.json", "study.json", "calibration.json", "sweep.json", "bench.json", "characterisation.json")
MAX_RECORD_BYTES = 256 << 20  # a record's JSON (a sweep's lists every part: ~150 bytes each)
_STAGE = ".vlab-"  # hidden siblings: .<name>.vlab-<token>.tmp (staging), .<name>.vlab-old-<token>

# ----------------------------------------------------------------------------- signals


@contextmanager
def held_signals() -> Iterator[None]:
    """SIGINT and SIGTERM wait until the block is done (a folder swap, a cleanup), then act as
    they would have.  Python runs signal handlers in the main thread only; elsewhere this does
    nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def defer(signum, frame):  # noqa: ARG001
        pending.append(signum)

    old = {s: signal.signal(s, defer) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        if pending:
            signal.raise_signal(pending[0])


# ----------------------------------------------------------------------------- file lists


def file_digest(path: Path) -> tuple[int, str]:
    """(size, sha256) of a regular file, read in blocks; anything else raises OutputError."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    fd = os.open(path, flags)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise OutputError(f"{display_path(path)}: not a regular file")
        h = hashlib.sha256()
        size = 0
        while chunk := os.read(fd, 1 << 20):
            h.update(chunk)
            size += len(chunk)
    finally:
        os.close(fd)
    return size, h.hexdigest()


def _walk(folder: Path, skip_nested: bool) -> Iterator[str]:
    """Every entry below ``folder`` that is not a folder, as a POSIX path relative to it, sorted;
    with ``skip_nested``, subfolders holding a vlab record are left out (they are checked against
    their own record)."""
    for root, dirs, files in os.walk(folder):
        rel_root = Path(root).relative_to(folder)
        if skip_nested and rel_root.parts:
            if any(os.path.isfile(os.path.join(root, r)) for r in RECORDS):
                dirs[:] = []
                continue
        dirs.sort()
        for d in list(dirs):
            if os.path.islink(os.path.join(root, d)):
                files.append(d)  # a link to a folder is listed (and refused) as a file
                dirs.remove(d)
        for f in sorted(files):
            yield (rel_root / f).as_posix()


def manifest(folder: Path, record_name: str, files: list[str] | None = None) -> dict[str, dict]:
    """``{relative path: {"bytes": n, "sha256": hex}}`` of ``files`` (default: every file below
    ``folder`` but the record itself and nested result folders)."""
    folder = Path(folder)
    names = files if files is not None else [f for f in _walk(folder, True) if f != record_name]
    out = {}
    for rel in names:
        size, digest = file_digest(folder / rel)
        out[rel] = {"bytes": size, "sha256": digest}
    return out


def write_record(folder: Path, record_name: str, rec: dict, files: list[str] | None = None) -> dict:
    """Write the record ``rec`` into ``folder`` (atomically) with ``files``: the list of every
    other file of the folder (or of ``files``) with its size and sha256.  Written last."""
    rec = {**rec, "files": manifest(Path(folder), record_name, files)}
    write_json(Path(folder) / record_name, rec)
    return rec


def seal(folder: Path | str, record_name: str) -> dict:
    """Add to a folder's record the list of the folder's files as they are now (a folder put
    together by hand or by another tool, e.g. in tests); return the record."""
    return write_record(Path(folder), record_name, read_record(Path(folder), record_name))


def read_record(folder: Path, record_name: str) -> dict:
    """A folder's record as a dict (bounded size); a ConfigError naming the folder otherwise."""
    folder = Path(folder)
    label = display_path(folder)

    def fail(problem: str) -> ConfigError:
        return ConfigError(label, "", f"{record_name}: {problem}")

    text = read_text_file(folder / record_name, MAX_RECORD_BYTES, "JSON record", fail)
    try:
        rec = json.loads(text)
    except ValueError as exc:
        raise fail(f"cannot be read as JSON ({exc})") from None
    if not isinstance(rec, dict):
        raise fail("not a JSON object: not a vlab record")
    return rec


def verify_folder(folder: Path, record_name: str, rec: dict | None = None) -> dict:
    """Check a result folder against its record: every listed file present with its size and
    sha256, and no other file (nested result folders aside).  Returns the record; a folder that
    does not match raises one ConfigError naming the folder and the first file that differs."""
    folder = Path(folder)
    label = display_path(folder)
    rec = read_record(folder, record_name) if rec is None else rec

    def fail(problem: str) -> ConfigError:
        return ConfigError(label, "", problem)

    files = rec.get("files")
    if not isinstance(files, dict):
        raise fail(
            f"{record_name} lists no files (written by an older vlab, by hand, or not finished): "
            "cannot tell whether the folder is complete; rerun the command that wrote it"
        )
    for rel, entry in files.items():
        parts = Path(rel).parts
        if not isinstance(entry, dict) or Path(rel).is_absolute() or ".." in parts or not parts:
            raise fail(f"{record_name}: a malformed file entry")
        path = folder / rel
        if not os.path.lexists(path):
            raise fail(f"{rel}, listed in {record_name}, is missing (the folder is incomplete)")
        try:
            size, digest = file_digest(path)
        except OSError as exc:
            raise fail(f"{rel}: cannot be read ({getattr(exc, 'strerror', None) or exc})") from None
        if size != entry.get("bytes") or digest != entry.get("sha256"):
            raise fail(
                f"{rel} does not match {record_name} (its size or sha256 differs: changed, or written "
                "by another run)"
            )
    for rel in _walk(folder, True):
        if rel != record_name and rel not in files:
            raise fail(f"{rel} is not listed in {record_name} (a file of another run, or added later)")
    return rec


# ----------------------------------------------------------------------------- one transaction


def _writable_dir(folder: Path, label: str) -> None:
    """Prove that entries can be made in the existing folder ``folder`` (and leave none)."""
    try:
        probe = tempfile.mkdtemp(prefix=".vlab-probe-", dir=folder)
        os.rmdir(probe)
    except OSError as exc:
        raise OutputError(f"{label}: the output folder cannot be written ({exc.strerror or exc})") from None


def _existing_ancestor(path: Path, label: str) -> Path:
    """The nearest existing ancestor of ``path`` (which must be a folder)."""
    p = Path(os.path.abspath(path))
    for anc in p.parents:
        if os.path.lexists(anc):
            if not anc.is_dir():
                raise OutputError(
                    f"{label}: the output folder cannot be written ({display_path(anc)} is not a folder)"
                )
            return anc
    raise OutputError(f"{label}: the output folder cannot be written (no existing parent)")


def _make_parents(folder: Path) -> list[Path]:
    """Create the missing ancestors of ``folder`` (itself included); return those made."""
    made = []
    for anc in [*reversed(Path(os.path.abspath(folder)).parents), Path(os.path.abspath(folder))]:
        if not os.path.lexists(anc):
            os.mkdir(anc)
            made.append(anc)
    return made


def _remove_made(made: list[Path]) -> None:
    for d in reversed(made):
        try:
            os.rmdir(d)
        except OSError:
            break


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where unavailable."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    return fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


def _swap_in(stage: Path, folder: Path) -> None:
    """Put ``stage`` where ``folder`` is (one rename, or an atomic exchange), remove the old."""
    if not os.path.lexists(folder):
        os.rename(stage, folder)
        return
    if _exchange(stage, folder):
        shutil.rmtree(stage, ignore_errors=True)  # stage now holds the old folder
        return
    old = folder.with_name(f".{folder.name}{_STAGE}old-{secrets.token_hex(4)}")
    os.rename(folder, old)
    os.rename(stage, folder)
    shutil.rmtree(old, ignore_errors=True)


def replaceable(folder: Path, label: str, records: tuple[str, ...] = RECORDS) -> None:
    """Refuse (OutputError) to replace an existing folder unless it is empty or a vlab result
    folder holding only the files its record lists."""
    entries = os.listdir(folder)
    if not entries:
        return
    present = [r for r in records if (folder / r).is_file()]
    if not present:
        raise OutputError(
            f"{label}: exists and is not a vlab result folder (no {', '.join(records)}); it is not "
            "replaced: give a new or an empty folder"
        )
    try:
        verify_folder(folder, present[0])
    except ConfigError as exc:
        raise OutputError(
            f"{label}: exists and is not exactly a vlab result folder ({exc.message}); it is not "
            "replaced: move what you keep, or give another folder"
        ) from None


class OutputFolder:
    """A result folder written as one transaction (module docstring).

    Constructing it checks the folder, creating nothing: an existing path that is not a folder,
    a folder that is neither empty nor a vlab result folder, one holding the working directory,
    and a location that cannot be written are refused (OutputError) before any work is done.
    :meth:`writing` is the block that fills the staging folder; leaving it normally swaps the
    staging folder in, leaving it by an exception (or an interruption) removes it."""

    def __init__(self, folder: Path | str, own: Callable[[Path, str], None] | None = None):
        """``own(folder, label)`` checks that an existing folder may be replaced (default
        :func:`replaceable`)."""
        self.folder = Path(folder)
        self.label = display_path(folder)
        target = Path(os.path.abspath(self.folder))
        if target.parent == target:
            raise OutputError(f"{self.label}: a file system root cannot be a result folder")
        cwd = Path(os.getcwd())
        real = Path(os.path.realpath(target))
        if cwd in (target, real) or target in cwd.parents or real in cwd.parents:
            raise OutputError(
                f"{self.label}: holds the working directory, which a result folder replaced as a "
                "whole would remove; give another folder"
            )
        if os.path.lexists(target):
            if not target.is_dir():
                raise OutputError(
                    f"{self.label}: the output folder cannot be written (it exists and is not a folder)"
                )
            self.target = target.resolve()  # a link to a folder: its target is replaced
            (own or replaceable)(self.target, self.label)
            _writable_dir(self.target.parent, self.label)
        else:
            self.target = target
            _writable_dir(_existing_ancestor(target, self.label), self.label)

    def writing(self):
        """The staging folder to write into; swapped in for the folder at the end of the block."""
        return _staged(self.target, self.label, _swap_in, "the results could not be put in place")


class FilesInto:
    """Files added to a folder as one transaction, where the folder is shared (``vlab synthesize
    --out measurements`` adds to a folder that holds a README and other files): the files are
    written into a hidden staging sibling, then moved in together with SIGINT and SIGTERM held
    (a new folder is the staging folder renamed).  A failure or an interruption before that
    removes the staging folder and any folder made for it.  Constructing it checks, creating
    nothing, that ``folder`` is a folder (or can be made) and can be written."""

    def __init__(self, folder: Path | str):
        self.folder = Path(folder)
        self.label = display_path(folder)
        target = Path(os.path.abspath(self.folder))
        if os.path.lexists(target):
            if not target.is_dir():
                raise OutputError(
                    f"{self.label}: the output folder cannot be written (it exists and is not a folder)"
                )
            self.target = target.resolve()
            _writable_dir(self.target, self.label)
            _writable_dir(self.target.parent, self.label)
        else:
            self.target = target
            _writable_dir(_existing_ancestor(target, self.label), self.label)

    def writing(self):
        """The staging folder to write the files into; moved in at the end of the block."""
        return _staged(self.target, self.label, _move_files_in, "the files could not be put in place")


def _move_files_in(stage: Path, target: Path) -> None:
    """A new folder is the staging folder renamed; an existing one receives its files."""
    if not os.path.lexists(target):
        os.rename(stage, target)
        return
    for name in sorted(os.listdir(stage)):
        os.replace(stage / name, target / name)
    os.rmdir(stage)


@contextmanager
def _staged(target: Path, label: str, finish: Callable[[Path, Path], None], failed: str) -> Iterator[Path]:
    """A hidden staging sibling of ``target`` to write into; ``finish(stage, target)`` puts it
    in place with SIGINT and SIGTERM held.  Any failure or interruption before that removes the
    staging folder and the parents made for it."""
    made: list[Path] = []
    stage = None
    try:
        try:
            made = _make_parents(target.parent)
            stage = Path(tempfile.mkdtemp(prefix=f".{target.name}{_STAGE}", suffix=".tmp", dir=target.parent))
            os.chmod(stage, DIR_MODE)
        except OSError as exc:
            raise OutputError(
                f"{label}: the output folder cannot be written ({exc.strerror or exc})"
            ) from None
        yield stage
        with held_signals():
            try:
                finish(stage, target)
            except OSError as exc:
                raise OutputError(f"{label}: {failed} ({exc.strerror or exc})") from None
    except BaseException:
        with held_signals():
            if stage is not None:
                shutil.rmtree(stage, ignore_errors=True)
            _remove_made(made)
        raise


def check_output_file(path: Path | str, replaces: tuple[str, bytes] | None = None) -> Path:
    """Check, creating nothing, that a single output file (a report PDF, an imported measurement)
    can be written at ``path``: not an existing folder or special file, in a location that can be
    written.  With ``replaces = (what, signature)`` an existing file is replaced only if it begins
    with ``signature`` (it is an earlier output of the same kind: ``what``); any other file -- a
    measurement under a report's name, the input of an import -- is refused, not overwritten."""
    path = Path(path)
    label = display_path(path)
    if os.path.lexists(path):
        if path.is_dir():
            raise OutputError(f"{label}: is a folder; expected the name of the file to write")
        if not path.is_file():
            raise OutputError(f"{label}: exists and is not a regular file; it is not replaced")
        if replaces is not None:
            what, signature = replaces
            try:
                with open(path, "rb") as fh:
                    head = fh.read(len(signature))
            except OSError as exc:
                raise OutputError(f"{label}: exists and cannot be read ({exc.strerror or exc})") from None
            if head != signature:
                raise OutputError(
                    f"{label}: exists and is not {what}; it is not replaced (remove it or give another name)"
                )
        _writable_dir(Path(os.path.abspath(path)).parent, label)
    else:
        _writable_dir(_existing_ancestor(path, label), label)
    return path


def write_output_file(path: Path | str, write: Callable[[Path], None]) -> Path:
    """:func:`atomic_write` at ``path``, making missing parent folders (removed again if the
    write fails or is interrupted)."""
    path = Path(path)
    made: list[Path] = []
    try:
        try:
            made = _make_parents(Path(os.path.abspath(path)).parent)
        except OSError as exc:
            raise OutputError(f"{display_path(path)}: cannot be written ({exc.strerror or exc})") from None
        atomic_write(path, write)
    except BaseException:
        with held_signals():
            _remove_made(made)
        raise
    return path
