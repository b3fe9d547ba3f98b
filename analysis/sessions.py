"""Find, load and check session folders (DESIGN.md "Session data").

A session folder is ``<data>/<study>/sub-<id>/ses-<YYYYMMDDTHHMMSS>[sim]/``
with ``session.json`` (a :class:`~data_schema.session.SessionManifest`) and
``trials/<nnn>_.../{kin.tsv, emg.tsv, trial.json}``; every name comes from
:mod:`data_schema.layout`, which the runner writes with too. Only sessions whose
manifest says ``complete`` are analysed, and of those only trials that are
``complete`` in both the manifest and their ``trial.json``. Everything left
out becomes an :class:`Exclusion` with its reason, for ``report.md``.

Streams are read lazily (:meth:`TrialData.kin`, :meth:`TrialData.emg`) and
checked as they are read: the manifest's sha256 of the file, the header,
numbers only, one complete row per sample, time increasing, and the row count
of ``trial.json``. A failing check raises :class:`~analysis.errors.StreamError`.
"""
from __future__ import annotations

__all__ = [
    "ANALYSED_KINDS",
    "METRIC_KINDS",
    "Exclusion",
    "TrialData",
    "SessionData",
    "find_session_dirs",
    "load_session",
    "load_sessions",
    "load_trial",
    "resolve_mvc",
    "cached_streams",
]

import hashlib
import io
import json
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pandas as pd
import yaml
from pydantic import ValidationError

from data_schema.channels import (
    EMG_PHYSICAL_BOUND_MV,
    EMG_TIME_COLUMNS,
    KIN_COLUMNS,
    KIN_PHYSICAL_BOUNDS,
    MUSCLES,
)
from data_schema.layout import (
    EMG_FILE,
    KIN_FILE,
    MANIFEST_FILE,
    PROTOCOL_FILE,
    SESSION_PREFIX,
    SIDECAR_FILE,
    is_simulated_session,
    trial_folder,
)
from data_schema.session import SCHEMA_VERSION, SessionManifest, TrialRecord, TrialSidecar

from .errors import (
    AnalysisError,
    MissingMVCError,
    NoSessionsError,
    SimulatedOnlyError,
    StreamError,
    UnsupportedSchemaError,
)
from .signals import emg_envelope

METRIC_KINDS: tuple[str, ...] = ("feedforward_tracking", "assisted_tracking", "target_reaching")
"""Trial kinds that give a row of the metrics table."""
ANALYSED_KINDS: tuple[str, ...] = METRIC_KINDS + ("mvc", "calibration")
"""Trial kinds whose folders are read (MVC for normalisation, calibration for its plot)."""

KIN_REQUIRED: tuple[str, ...] = ("t", "target_deg", "theta_deg", "u_kpa", "torque_nm")
_KIN_FINITE: tuple[str, ...] = ("t", "theta_deg")
_MAX_REASONS_IN_ERROR = 3
_Document = TypeVar("_Document", SessionManifest, TrialSidecar)


@dataclass(frozen=True)
class Exclusion:
    """A session or trial left out of the analysis, with the reason (for report.md)."""

    level: str
    """``session`` or ``trial``."""
    path: str
    """Folder relative to the data folder, ``/``-separated."""
    reason: str


@dataclass
class TrialData:
    """One complete trial: its manifest record, its sidecar and lazy access to its streams."""

    record: TrialRecord
    sidecar: TrialSidecar
    folder: Path
    rel: str
    _streams: dict[str, Any] | None = field(default=None, init=False, repr=False, compare=False)
    """Streams read while :func:`cached_streams` is active (None otherwise)."""

    @property
    def kind(self) -> str:
        return self.sidecar.trial.kind

    def _cached(self, name: str, read):
        if self._streams is None:
            return read()
        if name not in self._streams:
            self._streams[name] = read()
        return self._streams[name]

    def kin(self) -> pd.DataFrame:
        """``kin.tsv`` as floats, checked (see the module docstring); read once under :func:`cached_streams`."""
        return self._cached(KIN_FILE, self._read_kin)

    def _read_kin(self) -> pd.DataFrame:
        frame = _read_tsv(self.folder / KIN_FILE, self.record.files.get(KIN_FILE), KIN_REQUIRED)
        for name in _KIN_FINITE:
            _check_finite(np.isfinite(frame[name].to_numpy()), KIN_FILE, f"no finite {name}")
        for name, bound in KIN_PHYSICAL_BOUNDS.items():
            _check_bound(frame[name].to_numpy(), bound, KIN_FILE, name)
        _check_time(frame["t"].to_numpy(), KIN_FILE)
        _check_count(len(frame), self.sidecar.samples_kin, KIN_FILE, "samples_kin")
        return frame

    def has_emg(self) -> bool:
        return (self.folder / EMG_FILE).is_file()

    def emg(self) -> tuple[pd.DataFrame, float] | None:
        """``emg.tsv`` (``t``, the device's sample index and time, then one column per muscle, raw mV)
        and its rate, or None when absent; read once under :func:`cached_streams`."""
        return self._cached(EMG_FILE, self._read_emg)

    def _read_emg(self) -> tuple[pd.DataFrame, float] | None:
        path = self.folder / EMG_FILE
        if not path.is_file():
            if EMG_FILE in self.record.files:
                raise StreamError(f"{EMG_FILE} is listed in the manifest but missing")
            return None
        frame = _read_tsv(path, self.record.files.get(EMG_FILE), ("t",))
        muscles = [c for c in frame.columns if c not in EMG_TIME_COLUMNS]  # older sessions have only "t"
        unknown = [c for c in muscles if c not in MUSCLES]
        if unknown or not muscles:
            raise StreamError(f"{EMG_FILE}: columns {muscles} are not a subset of {list(MUSCLES)}")
        _check_finite(np.isfinite(frame[["t", *muscles]].to_numpy()).all(axis=1), EMG_FILE, "non-finite value")
        _check_bound(np.abs(frame[muscles].to_numpy()).max(axis=1), EMG_PHYSICAL_BOUND_MV, EMG_FILE, "an EMG sample (mV)")
        t = frame["t"].to_numpy()
        _check_time(t, EMG_FILE)
        _check_count(len(frame), self.sidecar.samples_emg, EMG_FILE, "samples_emg")
        rate = self.sidecar.emg_rate_hz
        if rate is None:
            if len(t) < 2:
                raise StreamError(f"{EMG_FILE} has no rate in {SIDECAR_FILE} and too few samples to measure one")
            rate = float(1.0 / np.median(np.diff(t)))
        return frame, float(rate)


@contextmanager
def cached_streams(trials: Iterable[TrialData]) -> Iterator[None]:
    """While active, each of ``trials`` reads (and checks) each of its streams once: the metrics, the
    quality figure and the calibration figure of a session share them. The streams are dropped on exit.
    Callers must not change the frames they get."""
    trials = list(trials)
    for trial in trials:
        trial._streams = {}
    try:
        yield
    finally:
        for trial in trials:
            trial._streams = None


def _from_manifest(name: str) -> property:
    """A read-only attribute that is the manifest's field ``name``."""
    return property(lambda self: getattr(self.manifest, name), doc=f"The manifest's ``{name}``.")


@dataclass
class SessionData:
    """One session: manifest, where it lives and its complete trials.

    ``partial`` is True for a session that stopped early (status not ``complete``), loaded only
    on request (``include_partial``): its complete trials are here, the rest in ``exclusions``.
    """

    manifest: SessionManifest
    folder: Path
    rel: str
    actuator: str
    trials: list[TrialData] = field(default_factory=list)
    exclusions: list[Exclusion] = field(default_factory=list)
    partial: bool = False

    study_id = _from_manifest("study_id")
    participant_id = _from_manifest("participant_id")
    session_id = _from_manifest("session_id")
    simulated = _from_manifest("simulated")

    def trials_of(self, *kinds: str) -> list[TrialData]:
        return [t for t in self.trials if t.kind in kinds]


def find_session_dirs(data_dir: Path) -> list[Path]:
    """Every ``ses-*`` folder at or below ``data_dir``, sorted by path."""
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise NoSessionsError(f"data folder {data_dir} does not exist or is not a folder")
    found = [data_dir] if data_dir.name.startswith(SESSION_PREFIX) else []
    found += [p for p in data_dir.rglob(f"{SESSION_PREFIX}*") if p.is_dir()]
    return sorted(set(found))


def load_session(folder: Path, data_dir: Path, *, include_partial: bool = False) -> SessionData:
    """Load one session folder; raises :class:`StreamError` (or a subclass) when it cannot be used.

    Trials that are not complete, or whose sidecar is missing or malformed,
    are recorded in ``SessionData.exclusions`` instead of raising. A session that
    stopped early (manifest status not ``complete``: aborted, or still ``running``
    after a crash) raises unless ``include_partial``; then its complete trials are
    loaded and the session is marked ``partial`` (and listed in its exclusions).
    """
    rel = _rel(folder, data_dir)
    manifest = _read_document(folder / MANIFEST_FILE, SessionManifest, "manifest")
    partial = manifest.status != "complete"
    if partial:
        done = sum(1 for t in manifest.trials if t.status == "complete")
        counts = f"{done} of {len(manifest.trials)} trials complete"
        if not include_partial:
            raise StreamError(f"session status is '{manifest.status}', not complete ({counts}; "
                              "--include-partial analyses its complete trials)")
    named_sim = is_simulated_session(folder.name)
    if named_sim != manifest.simulated:
        raise StreamError(
            f"folder name {'ends' if named_sim else 'does not end'} in 'sim' but {MANIFEST_FILE} says "
            f"simulated={manifest.simulated}"
        )
    session = SessionData(manifest=manifest, folder=folder, rel=rel, actuator=_actuator(manifest, folder),
                          partial=partial)
    if partial:
        session.exclusions.append(Exclusion(
            "session", rel, f"partial: session status '{manifest.status}' ({counts}); only its complete trials "
            "are analysed (--include-partial)"))
    for record in manifest.trials:
        for attempt in record.attempts:
            session.exclusions.append(Exclusion("trial", f"{rel}/{attempt}", "earlier attempt (trial re-run)"))
        if record.kind not in ANALYSED_KINDS:
            continue
        trial_rel = f"{rel}/{_trial_folder(record)}"
        if record.status != "complete":
            reason = f"trial status '{record.status}'"
            if record.end_reason:
                reason += f": {record.end_reason}"
            session.exclusions.append(Exclusion("trial", trial_rel, reason))
            continue
        try:
            session.trials.append(load_trial(record, folder, trial_rel, manifest.simulated))
        except StreamError as error:
            session.exclusions.append(Exclusion("trial", trial_rel, str(error)))
    return session


def load_sessions(data_dir: Path, *, include_simulated: bool = False,
                  include_partial: bool = False) -> tuple[list[SessionData], list[Exclusion]]:
    """All usable sessions under ``data_dir`` and everything excluded (sessions and trials).

    ``include_partial``: also sessions that stopped early, their complete trials only
    (:func:`load_session`); excluded by default, and listed either way.

    Raises :class:`NoSessionsError` when nothing can be analysed (the message
    gives the first reasons) and :class:`SimulatedOnlyError` when only
    simulated sessions exist and ``include_simulated`` is false.
    """
    data_dir = Path(data_dir)
    folders = find_session_dirs(data_dir)
    if not folders:
        raise NoSessionsError(f"no session folders (ses-*) found under {data_dir}")
    sessions: list[SessionData] = []
    excluded: list[Exclusion] = []
    simulated_skipped = 0
    for folder in folders:
        rel = _rel(folder, data_dir)
        if not (folder / MANIFEST_FILE).is_file():
            excluded.append(Exclusion("session", rel, f"no {MANIFEST_FILE}"))
            continue
        try:
            session = load_session(folder, data_dir, include_partial=include_partial)
        except StreamError as error:
            excluded.append(Exclusion("session", rel, str(error)))
            continue
        if session.simulated and not include_simulated:
            simulated_skipped += 1
            excluded.append(Exclusion("session", rel, "simulated session (pass --include-simulated to analyse it)"))
            continue
        sessions.append(session)
        excluded.extend(session.exclusions)
    if not sessions:
        if simulated_skipped:
            raise SimulatedOnlyError(
                f"{data_dir} holds only simulated sessions ({simulated_skipped}); "
                "pass --include-simulated to analyse them"
            )
        reasons = [f"{e.path}: {e.reason}" for e in excluded[:_MAX_REASONS_IN_ERROR]]
        more = len(excluded) - len(reasons)
        tail = f" (and {more} more)" if more > 0 else ""
        raise NoSessionsError(f"no complete session under {data_dir}: " + "; ".join(reasons) + tail)
    return sessions, excluded


def resolve_mvc(session: SessionData) -> tuple[dict[str, float], str]:
    """Per-muscle MVC in mV and where it came from (Section V-A normalisation).

    For each muscle, in order: the manifest's ``mvc_mv``; else the largest ``mvc_rms_mv`` in the
    complete MVC trials' results; else the largest 300 ms RMS envelope peak of their ``emg.tsv``.
    Non-positive or non-finite values are dropped. The source names each place used, and says
    when the manifest's value differs from the MVC trials' own by more than 2 % (the runner kept
    the largest of every attempt, one run again for an artefact included, in sessions written
    before 2026-12-24). Raises :class:`MissingMVCError` when no muscle has one.
    """
    mvc_trials = session.trials_of("mvc")
    manifest = _positive(session.manifest.mvc_mv or {})
    from_results: dict[str, float] = {}
    for trial in mvc_trials:
        for muscle, value in _positive(trial.sidecar.results.get("mvc_rms_mv") or {}).items():
            from_results[muscle] = max(value, from_results.get(muscle, 0.0))
    from_emg = {} if set(MUSCLES) <= set(manifest) | set(from_results) else _mvc_from_emg(mvc_trials)
    values: dict[str, float] = {}
    used: dict[str, list[str]] = {}
    for muscle in MUSCLES:
        for source, found in ((f"{MANIFEST_FILE} mvc_mv", manifest), ("MVC trial results", from_results),
                              (f"MVC trial {EMG_FILE} (envelope peak)", from_emg)):
            if muscle in found:
                values[muscle] = found[muscle]
                used.setdefault(source, []).append(muscle)
                break
    if not values:
        raise MissingMVCError(
            f"{session.rel}: no MVC ({MANIFEST_FILE} has no mvc_mv and no MVC trial gives one); "
            "EMG activation is left empty"
        )
    parts = [name if len(used) == 1 else f"{name} for {', '.join(muscles)}" for name, muscles in used.items()]
    differ = [f"{m} {manifest[m]:.3g} against {from_results[m]:.3g} mV" for m in MUSCLES
              if m in manifest and m in from_results
              and abs(manifest[m] - from_results[m]) > 0.02 * from_results[m]]
    if differ:
        parts.append(f"differs from the MVC trials' own ({'; '.join(differ)})")
    return values, "; ".join(parts)


def _mvc_from_emg(mvc_trials: list[TrialData]) -> dict[str, float]:
    """Each muscle's largest 300 ms RMS envelope peak over the MVC trials' ``emg.tsv``."""
    from_emg: dict[str, float] = {}
    for trial in mvc_trials:
        try:
            loaded = trial.emg()
            if loaded is None:
                continue
            frame, rate = loaded
            muscles = [c for c in frame.columns if c not in EMG_TIME_COLUMNS]  # older sessions have only "t"
            env = emg_envelope(frame[muscles].to_numpy(), rate)
        except AnalysisError:
            continue
        for i, muscle in enumerate(muscles):
            from_emg[muscle] = max(float(np.max(env[:, i])), from_emg.get(muscle, 0.0))
    return _positive(from_emg)


def _trial_folder(record: TrialRecord) -> str:
    """The trial's folder relative to the session folder (the manifest's, else the planned one)."""
    return record.folder or trial_folder(record.folder_stem)


def load_trial(record: TrialRecord, session_folder: Path, rel: str, simulated: bool) -> TrialData:
    """One complete trial's streams and sidecar, checked against the manifest's sha256 (``rel``: its
    folder relative to the data folder, for messages); raises StreamError when it cannot be used."""
    folder = session_folder / _trial_folder(record)
    if not folder.is_dir():
        raise StreamError("trial folder is missing")
    sidecar = _read_document(folder / SIDECAR_FILE, TrialSidecar, "sidecar", record.files.get(SIDECAR_FILE))
    if sidecar.status != "complete":
        reason = f"{SIDECAR_FILE} status '{sidecar.status}'"
        raise StreamError(reason + (f": {sidecar.end_reason}" if sidecar.end_reason else ""))
    if sidecar.trial.index != record.index or sidecar.trial.kind != record.kind:
        raise StreamError(
            f"{SIDECAR_FILE} describes trial {sidecar.trial.index} ({sidecar.trial.kind}), "
            f"the manifest trial {record.index} ({record.kind})"
        )
    if sidecar.simulated != simulated:
        raise StreamError(f"{SIDECAR_FILE} says simulated={sidecar.simulated}, {MANIFEST_FILE} the opposite")
    if not (folder / KIN_FILE).is_file():
        raise StreamError(f"{KIN_FILE} is missing")
    return TrialData(record=record, sidecar=sidecar, folder=folder, rel=rel)


def _read_bytes(path: Path, name: str, expected_sha256: str | None) -> bytes:
    try:
        data = path.read_bytes()
    except FileNotFoundError as error:
        raise StreamError(f"{name} is missing") from error
    except OSError as error:
        raise StreamError(f"{name} cannot be read: {error.strerror or error}") from error
    if expected_sha256 and hashlib.sha256(data).hexdigest() != expected_sha256.lower():
        raise StreamError(f"{name}: sha256 differs from the manifest (file changed or truncated)")
    return data


def _read_json(path: Path, name: str, expected_sha256: str | None = None) -> dict[str, Any]:
    data = _read_bytes(path, name, expected_sha256)
    try:
        raw = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise StreamError(f"{name} is not valid JSON ({error})") from error
    if not isinstance(raw, dict):
        raise StreamError(f"{name} does not hold a JSON object")
    return raw


def _read_document(path: Path, model: type[_Document], schema: str, expected_sha256: str | None = None) -> _Document:
    """A JSON document of the session (``session.json``, ``trial.json``): its bytes checked against
    ``expected_sha256``, its ``schema_version`` understood, its content valid as ``model``."""
    raw = _read_json(path, path.name, expected_sha256)
    _check_schema(raw, path.name)
    try:
        return model.model_validate(raw)
    except ValidationError as error:
        raise StreamError(f"{path.name} does not match the {schema} schema: {_first_error(error)}") from error


def _read_tsv(path: Path, expected_sha256: str | None, required: tuple[str, ...]) -> pd.DataFrame:
    name = path.name
    data = _read_bytes(path, name, expected_sha256)
    if not data.strip():
        raise StreamError(f"{name} is empty")
    if not data.endswith(b"\n"):  # the writers end every row with one: a crash cut the last row short
        last_line = data.count(b"\n") + 1
        raise StreamError(f"{name}: line {last_line}: no end of line (truncated or corrupted row)")
    _check_fields(data, name)
    try:
        frame = pd.read_csv(io.BytesIO(data), sep="\t", dtype=np.float64, engine="c")
    except (ValueError, pd.errors.ParserError) as error:
        message = str(error).strip().splitlines()[-1] if str(error).strip() else type(error).__name__
        raise StreamError(f"{name} cannot be parsed as numbers: {message}") from error
    missing = [c for c in required if c not in frame.columns]
    if missing:
        raise StreamError(f"{name}: header lacks column(s) {missing}")
    if name == KIN_FILE:
        extra = [c for c in frame.columns if c not in KIN_COLUMNS]
        if extra:
            raise StreamError(f"{KIN_FILE}: unknown column(s) {extra}")
    if frame.empty:
        raise StreamError(f"{name} has a header but no samples")
    return frame


def _check_finite(finite: np.ndarray, name: str, problem: str) -> None:
    """Raise at the first row whose ``finite`` flag (one per data row) is false."""
    if not finite.all():
        row = int(np.argmax(~finite)) + 2
        raise StreamError(f"{name}: line {row}: {problem} (truncated or corrupted row)")


def _check_fields(data: bytes, name: str) -> None:
    """Every line has the header's number of fields (a row short of one would be read with its later
    columns shifted and NaN at the end). One count over the bytes; the lines only when it differs."""
    header_tabs = data[: data.index(b"\n")].count(b"\t")
    if data.count(b"\t") == header_tabs * data.count(b"\n"):
        return
    for number, line in enumerate(data.split(b"\n")[:-1], 1):
        tabs = line.count(b"\t")
        if tabs != header_tabs:
            raise StreamError(f"{name}: line {number}: {tabs + 1} fields, the header has "
                              f"{header_tabs + 1} (truncated or corrupted row)")


def _check_bound(values: np.ndarray, bound: float, name: str, what: str) -> None:
    """Raise at the first row whose value is beyond ``+-bound`` (NaN passes: the finite checks' to judge)."""
    beyond = np.abs(values) > bound
    if beyond.any():
        row = int(np.argmax(beyond))
        raise StreamError(f"{name}: line {row + 2}: {what} is {values[row]:.6g}, beyond the physical bound of "
                          f"+-{bound:g} (a damaged file)")


def _check_time(t: np.ndarray, name: str) -> None:
    steps = np.diff(t)
    if steps.size and not np.all(steps > 0):
        row = int(np.argmax(~(steps > 0))) + 3
        raise StreamError(f"{name}: line {row}: time does not increase")


def _check_count(rows: int, expected: int, name: str, key: str) -> None:
    if expected and rows != expected:
        raise StreamError(f"{name} has {rows} samples, {SIDECAR_FILE} {key} says {expected} (truncated?)")


def _check_schema(raw: dict[str, Any], name: str) -> None:
    version = raw.get("schema_version", SCHEMA_VERSION)
    if not isinstance(version, int) or isinstance(version, bool) or not 1 <= version <= SCHEMA_VERSION:
        raise UnsupportedSchemaError(
            f"{name} has schema_version {version!r}, which this software does not understand "
            f"(it reads 1 to {SCHEMA_VERSION}); analyse it with the software version that wrote it"
        )


def _actuator(manifest: SessionManifest, folder: Path) -> str:
    actuator = manifest.rig.get("actuator")
    if isinstance(actuator, str):
        return actuator
    protocol = folder / PROTOCOL_FILE
    if protocol.is_file():
        try:
            loaded = yaml.safe_load(protocol.read_text(encoding="utf-8"))
        except (yaml.YAMLError, UnicodeDecodeError, OSError):
            loaded = None
        if isinstance(loaded, dict) and isinstance(loaded.get("rig"), dict):
            value = loaded["rig"].get("actuator")
            if isinstance(value, str):
                return value
    return "small_pouch"


def _positive(values: dict[str, Any]) -> dict[str, float]:
    out = {}
    for muscle, value in values.items():
        try:
            number = float(value)
        except (TypeError, ValueError):
            continue
        if np.isfinite(number) and number > 0:
            out[str(muscle)] = number
    return out


def _first_error(error: ValidationError) -> str:
    first = error.errors()[0]
    loc = ".".join(str(p) for p in first.get("loc", ())) or "<root>"
    return f"{loc}: {first.get('msg', 'invalid')}"


def _rel(folder: Path, data_dir: Path) -> str:
    try:
        rel = folder.resolve().relative_to(data_dir.resolve())
    except ValueError:
        return folder.as_posix()
    text = rel.as_posix()
    return text if text != "." else folder.name
