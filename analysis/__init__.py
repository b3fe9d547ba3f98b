"""Reads session folders only: signals, metrics, statistics, tables, figures (Sections IV-V)."""
from .errors import AnalysisError, NoSessionsError, StreamError

__all__ = ["AnalysisError", "NoSessionsError", "StreamError"]
