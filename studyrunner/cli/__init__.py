"""Command-line layer: one module per command, discovered by ``main``.

A command module defines ``NAME`` (the sub-command), ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. It parses, calls one
library function, and lets the packages' typed errors reach ``main``, which
turns them into one line on stderr and exit code 2.
"""
