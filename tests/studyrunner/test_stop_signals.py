"""Every way out vents and leaves a resumable session (issue 11 items 2, 5, 6).

SIGINT (once or in a burst), SIGTERM, SIGHUP, an exception and a full disk, each on a
real ``studyrunner run`` process: the rig vented before the session is closed down,
the trial aborted with the reason, the manifest consistent (session aborted, no trial
running), the exact resume command printed, exit 3 (130 for SIGINT), no process left
(the guide display is forced on, so its child process exists). SIGKILL too must not
orphan the guide.
"""
from __future__ import annotations

import contextlib
import re
import resource
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from session_procs import (
    Studyrunner,
    kill_marked,
    leftovers,
    manifest,
    new_marker,
    running_trial,
    session_dir,
    shell_status,
    wait_for,
    write_protocol,
)

from data_schema.layout import LOCK_FILE
from studyrunner.cli.main import main
from studyrunner.errors import StopSignal

PRESSURE = {"id": "range", "kind": "pressure_range", "ceiling_kpa": 150, "ramp_rate_kpa_s": 25}
LONG_REST = {"id": "long", "kind": "rest", "duration_s": 3000}
SHORT_REST = {"id": "after", "kind": "rest", "duration_s": 2}


@pytest.fixture
def marker():
    value = new_marker()
    yield value
    kill_marked(value)


def _start(tmp_path: Path, marker: str, blocks=(PRESSURE, LONG_REST, SHORT_REST), **kwargs) -> Studyrunner:
    protocol = write_protocol(tmp_path, list(blocks))
    return Studyrunner(tmp_path, marker, ["run", str(protocol), "--participant", "S01", "--dry-run",
                                          "--data", str(tmp_path / "data")], **kwargs)


def _in_long_trial(tmp_path: Path, proc: Studyrunner) -> Path:
    """Wait until the long rest is recording and the guide child is up; return the session folder."""
    data = tmp_path / "data"
    session = wait_for(lambda: session_dir(data), proc, what="the session folder")
    wait_for(lambda: running_trial(session, "long"), proc, what="the long trial")
    wait_for(lambda: len(leftovers(proc.marker, wait_s=0)) >= 2, proc, what="the guide's process")
    return session


def _resume_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.startswith("to continue: studyrunner resume ")]
    assert len(lines) == 1, stderr
    return lines[0]


def _check_stopped(proc: Studyrunner, session: Path, marker: str, *, code: int, reason: str) -> None:
    assert shell_status(proc.wait()) == code, proc.stderr()
    err = proc.stderr()
    assert "Traceback" not in err
    assert "Exception ignored" not in err
    assert f"to continue: studyrunner resume {session.resolve()} --yes --no-display" == _resume_line(err)
    after = manifest(session)
    assert after.status == "aborted"
    assert [t.status for t in after.trials if t.status == "running"] == []
    long = next(t for t in after.trials if t.block_id == "long")
    assert long.status == "aborted"
    assert long.end_reason == reason
    tail = proc.stdout().rsplit("trial 2/3", 1)[1]           # what happened after the long trial began
    assert "SPY rig vented" in tail.split("SPY manifest saved: session aborted")[0]   # vented first
    assert leftovers(marker) == []


@pytest.mark.parametrize(("sig", "code", "reason"), [
    (signal.SIGTERM, 3, "stopped by SIGTERM"),
    (signal.SIGHUP, 3, "stopped by SIGHUP"),
    (signal.SIGINT, 130, "operator abort (Ctrl-C)"),
])
@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
def test_stop_signal_vents_aborts_and_resumes(tmp_path, marker, sig, code, reason):
    proc = _start(tmp_path, marker)
    session = _in_long_trial(tmp_path, proc)
    proc.send(sig)
    _check_stopped(proc, session, marker, code=code, reason=reason)


@pytest.mark.slow  # forty signals into a child process, a few seconds: CI runs it (-m slow)
def test_forty_sigints_end_with_the_resume_command(tmp_path, marker):
    proc = _start(tmp_path, marker)
    session = _in_long_trial(tmp_path, proc)
    for _ in range(40):
        proc.send(signal.SIGINT)
        time.sleep(0.004)
    _check_stopped(proc, session, marker, code=130, reason="operator abort (Ctrl-C)")


def test_sigkill_does_not_orphan_the_guide(tmp_path, marker):
    proc = _start(tmp_path, marker)
    _in_long_trial(tmp_path, proc)
    proc.send(signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL
    assert leftovers(marker) == []


def _importing_numpy(pid: int) -> bool:
    """True once the process has mapped numpy's core extension: it is then past its own handler's
    installation (``studyrunner.cli.main`` installs it before any heavy import). Before that it is
    still in the interpreter's start-up (``site``), where no program can catch a signal."""
    try:
        with open(f"/proc/{pid}/maps", encoding="utf-8", errors="replace") as maps:
            return "_multiarray_umath" in maps.read()
    except OSError:
        return False


@pytest.mark.parametrize("delay_s", [0.0, 0.3, 0.7])
def test_ctrl_c_while_starting_prints_one_line(tmp_path, marker, delay_s):
    proc = _start(tmp_path, marker, spy=False)   # python -m studyrunner: the real entry point
    # counted from numpy's import, not the process start: on a loaded machine the interpreter's own
    # start-up alone can take longer than a fixed delay
    wait_for(lambda: _importing_numpy(proc.pid), proc, what="numpy's import")
    time.sleep(delay_s)
    proc.send(signal.SIGINT)
    assert shell_status(proc.wait()) == 130, proc.stdout() + proc.stderr()
    # still starting: no session yet (the data folder itself may be made just before the signal
    # lands: one that arrived inside an import is delivered when the import is over)
    assert not list((tmp_path / "data").rglob("session.json"))
    assert proc.stderr().splitlines() == ["studyrunner: interrupted"]


def _rig_read_raises(monkeypatch, n: int, error) -> dict[str, int]:
    """The simulated rig's ``n``-th read raises ``error()``; returns the read counter."""
    from hardware.sim import SimulatedRig

    read, calls = SimulatedRig.read, {"n": 0}

    def failing_read(self, timeout_s=None):
        calls["n"] += 1
        if calls["n"] == n:
            raise error()
        return read(self, timeout_s)

    monkeypatch.setattr(SimulatedRig, "read", failing_read)
    return calls


def test_exception_mid_trial_vents_and_is_resumable(tmp_path, monkeypatch, capsys):
    from hardware.sim import SimulatedRig

    calls = _rig_read_raises(monkeypatch, 500, lambda: RuntimeError("a bug in the middle of a trial"))
    vents = []
    vent = SimulatedRig.vent
    monkeypatch.setattr(SimulatedRig, "vent", lambda self: (vents.append(calls["n"]), vent(self))[1])
    protocol = write_protocol(tmp_path, [PRESSURE, SHORT_REST])
    code = main(["run", str(protocol), "--participant", "E01", "--dry-run", "--no-display",
                 "--data", str(tmp_path / "data")])
    err = capsys.readouterr().err
    assert code == 3
    assert "session stopped: RuntimeError: a bug in the middle of a trial" in err
    session = Path(_resume_line(err).split("studyrunner resume ", 1)[1].split(" --")[0])
    assert 500 in vents
    after = manifest(session)
    assert after.status == "aborted"
    assert after.trials[0].status == "aborted"
    assert after.trials[0].end_reason == "RuntimeError: a bug in the middle of a trial"
    assert "Traceback" in (session / "events.tsv").read_text()   # for whoever fixes the bug
    monkeypatch.undo()
    assert main(["resume", str(session), "--no-display"]) == 0


# ------------------------------------------------------------------ full disk
@contextlib.contextmanager
def _small_disk(tmp_path: Path):
    """A 2 MB tmpfs (root) as the data folder: yields (data folder, preexec for the child, errno name)."""
    mount = tmp_path / "small"
    mount.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command for a 2 MB tmpfs")
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)],
                          capture_output=True, check=False)
    if made.returncode == 0:
        try:
            yield mount, None, "ENOSPC"
        finally:
            subprocess.run(["umount", "-l", str(mount)], check=False)
        return

    def limit_file_size():  # not root: files cannot grow past 2 MB (EFBIG instead of ENOSPC)
        resource.setrlimit(resource.RLIMIT_FSIZE, (2 * 1024 * 1024, 2 * 1024 * 1024))

    yield mount, limit_file_size, "EFBIG"


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
def test_full_disk_aborts_the_trial_and_stays_resumable(tmp_path, marker):
    with _small_disk(tmp_path) as (data, preexec, errno_name):
        if preexec is not None:
            pytest.skip("RLIMIT_FSIZE only bounds one file; the 2 MB tmpfs needs root")
        protocol = write_protocol(tmp_path, [PRESSURE, LONG_REST, SHORT_REST])
        proc = Studyrunner(tmp_path, marker, ["run", str(protocol), "--participant", "D01", "--dry-run",
                                              "--data", str(data)])
        assert proc.wait(timeout_s=180) == 3, proc.stderr()
        err = proc.stderr()
        session = session_dir(data)
        stopped = [line for line in err.splitlines() if line.startswith("session stopped: ")]
        assert len(stopped) == 1
        assert errno_name in stopped[0]
        assert re.search(r"/trials/002_long/(kin|emg)\.tsv failed", stopped[0])   # the file that filled it
        assert f"to continue: studyrunner resume {session} --yes --no-display" == _resume_line(err)
        assert "Traceback" not in err
        after = manifest(session)
        assert after.status == "aborted"
        long = next(t for t in after.trials if t.block_id == "long")
        assert long.status == "aborted"
        assert errno_name in long.end_reason
        assert [t.index for t in after.trials if t.status == "running"] == []
        assert (session / LOCK_FILE).stat().st_size < 64    # the reserve was given back and released
        assert leftovers(marker) == []


# ------------------------------------------------ a signal that breaks a compiled module's import
def _broken_import(name: str = "SIGTERM") -> ImportError:
    """What pybind11 (scipy.optimize._highspy) makes of a stop signal raised while it initialises."""
    try:
        try:
            raise StopSignal(name)
        except StopSignal as stop:
            raise ImportError("initialization failed") from stop
    except ImportError as error:
        return error


def test_a_signal_that_breaks_an_import_while_a_command_starts_is_that_signal(tmp_path, monkeypatch, capsys):
    import studyrunner.cli.run as run_command

    def run(args):
        raise _broken_import()

    monkeypatch.setattr(run_command, "run", run)
    protocol = write_protocol(tmp_path, [PRESSURE, SHORT_REST])
    code = main(["run", str(protocol), "--participant", "E01", "--dry-run", "--no-display",
                 "--data", str(tmp_path / "data")])
    assert code == 128 + signal.SIGTERM
    assert capsys.readouterr().err.splitlines() == ["studyrunner: stopped by SIGTERM"]


def test_a_signal_that_breaks_an_import_mid_trial_stops_the_session_resumably(tmp_path, monkeypatch, capsys):
    _rig_read_raises(monkeypatch, 300, lambda: _broken_import("SIGHUP"))
    protocol = write_protocol(tmp_path, [PRESSURE, SHORT_REST])
    code = main(["run", str(protocol), "--participant", "E02", "--dry-run", "--no-display",
                 "--data", str(tmp_path / "data")])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "Traceback" not in err
    session = Path(_resume_line(err).split("studyrunner resume ", 1)[1].split(" --")[0])
    after = manifest(session)
    assert after.status == "aborted"
    assert after.trials[0].status == "aborted"
    assert after.trials[0].end_reason == "stopped by SIGHUP"
    monkeypatch.undo()
    assert main(["resume", str(session), "--no-display"]) == 0


SIGNAL_IN_AN_IMPORT = '''
import builtins, sys, time
sys.path.insert(0, sys.argv[1])
from studyrunner.errors import StopSignal
from studyrunner.interrupts import StopSignals
with StopSignals():
    try:
        import sends_a_signal_while_imported
        time.sleep(5)
        print("not stopped", flush=True)
    except StopSignal as stop:
        print("module body finished:", getattr(builtins, "module_body_finished", False), flush=True)
        print("stopped", stop.signal_name, flush=True)
'''


def _import_sending_a_signal(folder: Path, rest_of_body: str) -> subprocess.CompletedProcess:
    """Run SIGNAL_IN_AN_IMPORT on a module whose body sends SIGTERM, runs ``rest_of_body``, then
    marks that it finished."""
    (folder / "sends_a_signal_while_imported.py").write_text(
        "import builtins, os, signal\nos.kill(os.getpid(), signal.SIGTERM)\n" + rest_of_body
        + "builtins.module_body_finished = True\n")
    return subprocess.run([sys.executable, "-c", SIGNAL_IN_AN_IMPORT, str(folder)], capture_output=True,
                          text=True, timeout=60, cwd=Path(__file__).resolve().parents[2], check=False)


def test_a_signal_inside_an_import_is_raised_once_the_import_has_finished(tmp_path):
    """Raised inside the import machinery a signal is turned into an ImportError or lost ("Exception
    ignored"): it waits until the import is done, then stops the command as usual."""
    done = _import_sending_a_signal(tmp_path, "total = sum(range(200_000))\n")
    assert done.stdout.splitlines() == ["module body finished: True", "stopped SIGTERM"], done.stdout + done.stderr
    assert done.stderr == ""


def test_a_signal_waits_for_an_import_stuck_for_two_seconds_at_most(tmp_path):
    """An import that does not finish (stuck on a lock) must not keep the stop waiting: after
    DEFER_MAX_S the signal is raised inside it."""
    started = time.monotonic()
    done = _import_sending_a_signal(tmp_path, "import time\nfor _ in range(100):\n    time.sleep(0.1)\n")
    assert done.stdout.splitlines() == ["module body finished: False", "stopped SIGTERM"], done.stdout + done.stderr
    assert time.monotonic() - started < 8.0  # the module body alone takes 10 s


@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")  # "Exception ignored in ..."
def test_a_second_different_signal_already_on_its_way_does_nothing_in_the_close_down():
    # A hang-up right behind a Ctrl-C (or the reverse): both arrive before the first one's handler
    # runs. With SIG_IGN as the close-down's "ignore", Python raised "Signal 2 ignored due to race
    # condition" (OSError) at the next bytecode of the close-down.
    from studyrunner.interrupts import STOP_SIGNALS, StopSignals

    both = {signal.SIGHUP, signal.SIGINT}
    saved = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, set())
    closed_down = []
    try:
        with pytest.raises(StopSignal) as stopped:
            with StopSignals():
                signal.pthread_sigmask(signal.SIG_BLOCK, both)
                # to this thread (pytest-xdist's worker has others, which a process-wide kill may pick)
                signal.pthread_kill(threading.get_ident(), signal.SIGHUP)
                signal.pthread_kill(threading.get_ident(), signal.SIGINT)
                assert both <= signal.sigpending()
                signal.pthread_sigmask(signal.SIG_UNBLOCK, both)  # both at once: SIGHUP's handler first
                time.sleep(1.0)
        for step in range(1000):  # the close-down: plenty of bytecode for a pending signal to land in
            closed_down.append(step)
        time.sleep(0.05)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for sig, handler in saved.items():
            signal.signal(sig, handler)
    assert stopped.value.signal_name == "SIGHUP"
    assert len(closed_down) == 1000


def test_a_signal_the_process_was_started_ignoring_stays_ignored():
    # nohup: the terminal's hang-up must not stop a session started to outlive it
    from studyrunner.interrupts import StopSignals

    saved = signal.getsignal(signal.SIGHUP)
    try:
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
        with StopSignals():
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_IGN
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, saved)
