"""Imported first by the forkserver the analysis workers fork from (``analysis.parallel``).

The forkserver imports the analysis (matplotlib, pandas: seconds) before it protects itself
from Ctrl-C, with Python's own SIGINT handler, so a Ctrl-C then printed its KeyboardInterrupt
traceback under the command's one line. Imported in a forkserver (its ``__main__`` runs
``multiprocessing.forkserver.main``), this module gives the stop signals their default action
there (:func:`analysis.parallel.quiet_worker`): the server ends quietly, and the workers it
forks start with that action too. Imported anywhere else it does nothing.
"""
from __future__ import annotations

import sys

from .parallel import quiet_worker

_server = sys.modules.get("multiprocessing.forkserver")
if _server is not None and getattr(sys.modules.get("__main__"), "main", None) is _server.main:
    quiet_worker()
