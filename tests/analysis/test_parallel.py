"""Worker processes of the analysis (``analysis.parallel``): a stop signal ends them quietly."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from analysis.parallel import InProcess, quiet_worker, resolve_jobs, worker_pool

# The command line's situation: a parent with a pool of idle workers, Ctrl-C from the terminal
# (SIGINT to the whole process group). Each idle worker used to raise KeyboardInterrupt in its
# queue read and print a traceback.
_CTRL_C = textwrap.dedent("""
    import os, signal, sys, time
    from analysis.parallel import worker_pool
    with worker_pool(2) as pool:
        pids = {pool.submit(os.getpid).result() for _ in range(8)}
        print("workers", len(pids), flush=True)
        try:
            os.killpg(os.getpgid(0), signal.{sig})
            time.sleep(10)
        except KeyboardInterrupt:
            print("parent interrupted", flush=True)
    print("pool shut down", flush=True)
""")


def _run_group(sig: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    return subprocess.run([sys.executable, "-c", _CTRL_C.replace("{sig}", sig)], capture_output=True, text=True,
                          timeout=60, start_new_session=True, env=env)


@pytest.mark.skipif(not hasattr(os, "killpg"), reason="needs process groups (POSIX)")
def test_ctrl_c_to_the_group_leaves_no_worker_traceback():
    started = time.monotonic()
    run = _run_group("SIGINT")
    assert "Traceback" not in run.stderr, run.stderr
    assert run.stderr == ""
    assert "parent interrupted" in run.stdout and "pool shut down" in run.stdout, run.stdout
    assert time.monotonic() - started < 30  # the parent does not wait out its 10 s sleep's successors


def test_quiet_worker_gives_the_stop_signals_their_default_action():
    saved = {name: signal.getsignal(getattr(signal, name)) for name in ("SIGINT", "SIGTERM", "SIGHUP")}
    try:
        for name in saved:
            signal.signal(getattr(signal, name), lambda *_: None)
        quiet_worker()
        assert all(signal.getsignal(getattr(signal, name)) is signal.SIG_DFL for name in saved)
    finally:
        for name, handler in saved.items():
            signal.signal(getattr(signal, name), handler)


def test_one_job_runs_in_this_process_when_the_result_is_asked_for():
    calls = []
    with worker_pool(1) as pool:
        assert isinstance(pool, InProcess)
        future = pool.submit(calls.append, 1)
        assert calls == []
        future.result()
        assert calls == [1]
    assert resolve_jobs(1) == 1


def test_quiet_worker_leaves_a_signal_the_process_ignores_ignored():
    # nohup (or a background job) starts the command with SIGHUP ignored: its workers keep ignoring it
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})  # as a child of simulate-study's forkserver
    try:
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
        quiet_worker()
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
        assert signal.SIGTERM not in signal.pthread_sigmask(signal.SIG_BLOCK, set())
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for sig, handler in saved.items():
            signal.signal(sig, handler)


# A second thread makes the pool use the forkserver, which imports the analysis (seconds) before
# it protects itself from Ctrl-C; Ctrl-C to the group meanwhile printed the server's traceback.
# The watcher follows the server's SIGINT disposition (in /proc): Python's handler once its
# interpreter is up, then (the fix) the default action while it imports the analysis, then
# ignored while it serves. It sends Ctrl-C in the default phase, or, when there is none, once
# the server ignores it; the test needs the default phase and no traceback.
_CTRL_C_FORKSERVER = textwrap.dedent("""
    import os, re, signal, threading, time
    from analysis.parallel import worker_pool

    def sigint_state(pid):
        status = open(f"/proc/{pid}/status").read()
        bit = 1 << (signal.SIGINT - 1)
        caught, ignored = (int(re.search(name + r":\\s*([0-9a-f]+)", status).group(1), 16) & bit
                           for name in ("SigCgt", "SigIgn"))
        return "caught" if caught else "ignored" if ignored else "default"

    def server():
        for pid in filter(str.isdigit, os.listdir("/proc")):
            try:
                if (b"forkserver" in open(f"/proc/{pid}/cmdline", "rb").read()
                        and f"PPid:\\t{os.getpid()}\\n" in open(f"/proc/{pid}/status").read()):
                    return pid
            except OSError:
                pass

    def watch():
        seen = []
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and seen[-2:] != ["caught", "default"] and "ignored" not in seen:
            pid = server()
            try:
                state = sigint_state(pid) if pid else None
            except OSError:
                state = None
            if state and (not seen or seen[-1] != state):
                seen.append(state)
            time.sleep(0.002)
        print("phases", " ".join(seen), flush=True)
        os.killpg(os.getpgid(0), signal.SIGINT)

    threading.Thread(target=watch, daemon=True).start()
    try:
        with worker_pool(2) as pool:
            assert type(pool._mp_context).__name__ == "ForkServerContext", pool._mp_context
            futures = [pool.submit(os.getpid) for _ in range(4)]
            time.sleep(10)
    except KeyboardInterrupt:
        print("parent interrupted", flush=True)
""")


@pytest.mark.skipif(not os.path.isdir("/proc") or not hasattr(os, "killpg"),
                    reason="needs process groups and /proc (Linux)")
def test_ctrl_c_while_the_forkserver_imports_the_analysis_leaves_no_traceback():
    env = {**os.environ, "PYTHONPATH": os.getcwd(), "MPLBACKEND": "Agg"}
    run = subprocess.run([sys.executable, "-c", _CTRL_C_FORKSERVER], capture_output=True, text=True, timeout=60,
                         start_new_session=True, env=env)
    assert re.search(r"^phases (default )?caught default$", run.stdout, re.M), run.stdout + run.stderr  # quiet importing
    assert "Traceback" not in run.stderr, run.stderr
    assert "parent interrupted" in run.stdout, run.stdout + run.stderr


# A Ctrl-C that reaches the forkserver while its interpreter starts (Python's handler already set,
# the analysis not yet imported): the server used to print "Fatal Python error: init_import_site" or
# a KeyboardInterrupt traceback. Started with the stop signals blocked, it ends quietly by the signal.
_CTRL_C_STARTING_FORKSERVER = textwrap.dedent("""
    import os, re, signal, sys, threading, time
    from multiprocessing import forkserver
    from analysis import parallel

    threading.Thread(target=time.sleep, args=(60,), daemon=True).start()  # the forkserver context
    context = parallel._context()
    assert context.get_start_method() == "forkserver", context
    parallel._start_forkserver(context)
    pid = forkserver._forkserver._forkserver_pid
    bit = 1 << (signal.SIGINT - 1)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:  # until Python's own SIGINT handler is installed in the server
        status = open(f"/proc/{pid}/status").read()
        if int(re.search(r"SigCgt:\\s*([0-9a-f]+)", status).group(1), 16) & bit:
            break
        time.sleep(0.001)
    blocked = bool(int(re.search(r"SigBlk:\\s*([0-9a-f]+)", status).group(1), 16) & bit)
    os.kill(pid, signal.SIGINT)
    _, wait_status = os.waitpid(pid, 0)
    print("blocked at start-up", blocked, "ended by", os.WTERMSIG(wait_status) if os.WIFSIGNALED(wait_status) else
          f"exit {os.WEXITSTATUS(wait_status)}", flush=True)
""")


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads the forkserver's signal state in /proc (Linux)")
def test_ctrl_c_while_the_forkserver_starts_ends_it_quietly():
    env = {**os.environ, "PYTHONPATH": os.getcwd(), "MPLBACKEND": "Agg"}
    run = subprocess.run([sys.executable, "-c", _CTRL_C_STARTING_FORKSERVER], capture_output=True, text=True,
                         timeout=60, env=env)
    assert run.stdout.strip() == f"blocked at start-up True ended by {int(signal.SIGINT)}", run.stdout + run.stderr
    assert run.stderr == "", run.stderr
