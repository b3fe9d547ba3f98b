"""SIGINT, SIGTERM and SIGHUP take one way out (issue 11, "Every way out vents").

The first of them raises in the main thread, where the runner is: Ctrl-C
(SIGINT) as ``KeyboardInterrupt``, SIGTERM and SIGHUP as
:class:`~studyrunner.errors.StopSignal` (a ``KeyboardInterrupt`` too), so the
loop's ``on_stop`` vents the rig first, the trial is aborted with the reason and
the session is left resumable, exactly as for Ctrl-C. Every later one of them is
ignored (a handler that does nothing) while the session closes down: a burst of
Ctrl-C cannot break the close-down half way, and none lands in a finalizer or in
the interpreter's shutdown. (Not ``SIG_IGN``: a second, different signal already on
its way when the first one's handler ran, a hang-up right after a Ctrl-C, would then
raise "Signal N ignored due to race condition" in the middle of the close-down.) The
command line (``studyrunner.cli.main``) installs this; the library leaves the process's
signal handling alone.

While the program is still starting (importing numpy, scipy, pydantic, the
command modules) nothing needs closing down, and an exception raised inside a
compiled module's initialisation comes out as an ImportError traceback; so until
:meth:`StopSignals.raise_from_now` the first signal ends the process at once,
with one line on stderr.

Later, modules are still imported on first use (scipy by the calibration, matplotlib
by its plots). A signal whose handler runs inside the import machinery is not raised
there: raised inside a compiled module's initialisation it becomes
``ImportError: initialization failed``, and raised in the machinery's own callbacks
(a module lock's weakref callback) it is printed as "Exception ignored" and lost, so
the session would go on. The handler leaves such a signal pending and has it
delivered again :data:`DEFER_S` later (:meth:`StopSignals._defer`), until it lands
outside any import, or for at most :data:`DEFER_MAX_S` (an import stuck on a lock must
not keep Ctrl-C waiting); then it raises as usual. (Should one come out of an import as an
ImportError, ``studyrunner.errors.interrupt_behind`` finds it there.)
"""
from __future__ import annotations

__all__ = ["STOP_SIGNALS", "StopSignals", "exit_code", "do_nothing"]

import os
import signal
import threading
import time
from types import FrameType

from .errors import StopSignal

STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
DEFER_S = 0.01
"""How long a signal that arrived inside an import waits before it is delivered again."""
DEFER_MAX_S = 2.0
"""Longest a signal waits for an import to finish (an import stuck on a lock): then it is raised there."""
_MAX_FRAMES = 500


def _inside_import(frame: FrameType | None) -> bool:
    """True when ``frame`` or a caller of it runs in the import machinery (``importlib._bootstrap``)."""
    for _ in range(_MAX_FRAMES):
        if frame is None:
            return False
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


class StopSignals:
    """Context manager: the first stop signal raises, the rest are ignored.

    A signal the process was started ignoring (``nohup`` ignores SIGHUP) stays ignored.
    ``immediate``: until :meth:`raise_from_now`, the first signal prints one line and
    ends the process (exit code :func:`exit_code`) instead of raising.
    ``received`` is the first signal that arrived (None while none has). On exit
    the previous handlers come back, unless a signal arrived: the process is then
    closing down and keeps ignoring them. Outside the main thread it does nothing
    (Python runs signal handlers in the main thread only).
    """

    def __init__(self, *, immediate: bool = False) -> None:
        self.received: signal.Signals | None = None
        self.immediate = immediate
        self._previous: dict[signal.Signals, object] = {}
        self._deferred_since: float | None = None

    def raise_from_now(self) -> None:
        """From now on the first signal raises (work has begun that must be closed down)."""
        self.immediate = False

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():  # one started ignoring it (nohup) goes on ignoring it
            self._previous = {sig: signal.signal(sig, self._handle) for sig in STOP_SIGNALS
                              if signal.getsignal(sig) is not signal.SIG_IGN}
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self.received is None:
            for sig, handler in self._previous.items():
                signal.signal(sig, handler)
        self._previous = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if not self.immediate and _inside_import(frame):
            now = time.monotonic()
            if self._deferred_since is None:
                self._deferred_since = now
            if now - self._deferred_since < DEFER_MAX_S:
                self._defer(signum)
                return
        for sig in self._previous:  # from now on they do nothing: nothing interrupts the close-down
            signal.signal(sig, do_nothing)
        self.received = signal.Signals(signum)
        error = KeyboardInterrupt() if signum == signal.SIGINT else StopSignal(self.received.name)
        if self.immediate:
            what = "interrupted" if signum == signal.SIGINT else f"stopped by {self.received.name}"
            os.write(2, f"studyrunner: {what}\n".encode())
            os._exit(exit_code(error))
        raise error

    @staticmethod
    def _defer(signum: int) -> None:
        """Deliver ``signum`` to this process again in :data:`DEFER_S` (from a timer thread)."""
        timer = threading.Timer(DEFER_S, os.kill, (os.getpid(), signum))
        timer.daemon = True
        timer.start()


def do_nothing(signum: int, frame: FrameType | None) -> None:
    """A handler that ignores a stop signal in Python, not in the kernel (``SIG_IGN``).

    For a stop signal after the first one (the close-down), and for a process that leaves its
    stops to another (an idle simulate-study worker): unlike ``SIG_IGN`` it is not taken by
    :class:`StopSignals` for "started ignoring it" (``nohup``), and a signal already on its
    way when it is installed is not raised as "ignored due to race condition".
    """


def exit_code(error: KeyboardInterrupt) -> int:
    """Exit code of a command stopped by ``error``: 130 for Ctrl-C, 128 + the signal's number otherwise."""
    if isinstance(error, StopSignal):
        return 128 + signal.Signals[error.signal_name].value
    return 130
