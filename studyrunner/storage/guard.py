"""Outputs never overwrite inputs (issue 11): the one rule for where a command may write.

A session folder (any folder holding ``session.json``, :data:`data_schema.layout.MANIFEST_FILE`)
belongs to the runner: ``studyrunner fit --out/--plots`` and ``studyrunner analyze --out``
refuse to write anywhere under one, into the data folder, or over an existing
file, unless ``--force`` is given. Even with ``--force`` they never write over a
protected input (:func:`protected_input`): a raw stream or a session file.
Every refusal is an :class:`~studyrunner.errors.OutputRefusedError` (one line, exit 2).
"""
from __future__ import annotations

__all__ = ["PROTECTED_FILES", "session_folder_of", "protected_input", "check_output_file", "check_output_dir"]

from collections.abc import Iterable
from pathlib import Path

from data_schema.layout import (
    EMG_FILE,
    EVENTS_FILE,
    KIN_FILE,
    MANIFEST_FILE,
    MODELS_FILE,
    PROTOCOL_FILE,
    SIDECAR_FILE,
    file_in_the_way,
)

from ..errors import OutputRefusedError

PROTECTED_FILES: tuple[str, ...] = (KIN_FILE, EMG_FILE, SIDECAR_FILE, MANIFEST_FILE, EVENTS_FILE, PROTOCOL_FILE)
"""File names that are raw streams or session files wherever they are."""
_MODELS_PARTS = tuple(MODELS_FILE.split("/"))
_FORCE_HINT = "choose another place or pass --force"


def session_folder_of(path: str | Path) -> Path | None:
    """The session folder that is ``path`` or holds it (nearest folder with ``session.json``), or None."""
    resolved = Path(path).resolve()
    for folder in (resolved, *resolved.parents):
        if (folder / MANIFEST_FILE).is_file():
            return folder
    return None


def protected_input(path: str | Path) -> str | None:
    """Why ``path`` is an input that no output may replace, not even with ``--force``; None when it is not.

    Protected are the raw streams and session files (:data:`PROTECTED_FILES` and
    ``models/models.json``) that exist, and any file of those names inside a
    session folder, whether it exists yet or not. Symbolic links are followed.
    """
    resolved = Path(path).resolve()
    if resolved.name not in PROTECTED_FILES and resolved.parts[-len(_MODELS_PARTS):] != _MODELS_PARTS:
        return None
    session = session_folder_of(resolved.parent)
    if session is not None:
        return f"{resolved.name} is a file of the session {session}"
    if resolved.exists():
        return f"{resolved.name} is a raw recording or session file"
    return None


def _check_not_under_a_file(path: Path) -> None:
    """Refuse ``path`` under a file (:func:`data_schema.layout.file_in_the_way`): found before the
    command's work, not by the write at its end."""
    blocker = file_in_the_way(path)
    if blocker is not None:
        raise OutputRefusedError(f"{path}: cannot be written: {blocker} is a file, not a folder")


def check_output_file(path: str | Path, *, force: bool = False) -> None:
    """Refuse to write the file ``path`` over an input, into a session folder or over an existing file.

    Raises :class:`OutputRefusedError`; with ``force`` only a protected input
    (:func:`protected_input`) or an existing folder is refused.
    """
    path = Path(path)
    reason = protected_input(path)
    if reason is not None:
        raise OutputRefusedError(f"{path}: refused: {reason}; an output never replaces it, not even with --force")
    if path.is_dir():
        raise OutputRefusedError(f"{path}: is a folder, not a file")
    _check_not_under_a_file(path)
    if force:
        return
    session = session_folder_of(path.parent)
    if session is not None:
        raise OutputRefusedError(f"{path}: refused: inside the session folder {session}; {_FORCE_HINT}")
    if path.exists() or path.is_symlink():
        raise OutputRefusedError(f"{path}: refused: the file exists; {_FORCE_HINT}")


def check_output_dir(path: str | Path, *, force: bool = False, data_dir: str | Path | None = None,
                     replaces: Iterable[str] = (), owner_marker: str | None = None) -> None:
    """Refuse to write into the folder ``path`` when it is a session's or the data folder's, or would replace files.

    ``replaces`` names the entries the command writes or clears in ``path``; when
    one of them exists and ``owner_marker`` (a file the command leaves in folders
    it made) does not, the folder is someone else's and is refused. A path that
    is an existing file is refused even with ``force``; with ``force`` the rest is allowed.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputRefusedError(f"{path}: is a file, not a folder")
    _check_not_under_a_file(path)
    if force:
        return
    session = session_folder_of(path)
    if session is not None:
        raise OutputRefusedError(f"{path}: refused: inside the session folder {session}; {_FORCE_HINT}")
    if data_dir is not None:
        data = Path(data_dir).resolve()
        if path.resolve() == data or data in path.resolve().parents:
            raise OutputRefusedError(f"{path}: refused: inside the data folder {data_dir}; {_FORCE_HINT}")
    if owner_marker is not None and (path / owner_marker).is_file():
        return
    existing = [name for name in replaces if (path / name).exists()]
    if existing:
        raise OutputRefusedError(f"{path}: refused: would replace {', '.join(existing)} there; {_FORCE_HINT}")
