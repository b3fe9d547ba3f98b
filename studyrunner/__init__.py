"""Orchestration: CLI, trial planning, fixed-rate loop, step executors, session store."""
from importlib.metadata import PackageNotFoundError, version

from .errors import (
    PlanError,
    SafetyError,
    SessionExistsError,
    SessionStoreError,
    StudyRunnerError,
    TrialAborted,
)

try:
    __version__ = version("exosuit-studyrunner")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+source"

__all__ = [
    "PlanError",
    "SafetyError",
    "SessionExistsError",
    "SessionStoreError",
    "StudyRunnerError",
    "TrialAborted",
    "__version__",
]
