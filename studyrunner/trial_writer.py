"""Files of one running trial: ``kin.tsv``, ``emg.tsv``, ``trial.json`` (DESIGN.md "Session data").

A ``TrialWriter`` comes from :meth:`studyrunner.store.SessionStore.begin_trial`;
it owns the trial's streams and, when the trial ends, writes the sidecar,
hashes every file and records them in the session manifest.
"""
from __future__ import annotations

__all__ = ["TrialWriter", "KIN_FORMATS", "SIDECAR_NAME"]

import contextlib
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

from data_schema.channels import EMG_UNIT, KIN_COLUMNS, KIN_UNITS
from data_schema.session import PlannedTrial, TrialRecord, TrialSidecar

from .errors import OPERATOR_ABORT, SessionStoreError, TrialAborted
from .fileio import atomic_write_bytes, sha256_file
from .streams import StreamWriter

if TYPE_CHECKING:
    from .store import SessionStore

SIDECAR_NAME = "trial.json"
KIN_FORMATS: dict[str, str] = {"seq": "%.0f", "overrun": "%.0f"}
"""Integer-valued ``kin.tsv`` columns written without exponent; the rest use the stream defaults."""


class TrialWriter:
    """Files of one running trial; a context manager.

    ``folder`` is the fresh trial folder, ``kin`` the ``kin.tsv`` stream
    (columns ``KIN_COLUMNS``), ``emg`` the ``emg.tsv`` stream (``t`` plus one
    column per channel) or None, ``record`` the manifest's TrialRecord.
    Leaving the ``with`` block without :meth:`finish` aborts the trial (data
    kept): the reason is a TrialAborted's reason, ``OPERATOR_ABORT``
    for Ctrl-C, the exception otherwise.
    """

    def __init__(self, store: SessionStore, record: TrialRecord, folder: Path, *, emg_channels: Sequence[str] | None):
        self._store = store
        self.record = record
        self.folder = folder
        self.started_at = _now_iso()
        self._done = False
        self.kin = StreamWriter(folder / "kin.tsv", KIN_COLUMNS, fmt=KIN_FORMATS)
        self.emg: StreamWriter | None = None
        if emg_channels is not None:
            channels = list(emg_channels)
            try:
                if not channels or "t" in channels:
                    raise SessionStoreError(f"EMG channels must be a non-empty list of names other than 't', got {channels}")
                self.emg = StreamWriter(folder / "emg.tsv", ["t", *channels])
            except SessionStoreError:
                with contextlib.suppress(SessionStoreError):
                    self.kin.close()
                raise

    def __enter__(self) -> TrialWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        if self._done:
            return
        if exc is None:
            reason = "trial ended without finish()"
        elif isinstance(exc, TrialAborted):
            reason = exc.reason
        elif isinstance(exc, KeyboardInterrupt):
            reason = OPERATOR_ABORT
        else:
            reason = f"{type(exc).__name__}: {exc}"
        self.abort(reason)

    def finish(self, sidecar: TrialSidecar) -> TrialRecord:
        """Close the streams, write ``trial.json``, hash every file, save the manifest.

        The trial's status becomes the sidecar's (``complete`` or ``aborted``).
        The sidecar's ``samples_kin``/``samples_emg`` are set from the rows
        actually written, and ``units`` gets every stream column's unit
        (entries the sidecar already has win).
        """
        self._check_open()
        if sidecar.status == "running":
            raise SessionStoreError("finish() needs a sidecar whose status is 'complete' or 'aborted'")
        if sidecar.trial.index != self.record.index or sidecar.trial.folder_stem != self.record.folder_stem:
            raise SessionStoreError(
                f"sidecar describes trial {sidecar.trial.index} ({sidecar.trial.folder_stem}), "
                f"this is trial {self.record.index} ({self.record.folder_stem})"
            )
        for stream in self._streams():
            stream.close()
        return self._write_end(sidecar)

    def abort(self, reason: str, sidecar: TrialSidecar | None = None) -> TrialRecord:
        """End the trial as aborted with ``reason``; the data written so far is kept.

        Without a sidecar a minimal ``trial.json`` is written. A stream that
        failed is named in the recorded reason instead of hiding the abort.
        """
        self._check_open()
        problems = []
        for stream in self._streams():
            try:
                stream.close()
            except SessionStoreError as error:
                problems.append(str(error))
        end_reason = "; ".join([reason, *problems])
        if sidecar is None:
            sidecar = self._minimal_sidecar()
        data = sidecar.model_dump()
        data.update(status="aborted", end_reason=end_reason, ended_at=sidecar.ended_at or _now_iso())
        return self._write_end(TrialSidecar.model_validate(data))

    def _streams(self) -> list[StreamWriter]:
        return [self.kin] if self.emg is None else [self.kin, self.emg]

    def _check_open(self) -> None:
        if self._done:
            raise SessionStoreError(f"trial {self.record.index} has already ended ({self.record.status})")

    def _minimal_sidecar(self) -> TrialSidecar:
        protocol = self._store.protocol
        return TrialSidecar(
            trial=PlannedTrial.model_validate(self.record.model_dump(include=set(PlannedTrial.model_fields))),
            status="aborted",
            simulated=self._store.manifest.simulated,
            started_at=self.started_at,
            loop_rate_hz=protocol.rig.loop_rate_hz,
            emg_rate_hz=protocol.emg.rate_hz if (self.emg is not None and protocol.emg is not None) else None,
        )

    def _write_end(self, sidecar: TrialSidecar) -> TrialRecord:
        units = {c: KIN_UNITS[c] for c in KIN_COLUMNS}
        if self.emg is not None:
            units.update({c: EMG_UNIT for c in self.emg.columns[1:]})
        data = sidecar.model_dump()
        data.update(
            samples_kin=self.kin.rows_written,
            samples_emg=0 if self.emg is None else self.emg.rows_written,
            units={**units, **sidecar.units},
        )
        final = TrialSidecar.model_validate(data)
        try:
            atomic_write_bytes(self.folder / SIDECAR_NAME, final.model_dump_json(indent=2).encode("utf-8") + b"\n")
            files = {
                p.relative_to(self.folder).as_posix(): sha256_file(p)
                for p in sorted(self.folder.rglob("*"))
                if p.is_file()
            }
        except OSError as error:
            raise SessionStoreError(f"cannot finish trial folder {self.folder}: {error}") from error
        store = self._store
        with store.lock:
            self.record.files = files
            self.record.status = final.status
            self.record.end_reason = final.end_reason
            store.save_manifest()
            self._done = True
            store.trial_ended(self)
        store.log_event(
            "trial_finished",
            message=final.end_reason or "",
            trial_index=self.record.index,
            status=final.status,
            samples_kin=final.samples_kin,
            samples_emg=final.samples_emg,
        )
        return self.record


def _now_iso() -> str:
    return datetime.now().astimezone().isoformat(timespec="milliseconds")
