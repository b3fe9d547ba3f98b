"""Error tree of the studyrunner package."""
from __future__ import annotations

from collections.abc import Iterator

__all__ = ["OPERATOR_ABORT", "StudyRunnerError", "PlanError", "SessionStoreError", "SessionExistsError", "OutputRefusedError", "ParticipantInfoInputError", "TrialAborted", "OperatorAbort", "SafetyError", "LoopError", "StopSignal", "stop_reason", "error_chain", "interrupt_behind"]


class StudyRunnerError(RuntimeError):
    """Root of all studyrunner errors."""


class PlanError(StudyRunnerError, ValueError):
    """A protocol cannot be expanded into a plan for this participant."""


class SessionStoreError(StudyRunnerError, OSError):
    """A session folder cannot be created, read or updated."""


class SessionExistsError(SessionStoreError, FileExistsError):
    """Refused to overwrite an existing session folder."""


class OutputRefusedError(SessionStoreError, PermissionError):
    """Refused to write an output over an input (a session's files, a raw stream, an existing file)."""


class SessionLockedError(SessionStoreError):
    """Another process is running or resuming this session (it holds the session's lock)."""

    def __init__(self, message: str, holder_pid: int | None):
        self.holder_pid = holder_pid
        super().__init__(message)


class ParticipantInfoInputError(StudyRunnerError, ValueError):
    """Participant metadata cannot be had: a malformed ``--info``/``--info-file``, or a required value
    that nobody can give (``studyrunner.participant_info``)."""


class LoopError(StudyRunnerError, ValueError):
    """The fixed-rate loop or a clock was given invalid settings (rate, tick count, deadline)."""


class SafetyError(StudyRunnerError):
    """A safety limit tripped (non-finite command, sensor fault, stale sample); the rig was vented."""


class TrialAborted(StudyRunnerError):
    """A trial ended early (operator abort, Ctrl-C, fault); its data is kept."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(reason)


class OperatorAbort(TrialAborted):
    """The operator aborted from the console (``studyrunner.steering``): raised in the tick or between
    trials, it ends the session the way Ctrl-C does (rig vented, trial aborted, resumable), exit code 3."""


OPERATOR_ABORT = "operator abort (Ctrl-C)"
"""The end reason of a trial or session stopped by the operator's Ctrl-C."""


class StopSignal(KeyboardInterrupt):
    """SIGTERM or SIGHUP turned into the path Ctrl-C takes (``studyrunner.interrupts``):
    the loop vents, the trial is aborted with :func:`stop_reason`, the session stays resumable."""

    def __init__(self, signal_name: str):
        self.signal_name = signal_name
        super().__init__(signal_name)


def stop_reason(error: KeyboardInterrupt) -> str:
    """The end reason of a trial or session stopped by ``error``: ``OPERATOR_ABORT`` for Ctrl-C,
    ``stopped by SIGTERM`` (or the signal's name) for a :class:`StopSignal`."""
    if isinstance(error, StopSignal):
        return f"stopped by {error.signal_name}"
    return OPERATOR_ABORT


def error_chain(error: BaseException | None) -> Iterator[BaseException]:
    """``error``, then its cause (or, without one, its context), and so on; each error once."""
    seen: set[int] = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        yield error
        error = error.__cause__ or error.__context__


def interrupt_behind(error: BaseException | None) -> KeyboardInterrupt | None:
    """The Ctrl-C or stop signal that ``error`` stands for, None when it stands for none.

    A KeyboardInterrupt (a :class:`StopSignal` too) is itself. A signal that lands while a
    compiled module initialises (scipy's pybind11 modules, imported on first use) does not come
    out as itself: pybind11 turns it into ``ImportError: initialization failed`` with the
    interrupt as its ``__cause__``. Such an error is the interrupt, found along
    :func:`error_chain`, so the command stops the way the signal asks and prints no traceback.
    """
    return next((e for e in error_chain(error) if isinstance(e, KeyboardInterrupt)), None)
