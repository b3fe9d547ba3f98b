"""Write synthetic session folders for the analysis tests and the benchmark.

Every JSON file is written through the pydantic contracts of
``data_schema.session`` (``SessionManifest``, ``TrialRecord``,
``TrialSidecar``), so the fixture cannot drift from the format the runner
writes. Streams use the runner's number format (``t`` with ``%.6f``, every
other column ``%.6g``; studyrunner/streams.py).

Signals are generated from known laws so tests know the answers: the wrist
follows the reference with a chosen gain, lag and offset (quantised like a
14-bit encoder), the torque is a sinusoid of known amplitude, the EMG is a
sum of sinusoids in the 20-450 Hz band with a known RMS.
"""
from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from data_schema.channels import KIN_COLUMNS, KIN_UNITS, MUSCLES
from data_schema.session import (
    SCHEMA_VERSION,
    PlannedTrial,
    Segment,
    SessionManifest,
    TrialRecord,
    TrialSidecar,
)

ENCODER_STEP_DEG = 360.0 / 2**14
EMG_RATE_HZ = 1037.0
LOOP_RATE_HZ = 100.0
EMG_CARRIERS_HZ = (63.0, 111.0, 171.0, 237.0)


@dataclass
class TrialSpec:
    """One trial to write: its plan entry, status, streams and sidecar extras."""

    planned: PlannedTrial
    kin: pd.DataFrame | None = None
    emg: pd.DataFrame | None = None
    status: str = "complete"
    end_reason: str | None = None
    reference: dict = field(default_factory=dict)
    results: dict = field(default_factory=dict)
    segments: list[Segment] = field(default_factory=list)
    emg_rate_hz: float | None = EMG_RATE_HZ


# --- signals --------------------------------------------------------------------------

def quantise(theta_deg: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(theta_deg) / ENCODER_STEP_DEG) * ENCODER_STEP_DEG


def sine_ref(t: np.ndarray, amplitude_deg: float, frequency_hz: float) -> np.ndarray:
    return amplitude_deg * np.sin(2 * np.pi * frequency_hz * t)


def triangle_ref(t: np.ndarray, amplitude_deg: float, speed_dps: float) -> np.ndarray:
    """Same waveform as studyrunner.trajectories.triangle_deg (0 -> +A -> -A -> 0)."""
    period = 4.0 * amplitude_deg / speed_dps
    phase = (t / period + 0.25) % 1.0
    return np.where(phase < 0.5, amplitude_deg * (4 * phase - 1), amplitude_deg * (3 - 4 * phase))


def kin_frame(t: np.ndarray, target: np.ndarray, theta: np.ndarray, *, u_kpa: np.ndarray | None = None,
              torque_nm: np.ndarray | None = None) -> pd.DataFrame:
    n = t.size
    u = np.zeros(n) if u_kpa is None else np.asarray(u_kpa, dtype=float)
    cols = {
        "t": t, "seq": np.arange(n, dtype=float), "target_deg": target, "theta_deg": theta, "u_kpa": u,
        "p_flex_cmd_kpa": np.clip(u, 0, None), "p_ext_cmd_kpa": np.clip(-u, 0, None),
        "p_flex_kpa": np.clip(u, 0, None), "p_ext_kpa": np.clip(-u, 0, None),
        "torque_nm": np.zeros(n) if torque_nm is None else torque_nm,
        "inv_out": np.full(n, np.nan), "filt_out": np.full(n, np.nan), "rho": np.full(n, np.nan),
        "overrun": np.zeros(n), "rig_flags": np.zeros(n),
    }
    return pd.DataFrame({c: cols[c] for c in KIN_COLUMNS})


def tracking_kin(reference: str, value: float, duration_s: float, *, amplitude_deg: float = 20.0,
                 lag_s: float = 0.0, gain: float = 1.0, offset_deg: float = 0.0, torque_amp_nm: float = 0.0,
                 u_amp_kpa: float = 20.0, wobble_deg: float = 0.0, wobble_hz: float = 8.0,
                 rate_hz: float = LOOP_RATE_HZ, noise_deg: float = 0.0,
                 rng: np.random.Generator | None = None) -> pd.DataFrame:
    """A tracking trial: ``theta = gain * ref(t - lag) + offset (+ wobble, noise)``, quantised.

    ``reference`` is ``sine`` (value = frequency in Hz) or ``triangle``
    (value = speed in deg/s). The torque is ``torque_amp_nm * sin(2 pi f t)``.
    """
    t = np.arange(int(round(duration_s * rate_hz))) / rate_hz
    ref = sine_ref if reference == "sine" else triangle_ref
    target = ref(t, amplitude_deg, value)
    theta = gain * ref(t - lag_s, amplitude_deg, value) + offset_deg
    if wobble_deg:
        theta = theta + wobble_deg * np.sin(2 * np.pi * wobble_hz * t)
    if noise_deg and rng is not None:
        theta = theta + rng.normal(0.0, noise_deg, t.size)
    freq = value if reference == "sine" else value / (4.0 * amplitude_deg)
    torque = torque_amp_nm * np.sin(2 * np.pi * freq * t)
    u = u_amp_kpa * np.sin(2 * np.pi * freq * t + 0.3)
    return kin_frame(t, target, quantise(theta), u_kpa=u, torque_nm=torque)


def reaching_kin(targets_deg: Sequence[float], hold_s: float = 2.0, tau_s: float = 0.3, *,
                 torque_amp_nm: float = 0.0, rate_hz: float = LOOP_RATE_HZ) -> pd.DataFrame:
    """Targets shown one after another for ``hold_s``; the wrist follows with a first-order lag."""
    n_each = int(round(hold_s * rate_hz))
    target = np.repeat(np.asarray(targets_deg, dtype=float), n_each)
    t = np.arange(target.size) / rate_hz
    theta = np.zeros_like(target)
    a = math.exp(-1.0 / (rate_hz * tau_s))
    for i in range(1, target.size):
        theta[i] = a * theta[i - 1] + (1 - a) * target[i]
    torque = torque_amp_nm * np.sin(2 * np.pi * 0.25 * t)
    return kin_frame(t, target, quantise(theta), torque_nm=torque)


def calibration_kin(duration_s: float = 20.0, u_max_kpa: float = 60.0, rate_hz: float = LOOP_RATE_HZ) -> pd.DataFrame:
    """Concentric pressure loops with a hysteretic angle response (for the calibration plot)."""
    t = np.arange(int(round(duration_s * rate_hz))) / rate_hz
    loop_s = duration_s / 4
    scale = 1.0 - 0.2 * np.floor(t / loop_s)
    u = u_max_kpa * scale * np.sin(2 * np.pi * t / loop_s)
    theta = 0.3 * u + 4.0 * scale * np.cos(2 * np.pi * t / loop_s)
    return kin_frame(t, np.full(t.size, np.nan), quantise(theta), u_kpa=u)


def emg_frame(duration_s: float, rms_mv: dict[str, float | np.ndarray], *, rate_hz: float = EMG_RATE_HZ,
              seed: int = 0, t0_s: float = 0.0) -> pd.DataFrame:
    """Raw EMG whose 20-450 Hz content has the given RMS per muscle.

    Each channel is a sum of four sinusoids (63-237 Hz, random phases) of
    equal amplitude ``a``, with ``4 a^2 / 2 = rms^2``; ``rms`` may be an
    array (an envelope sampled at the EMG rate).
    """
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate_hz))
    t = t0_s + np.arange(n) / rate_hz
    data = {"t": t}
    for muscle, rms in rms_mv.items():
        carrier = sum(np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi)) for f in EMG_CARRIERS_HZ)
        amplitude = np.asarray(rms, dtype=float) * math.sqrt(2.0 / len(EMG_CARRIERS_HZ))
        data[muscle] = amplitude * carrier
    return pd.DataFrame(data)


# --- files ----------------------------------------------------------------------------

def write_tsv(path: Path, frame: pd.DataFrame) -> None:
    fmt = ["%.6f" if c == "t" else "%.6g" for c in frame.columns]
    lines = ["\t".join(frame.columns)]
    array = frame.to_numpy(dtype=float)
    row_format = "\t".join(fmt)
    lines.extend(row_format % tuple(row) for row in array.tolist())
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def sha256_of(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_session(root: Path, *, study_id: str, participant_id: str, trials: Sequence[TrialSpec],
                  stamp: str = "20260105T100000", simulated: bool = False,
                  mvc_mv: dict[str, float] | None = None, status: str = "complete",
                  actuator: str = "small_pouch", emg: bool = True, models_json: str | None = None) -> Path:
    """Write one session folder under ``root/<study>/sub-<id>/ses-<stamp>[sim]`` and return it."""
    session_id = f"ses-{stamp}" + ("sim" if simulated else "")
    folder = Path(root) / study_id / f"sub-{participant_id}" / session_id
    (folder / "trials").mkdir(parents=True)
    (folder / "models").mkdir()
    protocol_text = f"study_id: {study_id}\nversion: '1'\nrig:\n  actuator: {actuator}\n"
    (folder / "protocol.yaml").write_text(protocol_text, encoding="utf-8")
    (folder / "events.tsv").write_text("t\tevent\tmessage\n0.000000\tsession_started\tfixture\n", encoding="utf-8")
    records = []
    for spec in trials:
        planned = spec.planned
        record = TrialRecord(**planned.model_dump(), status=spec.status, end_reason=spec.end_reason)
        if spec.status in ("complete", "aborted") and spec.kin is not None:
            trial_dir = folder / "trials" / planned.folder_stem
            trial_dir.mkdir()
            write_tsv(trial_dir / "kin.tsv", spec.kin)
            files = {"kin.tsv": sha256_of(trial_dir / "kin.tsv")}
            if spec.emg is not None:
                write_tsv(trial_dir / "emg.tsv", spec.emg)
                files["emg.tsv"] = sha256_of(trial_dir / "emg.tsv")
            sidecar = TrialSidecar(
                trial=planned, status=spec.status, simulated=simulated,
                started_at="2026-01-05T10:00:00+00:00", ended_at="2026-01-05T10:00:30+00:00",
                end_reason=spec.end_reason or "completed",
                duration_s=float(len(spec.kin)) / LOOP_RATE_HZ, loop_rate_hz=LOOP_RATE_HZ,
                emg_rate_hz=spec.emg_rate_hz if spec.emg is not None else None,
                samples_kin=len(spec.kin), samples_emg=0 if spec.emg is None else len(spec.emg),
                reference=spec.reference, results=spec.results, segments=spec.segments,
                units=dict(KIN_UNITS),
            )
            (trial_dir / "trial.json").write_text(sidecar.model_dump_json(indent=2), encoding="utf-8")
            files["trial.json"] = sha256_of(trial_dir / "trial.json")
            record.folder = f"trials/{planned.folder_stem}"
            record.files = files if spec.status == "complete" else {}
        records.append(record)
    models_file = models_sha256 = None
    if models_json is not None:
        (folder / "models" / "models.json").write_text(models_json, encoding="utf-8")
        models_file, models_sha256 = "models/models.json", sha256_of(folder / "models" / "models.json")
    manifest = SessionManifest(
        models_file=models_file, models_sha256=models_sha256,
        study_id=study_id, protocol_version="1", participant_id=participant_id, session_id=session_id,
        created_at="2026-01-05T10:00:00+00:00", simulated=simulated, status=status,
        protocol_sha256=hashlib.sha256(protocol_text.encode()).hexdigest(), software_version="0.1.0",
        seed=7, rig={"driver": "simulated" if simulated else "serial", "actuator": actuator},
        emg={"channels": list(MUSCLES), "rate_hz": EMG_RATE_HZ} if emg else None,
        mvc_mv=mvc_mv, trials=records,
    )
    (folder / "session.json").write_text(manifest.model_dump_json(indent=2), encoding="utf-8")
    return folder


def rewrite_json(path: Path, **changes) -> None:
    """Change top-level keys of a JSON file in place (for corrupt-input tests)."""
    raw = json.loads(path.read_text(encoding="utf-8"))
    raw.update(changes)
    path.write_text(json.dumps(raw, indent=2), encoding="utf-8")


# --- whole studies --------------------------------------------------------------------

class _Plan:
    def __init__(self) -> None:
        self.index = 0
        self.trials: list[TrialSpec] = []

    def add(self, kind: str, block_id: str, *, condition: str | None = None, value: float | None = None,
            unit: str | None = None, repetition: int = 1, duration_s: float = 10.0, details: dict | None = None,
            **spec) -> TrialSpec:
        self.index += 1
        planned = PlannedTrial(index=self.index, block_id=block_id, kind=kind, condition=condition,
                               parameter_value=value, parameter_unit=unit, repetition=repetition,
                               planned_duration_s=duration_s, details=details or {})
        trial = TrialSpec(planned=planned, **spec)
        self.trials.append(trial)
        return trial


def _calibrated_plan(duration_s: float) -> _Plan:
    """A session's plan that starts with its calibration trial."""
    plan = _Plan()
    plan.add("calibration", "calibration", duration_s=duration_s, kin=calibration_kin(duration_s),
             reference={"kind": "calibration"},
             segments=[Segment(name=f"loop{i + 1}", t_start_s=i * duration_s / 4, t_end_s=(i + 1) * duration_s / 4)
                       for i in range(4)], emg_rate_hz=None)
    return plan


def _people(participants: Sequence[str], rng: np.random.Generator, spread: float):
    """Each participant's position, id and person factor ``1 + spread * N(0, 1)``, drawn in turn."""
    for p_i, pid in enumerate(participants):
        yield p_i, pid, 1.0 + spread * rng.standard_normal()


STUDY1_LAG_S = {"S1": 0.12, "S2": 0.11, "S3": 0.09, "D1": 0.04, "D2": 0.035, "D3": 0.02}
STUDY1_GAIN = {"S1": 0.70, "S2": 0.75, "S3": 0.85, "D1": 0.90, "D2": 0.92, "D3": 0.97}


def _add_feedforward(plan: _Plan, block_id: str, model: str, freq_hz: float, duration_s: float,
                     lag_s: float, **kin_options) -> None:
    """One study-1 feedforward trial of ``model`` on a 20 deg sine at ``freq_hz``."""
    plan.add("feedforward_tracking", block_id, condition=model, value=freq_hz, unit="hz",
             duration_s=duration_s, details={"amplitude_deg": 20.0, "frequency_hz": freq_hz},
             kin=tracking_kin("sine", freq_hz, duration_s, lag_s=lag_s, gain=STUDY1_GAIN[model], **kin_options),
             reference={"kind": "sine", "amplitude_deg": 20.0, "frequency_hz": freq_hz}, emg_rate_hz=None)


def build_study1(root: Path, participants: Sequence[str] = ("01", "02", "03", "04"), *,
                 frequencies_hz: Sequence[float] = (0.1, 1.0, 2.0), duration_s: dict[float, float] | None = None,
                 large_pouch: Sequence[str] = ("01", "02"), calibration_s: float = 20.0,
                 study_id: str = "study1_model_comparison", seed: int = 1, simulated: bool = False) -> list[Path]:
    """Study 1 (Section IV-A): six models x frequencies, plus S3/D3 at 1 Hz on the large pouch."""
    duration_s = duration_s or {0.1: 12.0, 1.0: 5.0, 2.0: 4.0}
    rng = np.random.default_rng(seed)
    folders = []
    for p_i, pid, person in _people(participants, rng, 0.15):
        plan = _calibrated_plan(calibration_s)
        for freq in frequencies_hz:
            for model in STUDY1_LAG_S:
                lag = STUDY1_LAG_S[model] * person * (1.0 + 0.05 * rng.standard_normal())
                _add_feedforward(plan, "ff", model, freq, duration_s[freq], lag, torque_amp_nm=0.2)
        stamp = f"2026010{1 + p_i % 8}T09{p_i:02d}00"
        folders.append(write_session(root, study_id=study_id, participant_id=pid, trials=plan.trials,
                                     stamp=stamp, simulated=simulated, emg=False))
        if pid in large_pouch:
            plan = _calibrated_plan(calibration_s)
            for model in ("S3", "D3"):
                lag = STUDY1_LAG_S[model] * (1.5 if model == "S3" else 1.1) * person
                _add_feedforward(plan, "ff_large", model, 1.0, duration_s[1.0], lag)
            folders.append(write_session(root, study_id=study_id, participant_id=pid, trials=plan.trials,
                                         stamp=stamp.replace("T09", "T15"), simulated=simulated,
                                         actuator="large_pouch", emg=False))
    return folders


STUDY2_TORQUE = {"none": 1.0, "static": 0.36, "dynamic": 0.27, "dynamic_nolpv": 0.30}
STUDY2_EMG = {"none": 1.0, "static": 0.55, "dynamic": 0.50, "dynamic_nolpv": 0.60}
STUDY2_WOBBLE_DEG = {"none": 0.004, "static": 0.003, "dynamic": 0.003, "dynamic_nolpv": 0.02}
MVC_MV = {"FCU": 0.50, "FCR": 0.40, "ECU": 0.45, "ECR": 0.35}
BASE_EMG_MV = {"FCU": 0.10, "FCR": 0.08, "ECU": 0.06, "ECR": 0.05}


def build_study2(root: Path, participants: Sequence[str] = ("01", "02", "03"), *,
                 speeds_dps: Sequence[float] = (8.0, 40.0, 80.0, 120.0), trials_per_condition: int = 2,
                 tracking_s: float | dict[float, float] | None = None, reaching_hold_s: float = 1.0,
                 reaching_targets: Sequence[float] = (20.0, -10.0, 0.0, 10.0, -20.0),
                 calibration_s: float = 20.0, mvc_s: float = 2.0, mvc_repetitions: int = 1,
                 emg_rate_hz: float = EMG_RATE_HZ, study_id: str = "study2_assistance", seed: int = 2,
                 simulated: bool = False, mvc_in_manifest: bool = True) -> list[Path]:
    """Study 2 (Section V-A): MVC, tracking at each speed x condition, target reaching.

    ``tracking_s`` None gives two periods of each triangle (at least 3 s); a
    dict gives the duration per speed.
    """
    rng = np.random.default_rng(seed)
    folders = []
    for p_i, pid, person in _people(participants, rng, 0.1):
        plan = _calibrated_plan(calibration_s)
        mvc = {m: v * person for m, v in MVC_MV.items()}
        for direction in ("flexion", "extension"):
            for rep in range(1, mvc_repetitions + 1):
                plan.add("mvc", "mvc", condition=direction, repetition=rep, duration_s=mvc_s,
                         kin=tracking_kin("sine", 0.1, mvc_s),
                         emg=emg_frame(mvc_s, dict(mvc), rate_hz=emg_rate_hz, seed=seed + p_i + rep),
                         results={"mvc_rms_mv": mvc}, emg_rate_hz=emg_rate_hz)
        for speed in speeds_dps:
            period = 80.0 / speed
            if isinstance(tracking_s, dict):
                duration = tracking_s[speed]
            else:
                duration = tracking_s if tracking_s is not None else max(3.0, 2 * period)
            conditions = ["none", "static", "dynamic"] + (["dynamic_nolpv"] if speed == speeds_dps[0] else [])
            for condition in conditions:
                for rep in range(1, trials_per_condition + 1):
                    noise = 1.0 + 0.05 * rng.standard_normal()
                    torque = 0.5 * STUDY2_TORQUE[condition] * (1 + speed / 200) * person * noise
                    levels = {m: BASE_EMG_MV[m] * STUDY2_EMG[condition] * person * noise for m in MUSCLES}
                    plan.add("assisted_tracking", "tracking", condition=condition, value=speed, unit="dps",
                             repetition=rep, duration_s=duration,
                             details={"amplitude_deg": 20.0, "speed_dps": speed},
                             kin=tracking_kin("triangle", speed, duration,
                                              lag_s=(0.05 + 0.002 * speed) * person * noise,
                                              torque_amp_nm=torque, wobble_deg=STUDY2_WOBBLE_DEG[condition] * noise,
                                              gain=0.98),
                             emg=emg_frame(duration, levels, rate_hz=emg_rate_hz, seed=plan.index),
                             reference={"kind": "triangle", "amplitude_deg": 20.0, "speed_dps": speed,
                                        "period_s": period}, emg_rate_hz=emg_rate_hz)
        for condition in ("none", "static", "dynamic"):
            for rep in range(1, trials_per_condition + 1):
                hold = reaching_hold_s * (1.0 + 0.05 * rng.standard_normal())
                kin = reaching_kin(reaching_targets, hold, torque_amp_nm=0.4 * STUDY2_TORQUE[condition] * person)
                duration = len(kin) / LOOP_RATE_HZ
                levels = {m: BASE_EMG_MV[m] * STUDY2_EMG[condition] * person for m in MUSCLES}
                targets = [{"target_deg": float(x), "reached": True, "time_s": round(hold, 6)}
                           for x in reaching_targets]
                plan.add("target_reaching", "reaching", condition=condition, repetition=rep, duration_s=duration,
                         details={"targets_deg": list(reaching_targets)}, kin=kin,
                         emg=emg_frame(duration, levels, rate_hz=emg_rate_hz, seed=1000 + plan.index),
                         reference={"kind": "targets", "targets_deg": list(reaching_targets)},
                         results={"finish_time_s": round(duration - 0.01, 6), "targets": targets},
                         emg_rate_hz=emg_rate_hz)
        stamp = f"2026020{1 + p_i % 8}T10{p_i:02d}00"
        folders.append(write_session(root, study_id=study_id, participant_id=pid, trials=plan.trials, stamp=stamp,
                                     simulated=simulated, mvc_mv=mvc if mvc_in_manifest else None))
    return folders


__all__ = [
    "SCHEMA_VERSION",
    "TrialSpec",
    "build_study1",
    "build_study2",
    "calibration_kin",
    "emg_frame",
    "kin_frame",
    "quantise",
    "reaching_kin",
    "rewrite_json",
    "sha256_of",
    "sine_ref",
    "tracking_kin",
    "triangle_ref",
    "write_session",
    "write_tsv",
]
