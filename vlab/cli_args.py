"""The command line's value checks: argparse types that refuse a bad value with one line naming
it and what is allowed (exit status 2), and the parser that raises instead of printing usage."""

from __future__ import annotations

import argparse
import math


class UsageError(Exception):
    """A command-line value that argparse or a check here refuses (one line, exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one line (no usage block), raised to :func:`main`."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: {message}")


def _int_in(lo: int, hi: int, zero: bool = False):
    """An argparse type: an integer in [lo, hi] (or 0 with ``zero``)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or not (lo <= v <= hi or (zero and v == 0)):
            allowed = f"0 or an integer in [{lo}, {hi}]" if zero else f"an integer in [{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected {allowed}")
        return v

    return parse


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected a finite number > 0")
    return v


def _window(text: str) -> tuple[float, float]:
    try:
        t0, t1 = (float(v) for v in text.split(":"))
    except ValueError:
        t0 = t1 = math.nan
    if not (math.isfinite(t0) and math.isfinite(t1) and 0 <= t0 < t1):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected T0:T1 in seconds, 0 <= T0 < T1")
    return t0, t1


def _names(text: str) -> tuple[str, ...]:
    items = tuple(x.strip() for x in text.split(",") if x.strip())
    if not items:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not allowed; expected a non-empty comma-separated list"
        )
    return items
