"""BIDS export (analysis/bids, issue 14): round trip through independent readers, names, refusals.

The exported BDF is read back with MNE (``mne.io.read_raw_bdf``), the motion and events
files with pandas, and compared with the session's own ``emg.tsv``, ``kin.tsv`` and
``events.tsv``; the dataset is checked by the official validator (``bids-validator-deno``).
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import mne
import numpy as np
import pandas as pd
import pytest

from analysis.bids import EMG_RESOLUTION_MV, export_bids
from analysis.bids.emg import physical_range_mv
from analysis.errors import AnalysisError, BidsExportError
from studyrunner.demo import run_demo_sessions
from studyrunner.observer import RunObserver
from studyrunner.session import RunOptions, start_session

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "studyrunner"))
from demo_sessions import demo_protocol  # noqa: E402

VALIDATOR = shutil.which("bids-validator-deno")
needs_validator = pytest.mark.skipif(VALIDATOR is None, reason="bids-validator-deno is not installed")
MUSCLES = ["FCU", "FCR", "ECU", "ECR"]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A short dry-run session (instruction, rest, pressure range, MVCs, tracking, reaching) and its export."""
    root = tmp_path_factory.mktemp("bids")
    protocol = demo_protocol(root, {}, short=True, name="short")
    outcome = start_session(protocol, "P01", RunOptions(data_dir=root / "data", dry_run=True, display=False))
    assert outcome.status == "complete"
    lines: list[str] = []
    result = export_bids(root / "data", root / "bids", include_simulated=True, progress=lines.append)
    return outcome.path, root / "bids", result, lines


def _runs(bids: Path, pattern: str) -> list[Path]:
    return sorted(bids.glob(f"sub-P01/ses-*/{pattern}"))


def _scan(bids: Path, data_file: Path) -> pd.Series:
    scans = pd.read_csv(next(bids.glob("sub-P01/ses-*/*_scans.tsv")), sep="\t")
    rel = data_file.relative_to(data_file.parents[1]).as_posix()
    return scans.set_index("filename").loc[rel]


def test_every_trial_with_samples_is_one_motion_run_and_every_emg_trial_one_bdf(exported):
    session, bids, result, _ = exported
    manifest = json.loads((session / "session.json").read_text())
    recorded = [t for t in manifest["trials"] if t["status"] == "complete"]
    assert len(_runs(bids, "motion/*_motion.tsv")) == result.runs == len(recorded)
    assert len(_runs(bids, "emg/*_emg.bdf")) == len(recorded)  # the short demo records EMG in every trial
    names = {p.name for p in _runs(bids, "emg/*_emg.bdf")}
    assert f"sub-P01_{session.name}_task-mvc_acq-flexion_run-1_emg.bdf" in names


def test_bdf_values_read_by_mne_match_emg_tsv_within_half_a_step(exported):
    session, bids, _, _ = exported
    for bdf in _runs(bids, "emg/*_emg.bdf"):
        source = session / _scan(bids, bdf)["source_folder"].split("/", 3)[3] / "emg.tsv"
        emg = pd.read_csv(source, sep="\t")
        raw = mne.io.read_raw_bdf(bdf, preload=True, verbose="error")
        assert raw.ch_names == MUSCLES
        assert raw.info["sfreq"] == 1037.0
        data_mv = raw.get_data() * 1e3  # MNE reads mV channels as volts
        n = len(emg)
        assert data_mv.shape[1] >= n and data_mv.shape[1] - n < 1037  # zeros fill the last 1 s record
        np.testing.assert_allclose(data_mv[:, :n], emg[MUSCLES].to_numpy().T, rtol=0,
                                   atol=EMG_RESOLUTION_MV / 2 + 1e-12)
        assert not np.any(data_mv[:, n:])


def test_motion_tsv_read_with_its_channels_is_kin_tsv(exported):
    session, bids, _, _ = exported
    for motion in _runs(bids, "motion/*_motion.tsv"):
        channels = pd.read_csv(str(motion).replace("_motion.tsv", "_channels.tsv"), sep="\t")
        values = pd.read_csv(motion, sep="\t", header=None, names=list(channels["name"]), na_values=["n/a"])
        kin = pd.read_csv(session / _scan(bids, motion)["source_folder"].split("/", 3)[3] / "kin.tsv", sep="\t")
        assert list(channels["name"]) == list(kin.columns)
        pd.testing.assert_frame_equal(values, kin, check_dtype=False)


def test_motion_channels_have_the_bids_types_and_units(exported):
    _, bids, _, _ = exported
    channels = pd.read_csv(str(_runs(bids, "motion/*_motion.tsv")[0]).replace("_motion.tsv", "_channels.tsv"),
                           sep="\t", keep_default_na=False).set_index("name")
    assert tuple(channels.loc["theta_deg", ["type", "units", "tracked_point"]]) == ("JNTANG", "deg", "wrist")
    assert tuple(channels.loc["t", ["type", "units"]]) == ("LATENCY", "s")
    assert tuple(channels.loc["torque_nm", ["type", "units"]]) == ("MISC", "N.m")
    assert tuple(channels.loc["u_kpa", ["type", "units"]]) == ("MISC", "kPa")


def test_events_are_the_sessions_own_shifted_to_each_files_first_sample(exported):
    session, bids, _, _ = exported
    log = pd.read_csv(session / "events.tsv", sep="\t", na_values=["n/a"])
    for bdf in _runs(bids, "emg/*_emg.bdf"):
        folder = session / _scan(bids, bdf)["source_folder"].split("/", 3)[3]
        sidecar = json.loads((folder / "trial.json").read_text())
        t0_emg_s = pd.read_csv(folder / "emg.tsv", sep="\t", nrows=1)["t"].iloc[0]
        events = pd.read_csv(str(bdf).replace("_emg.bdf", "_events.tsv"), sep="\t", na_values=["n/a"])
        index = sidecar["trial"]["index"]
        logged = log[(log["trial_index"] == index) & ~log["event"].isin(["trial_started", "trial_finished"])]
        mine = events[~events["trial_type"].isin(["trial", "target", "bdf_padding"])]
        assert list(mine["trial_type"]) == list(logged["event"])
        np.testing.assert_allclose(mine["onset"], logged["onset"] - sidecar["t0_session_s"] - t0_emg_s, atol=1e-6)
        trial = events[events["trial_type"] == "trial"].iloc[0]
        assert trial["onset"] == pytest.approx(-t0_emg_s, abs=1e-6)
        assert trial["duration"] == pytest.approx(sidecar["duration_s"])


def test_reaching_events_mark_each_new_target_at_its_first_tick(exported):
    session, bids, _, _ = exported
    motion = _runs(bids, "motion/*task-reaching*_motion.tsv")[0]
    kin = pd.read_csv(session / _scan(bids, motion)["source_folder"].split("/", 3)[3] / "kin.tsv", sep="\t")
    events = pd.read_csv(str(motion).replace("_motion.tsv", "_events.tsv"), sep="\t", na_values=["n/a"])
    targets = events[events["trial_type"] == "target"]
    first = kin.loc[kin["target_deg"].notna()].iloc[0]
    assert targets["onset"].iloc[0] == pytest.approx(first["t"], abs=1e-6)
    assert targets["value"].iloc[0] == first["target_deg"]


def test_dataset_files_name_the_software_and_mark_the_simulated_participant(exported):
    _, bids, _, lines = exported
    description = json.loads((bids / "dataset_description.json").read_text())
    assert description["GeneratedBy"][0]["Name"] == "exosuit-studyrunner"
    assert description["BIDSVersion"].startswith("1.11")
    participants = pd.read_csv(bids / "participants.tsv", sep="\t")
    assert list(participants.columns) == ["participant_id", "age", "sex", "handedness", "forearm_length_cm",
                                          "notes", "simulated"]
    assert participants["simulated"].tolist() == [True]
    assert "SIMULATED DATA" in (bids / "README").read_text()
    assert (next(bids.glob("sourcedata/sub-P01/ses-*")) / "session.json").is_file()
    assert lines[0].startswith("exporting 1 session(s)")


def test_emg_sidecar_has_the_fields_bids_requires(exported):
    _, bids, _, _ = exported
    sidecar = json.loads(_runs(bids, "emg/*_emg.json")[0].read_text())
    for key in ("EMGPlacementScheme", "EMGReference", "SamplingFrequency", "PowerLineFrequency", "RecordingType",
                "SoftwareFilters", "TaskName"):
        assert key in sidecar
    assert sidecar["EMGPlacementScheme"] == "Other" and sidecar["EMGPlacementSchemeDescription"]
    channels = pd.read_csv(str(_runs(bids, "emg/*_emg.json")[0]).replace("_emg.json", "_channels.tsv"), sep="\t")
    assert channels["target_muscle"].tolist()[0] == "flexor carpi ulnaris"


def test_simulated_sessions_are_refused_unless_asked(exported, tmp_path):
    session, _, _, _ = exported
    with pytest.raises(BidsExportError, match="only simulated sessions .* pass --include-simulated"):
        export_bids(session.parents[2], tmp_path / "out")


def test_a_folder_that_is_not_empty_is_refused_and_an_earlier_export_replaced_only_when_asked(exported, tmp_path):
    session, bids, _, _ = exported
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(BidsExportError, match="not empty"):
        export_bids(session.parents[2], tmp_path / "other", include_simulated=True)
    with pytest.raises(BidsExportError, match="something other than an export"):
        export_bids(session.parents[2], tmp_path / "other", include_simulated=True, overwrite=True)
    copy = tmp_path / "copy"
    shutil.copytree(bids, copy)
    (copy / "stale.txt").write_text("x")
    export_bids(session.parents[2], copy, include_simulated=True, overwrite=True, workers=1)
    assert not (copy / "stale.txt").exists()


def test_a_failed_export_leaves_nothing_and_an_earlier_export_as_it_was(exported, tmp_path, monkeypatch):
    import analysis.bids.export as export_module

    session, bids, _, _ = exported
    calls = {"n": 0}
    write = export_module.write_dataset_files

    def failing(*args, **kwargs):  # the last step: every session's files are written by then
        calls["n"] += 1
        raise BidsExportError("the dataset files failed")

    monkeypatch.setattr(export_module, "write_dataset_files", failing)
    with pytest.raises(BidsExportError, match="the dataset files failed"):
        export_bids(session.parents[2], tmp_path / "new", include_simulated=True, workers=1)
    assert calls["n"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no folder, no staging left beside it
    copy = tmp_path / "copy"
    shutil.copytree(bids, copy)
    before = sorted(str(p.relative_to(copy)) for p in copy.rglob("*"))
    with pytest.raises(BidsExportError, match="the dataset files failed"):
        export_bids(session.parents[2], copy, include_simulated=True, overwrite=True, workers=1)
    assert sorted(str(p.relative_to(copy)) for p in copy.rglob("*")) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy"]
    monkeypatch.setattr(export_module, "write_dataset_files", write)
    export_bids(session.parents[2], copy, include_simulated=True, overwrite=True, workers=1)  # it is still ours


def test_an_export_into_the_working_folder_keeps_that_folder_and_a_killed_exports_leftover_is_cleared(
        exported, tmp_path, monkeypatch):
    session, bids, _, _ = exported
    here = tmp_path / "here"
    here.mkdir()
    (here / ".partial-999999").mkdir()  # what a SIGKILLed export leaves
    (here / ".partial-999999" / "sub-01").mkdir()
    inode = here.stat().st_ino
    monkeypatch.chdir(here)
    export_bids(session.parents[2], Path("."), include_simulated=True, workers=1)
    assert here.stat().st_ino == inode  # the folder the operator is in was filled, not replaced
    assert sorted(p.name for p in here.iterdir()) == sorted(p.name for p in bids.iterdir())
    export_bids(session.parents[2], Path("."), include_simulated=True, overwrite=True, workers=1)
    assert here.stat().st_ino == inode
    assert sorted(p.name for p in here.iterdir()) == sorted(p.name for p in bids.iterdir())


def test_an_output_under_a_file_and_a_worker_count_below_one_are_refused(exported, tmp_path):
    session, _, _, _ = exported
    (tmp_path / "afile").write_text("x")
    with pytest.raises(BidsExportError, match=r"cannot write .*afile/x: .*afile is a file, not a folder"):
        export_bids(session.parents[2], tmp_path / "afile" / "x", include_simulated=True)
    for workers in (0, -1):
        with pytest.raises(AnalysisError, match=f"workers must be a positive number of worker processes, got {workers}"):
            export_bids(session.parents[2], tmp_path / "out", include_simulated=True, workers=workers)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


@pytest.mark.parametrize("peak_mv, range_mv", [(0.0, 16.0), (11.0, 16.0), (16.0, 16.0), (16.5, 32.0), (40.0, 64.0)])
def test_the_bdf_range_doubles_only_for_a_channel_beyond_16_mv(peak_mv, range_mv):
    assert physical_range_mv(peak_mv) == range_mv


def _validate(bids: Path) -> dict:
    done = subprocess.run([VALIDATOR, str(bids), "--format", "json", "--max-rows", "-1"],
                          capture_output=True, text=True, timeout=300)
    return json.loads(done.stdout)


def _errors(report: dict) -> list[str]:
    return [f"{i['code']} {i.get('subCode')} {i.get('location')}" for i in report["issues"]["issues"]
            if i["severity"] == "error"]


@needs_validator
def test_the_official_validator_finds_no_error_in_the_short_export(exported):
    _, bids, _, _ = exported
    report = _validate(bids)
    assert _errors(report) == []
    assert sorted(report["summary"]["dataTypes"]) == ["emg", "motion"]


@pytest.mark.slow
@needs_validator
def test_the_official_validator_finds_no_error_in_an_export_of_studyrunner_demo(tmp_path):
    outcomes = run_demo_sessions(tmp_path / "data", 2, RunObserver())
    assert [o.status for o in outcomes] == ["complete", "complete"]
    result = export_bids(tmp_path / "data", tmp_path / "bids", include_simulated=True)
    assert len(result.sessions) == 2
    assert _errors(_validate(tmp_path / "bids")) == []
