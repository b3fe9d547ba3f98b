"""The session folder contract: every name in it, the participant-id rule, the one timestamp format.

DESIGN.md "Session data"; the runner (``studyrunner.storage``) writes these
names and the analysis (``analysis.sessions``) reads them, both from here::

    <data>/<study>/sub-<id>/ses-<YYYYMMDDTHHMMSS>[sim]/
        session.json       manifest (SessionManifest)
        session.lock       held by the one process running or resuming the session
        protocol.yaml      exact copy of the protocol that ran
        events.tsv         event log
        models/models.json identified models (ModelFile) and the fit plots models/<name>.png
        trials/<nnn>_<block>_<condition>_<param>/
            kin.tsv  emg.tsv  trial.json (TrialSidecar)
        trials/<stem>.attempt<k>/   an earlier aborted attempt, kept as it was

Paths that ``session.json`` records (``models_file``, a trial's ``folder`` and
``attempts``) are relative to the session folder and ``/``-separated.
Timestamps are ISO 8601 with the UTC offset of the local time zone
(:func:`timestamp_iso`), so a reader knows the wall-clock time and the
absolute instant.
"""
from __future__ import annotations

__all__ = [
    "file_in_the_way",
    "MANIFEST_FILE",
    "LOCK_FILE",
    "PROTOCOL_FILE",
    "EVENTS_FILE",
    "MODELS_DIR",
    "MODELS_FILE",
    "TRIALS_DIR",
    "KIN_FILE",
    "EMG_FILE",
    "SIDECAR_FILE",
    "SUBJECT_PREFIX",
    "SESSION_PREFIX",
    "SIMULATED_SUFFIX",
    "SESSION_STAMP_FORMAT",
    "PARTICIPANT_ID_RULE",
    "is_participant_id",
    "subject_dir_name",
    "session_dir_name",
    "is_simulated_session",
    "trial_folder_name",
    "trial_folder",
    "attempt_folder_name",
    "attempt_number",
    "figure_file_name",
    "aware",
    "timestamp_iso",
]

import re
from datetime import datetime
from pathlib import Path

MANIFEST_FILE = "session.json"
LOCK_FILE = "session.lock"
"""Locked (``flock``) by the process that runs or resumes the session; it names that process."""
PROTOCOL_FILE = "protocol.yaml"
EVENTS_FILE = "events.tsv"
MODELS_DIR = "models"
MODELS_FILE = f"{MODELS_DIR}/models.json"
"""The identified-models file as ``session.json`` records it (relative to the session folder)."""
TRIALS_DIR = "trials"
KIN_FILE = "kin.tsv"
EMG_FILE = "emg.tsv"
SIDECAR_FILE = "trial.json"

SUBJECT_PREFIX = "sub-"
SESSION_PREFIX = "ses-"
SIMULATED_SUFFIX = "sim"
"""Ends the folder name of a dry run, so simulated data never passes for a person's."""
SESSION_STAMP_FORMAT = "%Y%m%dT%H%M%S"

_ATTEMPT = ".attempt"
_FIGURE_SUFFIX = ".png"
_PARTICIPANT_ID = re.compile(r"[A-Za-z0-9]+")
PARTICIPANT_ID_RULE = "a BIDS label: ASCII letters and digits only, no '_', '-' or spaces (e.g. P01)"
"""What :func:`is_participant_id` accepts, for error messages: the BIDS label rule, so ``sub-<id>``
is a valid BIDS subject (``analysis.bids``)."""


def file_in_the_way(path: Path) -> Path | None:
    """The nearest existing ancestor of ``path`` when it is a file, not a folder (nothing can be made
    under it), else None: every output folder or file is checked with it before its command works."""
    for parent in Path(path).parents:
        if parent.exists() or parent.is_symlink():
            return None if parent.is_dir() else parent
    return None


def is_participant_id(value: object) -> bool:
    """True when ``value`` may name a participant (and so a ``sub-<id>`` folder): :data:`PARTICIPANT_ID_RULE`."""
    return isinstance(value, str) and _PARTICIPANT_ID.fullmatch(value) is not None


def subject_dir_name(participant_id: str) -> str:
    """``sub-<participant_id>``."""
    return f"{SUBJECT_PREFIX}{participant_id}"


def session_dir_name(stamp: datetime, simulated: bool) -> str:
    """``ses-<YYYYMMDDTHHMMSS>``, with the ``sim`` suffix for a dry run; ``stamp`` in its own zone."""
    return f"{SESSION_PREFIX}{stamp:{SESSION_STAMP_FORMAT}}" + (SIMULATED_SUFFIX if simulated else "")


def is_simulated_session(folder_name: str) -> bool:
    """Whether a session folder's name marks it as a dry run."""
    return folder_name.endswith(SIMULATED_SUFFIX)


def trial_folder_name(index: int, block_id: str, condition: str | None, param: str | None) -> str:
    """``<nnn>_<block>_<condition>_<param>`` with absent parts left out."""
    parts = [f"{index:03d}", block_id]
    if condition:
        parts.append(condition)
    if param:
        parts.append(param)
    return "_".join(parts)


def trial_folder(stem: str) -> str:
    """A trial folder as ``session.json`` records it: ``trials/<stem>``."""
    return f"{TRIALS_DIR}/{stem}"


def attempt_folder_name(stem: str, number: int) -> str:
    """``<stem>.attempt<number>``: where an earlier attempt of a trial is kept (number from 1)."""
    return f"{stem}{_ATTEMPT}{number}"


def attempt_number(stem: str, folder_name: str) -> int | None:
    """The ``k`` of ``<stem>.attempt<k>``, or None when ``folder_name`` is no attempt of ``stem``."""
    match = re.fullmatch(rf"{re.escape(stem)}{re.escape(_ATTEMPT)}(\d+)", folder_name)
    return int(match.group(1)) if match else None


def figure_file_name(name: str) -> str:
    """A fit plot's file name in ``models/``: ``<name>.png``; ``name`` must be a plain file stem."""
    if not name or name != name.strip() or any(ch in name for ch in "/\\\0") or name.startswith("."):
        raise ValueError(f"figure name {name!r} is not a plain file name")
    return f"{name}{_FIGURE_SUFFIX}"


def aware(moment: datetime | None = None) -> datetime:
    """``moment`` with its time zone: None means now; a naive time is taken as local time."""
    moment = datetime.now() if moment is None else moment
    return moment if moment.tzinfo is not None else moment.astimezone()


def timestamp_iso(moment: datetime | None = None, *, timespec: str = "milliseconds") -> str:
    """The one timestamp format of a session: ISO 8601 with the zone offset (now when None).

    ``2026-12-12T11:00:00.250+01:00``; a naive ``moment`` is local time.
    """
    return aware(moment).isoformat(timespec=timespec)
