"""One trial on the rig: the fixed-rate tick of DESIGN.md, recorded as it runs.

Per tick: read the rig, check the sample, compute the target and the
pressure (the step's law), clamp it, command it, hand the values to the
display and the stream writers (which never block), and read the EMG
block with times from the device counter. Whatever ends the trial (its
duration, the step finishing, a safety fault, Ctrl-C, a bug), the rig is
vented first, then the sidecar written, so the data so far is always kept.

Work that belongs to a trial's outcome (identifying the models after a
calibration, confirming a pressure range, computing MVC values) runs in
``finalize`` before the trial is marked complete: if it fails or is
interrupted, the trial is aborted (or left running by a crash) and a resume
runs it again, so a complete trial always has its follow-up results.
"""
from __future__ import annotations

__all__ = ["TrialRunner", "TrialData"]

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime

import numpy as np

from data_schema.channels import KIN_UNITS
from data_schema.rig import ParticipantTask
from data_schema.session import LoopTiming, PlannedTrial, Segment, TrialRecord, TrialSidecar
from hardware.errors import HardwareError

from .emgsync import CounterClockMap
from .errors import OPERATOR_ABORT, SafetyError, StudyRunnerError, TrialAborted
from .loop import run_fixed_rate
from .observer import LiveStatus, RunObserver
from .safety import PressureLimiter, SensorWatch
from .steps import Step

LIVE_EVERY_S = 0.25


@dataclass
class TrialData:
    """What a trial recorded, for its ``finalize`` step (kept in memory only when asked)."""

    record: TrialRecord
    writer: object
    results: dict
    t_s: np.ndarray = field(default_factory=lambda: np.empty(0))
    u_kpa: np.ndarray = field(default_factory=lambda: np.empty(0))
    theta_deg: np.ndarray = field(default_factory=lambda: np.empty(0))
    emg_mv: np.ndarray | None = None


def _now_iso() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


class TrialRunner:
    """Runs steps on one rig with one clock, writing into the session store."""

    def __init__(self, *, store, rig, emg, clock, rate_hz: float, display, observer: RunObserver,
                 simulated: bool, n_trials: int, session_total_s: float):
        self.store = store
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

    def run(self, record: TrialRecord, step: Step, limiter: PressureLimiter, *,
            controller: dict | None = None, segments: list[dict] | None = None,
            keep_signals: bool = False, keep_emg: bool = False,
            finalize: Callable[[TrialData], dict | None] | None = None) -> TrialSidecar:
        """Execute ``step`` as trial ``record`` and return its sidecar.

        ``finalize`` runs after a complete recording and before the trial is
        marked complete; it returns extra ``results`` or raises
        ``TrialAborted``. Raises ``TrialAborted`` after recording an abort;
        any other exception is recorded as an abort and re-raised.
        """
        rig, clock, emg = self.rig, self.clock, self.emg
        period = 1.0 / self.rate_hz
        n_max = int(round(step.duration_s * self.rate_hz))
        writer = self.store.begin_trial(record, emg_channels=list(emg.channels) if emg else None)
        self.observer.trial_started(record.index, self.n_trials, record.folder_stem, step.duration_s)
        kin_append = writer.kin.append
        emg_writer = writer.emg
        watch = SensorWatch(self.rate_hz)
        clamp = limiter.clamp
        display_show = self.display.show
        tolerance = step.tolerance_deg
        kept_t: list[float] = []
        kept_u: list[float] = []
        kept_theta: list[float] = []
        kept_emg: list[np.ndarray] = []
        mapper = CounterClockMap(emg.rate_hz) if emg else None
        emg_min_step = 0.1 / emg.rate_hz if emg else 0.0
        state = {"last_u": 0.0, "next_live": 0.0, "overruns": 0, "emg_rows": 0, "ticks": 0, "t": 0.0,
                 "emg_t": -math.inf}
        started_at = _now_iso()
        status, reason = "complete", "completed"
        stats = None

        def read_emg(t0: float) -> None:
            first, block = emg.read_available()
            n = block.shape[0]
            if not n:
                return
            mapper.observe(first + n - 1, clock.now())
            rows = np.empty((n, block.shape[1] + 1))
            times = rows[:, 0]
            np.subtract(mapper.host_times(first, n), t0, out=times)
            if times[0] <= state["emg_t"]:  # a refit may move the map back by a fraction of a ms
                np.maximum(times, state["emg_t"] + emg_min_step * np.arange(1, n + 1), out=times)
            state["emg_t"] = times[-1]
            rows[:, 1:] = block
            emg_writer.append_block(rows)
            state["emg_rows"] += n
            if keep_emg:
                kept_emg.append(block)

        def tick(k: int, t_due: float) -> bool:
            now = clock.now()
            overrun = 1 if now - t_due > period else 0
            sample = rig.read()
            t = now - t0
            watch.check(sample, state["last_u"])
            theta = sample.theta_deg
            target = step.target(t, theta)
            rig.cue(target, step.task)
            u = step.command(theta, target, t)
            if step.fault:
                raise SafetyError("control law received a non-finite angle or target")
            u = clamp(u)
            p_flex_cmd, p_ext_cmd = rig.command(u)  # any exception up to here: the loop's on_stop vents
            state["last_u"] = u
            display_show(target, theta, tolerance)
            inv, filt, rho = step.signals
            kin_append((t, sample.seq, target, theta, u, p_flex_cmd, p_ext_cmd, sample.p_flex_kpa,
                        sample.p_ext_kpa, sample.torque_nm, inv, filt, rho, overrun))
            if emg:
                read_emg(t0)
            if keep_signals:
                kept_t.append(t)
                kept_u.append(u)
                kept_theta.append(theta)
            state["overruns"] += overrun
            state["ticks"] += 1
            state["t"] = t
            if t >= state["next_live"]:
                state["next_live"] = t + LIVE_EVERY_S
                self._live(record, step, t, sample, target, state["overruns"])
            return not step.finished(t)

        with writer:  # whatever escapes below is recorded as an abort by the writer, data kept
            try:
                rig.cue(math.nan, step.task)
                if emg:
                    emg.start()
                t0 = clock.now()
                try:
                    stats = run_fixed_rate(clock, self.rate_hz, tick, max_ticks=n_max, t0=t0, on_stop=rig.vent)
                    if emg:
                        read_emg(t0)
                except (SafetyError, HardwareError) as error:
                    status, reason = "aborted", f"safety: {error}"
                    stats = getattr(error, "loop_stats", None)
                except KeyboardInterrupt as error:
                    status, reason = "aborted", OPERATOR_ABORT
                    stats = getattr(error, "loop_stats", None)
                finally:
                    self._stop_hardware()
                step.close(state["t"])
                results = step.results()
                results["pressure_clamped_ticks"] = limiter.clamped_ticks
                if status == "complete" and finalize is not None:
                    data = TrialData(record=record, writer=writer, results=results, t_s=np.asarray(kept_t),
                                     u_kpa=np.asarray(kept_u), theta_deg=np.asarray(kept_theta),
                                     emg_mv=np.vstack(kept_emg) if kept_emg else None)
                    try:
                        results.update(finalize(data) or {})
                    except TrialAborted as stop:
                        status, reason = "aborted", stop.reason
                sidecar = TrialSidecar(
                    trial=PlannedTrial.model_validate(record.model_dump(include=set(PlannedTrial.model_fields))),
                    status=status,
                    simulated=self.simulated,
                    started_at=started_at,
                    ended_at=_now_iso(),
                    end_reason=reason,
                    duration_s=round(state["t"] + period, 6) if state["ticks"] else 0.0,
                    loop_rate_hz=self.rate_hz,
                    emg_rate_hz=emg.rate_hz if emg else None,
                    samples_kin=state["ticks"],
                    samples_emg=state["emg_rows"],
                    loop_timing=stats.summary() if stats is not None else
                    LoopTiming(ticks=state["ticks"], overruns=state["overruns"]),
                    controller=controller or {},
                    reference=step.reference(),
                    segments=[Segment(**s) for s in (segments or [])],
                    results=results,
                    units=dict(KIN_UNITS),
                )
                writer.finish(sidecar)
            except BaseException as error:
                self._stop_hardware()
                self.observer.trial_finished(record.index, "aborted", _reason(error))
                raise
        self.observer.trial_finished(record.index, status, reason)
        self.session_done_s += record.planned_duration_s + record.details.get("rest_after_s", 0.0)
        if status != "complete":
            raise TrialAborted(reason)
        return sidecar

    def _stop_hardware(self) -> None:
        """Vent, stop the EMG, and reset what the participant is shown; each step independent."""
        for action in (self.rig.vent, lambda: self.emg.stop() if self.emg else None,
                       lambda: self.rig.cue(math.nan, ParticipantTask.REST),
                       lambda: self.display.show(math.nan, math.nan)):
            try:
                action()
            except (HardwareError, StudyRunnerError, OSError):
                pass

    def _live(self, record: TrialRecord, step: Step, t: float, sample, target: float, overruns: int) -> None:
        self.observer.live(LiveStatus(
            trial_index=record.index, n_trials=self.n_trials, block_id=record.block_id,
            kind=record.kind, condition=record.condition, parameter=record.parameter, t_s=t,
            planned_s=step.duration_s, theta_deg=sample.theta_deg, target_deg=target,
            torque_nm=sample.torque_nm, p_flex_kpa=sample.p_flex_kpa, p_ext_kpa=sample.p_ext_kpa,
            overruns=overruns, session_done_s=self.session_done_s + t,
            session_total_s=self.session_total_s,
        ))


def _reason(error: BaseException) -> str:
    if isinstance(error, TrialAborted):
        return error.reason
    if isinstance(error, KeyboardInterrupt):
        return OPERATOR_ABORT
    return f"{type(error).__name__}: {error}"
