"""End-to-end dry runs: whole sessions on the simulated participant (issue 5 acceptance)."""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from data_schema.channels import KIN_COLUMNS
from data_schema.session import SessionManifest, TrialSidecar
from studyrunner.session import RunOptions, resume_session, start_session

ROOT = Path(__file__).resolve().parents[2]
PROTOCOLS = ROOT / "protocols"


def _write_protocol(tmp_path: Path, doc: dict, name: str = "p.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _base(study_id: str, blocks: list[dict], *, springs=True, emg=True) -> dict:
    doc = {"study_id": study_id, "version": "1", "rig": {"springs": springs}, "blocks": blocks}
    if emg:
        doc["emg"] = {"rate_hz": 1037}
    return doc


PRESSURE = {"id": "range", "kind": "pressure_range", "ceiling_kpa": 150, "ramp_rate_kpa_s": 25}
VARIABLE_LENGTH_KINDS = ("pressure_range", "target_reaching")
"""Blocks that record for as long as they last, not for their planned duration."""


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _manifest(session: Path) -> SessionManifest:
    return SessionManifest.model_validate_json((session / "session.json").read_text())


def _check_session_files(session: Path, loop_rate_hz: float = 100.0) -> SessionManifest:
    manifest = _manifest(session)
    assert manifest.status == "complete"
    assert manifest.simulated
    assert session.name.endswith("sim")
    for rec in manifest.trials:
        assert rec.status == "complete", rec
        folder = session / rec.folder
        sidecar = TrialSidecar.model_validate_json((folder / "trial.json").read_text())
        kin = pd.read_csv(folder / "kin.tsv", sep="\t")
        assert list(kin.columns) == list(KIN_COLUMNS)
        assert len(kin) == sidecar.samples_kin
        if rec.kind not in VARIABLE_LENGTH_KINDS:
            assert len(kin) == int(round(sidecar.trial.planned_duration_s * loop_rate_hz))
        if len(kin):
            assert np.isfinite(kin[["t", "theta_deg", "u_kpa", "torque_nm"]].to_numpy()).all()
            assert np.all(np.diff(kin["t"]) > 0)
        emg_path = folder / "emg.tsv"
        if emg_path.exists() and sidecar.samples_kin:
            emg = pd.read_csv(emg_path, sep="\t")
            expected = sidecar.samples_kin / loop_rate_hz * sidecar.emg_rate_hz
            assert abs(len(emg) - expected) <= sidecar.emg_rate_hz / loop_rate_hz + 1
        for name, digest in rec.files.items():
            assert _sha(folder / name) == digest
    return manifest


@pytest.mark.slow
@pytest.mark.long(60)
def test_study2_full_dry_run(tmp_path):
    outcome = start_session(PROTOCOLS / "study2_assistance.yaml", "S01",
                            RunOptions(data_dir=tmp_path, dry_run=True, display=False))
    assert outcome.status == "complete", outcome.reason
    manifest = _check_session_files(outcome.path)
    models = json.loads((outcome.path / manifest.models_file).read_text())
    assert set(models["models"]) == {"S1", "S2", "S3", "D1", "D2", "D3"}
    assert manifest.mvc_mv
    assert set(manifest.mvc_mv) == {"FCU", "FCR", "ECU", "ECR"}


@pytest.mark.slow
def test_study1_full_dry_run(tmp_path):
    outcome = start_session(PROTOCOLS / "study1_model_comparison.yaml", "P01",
                            RunOptions(data_dir=tmp_path, dry_run=True, display=False))
    assert outcome.status == "complete", outcome.reason
    _check_session_files(outcome.path)


def test_reaching_targets_advance_only_after_dwell(tmp_path):
    doc = _base("reach_test", [
        PRESSURE,
        {"id": "cal", "kind": "calibration", "loop_period_s": 8, "chirp_duration_s": 30},
        {"id": "reach", "kind": "target_reaching", "targets_deg": [-15, 0, 15], "repeats": 1,
         "tolerance_deg": 2.5, "dwell_s": 0.5, "timeout_s": 8, "conditions": ["none", "dynamic"],
         "trials_per_condition": 1},
    ], emg=False)
    outcome = start_session(_write_protocol(tmp_path, doc), "R01",
                            RunOptions(data_dir=tmp_path / "data", dry_run=True, display=False))
    assert outcome.status == "complete", outcome.reason
    manifest = _manifest(outcome.path)
    checked = 0
    for rec in manifest.trials:
        if rec.kind != "target_reaching":
            continue
        folder = outcome.path / rec.folder
        kin = pd.read_csv(folder / "kin.tsv", sep="\t")
        results = json.loads((folder / "trial.json").read_text())["results"]
        t, target, theta = kin["t"].to_numpy(), kin["target_deg"].to_numpy(), kin["theta_deg"].to_numpy()
        changes = np.where(np.diff(target) != 0)[0] + 1
        reached = [o for o in results["targets"] if o["reached"]]
        assert reached, "the simulated participant reached no target"
        for k in changes:
            old = target[k - 1]
            outcome_k = next(o for o in results["targets"] if o["target_deg"] == old)
            if not outcome_k["reached"]:
                continue
            window = (t >= t[k] - 0.5 - 1e-6) & (t < t[k])
            assert window.sum() >= 49
            assert np.all(np.abs(theta[window] - old) <= 2.5), "advanced before a full dwell inside tolerance"
            checked += 1
    assert checked >= 2


@pytest.mark.slow
def test_assistance_direction_of_effect(tmp_path):
    """Section V-B: at 8 deg/s both controllers lower |torque|; at 120 deg/s dynamic beats static."""
    doc = _base("effect_test", [
        PRESSURE,
        {"id": "cal", "kind": "calibration"},
        {"id": "track", "kind": "assisted_tracking", "amplitude_deg": 20,
         "speeds": [{"speed_dps": 8, "duration_s": 20}, {"speed_dps": 120, "duration_s": 15}],
         "conditions": ["none", "static", "dynamic"], "trials_per_condition": 1,
         "condition_order": {"mode": "fixed"}},
    ], emg=False)
    path = _write_protocol(tmp_path, doc)
    torque: dict[tuple[str, float], list[float]] = {}
    for pid in ("E01", "E02", "E03"):
        outcome = start_session(path, pid, RunOptions(data_dir=tmp_path / "data", dry_run=True, display=False))
        assert outcome.status == "complete", outcome.reason
        for rec in _manifest(outcome.path).trials:
            if rec.kind == "assisted_tracking":
                kin = pd.read_csv(outcome.path / rec.folder / "kin.tsv", sep="\t")
                steady = kin[kin["t"] >= 2.0]
                torque.setdefault((rec.condition, rec.parameter_value), []).append(
                    float(np.mean(np.abs(steady["torque_nm"]))))
    mean = {k: np.mean(v) for k, v in torque.items()}
    assert mean[("static", 8.0)] < mean[("none", 8.0)]
    assert mean[("dynamic", 8.0)] < mean[("none", 8.0)]
    assert mean[("dynamic", 120.0)] < mean[("static", 120.0)]


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
@pytest.mark.long(60)
def test_sigkill_mid_trial_then_resume(tmp_path):
    """A crash loses no sample of a completed trial; the interrupted trial is re-run."""
    doc = _base("kill_test", [
        PRESSURE,
        {"id": "restA", "kind": "rest", "duration_s": 30},
        {"id": "restB", "kind": "rest", "duration_s": 300},  # long enough for the kill to land in it
        {"id": "restC", "kind": "rest", "duration_s": 20},
    ])
    path = _write_protocol(tmp_path, doc)
    data = tmp_path / "data"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "studyrunner", "run", str(path), "--participant", "K01", "--dry-run",
         "--yes", "--no-display", "--data", str(data)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env,
    )
    session = None
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            found = list(data.glob("kill_test/sub-K01/ses-*"))
            if found and (found[0] / "session.json").exists():
                session = found[0]
                try:
                    man = _manifest(session)
                except ValueError:
                    continue
                running = [t for t in man.trials if t.status == "running"]
                if running and running[0].block_id == "restB":
                    kin = session / running[0].folder / "kin.tsv"
                    if kin.exists() and kin.stat().st_size > 20000:
                        break
            if proc.poll() is not None:
                pytest.fail(f"runner ended before the kill: {proc.stderr.read().decode()}")
            time.sleep(0.01)
        else:
            pytest.fail("the long trial never started")
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    before = _manifest(session)
    done_before = {t.index: dict(t.files) for t in before.trials if t.status == "complete"}
    assert done_before, "no trial had completed before the kill"
    interrupted = next(t for t in before.trials if t.status == "running")

    outcome = resume_session(session, RunOptions(display=False))
    assert outcome.status == "complete", outcome.reason
    after = _check_session_files(session)
    for index, files in done_before.items():
        rec = next(t for t in after.trials if t.index == index)
        assert rec.files == files                     # untouched, same sha256
        for name, digest in files.items():
            assert _sha(session / rec.folder / name) == digest
    redone = next(t for t in after.trials if t.index == interrupted.index)
    assert redone.status == "complete"
    assert redone.attempts
    partial = session / redone.attempts[0]
    assert partial.is_dir()
    assert (partial / "kin.tsv").stat().st_size > 0
    events = (session / "events.tsv").read_text()
    assert "session_resumed" in events
    assert [t.index for t in after.trials] == [t.index for t in before.trials]
