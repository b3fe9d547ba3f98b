"""Contracts between the rig backends and the runner: one sample, status flags, tasks.

See DESIGN.md "The control loop" and the paper's Section III-A (signed input:
positive inflates the flexor pouch, negative the extensor pouch).
"""
from __future__ import annotations

__all__ = ["RigFlag", "RigSample", "ParticipantTask", "split_signed_pressure"]

import enum
import math
from dataclasses import dataclass


class RigFlag(enum.IntFlag):
    """Status bits reported with every sample (the firmware's status byte)."""

    OK = 0
    VENTED = 1              # both regulators are at atmosphere
    WATCHDOG = 2            # no valid command for 100 ms: firmware vented
    ENCODER_FAULT = 4       # encoder parity error, dropout or frozen reading
    PRESSURE_FAULT = 8      # regulator feedback out of range or stuck
    LOADCELL_FAULT = 16     # load cell saturated or missing
    JOINT_LIMIT = 32        # wrist at a hard end stop
    COMMAND_CLAMPED = 64    # last command exceeded the hardware limit and was clamped

    @classmethod
    def faults(cls) -> RigFlag:
        """Flags that must abort a trial."""
        return cls.ENCODER_FAULT | cls.PRESSURE_FAULT | cls.LOADCELL_FAULT


@dataclass(frozen=True, slots=True)
class RigSample:
    """One reading of the rig at the loop rate.

    ``t`` is seconds on the runner's clock, ``seq`` the backend's sample counter.
    """

    t: float
    seq: int
    theta_deg: float
    torque_nm: float
    p_flex_kpa: float
    p_ext_kpa: float
    flags: int = 0

    @property
    def has_fault(self) -> bool:
        return bool(self.flags & RigFlag.faults()) or not math.isfinite(self.theta_deg)


class ParticipantTask(enum.StrEnum):
    """What the participant is asked to do; the simulated person obeys it.

    The real rig ignores it (a real person reads the screen and the operator).
    """

    RELAXED = "relaxed"              # calibration, feedforward trials: let the rig move the wrist
    TRACK = "track"                  # follow the target on the screen
    MVC_FLEXION = "mvc_flexion"      # maximal isometric flexion
    MVC_EXTENSION = "mvc_extension"  # maximal isometric extension
    REST = "rest"


def split_signed_pressure(u_kpa: float) -> tuple[float, float]:
    """Signed input of Section III-A to (p_flex_kpa, p_ext_kpa); never both > 0."""
    if u_kpa > 0.0:
        return u_kpa, 0.0
    if u_kpa < 0.0:
        return 0.0, -u_kpa
    return 0.0, 0.0
