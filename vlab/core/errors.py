"""Every exception a user of vlab can meet, in one light module (no numpy, no pandas).

The command line turns the *input* errors into one line and exit status 2, a stopped solve
into one line and exit status 1 (:data:`INPUT_ERRORS`, :class:`SolverError`).
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration problem, reported as ``file: key: what is wrong``."""

    def __init__(self, source: str, key: str, message: str):
        self.source, self.key, self.message = source, key, message
        where = f"{source}: " if source else ""
        what = f"{key}: " if key else ""
        super().__init__(f"{where}{what}{message}")

    def __reduce__(self):  # survives a process pool (the default pickles only the message)
        return type(self), (self.source, self.key, self.message)


class OutputError(OSError):
    """The output folder cannot be created or written."""


class InputFileError(ValueError):
    """An input file that vlab will not read: not a regular file (a FIFO, a device, a folder),
    larger than its stated limit, or not text; the message names the file, never its content."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived (``signum``); ``note`` says what was kept, if anything (a sweep
    keeps its finished runs), else nothing was written."""

    def __init__(self, signum: int, note: str = ""):
        self.signum, self.note = signum, note
        super().__init__(note or f"signal {signum}")

    def __reduce__(self):
        return type(self), (self.signum, self.note)


class MeasurementFileError(ValueError):
    """A measurement file (or data meant for one) that breaks the format; names file and place."""


class LoadFileError(ValueError):
    """A force-history file that cannot be read or violates the conventions."""


class SolverError(RuntimeError):
    """A step could not be solved (singular system, non-finite result, no convergence)."""


class StepFailure(SolverError):
    """A step's nonlinear iteration did not converge; a shorter step may."""


class MaterialError(ValueError):
    """A material parameter outside its admissible range."""


class ParameterError(MaterialError):
    """A material parameter missing or out of range, naming the key."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(message)

    def __reduce__(self):
        return type(self), (self.key, self.args[0])


class MaterialLookupError(KeyError):
    """A material name the library does not have."""

    def __str__(self) -> str:
        return str(self.args[0])


class GeometryError(ValueError):
    """A rig geometry that cannot be built, naming the configuration key."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(message)

    def __reduce__(self):
        return type(self), (self.key, self.args[0])


class MeshError(ValueError):
    """A mesh that cannot be built (inverted or degenerate elements, bad blocks)."""


class MeasurementError(ValueError):
    """Physical input the acquisition cannot take (missing columns, non-finite values, bad times)."""


class CalibrationError(ValueError):
    """A calibration that cannot be set up (unknown parameter, bad bounds, no data in window)."""


class ScenePathError(KeyError, ValueError):
    """A dotted path that names no value of a scene (:func:`vlab.rig.library.scene_value`).

    ``problem`` is ``"unknown"`` (no such key: ``level`` is the dotted prefix where the path
    left the scene, ``keys`` the keys there, or None where that prefix is a value) or
    ``"table"`` (the path names a table: ``keys`` are its keys).  ``where`` and ``allowed`` say
    the same in words, for callers that phrase their own message."""

    def __init__(self, path: str, problem: str, level: str, keys: tuple[str, ...] | None):
        self.path, self.problem, self.level, self.keys = path, problem, level, keys
        self.where = f"in [{level}]" if level else "at the top level"
        self.allowed = ", ".join(sorted(keys)) if keys is not None else "nothing (a value)"
        if problem == "table":
            message = f"{path!r} is a table of the scene, not a value; e.g. {path}.{(keys or ('?',))[0]}"
        else:
            message = f"unknown scene path {path!r}; allowed {self.where}: {self.allowed}"
        super().__init__(message)

    def __reduce__(self):
        return type(self), (self.path, self.problem, self.level, self.keys)

    def __str__(self) -> str:
        return str(self.args[0])


# what the command line reports as bad input (exit status 2)
INPUT_ERRORS = (ConfigError, OutputError, MeasurementFileError, LoadFileError, InputFileError)
