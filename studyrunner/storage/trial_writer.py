"""Files of one running trial: ``kin.tsv``, ``emg.tsv``, ``trial.json`` (DESIGN.md "Session data").

A ``TrialWriter`` owns one fresh trial folder and nothing else: it opens the
streams, and when the trial ends it closes them, writes the sidecar, hashes
every file of the folder and returns what it wrote as :class:`TrialFiles`.
It knows nothing of the session: :meth:`studyrunner.storage.store.SessionStore.begin_trial`
creates it with an ``on_end`` callback through which the store records the
trial in the manifest and the event log.
"""
from __future__ import annotations

__all__ = ["TrialWriter", "TrialFiles", "KIN_FORMATS", "abort_reason"]

import contextlib
import errno
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from data_schema.channels import EMG_TIME_COLUMNS, EMG_TIME_UNITS, EMG_UNIT, KIN_COLUMNS, KIN_UNITS
from data_schema.layout import EMG_FILE, KIN_FILE, SIDECAR_FILE, timestamp_iso
from data_schema.session import PlannedTrial, TrialSidecar

from ..errors import SessionStoreError, TrialAborted, error_chain, interrupt_behind, stop_reason
from .fileio import atomic_write_bytes, sha256_file
from .streams import StreamWriter

KIN_FORMATS: dict[str, str] = {"seq": "%.0f", "overrun": "%.0f", "rig_flags": "%.0f"}
EMG_FORMATS: dict[str, str] = {"sample_index": "%.0f", "source_time_s": "%.9f"}
"""Integer-valued ``kin.tsv`` columns written without exponent; the rest use the stream defaults."""


@dataclass(frozen=True)
class TrialFiles:
    """What a trial writer wrote when its trial ended.

    ``files`` maps each file of the folder (``/``-separated, relative to it)
    to its sha256; ``sidecar`` is the ``trial.json`` as written (its status,
    end reason, row counts and units).
    """

    folder: Path
    sidecar: TrialSidecar
    files: dict[str, str]

    @property
    def status(self) -> str:
        return self.sidecar.status

    @property
    def end_reason(self) -> str | None:
        return self.sidecar.end_reason

    @property
    def samples_kin(self) -> int:
        return self.sidecar.samples_kin

    @property
    def samples_emg(self) -> int:
        return self.sidecar.samples_emg


def abort_reason(error: BaseException | None) -> str:
    """The end reason of a trial left by ``error``, on one line: a TrialAborted's reason,
    ``OPERATOR_ABORT`` for Ctrl-C (``stopped by SIGTERM`` for a StopSignal), the exception's
    type and text otherwise, with the errno's name (``ENOSPC``) when an operating-system
    error is behind it (None: left without finishing)."""
    if error is None:
        return "trial ended without finish()"
    if isinstance(error, TrialAborted):
        return error.reason
    interrupt = interrupt_behind(error)  # an import a signal broke counts as the signal
    if interrupt is not None:
        return stop_reason(interrupt)
    text = " ".join(f"{type(error).__name__}: {error}".split())
    code = _os_errno(error)
    if code is not None and errno.errorcode.get(code, "") not in text:
        text += f" ({errno.errorcode.get(code, f'errno {code}')})"
    # a path that is not UTF-8 (its bytes as surrogates) must not keep the reason out of the JSON files
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


def _os_errno(error: BaseException) -> int | None:
    """The errno of the first OSError in ``error``'s chain of causes (None when there is none)."""
    return next((e.errno for e in error_chain(error) if isinstance(e, OSError) and e.errno), None)


class TrialWriter:
    """Files of one running trial in ``folder`` (which exists and is empty); a context manager.

    ``kin`` is the ``kin.tsv`` stream (columns ``KIN_COLUMNS``), ``emg`` the
    ``emg.tsv`` stream (``t`` plus one column per channel) or None when
    ``emg_channels`` is None. ``simulated``, ``loop_rate_hz`` and
    ``emg_rate_hz`` fill the minimal sidecar of an abort without one.
    ``on_end`` receives the :class:`TrialFiles` once ``trial.json`` is
    written; the trial counts as ended only when it returns. Leaving the
    ``with`` block without :meth:`finish` aborts the trial, data kept, with
    :func:`abort_reason` of what escaped.
    """

    def __init__(
        self,
        folder: Path,
        trial: PlannedTrial,
        *,
        emg_channels: Sequence[str] | None,
        simulated: bool,
        loop_rate_hz: float,
        emg_rate_hz: float | None = None,
        on_end: Callable[[TrialFiles], None] | None = None,
    ):
        self.folder = Path(folder)
        self.trial = trial
        self.started_at = timestamp_iso()
        self.result: TrialFiles | None = None
        """What was written, once the trial has ended."""
        self._simulated = simulated
        self._loop_rate_hz = loop_rate_hz
        self._emg_rate_hz = emg_rate_hz
        self._on_end = on_end
        self.kin = StreamWriter(self.folder / KIN_FILE, KIN_COLUMNS, fmt=KIN_FORMATS)
        self.emg: StreamWriter | None = None
        if emg_channels is not None:
            channels = list(emg_channels)
            try:
                if not channels or set(channels) & set(EMG_TIME_COLUMNS):
                    raise SessionStoreError(f"EMG channels must be a non-empty list of names other than "
                                            f"{list(EMG_TIME_COLUMNS)}, got {channels}")
                self.emg = StreamWriter(self.folder / EMG_FILE, [*EMG_TIME_COLUMNS, *channels], fmt=EMG_FORMATS)
            except SessionStoreError:
                with contextlib.suppress(SessionStoreError):
                    self.kin.close()
                raise

    def __enter__(self) -> TrialWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        if self.result is None:
            try:
                self.abort(abort_reason(exc))
            except SessionStoreError:
                if exc is None:
                    raise
                # a full disk fails the abort too: the first error goes on, saying what happened, and
                # the trial stays open for the store's close-down (SessionStore.close_down)

    def close_kin(self) -> str:
        """Close ``kin.tsv`` (flushed and fsynced) and return its sha256, before the trial ends.

        For work that must name the recording (the model file's ``source_sha256``)
        while the trial is still open; the hash is the one :meth:`finish` records.
        """
        self._check_open()
        self.kin.close()
        return sha256_file(self.kin.path)

    def finish(self, sidecar: TrialSidecar) -> TrialFiles:
        """Close the streams, write ``trial.json``, hash every file; return what was written.

        The trial's status is the sidecar's (``complete`` or ``aborted``). The
        sidecar's ``samples_kin``/``samples_emg`` are set from the rows
        actually written, and ``units`` gets every stream column's unit
        (entries the sidecar already has win).
        """
        self._check_open()
        if sidecar.status == "running":
            raise SessionStoreError("finish() needs a sidecar whose status is 'complete' or 'aborted'")
        if sidecar.trial.index != self.trial.index or sidecar.trial.folder_stem != self.trial.folder_stem:
            raise SessionStoreError(
                f"sidecar describes trial {sidecar.trial.index} ({sidecar.trial.folder_stem}), "
                f"this is trial {self.trial.index} ({self.trial.folder_stem})"
            )
        for stream in self._streams():
            stream.close()
        return self._write_end(sidecar)

    def abort(self, reason: str, sidecar: TrialSidecar | None = None) -> TrialFiles:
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
        data.update(status="aborted", end_reason=end_reason, ended_at=sidecar.ended_at or timestamp_iso())
        return self._write_end(TrialSidecar.model_validate(data))

    def _streams(self) -> list[StreamWriter]:
        return [self.kin] if self.emg is None else [self.kin, self.emg]

    def _check_open(self) -> None:
        if self.result is not None:
            raise SessionStoreError(f"trial {self.trial.index} has already ended ({self.result.status})")

    def _minimal_sidecar(self) -> TrialSidecar:
        return TrialSidecar(
            trial=self.trial,
            status="aborted",
            simulated=self._simulated,
            started_at=self.started_at,
            loop_rate_hz=self._loop_rate_hz,
            emg_rate_hz=self._emg_rate_hz if self.emg is not None else None,
        )

    def _write_end(self, sidecar: TrialSidecar) -> TrialFiles:
        units = {c: KIN_UNITS[c] for c in KIN_COLUMNS}
        if self.emg is not None:
            units.update({c: EMG_TIME_UNITS.get(c, EMG_UNIT) for c in self.emg.columns[1:]})
        data = sidecar.model_dump()
        data.update(
            samples_kin=self.kin.rows_written,
            samples_emg=0 if self.emg is None else self.emg.rows_written,
            units={**units, **sidecar.units},
        )
        final = TrialSidecar.model_validate(data)
        try:
            atomic_write_bytes(self.folder / SIDECAR_FILE, final.model_dump_json(indent=2).encode("utf-8") + b"\n")
            files = {
                p.relative_to(self.folder).as_posix(): sha256_file(p)
                for p in sorted(self.folder.rglob("*"))
                if p.is_file()
            }
        except OSError as error:
            raise SessionStoreError(f"cannot finish trial folder {self.folder}: {error}") from error
        written = TrialFiles(folder=self.folder, sidecar=final, files=files)
        if self._on_end is not None:
            self._on_end(written)
        self.result = written
        return written
