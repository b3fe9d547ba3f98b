"""Worker processes of the analysis (``analysis.parallel``): a stop signal ends them quietly."""
from __future__ import annotations

import os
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
