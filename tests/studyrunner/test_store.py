"""Session store (studyrunner.storage.store): layout, atomic manifest, trials, resume.

Hashes are recomputed here with hashlib; crashes are real SIGKILLs of a child
process where the scenario needs one (a crash between temp write and rename,
a crash in the middle of a trial).
"""
from __future__ import annotations

import hashlib
import json
import os
import textwrap
from datetime import datetime, timedelta, timezone
from pathlib import Path

import pandas as pd
import pytest
import yaml

from data_schema.channels import KIN_COLUMNS
from data_schema.protocol import Protocol
from data_schema.session import PlannedTrial, SessionManifest, TrialSidecar
from studyrunner.errors import SessionExistsError, SessionStoreError, TrialAborted
from studyrunner.storage.store import EVENT_COLUMNS, SessionStore

PROTOCOL_YAML = b"""\
# test protocol; comments and spacing must survive byte for byte
study_id: storetest
version: "1.0"
emg:   {channels: [FCU, ECR], rate_hz: 1037}
blocks:
  - {kind: rest, id: rest1, duration_s: 2}
  - kind: target_reaching
    id: reach
    targets_deg: [-10, 0, 10]
    conditions: [none]
"""
NOW = datetime(2026, 12, 12, 11, 0, 0, tzinfo=timezone(timedelta(hours=1)))


def _protocol() -> Protocol:
    return Protocol.model_validate(yaml.safe_load(PROTOCOL_YAML))


def _plan() -> list[PlannedTrial]:
    return [
        PlannedTrial(index=1, block_id="rest1", kind="rest", planned_duration_s=2.0),
        PlannedTrial(index=2, block_id="reach", kind="target_reaching", condition="none", repetition=1, planned_duration_s=5.0),
        PlannedTrial(index=3, block_id="reach", kind="target_reaching", condition="none", repetition=2, planned_duration_s=5.0, parameter_value=8.0, parameter_unit="dps"),
    ]


def _create(data_dir: Path, **overrides) -> SessionStore:
    kwargs = dict(
        protocol_bytes=PROTOCOL_YAML,
        protocol=_protocol(),
        plan=_plan(),
        participant_id="P01",
        seed=1234,
        simulated=True,
        enrolment=3,
        now=NOW,
        software_version="0.1.0",
        git_revision="abc123",
    )
    kwargs.update(overrides)
    return SessionStore.create(data_dir, **kwargs)


def _sidecar(record, status="complete", **extra) -> TrialSidecar:
    trial = PlannedTrial.model_validate(record.model_dump(include=set(PlannedTrial.model_fields)))
    return TrialSidecar(trial=trial, status=status, simulated=True, started_at="2026-12-12T11:00:00+01:00", loop_rate_hz=100.0, **extra)


def _kin_row(k: int) -> list[float]:
    return [k / 100.0, float(k)] + [0.5] * (len(KIN_COLUMNS) - 3) + [0.0]


def _run_trial(store: SessionStore, record, n_kin=20, emg=True):
    """Run ``record`` (the manifest's own TrialRecord) to completion; returns it as the store updated it."""
    with store.begin_trial(record, emg_channels=["FCU", "ECR"] if emg else None) as writer:
        for k in range(n_kin):
            writer.kin.append(_kin_row(k))
        if writer.emg is not None:
            writer.emg.append_block([[i / 1037.0, i, i / 1037.0, 0.1, -0.1] for i in range(100)])
        writer.finish(_sidecar(record))
    return record


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _events(store_path: Path) -> pd.DataFrame:
    return pd.read_csv(store_path / "events.tsv", sep="\t", keep_default_na=False)


# --------------------------------------------------------------------- creation


def test_create_writes_the_session_layout(tmp_path):
    store = _create(tmp_path)
    expected = tmp_path / "storetest" / "sub-P01" / "ses-20261212T110000sim"
    assert store.path == expected
    assert (expected / "protocol.yaml").read_bytes() == PROTOCOL_YAML
    assert (expected / "models").is_dir() and (expected / "trials").is_dir()
    assert store.models_dir == expected / "models"
    manifest = SessionManifest.model_validate_json((expected / "session.json").read_bytes())
    assert manifest == store.manifest
    assert manifest.protocol_sha256 == hashlib.sha256(PROTOCOL_YAML).hexdigest()
    assert manifest.session_id == "ses-20261212T110000sim" and manifest.simulated
    assert manifest.status == "planned" and manifest.resumes == 0
    assert manifest.created_at == "2026-12-12T11:00:00+01:00"
    assert (manifest.participant_id, manifest.seed, manifest.enrolment) == ("P01", 1234, 3)
    assert manifest.emg["channels"] == ["FCU", "ECR"] and manifest.rig["loop_rate_hz"] == 100.0
    assert [t.index for t in manifest.trials] == [1, 2, 3]
    assert [t.status for t in manifest.trials] == ["planned"] * 3
    assert manifest.trials[2].folder_stem == "003_reach_none_8dps"
    events = _events(expected)
    assert tuple(events.columns) == EVENT_COLUMNS
    assert events["event"].tolist() == ["session_created"]
    assert json.loads(events["fields_json"][0])["protocol_sha256"] == manifest.protocol_sha256


def test_real_session_folder_has_no_sim_suffix(tmp_path):
    store = _create(tmp_path, simulated=False)
    assert store.path.name == "ses-20261212T110000"
    assert store.manifest.simulated is False


def test_refuses_to_overwrite_an_existing_session(tmp_path):
    store = _create(tmp_path)
    before = {p.name: p.read_bytes() for p in store.path.iterdir() if p.is_file()}
    with pytest.raises(SessionExistsError, match="refusing to overwrite"):
        _create(tmp_path, seed=99)
    after = {p.name: p.read_bytes() for p in store.path.iterdir() if p.is_file()}
    assert after == before


@pytest.mark.parametrize("participant_id", ["", "a/b", "../P01", "P 01", "P01\n", "Pé", "P.01"])
def test_invalid_participant_ids_are_refused(tmp_path, participant_id):
    with pytest.raises(SessionStoreError, match="participant id"):
        _create(tmp_path, participant_id=participant_id)
    assert not (tmp_path / "storetest").exists()


def test_plan_with_repeated_trials_is_refused(tmp_path):
    plan = _plan()
    plan[2] = plan[1].model_copy()
    with pytest.raises(SessionStoreError, match="repeats"):
        _create(tmp_path, plan=plan)
    assert not (tmp_path / "storetest").exists()


# --------------------------------------------------------------------- open


def test_open_reads_back_manifest_and_protocol(tmp_path):
    store = _create(tmp_path)
    reopened = SessionStore.open(store.path)
    assert reopened.manifest == store.manifest
    assert reopened.protocol == _protocol()


def test_open_refuses_an_altered_protocol(tmp_path):
    store = _create(tmp_path)
    (store.path / "protocol.yaml").write_bytes(PROTOCOL_YAML.replace(b"duration_s: 2", b"duration_s: 3"))
    with pytest.raises(SessionStoreError, match="altered"):
        SessionStore.open(store.path)


def test_open_refuses_an_invalid_protocol_even_with_matching_hash(tmp_path):
    store = _create(tmp_path)
    broken = b"study_id: storetest\nblocks: [\n"
    (store.path / "protocol.yaml").write_bytes(broken)
    manifest = json.loads((store.path / "session.json").read_text())
    manifest["protocol_sha256"] = hashlib.sha256(broken).hexdigest()
    (store.path / "session.json").write_text(json.dumps(manifest))
    with pytest.raises(SessionStoreError, match="not a valid protocol"):
        SessionStore.open(store.path)


def test_open_refuses_corrupt_or_missing_manifest(tmp_path):
    store = _create(tmp_path)
    manifest_path = store.path / "session.json"
    good = manifest_path.read_bytes()
    manifest_path.write_bytes(good[: len(good) // 2])
    with pytest.raises(SessionStoreError, match="corrupt"):
        SessionStore.open(store.path)
    manifest_path.unlink()
    with pytest.raises(SessionStoreError, match="cannot open"):
        SessionStore.open(store.path)


def test_open_refuses_a_renamed_folder(tmp_path):
    store = _create(tmp_path)
    renamed = store.path.with_name("ses-20261212T110000")  # would hide that it is simulated
    store.path.rename(renamed)
    with pytest.raises(SessionStoreError, match="renamed"):
        SessionStore.open(renamed)


# --------------------------------------------------------------------- atomic manifest


def test_failed_rename_leaves_old_manifest_intact(tmp_path, monkeypatch):
    store = _create(tmp_path)
    manifest_path = store.path / "session.json"
    before = manifest_path.read_bytes()

    def failing_replace(src, dst):
        raise OSError("simulated crash between write and rename")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(SessionStoreError, match="simulated crash"):
        store.update(mvc_mv={"FCU": 0.8})
    monkeypatch.undo()
    assert manifest_path.read_bytes() == before
    SessionManifest.model_validate_json(before)
    assert sorted(p.name for p in store.path.iterdir()) == ["events.tsv", "models", "protocol.yaml", "session.json", "trials"]
    assert store.manifest.mvc_mv is None  # memory still matches the disk


_KILL_BEFORE_RENAME = textwrap.dedent(
    """
    import os, sys, time
    from studyrunner.storage.store import SessionStore
    store = SessionStore.open(sys.argv[1])
    def stalled_replace(src, dst):
        print("written", src, flush=True)
        time.sleep(60)
    os.replace = stalled_replace
    store.update(mvc_mv={"FCU": 0.8, "ECR": 0.6})
    """
)


def test_sigkill_between_write_and_rename_leaves_old_manifest_valid(tmp_path, children):
    store = _create(tmp_path)
    manifest_path = store.path / "session.json"
    before = manifest_path.read_bytes()
    child = children.spawn(_KILL_BEFORE_RENAME, store.path)
    word, temp_name = child.stdout.readline().split()
    assert word == "written"
    children.sigkill(child)
    temp = Path(temp_name)
    assert temp.exists() and temp.name != "session.json"
    assert json.loads(temp.read_bytes())["mvc_mv"] == {"FCU": 0.8, "ECR": 0.6}  # fully written, not renamed
    assert manifest_path.read_bytes() == before
    assert SessionStore.open(store.path).manifest.mvc_mv is None


def test_update_validates_and_persists(tmp_path):
    store = _create(tmp_path)
    store.update(mvc_mv={"FCU": 0.8}, user_pressure_range_kpa={"flex": 80.0, "ext": 60.0})
    on_disk = SessionStore.open(store.path).manifest
    assert on_disk.mvc_mv == {"FCU": 0.8}
    assert on_disk.user_pressure_range_kpa == {"flex": 80.0, "ext": 60.0}
    before = (store.path / "session.json").read_bytes()
    with pytest.raises(SessionStoreError, match="no field"):
        store.update(mvc=1)
    with pytest.raises(SessionStoreError, match="kept by the session store"):
        store.update(simulated=False)
    with pytest.raises(SessionStoreError, match="invalid manifest update"):
        store.update(models_file="models.json", mvc_mv="strong")
    assert store.manifest.models_file is None  # the valid half of a failed update is undone
    assert (store.path / "session.json").read_bytes() == before


# --------------------------------------------------------------------- trials


def test_finished_trial_records_sha256_of_every_file(tmp_path):
    store = _create(tmp_path)
    record = store.next_pending()
    result = _run_trial(store, record, n_kin=25)
    folder = store.path / "trials" / "001_rest1"
    assert result.folder == "trials/001_rest1" and result.status == "complete"
    assert set(result.files) == {"kin.tsv", "emg.tsv", "trial.json"}
    for name, digest in result.files.items():
        assert digest == _sha(folder / name)
    on_disk = SessionStore.open(store.path).manifest.trials[0]
    assert on_disk.files == result.files and on_disk.status == "complete"
    sidecar = TrialSidecar.model_validate_json((folder / "trial.json").read_bytes())
    assert sidecar.status == "complete"
    assert (sidecar.samples_kin, sidecar.samples_emg) == (25, 100)
    assert sidecar.units["theta_deg"] == "deg" and sidecar.units["FCU"] == "mV"
    kin = pd.read_csv(folder / "kin.tsv", sep="\t")
    assert list(kin.columns) == list(KIN_COLUMNS) and len(kin) == 25
    assert kin["seq"].tolist() == list(range(25))
    emg = pd.read_csv(folder / "emg.tsv", sep="\t")
    assert list(emg.columns) == ["t", "sample_index", "source_time_s", "FCU", "ECR"] and len(emg) == 100
    assert store.next_pending().index == 2
    assert _events(store.path)["event"].tolist() == ["session_created", "trial_started", "trial_finished"]


def test_leaving_without_finish_aborts_and_keeps_data(tmp_path):
    store = _create(tmp_path)
    record = store.next_pending()
    with pytest.raises(RuntimeError, match="rig fault"):
        with store.begin_trial(record, emg_channels=None) as writer:
            for k in range(10):
                writer.kin.append(_kin_row(k))
            raise RuntimeError("rig fault")
    assert record.status == "aborted" and "rig fault" in record.end_reason
    folder = store.path / "trials" / "001_rest1"
    assert len(pd.read_csv(folder / "kin.tsv", sep="\t")) == 10
    sidecar = TrialSidecar.model_validate_json((folder / "trial.json").read_bytes())
    assert sidecar.status == "aborted" and sidecar.samples_kin == 10 and sidecar.ended_at
    assert set(record.files) == {"kin.tsv", "trial.json"}
    assert record.files["kin.tsv"] == _sha(folder / "kin.tsv")


def test_trial_aborted_reason_and_explicit_abort(tmp_path):
    store = _create(tmp_path)
    first, second = store.manifest.trials[:2]
    with pytest.raises(TrialAborted):
        with store.begin_trial(first, emg_channels=None):
            raise TrialAborted("operator pressed stop")
    assert first.end_reason == "operator pressed stop"
    writer = store.begin_trial(second, emg_channels=["FCU"])
    result = writer.abort("participant discomfort", sidecar=_sidecar(second, status="complete", results={"note": 1}))
    assert result.status == "aborted" and result.end_reason == "participant discomfort"
    sidecar = TrialSidecar.model_validate_json((store.path / "trials" / "002_reach_none" / "trial.json").read_bytes())
    assert sidecar.status == "aborted" and sidecar.results == {"note": 1}
    with pytest.raises(SessionStoreError, match="already ended"):
        writer.finish(_sidecar(second))


def test_finish_checks_its_sidecar(tmp_path):
    store = _create(tmp_path)
    first, second = store.manifest.trials[:2]
    with store.begin_trial(first, emg_channels=None) as writer:
        with pytest.raises(SessionStoreError, match="describes trial 2"):
            writer.finish(_sidecar(second))
        with pytest.raises(SessionStoreError, match="'complete' or 'aborted'"):
            writer.finish(_sidecar(first, status="running"))
        with pytest.raises(SessionStoreError, match="still open"):
            store.begin_trial(second, emg_channels=None)
        writer.finish(_sidecar(first))
    assert first.status == "complete"
    with pytest.raises(SessionStoreError, match="is complete"):
        store.begin_trial(first, emg_channels=None)
    with pytest.raises(SessionStoreError, match="not in this session's plan"):
        store.begin_trial(PlannedTrial(index=9, block_id="x", kind="rest", planned_duration_s=1), emg_channels=None)


def test_each_new_attempt_gets_a_fresh_folder_and_keeps_the_old(tmp_path):
    store = _create(tmp_path)
    _run_trial(store, store.next_pending())
    record = store.next_pending()
    stem = record.folder_stem
    for attempt in range(2):
        writer = store.begin_trial(record, emg_channels=None)
        writer.kin.append(_kin_row(attempt))
        writer.kin.close()
        if attempt == 0:  # a crash after trial.json was written but before the manifest said so
            (writer.folder / "trial.json").write_text(_sidecar(record, status="running").model_dump_json())
        # the process dies here: drop the writer, reopen from disk
        store = SessionStore.open(store.path)
        record = store.prepare_resume()
        assert record.index == 2 and record.status == "aborted" and record.end_reason == "interrupted"
    writer = store.begin_trial(record, emg_channels=None)
    assert record.attempts == [f"trials/{stem}.attempt1", f"trials/{stem}.attempt2"]
    assert sorted(p.name for p in writer.folder.iterdir()) == ["kin.tsv"]
    kept = store.path / "trials" / f"{stem}.attempt1"
    assert TrialSidecar.model_validate_json((kept / "trial.json").read_bytes()).status == "aborted"
    assert pd.read_csv(kept / "kin.tsv", sep="\t")["seq"].tolist() == [0]
    assert pd.read_csv(store.path / "trials" / f"{stem}.attempt2" / "kin.tsv", sep="\t")["seq"].tolist() == [1]
    writer.finish(_sidecar(record))
    assert SessionStore.open(store.path).manifest.resumes == 2


_CRASH_IN_TRIAL = textwrap.dedent(
    """
    import sys, time
    from datetime import datetime
    from pathlib import Path
    import yaml
    from data_schema.channels import KIN_COLUMNS
    from data_schema.protocol import Protocol
    from data_schema.session import PlannedTrial, TrialSidecar
    from studyrunner.storage.store import SessionStore
    data_dir, protocol_file, plan_file = map(Path, sys.argv[1:4])
    raw = protocol_file.read_bytes()
    plan = [PlannedTrial.model_validate(p) for p in yaml.safe_load(plan_file.read_text())]
    store = SessionStore.create(data_dir, protocol_bytes=raw, protocol=Protocol.model_validate(yaml.safe_load(raw)),
                                plan=plan, participant_id="P07", seed=5, simulated=True,
                                now=datetime(2026, 12, 12, 12, 0, 0), software_version="0.1.0")
    row = lambda k: [k / 100.0, float(k)] + [1.0] * (len(KIN_COLUMNS) - 2)
    first = store.next_pending()
    with store.begin_trial(first, emg_channels=None) as w:
        for k in range(30):
            w.kin.append(row(k))
        w.finish(TrialSidecar(trial=plan[0], status="complete", simulated=True, started_at="x", loop_rate_hz=100.0))
    w = store.begin_trial(store.next_pending(), emg_channels=["FCU", "ECR"])
    for k in range(40):
        w.kin.append(row(k))
    w.emg.append_block([[i / 1037.0, i, i / 1037.0, 0.0, 0.0] for i in range(400)])
    time.sleep(0.4)
    print(store.path, flush=True)
    time.sleep(60)
    """
)


def test_resume_after_a_crash_in_the_middle_of_a_trial(tmp_path, children):
    protocol_file = tmp_path / "protocol.yaml"
    protocol_file.write_bytes(PROTOCOL_YAML)
    plan_file = tmp_path / "plan.yaml"
    plan_file.write_text(yaml.safe_dump([p.model_dump(mode="json") for p in _plan()]))
    child = children.spawn(_CRASH_IN_TRIAL, tmp_path / "data", protocol_file, plan_file)
    session_path = Path(child.stdout.readline().strip())
    children.sigkill(child)
    assert session_path.name == "ses-20261212T120000sim"
    store = SessionStore.open(session_path)
    assert [t.status for t in store.manifest.trials] == ["complete", "running", "planned"]
    completed = store.manifest.trials[0].model_copy(deep=True)
    interrupted_folder = session_path / "trials" / "002_reach_none"
    assert len(pd.read_csv(interrupted_folder / "kin.tsv", sep="\t")) == 40  # flushed before the kill
    events_before = len(_events(session_path))

    pending = store.prepare_resume()
    assert pending.index == 2 and pending.status == "aborted" and pending.end_reason == "interrupted"
    assert store.manifest.resumes == 1
    events = _events(session_path)
    assert len(events) == events_before + 1 and events["event"].iloc[-1] == "session_resumed"
    resumed = json.loads(events["fields_json"].iloc[-1])
    assert resumed["interrupted"] == [2] and resumed["next_trial"] == 2
    assert float(events["onset"].iloc[-1]) >= float(events["onset"].iloc[-2])

    writer = store.begin_trial(pending, emg_channels=["FCU", "ECR"])
    assert writer.folder == interrupted_folder
    assert sorted(p.name for p in writer.folder.iterdir()) == ["emg.tsv", "kin.tsv"]
    kept = session_path / "trials" / "002_reach_none.attempt1"
    assert pending.attempts == ["trials/002_reach_none.attempt1"]
    assert len(pd.read_csv(kept / "kin.tsv", sep="\t")) == 40 and len(pd.read_csv(kept / "emg.tsv", sep="\t")) == 400
    for k in range(5):
        writer.kin.append(_kin_row(k))
    writer.finish(_sidecar(pending))

    final = SessionStore.open(session_path).manifest
    assert [t.index for t in final.trials] == [1, 2, 3]  # order never changes
    assert [t.status for t in final.trials] == ["complete", "complete", "planned"]
    assert final.trials[0] == completed
    first_folder = session_path / "trials" / "001_rest1"
    for name, digest in final.trials[0].files.items():
        assert _sha(first_folder / name) == digest
    assert SessionStore.open(session_path).next_pending().index == 3


# --------------------------------------------------------------------- events and session end


def test_log_event_columns_and_sanitising(tmp_path):
    store = _create(tmp_path)
    store.log_event("operator_note", "tab\there\nnewline", trial_index=2, pressure_kpa=12.5, ok=True)
    events = _events(store.path)
    last = events.iloc[-1]
    assert last["event"] == "operator_note"
    assert last["message"] == "tab here newline"
    assert last["trial_index"] == "2"
    assert json.loads(last["fields_json"]) == {"pressure_kpa": 12.5, "ok": True}
    assert events.iloc[0]["trial_index"] == "n/a"
    datetime.fromisoformat(last["wall_time_iso"])
    times = events["onset"].astype(float)
    assert times.is_monotonic_increasing


def test_session_time_continues_after_reopen(tmp_path):
    store = _create(tmp_path)
    store.log_event("a")
    last = float(_events(store.path)["onset"].iloc[-1])
    reopened = SessionStore.open(store.path)
    assert reopened.session_time_s() >= last
    reopened.log_event("b")
    assert float(_events(store.path)["onset"].iloc[-1]) >= last


def test_torn_last_event_line_does_not_glue_onto_the_next(tmp_path):
    store = _create(tmp_path)
    with open(store.path / "events.tsv", "a") as fh:
        fh.write("2026-12-12T11:00:01\t1.0\tpartial")  # crash in the middle of a line
    SessionStore.open(store.path).log_event("after_crash")
    events = _events(store.path)
    assert events["event"].iloc[-1] == "after_crash"


def test_finish_session(tmp_path):
    store = _create(tmp_path)
    with pytest.raises(SessionStoreError, match="'complete' or 'aborted'"):
        store.finish_session("done")
    store.finish_session("aborted")
    assert SessionStore.open(store.path).manifest.status == "aborted"
    reopened = SessionStore.open(store.path)
    assert reopened.prepare_resume().index == 1
    assert reopened.manifest.status == "running"
    assert _events(store.path)["event"].tolist()[-2:] == ["session_finished", "session_resumed"]


# ----------------------------------------------------------------- issue 11: lock, resume, close-down
def test_open_resolves_a_relative_session_folder(tmp_path, monkeypatch):
    store = _create(tmp_path)
    monkeypatch.chdir(store.path)
    reopened = SessionStore.open(Path("."))
    assert reopened.path == store.path.resolve()
    assert reopened.manifest.session_id == store.path.name


def test_locked_open_removes_the_temps_of_killed_atomic_writes(tmp_path):
    """session.json, and (review) trial.json in trial and attempt folders, models.json and plots."""
    store = _create(tmp_path)
    record = _run_trial(store, store.manifest.trials[0])
    store.repeat_trial(record, "again")
    attempt = store.path / store.manifest.trials[0].attempts[0]
    stale = [store.path / ".session.json.4242.deadbeef.tmp", attempt / ".trial.json.4242.0badcafe.tmp",
             store.path / "models" / ".models.json.17.00c0ffee.tmp", store.path / ".protocol.yaml.9.12345678.tmp"]
    for path in stale:
        path.write_bytes(b'{"half": ')
    kept = [store.path / "notes.tmp", store.path / ".keep.tmp", attempt / ".trial.json.tmp"]  # not ours
    for path in kept:
        path.write_bytes(b"")
    SessionStore.open(store.path).close()
    assert all(p.exists() for p in stale)                   # unlocked: another process may be writing
    with SessionStore.open(store.path, lock=True):
        assert [p for p in stale if p.exists()] == []
        assert all(p.exists() for p in kept)


def test_locked_open_refuses_a_folder_that_is_not_a_session(tmp_path):
    with pytest.raises(SessionStoreError, match="has no session.json"):
        SessionStore.open(tmp_path, lock=True)
    assert list(tmp_path.iterdir()) == []                   # no lock file left behind


def test_undo_resume_before_any_trial_restores_the_manifest(tmp_path):
    store = _create(tmp_path)
    _run_trial(store, store.manifest.trials[0])
    store.finish_session("aborted")
    before = SessionStore.open(store.path).manifest
    reopened = SessionStore.open(store.path)
    reopened.prepare_resume({1: "test"})
    assert reopened.manifest.resumes == 1
    assert reopened.undo_resume("backend did not open")
    assert SessionStore.open(store.path).manifest == before
    events = pd.read_csv(store.path / "events.tsv", sep="\t")
    assert events["event"].iloc[-1] == "resume_failed"


def test_undo_resume_after_a_trial_began_keeps_the_resume(tmp_path):
    store = _create(tmp_path)
    store.finish_session("aborted")
    reopened = SessionStore.open(store.path)
    reopened.prepare_resume()
    _run_trial(reopened, reopened.manifest.trials[0])
    assert not reopened.undo_resume("stopped later")
    assert SessionStore.open(store.path).manifest.resumes == 1


def test_verify_completed_names_missing_and_changed_files(tmp_path):
    store = _create(tmp_path)
    first = _run_trial(store, store.manifest.trials[0])
    second = _run_trial(store, store.manifest.trials[1])
    assert store.verify_completed() == []
    (store.path / first.folder / "emg.tsv").unlink()
    with open(store.path / second.folder / "kin.tsv", "ab") as fh:
        fh.write(b"1\t2\n")
    found = [str(d) for d in store.verify_completed()]
    assert found == [f"trial 1 ({first.folder}): emg.tsv is missing",
                     f"trial 2 ({second.folder}): kin.tsv was changed or truncated "
                     "(its sha256 differs from session.json)"]


def test_close_down_aborts_an_open_trial_whose_sidecar_cannot_be_written(tmp_path, monkeypatch):
    import studyrunner.storage.trial_writer as trial_writer_mod

    store = _create(tmp_path, lock=True)
    record = store.manifest.trials[0]
    writer = store.begin_trial(record, emg_channels=None)
    writer.kin.append(_kin_row(0))

    def full_disk(path, data):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(trial_writer_mod, "atomic_write_bytes", full_disk)
    store.close_down("disk full")
    store.close()
    on_disk = SessionStore.open(store.path).manifest
    assert on_disk.status == "aborted"
    assert on_disk.trials[0].status == "aborted"
    assert on_disk.trials[0].end_reason.startswith("disk full; cannot finish trial folder")
    monkeypatch.undo()
    store.begin_trial(store.manifest.trials[1], emg_channels=None).abort("over")   # no trial left open


def test_a_repeat_on_a_resume_that_stops_before_it_begins_is_not_undone(tmp_path):
    """Review: undo_resume put the trial back as complete in a folder the repeat had renamed."""
    store = _create(tmp_path)
    _run_trial(store, store.manifest.trials[0])
    store.finish_session("aborted")
    reopened = SessionStore.open(store.path)
    reopened.prepare_resume()
    reopened.repeat_trial(reopened.manifest.trials[0], "slipped")
    assert not reopened.undo_resume("operator aborted")
    again = SessionStore.open(store.path)
    assert again.verify_completed() == []
    first = again.manifest.trials[0]
    assert first.status == "planned"
    assert [(store.path / a).is_dir() for a in first.attempts] == [True]


def test_a_repeat_killed_before_its_rename_leaves_a_trial_to_run_and_its_data_complete(tmp_path, monkeypatch):
    """The manifest is saved before the folder is renamed: stopped in between (here the rename
    fails as a SIGKILL would leave it), the next begin_trial keeps the folder as the attempt."""
    store = _create(tmp_path)
    record = _run_trial(store, store.manifest.trials[0])
    saved = []
    real_rename = os.rename

    def killed(src, dst):
        saved.append(SessionStore.open(store.path).manifest.trials[0].model_copy())
        raise OSError("killed")

    monkeypatch.setattr(os, "rename", killed)
    with pytest.raises(SessionStoreError, match="killed"):
        store.repeat_trial(record, "slipped")
    monkeypatch.setattr(os, "rename", real_rename)
    assert saved[0].status == "planned"                          # what a SIGKILL at the rename leaves
    assert store.manifest.trials[0].status == "complete"         # a failed rename is put back
    assert SessionStore.open(store.path).manifest.trials[0].status == "complete"
    reopened = SessionStore.open(store.path)
    reopened.manifest.trials[0] = saved[0]                       # as the SIGKILL left the manifest
    reopened.save_manifest()
    _run_trial(reopened, reopened.manifest.trials[0])
    rerun = reopened.manifest.trials[0]
    assert rerun.attempts == [rerun.folder + ".attempt1"]
    kept = TrialSidecar.model_validate_json((store.path / rerun.attempts[0] / "trial.json").read_text())
    assert kept.status == "complete"                              # the earlier attempt stays as it was
    assert reopened.verify_completed() == []


def test_a_full_disk_in_an_event_append_leaves_no_torn_line(tmp_path, monkeypatch):
    """Review: ENOSPC half way through a line left it torn, and the next event was glued onto it."""
    import errno

    store = _create(tmp_path)
    events = store.path / "events.tsv"
    before = events.read_bytes()
    real_write = os.write

    def half_then_full(fd, data):
        real_write(fd, bytes(data[: len(data) // 2]))
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "write", half_then_full)
    with pytest.raises(SessionStoreError, match="No space left"):
        store.log_event("session_stopped", "disk full", traceback=["x" * 200] * 10)
    monkeypatch.setattr(os, "write", real_write)
    assert events.read_bytes() == before
    store.log_event("session_finished", "aborted")
    frame = _events(store.path)
    assert list(frame.columns) == list(EVENT_COLUMNS)
    assert frame["event"].iloc[-1] == "session_finished"


def test_a_new_session_folder_is_fsynced_in_every_folder_it_was_added_to(tmp_path, monkeypatch):
    from studyrunner.storage import store as store_module

    synced = []
    real = store_module.fsync_dir
    monkeypatch.setattr(store_module, "fsync_dir", lambda folder: (synced.append(Path(folder)), real(folder)))
    data = tmp_path / "data"
    made = _create(data)
    for folder in (made.path.parent, made.path.parent.parent, data, tmp_path):
        assert folder in synced, folder
