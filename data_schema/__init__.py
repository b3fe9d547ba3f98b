"""Contracts shared by every package: protocols, sessions, trials, models, channels."""
from .channels import (
    CONDITIONS,
    EMG_UNIT,
    KIN_COLUMNS,
    KIN_UNITS,
    LAW_SIGNAL_COLUMNS,
    MODEL_NAMES,
    MUSCLES,
)
from .errors import ProtocolError, ProtocolIssue, SchemaError
from .protocol import Protocol
from .rig import ParticipantTask, RigFlag, RigSample, split_signed_pressure
from .session import PlannedTrial, SessionManifest, TrialRecord, TrialSidecar

__all__ = [
    "CONDITIONS",
    "EMG_UNIT",
    "KIN_COLUMNS",
    "KIN_UNITS",
    "LAW_SIGNAL_COLUMNS",
    "MODEL_NAMES",
    "MUSCLES",
    "ParticipantTask",
    "PlannedTrial",
    "Protocol",
    "ProtocolError",
    "ProtocolIssue",
    "RigFlag",
    "RigSample",
    "SchemaError",
    "SessionManifest",
    "TrialRecord",
    "TrialSidecar",
    "split_signed_pressure",
]
