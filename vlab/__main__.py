"""``python -m vlab``: the ``vlab`` command, its exit status main's (:func:`exit_as_module`)."""

import sys
from typing import NoReturn

from vlab.cli import main


def exit_as_module(status: int) -> NoReturn:
    """End ``python -m vlab`` with :func:`main`'s ``status``.

    An interrupted command (status above 128) runs the exit handlers, flushes its streams and
    ends with :func:`os._exit`.  The reason is a quirk of CPython's ``-m`` (3.11; the console
    script is not affected): at exit it kills the process with SIGINT whenever a
    KeyboardInterrupt ever left an ``exec()``'d string, even one caught later.  dataclasses
    and scipy exec strings while the commands import, so a Ctrl-C there gave -2, not the 130
    that main returned (the interruption test failed 2-3 times in 10 with two busy cores)."""
    if status > 128:
        import atexit
        import os

        atexit._run_exitfuncs()  # what the interpreter's exit would run: finalizers, pools
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    sys.exit(status)


if __name__ == "__main__":
    exit_as_module(main())
