"""Error tree of the analysis package."""
from __future__ import annotations

__all__ = ["AnalysisError", "NoSessionsError", "StreamError"]


class AnalysisError(ValueError):
    """Root of all analysis errors."""


class NoSessionsError(AnalysisError):
    """The data folder holds no session that can be analysed."""


class StreamError(AnalysisError):
    """A stream file (kin.tsv, emg.tsv, trial.json) is missing, truncated or malformed."""
