"""The session folder: manifest, protocol copy, event log, models, trial folders, resume.

DESIGN.md "Session data"; the names come from :mod:`data_schema.layout`::

    <data>/<study>/sub-<id>/ses-<YYYYMMDDTHHMMSS>[sim]/
        session.json  protocol.yaml  events.tsv  models/  trials/<nnn>_<block>_<condition>_<param>/

The store is the only writer of ``session.json`` and ``events.tsv``. It is
replaced atomically whenever it changes (temp file in the same folder, fsync,
``os.replace``, fsync of the folder), so a crash leaves either the old or the
new manifest, never a partial one. A trial's own files are written by its
:class:`~studyrunner.storage.trial_writer.TrialWriter`, which reports what it
wrote back to the store; the models and their fit plots go through
:meth:`SessionStore.write_models`. A session can be resumed: completed trials
keep their files, an interrupted trial's folder is kept as
``<folder>.attempt<k>`` and the trial re-runs in a fresh folder, and the order
of the plan never changes.

Issue 11: a store opened or created with ``lock=True`` holds the session's lock
(:class:`~studyrunner.storage.lock.SessionLock`) until :meth:`SessionStore.close`,
so one process at a time runs a session; :meth:`SessionStore.verify_completed`
checks the complete trials' files against their sha256 before a resume;
:meth:`SessionStore.close_down` ends a session ``aborted`` whatever a failure left
open, a full disk included; :meth:`SessionStore.undo_resume` makes a resume that
never began a trial not count.
"""
from __future__ import annotations

__all__ = [
    "SessionStore",
    "ModelsWritten",
    "Damage",
    "EVENT_COLUMNS",
]

import contextlib
import functools
import hashlib
import json
import os
import re
import shutil
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import yaml
from pydantic import ValidationError

from data_schema.errors import SchemaError
from data_schema.layout import (
    EVENTS_FILE,
    MANIFEST_FILE,
    MODELS_DIR,
    MODELS_FILE,
    PARTICIPANT_ID_RULE,
    PROTOCOL_FILE,
    SIDECAR_FILE,
    TRIALS_DIR,
    attempt_folder_name,
    attempt_number,
    aware,
    is_participant_id,
    session_dir_name,
    subject_dir_name,
    timestamp_iso,
    trial_folder,
)
from data_schema.model_file import ModelFile, read_model_file, write_model_file
from data_schema.protocol import Protocol
from data_schema.session import PlannedTrial, SessionManifest, TrialRecord, TrialSidecar

from ..errors import SessionExistsError, SessionStoreError
from .fileio import atomic_write_bytes, fsync_dir, remove_stale_temps, sha256_file, write_figures
from .lock import SessionLock
from .trial_writer import TrialFiles, TrialWriter

if TYPE_CHECKING:
    from matplotlib.figure import Figure

EVENT_COLUMNS: tuple[str, ...] = (
    "onset",
    "duration",
    "wall_time_iso",
    "event",
    "trial_index",
    "message",
    "fields_json",
)
"""Columns of ``events.tsv``; missing values are written ``n/a`` (BIDS habit).

``onset`` is seconds on the session clock: the loop's clock (virtual time in a dry run on
virtual time, the real clock otherwise) counted from the session's creation and carried on
across resumes; a trial's ``trial.json`` gives its first tick on the same clock
(``t0_session_s``), so an event lines up with the trial's streams at ``onset - t0_session_s``.
``duration`` is the span of what the row describes (``trial_finished``: the trial's recorded
duration, its ``onset`` the first tick), ``n/a`` for an instant. Sessions written before this
layout have ``session_time_s`` in place of ``onset`` and no ``duration``; resuming one keeps its
columns."""
_LEGACY_ONSET = "session_time_s"

_STORE_OWNED = frozenset(
    {"schema_version", "study_id", "participant_id", "session_id", "simulated", "protocol_sha256", "trials", "resumes"}
)
"""Manifest fields only the store sets (``update`` refuses them)."""


@dataclass(frozen=True)
class Damage:
    """A file of a completed trial (``trial_index``) or the models file (``trial_index`` None) that
    no longer matches its sha256 in ``session.json``: ``folder`` and ``file`` as the manifest
    records them, ``problem`` in words."""

    trial_index: int | None
    folder: str
    file: str | None
    problem: str

    def __str__(self) -> str:
        where = f"trial {self.trial_index} ({self.folder})" if self.trial_index is not None else self.folder
        return f"{where}: {self.file + ' ' if self.file else ''}{self.problem}"


@dataclass(frozen=True)
class ModelsWritten:
    """What :meth:`SessionStore.write_models` wrote: ``file`` as ``session.json`` records it
    (relative to the session folder), its ``sha256``, and the fit plots' paths."""

    file: str
    sha256: str
    figures: list[Path]


class SessionStore:
    """One session folder; create it with :meth:`create`, reopen it with :meth:`open`.

    Attributes: ``path`` (the session folder), ``manifest`` (the
    ``SessionManifest``, saved with :meth:`save_manifest`), ``protocol`` (the
    ``Protocol`` that runs), ``models_dir`` and ``trials_dir``. Event and
    manifest writes are serialised by a lock, so an operator-console thread may
    log events while the runner works.
    """

    def __init__(self, path: Path, manifest: SessionManifest, protocol: Protocol, *, session_time_offset_s: float = 0.0):
        self.path = Path(path)
        self.manifest = manifest
        self.protocol = protocol
        self.models_dir = self.path / MODELS_DIR
        self.trials_dir = self.path / TRIALS_DIR
        self._lock = threading.RLock()
        self._clock: Callable[[], float] = time.monotonic
        self._clock_zero = self._clock()
        self._session_time_offset_s = float(session_time_offset_s)
        self._event_columns: tuple[str, ...] = EVENT_COLUMNS
        self.outlets: Any = None
        """The session's LSL outlets (``studyrunner.lsl_outlets.SessionOutlets``): every event is
        also pushed as a marker; None when LSL is off."""
        self._active: TrialWriter | None = None
        self._session_lock: SessionLock | None = None
        self._before_resume: SessionManifest | None = None
        self._changed_on_disk = False
        self.trials_begun = 0
        """Trials begun through this store (a resume that begins none has not happened)."""

    # ----------------------------------------------------------------- creation
    @classmethod
    def create(
        cls,
        data_dir: Path,
        *,
        protocol_bytes: bytes,
        protocol: Protocol,
        plan: list[PlannedTrial],
        participant_id: str,
        seed: int,
        simulated: bool,
        enrolment: int | None = None,
        now: datetime | None = None,
        software_version: str,
        git_revision: str | None = None,
        lock: bool = False,
    ) -> SessionStore:
        """Create ``<data_dir>/<study_id>/sub-<participant_id>/ses-<YYYYMMDDTHHMMSS>[sim]/``.

        Writes ``protocol.yaml`` (byte-exact ``protocol_bytes``), ``session.json``
        (one ``planned`` TrialRecord per plan entry, ``protocol_sha256`` of the
        bytes), ``events.tsv`` (header and ``session_created``), ``models/`` and
        ``trials/``. ``now`` (its own zone, local time when naive) names the folder; dry runs
        get the ``sim`` suffix. ``lock`` takes the session's lock (:class:`~.lock.SessionLock`)
        for this process before anything is written; :meth:`close` releases it. Raises
        SessionExistsError when the folder exists and SessionStoreError for an invalid
        participant id or plan.
        """
        if not is_participant_id(participant_id):
            raise SessionStoreError(f"participant id {participant_id!r} is invalid: use {PARTICIPANT_ID_RULE}")
        _check_plan(plan)
        stamp = aware(now)  # naive means local time; record its offset
        session_id = session_dir_name(stamp, simulated)
        path = _make_session_dir(Path(data_dir) / protocol.study_id / subject_dir_name(participant_id), session_id)
        manifest = SessionManifest(
            study_id=protocol.study_id,
            protocol_version=protocol.version,
            participant_id=participant_id,
            session_id=session_id,
            created_at=timestamp_iso(stamp, timespec="seconds"),
            simulated=simulated,
            protocol_sha256=hashlib.sha256(protocol_bytes).hexdigest(),
            software_version=software_version,
            git_revision=git_revision,
            seed=seed,
            enrolment=enrolment,
            rig=protocol.rig.model_dump(mode="json"),
            emg=protocol.emg.model_dump(mode="json") if protocol.emg is not None else None,
            controller=protocol.controller.model_dump(mode="json"),
            trials=[TrialRecord.model_validate(p.model_dump()) for p in plan],
        )
        store = cls(path, manifest, protocol)
        try:
            if lock:
                store._session_lock = SessionLock.acquire(path)
            store._write_new(bytes(protocol_bytes))
        except BaseException as error:
            store.close()
            shutil.rmtree(path, ignore_errors=True)
            if isinstance(error, OSError) and not isinstance(error, SessionStoreError):
                raise SessionStoreError(f"cannot write session folder {path}: {error}") from error
            raise
        return store

    def _write_new(self, protocol_bytes: bytes) -> None:
        """The new session's folders, protocol copy, manifest and event log."""
        self.models_dir.mkdir()
        self.trials_dir.mkdir()
        atomic_write_bytes(self.path / PROTOCOL_FILE, protocol_bytes)
        self.save_manifest()
        atomic_write_bytes(self.path / EVENTS_FILE, ("\t".join(EVENT_COLUMNS) + "\n").encode("utf-8"))
        manifest = self.manifest
        self.log_event("session_created", participant_id=manifest.participant_id, simulated=manifest.simulated,
                       seed=manifest.seed, trials=len(manifest.trials), protocol_sha256=manifest.protocol_sha256)

    @classmethod
    def open(cls, session_dir: Path, *, lock: bool = False) -> SessionStore:
        """Reopen a session folder (for resume): validate ``session.json``, check
        ``protocol.yaml`` against the manifest's sha256 and parse it.

        ``session_dir`` may be relative (``.`` included). ``lock`` first takes the
        session's lock for this process (SessionLockedError, naming the holder's pid, when
        another process has it) and removes the temp files of manifest writes a killed
        process left behind; :meth:`close` releases it. Raises SessionStoreError when a
        file is missing, corrupt or altered.
        """
        path = Path(session_dir).resolve()
        if not (path / MANIFEST_FILE).is_file():  # never leave a lock file in a folder that is no session
            raise SessionStoreError(f"cannot open session {path}: it has no {MANIFEST_FILE}")
        session_lock = SessionLock.acquire(path) if lock else None
        try:
            store = cls._open_folder(path)
            if session_lock is not None:  # no other process writes here: temps of killed writes are stale
                for folder in (path, store.models_dir, *sorted(p for p in store.trials_dir.glob("*") if p.is_dir())):
                    remove_stale_temps(folder)
        except BaseException as error:
            if session_lock is not None:
                session_lock.release()
            if isinstance(error, OSError) and not isinstance(error, SessionStoreError):
                raise SessionStoreError(f"cannot prepare {path}: {error}") from error
            raise
        store._session_lock = session_lock
        return store

    @classmethod
    def _open_folder(cls, path: Path) -> SessionStore:
        manifest_path = path / MANIFEST_FILE
        protocol_path = path / PROTOCOL_FILE
        try:
            manifest_bytes = manifest_path.read_bytes()
            protocol_bytes = protocol_path.read_bytes()
        except OSError as error:
            raise SessionStoreError(f"cannot open session {path}: {error}") from error
        try:
            manifest = SessionManifest.model_validate_json(manifest_bytes)
        except ValidationError as error:
            raise SessionStoreError(f"{manifest_path} is corrupt or invalid: {_first_error(error)}") from error
        if path.name != manifest.session_id:
            raise SessionStoreError(
                f"{path} holds the manifest of session {manifest.session_id!r}; the folder was renamed"
            )
        digest = hashlib.sha256(protocol_bytes).hexdigest()
        if digest != manifest.protocol_sha256:
            raise SessionStoreError(
                f"{protocol_path} has sha256 {digest}, the manifest records {manifest.protocol_sha256}: "
                "the protocol copy was altered"
            )
        protocol = _parse_protocol(protocol_path, protocol_bytes)
        offset_s, columns = _prepare_events_file(path / EVENTS_FILE)
        store = cls(path, manifest, protocol, session_time_offset_s=offset_s)
        store._event_columns = columns
        try:
            store.models_dir.mkdir(exist_ok=True)
            store.trials_dir.mkdir(exist_ok=True)
        except OSError as error:
            raise SessionStoreError(f"cannot prepare {path}: {error}") from error
        return store

    def close(self) -> None:
        """Release the session's lock (if this store holds it); idempotent."""
        if self._session_lock is not None:
            self._session_lock.release()
            self._session_lock = None

    def __enter__(self) -> SessionStore:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # ----------------------------------------------------------------- manifest and events
    def save_manifest(self) -> None:
        """Replace ``session.json`` atomically (temp, flush, fsync, os.replace, fsync folder)."""
        with self._lock:
            data = self.manifest.model_dump_json(indent=2).encode("utf-8") + b"\n"
            try:
                atomic_write_bytes(self.path / MANIFEST_FILE, data)
            except OSError as error:
                raise SessionStoreError(f"cannot save {self.path / MANIFEST_FILE}: {error}") from error

    def update(self, **fields: Any) -> None:
        """Set manifest fields (validated) and save; on any failure the manifest is left as it was.

        The fields that identify the session or that the store keeps itself
        (``trials``, ``simulated``, ``session_id``, ...) are refused.
        """
        unknown = sorted(set(fields) - set(SessionManifest.model_fields))
        if unknown:
            raise SessionStoreError(f"{MANIFEST_FILE} has no field(s) {unknown}")
        owned = sorted(set(fields) & _STORE_OWNED)
        if owned:
            raise SessionStoreError(f"field(s) {owned} are kept by the session store and cannot be updated")
        with self._lock:
            old = {name: getattr(self.manifest, name) for name in fields}
            try:
                for name, value in fields.items():
                    setattr(self.manifest, name, value)
                self.save_manifest()
            except BaseException as error:
                for name, value in old.items():
                    setattr(self.manifest, name, value)
                if isinstance(error, ValidationError):
                    raise SessionStoreError(f"invalid manifest update: {_first_error(error)}") from error
                raise

    def use_clock(self, now: Callable[[], float]) -> None:
        """Count session time on ``now`` (the loop's clock) from here on, continuing where it is."""
        with self._lock:
            self._session_time_offset_s = self.session_time_s()
            self._clock = now
            self._clock_zero = now()

    def session_time_s(self, at: float | None = None) -> float:
        """Session time now, or of the reading ``at`` of the session clock (see ``EVENT_COLUMNS``)."""
        return self._session_time_offset_s + ((self._clock() if at is None else at) - self._clock_zero)

    def log_event(self, event: str, message: str = "", trial_index: int | None = None, *,
                  onset_s: float | None = None, duration_s: float | None = None, **fields: Any) -> None:
        """Append one line to ``events.tsv`` (flushed and fsynced), then push it as an LSL marker.

        ``onset_s`` defaults to now on the session clock; ``fields`` go to the
        ``fields_json`` column as a JSON object; tabs and newlines in ``event`` and
        ``message`` are replaced by spaces.
        """
        if not event:
            raise SessionStoreError("an event needs a name")
        fields_json = json.dumps(fields, default=_json_default, sort_keys=True, ensure_ascii=False)
        with self._lock:
            onset = self.session_time_s() if onset_s is None else float(onset_s)
            values = {
                "onset": f"{onset:.3f}", _LEGACY_ONSET: f"{onset:.3f}",
                "duration": "n/a" if duration_s is None else f"{float(duration_s):.3f}",
                "wall_time_iso": timestamp_iso(), "event": _cell(event),
                "trial_index": "n/a" if trial_index is None else str(int(trial_index)),
                "message": _cell(message) or "n/a", "fields_json": fields_json,
            }
            line = "\t".join(values.get(c, "n/a") for c in self._event_columns) + "\n"
            try:
                _append_whole_line(self.path / EVENTS_FILE, line.encode("utf-8", "backslashreplace"))
            except OSError as error:
                raise SessionStoreError(f"cannot append to {self.path / EVENTS_FILE}: {error}") from error
        self._push_marker(event, message, trial_index, onset, fields)

    def _push_marker(self, event: str, message: str, trial_index: int | None, onset: float,
                     fields: dict[str, Any]) -> None:
        """The event as an LSL marker, after its ``events.tsv`` row; a failing outlet is logged once, then off."""
        outlets = self.outlets
        if outlets is None:
            return
        # imported here: the store needs it only when the session publishes LSL
        from ..lsl_outlets import LSLOutletError, marker_text

        try:
            outlets.push_marker(marker_text(event, trial_index, message, onset=onset, **fields))
        except LSLOutletError as error:
            self.outlets = None
            self.log_event("lsl_error", str(error))

    # ----------------------------------------------------------------- trials
    def next_pending(self) -> TrialRecord | None:
        """The first trial of the plan that is neither ``complete`` nor ``skipped`` (None when none is)."""
        return next((r for r in self.manifest.trials if r.status not in ("complete", "skipped")), None)

    def skip_trial(self, record: TrialRecord, reason: str) -> None:
        """The operator skips a trial that has not run to completion: status ``skipped`` with ``reason``
        as its ``end_reason`` (saved); it never runs, a resume passes it by, the session can complete."""
        with self._lock:
            rec = self._record(record)
            if rec.status in ("complete", "running", "skipped"):
                raise SessionStoreError(f"trial {rec.index} is {rec.status}; only a trial still to run is skipped")
            rec.status, rec.end_reason = "skipped", reason
            self.save_manifest()

    def repeat_trial(self, record: TrialRecord, reason: str) -> dict[str, Any]:
        """Run a complete trial again: its folder is kept, exactly as it is, as the next
        ``<folder_stem>.attempt<k>`` (listed in ``attempts``) and the trial is ``planned`` again, so
        :meth:`next_pending` returns it. Returns the earlier attempt (folder, status, end reason,
        files' sha256) for the operator's record; analysis uses the trial's own, newest folder."""
        with self._lock:
            rec = self._record(record)
            if rec.status != "complete" or self._active is not None:
                raise SessionStoreError(f"trial {rec.index} is {rec.status}; only a finished trial is repeated")
            stem = rec.folder_stem
            numbers = [k for k, _ in self._attempt_folders(stem)]
            kept = attempt_folder_name(stem, max(numbers, default=0) + 1)
            earlier = {"attempt": trial_folder(kept), "status": rec.status, "end_reason": rec.end_reason,
                       "files": dict(rec.files)}
            # the manifest first: killed before the rename, the trial is to run and begin_trial keeps
            # the complete folder as this attempt; the other way round a complete trial's folder
            # would be missing from where the manifest says it is
            kept_before = rec.model_copy(deep=True)
            rec.attempts = [*(trial_folder(name) for _, name in self._attempt_folders(stem)), trial_folder(kept)]
            rec.status, rec.folder, rec.files = "planned", None, {}
            rec.end_reason = f"run again: {reason}"
            self.save_manifest()
            self._changed_on_disk = True  # undo_resume must not put the trial back as complete
            try:
                os.rename(self.trials_dir / stem, self.trials_dir / kept)
                fsync_dir(self.trials_dir)
            except OSError as error:
                for name in TrialRecord.model_fields:
                    setattr(rec, name, getattr(kept_before, name))
                with contextlib.suppress(SessionStoreError):
                    self.save_manifest()
                raise SessionStoreError(f"cannot keep trial {rec.index}'s folder as an attempt: {error}") from error
            return earlier

    def trial_results(self, record: TrialRecord) -> dict[str, Any]:
        """The ``results`` of a complete trial's ``trial.json`` ({} when it has none or cannot be read)."""
        if record.status != "complete" or not record.folder:
            return {}
        try:
            return dict(TrialSidecar.model_validate_json((self.path / record.folder / SIDECAR_FILE).read_bytes())
                        .results)
        except (OSError, ValidationError):
            return {}

    def begin_trial(self, record: TrialRecord | PlannedTrial, *, emg_channels: list[str] | None) -> TrialWriter:
        """Start a trial: fresh folder ``trials/<folder_stem>``, status ``running`` (saved).

        A folder left by an earlier attempt is renamed ``<folder_stem>.attempt<k>``
        (k = 1, 2, ...), listed in ``record.attempts`` and otherwise kept as it
        is, except that its ``trial.json``, if any, is marked aborted.
        ``emg_channels`` None means no ``emg.tsv``. One trial at a time: the
        returned writer's finish or abort records the trial's files, status and
        end in the manifest and logs ``trial_finished``.
        """
        with self._lock:
            rec = self._record(record)
            if self._active is not None:
                raise SessionStoreError(
                    f"trial {self._active.trial.index} is still open; finish or abort it before trial {rec.index}"
                )
            if rec.status == "complete":
                raise SessionStoreError(f"trial {rec.index} ({rec.folder_stem}) is complete; its data is kept as is")
            stem = rec.folder_stem
            folder = self.trials_dir / stem
            try:
                if folder.exists():
                    numbers = [k for k, _ in self._attempt_folders(stem)]
                    kept = self.trials_dir / attempt_folder_name(stem, max(numbers, default=0) + 1)
                    os.rename(folder, kept)
                    _mark_sidecar_aborted(kept / SIDECAR_FILE)  # a complete one (a repeat) stays complete
                folder.mkdir()
                fsync_dir(self.trials_dir)
            except OSError as error:
                raise SessionStoreError(f"cannot prepare the folder of trial {rec.index}: {error}") from error
            rec.attempts = [trial_folder(name) for _, name in self._attempt_folders(stem)]
            self.trials_begun += 1
            rec.status = "running"
            rec.folder = trial_folder(stem)
            rec.files = {}
            rec.end_reason = None
            if self.manifest.status == "planned":
                self.manifest.status = "running"
            self.save_manifest()
            self.log_event("trial_started", trial_index=rec.index, folder=rec.folder, attempts=len(rec.attempts))
            protocol = self.protocol
            try:
                writer = TrialWriter(
                    folder,
                    PlannedTrial.model_validate(rec.model_dump(include=set(PlannedTrial.model_fields))),
                    emg_channels=emg_channels,
                    simulated=self.manifest.simulated,
                    loop_rate_hz=protocol.rig.loop_rate_hz,
                    emg_rate_hz=protocol.emg.rate_hz if protocol.emg is not None else None,
                    on_end=functools.partial(self._trial_ended, rec),
                )
            except SessionStoreError as error:
                rec.status = "aborted"
                rec.end_reason = f"cannot open streams: {error}"
                self.save_manifest()
                raise
            self._active = writer
            return writer

    def prepare_resume(self, rerun: Mapping[int, str] | None = None, *,
                       drop_models: bool = False) -> TrialRecord | None:
        """Start a resume: mark trials left ``running`` by a crash as aborted (``interrupted``),
        mark the complete trials in ``rerun`` (index -> why) aborted so they run again,
        forget the models file when ``drop_models``, count the resume, log
        ``session_resumed`` and return :meth:`next_pending`.

        Until a trial begins, :meth:`undo_resume` puts the manifest back as it was
        (with the crash's leftovers marked aborted).
        """
        rerun = dict(rerun or {})
        with self._lock:
            interrupted = [r for r in self.manifest.trials if r.status == "running"]
            for rec in interrupted:
                rec.status = "aborted"
                rec.end_reason = "interrupted"
            if self.manifest.status == "running":  # left by a crash: this process holds the lock
                self.manifest.status = "aborted"
            self._before_resume = self.manifest.model_copy(deep=True)
            self._changed_on_disk = False
            self.trials_begun = 0
            for rec in self.manifest.trials:
                if rec.index in rerun:
                    rec.status = "aborted"
                    rec.end_reason = f"run again on resume: {rerun[rec.index]}"
            if drop_models:
                self.manifest.models_file = None
                self.manifest.models_sha256 = None
            self.manifest.resumes += 1
            pending = self.next_pending()
            if pending is not None and self.manifest.status in ("complete", "aborted"):
                self.manifest.status = "running"
            self.save_manifest()
            self.log_event(
                "session_resumed",
                resumes=self.manifest.resumes,
                interrupted=[r.index for r in interrupted],
                rerun=rerun,
                models_dropped=drop_models,
                next_trial=None if pending is None else pending.index,
            )
            return pending

    def undo_resume(self, reason: str) -> bool:
        """A resume that failed before any trial began does not count: put the manifest back as
        :meth:`prepare_resume` found it, log ``resume_failed``. Returns whether it did."""
        with self._lock:
            before = self._before_resume
            if before is None or self.trials_begun or self._changed_on_disk or self._active is not None:
                return False
            for name in SessionManifest.model_fields:
                setattr(self.manifest, name, getattr(before, name))
            self._before_resume = None
            self._save_with_reserve()
        with contextlib.suppress(SessionStoreError):
            self.log_event("resume_failed", reason)
        return True

    def verify_completed(self) -> list[Damage]:
        """Every complete trial's files, and the models file, checked against ``session.json``'s sha256.

        Returns what no longer matches (a missing folder, a missing file, a file whose
        bytes changed or were truncated); empty when everything is intact.
        """
        damage: list[Damage] = []
        for rec in self.manifest.trials:
            if rec.status != "complete":
                continue
            folder = self.path / rec.folder
            if not folder.is_dir():
                damage.append(Damage(rec.index, rec.folder, None, "is missing (the whole folder)"))
                continue
            damage.extend(Damage(rec.index, rec.folder, name, problem)
                          for name, digest in rec.files.items()
                          if (problem := _file_problem(folder / name, digest)) is not None)
        name, digest = self.manifest.models_file, self.manifest.models_sha256
        if name and (problem := _file_problem(self.path / name, digest)) is not None:
            damage.append(Damage(None, name, None, problem))
        return damage

    def finish_session(self, status: Literal["complete", "aborted"]) -> None:
        """Record how the session ended (manifest saved, ``session_finished`` logged)."""
        if status not in ("complete", "aborted"):
            raise SessionStoreError(f"a session finishes 'complete' or 'aborted', not {status!r}")
        with self._lock:
            if self._active is not None:
                raise SessionStoreError(f"trial {self._active.trial.index} is still open")
            self.manifest.status = status
            self.save_manifest()
            self.log_event(
                "session_finished",
                status=status,
                complete=sum(r.status == "complete" for r in self.manifest.trials),
                trials=len(self.manifest.trials),
                skipped=[r.index for r in self.manifest.trials if r.status == "skipped"],
            )

    def close_down(self, reason: str) -> None:
        """End the session ``aborted`` whatever state a failure left it in, even on a full disk.

        The open trial, if any, is aborted with ``reason`` (data kept; when even its
        ``trial.json`` cannot be written the manifest still records it aborted); no trial is
        left ``running``; the manifest is saved, with the lock's disk reserve given back
        when the disk is full. Raises SessionStoreError only when the manifest cannot be saved.
        """
        with self._lock:
            writer = self._active
            if writer is not None:
                self._abort_open_trial(writer, reason)
            for rec in self.manifest.trials:
                if rec.status == "running":
                    rec.status = "aborted"
                    rec.end_reason = rec.end_reason or reason
            self.manifest.status = "aborted"
            self._save_with_reserve()
        with contextlib.suppress(SessionStoreError):
            self.log_event("session_finished", reason, status="aborted",
                           complete=sum(r.status == "complete" for r in self.manifest.trials),
                           trials=len(self.manifest.trials))

    def _abort_open_trial(self, writer: TrialWriter, reason: str) -> None:
        """Abort the open trial; a full disk gets the reserve back and a second try."""
        problem = None
        for attempt in range(2):
            try:
                writer.abort(reason)
            except SessionStoreError as error:
                problem = error
                if attempt == 0 and self._session_lock is not None:
                    self._session_lock.release_reserve()
                    continue
            break
        if self._active is writer:  # trial.json could not be written: the manifest still says why
            rec = self._record(writer.trial)
            rec.status = "aborted"
            rec.end_reason = f"{reason}; {problem}" if problem else reason
            self._active = None

    def _save_with_reserve(self) -> None:
        try:
            self.save_manifest()
        except SessionStoreError:
            if self._session_lock is None:
                raise
            self._session_lock.release_reserve()
            self.save_manifest()

    def _record(self, record: TrialRecord | PlannedTrial) -> TrialRecord:
        for rec in self.manifest.trials:
            if rec.index == record.index and rec.folder_stem == record.folder_stem:
                return rec
        raise SessionStoreError(f"trial {record.index} ({record.folder_stem}) is not in this session's plan")

    def _attempt_folders(self, stem: str) -> list[tuple[int, str]]:
        """``(k, name)`` of the ``<stem>.attempt<k>`` folders, by ``k``.

        ``attempt_number`` compiles a pattern for its stem, which ``re`` caches (up to 512): only
        names that start with the stem reach it, so a trial without earlier attempts adds none
        and a long session does not fill the process's pattern cache, one stem per trial.
        """
        names = [p.name for p in self.trials_dir.iterdir() if p.name.startswith(stem) and p.name != stem]
        return sorted((k, name) for name in names if (k := attempt_number(stem, name)) is not None)

    def _trial_ended(self, rec: TrialRecord, written: TrialFiles) -> None:
        """The writer of ``rec`` has written its files: record them, free the store for the next trial."""
        with self._lock:
            rec.files = dict(written.files)
            rec.status = written.status
            rec.end_reason = written.end_reason
            self.save_manifest()
            self._active = None
        sidecar = written.sidecar
        self.log_event(
            "trial_finished",
            message=written.end_reason or "",
            trial_index=rec.index,
            onset_s=sidecar.t0_session_s,
            duration_s=sidecar.duration_s if sidecar.t0_session_s is not None else None,
            status=written.status,
            samples_kin=written.samples_kin,
            samples_emg=written.samples_emg,
        )

    # ----------------------------------------------------------------- models
    def write_models(self, model_file: ModelFile, figures: Mapping[str, Figure] | None = None) -> ModelsWritten:
        """Write each figure as ``models/<name>.png``, then ``models/models.json``, both atomically,
        then record the file and its sha256 in the manifest (``models_file``, ``models_sha256``).

        ``figures`` maps a file stem to a matplotlib ``Figure`` (the fit plots of
        :meth:`controller.identify.IdentificationResult.figures`). Raises SessionStoreError;
        the manifest is only changed once everything is written.
        """
        path = self.path / MODELS_FILE
        try:
            _keep_replaced_models(path)
            plots = write_figures(figures or {}, self.models_dir)  # checks every name before it writes
            write_model_file(model_file, path)
            digest = sha256_file(path)
        except (SchemaError, OSError, ValueError) as error:
            raise SessionStoreError(f"cannot write the models of {self.path}: {error}") from error
        self.update(models_file=MODELS_FILE, models_sha256=digest)
        return ModelsWritten(file=MODELS_FILE, sha256=digest, figures=plots)

    def read_models(self) -> ModelFile | None:
        """The manifest's models file, checked against its recorded sha256 (None when none is recorded).

        Raises SessionStoreError when it cannot be read, was altered or is invalid.
        """
        name = self.manifest.models_file
        if not name:
            return None
        try:
            return read_model_file(self.path / name, expected_sha256=self.manifest.models_sha256)
        except SchemaError as error:
            raise SessionStoreError(f"the session's models file is not usable: {error}") from error


def _make_session_dir(subject_dir: Path, session_id: str) -> Path:
    """Create ``subject_dir/session_id``; never reuse a folder that exists."""
    path = subject_dir / session_id
    existing = next(p for p in (subject_dir, *subject_dir.parents) if p.is_dir())
    try:
        subject_dir.mkdir(parents=True, exist_ok=True)
        path.mkdir()
        # every folder that gained an entry, so that a power cut cannot lose the session's
        for folder in (subject_dir, *subject_dir.parents):
            fsync_dir(folder)
            if folder == existing:
                break
    except FileExistsError as error:
        raise SessionExistsError(f"session folder {path} already exists; refusing to overwrite it") from error
    except OSError as error:
        raise SessionStoreError(f"cannot create session folder {path}: {error}") from error
    return path


def _append_whole_line(path: Path, data: bytes) -> None:
    """Append ``data`` (one line) and fsync; a write that fails (a full disk) is cut off again, so
    that the next line does not start in the middle of this one."""
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        start = os.fstat(fd).st_size
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        except OSError:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, start)
            raise
    finally:
        os.close(fd)


def _keep_replaced_models(path: Path) -> None:
    """A calibration run again replaces ``models/models.json``: the file it replaces is kept as
    ``models/replaced/<sha256>.json`` (trials that ran on it name that sha256 in their trial.json)."""
    if not path.is_file():
        return
    replaced = path.parent / "replaced"
    replaced.mkdir(exist_ok=True)
    os.replace(path, replaced / f"{sha256_file(path)}.json")
    fsync_dir(replaced)
    fsync_dir(path.parent)


def _check_plan(plan: list[PlannedTrial]) -> None:
    indices = [p.index for p in plan]
    stems = [p.folder_stem for p in plan]
    for name, values in (("index", indices), ("folder name", stems)):
        repeated = sorted({v for v in values if values.count(v) > 1}, key=str)
        if repeated:
            raise SessionStoreError(f"the plan repeats trial {name}(s) {repeated}")


def _parse_protocol(path: Path, data: bytes) -> Protocol:
    try:
        from data_schema.protocol_io import load_protocol
    except ModuleNotFoundError as error:
        if error.name != "data_schema.protocol_io":
            raise
        try:
            return Protocol.model_validate(yaml.safe_load(data))
        except (yaml.YAMLError, ValidationError) as parse_error:
            raise SessionStoreError(f"{path} is not a valid protocol: {parse_error}") from parse_error
    try:
        return load_protocol(path).protocol
    except (SchemaError, OSError) as error:
        raise SessionStoreError(f"{path} is not a valid protocol: {error}") from error


def _prepare_events_file(path: Path) -> tuple[float, tuple[str, ...]]:
    """Make ``events.tsv`` appendable (header if missing, newline after a torn last line);
    return the last logged session time (where session time resumes) and the file's columns."""
    try:
        if not path.exists():
            atomic_write_bytes(path, ("\t".join(EVENT_COLUMNS) + "\n").encode("utf-8"))
            return 0.0, EVENT_COLUMNS
        text = path.read_text(encoding="utf-8", errors="replace")
        if text and not text.endswith("\n"):
            with open(path, "a", encoding="utf-8", newline="\n") as fh:
                fh.write("\n")
                fh.flush()
                os.fsync(fh.fileno())
    except OSError as error:
        raise SessionStoreError(f"cannot prepare {path}: {error}") from error
    lines = text.splitlines()
    columns = tuple(lines[0].split("\t")) if lines else EVENT_COLUMNS
    onset = next((columns.index(c) for c in ("onset", _LEGACY_ONSET) if c in columns), None)
    if onset is None:
        raise SessionStoreError(f"{path} has no onset column (header {list(columns)})")
    for line in reversed(lines[1:]):
        cells = line.split("\t")
        if len(cells) == len(columns):
            with contextlib.suppress(ValueError):
                return float(cells[onset]), columns
    return 0.0, columns


def _file_problem(path: Path, sha256: str | None) -> str | None:
    """What is wrong with a recorded file (None: it is there with its recorded sha256)."""
    try:
        digest = sha256_file(path)
    except FileNotFoundError:
        return "is missing"
    except OSError as error:
        return f"cannot be read ({error.strerror})"
    if digest != sha256:
        return "was changed or truncated (its sha256 differs from session.json)"
    return None


def _mark_sidecar_aborted(path: Path) -> None:
    """Mark an earlier attempt's ``trial.json`` aborted; an unreadable one is left as it is."""
    try:
        sidecar = TrialSidecar.model_validate_json(path.read_bytes())
    except (OSError, ValidationError):
        return
    if sidecar.status in ("aborted", "complete"):
        return
    data = sidecar.model_dump()
    data.update(status="aborted", end_reason=sidecar.end_reason or "interrupted")
    atomic_write_bytes(path, TrialSidecar.model_validate(data).model_dump_json(indent=2).encode("utf-8") + b"\n")


def _cell(text: str) -> str:
    return re.sub(r"[\t\r\n]+", " ", str(text)).strip()


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):  # numpy scalars and arrays
        return value.tolist()
    return str(value)


def _first_error(error: ValidationError) -> str:
    first = error.errors()[0]
    location = ".".join(str(part) for part in first.get("loc", ())) or "<root>"
    return f"{location}: {first.get('msg', '')} ({error.error_count()} problem(s))"
