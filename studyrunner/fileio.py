"""Durable file writes for the session folder (DESIGN.md "Session data").

``atomic_write_bytes`` is how ``session.json`` and ``trial.json`` are replaced:
a crash leaves the old or the new file, never a partial one.
"""
from __future__ import annotations

__all__ = ["atomic_write_bytes", "sha256_file", "fsync_dir"]

import contextlib
import hashlib
import os
import secrets
from pathlib import Path


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` atomically: temp file in the same folder,
    flush, fsync, ``os.replace``, fsync of the folder. On failure the temp file
    is removed and ``path`` is untouched. Raises OSError."""
    path = Path(path)
    tmp = path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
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
