"""Resume verifies (issue 11 item 4): every complete trial's files and the models file are checked
against session.json's sha256 before the session goes on; damage is run again with the
operator's yes (``--yes``), its folder kept as an attempt, or the resume is refused with one
line naming the trial and the file, the manifest untouched."""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest
import yaml

from data_schema.session import SessionManifest, TrialSidecar
from studyrunner.cli.main import main
from studyrunner.session import RunOptions, start_session

PRESSURE = {"id": "range", "kind": "pressure_range", "ceiling_kpa": 150, "ramp_rate_kpa_s": 25}
RESTS = [{"id": "restA", "kind": "rest", "duration_s": 2}, {"id": "restB", "kind": "rest", "duration_s": 2}]
CALIBRATION = {"id": "cal", "kind": "calibration", "loop_period_s": 8, "chirp_duration_s": 30}
TRACKING = {"id": "track", "kind": "assisted_tracking", "amplitude_deg": 15,
            "speeds": [{"speed_dps": 40, "duration_s": 3}], "conditions": ["none", "dynamic"],
            "trials_per_condition": 1, "condition_order": {"mode": "fixed"}}


def _complete_session(tmp_path: Path, blocks: list[dict]) -> Path:
    protocol = tmp_path / "verify.yaml"
    protocol.write_text(yaml.safe_dump({"study_id": "verify", "version": "1", "blocks": blocks}, sort_keys=False))
    outcome = start_session(protocol, "V01", RunOptions(data_dir=tmp_path / "data", dry_run=True, display=False))
    assert outcome.status == "complete", outcome.reason
    return outcome.path


def _manifest(session: Path) -> SessionManifest:
    return SessionManifest.model_validate_json((session / "session.json").read_text())


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _all_files_intact(session: Path) -> bool:
    manifest = _manifest(session)
    return all(_sha(session / rec.folder / name) == digest
               for rec in manifest.trials for name, digest in rec.files.items())


def _remove_trials(session: Path) -> None:
    shutil.rmtree(session / "trials")


def _delete_kin(session: Path) -> None:
    (session / "trials" / "002_restA" / "kin.tsv").unlink()


def _truncate_kin(session: Path) -> None:
    path = session / "trials" / "002_restA" / "kin.tsv"
    path.write_bytes(path.read_bytes()[:-100])


def _change_sidecar(session: Path) -> None:
    path = session / "trials" / "002_restA" / "trial.json"
    path.write_bytes(path.read_bytes().replace(b'"complete"', b'"complete" ', 1))


DAMAGE = {
    "trials folder removed": (_remove_trials, "trial 1 (trials/001_range): is missing (the whole folder)"),
    "kin.tsv deleted": (_delete_kin, "trial 2 (trials/002_restA): kin.tsv is missing"),
    "kin.tsv truncated": (_truncate_kin, "trial 2 (trials/002_restA): kin.tsv was changed or truncated"),
    "trial.json changed": (_change_sidecar, "trial 2 (trials/002_restA): trial.json was changed or truncated"),
}


@pytest.fixture(scope="module")
def rest_session(tmp_path_factory) -> Path:
    return _complete_session(tmp_path_factory.mktemp("verify"), [PRESSURE, *RESTS])


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_damaged_trial_refused_without_yes(rest_session, tmp_path, capsys, case):
    session = tmp_path / rest_session.name
    shutil.copytree(rest_session, session)
    damage, line = DAMAGE[case]
    damage(session)
    before = (session / "session.json").read_bytes()
    assert main(["resume", str(session), "--no-display"]) == 2
    errors = [x for x in capsys.readouterr().err.splitlines() if "error:" in x]
    assert len(errors) == 1
    assert line in errors[0]
    assert (session / "session.json").read_bytes() == before      # refused: nothing changed


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_damaged_trial_runs_again_with_yes(rest_session, tmp_path, case):
    session = tmp_path / rest_session.name
    shutil.copytree(rest_session, session)
    damage, _ = DAMAGE[case]
    damage(session)
    assert main(["resume", str(session), "--yes", "--no-display"]) == 0
    after = _manifest(session)
    assert after.status == "complete"
    assert after.resumes == 1
    assert _all_files_intact(session)
    redone = after.trials[1] if case != "trials folder removed" else after.trials[0]
    if case != "trials folder removed":
        assert redone.attempts == [redone.folder + ".attempt1"]      # the damaged folder is kept
        assert (session / redone.attempts[0]).is_dir()
        assert after.trials[0].attempts == []                      # intact trials are not run again


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
def test_damaged_models_rerun_calibration_and_the_trials_that_used_them(tmp_path, capsys):
    session = _complete_session(tmp_path, [PRESSURE, CALIBRATION, TRACKING])
    models = session / "models" / "models.json"
    models.write_bytes(models.read_bytes() + b" ")
    damaged = _sha(models)
    before = (session / "session.json").read_bytes()
    assert main(["resume", str(session), "--no-display"]) == 2
    assert "models/models.json: was changed or truncated" in capsys.readouterr().err
    assert (session / "session.json").read_bytes() == before

    assert main(["resume", str(session), "--yes", "--no-display"]) == 0
    after = _manifest(session)
    by_block = {(t.block_id, t.condition): t for t in after.trials}
    assert by_block[("cal", None)].attempts                       # identified again
    assert by_block[("track", "dynamic")].attempts                # ran on the damaged models: again
    assert by_block[("track", "none")].attempts == []             # no models: kept
    assert by_block[("range", None)].attempts == []
    assert after.models_sha256 == _sha(models)
    dynamic = TrialSidecar.model_validate_json((session / by_block[("track", "dynamic")].folder / "trial.json")
                                               .read_text())
    assert dynamic.controller["model_file_sha256"] == after.models_sha256
    assert (session / "models" / "replaced" / f"{damaged}.json").is_file()  # the damaged file, kept


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
def test_a_damaged_calibration_trial_runs_again_with_the_trials_that_used_its_models(tmp_path):
    session = _complete_session(tmp_path, [PRESSURE, CALIBRATION, TRACKING])
    before = _manifest(session)
    calibration = next(t for t in before.trials if t.kind == "calibration")
    kin = session / calibration.folder / "kin.tsv"
    kin.write_bytes(kin.read_bytes()[:-100])  # the calibration's recording, not the models file
    assert main(["resume", str(session), "--yes", "--no-display"]) == 0
    after = _manifest(session)
    by_block = {(t.block_id, t.condition): t for t in after.trials}
    assert by_block[("cal", None)].attempts
    assert by_block[("track", "dynamic")].attempts                # its models are replaced: again
    assert by_block[("track", "none")].attempts == []
    dynamic = TrialSidecar.model_validate_json((session / by_block[("track", "dynamic")].folder / "trial.json")
                                               .read_text())
    assert dynamic.controller["model_file_sha256"] == after.models_sha256
    earlier = TrialSidecar.model_validate_json((session / by_block[("track", "dynamic")].attempts[0] / "trial.json")
                                               .read_text())
    kept = session / "models" / "replaced" / f"{earlier.controller['model_file_sha256']}.json"
    assert _sha(kept) == before.models_sha256                      # the models the first attempt ran on


# ------------------------------------------------------------------ issue 11 item 11
def test_resume_dot_from_inside_the_session(rest_session, tmp_path, monkeypatch, capsys):
    session = tmp_path / rest_session.name
    shutil.copytree(rest_session, session)
    monkeypatch.chdir(session)
    assert main(["resume", ".", "--no-display"]) == 0
    assert "session complete: 3/3" in capsys.readouterr().out


def _left_by(session: Path, status: str) -> SessionManifest:
    """Make the copied session look stopped at its last trial: ``aborted``, or ``running`` as a crash leaves it."""
    manifest = _manifest(session)
    manifest.status = status
    manifest.trials[-1].status = status
    (session / "session.json").write_text(manifest.model_dump_json(indent=2))
    return manifest


@pytest.mark.parametrize("left", ["aborted", "running"])
def test_failed_resume_does_not_count_and_leaves_the_manifest(rest_session, tmp_path, monkeypatch, capsys, left):
    import studyrunner.session as session_mod
    from hardware.errors import HardwareError

    session = tmp_path / rest_session.name
    shutil.copytree(rest_session, session)
    before = _left_by(session, left)

    def no_rig(driver, **kwargs):
        raise HardwareError("the rig's serial port is gone")

    monkeypatch.setattr(session_mod, "make_rig", no_rig)
    assert main(["resume", str(session), "--no-display"]) == 3
    assert "to continue: studyrunner resume " in capsys.readouterr().err
    after = _manifest(session)
    assert after.resumes == before.resumes
    assert after.status == "aborted"
    assert after.trials[-1].status == "aborted"
    assert after.trials[-1].attempts == []
    monkeypatch.undo()
    assert main(["resume", str(session), "--no-display"]) == 0
    assert _manifest(session).resumes == before.resumes + 1


@pytest.mark.slow  # a dry run and its resume: CI runs it (-m slow)
def test_an_mvc_trial_run_again_replaces_its_attempt_in_the_sessions_mvc(tmp_path):
    """Review: the session's mvc_mv was a running maximum over every MVC attempt, so an attempt run
    again for an artefact still set the EMG normalisation of the whole session."""
    mvc = {"id": "mvc", "kind": "mvc", "duration_s": 2, "repetitions": 1, "directions": ["flexion", "extension"]}
    protocol = tmp_path / "mvc.yaml"
    protocol.write_text(yaml.safe_dump({"study_id": "mvcstudy", "version": "1", "emg": {"channels": ["FCU", "ECR"]},
                                        "blocks": [mvc]}, sort_keys=False))
    outcome = start_session(protocol, "V01", RunOptions(data_dir=tmp_path / "data", dry_run=True, display=False))
    assert outcome.status == "complete", outcome.reason
    from studyrunner.storage.store import SessionStore

    with SessionStore.open(outcome.path, lock=True) as store:
        first = store.manifest.trials[0]
        store.update(mvc_mv={**store.manifest.mvc_mv, "FCU": 99.0})  # what an artefact in trial 1 left
        store.repeat_trial(first, "cable artefact")
    assert main(["resume", str(outcome.path), "--yes", "--no-display"]) == 0
    after = _manifest(outcome.path)
    results = [TrialSidecar.model_validate_json((outcome.path / t.folder / "trial.json").read_text())
               .results["mvc_rms_mv"] for t in after.trials]
    assert after.mvc_mv == {m: max(r.get(m, 0.0) for r in results) for m in ("FCU", "ECR")}
    assert after.mvc_mv["FCU"] < 99.0
