"""Ask the operating system to let the loop hold its deadlines on a loaded machine.

DESIGN.md "The control loop" (issue 11, "A loop that holds on a loaded machine"):
the fixed-rate loop of Section III-A runs at 100 Hz on a lab computer that also
runs a screen, an EMG application and a recorder. Where it is permitted, the
loop's thread gets a real-time scheduling policy (``SCHED_FIFO`` at a modest
priority, so the kernel's own threads and anything an administrator set higher
still come first) and the process's memory is locked (``mlockall``), so no page
fault or time slice of another program lands in the middle of a tick.

Both are requests: an ordinary user usually has neither ``CAP_SYS_NICE`` /
``RLIMIT_RTPRIO`` nor an unlimited ``RLIMIT_MEMLOCK``. :func:`request_realtime`
never raises; it returns one line saying what it got and why not, which the
session logs as an event. :func:`release_realtime` puts the calling thread
back and unlocks memory (a process that hosts more than one session, such as
a test run, calls it at the end of each).

The policy is set with ``SCHED_RESET_ON_FORK``: threads and processes started
after the call (the guide display, a compiler) run at normal priority, so only
the thread that called :func:`request_realtime` (the loop's) is real-time. Call
it from the thread that will run the loop.

A thread of the same process that serves the loop (the stream writers) calls
:func:`follow_loop` when it starts. The loop needs the interpreter lock for
every tick; a writer at normal priority that holds the lock when another
program takes its core keeps the loop waiting until the scheduler gives the
writer its core back (tens of milliseconds on a busy machine: the late ticks of
issue 11). Following the loop at a lower real-time priority
(:data:`HELPER_PRIORITY`), no other program can take a writer's core while it
holds the lock, and the loop itself still comes first.

Work on the loop's thread that has no deadline (a trial's follow-up after its loop
has ended and the rig is vented: identification after a calibration takes seconds
of both cores' worth of numpy) runs inside :func:`normal_priority`: a real-time
thread that computes for seconds would hold a core from everything else at normal
priority (the guide's screen, the EMG application, on a rig a firmware's host).
"""
from __future__ import annotations

__all__ = ["request_realtime", "release_realtime", "follow_loop", "normal_priority", "RT_PRIORITY",
           "HELPER_PRIORITY"]

import contextlib
import ctypes
import ctypes.util
import os
import resource
from collections.abc import Iterator

RT_PRIORITY = 20
"""``SCHED_FIFO`` priority asked for (1-99): above every normal program, below
the kernel's interrupt threads (50) and the usual audio and watchdog threads."""

HELPER_PRIORITY = 10
"""``SCHED_FIFO`` priority of the threads that serve the loop (:func:`follow_loop`): below the loop's."""

_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4
_CAP_IPC_LOCK = 14
_saved_policy: tuple[int, int] | None = None
_loop_priority = 0
_memory_locked = False


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        return ctypes.CDLL(name, use_errno=True)
    except OSError:
        return None


def _has_capability(bit: int) -> bool:
    """True when the effective capability set holds ``bit`` (Linux ``/proc/self/status``)."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("CapEff:"):
                    return bool(int(line.split()[1], 16) >> bit & 1)
    except (OSError, ValueError, IndexError):
        return False
    return False


def _request_scheduler(priority: int) -> str:
    """Set SCHED_FIFO on the calling thread; one phrase saying what happened."""
    global _saved_policy, _loop_priority
    if not hasattr(os, "sched_setscheduler") or not hasattr(os, "SCHED_FIFO"):
        return "real-time scheduling not available on this system"
    try:
        previous = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except PermissionError:
        soft, _hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
        return (f"real-time scheduling not permitted (RLIMIT_RTPRIO {soft}, no CAP_SYS_NICE; "
                f"an administrator can allow it in /etc/security/limits.conf)")
    except OSError as error:
        return f"real-time scheduling refused ({error.strerror or error})"
    if _saved_policy is None:
        _saved_policy = previous
    _loop_priority = priority
    return f"SCHED_FIFO priority {priority}"


def _memlock_allowed() -> str | None:
    """None when locking all memory cannot run out of the lock limit, else why not."""
    soft, _hard = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft == resource.RLIM_INFINITY or _has_capability(_CAP_IPC_LOCK):
        return None
    return (f"memory not locked (RLIMIT_MEMLOCK {soft // 1024} KiB is smaller than the process; "
            f"locking would make later allocations fail)")


def _request_memlock() -> str:
    """``mlockall`` current and future pages (on fault where the kernel has it)."""
    global _memory_locked
    if _memory_locked:
        return "memory locked"
    refusal = _memlock_allowed()
    if refusal is not None:
        return refusal
    libc = _libc()
    if libc is None or not hasattr(libc, "mlockall"):
        return "memory not locked (no mlockall in the C library)"
    for flags in (_MCL_CURRENT | _MCL_FUTURE | _MCL_ONFAULT, _MCL_CURRENT | _MCL_FUTURE):
        if libc.mlockall(flags) == 0:
            _memory_locked = True
            return "memory locked"
    return f"memory not locked ({os.strerror(ctypes.get_errno())})"


def request_realtime(priority: int = RT_PRIORITY) -> str:
    """Ask for real-time scheduling of the calling thread and locked memory; never raises.

    Returns one line for the session's events, for example
    ``"real-time: SCHED_FIFO priority 20, memory locked"`` or
    ``"real-time: real-time scheduling not permitted (...); memory not locked (...)"``.
    """
    try:
        priority = int(priority)
        low, high = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        priority = min(max(priority, low), high)
    except (AttributeError, OSError, TypeError, ValueError):
        priority = RT_PRIORITY
    try:
        scheduler = _request_scheduler(priority)
    except Exception as error:  # noqa: BLE001 - a request must never stop a session
        scheduler = f"real-time scheduling not set ({type(error).__name__}: {error})"
    try:
        memory = _request_memlock()
    except Exception as error:  # noqa: BLE001
        memory = f"memory not locked ({type(error).__name__}: {error})"
    return f"real-time: {scheduler}, {memory}"


def follow_loop() -> None:
    """Give the calling helper thread ``SCHED_FIFO`` at :data:`HELPER_PRIORITY` (below the loop's
    priority) when the loop holds real-time scheduling (see the module docstring); otherwise, or
    when refused, nothing. Never raises."""
    if _saved_policy is None:
        return
    priority = max(1, min(HELPER_PRIORITY, _loop_priority - 1))
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0), os.sched_param(priority))
    except (OSError, AttributeError):
        pass


def release_realtime() -> None:
    """Undo :func:`request_realtime`: the thread's previous policy back, memory unlocked; never raises."""
    global _saved_policy, _memory_locked
    if _saved_policy is not None:
        policy, priority = _saved_policy
        try:
            os.sched_setscheduler(0, policy, os.sched_param(priority))
            _saved_policy = None
        except (OSError, AttributeError):
            pass
    if _memory_locked:
        libc = _libc()
        if libc is not None and libc.munlockall() == 0:
            _memory_locked = False


@contextlib.contextmanager
def normal_priority() -> Iterator[None]:
    """Run the block at normal priority when the calling thread is real-time, then put its policy
    back (see the module docstring); nothing changes for a thread at normal priority. Never raises
    for the scheduling itself."""
    try:
        policy, priority = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    except (OSError, AttributeError):
        yield
        return
    if policy & ~getattr(os, "SCHED_RESET_ON_FORK", 0) not in (os.SCHED_FIFO, os.SCHED_RR):
        yield
        return
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        yield
        return
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, os.sched_param(priority))
