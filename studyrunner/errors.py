"""Error tree of the studyrunner package."""
from __future__ import annotations

__all__ = ["OPERATOR_ABORT", "StudyRunnerError", "PlanError", "SessionStoreError", "SessionExistsError", "TrialAborted", "SafetyError", "LoopError"]


class StudyRunnerError(RuntimeError):
    """Root of all studyrunner errors."""


class PlanError(StudyRunnerError, ValueError):
    """A protocol cannot be expanded into a plan for this participant."""


class SessionStoreError(StudyRunnerError, OSError):
    """A session folder cannot be created, read or updated."""


class SessionExistsError(SessionStoreError, FileExistsError):
    """Refused to overwrite an existing session folder."""


class LoopError(StudyRunnerError, ValueError):
    """The fixed-rate loop or a clock was given invalid settings (rate, tick count, deadline)."""


class SafetyError(StudyRunnerError):
    """A safety limit tripped (non-finite command, sensor fault, stale sample); the rig was vented."""


class TrialAborted(StudyRunnerError):
    """A trial ended early (operator abort, Ctrl-C, fault); its data is kept."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(reason)


OPERATOR_ABORT = "operator abort (Ctrl-C)"
"""The end reason of a trial or session stopped by the operator's Ctrl-C."""
