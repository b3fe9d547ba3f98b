"""Whole sessions over the firmware in the loop: runner -> serial driver -> pty -> firmware core -> simulated wrist.

A short protocol made from ``protocols/demo.yaml`` (the blocks that need no identified
model, shortened) runs on ``--rig fil`` and on the simulated backend; the full demo runs
under ``slow``.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from rigserial_support import needs_firmware_build

from hardware.rigserial.driver import SerialRig
from studyrunner.cli.main import main
from studyrunner.session import RunOptions, resume_session, start_session

DEMO = Path(__file__).resolve().parents[3] / "protocols" / "demo.yaml"
SHORT_BLOCKS = {
    "welcome": {"duration_s": 0.5},
    "settle": {"duration_s": 0.5},
    "range": {"ceiling_kpa": 40, "ramp_rate_kpa_s": 100, "target_angle_deg": 60},
    "mvc": {"duration_s": 1, "rest_s": 0.5},
}
RANGE_TICKS_TOLERANCE = 10  # 0.1 s at 100 Hz
HOST_WAKEUP_SLACK_US = 40_000


@pytest.fixture
def short_protocol(tmp_path) -> Path:
    demo = yaml.safe_load(DEMO.read_text())
    demo["blocks"] = [{**b, **SHORT_BLOCKS[b["id"]]} for b in demo["blocks"] if b["id"] in SHORT_BLOCKS]
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(demo, sort_keys=False))
    return path


def _run(protocol: Path, data: Path, rig: str, participant: str = "P03"):
    return start_session(protocol, participant, RunOptions(data_dir=data, dry_run=True, display=False,
                                                           dry_run_rig=rig))


def _trials(session: Path) -> dict[str, dict]:
    out = {}
    for trial_json in sorted(session.glob("trials/*/trial.json")):
        kin = (trial_json.parent / "kin.tsv").read_text().splitlines()
        out[trial_json.parent.name] = {"meta": json.loads(trial_json.read_text()), "header": kin[0],
                                       "rows": len(kin) - 1}
    return out


@pytest.mark.slow  # two short sessions, one over the firmware in the loop on the wall clock: CI runs it (-m slow)
@pytest.mark.paced  # a stalled tick fails the calibration: beside other paced tests only (.ci/run)
def test_short_session_over_fil_matches_the_simulated_backend(short_protocol, tmp_path):
    needs_firmware_build()
    fil = _run(short_protocol, tmp_path / "fil", "fil")
    sim = _run(short_protocol, tmp_path / "sim", "simulated")
    assert (fil.status, sim.status) == ("complete", "complete")
    fil_trials, sim_trials = _trials(fil.path), _trials(sim.path)
    assert list(fil_trials) == list(sim_trials)
    for name, trial in fil_trials.items():
        link = trial["meta"]["rig_link"]
        assert link["frame_errors"] == 0, name
        assert link["fw_frame_errors"] == 0, name
        assert link["frames_received"] > 0, name
        assert trial["header"] == sim_trials[name]["header"], name
        if trial["meta"]["trial"]["kind"] == "pressure_range":
            # ends on what the sensors say, and the plant behind the firmware runs on the
            # device's real clock: a late tick moves the end by a tick or two, not more
            assert abs(trial["rows"] - sim_trials[name]["rows"]) <= RANGE_TICKS_TOLERANCE, name
            assert trial["meta"]["results"]["stopped_by"] == sim_trials[name]["meta"]["results"]["stopped_by"]
        else:  # fixed-duration trials: one row a tick, exactly
            assert trial["rows"] == sim_trials[name]["rows"], name
        assert sim_trials[name]["meta"]["rig_link"] == {}
    manifest = json.loads((fil.path / "session.json").read_text())
    assert manifest["rig"]["simulation"]["rig"] == "fil"


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
def test_corrupted_link_leaves_the_session_running_with_errors_counted(short_protocol, tmp_path, flaky_links,
                                                                       monkeypatch):
    needs_firmware_build()
    flaky_open = SerialRig._open_port

    def corrupting(self):
        link = flaky_open(self)
        link.rate = 2e-3
        return link

    monkeypatch.setattr(SerialRig, "_open_port", corrupting)
    outcome = _run(short_protocol, tmp_path, "fil")
    assert outcome.status == "complete"
    links = [t["meta"]["rig_link"] for t in _trials(outcome.path).values()]
    assert sum(link["frame_errors"] + link["fw_frame_errors"] for link in links) > 0
    assert flaky_links[-1].flipped > 0


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
def test_silent_link_aborts_the_trial_vented_and_the_session_resumes(short_protocol, tmp_path, flaky_links,
                                                                     monkeypatch):
    needs_firmware_build()
    real_read = SerialRig._read_internal
    seen: dict[str, object] = {"reads": 0}

    def read_then_go_silent(self, timeout_s):
        seen["reads"] += 1
        if seen["reads"] == 250:  # inside the pressure-range trial, while a pouch is inflated
            seen["rig"], seen["t_us"], seen["cmd"] = self, self.last_raw.device_time_us, self.last_command_kpa
            flaky_links[-1].silent = True
        return real_read(self, timeout_s)

    monkeypatch.setattr(SerialRig, "_read_internal", read_then_go_silent)
    outcome = _run(short_protocol, tmp_path, "fil")
    assert outcome.status == "aborted"
    assert "no rig sample" in outcome.reason
    assert max(seen["cmd"]) > 0.0
    vents = [t for t, f, e in seen["rig"].plant_dac_writes if t > seen["t_us"] and f == e == 0]
    # the firmware's own watchdog, the last command <= 10 ms before; the host build is a process on a
    # shared machine, so its wake-up may come a few tens of ms late (the AVR's timing: test_simavr.py)
    assert vents[0] - seen["t_us"] <= 100_000 + 10_000 + HOST_WAKEUP_SLACK_US
    resumed = resume_session(outcome.path, RunOptions(data_dir=tmp_path, display=False))
    assert resumed.status == "complete"
    assert all(t["meta"]["rig_link"].get("frame_errors") == 0 for t in _trials(outcome.path).values()
               if t["meta"]["status"] == "complete" and t["meta"]["rig_link"])


def test_cli_refuses_fil_without_dry_run(short_protocol, tmp_path, capsys):
    assert main(["run", str(short_protocol), "--participant", "P01", "--rig", "fil", "--no-display",
                 "--data", str(tmp_path)]) == 2
    assert "--dry-run" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.paced  # a stalled tick fails the calibration: beside other paced tests only (.ci/run)
def test_the_demo_runs_over_the_firmware_in_the_loop_with_zero_frame_errors(tmp_path, tolerate_loop_stalls):
    needs_firmware_build()
    code = main(["run", str(DEMO), "--participant", "P02", "--dry-run", "--yes", "--no-display", "--rig", "fil",
                 "--data", str(tmp_path)])
    assert code == 0
    (session,) = tmp_path.glob("demo/sub-P02/ses-*")
    trials = _trials(session)
    assert len(trials) > 10
    for name, trial in trials.items():
        assert trial["meta"]["rig_link"]["frame_errors"] == 0, name
        assert trial["meta"]["rig_link"]["fw_frame_errors"] == 0, name
