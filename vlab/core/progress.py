"""Progress of long work: hooks that the time stepper and the workflows call, and that the command
line connects to a progress bar on a terminal or to one line per stage otherwise.

Two kinds of progress are reported:

* the *solve*: the time stepper calls :func:`advance` after each step, with the simulated time
  of the current solve and its end;
* the *stages* of a workflow (a calibration's fit, a study's predictions, a sweep's runs, a
  benchmark's parts): :func:`stage` marks one as a ``with`` block, :func:`finished` reports one
  that ran elsewhere (a worker process), with its wall time.

Nothing is shown, and nothing heavy is imported, unless a reporter is installed
(:func:`reporting`).  :class:`TerminalBar` (tqdm, for a terminal) and :class:`StageLines` (one
line per finished stage with its elapsed time, for a log or a pipe) are the two the command line
installs.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TextIO

Reporter = Callable[[float, float], None]

_reporter: Reporter | None = None
_stages: Any = None  # an object with start(label) and end(label, elapsed_s)


def advance(t: float, t_end: float) -> None:
    """The current solve has reached simulated time ``t`` of ``t_end``."""
    if _reporter is not None:
        _reporter(t, t_end)


@contextmanager
def stage(label: str) -> Iterator[None]:
    """Mark the block as one stage of a workflow, reported when it has finished (not when it
    fails)."""
    if _stages is None:
        yield
        return
    _stages.start(label)
    t0 = time.perf_counter()
    yield
    _stages.end(label, time.perf_counter() - t0)


def finished(label: str, elapsed_s: float) -> None:
    """Report a stage that ran elsewhere (a worker) and took ``elapsed_s`` seconds."""
    if _stages is not None:
        _stages.end(label, elapsed_s)


@contextmanager
def reporting(reporter: Reporter | None, stages: Any = ...) -> Iterator[None]:
    """Send the solve's progress inside the block to ``reporter`` and the stages to ``stages``
    (None: to nobody; not given: where they went before)."""
    global _reporter, _stages
    before = _reporter, _stages
    _reporter = reporter
    if stages is not ...:
        _stages = stages
    try:
        yield
    finally:
        _reporter, _stages = before


class StageLines:
    """One line per finished stage on ``stream`` (default: standard error), with the stage's
    elapsed time and the time since the command started: what a log shows when the output is
    not a terminal."""

    def __init__(self, stream: TextIO | None = None, prefix: str = "vlab"):
        self.stream = stream
        self.prefix = prefix
        self.t0 = time.perf_counter()

    def start(self, label: str) -> None:  # noqa: ARG002 - a line is written when a stage ends
        return None

    def end(self, label: str, elapsed_s: float) -> None:
        total = time.perf_counter() - self.t0
        out = self.stream or sys.stderr
        print(f"{self.prefix}: {label}: {elapsed_s:.1f} s (total {total:.1f} s)", file=out, flush=True)


class TerminalBar:
    """The solver's progress as one tqdm bar on a terminal: the simulated time of the current
    solve, shown once a solve has run for a second; its label is the current stage."""

    def __init__(self):
        self.bar = None
        self.last = 0.0
        self.solves = 0
        self.label = "solve"

    def __call__(self, t: float, t_end: float) -> None:
        from tqdm import tqdm

        if self.bar is None:
            self.bar = tqdm(
                total=t_end,
                desc=self.label,
                file=sys.stderr,
                delay=1.0,
                leave=False,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| t = {n:.4g} of {total:.4g} s "
                "[{elapsed}<{remaining}]",
            )
        if t < self.last or t_end != self.bar.total:  # a new solve
            self.solves += 1
            self.bar.reset(total=t_end)
            self.bar.set_description(f"{self.label} (solve {self.solves + 1})", refresh=False)
            self.last = 0.0
        self.bar.update(max(0.0, t - self.last))
        self.last = t

    # stages: the bar's label
    def start(self, label: str) -> None:
        self.label = label

    def end(self, label: str, elapsed_s: float) -> None:  # noqa: ARG002
        self.label = "solve"

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


__all__ = ["Reporter", "StageLines", "TerminalBar", "advance", "finished", "reporting", "stage"]
