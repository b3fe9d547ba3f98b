"""Dry runs of ``protocols/demo.yaml`` recording EMG from a (fake) Trigno (issue 10 "Done when").

A dry run normally records the simulated person's EMG on virtual time; with
``RunOptions.dry_run_emg = "protocol"`` (``studyrunner run --dry-run --emg protocol``) it
opens the protocol's own ``emg.driver`` beside the simulated rig and runs on the wall
clock, since the device streams in real time. Here that device is the fake TCU of
``tests/hardware/trigno_fake.py``. The default test runs a shortened demo (every block
kind that needs no identified model, short durations); the whole demo is ``-m slow``.
"""
from __future__ import annotations

import contextlib
import json
import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

FAKE = Path(__file__).resolve().parents[1] / "hardware" / "trigno_fake.py"
sys.path.insert(0, str(FAKE.parent))
from demo_sessions import demo_protocol, emg_tables, options  # noqa: E402
from trigno_fake import FakeTrigno, ramp_signal  # noqa: E402  (tests/hardware is not a package)

from data_schema.session import SessionManifest  # noqa: E402
from studyrunner.session import resume_session, start_session  # noqa: E402

SENSORS = {"FCU": 1, "FCR": 2, "ECU": 3, "ECR": 4}


def trigno_emg(tcu: FakeTrigno) -> dict:
    return {"driver": "trigno", "options": tcu.options(SENSORS)}


@contextlib.contextmanager
def fake_trigno_process() -> Iterator[tuple[dict, dict]]:
    """The fake TCU in a process of its own: (emg section, command counts filled in when it has ended)."""
    child = subprocess.Popen([sys.executable, str(FAKE)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    counts: dict[str, int] = {}
    try:
        command_port, data_port = map(int, child.stdout.readline().split())
        yield {"driver": "trigno", "options": {"command_port": command_port, "data_port": data_port,
                                               "sensors": SENSORS}}, counts
        child.stdin.close()
        counts.update(json.loads(child.stdout.readline()))
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


def sidecar(session: Path, folder: str) -> dict:
    return json.loads((session / "trials" / folder / "trial.json").read_text())


def compare_with_simulated(tmp_path: Path, *, short: bool) -> None:
    """Same protocol, simulated EMG vs the fake Trigno: same columns, EMG rows within one read block."""
    simulated = start_session(demo_protocol(tmp_path, {}, short=short, name="sim"), "P01",
                              options(tmp_path / "sim", "simulated"))
    with fake_trigno_process() as (emg_section, counts):
        outcome = start_session(demo_protocol(tmp_path, emg_section, short=short, name="trigno"), "P01",
                                options(tmp_path / "trigno", "protocol"))
    assert counts["START"] == counts["STOP"] == outcome.trials_total
    assert simulated.status == "complete"
    assert outcome.status == "complete"
    assert_same_recordings(simulated.path, outcome.path)


def assert_same_recordings(simulated: Path, trigno: Path) -> None:
    sim_tables, trigno_tables = emg_tables(simulated), emg_tables(trigno)
    assert sorted(trigno_tables) == sorted(sim_tables)
    rate_hz, loop_hz = 1037.0, 100.0
    block = math.ceil(rate_hz / loop_hz)  # the samples one tick reads
    for folder, (emg, kin) in trigno_tables.items():
        sim_emg, sim_kin = sim_tables[folder]
        assert list(emg.columns) == list(sim_emg.columns)
        assert set(SENSORS) <= set(emg.columns)
        # variable-length trials (pressure range, reaching) may end a tick apart on the wall clock:
        # compare each run's EMG rows with its own duration, and the two runs with each other
        # (a late last tick on a loaded machine moves the end with it: the recorded tick times count)
        last_s, sim_last_s = (float(k["t"].iloc[-1]) if len(k) else 0.0 for k in (kin, sim_kin))
        assert abs(len(emg) - (last_s * rate_hz + 1)) <= block, folder  # up to the last tick
        assert abs(len(emg) - len(sim_emg) - (last_s - sim_last_s) * rate_hz) <= block, folder
        if len(emg) > 1:
            assert emg["t"].is_monotonic_increasing
        # each trial starts the stream again: its rows are the fake's samples 0, 1, ... in mV (%.6g on disk)
        np.testing.assert_allclose(emg[list(SENSORS)].to_numpy(), ramp_signal(0, len(emg))[:, :4] * 1000.0,
                                   rtol=1e-5)
    assert SessionManifest.model_validate_json((trigno / "session.json").read_text()).rig["simulation"][
        "emg"] == "protocol"


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
@pytest.mark.paced  # a stalled tick fails the calibration: beside other paced tests only (.ci/run)
def test_short_demo_with_the_trigno_records_like_the_simulated_source(tmp_path):
    compare_with_simulated(tmp_path, short=True)


@pytest.mark.slow
@pytest.mark.paced  # a stalled tick fails the calibration: beside other paced tests only (.ci/run)
def test_whole_demo_with_the_trigno_records_like_the_simulated_source(tmp_path, tolerate_loop_stalls):
    compare_with_simulated(tmp_path, short=False)


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
@pytest.mark.parametrize(("fault", "message"), [
    ("reset", "reset by peer"), ("stall", "Trigno stalled: no EMG data for"),
    ("half_frame", "(32 bytes of an incomplete frame pending)"),
])
def test_a_fault_mid_trial_aborts_it_keeps_its_data_and_the_session_resumes(tmp_path, fault, message):
    """The fake cuts its stream into 100-byte pieces (frames split across reads) throughout."""
    with FakeTrigno(chunk_bytes=100, chunk_pause_s=0.0002) as tcu:
        protocol = demo_protocol(tmp_path, trigno_emg(tcu), short=True, name="fault")
        tcu.arm(fault, after_samples=400, start_number=2)  # the rest block, 1.5 s: 400 samples in
        outcome = start_session(protocol, "P02", options(tmp_path, "protocol"))
        assert outcome.status == "aborted"
        assert message in outcome.reason
        assert outcome.trials_complete == 1
        folder = sorted((outcome.path / "trials").iterdir())[1].name
        assert sidecar(outcome.path, folder)["status"] == "aborted"
        assert message in sidecar(outcome.path, folder)["end_reason"]
        emg, kin = emg_tables(outcome.path)[folder.split("_", 1)[1]]
        assert 300 <= len(emg) <= 400  # the samples before the fault are on disk (a reset may lose a few)
        assert len(kin) > 0
        assert tcu.commands[-1] == "STOP"
        resumed = resume_session(outcome.path, options(tmp_path, "simulated"))  # the manifest keeps the EMG
        assert resumed.status == "complete"
        assert tcu.commands.count("START") == tcu.commands.count("STOP")


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
def test_an_unpaired_sensor_aborts_the_first_trial_cleanly_and_the_session_resumes(tmp_path):
    with FakeTrigno(unpaired={3}) as tcu:
        outcome = start_session(demo_protocol(tmp_path, trigno_emg(tcu), short=True, name="unpaired"), "P03",
                                options(tmp_path, "protocol"))
        assert outcome.status == "aborted"
        assert "Trigno sensor 3 (ECU) is not paired" in outcome.reason
        assert outcome.trials_complete == 0
        assert "START" not in tcu.commands
        tcu.unpaired.clear()  # the operator pairs the sensor in the TCU
        assert resume_session(outcome.path, options(tmp_path, "simulated")).status == "complete"
