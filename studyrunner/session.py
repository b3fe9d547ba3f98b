"""Run (or resume) a whole session: every planned trial in order, on the rig or the simulator.

Sections III-B (pressure range, calibration, identification), IV-A (study 1
feedforward trials), V-A (MVC, assisted tracking, target reaching). The
plan is fixed when the session is created; a resumed session continues at
the first trial that is not complete and never reorders anything.
"""
from __future__ import annotations

__all__ = ["RunOptions", "SessionOutcome", "start_session", "resume_session"]

import gc
import subprocess
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from data_schema.protocol import Protocol
from data_schema.protocol_io import load_protocol
from data_schema.session import TrialRecord
from hardware.base import emg_backends, make_emg, make_rig, rig_backends
from hardware.errors import UnknownBackendError

from . import __version__
from .blocks import BlockContext, execute_block
from .clock import Clock, RealClock, SimClock
from .display import open_display
from .errors import OPERATOR_ABORT, SessionStoreError, TrialAborted, interrupt_behind, stop_reason
from .lsl_outlets import LSLOutletError, SessionOutlets
from .observer import RunObserver
from .participant_info import collect_participant_info
from .planner import format_plan_table, plan_session
from .realtime import release_realtime, request_realtime
from .steering import Steering
from .storage.catalog import resume_command
from .storage.store import Damage, SessionStore
from .storage.trial_writer import abort_reason
from .trial import TrialRunner, report_display_problem

MODEL_KINDS = ("feedforward_tracking", "assisted_tracking", "target_reaching")
"""Block kinds whose trials run a law on the identified models (every condition but ``none``)."""


@dataclass
class RunOptions:
    """How to run: where data goes, which backend, what the operator sees."""

    data_dir: Path = Path("data")
    dry_run: bool = False
    realtime: bool = False
    display: bool = True
    observer: RunObserver = field(default_factory=RunObserver)
    population_seed: int = 0
    """Seed of the simulated population (dry runs): the participant id picks the person."""
    dry_run_rig: str = "simulated"
    """Rig of a dry run: ``simulated`` (virtual time) or ``fil`` (the firmware's core on a pty in
    front of the simulated wrist, wall clock; recorded in the manifest so ``resume`` keeps it)."""
    dry_run_emg: str = "simulated"
    """EMG of a dry run: ``simulated`` (the simulated person's) or ``protocol`` (the protocol's
    ``emg.driver`` and options: a real device or a fake server beside the simulated rig, wall clock;
    recorded in the manifest so ``resume`` keeps it)."""
    lsl: bool = False
    """Publish the kinematics, the EMG and the events as LSL outlets (``--lsl``; the protocol's
    ``lsl.outlets`` does the same)."""
    participant_info: dict[str, object] = field(default_factory=dict)
    """Given values of the protocol's ``participant_info`` (``--info``, ``--info-file``); the rest is
    asked for, or simulated in a dry run (``studyrunner.participant_info``)."""
    steering: Steering | None = None
    """The operator's commands (pause, repeat, skip, note, abort; ``studyrunner.steering``): the
    console's keys on a terminal, a script in tests; None: the session is not steered."""


@dataclass
class SessionOutcome:
    path: Path
    status: str
    reason: str | None = None
    resume_command: str | None = None
    trials_complete: int = 0
    trials_total: int = 0
    trials_skipped: list[int] = field(default_factory=list)
    """Trials the operator skipped (a session with skipped trials can still be complete)."""

    @property
    def interrupted(self) -> bool:
        """Stopped by the operator's Ctrl-C (as opposed to a fault or a failed step)."""
        return self.reason == OPERATOR_ABORT


def start_session(protocol_path: str | Path, participant_id: str, options: RunOptions, *,
                  enrolment: int | None = None) -> SessionOutcome:
    """Create the session folder for ``participant_id`` and run every planned trial."""
    loaded = load_protocol(protocol_path)
    protocol = loaded.protocol
    plan = plan_session(protocol, participant_id, enrolment=enrolment, protocol_sha256=loaded.sha256)
    simulated = options.dry_run or protocol.rig.driver == "simulated"
    if not simulated:
        _check_backends(protocol)
    info, info_sources = collect_participant_info(
        protocol.participant_info, options.participant_info, participant_id=participant_id, simulated=simulated,
        population_seed=options.population_seed, ask=options.observer.ask)
    store = SessionStore.create(
        Path(options.data_dir), protocol_bytes=loaded.raw_bytes, protocol=protocol, plan=plan.trials,
        participant_id=participant_id, seed=plan.seed, simulated=simulated, enrolment=plan.enrolment,
        software_version=__version__, git_revision=_git_revision(), lock=True,
    )
    with store:  # the session's lock, held until the session has ended
        try:
            rig_info = protocol.rig.model_dump(mode="json")
            if simulated:
                rig_info["driver"] = "simulated"
                rig_info["simulation"] = {"participant_id": participant_id,
                                          "population_seed": options.population_seed}
            store.update(rig=rig_info, emg=protocol.emg.model_dump(mode="json") if protocol.emg else None,
                         controller=protocol.controller.model_dump(mode="json"), participant_info=info)
            store.log_event("participant_info", "participant metadata recorded", sources=info_sources)
            guide_countdown_s = protocol.display.countdown_s if options.display else 0.0  # the guide may still fail to open
            options.observer.message(format_plan_table(plan, countdown_s=guide_countdown_s))
            options.observer.message(
                f"Session {store.path} ({'SIMULATED' if simulated else 'rig'}): {len(plan.trials)} trials, "
                f"planned {plan.total_duration_s / 60:.1f} min, seed {plan.seed}"
            )
            execution = _SessionExecution(store, protocol, options)
        except (KeyboardInterrupt, ImportError) as error:  # before the first trial: the folder stays resumable
            interrupt = interrupt_behind(error)
            if interrupt is None:
                raise
            store.close_down(stop_reason(interrupt))
            return _outcome(store, "aborted", stop_reason(interrupt))
        return execution.run()


def resume_session(session_dir: str | Path, options: RunOptions) -> SessionOutcome:
    """Continue a stopped session at its first trial that is not complete, on the same backend.

    The session's lock is taken first (another process running it: SessionLockedError).
    Every complete trial's files and the models file are checked against their sha256
    (:func:`_files_to_rerun`); damaged ones run again when the operator agrees, else the
    resume is refused. A resume that fails before any trial begins does not count: the
    manifest is put back as it was.
    """
    with SessionStore.open(Path(session_dir), lock=True) as store:
        rerun, drop_models = _files_to_rerun(store, options.observer)
        pending = store.prepare_resume(rerun, drop_models=drop_models)
        if pending is None:
            store.finish_session("complete")
            return _outcome(store, "complete")
        sim = (store.manifest.rig or {}).get("simulation", {})
        options.population_seed = int(sim.get("population_seed", options.population_seed))
        options.observer.message(f"Resuming {store.path} at trial {pending.index} ({pending.folder_stem})")
        try:
            outcome = _SessionExecution(store, store.protocol, options).run()
        except BaseException as error:
            store.undo_resume(abort_reason(error))
            raise
        if outcome.status != "complete" and store.undo_resume(outcome.reason or "stopped"):
            options.observer.message("the resume stopped before its first trial: the session is as it was")
        return outcome


def _files_to_rerun(store: SessionStore, observer: RunObserver) -> tuple[dict[int, str], bool]:
    """Resume verifies (issue 11): the complete trials to run again (index -> why) and whether the
    models file must be identified again, after the operator agreed; refused otherwise.

    A damaged trial (folder or file missing, bytes changed or truncated) runs again, its folder
    kept as an attempt. A damaged models file is never used: the last complete calibration runs
    again, and with it every complete trial after it that ran a law on those models
    (:data:`MODEL_KINDS`, condition other than ``none``), so that every assisted trial of the
    session ran with the models of ``models/models.json``. Raises SessionStoreError when the
    operator declines (the manifest is left untouched).
    """
    damage = store.verify_completed()
    if not damage:
        return {}, False
    for item in damage:
        observer.message(f"damaged: {item}")
    rerun = _rerun_rule(store.manifest.trials, damage)
    store.log_event("files_damaged", f"{len(damage)} file(s) no longer match session.json",
                    damaged=[str(d) for d in damage], rerun=sorted(rerun))
    if not observer.confirm(f"Run trial(s) {sorted(rerun)} again (the damaged folders are kept as attempts)?"):
        more = f" (and {len(damage) - 1} more)" if len(damage) > 1 else ""
        raise SessionStoreError(f"resume refused: {damage[0]}{more}; answer yes (or pass --yes) to run "
                                f"trial(s) {sorted(rerun)} again")
    return rerun, any(d.trial_index is None for d in damage)


def _rerun_rule(trials: list[TrialRecord], damage: list[Damage]) -> dict[int, str]:
    """Damaged trials, and when the models change (a damaged models file, or a calibration that
    runs again and identifies new ones) every complete calibration and assisted trial after the
    first calibration to run again, so that they run on the models the session ends with."""
    rerun: dict[int, str] = {}
    for item in damage:
        if item.trial_index is not None:
            rerun.setdefault(item.trial_index, f"{item.file or 'its folder'} {item.problem}")
    complete = [r for r in trials if r.status == "complete"]
    calibrations = [r for r in complete if r.kind == "calibration"]
    models_damaged = any(item.trial_index is None for item in damage)
    if models_damaged and calibrations:
        rerun.setdefault(calibrations[-1].index, "the models file it identified is damaged")
    again = [r.index for r in calibrations if r.index in rerun]
    if not again and not models_damaged:
        return rerun
    first = min(again, default=-1)
    why = ("it ran on the damaged models, which are identified again" if models_damaged
           else f"it ran on the models of calibration {first}, which runs again")
    for rec in complete:
        if rec.index <= first:
            continue
        if rec.kind == "calibration":
            rerun.setdefault(rec.index, f"calibration {first} runs again before it")
        elif rec.kind in MODEL_KINDS and rec.condition not in (None, "none"):
            rerun.setdefault(rec.index, why)
    return rerun


def _check_backends(protocol: Protocol) -> None:
    """Refuse before any folder is made when the protocol names a backend that does not exist."""
    if protocol.rig.driver not in rig_backends():
        raise UnknownBackendError(
            f"no rig backend '{protocol.rig.driver}' (available: {rig_backends()}); use --dry-run to rehearse"
        )
    if protocol.emg is not None and protocol.emg.driver not in emg_backends():
        raise UnknownBackendError(f"no EMG backend '{protocol.emg.driver}' (available: {emg_backends()})")


def _git_revision() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _outcome(store: SessionStore, status: str, reason: str | None = None) -> SessionOutcome:
    """How the session ended; unless complete, the exact command (absolute path) that resumes it."""
    trials = store.manifest.trials
    command = None if status == "complete" else resume_command(store.path, store.manifest.simulated)
    return SessionOutcome(path=store.path, status=status, reason=reason, resume_command=command,
                          trials_complete=sum(t.status == "complete" for t in trials),
                          trials_total=len(trials),
                          trials_skipped=[t.index for t in trials if t.status == "skipped"])


def _planned_s(record: TrialRecord) -> float:
    return record.planned_duration_s + record.details.get("rest_after_s", 0.0)


class _SessionExecution:
    def __init__(self, store: SessionStore, protocol: Protocol, options: RunOptions):
        self.store = store
        self.protocol = protocol
        self.options = options
        self.observer = options.observer
        self.manifest = store.manifest
        self.simulated = self.manifest.simulated
        self.blocks = {b.id: b for b in protocol.blocks}
        self.ctx = BlockContext(store, protocol, self.observer, simulated=self.simulated)  # loads models on resume
        self.steering = options.steering

    # -- lifecycle ---------------------------------------------------------
    def run(self) -> SessionOutcome:
        """Every pending trial in order; however it ends, the session is left consistent.

        Whatever stops it (a trial's abort, Ctrl-C, SIGTERM/SIGHUP, a full disk, a bug),
        the rig has been vented (the loop's ``on_stop``, the trial's hardware stop, the
        rig's ``close``) before the store closes the session down: the open trial aborted
        with the reason, no trial left ``running``, the session ``aborted`` with the
        command that resumes it. A bug's traceback goes to ``events.tsv``.
        """
        self.display = self.rig_cm = self.outlets = None
        try:
            self._start()
            with self.rig_cm:
                while True:
                    record = self.store.next_pending()
                    if self.steering is not None and not self.steering.between_trials(record):
                        continue  # the operator skipped or repeated a trial: ask the plan again
                    if record is None:
                        break
                    self._execute(record)
            self.store.finish_session("complete")
        except BaseException as error:
            return self._stopped(error)
        finally:
            self._release()
        return self.outcome("complete")

    def _start(self) -> None:
        """Open the backends and the display, build the trial runner, mark the session running."""
        rig_settings = self.protocol.rig
        self.fil = self.simulated and self._dry_run_choice("rig", self.options.dry_run_rig) == "fil"
        self.device_emg = (self.simulated and self._dry_run_choice("emg", self.options.dry_run_emg) == "protocol"
                           and getattr(self.protocol.emg, "driver", "simulated") != "simulated")
        wall_clock = self.options.realtime or not self.simulated or self.fil or self.device_emg
        clock = RealClock() if wall_clock else SimClock()
        self.clock = clock
        self.store.use_clock(clock.now)  # events.tsv onsets on the loop's clock (virtual in a dry run)
        self.realtime = clock.realtime
        if self.realtime:  # the loop runs on this thread: ask for it here, say what was granted
            self.store.log_event("realtime", request_realtime())
        rig, emg = self._open_backend(clock)
        self.rig_cm = rig
        self.display = display = open_display(self.options.display, rig_settings.display_rate_hz,
                                              self.protocol.display)
        if getattr(display, "reason", None) and self.options.display:
            self.observer.message(display.reason)
            self.store.log_event("display_unavailable", display.reason)
        elif hasattr(display, "pid"):
            self.store.log_event("display_started", "participant guide started", pid=display.pid,
                                 screen=self.protocol.display.screen)
            report_display_problem(display, self.store, self.observer)  # it could not open its screen
        total_s = sum(_planned_s(t) for t in self.manifest.trials)
        runner = self.ctx.runner = TrialRunner(
            store=self.store, rig=rig, emg=emg, clock=clock, rate_hz=rig_settings.loop_rate_hz,
            display=display, observer=self.observer, simulated=self.simulated,
            n_trials=len(self.manifest.trials), session_total_s=total_s, outlets=self._open_outlets(clock),
        )
        runner.session_done_s = sum(_planned_s(t) for t in self.manifest.trials if t.status == "complete")
        if self.steering is not None:
            runner.steering = self.steering
            self.steering.attach(self.store, self.observer, vent=rig.vent)
        self.store.update(status="running")
        gc.collect()
        gc.freeze()  # what exists now lives all session: keep it out of the between-trial collections

    def _stopped(self, error: BaseException) -> SessionOutcome:
        """Close the session down after ``error``; the outcome says why (SystemExit & co. re-raised)."""
        error = interrupt_behind(error) or error  # an import a signal broke stands for the signal
        reason = abort_reason(error)
        if not isinstance(error, TrialAborted):
            details = {"traceback": traceback.format_exception(error)} if isinstance(error, Exception) else {}
            try:
                self.store.log_event("session_stopped", reason, **details)
            except Exception:  # a full disk, a traceback the file cannot take: the manifest below matters more
                pass
        self.store.close_down(reason)
        if not isinstance(error, Exception | KeyboardInterrupt):
            raise error
        return self.outcome("aborted", reason)

    def _open_outlets(self, clock: Clock) -> SessionOutlets | None:
        """The session's LSL outlets when the protocol or ``--lsl`` asks for them (pylsl only then)."""
        settings = self.protocol.lsl
        if not (settings.outlets or self.options.lsl):
            return None
        emg = self.protocol.emg
        self.outlets = SessionOutlets(
            session_id=f"{self.store.path.parent.name}_{self.store.path.name}", settings=settings,
            loop_rate_hz=self.protocol.rig.loop_rate_hz, emg_channels=list(emg.channels) if emg else None,
            emg_rate_hz=emg.rate_hz if emg else None, clock=clock.now)
        connected = self.outlets.wait_for_consumers(settings.wait_for_consumers_s) \
            if settings.wait_for_consumers_s else None
        self.store.outlets = self.outlets
        self.store.log_event("lsl_outlets", "publishing kinematics, EMG and markers over LSL",
                             streams=self.outlets.streams, consumers_connected=connected)
        return self.outlets

    def _release(self) -> None:
        gc.unfreeze()
        if self.steering is not None:  # the terminal gets its settings back
            self.steering.detach()
        if self.display is not None:
            self.display.close()
        outlets, self.outlets = self.outlets, None
        if outlets is not None:  # after the last marker; a publishing failure must not hide the outcome
            self.store.outlets = None
            try:
                outlets.close()
            except LSLOutletError as error:
                self.store.log_event("lsl_error", str(error))
        if getattr(self, "realtime", False):
            release_realtime()

    def outcome(self, status: str, reason: str | None = None) -> SessionOutcome:
        return _outcome(self.store, status, reason)

    def _dry_run_choice(self, key: str, chosen: str) -> str:
        """A dry run's ``rig`` (``fil``) or ``emg`` (``protocol``) choice, ``simulated`` unless chosen now
        or on the first run: a choice is marked in the manifest so ``resume`` keeps it."""
        simulation = dict((self.manifest.rig or {}).get("simulation", {}))
        if chosen != "simulated" and simulation.get(key) != chosen:
            self.store.update(rig={**self.manifest.rig, "simulation": {**simulation, key: chosen}})
        return chosen if chosen != "simulated" else simulation.get(key, "simulated")

    def _open_backend(self, clock):
        rig_settings, emg_settings = self.protocol.rig, self.protocol.emg
        serial = {"calibration": rig_settings.calibration, "loop_rate_hz": rig_settings.loop_rate_hz}
        if self.simulated:
            person = dict(
                participant_id=self.manifest.participant_id, seed=self.options.population_seed,
                actuator=rig_settings.actuator, springs=rig_settings.springs,
                hardware_max_pressure_kpa=rig_settings.hardware_max_pressure_kpa,
                emg_channels=list(emg_settings.channels) if emg_settings else None,
                emg_rate_hz=emg_settings.rate_hz if emg_settings else 1037.0,
            )
            if self.fil:  # runner -> serial driver -> pty -> firmware core -> simulated wrist
                rig = make_rig("fil", **serial, **person)
                person_rig = rig.sim
            else:
                rig = person_rig = make_rig("simulated", time_source=clock.now, **person)
            emg = make_emg("simulated", rig=person_rig, channels=list(emg_settings.channels),
                           rate_hz=emg_settings.rate_hz) if emg_settings and not self.device_emg else None
        else:
            if rig_settings.driver == "serial":
                serial.update(port_url=rig_settings.port_url, baud_rate=rig_settings.baud_rate)
            rig = make_rig(rig_settings.driver, hardware_max_pressure_kpa=rig_settings.hardware_max_pressure_kpa,
                           **(serial if rig_settings.driver == "serial" else {}), **rig_settings.options)
            emg = None
        if emg_settings and (self.device_emg or not self.simulated):  # the protocol's own EMG device
            emg = make_emg(emg_settings.driver, channels=list(emg_settings.channels),
                           rate_hz=emg_settings.rate_hz, **emg_settings.options)
        return rig, emg

    # -- one trial -----------------------------------------------------------
    def _execute(self, record: TrialRecord) -> None:
        execute_block(self.ctx, record, self.blocks[record.block_id])
        rest_s = record.details.get("rest_after_s", 0.0)  # the planner sets it on all but a block's last trial
        if rest_s:
            self.display.rest(rest_s)
        if self.steering is not None:
            self.steering.trial_finished(record)
            if rest_s:
                self.steering.sleep_until(self.clock, self.clock.now() + rest_s)
        elif rest_s:
            self.clock.sleep_until(self.clock.now() + rest_s)
