"""One trial on the rig: the fixed-rate tick of DESIGN.md, recorded as it runs.

Per tick (:class:`TrialTick`): read the rig, check the sample, compute the
target and the pressure (the step's law), clamp it, command it, hand the
values to the display and the stream writers (which never block), and read
the EMG block with times from the device counter (:class:`EMGRecorder`).
Whatever ends the trial (its duration, the step finishing, a safety fault,
Ctrl-C, a bug), the rig is vented first, then the sidecar written
(:func:`build_sidecar`), so the data so far is always kept.

Work that belongs to a trial's outcome (identifying the models after a
calibration, confirming a pressure range, computing MVC values) runs in
``finalize`` (:func:`run_finalize`) before the trial is marked complete: if
it fails or is interrupted, the trial is aborted (or left running by a
crash) and a resume runs it again, so a complete trial always has its
follow-up results.
"""
from __future__ import annotations

__all__ = ["TrialRunner", "TrialData", "TrialTick", "EMGRecorder", "TrialEnd", "build_sidecar",
           "run_finalize", "Finalize", "report_display_problem"]

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from data_schema.channels import EMG_TIME_COLUMNS, KIN_UNITS
from data_schema.display_settings import DisplayTiming
from data_schema.layout import timestamp_iso
from data_schema.rig import ParticipantTask, RigSample
from data_schema.session import LoopTiming, PlannedTrial, Segment, TrialRecord, TrialSidecar
from hardware.base import EMGSource, Rig
from hardware.errors import HardwareError

from .clock import Clock
from .emgsync import clock_map_for, strictly_increasing
from .errors import OperatorAbort, SafetyError, StudyRunnerError, TrialAborted
from .loop import LoopStats, run_fixed_rate
from .observer import LiveStatus, RunObserver
from .realtime import normal_priority
from .safety import PressureLimiter, SensorWatch
from .steps import Step
from .storage.store import SessionStore
from .storage.streams import StreamWriter
from .storage.trial_writer import TrialWriter, abort_reason

if TYPE_CHECKING:
    from .lsl_outlets import SessionOutlets
    from .steering import Steering

LIVE_EVERY_S = 0.25
EMG_DRAIN_S = 0.2
"""On a real clock, how long a trial's end waits for its last EMG samples to arrive."""
VIRTUAL_EMG_READ_S = 0.1
"""On a virtual clock (a dry run), the EMG is read every this many seconds of loop time, not every
tick: the rows are the same samples (the simulated device delivers everything taken up to the
last tick), and a read's fixed cost, paid 100 times a second, was a quarter of a dry run's time.
A device on the wall clock is read every tick, so a stall is seen within one."""


class Display(Protocol):
    """What the trial needs of the participant's screen (``studyrunner.display``)."""

    def show(self, target_deg: float, theta_deg: float, tolerance_deg: float = math.nan,
             dwell_fraction: float = math.nan) -> None: ...

    def countdown(self, kind: str) -> float: ...

    def begin_trial(self, kind: str, task: ParticipantTask, details: dict, duration_s: float) -> None: ...

    def end_trial(self) -> DisplayTiming | None: ...

    def message(self, text: str) -> None: ...

    def problem(self) -> str | None: ...


@dataclass
class TrialData:
    """What a trial recorded, for its ``finalize`` step (kept in memory only when asked)."""

    record: TrialRecord
    writer: TrialWriter
    results: dict
    t_s: np.ndarray = field(default_factory=lambda: np.empty(0))
    u_kpa: np.ndarray = field(default_factory=lambda: np.empty(0))
    theta_deg: np.ndarray = field(default_factory=lambda: np.empty(0))
    emg_mv: np.ndarray | None = None


Finalize = Callable[[TrialData], "dict | None"]


@dataclass
class TrialEnd:
    """How the recording ended: ``complete`` or ``aborted`` with the reason, and the loop's timing."""

    status: str = "complete"
    reason: str = "completed"
    stats: LoopStats | None = None

    def abort(self, reason: str, error: BaseException) -> None:
        self.status, self.reason = "aborted", reason
        self.stats = getattr(error, "loop_stats", None)


class EMGRecorder:
    """Reads the EMG source's new block each tick, times from the device's own clock (DESIGN.md).

    A counter device's sample ``i`` is mapped onto the loop clock by
    :class:`~studyrunner.emgsync.CounterClockMap` (drift fitted), an LSL stream's
    samples by their own timestamps (:class:`~studyrunner.emgsync.SourceClockMap`),
    never by arrival time. Each ``emg.tsv`` row is ``t`` (seconds since the trial's
    first tick), the device's ``sample_index`` and ``source_time_s``, then the muscles
    (``data_schema.channels.EMG_TIME_COLUMNS``); ``clock()`` says how ``t`` was derived.
    """

    __slots__ = ("source", "_append", "_push", "_now", "_mapper", "_min_step_s", "last_t", "rows", "_kept",
                 "_width", "_until_s", "_stamped")

    def __init__(self, source: EMGSource, writer: StreamWriter, clock: Clock, *, keep: bool,
                 outlets: SessionOutlets | None = None):
        self.source = source
        self._append = writer.append_block
        self._push = outlets.push_emg if outlets is not None and outlets.emg_channels else None
        self._now = clock.now
        self._mapper = clock_map_for(source, clock.now)
        self._min_step_s = 0.1 / source.rate_hz
        self._width = len(EMG_TIME_COLUMNS)
        self._until_s: float | None = None
        self._stamped = getattr(source, "clock_kind", "counter") != "counter"
        """The source stamps each sample (LSL): a block's own times may step back, not only at its start."""
        self.last_t = -math.inf
        self.rows = 0
        self._kept: list[np.ndarray] | None = [] if keep else None

    def read(self, t0: float) -> None:
        """Append whatever the device has delivered since the last call."""
        first, block = self.source.read_available()
        n = block.shape[0]
        if not n:
            return
        mapper = self._mapper
        mapper.observe(first + n - 1, self._now())
        rows = np.empty((n, block.shape[1] + self._width))
        times = rows[:, 0]
        np.subtract(mapper.host_times(first, n), t0, out=times)
        if self._stamped or times[0] <= self.last_t:  # a refit, or a sender's stamps, may step back
            strictly_increasing(times, self.last_t, self._min_step_s)
        self.last_t = times[-1]
        index = rows[:, 1]
        index[:] = np.arange(first, first + n)
        if self._stamped:
            rows[:, 2] = mapper.source_times(first, n)
        else:
            np.divide(index, self.source.rate_hz, out=rows[:, 2])
        rows[:, self._width:] = block
        if self._until_s is not None and times[-1] > self._until_s:  # taken after the trial's last tick
            n = int(np.searchsorted(times, self._until_s, side="right"))
            rows, block = rows[:n], block[:n]
            if not n:
                return
        self._append(rows)
        if self._push is not None:
            self._push(rows)
        self.rows += n
        if self._kept is not None:
            self._kept.append(block)

    def drain(self, t0: float, end_s: float, *, wait_s: float, poll_s: float = 0.002) -> None:
        """Read once more, and on a real clock keep reading for up to ``wait_s`` until the samples
        taken up to ``end_s`` (the last tick, where the simulated source ends too) have arrived:
        a device delivers them a few milliseconds after they were taken. Samples taken after
        ``end_s`` are not the trial's and are not recorded."""
        self._until_s = end_s + 0.5 / self.source.rate_hz  # what comes later is after the trial
        self.read(t0)
        deadline = time.monotonic() + wait_s
        while self.last_t < end_s - 1.5 / self.source.rate_hz and time.monotonic() < deadline:
            time.sleep(poll_s)
            self.read(t0)

    def kept_mv(self) -> np.ndarray | None:
        return np.vstack(self._kept) if self._kept else None

    def clock(self, t0: float) -> dict:
        """``trial.json`` ``emg_clock``: the rule from ``source_time_s`` to ``t`` and its parameters."""
        return self._mapper.describe(t0)


class TrialTick:
    """One tick of DESIGN.md's control loop, called by :func:`~studyrunner.loop.run_fixed_rate`.

    Holds what the tick needs between calls (the last command, counters, the
    optional in-memory copy of t, u and theta) as attributes; ``t0`` is set
    right before the loop starts. Returns False once the step has finished.
    """

    __slots__ = ("rig", "step", "clock", "emg", "live", "clamp", "show", "append", "push", "period_s", "watch",
                 "t0", "t0_session_s", "t0_lsl_s", "last_u", "next_live", "overruns", "ticks", "t", "kept", "steer",
                 "emg_every")

    def __init__(self, *, rig: Rig, step: Step, limiter: PressureLimiter, clock: Clock, rate_hz: float,
                 kin: StreamWriter, emg: EMGRecorder | None, display: Display, keep_signals: bool,
                 live: Callable[[float, RigSample, float, int], None], outlets: SessionOutlets | None = None,
                 steer: Callable[[float], None] | None = None):
        self.rig, self.step, self.clock, self.emg, self.live = rig, step, clock, emg, live
        self.steer = steer
        """The operator's steering, given the trial time each tick; it raises OperatorAbort to abort."""
        self.clamp = limiter.clamp
        self.show = display.show
        self.append = kin.append
        self.push = outlets.push_kin if outlets is not None else None
        self.period_s = 1.0 / rate_hz
        self.emg_every = 1 if clock.realtime else max(1, round(VIRTUAL_EMG_READ_S * rate_hz))
        """Ticks between EMG reads: every tick on a real clock (``VIRTUAL_EMG_READ_S`` on a virtual one)."""
        self.watch = SensorWatch(rate_hz)
        self.t0 = 0.0
        self.t0_session_s: float | None = None
        self.t0_lsl_s: float | None = None
        self.last_u = 0.0
        self.next_live = 0.0
        self.overruns = 0
        self.ticks = 0
        self.t = 0.0
        self.kept: tuple[list[float], list[float], list[float]] | None = ([], [], []) if keep_signals else None

    def __call__(self, k: int, t_due: float) -> bool:
        rig, step = self.rig, self.step
        now = self.clock.now()
        if self.steer is not None:  # an abort from the console ends the trial here, as Ctrl-C would
            self.steer(now - self.t0)
        overrun = 1 if now - t_due > self.period_s else 0
        sample = rig.read()
        t = now - self.t0
        self.watch.check(sample, self.last_u)
        theta = sample.theta_deg
        target = step.target(t, theta)
        rig.cue(target, step.task)
        u = step.command(theta, target, t)
        if step.fault:
            raise SafetyError("control law received a non-finite angle or target")
        u = self.clamp(u)
        p_flex_cmd, p_ext_cmd = rig.command(u)  # any exception up to here: the loop's on_stop vents
        self.last_u = u
        self.show(target, theta, step.tolerance_deg, step.dwell_fraction)
        inv, filt, rho = step.signals
        row = (t, sample.seq, target, theta, u, p_flex_cmd, p_ext_cmd, sample.p_flex_kpa,
               sample.p_ext_kpa, sample.torque_nm, inv, filt, rho, overrun, sample.flags)
        self.append(row)
        if self.push is not None:
            self.push(row)
        if self.emg is not None and self.ticks % self.emg_every == 0:
            self.emg.read(self.t0)
        if self.kept is not None:
            self.kept[0].append(t)
            self.kept[1].append(u)
            self.kept[2].append(theta)
        self.overruns += overrun
        self.ticks += 1
        self.t = t
        if t >= self.next_live:
            self.next_live = t + LIVE_EVERY_S
            self.live(t, sample, target, self.overruns)
        return not step.finished(t)

    def trial_data(self, record: TrialRecord, writer: TrialWriter, results: dict) -> TrialData:
        """What ``finalize`` sees: the results so far and the signals kept in memory."""
        t_s, u_kpa, theta_deg = self.kept if self.kept is not None else ([], [], [])
        return TrialData(record=record, writer=writer, results=results, t_s=np.asarray(t_s),
                         u_kpa=np.asarray(u_kpa), theta_deg=np.asarray(theta_deg),
                         emg_mv=self.emg.kept_mv() if self.emg is not None else None)


def run_finalize(finalize: Finalize | None, data: TrialData, end: TrialEnd) -> None:
    """Run a complete trial's follow-up work; its ``TrialAborted`` turns the trial aborted.

    It runs at normal priority (``realtime.normal_priority``): the loop has ended, nothing in
    it has a deadline, and identification computes for seconds."""
    if end.status != "complete" or finalize is None:
        return
    try:
        with normal_priority():
            data.results.update(finalize(data) or {})
    except TrialAborted as stop:
        end.status, end.reason = "aborted", stop.reason


def build_sidecar(record: TrialRecord, tick: TrialTick, end: TrialEnd, *, started_at: str, simulated: bool,
                  rate_hz: float, emg_rate_hz: float | None, step: Step, results: dict,
                  controller: dict | None, segments: list[dict] | None, rig_link: dict,
                  display: DisplayTiming | None = None) -> TrialSidecar:
    """``trial.json`` of a trial that has ended (DESIGN.md "Session data"); ``display``: the guide's timing."""
    timing = end.stats.summary() if end.stats is not None else LoopTiming(ticks=tick.ticks, overruns=tick.overruns)
    return TrialSidecar(
        trial=PlannedTrial.model_validate(record.model_dump(include=set(PlannedTrial.model_fields))),
        status=end.status,
        simulated=simulated,
        started_at=started_at,
        ended_at=timestamp_iso(),
        end_reason=end.reason,
        duration_s=round(tick.t + tick.period_s, 6) if tick.ticks else 0.0,
        loop_rate_hz=rate_hz,
        emg_rate_hz=emg_rate_hz,
        samples_kin=tick.ticks,
        samples_emg=tick.emg.rows if tick.emg is not None else 0,
        loop_timing=timing,
        controller=controller or {},
        reference=step.reference(),
        segments=[Segment(**s) for s in (segments or [])],
        results=results,
        rig_link=rig_link,
        t0_session_s=tick.t0_session_s,
        t0_lsl_s=tick.t0_lsl_s,
        emg_clock=tick.emg.clock(tick.t0) if tick.emg is not None and tick.emg.rows else {},
        display=display,
        units=dict(KIN_UNITS),
    )


def report_display_problem(display: Display, store: SessionStore, observer: RunObserver, *,
                           trial_index: int | None = None) -> None:
    """A guide that stopped (or never started) is an ``events.tsv`` ``display_lost`` and a warning
    for the operator, once; the session goes on without it."""
    problem = display.problem()
    if problem is not None:
        store.log_event("display_lost", problem, trial_index=trial_index)
        observer.message(f"WARNING: {problem}; the session goes on without it")


class TrialRunner:
    """Runs steps on one rig with one clock, writing into the session store."""

    def __init__(self, *, store: SessionStore, rig: Rig, emg: EMGSource | None, clock: Clock, rate_hz: float,
                 display: Display, observer: RunObserver, simulated: bool, n_trials: int,
                 session_total_s: float, outlets: SessionOutlets | None = None):
        self.store = store
        self.outlets = outlets
        """The session's LSL outlets (``--lsl``), fed from the tick and the EMG recorder; None when off."""
        self.rig = rig
        self.emg = emg
        self.clock = clock
        self.rate_hz = float(rate_hz)
        self.display = display
        self.observer = observer
        self.simulated = simulated
        self.n_trials = n_trials
        self.session_total_s = session_total_s
        self.session_done_s = 0.0
        self.steering: Steering | None = None
        """The operator's steering (``studyrunner.steering``): asked once a tick; None when not steered."""

    def run(self, record: TrialRecord, step: Step, limiter: PressureLimiter, *,
            controller: dict | None = None, segments: list[dict] | None = None,
            keep_signals: bool = False, keep_emg: bool = False,
            finalize: Finalize | None = None) -> TrialSidecar:
        """Execute ``step`` as trial ``record`` and return its sidecar.

        ``finalize`` runs after a complete recording and before the trial is
        marked complete; it returns extra ``results`` or raises
        ``TrialAborted``. Raises ``TrialAborted`` after recording an abort;
        any other exception is recorded as an abort and re-raised.
        """
        emg, steering = self.emg, self.steering
        writer = self.store.begin_trial(record, emg_channels=list(emg.channels) if emg else None)
        with writer:  # whatever escapes below is recorded as an abort by the writer, data kept
            try:
                self.observer.trial_started(record.index, self.n_trials, record.folder_stem, step.duration_s)
                tick = TrialTick(
                    rig=self.rig, step=step, limiter=limiter, clock=self.clock, rate_hz=self.rate_hz,
                    kin=writer.kin, display=self.display, keep_signals=keep_signals, outlets=self.outlets,
                    emg=EMGRecorder(emg, writer.emg, self.clock, keep=keep_emg, outlets=self.outlets) if emg else None,
                    live=lambda t, sample, target, overruns: self._live(record, step, t, sample, target, overruns),
                    steer=None if steering is None else lambda t: steering.during_trial(record.index, t),
                )
                self._countdown(record)
                started_at = timestamp_iso()
                self.display.begin_trial(record.kind, step.task, record.details, step.duration_s)
                end = self._record(tick, step)
                shown = self._display_timing(record)
                step.close(tick.t)
                results = step.results()
                results["pressure_clamped_ticks"] = limiter.clamped_ticks
                run_finalize(finalize, tick.trial_data(record, writer, results), end)
                sidecar = build_sidecar(
                    record, tick, end, started_at=started_at, simulated=self.simulated, rate_hz=self.rate_hz,
                    emg_rate_hz=emg.rate_hz if emg else None, step=step, results=results,
                    controller=controller, segments=segments, rig_link=self.rig.link_stats(), display=shown)
                writer.finish(sidecar)
            except BaseException as error:
                self._stop_hardware()
                self.observer.trial_finished(record.index, "aborted", abort_reason(error))
                raise
        self.observer.trial_finished(record.index, end.status, end.reason)
        self.session_done_s += record.planned_duration_s + record.details.get("rest_after_s", 0.0)
        if end.status != "complete":
            raise TrialAborted(end.reason)
        return sidecar

    def _countdown(self, record: TrialRecord) -> None:
        """The guide's countdown before a tracking or reaching trial: rig vented, nothing recorded."""
        seconds = self.display.countdown(record.kind)
        if seconds > 0:
            until = self.clock.now() + seconds
            if self.steering is not None:  # an abort from the console ends the countdown early
                self.steering.sleep_until(self.clock, until)
            else:
                self.clock.sleep_until(until)

    def _display_timing(self, record: TrialRecord) -> DisplayTiming | None:
        """The guide's frame timing of the trial; a guide that stopped is logged and the operator told."""
        timing = self.display.end_trial()
        report_display_problem(self.display, self.store, self.observer, trial_index=record.index)
        return timing

    def _record(self, tick: TrialTick, step: Step) -> TrialEnd:
        """Run the loop for the step; a safety fault or Ctrl-C ends it aborted, hardware stopped."""
        rig, emg, end = self.rig, tick.emg, TrialEnd()
        rig.cue(math.nan, step.task)
        rig.link_stats()  # start this trial's link counters from zero
        n_max = int(round(step.duration_s * self.rate_hz))
        try:
            if emg is not None:  # a device that fails to start aborts the trial like a fault in it
                emg.source.start()
            tick.t0 = self.clock.now()
            tick.t0_session_s = self.store.session_time_s(at=tick.t0)
            tick.t0_lsl_s = self.outlets.lsl_now() if self.outlets is not None else None
            end.stats = run_fixed_rate(self.clock, self.rate_hz, tick, max_ticks=n_max, t0=tick.t0,
                                       on_stop=rig.vent, pause_gc=self.clock.realtime)
            if emg is not None:  # the samples up to the last tick, as they arrive (rig vented already)
                emg.drain(tick.t0, tick.t, wait_s=EMG_DRAIN_S if self.clock.realtime else 0.0)
        except (SafetyError, HardwareError) as error:
            end.abort(f"safety: {error}", error)
        except KeyboardInterrupt as error:
            end.abort(abort_reason(error), error)  # Ctrl-C, or SIGTERM/SIGHUP as a StopSignal
        except OperatorAbort as error:  # the console's abort: the same way out as Ctrl-C
            end.abort(error.reason, error)
        finally:
            if emg is not None and end.status == "aborted" and not self.clock.realtime:
                self._catch_up_emg(tick)
            self._stop_hardware()
        return end

    @staticmethod
    def _catch_up_emg(tick: TrialTick) -> None:
        """An aborted trial on a virtual clock keeps the EMG taken since its last read
        (``VIRTUAL_EMG_READ_S``), as a real clock's trial keeps everything up to its last tick."""
        with contextlib.suppress(HardwareError, StudyRunnerError, OSError):  # the abort's reason stands
            tick.emg.read(tick.t0)

    def _stop_hardware(self) -> None:
        """Vent, stop the EMG, and reset what the participant is shown; each step independent."""
        for action in (self.rig.vent, lambda: self.emg.stop() if self.emg else None,
                       lambda: self.rig.cue(math.nan, ParticipantTask.REST),
                       lambda: self.display.show(math.nan, math.nan)):
            try:
                action()
            except (HardwareError, StudyRunnerError, OSError):
                pass

    def _live(self, record: TrialRecord, step: Step, t: float, sample: RigSample, target: float,
              overruns: int) -> None:
        self.observer.live(LiveStatus(
            trial_index=record.index, n_trials=self.n_trials, block_id=record.block_id,
            kind=record.kind, condition=record.condition, parameter=record.parameter, t_s=t,
            planned_s=step.duration_s, theta_deg=sample.theta_deg, target_deg=target,
            torque_nm=sample.torque_nm, p_flex_kpa=sample.p_flex_kpa, p_ext_kpa=sample.p_ext_kpa,
            overruns=overruns, session_done_s=self.session_done_s + t,
            session_total_s=self.session_total_s,
        ))
