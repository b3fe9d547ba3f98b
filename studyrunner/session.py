"""Run (or resume) a whole session: every planned trial in order, on the rig or the simulator.

Sections III-B (pressure range, calibration, identification), IV-A (study 1
feedforward trials), V-A (MVC, assisted tracking, target reaching). The
plan is fixed when the session is created; a resumed session continues at
the first trial that is not complete and never reorders anything.
"""
from __future__ import annotations

__all__ = ["RunOptions", "SessionOutcome", "start_session", "resume_session"]

import gc
import hashlib
import json
import math
import shlex
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from controller.errors import ControllerError, IdentificationError
from controller.excitation import calibration_excitation
from controller.hammerstein import load_models
from controller.identify import identify
from controller.laws import make_law
from controller.stability import stability_margin
from data_schema.model_file import ModelFile
from data_schema.protocol import Protocol
from data_schema.protocol_io import load_protocol
from data_schema.rig import ParticipantTask
from data_schema.session import TrialRecord
from hardware.base import emg_backends, make_emg, make_rig, rig_backends
from hardware.errors import UnknownBackendError

from . import __version__
from .clock import RealClock, SimClock
from .display import open_display
from .errors import OPERATOR_ABORT, StudyRunnerError, TrialAborted
from .fileio import atomic_write_bytes, sha256_file
from .mvc import mvc_peak_mv
from .observer import RunObserver
from .planner import format_plan_table, plan_session
from .safety import PressureLimiter
from .steps import ExcitationStep, IdleStep, MVCStep, PressureRangeStep, ReachingStep, TrackingStep
from .store import SessionStore
from .trajectories import TargetSequence, sine_deg, triangle_deg, triangle_period_s
from .trial import TrialData, TrialRunner

MODELS_FILE = "models/models.json"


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


@dataclass
class SessionOutcome:
    path: Path
    status: str
    reason: str | None = None
    resume_command: str | None = None
    trials_complete: int = 0
    trials_total: int = 0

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
    store = SessionStore.create(
        Path(options.data_dir), protocol_bytes=loaded.raw_bytes, protocol=protocol, plan=plan.trials,
        participant_id=participant_id, seed=plan.seed, simulated=simulated, enrolment=plan.enrolment,
        software_version=__version__, git_revision=_git_revision(),
    )
    rig_info = protocol.rig.model_dump(mode="json")
    if simulated:
        rig_info["driver"] = "simulated"
        rig_info["simulation"] = {"participant_id": participant_id, "population_seed": options.population_seed}
    store.update(rig=rig_info, emg=protocol.emg.model_dump(mode="json") if protocol.emg else None,
                 controller=protocol.controller.model_dump(mode="json"))
    options.observer.message(format_plan_table(plan))
    options.observer.message(
        f"Session {store.path} ({'SIMULATED' if simulated else 'rig'}): {len(plan.trials)} trials, "
        f"planned {plan.total_duration_s / 60:.1f} min, seed {plan.seed}"
    )
    return _SessionExecution(store, protocol, options).run()


def resume_session(session_dir: str | Path, options: RunOptions) -> SessionOutcome:
    """Continue a stopped session at its first trial that is not complete, on the same backend."""
    store = SessionStore.open(Path(session_dir))
    pending = store.prepare_resume()
    if pending is None:
        store.finish_session("complete")
        return _SessionExecution(store, store.protocol, options).outcome("complete")
    sim = (store.manifest.rig or {}).get("simulation", {})
    options.population_seed = int(sim.get("population_seed", options.population_seed))
    options.observer.message(f"Resuming {store.path} at trial {pending.index} ({pending.folder_stem})")
    return _SessionExecution(store, store.protocol, options).run()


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
        self.models = None
        self.models_sha256 = self.manifest.models_sha256
        if self.manifest.models_file:
            self._load_models()

    # -- lifecycle ---------------------------------------------------------
    def run(self) -> SessionOutcome:
        rig_settings = self.protocol.rig
        clock = RealClock() if (self.options.realtime or not self.simulated) else SimClock()
        rig, emg = self._open_backend(clock)
        display = open_display(self.options.display, rig_settings.display_rate_hz)
        if getattr(display, "reason", None) and self.options.display:
            self.observer.message(display.reason)
        total_s = sum(_planned_s(t) for t in self.manifest.trials)
        self.runner = TrialRunner(
            store=self.store, rig=rig, emg=emg, clock=clock, rate_hz=rig_settings.loop_rate_hz,
            display=display, observer=self.observer, simulated=self.simulated,
            n_trials=len(self.manifest.trials), session_total_s=total_s,
        )
        self.runner.session_done_s = sum(_planned_s(t) for t in self.manifest.trials if t.status == "complete")
        self.clock = clock
        self.store.update(status="running")
        gc.collect()
        gc.freeze()  # what exists now lives all session: keep it out of the between-trial collections
        try:
            with rig:
                while (record := self.store.next_pending()) is not None:
                    self._execute(record)
        except TrialAborted as stop:
            self.store.finish_session("aborted")
            return self.outcome("aborted", stop.reason)
        except KeyboardInterrupt:
            self.store.log_event("operator_abort", "Ctrl-C between trials")
            self.store.finish_session("aborted")
            return self.outcome("aborted", OPERATOR_ABORT)
        except BaseException:
            self.store.finish_session("aborted")  # resumable whatever happened; then report it
            raise
        finally:
            gc.unfreeze()
            display.close()
        self.store.finish_session("complete")
        return self.outcome("complete")

    def outcome(self, status: str, reason: str | None = None) -> SessionOutcome:
        trials = self.store.manifest.trials
        command = None
        if status != "complete":
            flags = " --yes --no-display" if self.simulated else ""
            command = f"studyrunner resume {shlex.quote(str(self.store.path))}{flags}"
        return SessionOutcome(path=self.store.path, status=status, reason=reason, resume_command=command,
                              trials_complete=sum(t.status == "complete" for t in trials),
                              trials_total=len(trials))

    def _open_backend(self, clock):
        rig_settings, emg_settings = self.protocol.rig, self.protocol.emg
        if self.simulated:
            rig = make_rig(
                "simulated", participant_id=self.manifest.participant_id,
                seed=self.options.population_seed, actuator=rig_settings.actuator,
                springs=rig_settings.springs, hardware_max_pressure_kpa=rig_settings.hardware_max_pressure_kpa,
                time_source=clock.now,
                emg_channels=list(emg_settings.channels) if emg_settings else None,
                emg_rate_hz=emg_settings.rate_hz if emg_settings else 1037.0,
            )
            emg = make_emg("simulated", rig=rig, channels=list(emg_settings.channels),
                           rate_hz=emg_settings.rate_hz) if emg_settings else None
        else:
            rig = make_rig(rig_settings.driver, hardware_max_pressure_kpa=rig_settings.hardware_max_pressure_kpa,
                           **rig_settings.options)
            emg = make_emg(emg_settings.driver, channels=list(emg_settings.channels),
                           rate_hz=emg_settings.rate_hz, **emg_settings.options) if emg_settings else None
        return rig, emg

    def _confirm(self, prompt: str) -> bool:
        """Operator prompts; a dry run needs no keyboard and answers yes."""
        return True if self.simulated else self.observer.confirm(prompt)

    # -- one trial -----------------------------------------------------------
    def _execute(self, record: TrialRecord) -> None:
        block = self.blocks[record.block_id]
        handler = getattr(self, "_run_" + record.kind)
        handler(record, block)
        rest_s = record.details.get("rest_after_s", 0.0)  # the planner sets it on all but a block's last trial
        if rest_s:
            self.clock.sleep_until(self.clock.now() + rest_s)

    def _limiter(self, *, zero: bool = False) -> PressureLimiter:
        hw = self.protocol.rig.hardware_max_pressure_kpa
        if zero:
            return PressureLimiter(0.0, 0.0, hw)
        rng = self.store.manifest.user_pressure_range_kpa
        if not rng:
            raise StudyRunnerError("no per-user pressure range: a pressure_range block must run first")
        return PressureLimiter(rng["flex"], rng["ext"], hw)

    def _u_range(self) -> tuple[float, float]:
        rng = self.store.manifest.user_pressure_range_kpa
        return (-rng["ext"], rng["flex"])

    def _run_instruction(self, record: TrialRecord, block) -> None:
        self.observer.instruction(block.text)
        if block.wait_for_operator and not self._confirm("Continue with the next trial?"):
            self.store.log_event("operator_stop", "operator declined to continue", trial_index=record.index)
            raise TrialAborted("operator stopped the session at an instruction")
        self.runner.run(record, IdleStep(block.duration_s, ParticipantTask.REST), self._limiter(zero=True))

    def _run_rest(self, record: TrialRecord, block) -> None:
        self.runner.run(record, IdleStep(block.duration_s, ParticipantTask.REST), self._limiter(zero=True))

    def _run_pressure_range(self, record: TrialRecord, block) -> None:
        step = PressureRangeStep(block.ceiling_kpa, block.ramp_rate_kpa_s, block.target_angle_deg,
                                 settle_s=record.details.get("vent_s", 1.0))
        hw = self.protocol.rig.hardware_max_pressure_kpa

        def finalize(data: TrialData) -> dict:
            res = data.results
            if res.get("max_flex_kpa") is None or res.get("max_ext_kpa") is None:
                raise TrialAborted("pressure range search did not finish on both sides")
            found = {"flex": float(res["max_flex_kpa"]), "ext": float(res["max_ext_kpa"])}
            text = (f"per-user maximum pressures: flexor {found['flex']:.1f} kPa "
                    f"({res['stopped_by']['flex']}), extensor {found['ext']:.1f} kPa ({res['stopped_by']['ext']})")
            self.observer.message(text)
            if not self._confirm(f"Use {text}?"):
                raise TrialAborted("operator rejected the pressure range")
            self.store.update(user_pressure_range_kpa=found)
            self.store.log_event("pressure_range", text, trial_index=record.index, **found)
            return {}

        self.runner.run(record, step, PressureLimiter(block.ceiling_kpa, block.ceiling_kpa, hw), finalize=finalize)

    def _run_calibration(self, record: TrialRecord, block) -> None:
        rng = self.store.manifest.user_pressure_range_kpa
        if not rng:
            raise StudyRunnerError("no per-user pressure range: a pressure_range block must run first")
        exc = calibration_excitation(
            rng["flex"], rng["ext"], 1.0 / self.protocol.rig.loop_rate_hz, loops=block.loops,
            loop_period_s=block.loop_period_s, chirp_start_hz=block.chirp_start_hz,
            chirp_end_hz=block.chirp_end_hz, chirp_duration_s=block.chirp_duration_s,
            chirp_amplitude_fraction=block.chirp_amplitude_fraction,
        )
        reference = {"kind": "calibration", "loops": block.loops, "loop_period_s": block.loop_period_s,
                     "chirp_start_hz": block.chirp_start_hz, "chirp_end_hz": block.chirp_end_hz,
                     "chirp_duration_s": block.chirp_duration_s}
        step = ExcitationStep(exc.duration_s, exc.u_at, reference)

        def finalize(data: TrialData) -> dict:
            try:
                result = identify(data.t_s, data.u_kpa, data.theta_deg, exc.segments, n_loops=block.loops)
            except IdentificationError as error:
                self.observer.message(f"identification failed: {error}")
                raise TrialAborted(f"identification failed: {error} (recording kept in {data.record.folder})") from None
            data.writer.kin.close()  # flushed and fsynced: its sha256 identifies the source recording
            model_file = result.to_model_file(sha256_file(data.writer.folder / "kin.tsv"))
            payload = model_file.model_dump_json(indent=2).encode()
            atomic_write_bytes(self.store.path / MODELS_FILE, payload)
            plots = result.plot(self.store.models_dir)
            self.models_sha256 = hashlib.sha256(payload).hexdigest()
            self.store.update(models_file=MODELS_FILE, models_sha256=self.models_sha256)
            self.models = result.models
            table = result.fit_table()[["model", "static_map", "nrmse", "vaf_percent", "everett_error_percent"]]
            self.observer.message("identified models:\n" + table.to_string(index=False, float_format="%.3f"))
            self.store.log_event("models_identified", f"{len(result.models)} models, {len(plots)} plots",
                                 trial_index=record.index)
            return {"models_file": MODELS_FILE, "models_sha256": self.models_sha256}

        self.runner.run(record, step, self._limiter(), segments=exc.segments, keep_signals=True,
                        finalize=finalize)

    def _run_mvc(self, record: TrialRecord, block) -> None:
        emg_settings = self.protocol.emg
        step = MVCStep(block.duration_s, record.condition or "flexion")
        if emg_settings is None:
            self.runner.run(record, step, self._limiter(zero=True))
            return
        channels, rate = list(emg_settings.channels), emg_settings.rate_hz

        def finalize(data: TrialData) -> dict:
            values = mvc_peak_mv(data.emg_mv, rate, channels) if data.emg_mv is not None else {}
            if not values:
                raise TrialAborted("MVC trial recorded too little EMG to compute its envelope")
            merged = dict(self.store.manifest.mvc_mv or {})
            for name, value in values.items():
                merged[name] = max(value, merged.get(name, 0.0))
            self.store.update(mvc_mv=merged)
            self.store.log_event("mvc", json.dumps({k: round(v, 4) for k, v in values.items()}),
                                 trial_index=record.index)
            return {"mvc_rms_mv": values}

        self.runner.run(record, step, self._limiter(zero=True), keep_emg=True, finalize=finalize)

    def _law(self, name: str):
        if self.models is None:
            raise StudyRunnerError(f"condition '{name}' needs identified models but none exist yet")
        c = self.protocol.controller
        return make_law(name, self.models, alpha=c.alpha, lpv_gamma=c.lpv_gamma,
                        lpv_lower_deg=c.lpv_lower_deg, lpv_upper_deg=c.lpv_upper_deg,
                        u_range_kpa=self._u_range())

    def _controller_info(self, law_name: str) -> dict:
        c = self.protocol.controller
        info = {"law": law_name, "alpha": c.alpha, "lpv_gamma": c.lpv_gamma,
                "lpv_bounds_deg": [c.lpv_lower_deg, c.lpv_upper_deg],
                "model_file_sha256": self.models_sha256}
        if law_name in ("static", "dynamic", "dynamic_nolpv"):
            info["stability"] = self._stability(law_name)
        return info

    def _stability(self, law_name: str) -> dict:
        """Eq. 6-8 margin for the law's own model, checked before every assisted trial.

        The static law uses S3, whose fit error is taken on the quasi-static loops
        it models (``loops_nrmse``); the dynamic laws use D3's output-error NRMSE on
        the chirp. When the margin is not shown to be positive the operator must
        confirm (a dry run goes on and logs it).
        """
        name, key = ("S3", "loops_nrmse") if law_name == "static" else ("D3", "nrmse")
        fit_nrmse = self.models[name].fit.get(key)
        alpha = self.protocol.controller.alpha
        if fit_nrmse is None or not math.isfinite(fit_nrmse) or not 0 <= fit_nrmse < 1:
            report = {"stable": None, "alpha": alpha, "model": name, "fit_nrmse": fit_nrmse,
                      "message": f"{name} has no usable fit error ({key}={fit_nrmse}); stability not shown"}
        else:
            report = stability_margin(alpha, fit_nrmse=fit_nrmse).to_dict()
            report["model"] = name
        if not report.get("stable"):
            self.observer.message(f"WARNING: {report['message']}")
            self.store.log_event("stability_warning", report["message"])
            if not self._confirm(f"{report['message']} Run positive-feedback assistance anyway?"):
                raise TrialAborted(f"operator declined assistance: {report['message']}")
        return report

    def _run_feedforward_tracking(self, record: TrialRecord, block) -> None:
        amp, freq = record.details["amplitude_deg"], record.details["frequency_hz"]
        info = self._controller_info(record.condition)
        info["note"] = "feedforward: the model's inverse drives the rig open-loop; alpha is not applied"
        step = TrackingStep(record.planned_duration_s, lambda t: sine_deg(t, amp, freq), self._law(record.condition),
                            ParticipantTask.RELAXED,
                            {"kind": "sine", "amplitude_deg": amp, "frequency_hz": freq})
        self.runner.run(record, step, self._limiter(), controller=info)

    def _run_assisted_tracking(self, record: TrialRecord, block) -> None:
        amp, speed = record.details["amplitude_deg"], record.details["speed_dps"]
        law = self._law(record.condition) if record.condition != "none" else self._none_law()
        step = TrackingStep(record.planned_duration_s, lambda t: triangle_deg(t, amp, speed), law,
                            ParticipantTask.TRACK,
                            {"kind": "triangle", "amplitude_deg": amp, "speed_dps": speed,
                             "period_s": triangle_period_s(amp, speed)})
        self.runner.run(record, step, self._limiter(), controller=self._controller_info(record.condition))

    def _run_target_reaching(self, record: TrialRecord, block) -> None:
        d = record.details
        seq = TargetSequence(d["targets_deg"], d["tolerance_deg"], d["dwell_s"], d["timeout_s"])
        law = self._law(record.condition) if record.condition != "none" else self._none_law()
        sidecar = self.runner.run(record, ReachingStep(seq, law), self._limiter(),
                                  controller=self._controller_info(record.condition))
        for outcome in sidecar.results["targets"]:  # logged after the trial: no disk I/O on the loop
            if not outcome["reached"]:
                self.store.log_event("target_timeout", f"target {outcome['target_deg']:g} deg not reached "
                                     f"within {d['timeout_s']:g} s", trial_index=record.index)

    def _none_law(self):
        return make_law("none", self.models or {}, alpha=self.protocol.controller.alpha,
                        lpv_gamma=self.protocol.controller.lpv_gamma,
                        lpv_lower_deg=self.protocol.controller.lpv_lower_deg,
                        lpv_upper_deg=self.protocol.controller.lpv_upper_deg,
                        u_range_kpa=self._u_range())

    def _load_models(self) -> None:
        path = self.store.path / self.manifest.models_file
        try:
            payload = path.read_bytes()
        except OSError as error:
            raise StudyRunnerError(f"cannot read the session's models file {path}: {error.strerror}") from error
        if self.manifest.models_sha256 and hashlib.sha256(payload).hexdigest() != self.manifest.models_sha256:
            raise StudyRunnerError(f"{path} does not match the sha256 recorded in session.json")
        try:
            self.models = load_models(ModelFile.model_validate_json(payload),
                                      dt_s=1.0 / self.protocol.rig.loop_rate_hz)
        except (ValueError, ControllerError) as error:
            raise StudyRunnerError(f"{path} is not a valid models file: {str(error).splitlines()[0]}") from error

