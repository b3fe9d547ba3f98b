"""Dry runs of a study's protocols for many simulated participants at once (``studyrunner simulate-study``).

A lab sizes a study before anyone comes in: N simulated participants run the protocol
exactly as ``studyrunner run --dry-run`` would (each its own session folder under
``data_dir``, its own calibration and identification, its own pseudo-randomised order), in
``jobs`` worker processes. With several protocols (study 1's small-pouch and large-pouch
sessions, say) each participant runs them one after another, in the order given, in one
worker, as a person comes in for one session after the other. A participant's simulated
person and trial order are functions of its id and the protocol, so the data do not depend
on ``jobs`` or on which worker ran whom. Nothing here prints: ``progress`` gets one line per
participant as each finishes.
"""
from __future__ import annotations

__all__ = ["ParticipantRun", "default_jobs", "simulate_sessions", "simulated_participants"]

import contextlib
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from .errors import StopSignal, StudyRunnerError
from .interrupts import STOP_SIGNALS, StopSignals, do_nothing, exit_code

MAX_PARTICIPANTS = 500
"""More simulated participants than any study sizing needs (and than a disk wants)."""


@dataclass(frozen=True)
class ParticipantRun:
    """How one simulated participant's session ended."""

    participant_id: str
    status: str
    """``complete``, ``aborted`` (with ``reason``), ``failed`` (the worker raised) or ``not started``
    (the study stopped before a worker began it)."""
    reason: str | None
    path: str | None
    wall_s: float
    stop_signal: str | None = None
    """The signal that stopped it (``SIGINT`` for Ctrl-C, ``SIGTERM``, ``SIGHUP``), when one did."""

    @property
    def interrupted(self) -> bool:
        """The session was stopped by Ctrl-C or a stop signal: the study stops with it."""
        return self.stop_signal is not None

    def stop_error(self) -> KeyboardInterrupt:
        """What the study stops with after this session: the signal that stopped it, as the command line."""
        if self.stop_signal in (None, "SIGINT"):
            return KeyboardInterrupt()
        return StopSignal(self.stop_signal)


def default_jobs() -> int:
    """One worker per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def simulated_participants(n: int, prefix: str = "SIM") -> list[str]:
    """``SIM01 .. SIMnn``: ids of letters and digits only, as every participant id."""
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_PARTICIPANTS:
        raise StudyRunnerError(f"--participants must be a whole number from 1 to {MAX_PARTICIPANTS}, got {n!r}")
    width = max(2, len(str(n)))
    return [f"{prefix}{i:0{width}d}" for i in range(1, n + 1)]


def _dry_run(protocol: str, participant_id: str, data_dir: str) -> ParticipantRun:
    """One participant's dry run on virtual time (in a worker process, or in this one)."""
    from .session import RunOptions, start_session  # a spawned worker imports the runner here

    started = time.perf_counter()
    try:
        outcome = start_session(Path(protocol), participant_id,
                                RunOptions(data_dir=Path(data_dir), dry_run=True, display=False))
    except StudyRunnerError as error:
        return ParticipantRun(participant_id, "failed", str(error), None, time.perf_counter() - started)
    return ParticipantRun(participant_id, outcome.status, outcome.reason, str(outcome.path),
                          time.perf_counter() - started)


_STOP: Any = None
"""In a worker: the study's "stop" event (a ``multiprocessing`` Event), set by the parent when it
stops and by a worker whose session was stopped."""


def _worker_start(stop: Any) -> None:
    """Initializer of every worker: the parent's stop event; stop signals do nothing while idle.

    A terminal sends Ctrl-C and its hang-up to every process of the command. An idle worker
    leaves the stop to the parent, which ends the pool in order: with the parent's or Python's
    own handlers it raised in the pool's queue read and printed a traceback, and one that died
    instead would break the pool, whose clean-up then waits on the workers still closing their
    sessions down. While a worker runs a session, the session's own
    :class:`~studyrunner.interrupts.StopSignals` takes over (:func:`_participant`).
    """
    global _STOP
    _STOP = stop
    for number in STOP_SIGNALS:
        if signal.getsignal(number) is not signal.SIG_IGN:  # one the command was started ignoring (nohup) stays so
            signal.signal(number, do_nothing)
    if hasattr(signal, "pthread_sigmask"):  # a forkserver's child has them blocked (_start_helpers)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


def _not_started(participant_id: str) -> ParticipantRun:
    """The run of a participant a worker was handed after the study's stop: the stop itself is the
    run of the session it stopped (whose result may reach the parent after this one)."""
    return ParticipantRun(participant_id, "not started", "the study was stopped before this participant began",
                          None, 0.0)


def _participant(protocols: tuple[str, ...], participant_id: str, data_dir: str) -> list[ParticipantRun]:
    """One participant's sessions, one per protocol in order; none after one that was interrupted.

    Each session runs under :class:`~studyrunner.interrupts.StopSignals`, as under the command
    line: a stop signal vents, aborts the trial and leaves the session resumable, with the
    signal as its reason, and the run records which signal it was. Once a session was stopped
    so, or the parent stopped the study, the study's stop event (``_STOP``) is set and no worker
    starts another participant: a process pool hands the next participant to a worker before
    the parent knows, so cancelling what has not been handed out is not enough.
    """
    in_worker = _STOP is not None
    runs: list[ParticipantRun] = []
    for protocol in protocols:
        if in_worker and _STOP.is_set():
            return runs or [_not_started(participant_id)]
        with StopSignals() as signals:  # in this process (jobs=1) too: SIGTERM must stop the study, not the session
            runs.append(_dry_run(protocol, participant_id, data_dir))
        if signals.received is not None:  # later signals do nothing, as in an idle worker
            runs[-1] = replace(runs[-1], stop_signal=signals.received.name)
        if runs[-1].interrupted:
            if in_worker:
                _STOP.set()
            break
    return runs


def _interrupt_workers(pool: ProcessPoolExecutor, signum: int) -> None:
    """``signum`` to every live worker: their sessions stop as the command did (vented, resumable).

    For a stop that reached this process alone (``kill -TERM``); after a terminal's Ctrl-C or
    hang-up the workers already have the same signal, and a second of it changes nothing. An
    idle worker ignores it (:func:`_worker_start`). The pool's processes are not public API:
    without them the running sessions finish first.
    """
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        if process.is_alive() and process.pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(process.pid, signum)


def _context() -> multiprocessing.context.BaseContext:
    """Fork when nothing else runs in this process (no re-import), else a fresh interpreter."""
    methods = multiprocessing.get_all_start_methods()
    if "fork" in methods and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


_HELPERS_SHIELDED = (signal.SIGHUP, signal.SIGTERM)


def _start_helpers(context: multiprocessing.context.BaseContext) -> None:
    """Start multiprocessing's own helper processes with SIGHUP and SIGTERM blocked (they keep the mask).

    The resource tracker (for the stop event's semaphore) and the forkserver (when the workers
    come from one) otherwise die with the command's process group on a terminal's hang-up or a
    ``kill -TERM`` of the group: the tracker's replacement prints tracebacks, and a dead
    forkserver, which reports the workers' exits, makes the pool take its workers for gone and
    leave one still closing its session down behind. Shielded, they live exactly as long as
    the command (each ends when the command's end closes its pipe). Signals that arrive
    meanwhile wait until the mask is restored. The workers unblock them (:func:`_worker_start`).
    """
    from multiprocessing import forkserver, resource_tracker

    if not hasattr(signal, "pthread_sigmask"):
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, _HELPERS_SHIELDED)
    try:
        resource_tracker.ensure_running()
        if context.get_start_method() == "forkserver":
            signal.pthread_sigmask(signal.SIG_BLOCK, _HELPERS_SHIELDED)  # the tracker's start unblocks SIGTERM
            forkserver.ensure_running()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _ended(futures: list) -> list[list[ParticipantRun]]:
    """The results of the participants among ``futures`` that ran to an end (a shut-down pool's)."""
    return [f.result() for f in futures if f.done() and not f.cancelled() and f.exception() is None]


def simulate_sessions(protocols: Path | Sequence[Path], participants: list[str], data_dir: Path, *,
                      jobs: int | None = None,
                      progress: Callable[[str], None] | None = None) -> list[ParticipantRun]:
    """Dry-run ``protocols`` for every id in ``participants`` into ``data_dir``.

    ``protocols``: one protocol or several, which each participant runs in the given order.
    Returns one :class:`ParticipantRun` per session, in id order and, within an id, protocol order.
    ``jobs`` worker processes (default :func:`default_jobs`; 1 runs them one after another in
    this process). A participant whose session stops early is reported, not raised: the others
    go on. Every protocol is checked once, here, before any worker starts.
    """
    from data_schema.protocol_io import load_protocol

    paths = (protocols,) if isinstance(protocols, str | Path) else tuple(protocols)
    if not paths:
        raise StudyRunnerError("simulate-study needs at least one protocol")
    for path in paths:
        load_protocol(path)  # a bad protocol is one clear error (ProtocolError), not one per worker
    workers = default_jobs() if jobs is None else jobs
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise StudyRunnerError(f"--jobs must be a positive number of worker processes, got {jobs!r}")
    args = [(tuple(str(p) for p in paths), pid, str(data_dir)) for pid in participants]
    tally = _Tally(paths, len(participants), progress or (lambda message: None))
    if workers == 1 or len(participants) == 1:
        for call in args:
            tally.finished(_participant(*call))
    else:
        _run_in_pool(args, min(workers, len(participants)), tally)
    return [run for pid in participants for run in tally.runs[pid]]


class _Tally:
    """The participants' runs as they end, one progress line each (and one per stopped session)."""

    def __init__(self, paths: tuple, n_participants: int, say: Callable[[str], None]) -> None:
        self.paths, self.n, self.say = paths, n_participants, say
        self.runs: dict[str, list[ParticipantRun]] = {}

    def finished(self, sessions: list[ParticipantRun]) -> None:
        self.report(sessions)
        if sessions[-1].interrupted:  # a stop (Ctrl-C, SIGTERM, SIGHUP) ended that session: the study ends with it
            raise sessions[-1].stop_error()

    def report(self, sessions: list[ParticipantRun]) -> None:
        pid, paths = sessions[0].participant_id, self.paths
        self.runs[pid] = sessions
        wall = sum(r.wall_s for r in sessions)
        if all(r.status == "complete" for r in sessions) and len(sessions) == len(paths):
            status = "complete"
        elif len(paths) == 1:
            status = sessions[0].status
        else:
            status = "; ".join(f"{Path(p).stem} {r.status}" for p, r in zip(paths, sessions, strict=False))
        self.say(f"participant {len(self.runs)}/{self.n} {pid} {status} ({wall:.1f} s)")
        for run in sessions:
            if run.status != "complete" and run.path is not None:
                self.say(f"{pid}: {run.status}: {run.reason}; data kept in {run.path}")


def _run_in_pool(args: list[tuple], workers: int, tally: _Tally) -> None:
    """Each participant on one of ``workers`` processes; a stop or a failure ends them all in order."""
    context = _context()
    _start_helpers(context)
    stop = context.Event()
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_worker_start,
                               initargs=(stop,))
    submitted = [pool.submit(_participant, *call) for call in args]
    try:
        pending = set(submitted)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in sorted(done, key=submitted.index):  # in id order, as with one process
                tally.finished(future.result())
    except BaseException as error:  # Ctrl-C, a stop signal or a worker's failure: nobody else starts
        stop.set()
        if isinstance(error, KeyboardInterrupt):
            _interrupt_workers(pool, exit_code(error) - 128)  # the signal behind it (SIGINT for Ctrl-C)
        pool.shutdown(wait=True, cancel_futures=True)
        for sessions in _ended(submitted):  # how the sessions still running ended (stopped: resumable)
            if sessions[0].participant_id not in tally.runs:
                tally.report(sessions)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
