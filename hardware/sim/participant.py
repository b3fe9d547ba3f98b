"""The simulated person: every person-specific parameter (paper Sections II-B, II-C, V-A).

Units are SI or named in the field. Defaults are the population medians of
:mod:`hardware.sim.population`, where each value's source is documented.
"""
from __future__ import annotations

__all__ = ["SimulatedParticipant"]

import math
from dataclasses import dataclass, fields

from data_schema.channels import MUSCLES

from ..errors import RigConfigError
from .population import draw_parameters


@dataclass(frozen=True)
class SimulatedParticipant:
    """A simulated participant's wrist, muscles, motor control and EMG.

    Passive wrist (Section II-B, Eq. 6; Charles & Hogan 2011): stiffness and
    damping about ``rest_angle_deg``, hand inertia. Muscles: maximal
    isometric torques, a first-order activation with a 10-90 % rise time
    (Section II-C's 60 ms low-pass L), intrinsic stiffness and damping that
    grow with activation, relaxed tone and co-contraction. Motor control
    (Section II-B, H = F + B): visual reaction delay, proprioceptive delay,
    delayed feedback gains, an adaptive internal model (initial error and
    adaptation time constant) and signal-dependent motor noise of each muscle's command. EMG (Section
    V-A): RMS at MVC per muscle in ``MUSCLES`` order (FCU, FCR, ECU, ECR),
    crosstalk, electrode noise, mains hum.
    """

    participant_id: str
    stiffness_nm_per_rad: float = 1.2
    damping_nms_per_rad: float = 0.025
    inertia_kgm2: float = 0.0020
    rest_angle_deg: float = 0.0
    max_flexion_torque_nm: float = 9.0
    extension_to_flexion_strength: float = 0.65
    muscle_rise_time_s: float = 0.060
    activation_stiffness_nm_per_rad: float = 5.0
    activation_damping_nms_per_rad: float = 0.08
    relaxed_tone: float = 0.006
    cocontraction_torque_nm: float = 0.15
    adaptive_cocontraction_nm_per_deg: float = 0.01
    reaction_delay_s: float = 0.125
    proprioceptive_delay_s: float = 0.055
    feedback_stiffness_nm_per_rad: float = 1.0
    feedback_damping_nms_per_rad: float = 0.03
    internal_model_error: float = 0.0
    adaptation_time_s: float = 1.5
    motor_noise_fraction: float = 0.0225
    motor_noise_floor_nm: float = 0.005
    mvc_effort: float = 0.95
    emg_mvc_rms_mv: tuple[float, ...] = (0.55, 0.55, 0.55, 0.55)
    emg_crosstalk: float = 0.06
    emg_noise_rms_mv: float = 0.005
    emg_hum_mv: float = 0.003

    def __post_init__(self) -> None:
        if not isinstance(self.participant_id, str) or not self.participant_id:
            raise RigConfigError("participant_id must be a non-empty string")
        for f in fields(self):
            if f.name in ("participant_id", "emg_mvc_rms_mv"):
                continue
            value = getattr(self, f.name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise RigConfigError(f"participant {self.participant_id}: {f.name} must be finite, got {value!r}")
            if f.name not in ("rest_angle_deg", "internal_model_error") and value < 0:
                raise RigConfigError(f"participant {self.participant_id}: {f.name} must be >= 0, got {value!r}")
        for name in ("stiffness_nm_per_rad", "inertia_kgm2", "max_flexion_torque_nm",
                     "extension_to_flexion_strength", "muscle_rise_time_s", "adaptation_time_s"):
            if getattr(self, name) <= 0:
                raise RigConfigError(f"participant {self.participant_id}: {name} must be > 0")
        if not 0.0 < self.mvc_effort <= 1.0:
            raise RigConfigError(f"participant {self.participant_id}: mvc_effort must be in (0, 1]")
        if not 0.0 <= self.relaxed_tone < 0.1:
            raise RigConfigError(f"participant {self.participant_id}: relaxed_tone must be in [0, 0.1)")
        if abs(self.internal_model_error) >= 0.9:
            raise RigConfigError(f"participant {self.participant_id}: internal_model_error must be in (-0.9, 0.9)")
        emg = tuple(float(v) for v in self.emg_mvc_rms_mv)
        if len(emg) != len(MUSCLES) or not all(math.isfinite(v) and v > 0 for v in emg):
            raise RigConfigError(
                f"participant {self.participant_id}: emg_mvc_rms_mv needs {len(MUSCLES)} positive values "
                f"({', '.join(MUSCLES)}), got {self.emg_mvc_rms_mv!r}"
            )
        object.__setattr__(self, "emg_mvc_rms_mv", emg)

    # derived quantities ----------------------------------------------------
    @property
    def max_extension_torque_nm(self) -> float:
        return self.max_flexion_torque_nm * self.extension_to_flexion_strength

    @property
    def muscle_time_constant_s(self) -> float:
        """First-order time constant whose 10-90 % rise equals ``muscle_rise_time_s``."""
        return self.muscle_rise_time_s / math.log(9.0)

    def emg_mvc(self, muscle: str) -> float:
        """RMS EMG (mV) of ``muscle`` at full activation."""
        return self.emg_mvc_rms_mv[MUSCLES.index(muscle)]

    @classmethod
    def from_population(cls, participant_id: str, seed: int = 0) -> SimulatedParticipant:
        """Draw a participant from :data:`hardware.sim.population.POPULATION`.

        Deterministic in ``(participant_id, seed)`` through sha256 seeding;
        distributions and their sources are listed in the population table.
        """
        values = draw_parameters(participant_id, seed)
        emg = tuple(values.pop(f"emg_mvc_rms_mv_{m}") for m in MUSCLES)
        return cls(participant_id=participant_id, emg_mvc_rms_mv=emg, **values)
