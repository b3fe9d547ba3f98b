"""Worker processes for ``analyze``: reading streams, computing metrics and drawing figures on every core.

:func:`worker_pool` gives an executor with ``submit(function, *args) -> Future``: with
``jobs == 1`` every call runs in this process when its result is first asked for (what the tests
use, and what a debugger wants), otherwise a :class:`concurrent.futures.ProcessPoolExecutor`
of ``jobs`` workers. Results are always collected in submission order by the caller, so what
is written never depends on which worker finishes first.

Workers are forked from this process where the platform allows it and no other thread runs
(no start-up imports, the data already in memory); otherwise the ``forkserver`` (or ``spawn``)
method is used, which is safe with threads but imports the analysis once more, and, as always
with those methods, re-imports the main module: a script that calls ``analyze`` with
``jobs > 1`` while other threads run needs the ``if __name__ == "__main__":`` guard.

A worker ends quietly on a stop signal (:func:`quiet_worker`): Ctrl-C in a terminal reaches every
process of the command, and the command, not each worker, says that it stopped.
"""
from __future__ import annotations

__all__ = ["default_jobs", "positive_workers", "resolve_jobs", "worker_pool", "quiet_worker", "InProcess"]

import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any

from .errors import AnalysisError


def default_jobs() -> int:
    """The cores this process may run on (``os.sched_getaffinity`` where it exists, else ``os.cpu_count``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def positive_workers(value: object, name: str = "jobs") -> int:
    """``value`` as a count of worker processes (a positive integer), else :class:`AnalysisError` naming it."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise AnalysisError(f"{name} must be a positive number of worker processes, got {value!r}")
    return value


def resolve_jobs(jobs: int | None) -> int:
    """``jobs`` checked (:func:`positive_workers`, at most :func:`default_jobs`); None gives :func:`default_jobs`."""
    return default_jobs() if jobs is None else min(positive_workers(jobs), default_jobs())


class InProcess(Executor):
    """An executor that runs each call in this process, when its result is first asked for."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        return _LazyFuture(fn, args, kwargs)


class _LazyFuture(Future):
    def __init__(self, fn: Callable[..., Any], args: tuple, kwargs: dict) -> None:
        super().__init__()
        self._call = (fn, args, kwargs)

    def result(self, timeout: float | None = None) -> Any:
        if self._call is not None:
            fn, args, kwargs = self._call
            self._call = None
            try:
                self.set_result(fn(*args, **kwargs))
            except BaseException as error:  # handed to the caller exactly as a worker's would be
                self.set_exception(error)
        return super().result(timeout)


STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")
"""The signals a worker leaves to the system's default action (end the process, print nothing)."""


def quiet_worker() -> None:
    """Initializer of every worker process: the stop signals end it as they end any program.

    A forked worker inherits the parent's Python handlers (Python's own for SIGINT, the command
    line's for SIGTERM and SIGHUP, :mod:`studyrunner.interrupts`). A terminal's Ctrl-C goes to
    the whole process group, so every idle worker raised KeyboardInterrupt in its queue read
    and printed a traceback under the command's one-line "interrupted". The parent stops the
    work (its pool sees the workers gone) and reports it. A signal the process was started
    ignoring (``nohup``, a background job) stays ignored, as the parent's does. The forkserver
    the workers may come from does the same while it imports the analysis
    (:mod:`analysis._forkserver_signals`).
    """
    numbers = [getattr(signal, name) for name in STOP_SIGNALS if hasattr(signal, name)]
    for number in numbers:
        if signal.getsignal(number) is not signal.SIG_IGN:  # nohup's stays ignored
            signal.signal(number, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):  # a forkserver started by simulate-study has them blocked
        signal.pthread_sigmask(signal.SIG_UNBLOCK, numbers)


def _context() -> multiprocessing.context.BaseContext:
    methods = multiprocessing.get_all_start_methods()
    if "fork" in methods and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    if "forkserver" not in methods:
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    # imported once, in the server the workers fork from; the first makes the server's import quiet on Ctrl-C
    context.set_forkserver_preload(["analysis._forkserver_signals", "analysis.pipeline"])
    return context


def _start_forkserver(context: multiprocessing.context.BaseContext) -> None:
    """Start the forkserver with the stop signals blocked, so that nothing interrupts its start-up.

    It is a fresh interpreter: a Ctrl-C to the group while it started printed Python's "Fatal
    Python error: init_import_site" (or a traceback from its first import) under the command's
    one line. Blocked, the signal waits until :mod:`analysis._forkserver_signals` (its first
    import) gives it the default action and unblocks it: the server then ends quietly. The
    resource tracker it starts first protects itself, and unblocks SIGINT and SIGTERM in this
    thread on the way: hence the second block.
    """
    if context.get_start_method() != "forkserver" or not hasattr(signal, "pthread_sigmask"):
        return
    from multiprocessing import forkserver, resource_tracker

    numbers = {getattr(signal, name) for name in STOP_SIGNALS if hasattr(signal, name)}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, numbers)
    try:
        resource_tracker.ensure_running()
        signal.pthread_sigmask(signal.SIG_BLOCK, numbers)
        forkserver.ensure_running()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


@contextmanager
def worker_pool(jobs: int) -> Iterator[Executor]:
    """An executor of ``jobs`` processes (:class:`InProcess` for 1); shut down, waiting, on the way out."""
    if jobs <= 1:
        yield InProcess()
        return
    context = _context()
    _start_forkserver(context)
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=quiet_worker)
    try:
        yield pool
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
