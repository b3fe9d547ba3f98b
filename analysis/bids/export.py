"""``export_bids``: a study's session folders as a BIDS 1.11 dataset (issue 14).

The dataset (every file name from :mod:`analysis.bids.naming`)::

    dataset_description.json   GeneratedBy: this software and its version
    README                     what is where, and why (analysis.bids.readme)
    participants.tsv / .json   one row per participant: the protocol's participant_info, simulated
    task-<task>_events.json    the columns of the events files
    sub-S/sub-S_sessions.tsv   (+ .json) each session: acquisition time, simulated, software
    sub-S/ses-T/...            the runs and scans.tsv (analysis.bids.session_export)
    sourcedata/, derivatives/studyrunner/   session files, identified models

Only complete sessions are exported (as ``analyze`` does); simulated ones only with
``include_simulated``, and then marked (``participants.tsv`` and ``sessions.tsv``
``simulated``, the dataset's name and README). Sessions are exported in ``workers``
processes (default: up to 2).
"""
from __future__ import annotations

__all__ = ["BIDS_VERSION", "BidsExport", "export_bids", "software_version"]

import contextlib
import json
import os
import shutil
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from pydantic import ValidationError

from data_schema.layout import MANIFEST_FILE, file_in_the_way
from data_schema.session import SessionManifest

from ..errors import BidsExportError, NoSessionsError, StreamError
from ..parallel import positive_workers, quiet_worker
from ..sessions import find_session_dirs
from .dataset import write_dataset_files
from .session_export import SessionExport, export_session

BIDS_VERSION = "1.11.1"
"""The specification the dataset follows (the schema ``bids-validator-deno`` 3.0.2 carries)."""
SOFTWARE_NAME = "exosuit-studyrunner"
MAX_WORKERS = 2


def software_version() -> str:
    """This software's installed version (``0.0.0+source`` from a source tree that is not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(SOFTWARE_NAME)
    except PackageNotFoundError:
        return "0.0.0+source"


@dataclass
class BidsExport:
    """What ``export_bids`` wrote and what it left out."""

    out_dir: Path
    sessions: list[SessionExport]
    excluded: list[str] = field(default_factory=list)
    """Sessions and trials not exported, each with the reason."""

    @property
    def runs(self) -> int:
        return sum(s.runs for s in self.sessions)


def export_bids(data_dir: Path, out_dir: Path, *, include_simulated: bool = False, overwrite: bool = False,
                workers: int | None = None, progress: Callable[[str], None] | None = None) -> BidsExport:
    """Write the BIDS dataset of the one study under ``data_dir`` into ``out_dir`` (module docstring).

    ``out_dir`` must be empty or absent; ``overwrite`` replaces an earlier export (a folder whose
    ``dataset_description.json`` this software generated). The dataset is written into a hidden folder
    inside ``out_dir`` and moved into place at the end: an export that fails or is stopped leaves nothing
    behind (a folder it made is removed again), and an earlier export as it was. Raises :class:`BidsExportError` (only
    simulated sessions without ``include_simulated``, several studies, ``out_dir`` in use) and
    :class:`~analysis.errors.NoSessionsError`.
    """
    report = progress or (lambda text: None)
    data_dir, out_dir = Path(data_dir), Path(out_dir)
    count = MAX_WORKERS if workers is None else positive_workers(workers, "workers")
    folders, excluded = _select_sessions(data_dir, include_simulated)
    _check_out_dir(out_dir, overwrite)
    made = not out_dir.exists()
    staging = _staging_dir(out_dir)
    report(f"exporting {len(folders)} session(s) to {out_dir}")
    try:
        exported = _export_all(folders, data_dir, staging, count, report, excluded)
        if not exported:
            raise NoSessionsError(f"no session under {data_dir} could be exported: " + "; ".join(excluded[:3]))
        _check_subjects(exported)
        report("dataset files: dataset_description.json, README, participants.tsv, sessions.tsv")
        write_dataset_files(staging, exported, bids_version=BIDS_VERSION, software=(SOFTWARE_NAME, software_version()))
        _move_into_place(out_dir, staging)
    except BaseException:  # nothing half-written is left behind, whatever stopped the export (Ctrl-C too)
        shutil.rmtree(staging, ignore_errors=True)
        if made:
            with contextlib.suppress(OSError):
                out_dir.rmdir()
        raise
    for item in exported:
        excluded.extend(item.skipped)
    return BidsExport(out_dir=out_dir, sessions=exported, excluded=excluded)


def _select_sessions(data_dir: Path, include_simulated: bool) -> tuple[list[Path], list[str]]:
    """The complete sessions to export and the reasons others are left out; one study only."""
    folders, excluded, studies, simulated = [], [], set(), 0
    for folder in find_session_dirs(data_dir):
        try:
            manifest = SessionManifest.model_validate_json((folder / MANIFEST_FILE).read_bytes())
        except (OSError, ValidationError) as error:
            excluded.append(f"{folder}: no readable {MANIFEST_FILE} ({type(error).__name__})")
            continue
        if manifest.status != "complete":
            excluded.append(f"{folder}: session status '{manifest.status}', not complete")
        elif manifest.simulated and not include_simulated:
            simulated += 1
            excluded.append(f"{folder}: simulated session (pass --include-simulated to export it)")
        else:
            folders.append(folder)
            studies.add(manifest.study_id)
    if len(studies) > 1:
        raise BidsExportError(f"{data_dir} holds sessions of several studies ({', '.join(sorted(studies))}); "
                              f"a BIDS dataset holds one: export {data_dir}/<study> for each")
    if not folders and simulated:
        raise BidsExportError(f"{data_dir} holds only simulated sessions ({simulated}); pass --include-simulated "
                              "to export them (they are marked simulated in the dataset)")
    if not folders:
        raise NoSessionsError(f"no complete session under {data_dir}" + (f": {excluded[0]}" if excluded else ""))
    return folders, excluded


_STAGING_PREFIXES = (".partial-", ".replaced-")
"""Hidden folders an export keeps inside ``out_dir`` while it writes (a killed export may leave one)."""


def _ours_in_progress(entry: Path) -> bool:
    return entry.is_dir() and entry.name.startswith(_STAGING_PREFIXES)


def _check_out_dir(out_dir: Path, overwrite: bool) -> None:
    """``out_dir`` may be written: absent (under folders), empty, or with ``overwrite`` an earlier export.
    A killed export's hidden folders in it are removed (they hold nothing the user made)."""
    blocker = file_in_the_way(out_dir)
    if blocker is not None:
        raise BidsExportError(f"cannot write {out_dir}: {blocker} is a file, not a folder")
    if out_dir.exists() and not out_dir.is_dir():
        raise BidsExportError(f"{out_dir} is a file, not a folder")
    if not out_dir.exists():
        return
    for entry in out_dir.iterdir():
        if _ours_in_progress(entry):
            shutil.rmtree(entry, ignore_errors=True)
    if not any(out_dir.iterdir()):
        return
    if not overwrite:
        raise BidsExportError(f"{out_dir} is not empty; choose an empty folder (or --overwrite an earlier export)")
    try:
        generated = json.loads((out_dir / "dataset_description.json").read_text(encoding="utf-8"))["GeneratedBy"]
        ours = generated[0]["Name"] == SOFTWARE_NAME
    except (OSError, ValueError, KeyError, IndexError, TypeError):
        ours = False
    if not ours:
        raise BidsExportError(f"{out_dir} holds something other than an export of this software; not replaced")


def _staging_dir(out_dir: Path) -> Path:
    """A new hidden folder inside ``out_dir`` (made if absent): on the same file system as the export's place
    (``out_dir`` may be a drive's mount point), and ``out_dir`` itself is never renamed (it may be the
    operator's working folder)."""
    staging = out_dir / f"{_STAGING_PREFIXES[0]}{os.getpid()}"
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        staging.mkdir()
    except OSError as error:
        raise BidsExportError(f"cannot write {out_dir}: {error.strerror or error}") from error
    return staging


def _move_into_place(out_dir: Path, staging: Path) -> None:
    """The entries of ``staging`` become those of ``out_dir``; an earlier export's entries there (checked
    by :func:`_check_out_dir`) are moved aside first and removed once the new ones are in place. Renames
    within one folder: should one fail, what moved is moved back."""
    old = out_dir / f"{_STAGING_PREFIXES[1]}{os.getpid()}"
    moved_aside: list[str] = []
    moved_in: list[str] = []
    try:
        earlier = [e for e in out_dir.iterdir() if e != staging]
        if earlier:
            old.mkdir()
            for entry in earlier:
                entry.rename(old / entry.name)
                moved_aside.append(entry.name)
        for entry in list(staging.iterdir()):
            entry.rename(out_dir / entry.name)
            moved_in.append(entry.name)
    except OSError as error:
        for name in moved_in:
            with contextlib.suppress(OSError):
                (out_dir / name).rename(staging / name)
        for name in moved_aside:
            with contextlib.suppress(OSError):
                (old / name).rename(out_dir / name)
        with contextlib.suppress(OSError):
            old.rmdir()
        raise BidsExportError(f"cannot write {out_dir}: {error.strerror or error}") from error
    staging.rmdir()
    shutil.rmtree(old, ignore_errors=True)


def _export_all(folders: list[Path], data_dir: Path, out_dir: Path, workers: int,
                report: Callable[[str], None], excluded: list[str]) -> list[SessionExport]:
    """Every session, in parallel processes when there are several; a session that cannot be used is excluded."""
    count = min(workers, os.cpu_count() or 1, len(folders))
    exported: list[SessionExport] = []

    def done(k: int, folder: Path, outcome: SessionExport | Exception) -> None:
        if isinstance(outcome, Exception):
            excluded.append(f"{folder}: {outcome}")
            report(f"session {k}/{len(folders)} left out: {outcome}")
            return
        exported.append(outcome)
        report(f"session {k}/{len(folders)} sub-{outcome.subject} ses-{outcome.session}: {outcome.runs} runs")

    if count <= 1:
        for k, folder in enumerate(folders, 1):
            done(k, folder, _export_or_error(folder, data_dir, out_dir))
        return exported
    with ProcessPoolExecutor(max_workers=count, initializer=quiet_worker) as pool:
        futures = [pool.submit(_export_or_error, folder, data_dir, out_dir) for folder in folders]
        for k, (folder, future) in enumerate(zip(folders, futures, strict=True), 1):
            done(k, folder, future.result())
    return exported


def _export_or_error(folder: Path, data_dir: Path, out_dir: Path) -> SessionExport | StreamError:
    """One session's export; a session that cannot be read comes back as its error (BIDS errors raise)."""
    try:
        return export_session(folder, data_dir, out_dir)
    except StreamError as error:
        return error


def _check_subjects(exported: list[SessionExport]) -> None:
    owners: dict[str, str] = {}
    for item in exported:
        if owners.setdefault(item.subject, item.participant_id) != item.participant_id:
            raise BidsExportError(f"participants '{owners[item.subject]}' and '{item.participant_id}' would both be "
                                  f"BIDS subject sub-{item.subject}")
