"""``studyrunner.simstudy`` and ``studyrunner simulate-study`` (issue 13).

N simulated participants dry-run one protocol in worker processes; each session must be the
one ``run --dry-run`` writes for that id, whichever worker ran it and however many there were.
The protocol is the demo's blocks that need no identified model (``demo_sessions``), so a
session takes a fraction of a second of virtual time.
"""
from __future__ import annotations

from pathlib import Path

import pytest
from cli_output import error_lines
from demo_sessions import demo_protocol

from data_schema.errors import ProtocolError
from studyrunner.cli.main import main
from studyrunner.errors import StudyRunnerError
from studyrunner.simstudy import simulate_sessions, simulated_participants


def test_participant_ids_are_letters_and_digits_numbered_from_one():
    assert simulated_participants(3) == ["SIM01", "SIM02", "SIM03"]
    assert simulated_participants(120)[-1] == "SIM120"
    assert simulated_participants(120)[0] == "SIM001"


@pytest.mark.parametrize("n", [0, -1, 501, 2.5, True, "8"])
def test_a_number_of_participants_out_of_range_is_refused(n):
    with pytest.raises(StudyRunnerError, match="--participants"):
        simulated_participants(n)


def _kin_files(runs) -> dict[str, dict[str, bytes]]:
    """Participant -> {trial folder: kin.tsv bytes}."""
    return {r.participant_id: {f.parent.name: f.read_bytes() for f in sorted(Path(r.path).glob("trials/*/kin.tsv"))}
            for r in runs}


def test_two_workers_write_what_one_process_writes_and_say_each_participant(tmp_path):
    protocol = demo_protocol(tmp_path, {}, short=True, name="short")
    ids = simulated_participants(2)
    lines: list[str] = []
    parallel = simulate_sessions(protocol, ids, tmp_path / "two", jobs=2, progress=lines.append)
    serial = simulate_sessions(protocol, ids, tmp_path / "one", jobs=1)
    assert [r.participant_id for r in parallel] == ids
    assert [r.status for r in parallel] == ["complete"] * 2
    assert sorted(line.split()[2] for line in lines) == ids
    assert [line.split()[1] for line in lines] == ["1/2", "2/2"]
    assert _kin_files(parallel) == _kin_files(serial)
    assert all(files for files in _kin_files(serial).values())


def test_a_bad_protocol_is_one_error_before_any_session(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("study_id: x\nversion: '1'\nblocks: []\nunknown_key: 1\n")
    with pytest.raises(ProtocolError):
        simulate_sessions(bad, simulated_participants(2), tmp_path / "data", jobs=2)
    assert not (tmp_path / "data").exists()


@pytest.mark.parametrize("jobs", [0, -2, True])
def test_a_bad_number_of_jobs_is_refused(tmp_path, jobs):
    protocol = demo_protocol(tmp_path, {}, short=True, name="short")
    with pytest.raises(StudyRunnerError, match="--jobs"):
        simulate_sessions(protocol, simulated_participants(2), tmp_path / "data", jobs=jobs)


def test_the_command_refuses_a_folder_that_already_holds_sessions(tmp_path, capsys):
    protocol = demo_protocol(tmp_path, {}, short=True, name="short")
    (tmp_path / "out" / "data" / "short").mkdir(parents=True)
    assert main(["simulate-study", str(protocol), "--participants", "2", "--out", str(tmp_path / "out")]) == 2
    lines = error_lines(capsys.readouterr().err)
    assert len(lines) == 1
    assert "already holds sessions" in lines[0]


def test_the_command_refuses_one_participant_before_running_any(tmp_path, capsys):
    protocol = demo_protocol(tmp_path, {}, short=True, name="short")
    assert main(["simulate-study", str(protocol), "--participants", "0", "--out", str(tmp_path / "out")]) == 2
    assert "--participants" in error_lines(capsys.readouterr().err)[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("option", "value", "words"), [
    ("--seed", "-1", "seed must be a whole number >= 0, got -1"),
    ("--resamples", "5", "resamples must be a whole number >= 10, got 5"),
])
def test_the_command_refuses_bootstrap_settings_before_running_anyone(tmp_path, capsys, option, value, words):
    # the bootstrap comes last: a setting it cannot take used to fail after the whole simulation
    protocol = demo_protocol(tmp_path, {}, short=True, name="short")
    assert main(["simulate-study", str(protocol), "--participants", "2", option, value,
                 "--out", str(tmp_path / "out")]) == 2
    lines = error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and words in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_ctrl_c_in_one_participant_s_session_stops_the_study(tmp_path, monkeypatch):
    import studyrunner.simstudy as simstudy

    calls = []

    def interrupted_first(protocol, pid, data_dir):
        calls.append(pid)
        return simstudy.ParticipantRun(pid, "aborted", "operator abort (Ctrl-C)", None, 0.1, stop_signal="SIGINT")

    monkeypatch.setattr(simstudy, "_dry_run", interrupted_first)
    protocol = demo_protocol(tmp_path, {}, short=True, name="short")
    with pytest.raises(KeyboardInterrupt):
        simulate_sessions(protocol, simulated_participants(3), tmp_path / "data", jobs=1)
    assert calls == ["SIM01"]  # nobody after the interrupted one


def test_the_command_refuses_a_results_folder_it_did_not_write(tmp_path, capsys):
    protocol = demo_protocol(tmp_path, {}, short=True, name="short")
    (tmp_path / "out" / "results" / "figures").mkdir(parents=True)
    (tmp_path / "out" / "results" / "figures" / "mine.png").write_bytes(b"not analyze's")
    assert main(["simulate-study", str(protocol), "--participants", "2", "--out", str(tmp_path / "out")]) == 2
    assert len(error_lines(capsys.readouterr().err)) == 1
    assert (tmp_path / "out" / "results" / "figures" / "mine.png").read_bytes() == b"not analyze's"
    assert not (tmp_path / "out" / "data").exists()


def _renamed_study(path: Path, study_id: str) -> Path:
    import yaml

    data = yaml.safe_load(path.read_text())
    data["study_id"] = study_id
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_several_protocols_run_one_after_another_for_each_participant(tmp_path):
    first = _renamed_study(demo_protocol(tmp_path, {}, short=True, name="short"), "short")
    second = _renamed_study(demo_protocol(tmp_path, {}, short=True, name="second"), "second")
    lines: list[str] = []
    runs = simulate_sessions([first, second], simulated_participants(2), tmp_path / "data", jobs=2,
                             progress=lines.append)
    assert [(r.participant_id, Path(r.path).parts[-3]) for r in runs] == [
        ("SIM01", "short"), ("SIM01", "second"), ("SIM02", "short"), ("SIM02", "second")]
    assert [r.status for r in runs] == ["complete"] * 4
    assert len(lines) == 2 and all(line.split()[3] == "complete" for line in lines)


def test_an_interrupted_session_stops_the_participant_and_the_study(tmp_path, monkeypatch):
    import studyrunner.simstudy as simstudy

    calls = []

    def second_interrupted(protocol, pid, data_dir):
        calls.append((Path(protocol).stem, pid))
        return simstudy.ParticipantRun(pid, "aborted", "operator abort (Ctrl-C)", None, 0.1,
                                       stop_signal="SIGINT" if Path(protocol).stem == "second" else None)

    monkeypatch.setattr(simstudy, "_dry_run", second_interrupted)
    first = demo_protocol(tmp_path, {}, short=True, name="short")
    second = demo_protocol(tmp_path, {}, short=True, name="second")
    third = demo_protocol(tmp_path, {}, short=True, name="third")
    with pytest.raises(KeyboardInterrupt):
        simulate_sessions([first, second, third], simulated_participants(3), tmp_path / "data", jobs=1)
    assert calls == [("short", "SIM01"), ("second", "SIM01")]


def _forking(monkeypatch):
    """Workers forked from this process, so they run the test's patched ``_dry_run``."""
    import multiprocessing

    import studyrunner.simstudy as simstudy

    if "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("needs the fork start method (POSIX) to run a patched dry run in the workers")
    monkeypatch.setattr(simstudy, "_context", lambda: multiprocessing.get_context("fork"))
    return simstudy


def test_after_an_interrupted_session_no_queued_participant_starts(tmp_path, monkeypatch):
    # The pool hands SIM03 to a worker before the parent has seen SIM01's interrupt; it must not start.
    import time

    simstudy = _forking(monkeypatch)

    def dry_run(protocol, pid, data_dir):
        (tmp_path / f"{pid}.started").touch()
        if pid == "SIM01":
            time.sleep(0.3)
            return simstudy.ParticipantRun(pid, "aborted", "operator abort (Ctrl-C)", None, 0.3, stop_signal="SIGINT")
        time.sleep(2.0 if pid == "SIM02" else 0.0)
        return simstudy.ParticipantRun(pid, "complete", None, None, 2.0)

    monkeypatch.setattr(simstudy, "_dry_run", dry_run)
    protocol = demo_protocol(tmp_path, {}, short=True, name="short")
    with pytest.raises(KeyboardInterrupt):
        simulate_sessions(protocol, simulated_participants(4), tmp_path / "data", jobs=2)
    assert sorted(p.stem for p in tmp_path.glob("*.started")) == ["SIM01", "SIM02"]


def test_a_stop_of_the_parent_alone_stops_the_running_sessions_and_starts_no_other(tmp_path, monkeypatch):
    # kill -TERM (or SIGINT) to the command's process only: its workers must be told.
    import os
    import signal
    import threading
    import time

    simstudy = _forking(monkeypatch)

    def dry_run(protocol, pid, data_dir):
        (tmp_path / f"{pid}.started").touch()
        try:
            time.sleep(30.0)
        except KeyboardInterrupt:
            (tmp_path / f"{pid}.stopped").touch()
            return simstudy.ParticipantRun(pid, "aborted", "operator abort (Ctrl-C)", None, 1.0, stop_signal="SIGINT")
        return simstudy.ParticipantRun(pid, "complete", None, None, 30.0)

    monkeypatch.setattr(simstudy, "_dry_run", dry_run)
    protocol = demo_protocol(tmp_path, {}, short=True, name="short")
    parent = os.getpid()
    timer = threading.Timer(1.5, os.kill, (parent, signal.SIGINT))  # to this process only, not its group
    started = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            simulate_sessions(protocol, simulated_participants(3), tmp_path / "data", jobs=2)
    finally:
        timer.cancel()
    assert time.monotonic() - started < 15.0  # the sessions did not run their 30 s out
    assert sorted(p.stem for p in tmp_path.glob("*.started")) == ["SIM01", "SIM02"]
    assert sorted(p.stem for p in tmp_path.glob("*.stopped")) == ["SIM01", "SIM02"]


def _session_like_dry_run(simstudy, tmp_path, stop_self: set[str], wait_s: float = 30.0, after: str | None = None):
    """A ``_dry_run`` that stops as ``start_session`` does: a stop signal aborts the session
    (reason from ``stop_reason``; the signal is recorded by ``_participant``); ids in ``stop_self`` send
    SIGTERM to their own process first, once participant ``after`` has started."""
    import os
    import signal
    import time

    from studyrunner.errors import stop_reason

    def dry_run(protocol, pid, data_dir):
        (tmp_path / f"{pid}.started").touch()
        try:
            if pid in stop_self:
                deadline = time.monotonic() + 20.0
                while after and not (tmp_path / f"{after}.started").exists() and time.monotonic() < deadline:
                    time.sleep(0.02)
                os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(wait_s)
        except KeyboardInterrupt as error:
            (tmp_path / f"{pid}.stopped").write_text(stop_reason(error))
            return simstudy.ParticipantRun(pid, "aborted", stop_reason(error), str(tmp_path / pid), 0.1)
        return simstudy.ParticipantRun(pid, "complete", None, str(tmp_path / pid), wait_s)

    return dry_run


def _saved_stop_handlers():
    import signal

    from studyrunner.interrupts import STOP_SIGNALS

    return {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}


def test_sigterm_in_one_process_stops_the_study_not_only_the_session(tmp_path, monkeypatch):
    # --jobs 1 under the command line's StopSignals: a stopped session used to be reported and the next
    # participant started (and the command's handlers ignore every later signal, so nothing stopped it).
    import signal

    import studyrunner.simstudy as simstudy
    from studyrunner.errors import StopSignal
    from studyrunner.interrupts import StopSignals

    monkeypatch.setattr(simstudy, "_dry_run", _session_like_dry_run(simstudy, tmp_path, {"SIM01"}, wait_s=0.0))
    protocol = demo_protocol(tmp_path, {}, short=True, name="short")
    said = []
    saved = _saved_stop_handlers()
    try:
        with StopSignals(), pytest.raises(StopSignal) as stopped:  # as studyrunner.cli.main does
            simulate_sessions(protocol, simulated_participants(3), tmp_path / "data", jobs=1, progress=said.append)
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
    assert stopped.value.signal_name == "SIGTERM"
    assert sorted(p.stem for p in tmp_path.glob("*.started")) == ["SIM01"]
    assert said == ["participant 1/3 SIM01 aborted (0.1 s)",
                    f"SIM01: aborted: stopped by SIGTERM; data kept in {tmp_path / 'SIM01'}"]


def test_a_worker_s_own_stop_signal_is_the_study_s_and_every_stopped_session_is_listed(tmp_path, monkeypatch):
    # SIGTERM to one worker only: the study stops with SIGTERM (exit 143), not as after Ctrl-C, the other
    # worker's session is stopped by the same signal, and both stopped sessions are reported with their data.
    simstudy = _forking(monkeypatch)
    from studyrunner.errors import StopSignal

    monkeypatch.setattr(simstudy, "_dry_run", _session_like_dry_run(simstudy, tmp_path, {"SIM01"}, after="SIM02"))
    protocol = demo_protocol(tmp_path, {}, short=True, name="short")
    said = []
    with pytest.raises(StopSignal) as stopped:
        simulate_sessions(protocol, simulated_participants(3), tmp_path / "data", jobs=2, progress=said.append)
    assert stopped.value.signal_name == "SIGTERM"
    assert sorted(p.stem for p in tmp_path.glob("*.started")) == ["SIM01", "SIM02"]
    assert {p.stem: p.read_text() for p in tmp_path.glob("*.stopped")} == {
        "SIM01": "stopped by SIGTERM", "SIM02": "stopped by SIGTERM"}
    for pid in ("SIM01", "SIM02"):
        assert f"{pid}: aborted: stopped by SIGTERM; data kept in {tmp_path / pid}" in said, said
    assert not any("SIM03" in line and "aborted" in line for line in said), said


def test_a_participant_not_started_is_not_the_stop_the_study_ends_with(tmp_path, monkeypatch):
    # A worker handed SIM03 after SIM01's session was stopped reports "not started", and its result may
    # reach the parent first: the study must end with SIM01's SIGTERM, not a Ctrl-C of its own.
    import time

    simstudy = _forking(monkeypatch)
    from studyrunner.errors import StopSignal

    def dry_run(protocol, pid, data_dir):
        (tmp_path / f"{pid}.started").touch()
        if pid == "SIM01":  # stopped once SIM02 runs (the study's stop event set); its result comes last
            deadline = time.monotonic() + 20.0
            while not (tmp_path / "SIM02.started").exists() and time.monotonic() < deadline:
                time.sleep(0.01)
            simstudy._STOP.set()
            time.sleep(1.0)
            return simstudy.ParticipantRun(pid, "aborted", "stopped by SIGTERM", None, 1.0, stop_signal="SIGTERM")
        time.sleep(0.2)
        return simstudy.ParticipantRun(pid, "complete", None, None, 0.2)

    monkeypatch.setattr(simstudy, "_dry_run", dry_run)
    protocol = demo_protocol(tmp_path, {}, short=True, name="short")
    said = []
    with pytest.raises(StopSignal) as stopped:
        simulate_sessions(protocol, simulated_participants(3), tmp_path / "data", jobs=2, progress=said.append)
    assert stopped.value.signal_name == "SIGTERM"
    assert said == ["participant 1/3 SIM02 complete (0.2 s)", "participant 2/3 SIM03 not started (0.0 s)",
                    "participant 3/3 SIM01 aborted (1.0 s)"]


def test_an_idle_worker_does_nothing_on_a_stop_signal_and_can_receive_one(monkeypatch):
    import signal
    import threading

    import studyrunner.simstudy as simstudy
    from studyrunner.interrupts import STOP_SIGNALS, do_nothing

    saved = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    monkeypatch.setattr(simstudy, "_STOP", None)  # put back after the test (_worker_start sets it)
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGHUP, signal.SIGTERM})  # as a forkserver's child
    try:
        signal.signal(signal.SIGHUP, signal.SIG_IGN)  # nohup
        simstudy._worker_start(threading.Event())
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGINT) is signal.getsignal(signal.SIGTERM) is do_nothing
        assert not set(STOP_SIGNALS) & signal.pthread_sigmask(signal.SIG_BLOCK, set())
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for sig, handler in saved.items():
            signal.signal(sig, handler)


# What closing the terminal does to `simulate-study` where its workers come from a forkserver (a
# second thread runs, as the console's spinner on a terminal): SIGHUP to the whole process group.
_HANG_UP = """
import sys, threading, time
threading.Thread(target=time.sleep, args=(600,), daemon=True).start()
from studyrunner.cli.main import main
sys.exit(main(["simulate-study", sys.argv[1], "--participants", "3", "--jobs", "2", "--resamples", "10",
               "--out", sys.argv[2]]))
"""


@pytest.mark.slow  # two simulated demo sessions on the wall clock of their start: CI runs it (-m slow)
@pytest.mark.parametrize("name", ["SIGHUP", "SIGTERM"])  # a closed terminal; kill -TERM -- -PGID
def test_a_stop_signal_to_the_group_stops_the_running_sessions_and_leaves_no_process(tmp_path, name):
    import json
    import os
    import signal
    import subprocess
    import sys
    import time

    from session_procs import kill_marked, leftovers, new_marker

    root = Path(__file__).resolve().parents[2]
    marker, out = new_marker(), tmp_path / "sizing"
    env = {**os.environ, "R1_PROC_MARKER": marker, "PYTHONPATH": str(root), "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-c", _HANG_UP, str(root / "protocols" / "demo.yaml"), str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while len(list(out.glob("data/*/sub-SIM0[12]/*/session.json"))) < 2 and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        time.sleep(1.5)  # both workers inside their sessions, SIM03 handed out and waiting
        number = signal.Signals[name]
        os.killpg(proc.pid, number)
        _, err = proc.communicate(timeout=90)
        assert proc.returncode == 128 + number, err
        assert "Traceback" not in err and "Exception ignored" not in err and "Warning" not in err, err
        assert err.splitlines()[-1] == f"studyrunner: stopped by {name}"
        assert leftovers(marker) == []  # no worker, forkserver or resource tracker left behind
    finally:
        kill_marked(marker)
    sessions = {p.parts[-3]: json.loads(p.read_text()) for p in out.glob("data/*/sub-*/*/session.json")}
    assert set(sessions) == {"sub-SIM01", "sub-SIM02"}  # SIM03 never started
    for manifest in sessions.values():
        assert manifest["status"] == "aborted"
    for events in out.glob("data/*/sub-*/*/events.tsv"):
        assert f"\tsession_finished\tn/a\tstopped by {name}\t" in events.read_text()
