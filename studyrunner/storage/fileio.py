"""Durable file writes for the session folder (DESIGN.md "Session data").

``atomic_write_bytes`` is how ``session.json``, ``trial.json`` and the fit plots
are replaced: a crash leaves the old or the new file, never a partial one.
"""
from __future__ import annotations

__all__ = ["atomic_write_bytes", "remove_stale_temps", "sha256_file", "fsync_dir", "write_figures"]

import contextlib
import hashlib
import io
import os
import re
import secrets
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from data_schema.layout import figure_file_name

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` atomically: temp file in the same folder,
    flush, fsync, ``os.replace``, fsync of the folder. On failure the temp file
    is removed and ``path`` is untouched. Raises OSError."""
    path = Path(path)
    tmp = path.parent / f"{_temp_prefix(path.name)}{os.getpid()}.{secrets.token_hex(4)}{_TEMP_SUFFIX}"
    fh = open(tmp, "xb")  # a new name each time; mode from the umask like any data file
    try:
        with fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)


def remove_stale_temps(folder: Path, name: str | None = None) -> list[Path]:
    """Remove the temp files that killed :func:`atomic_write_bytes` calls for ``folder/name`` (any
    file of ``folder`` when ``name`` is None) left (``.<name>.<pid>.<hex>.tmp``); call it only
    while no other process writes there (the session's lock held). Returns what was removed.
    Raises OSError."""
    removed = []
    pattern = f"{_temp_prefix(name)}*{_TEMP_SUFFIX}" if name is not None else f".*{_TEMP_SUFFIX}"
    for tmp in Path(folder).glob(pattern):
        if _TEMP_NAME.fullmatch(tmp.name):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


_TEMP_SUFFIX = ".tmp"
_TEMP_NAME = re.compile(r"\..+\.\d+\.[0-9a-f]{8}\.tmp")
"""What :func:`atomic_write_bytes` names its temp files, and nothing else."""


def _temp_prefix(name: str) -> str:
    return f".{name}."


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def fsync_dir(directory: Path) -> None:
    """fsync a folder so a rename or a new file in it survives a power cut (POSIX)."""
    if os.name != "posix":  # directories cannot be opened for fsync elsewhere
        return
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_figures(figures: Mapping[str, Figure], folder: Path) -> list[Path]:
    """Save each figure as ``<folder>/<name>.png`` (atomically, at the figure's own dpi).

    ``figures`` maps a plain file stem to a matplotlib ``Figure`` (as
    :meth:`controller.identify.IdentificationResult.figures` returns them);
    ``folder`` is created when missing. Returns the paths in the mapping's order.
    Raises OSError, and ValueError (before anything is written) for a name that
    is not a plain file stem.
    """
    folder = Path(folder)
    paths = [folder / figure_file_name(name) for name in figures]  # every name checked before any write
    folder.mkdir(parents=True, exist_ok=True)
    for path, figure in zip(paths, figures.values(), strict=True):
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png")
        atomic_write_bytes(path, buffer.getvalue())
    return paths
