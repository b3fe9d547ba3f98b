"""Safety layer of the loop (DESIGN.md tick: ``safety.clamp``; opensourceleg habit of layered limits).

Three layers, each with its own error: the command (clamped every tick to
the per-user range and the hardware limit, non-finite -> fault), the measured
state (fault flags, non-finite angle), and stale or frozen sensors.
"""
from __future__ import annotations

__all__ = ["PressureLimiter", "SensorWatch"]

import math
from collections import deque

from data_schema.rig import RigFlag, RigSample

from .errors import SafetyError


class PressureLimiter:
    """Clamp the signed pressure to ``[-ext_max_kpa, +flex_max_kpa]`` and the hardware limit."""

    def __init__(self, flex_max_kpa: float, ext_max_kpa: float, hardware_max_kpa: float):
        for name, value in (("flex_max_kpa", flex_max_kpa), ("ext_max_kpa", ext_max_kpa)):
            if not (math.isfinite(value) and value >= 0):
                raise SafetyError(f"{name} must be a finite pressure >= 0, got {value}")
        self.flex_max_kpa = min(flex_max_kpa, hardware_max_kpa)
        self.ext_max_kpa = min(ext_max_kpa, hardware_max_kpa)
        self.clamped_ticks = 0

    def clamp(self, u_kpa: float) -> float:
        """The command to send; raises ``SafetyError`` for NaN/inf (the caller vents)."""
        if not math.isfinite(u_kpa):
            raise SafetyError(f"controller produced a non-finite pressure command ({u_kpa!r})")
        if u_kpa > self.flex_max_kpa:
            self.clamped_ticks += 1
            return self.flex_max_kpa
        if u_kpa < -self.ext_max_kpa:
            self.clamped_ticks += 1
            return -self.ext_max_kpa
        return u_kpa


class SensorWatch:
    """Checks every sample: fault flags, non-finite values, stale sequence, frozen encoder.

    A frozen encoder is an angle that does not change by a single count for
    ``frozen_window_s`` while the commanded pressure swept more than
    ``frozen_min_sweep_kpa`` (a wrist at rest legitimately reads the same
    count for a long time, so an unchanging angle alone is no fault).
    """

    def __init__(self, rate_hz: float, *, stale_ticks: int = 5, frozen_window_s: float = 2.0,
                 frozen_min_sweep_kpa: float = 20.0):
        self.stale_ticks = stale_ticks
        self.window = max(2, int(round(frozen_window_s * rate_hz)))
        self.min_sweep_kpa = frozen_min_sweep_kpa
        self._last_seq: int | None = None
        self._same_seq = 0
        self._theta: deque[float] = deque(maxlen=self.window)
        self._u: deque[float] = deque(maxlen=self.window)

    def check(self, sample: RigSample, u_cmd_kpa: float) -> None:
        if sample.flags & RigFlag.faults():
            names = [f.name for f in RigFlag if f and f in RigFlag.faults() and sample.flags & f]
            raise SafetyError(f"rig reported {', '.join(n.lower() for n in names)}")
        for name in ("theta_deg", "torque_nm", "p_flex_kpa", "p_ext_kpa"):
            if not math.isfinite(getattr(sample, name)):
                raise SafetyError(f"rig sample has non-finite {name}")
        if self._last_seq is not None and sample.seq == self._last_seq:
            self._same_seq += 1
            if self._same_seq >= self.stale_ticks:
                raise SafetyError(f"rig samples stale: sequence number stuck at {sample.seq}")
        else:
            self._same_seq = 0
        self._last_seq = sample.seq
        self._theta.append(sample.theta_deg)
        self._u.append(u_cmd_kpa)
        if len(self._theta) == self.window and max(self._theta) == min(self._theta):
            if max(self._u) - min(self._u) > self.min_sweep_kpa:
                raise SafetyError(
                    "encoder frozen: angle unchanged while the pressure command swept "
                    f"{max(self._u) - min(self._u):.0f} kPa"
                )
