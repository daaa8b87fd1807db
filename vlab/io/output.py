"""Writing results: atomic files, the run record (run.json) and the recorded command.

Every file is written to a temporary name beside it and renamed into place
(:func:`atomic_write`), so a reader never sees a half-written file; a result folder as a
whole is one transaction (:mod:`vlab.io.folders`).  ``run.json`` records the resolved
configuration, its hash, the package versions, the random seed, the solver statistics and the
command as ``vlab ...`` with the paths as given (:func:`command`): no absolute path of the
machine.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from vlab.core.errors import OutputError
from vlab.io.config import display_argument, display_path
from vlab.io.table import as_table

PACKAGES = ("vlab", "numpy", "scipy", "pandas", "matplotlib", "lmfit", "meshio")


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = "not installed"
    return out


def config_hash(cfg: Any) -> str:
    """A short, stable hash of a configuration (sorted JSON)."""
    text = json.dumps(cfg, sort_keys=True, default=_json_default)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"cannot write {type(o).__name__} to JSON")


def _finite(o: Any) -> Any:
    """Replace non-finite floats by None so the JSON stays standard (and says so)."""
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def check_writable(folder: Path) -> Path:
    """Create ``folder`` if needed and prove it is writable (a folder that is not one
    transaction: :class:`OutputFolder` checks without creating anything)."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".vlab-probe-", delete=True):
            pass
    except OSError as exc:
        raise OutputError(f"{folder}: the output folder cannot be written ({exc.strerror or exc})") from None
    return folder


def _umask() -> int:
    umask = os.umask(0)  # the only way to read it; set back at once, at import (no threads yet)
    os.umask(umask)
    return umask


_UMASK = _umask()
_FILE_MODE = 0o666 & ~_UMASK  # an ordinary new file's permissions
DIR_MODE = 0o777 & ~_UMASK  # an ordinary new folder's


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it over ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, _FILE_MODE)  # mkstemp makes the file private; results are for sharing
    try:
        write(tmp_path)
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def write_json(path: Path, data: Any) -> None:
    text = json.dumps(_finite(data), indent=2, sort_keys=False, default=_json_default, allow_nan=False)
    write_text(path, text + "\n")


def write_csv(path: Path, data) -> None:
    """A table (a :class:`~vlab.io.table.Table`, a mapping of columns or a DataFrame) as CSV with
    10 significant digits (beyond any solver or instrument accuracy); refuses NaN or infinite
    values."""
    table = as_table(data)
    table.check_finite(Path(path).name)
    write_text(path, table.to_csv_text())


def run_record(
    cfg: dict, source: str, stats: dict, info: dict, seed: int | None, extra: dict | None = None
) -> dict:
    rec = {
        "vlab_run": 1,
        "source": display_path(source),
        "command": recorded_command(),
        "config_hash": config_hash(cfg),
        "config": cfg,
        "seed": seed,
        "versions": versions(),
        "platform": platform.platform(),
        "solver": stats,
        "info": info,
    }
    if extra:
        rec.update(extra)
    return rec


# ----------------------------------------------------------------------------- the command


_COMMAND: list[str] | None = None


@contextmanager
def command(argv: list[str]) -> Iterator[None]:
    """Record ``vlab <argv>`` as the command of what is written inside the block (the command line
    sets it): as the user gave it, but with absolute paths relative to the working directory
    (:func:`~vlab.io.config.display_argument`)."""
    global _COMMAND
    before, _COMMAND = _COMMAND, ["vlab", *(display_argument(str(a)) for a in argv)]
    try:
        yield
    finally:
        _COMMAND = before


def recorded_command() -> list[str]:
    """The command that is writing: ``vlab ...`` from the command line, else the program's name
    (not its path) and its arguments."""
    if _COMMAND is not None:
        return list(_COMMAND)
    prog = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "python"
    return [prog or "python", *map(display_argument, sys.argv[1:])]
