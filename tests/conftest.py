"""Helpers shared by the whole test suite.

The Lab Streaming Layer is confined to 127.0.0.1 for the whole suite here, at import
(``tests/lsl/lsl_loopback.py`` says how).

``children``: child Python processes that a test kills with a real SIGKILL (a crash
between a temp write and its rename, a crash in the middle of a trial, a writer killed
after its flush interval). Every child is killed and reaped when the test ends, whether
the test passed or not, so no test leaves a process behind.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Iterator, Mapping

import pytest

sys.path.append(os.path.join(os.path.dirname(__file__), "lsl"))
from lsl_loopback import use_loopback_lsl  # noqa: E402

use_loopback_lsl()  # before anything loads liblsl: every LSL outlet, inlet and resolve of the suite
# (and of the processes it starts, which inherit LSLAPICFG) stays on 127.0.0.1

if hasattr(signal, "SIGHUP") and signal.getsignal(signal.SIGHUP) is signal.SIG_IGN:
    # The suite run under nohup (or by a harness that ignores hang-ups): the sessions it starts would
    # inherit that, and a session started ignoring SIGHUP keeps ignoring it (studyrunner.interrupts),
    # so the tests that close a session's "terminal" would wait for nothing. Tests start from a terminal's state.
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    # The suite run as a background job of a non-interactive shell (`cmd &` in a script), which starts
    # it ignoring SIGINT: the Ctrl-C tests would send theirs to sessions and workers that ignore it. As
    # from a terminal, Python's own handler (the processes the tests start then take theirs as usual).
    signal.signal(signal.SIGINT, signal.default_int_handler)

CHILD_TIMEOUT_S = 20.0


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Test files holding a test marked ``long(seconds)`` come first, the longest first (each file's
    estimate is the sum of its ``long`` marks); the order within a file and of the other files is kept.

    With ``--dist loadfile`` pytest-xdist hands the files to its workers in this order: the slow
    stage of ``.ci/run`` then does not end with one worker on a file of minutes while the other idles
    (longest first is the classic schedule of the longest jobs first)."""
    weight: dict[str, float] = {}
    for item in items:
        mark = item.get_closest_marker("long")
        if mark is not None:
            weight[item.location[0]] = weight.get(item.location[0], 0.0) + float(mark.args[0])
    if weight:
        items.sort(key=lambda item: -weight.get(item.location[0], 0.0))  # stable


class ChildProcesses:
    """Starts ``python -c CODE ARGS...`` children and kills them like a crash would."""

    def __init__(self) -> None:
        self._children: list[subprocess.Popen] = []

    def spawn(self, code: str, *args: object, env: Mapping[str, str] | None = None) -> subprocess.Popen:
        """Start ``code`` in a fresh interpreter, stdout piped as text, unbuffered."""
        child_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        child = subprocess.Popen(
            [sys.executable, "-c", code, *map(str, args)],
            stdout=subprocess.PIPE,
            text=True,
            env=child_env,
        )
        self._children.append(child)
        return child

    @staticmethod
    def sigkill(child: subprocess.Popen, timeout_s: float = CHILD_TIMEOUT_S) -> int:
        """SIGKILL ``child`` (no handler, no cleanup runs in it), wait for it, return its code."""
        os.kill(child.pid, signal.SIGKILL)
        return child.wait(timeout=timeout_s)

    def reap(self) -> None:
        """Kill whatever is still running and wait for every child."""
        for child in self._children:
            if child.poll() is None:
                child.kill()
            child.wait()
            if child.stdout is not None:
                child.stdout.close()
        self._children.clear()


@pytest.fixture
def children() -> Iterator[ChildProcesses]:
    """Child processes for crash tests; all of them are reaped at teardown."""
    processes = ChildProcesses()
    try:
        yield processes
    finally:
        processes.reap()


@pytest.fixture
def tolerate_loop_stalls(monkeypatch):
    """Identification accepts gaps of up to 0.3 s in a calibration recorded on the wall clock, and the
    serial driver a firmware watchdog vent while commanding.

    For the whole-session tests paced by the wall clock (``-m paced``, ``-m wallclock``) that check something
    else (how EMG from a device or an LSL stream is recorded, the firmware in the loop): these
    shared machines now and then stall a process for 30-80 ms, and for up to 150 ms while they run
    at a third of their speed (a CI rehearsal's demo over the firmware in the loop, 2026-12-24),
    which no code avoids (the bare loop in ``benchmarks/bench_loop.py`` shows the same), and
    identification rightly refuses a recording with such a gap
    (``controller.identify.MAX_LATE_INTERVAL_S``, 30 ms). The rule itself is tested on recordings
    made in its own tests (``tests/controller``).
    """
    from controller import identify

    monkeypatch.setattr(identify, "MAX_LATE_INTERVAL_S", 0.3)
    # and a stall of 95 ms (the host loop's or the firmware's stand-in process) makes the firmware's
    # watchdog vent, which a session on the rig stops for; the rule is tested in tests/hardware/rigserial
    from hardware.rigserial.driver import SerialRig

    init = SerialRig.__init__

    def tolerant_init(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self._watchdog_expected = True

    monkeypatch.setattr(SerialRig, "__init__", tolerant_init)
