"""studyrunner/realtime.py and a loop that holds on a loaded machine (issue 11, item 12).

The issue: with both cores kept busy by two other processes, a ``--realtime``
dry run's calibration had 44 late ticks, identification refused it and the
session aborted. The slow test below reproduces that load with two CPU-burning
child processes of its own.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import yaml

from studyrunner import realtime
from studyrunner.realtime import release_realtime, request_realtime

ROOT = Path(__file__).resolve().parents[2]
BURN_S = 300.0  # upper bound of a burner's life; the test kills them when it ends
BURNER = "import sys, time\nend = time.monotonic() + float(sys.argv[1])\nwhile time.monotonic() < end:\n    pass\n"


def _fifo_permitted() -> bool:
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (OSError, AttributeError):
        return False
    os.sched_setscheduler(0, *before)
    return True


@pytest.fixture
def restored():
    """Whatever a test asks for, the test process is back to normal scheduling afterwards."""
    yield
    release_realtime()


def test_the_answer_is_one_line_saying_what_was_granted(restored):
    message = request_realtime()
    assert message.startswith("real-time: ")
    assert "\n" not in message


def test_refused_scheduling_is_reported_not_raised(monkeypatch, restored):
    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    message = request_realtime()
    assert message.startswith("real-time: real-time scheduling not permitted (RLIMIT_RTPRIO")


def test_memory_is_not_locked_when_the_lock_limit_would_make_allocations_fail(monkeypatch, restored):
    monkeypatch.setattr(realtime.resource, "getrlimit", lambda which: (8 << 20, 8 << 20))
    monkeypatch.setattr(realtime, "_has_capability", lambda bit: False)
    monkeypatch.setattr(realtime, "_memory_locked", False)
    message = request_realtime()
    assert message.endswith("memory not locked (RLIMIT_MEMLOCK 8192 KiB is smaller than the process; "
                            "locking would make later allocations fail)")


def test_an_unexpected_failure_is_reported_not_raised(monkeypatch, restored):
    def broken(*args):
        raise RuntimeError("no scheduler here")

    monkeypatch.setattr(os, "sched_getscheduler", broken)
    assert request_realtime().startswith("real-time: real-time scheduling not set (RuntimeError: no scheduler here)")


@pytest.mark.skipif(not _fifo_permitted(), reason="this machine does not permit SCHED_FIFO to this user")
def test_only_the_calling_thread_is_real_time_and_release_puts_it_back():
    before = os.sched_getscheduler(0)
    message = request_realtime(priority=3)
    try:
        assert message.startswith("real-time: SCHED_FIFO priority 3, ")
        assert os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0) == os.SCHED_FIFO
        seen = []
        worker = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))
        worker.start()
        worker.join()
        assert seen == [os.SCHED_OTHER]  # stream writers and the display start at normal priority
    finally:
        release_realtime()
    assert os.sched_getscheduler(0) == before


def _policy_of_a_helper_thread() -> tuple[int, int]:
    seen = []

    def helper():
        realtime.follow_loop()
        seen.append((os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0),
                     os.sched_getparam(0).sched_priority))

    worker = threading.Thread(target=helper)
    worker.start()
    worker.join()
    return seen[0]


@pytest.mark.skipif(not _fifo_permitted(), reason="this machine does not permit SCHED_FIFO to this user")
def test_helper_threads_follow_the_loop_below_its_priority_only_when_it_is_real_time():
    assert _policy_of_a_helper_thread() == (os.SCHED_OTHER, 0)
    request_realtime(priority=30)
    try:
        assert _policy_of_a_helper_thread() == (os.SCHED_FIFO, realtime.HELPER_PRIORITY)
    finally:
        release_realtime()
    assert _policy_of_a_helper_thread() == (os.SCHED_OTHER, 0)


def _policy() -> tuple[int, int]:
    return os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0), os.sched_getparam(0).sched_priority


@pytest.mark.skipif(not _fifo_permitted(), reason="this machine does not permit SCHED_FIFO to this user")
def test_work_without_a_deadline_runs_at_normal_priority_then_the_loop_is_real_time_again():
    request_realtime(priority=25)
    try:
        with realtime.normal_priority():
            assert _policy() == (os.SCHED_OTHER, 0)
        assert _policy() == (os.SCHED_FIFO, 25)
        with pytest.raises(ValueError), realtime.normal_priority():  # put back when the work fails too
            raise ValueError("identification failed")
        assert _policy() == (os.SCHED_FIFO, 25)
    finally:
        release_realtime()
    with realtime.normal_priority():  # a thread at normal priority: nothing changes
        assert _policy() == (os.SCHED_OTHER, 0)
    assert _policy() == (os.SCHED_OTHER, 0)


@pytest.mark.skipif(not _fifo_permitted(), reason="this machine does not permit SCHED_FIFO to this user")
def test_a_trials_follow_up_work_runs_at_normal_priority(tmp_path):
    from studyrunner.trial import TrialEnd, run_finalize

    seen = []
    data = type("Data", (), {"results": {}})()
    request_realtime(priority=25)
    try:
        run_finalize(lambda _: seen.append(_policy()) or {"done": True}, data, TrialEnd(status="complete"))
        assert _policy() == (os.SCHED_FIFO, 25)
    finally:
        release_realtime()
    assert seen == [(os.SCHED_OTHER, 0)]
    assert data.results == {"done": True}


def _calibration_protocol(folder: Path) -> Path:
    """protocols/demo.yaml cut to its pressure range and calibration (4 x 8 s loops, 30 s chirp)."""
    protocol = yaml.safe_load((ROOT / "protocols" / "demo.yaml").read_text(encoding="utf-8"))
    protocol["study_id"] = "loaded_calibration"
    protocol["blocks"] = [b for b in protocol["blocks"] if b["kind"] in ("pressure_range", "calibration")]
    path = folder / "loaded_calibration.yaml"
    path.write_text(yaml.safe_dump(protocol, sort_keys=False), encoding="utf-8")
    return path


@pytest.mark.slow
@pytest.mark.exclusive  # it keeps both cores busy on purpose: run alone, not beside other tests
def test_a_realtime_calibration_on_a_machine_kept_busy_identifies_its_models(tmp_path, children):
    """The issue's session had 44 late ticks under the burners' load. A virtual machine's host
    also stalls the whole guest now and then (steal time: one 106 ms gap in a CI rehearsal),
    which no scheduling inside the guest avoids; so a session refused for exactly one gap runs
    once more, and that second session must identify its models."""
    protocol = _calibration_protocol(tmp_path)
    burners = [children.spawn(BURNER, BURN_S) for _ in range(2)]  # both cores busy, as in the issue
    for attempt, data in enumerate((tmp_path / "data", tmp_path / "data_again")):
        done = subprocess.run(
            [sys.executable, "-m", "studyrunner", "run", str(protocol), "--participant", "P01", "--dry-run",
             "--realtime", "--no-display", "--data", str(data)],
            capture_output=True, text=True, timeout=BURN_S / 2 - 30,
        )
        if done.returncode == 0 or attempt == 1 or "recording: 1 gap(s) in the sampling" not in done.stderr:
            break
    assert all(burner.poll() is None for burner in burners)  # the load lasted the whole session
    assert done.returncode == 0, done.stderr
    session = next(data.glob("loaded_calibration/sub-P01/ses-*"))
    manifest = json.loads((session / "session.json").read_text(encoding="utf-8"))
    assert manifest["status"] == "complete"
    assert manifest["models_file"] == "models/models.json"
    assert (session / manifest["models_file"]).is_file()
    events = (session / "events.tsv").read_text(encoding="utf-8")
    assert "real-time: " in events  # what the operating system granted is on record


def _aborted_session(folder: Path):
    """A session stopped by a refused calibration, laid out as the runner leaves it: the calibration's
    trial.json says aborted, the tracking trial never started (no ticks, no timing)."""
    from studyrunner.session import SessionOutcome

    trials = [{"kind": "calibration", "folder": "trials/002_cal", "details": {}},
              {"kind": "assisted_tracking", "folder": "trials/003_track_dynamic_40dps", "details": {}}]
    timings = [{"ticks": 6200, "lateness_p50_s": 6e-6, "lateness_p99_s": 2e-4, "lateness_max_s": 0.063,
                "overruns": 5},
               {"ticks": 0, "lateness_p50_s": None, "lateness_p99_s": None, "lateness_max_s": None, "overruns": 0}]
    for record, timing in zip(trials, timings, strict=True):
        (folder / record["folder"]).mkdir(parents=True)
        sidecar = {"status": "aborted", "duration_s": 62.0, "loop_rate_hz": 100.0, "loop_timing": timing}
        (folder / record["folder"] / "trial.json").write_text(json.dumps(sidecar), encoding="utf-8")
    (folder / "session.json").write_text(json.dumps({"trials": trials}), encoding="utf-8")
    reason = "identification failed: recording: 44 gap(s) in the sampling"
    return SessionOutcome(folder, "aborted", reason, f"studyrunner resume {folder} --yes", 1, 3)


def test_the_session_benchmark_reports_an_aborted_session(tmp_path, monkeypatch, capsys):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_session
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    outcome = _aborted_session(tmp_path / "ses")
    monkeypatch.setattr(bench_session, "start_session", lambda *args, **kwargs: outcome)
    assert bench_session.realtime_run(tmp_path, trial_s=60.0) == 1
    printed = capsys.readouterr().out
    assert "session aborted: identification failed: recording: 44 gap(s) in the sampling" in printed
    assert f"to continue: studyrunner resume {tmp_path / 'ses'} --yes" in printed
    calibration = next(line.split() for line in printed.splitlines() if "002_cal" in line)
    assert calibration == ["002_cal", "aborted", "0.200", "63.000", "5", "6200"]
