"""``python -m vlab``: the ``vlab`` command, its exit status main's (:func:`vlab.cli.exit_as_module`)."""

from vlab.cli import exit_as_module, main

exit_as_module(main())
