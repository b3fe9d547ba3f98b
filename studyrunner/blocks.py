"""What each block kind does as a trial: one executor per kind, in one explicit table.

Sections III-B (pressure range, calibration and identification), IV-A
(study 1 feedforward tracking of sinusoids), V-A (MVC, assisted tracking of
triangular waves, target reaching). An executor builds the kind's
:class:`~studyrunner.steps.Step`, the pressure limits and, where the trial
decides something for the rest of the session, its ``finalize`` work, and
hands them to the :class:`~studyrunner.trial.TrialRunner`. The session
lifecycle (backends, order, resume) lives in :mod:`studyrunner.session`.
"""
from __future__ import annotations

__all__ = ["BlockContext", "BlockExecutor", "EXECUTORS", "execute_block"]

import json
from collections.abc import Callable
from typing import Any

from controller.errors import ControllerError, IdentificationError, ModelError
from controller.excitation import calibration_excitation
from controller.hammerstein import load_models
from controller.identify import identify
from controller.laws import make_law
from controller.stability import LAW_FIT, law_stability
from data_schema.protocol import Protocol
from data_schema.rig import ParticipantTask
from data_schema.session import TrialRecord

from .errors import StudyRunnerError, TrialAborted
from .mvc import mvc_peak_mv
from .observer import RunObserver
from .safety import PressureLimiter
from .steps import ExcitationStep, IdleStep, MVCStep, PressureRangeStep, ReachingStep, TrackingStep
from .storage.store import SessionStore
from .trajectories import TargetSequence, sine_deg, triangle_deg, triangle_period_s
from .trial import TrialData, TrialRunner

ASSISTED_LAWS = tuple(LAW_FIT)
"""Laws that feed back the measured angle (Eq. 2) and so need the Eq. 6-8 stability check."""


CALIBRATION_TABLE_COLUMNS = ("model", "static_map", "nrmse", "vaf_percent", "everett_error_percent", "s3_inverse",
                             "s3_inverse_error_swap_percent", "s3_inverse_error_exact_percent")
"""The fit table's columns the operator sees after a calibration (``IdentificationResult.fit_table``)."""


class BlockContext:
    """What every executor may use: the store, the protocol, the trial runner, the operator, the models.

    The identified models (``models``, ``models_sha256``) are loaded from the
    session's models file when the session already has one (a resume) and
    replaced when a calibration identifies new ones.
    """

    def __init__(self, store: SessionStore, protocol: Protocol, observer: RunObserver, *, simulated: bool,
                 runner: TrialRunner | None = None):
        self.store = store
        self.protocol = protocol
        self.runner = runner
        """Set by the session once its backends are open; every executor runs its trial with it."""
        self.observer = observer
        self.simulated = simulated
        self.models: dict[str, Any] | None = None
        self.models_sha256 = store.manifest.models_sha256
        if store.manifest.models_file:
            self._load_models()

    def confirm(self, prompt: str) -> bool:
        """Operator prompts; a dry run needs no keyboard and answers yes."""
        return True if self.simulated else self.observer.confirm(prompt)

    def user_range_kpa(self) -> dict[str, float]:
        """The per-user maximum pressures found by the pressure-range block (Section III-B)."""
        rng = self.store.manifest.user_pressure_range_kpa
        if not rng:
            raise StudyRunnerError("no per-user pressure range: a pressure_range block must run first")
        return rng

    def limiter(self, *, zero: bool = False) -> PressureLimiter:
        """Per-user and hardware limits for a trial; ``zero`` for trials that never pressurise."""
        hw = self.protocol.rig.hardware_max_pressure_kpa
        if zero:
            return PressureLimiter(0.0, 0.0, hw)
        rng = self.user_range_kpa()
        return PressureLimiter(rng["flex"], rng["ext"], hw)

    def law(self, name: str):
        """The control law of a condition (``none`` needs no models) over the user's input range."""
        if self.models is None and name != "none":
            raise StudyRunnerError(f"condition '{name}' needs identified models but none exist yet")
        c, rng = self.protocol.controller, self.user_range_kpa()
        return make_law(name, self.models or {}, alpha=c.alpha, lpv_gamma=c.lpv_gamma,
                        lpv_lower_deg=c.lpv_lower_deg, lpv_upper_deg=c.lpv_upper_deg,
                        u_range_kpa=(-rng["ext"], rng["flex"]))

    def controller_info(self, law_name: str) -> dict:
        """What ``trial.json`` records of the law: parameters, S3 inverse, model file, stability margin.

        ``s3_inverse`` is how the session's S3 and D3 invert their Preisach map (the
        protocol's ``controller.s3_inverse``; :meth:`_load_models` refuses a models file
        that says otherwise).
        """
        c = self.protocol.controller
        info = {"law": law_name, "alpha": c.alpha, "lpv_gamma": c.lpv_gamma,
                "lpv_bounds_deg": [c.lpv_lower_deg, c.lpv_upper_deg], "s3_inverse": c.s3_inverse,
                "model_file_sha256": self.models_sha256}
        if law_name in ASSISTED_LAWS:
            info["stability"] = self.stability(law_name)
        return info

    def stability(self, law_name: str) -> dict:
        """The law's own stability condition (Eq. 6-8, Eq. 11), checked before every assisted trial.

        :func:`controller.stability.law_stability`, the same check as
        ``IdentificationResult.stability``: the static law's condition with lambda from
        S3's fit on the quasi-static loops, the dynamic laws' (Eq. 8) with lambda from D3's
        output-error NRMSE on the chirp. When stability is not shown the operator must
        confirm (a dry run goes on and logs it).
        """
        alpha = self.protocol.controller.alpha
        try:
            report = law_stability(law_name, alpha, self.models).to_dict()
        except ModelError as error:
            name, key = LAW_FIT[law_name]
            model = self.models.get(name)
            report = {"stable": None, "law": law_name, "alpha": alpha, "model": name,
                      "fit_nrmse": model.fit.get(key) if model is not None else None, "message": str(error)}
        if not report.get("stable"):
            self.observer.message(f"WARNING: {report['message']}")
            self.store.log_event("stability_warning", report["message"])
            if not self.confirm(f"{report['message']} Run positive-feedback assistance anyway?"):
                raise TrialAborted(f"operator declined assistance: {report['message']}")
        return report

    def _load_models(self) -> None:
        model_file = self.store.read_models()  # checked against its sha256 in session.json
        try:
            self.models = load_models(model_file, dt_s=1.0 / self.protocol.rig.loop_rate_hz)
        except (ValueError, ControllerError) as error:
            raise StudyRunnerError(f"{self.store.manifest.models_file} is not a valid models file for this "
                                   f"session: {str(error).splitlines()[0]}") from error
        wanted = self.protocol.controller.s3_inverse
        if model_file.s3_inverse not in (None, wanted):
            raise StudyRunnerError(f"{self.store.manifest.models_file} inverts S3 by '{model_file.s3_inverse}', "
                                   f"the protocol says controller.s3_inverse: {wanted}")


BlockExecutor = Callable[[BlockContext, TrialRecord, Any], None]
"""``executor(context, record, block)`` runs trial ``record`` of protocol block ``block``."""


def run_instruction(ctx: BlockContext, record: TrialRecord, block) -> None:
    """Show the instruction; wait for the operator when the protocol asks for it."""
    ctx.observer.instruction(block.text)
    ctx.runner.display.message(block.text)  # the participant reads it while the operator confirms
    if block.wait_for_operator and not ctx.confirm("Continue with the next trial?"):
        ctx.store.log_event("operator_stop", "operator declined to continue", trial_index=record.index)
        raise TrialAborted("operator stopped the session at an instruction")
    ctx.runner.run(record, IdleStep(block.duration_s, ParticipantTask.REST), ctx.limiter(zero=True))


def run_rest(ctx: BlockContext, record: TrialRecord, block) -> None:
    """A recorded rest with both actuators vented."""
    ctx.runner.run(record, IdleStep(block.duration_s, ParticipantTask.REST), ctx.limiter(zero=True))


def run_pressure_range(ctx: BlockContext, record: TrialRecord, block) -> None:
    """Section III-B: ramp each side until the wrist reaches the target angle; the operator confirms."""
    step = PressureRangeStep(block.ceiling_kpa, block.ramp_rate_kpa_s, block.target_angle_deg,
                             settle_s=record.details.get("vent_s", 1.0))
    hw = ctx.protocol.rig.hardware_max_pressure_kpa

    def finalize(data: TrialData) -> dict:
        res = data.results
        if res.get("max_flex_kpa") is None or res.get("max_ext_kpa") is None:
            raise TrialAborted("pressure range search did not finish on both sides")
        found = {"flex": float(res["max_flex_kpa"]), "ext": float(res["max_ext_kpa"])}
        text = (f"per-user maximum pressures: flexor {found['flex']:.1f} kPa "
                f"({res['stopped_by']['flex']}), extensor {found['ext']:.1f} kPa ({res['stopped_by']['ext']})")
        ctx.observer.message(text)
        if not ctx.confirm(f"Use {text}?"):
            raise TrialAborted("operator rejected the pressure range")
        ctx.store.update(user_pressure_range_kpa=found)
        ctx.store.log_event("pressure_range", text, trial_index=record.index, **found)
        return {}

    ctx.runner.run(record, step, PressureLimiter(block.ceiling_kpa, block.ceiling_kpa, hw), finalize=finalize)


def run_calibration(ctx: BlockContext, record: TrialRecord, block) -> None:
    """Section III-B: four concentric loops and a log chirp, then S1-S3/D1-D3 identified from them."""
    rng = ctx.user_range_kpa()
    exc = calibration_excitation(
        rng["flex"], rng["ext"], 1.0 / ctx.protocol.rig.loop_rate_hz, loops=block.loops,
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
            result = identify(data.t_s, data.u_kpa, data.theta_deg, exc.segments, n_loops=block.loops,
                              dt_s=1.0 / ctx.protocol.rig.loop_rate_hz, s3_inverse=ctx.protocol.controller.s3_inverse)
        except IdentificationError as error:
            ctx.observer.message(f"identification failed: {error}")
            raise TrialAborted(f"identification failed: {error} (recording kept in {data.record.folder})") from None
        source_sha256 = data.writer.close_kin()  # flushed and fsynced: its sha256 names the recording
        written = ctx.store.write_models(result.to_model_file(source_sha256), result.figures())
        ctx.models_sha256 = written.sha256
        ctx.models = result.models
        table = result.fit_table()[list(CALIBRATION_TABLE_COLUMNS)]
        ctx.observer.message("identified models:\n" + table.to_string(index=False, float_format="%.3f", na_rep="-"))
        ctx.store.log_event("models_identified", f"{len(result.models)} models, {len(written.figures)} plots",
                            trial_index=record.index)
        sampling = result.sampling.note()
        if result.sampling.resampled:  # a few late ticks on a loaded host: said, not hidden
            ctx.observer.message(f"calibration sampling: {sampling}")
            ctx.store.log_event("calibration_resampled", sampling, trial_index=record.index)
        return {"models_file": written.file, "models_sha256": written.sha256, "sampling": sampling}

    ctx.runner.run(record, step, ctx.limiter(), segments=exc.segments, keep_signals=True, finalize=finalize)


def run_mvc(ctx: BlockContext, record: TrialRecord, block) -> None:
    """Section V-A: maximal voluntary contraction; the session keeps each muscle's largest envelope."""
    emg_settings = ctx.protocol.emg
    step = MVCStep(block.duration_s, record.condition or "flexion")
    if emg_settings is None:
        ctx.runner.run(record, step, ctx.limiter(zero=True))
        return
    channels, rate = list(emg_settings.channels), emg_settings.rate_hz

    def finalize(data: TrialData) -> dict:
        values = mvc_peak_mv(data.emg_mv, rate, channels) if data.emg_mv is not None else {}
        if not values:
            raise TrialAborted("MVC trial recorded too little EMG to compute its envelope")
        # the largest of this trial and the other complete MVC trials: an attempt run again (an
        # artefact) no longer counts, as a running maximum over the manifest kept it
        merged = dict(values)
        for other in ctx.store.manifest.trials:
            if other.kind == "mvc" and other.status == "complete" and other.index != record.index:
                for name, value in (ctx.store.trial_results(other).get("mvc_rms_mv") or {}).items():
                    merged[name] = max(float(value), merged.get(name, 0.0))
        ctx.store.update(mvc_mv=merged)
        ctx.store.log_event("mvc", json.dumps({k: round(v, 4) for k, v in values.items()}),
                            trial_index=record.index)
        return {"mvc_rms_mv": values}

    ctx.runner.run(record, step, ctx.limiter(zero=True), keep_emg=True, finalize=finalize)


def run_feedforward_tracking(ctx: BlockContext, record: TrialRecord, block) -> None:
    """Section IV-A: a model's inverse drives the relaxed wrist open-loop along a sinusoid."""
    amp, freq = record.details["amplitude_deg"], record.details["frequency_hz"]
    info = ctx.controller_info(record.condition)
    info["note"] = "feedforward: the model's inverse drives the rig open-loop; alpha is not applied"
    step = TrackingStep(record.planned_duration_s, lambda t: sine_deg(t, amp, freq), ctx.law(record.condition),
                        ParticipantTask.RELAXED, {"kind": "sine", "amplitude_deg": amp, "frequency_hz": freq})
    ctx.runner.run(record, step, ctx.limiter(), controller=info)


def run_assisted_tracking(ctx: BlockContext, record: TrialRecord, block) -> None:
    """Section V-A: the participant tracks a triangular wave under one assistance condition."""
    amp, speed = record.details["amplitude_deg"], record.details["speed_dps"]
    step = TrackingStep(record.planned_duration_s, lambda t: triangle_deg(t, amp, speed), ctx.law(record.condition),
                        ParticipantTask.TRACK,
                        {"kind": "triangle", "amplitude_deg": amp, "speed_dps": speed,
                         "period_s": triangle_period_s(amp, speed)})
    ctx.runner.run(record, step, ctx.limiter(), controller=ctx.controller_info(record.condition))


def run_target_reaching(ctx: BlockContext, record: TrialRecord, block) -> None:
    """Section V-A: reach each target and dwell inside its tolerance; timeouts are logged after the trial."""
    d = record.details
    seq = TargetSequence(d["targets_deg"], d["tolerance_deg"], d["dwell_s"], d["timeout_s"])
    sidecar = ctx.runner.run(record, ReachingStep(seq, ctx.law(record.condition)), ctx.limiter(),
                             controller=ctx.controller_info(record.condition))
    for outcome in sidecar.results["targets"]:  # logged after the trial: no disk I/O on the loop
        if not outcome["reached"]:
            ctx.store.log_event("target_timeout", f"target {outcome['target_deg']:g} deg not reached "
                                f"within {d['timeout_s']:g} s", trial_index=record.index)


EXECUTORS: dict[str, BlockExecutor] = {
    "instruction": run_instruction,
    "rest": run_rest,
    "pressure_range": run_pressure_range,
    "calibration": run_calibration,
    "mvc": run_mvc,
    "feedforward_tracking": run_feedforward_tracking,
    "assisted_tracking": run_assisted_tracking,
    "target_reaching": run_target_reaching,
}
"""Block kind (``data_schema.protocol``) -> its executor; a new kind joins here."""


def execute_block(ctx: BlockContext, record: TrialRecord, block) -> None:
    """Run one planned trial with its kind's executor."""
    try:
        executor = EXECUTORS[record.kind]
    except KeyError:
        raise StudyRunnerError(f"no executor for block kind '{record.kind}' (known: {sorted(EXECUTORS)})") from None
    executor(ctx, record, block)
