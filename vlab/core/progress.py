"""Progress of long work: a hook that the time stepper calls after each step and that the command
line connects to a progress bar on a terminal.

Nothing is shown, and nothing heavy is imported, unless a reporter is installed
(:func:`reporting`); a reporter is called as ``reporter(t, t_end)`` with the simulated time of the
current solve and its end.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

Reporter = Callable[[float, float], None]

_reporter: Reporter | None = None


def advance(t: float, t_end: float) -> None:
    """The current solve has reached simulated time ``t`` of ``t_end``."""
    if _reporter is not None:
        _reporter(t, t_end)


@contextmanager
def reporting(reporter: Reporter | None) -> Iterator[None]:
    """Send the progress inside the block to ``reporter`` (None: to nobody)."""
    global _reporter
    before, _reporter = _reporter, reporter
    try:
        yield
    finally:
        _reporter = before


__all__ = ["Reporter", "advance", "reporting"]
