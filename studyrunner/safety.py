"""Safety layer of the loop (DESIGN.md tick: ``safety.clamp``; opensourceleg habit of layered limits).

Three layers, each with its own error: the command (clamped every tick to
the per-user range and the hardware limit, non-finite -> fault), the measured
state (fault flags, non-finite angle), and stale or frozen sensors.
"""
from __future__ import annotations

__all__ = ["PressureLimiter", "SensorWatch"]

import math

from data_schema.rig import RigFlag, RigSample

from .errors import SafetyError

_FAULTS = int(RigFlag.faults())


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

    A frozen encoder is an angle that has not changed by a single count for
    at least ``frozen_window_s`` while the commanded pressure swept more than
    ``frozen_min_sweep_kpa`` since that last change (a wrist at rest legitimately reads the same
    count for a long time, so an unchanging angle alone is no fault).
    """

    def __init__(self, rate_hz: float, *, stale_ticks: int = 5, frozen_window_s: float = 2.0,
                 frozen_min_sweep_kpa: float = 20.0):
        self.stale_ticks = stale_ticks
        self.window = max(2, int(round(frozen_window_s * rate_hz)))
        self.min_sweep_kpa = frozen_min_sweep_kpa
        self._last_seq: int | None = None
        self._same_seq = 0
        self._theta = math.nan
        self._unchanged = 0            # ticks since the angle last changed
        self._u_lo = math.inf          # command range since the angle last changed
        self._u_hi = -math.inf

    def check(self, sample: RigSample, u_cmd_kpa: float) -> None:
        """O(1) per tick: it runs inside the 100 Hz loop."""
        if sample.flags & _FAULTS:
            names = [f.name for f in RigFlag if f and f in RigFlag.faults() and sample.flags & f]
            raise SafetyError(f"rig reported {', '.join(n.lower() for n in names)}")
        theta = sample.theta_deg
        if not (math.isfinite(theta) and math.isfinite(sample.torque_nm)
                and math.isfinite(sample.p_flex_kpa) and math.isfinite(sample.p_ext_kpa)):
            bad = [n for n in ("theta_deg", "torque_nm", "p_flex_kpa", "p_ext_kpa")
                   if not math.isfinite(getattr(sample, n))]
            raise SafetyError(f"rig sample has non-finite {', '.join(bad)}")
        if sample.seq == self._last_seq:
            self._same_seq += 1
            if self._same_seq >= self.stale_ticks:
                raise SafetyError(f"rig samples stale: sequence number stuck at {sample.seq}")
        else:
            self._same_seq = 0
        self._last_seq = sample.seq
        if theta != self._theta:
            self._theta = theta
            self._unchanged = 0
            self._u_lo = self._u_hi = u_cmd_kpa
            return
        self._unchanged += 1
        if u_cmd_kpa < self._u_lo:
            self._u_lo = u_cmd_kpa
        if u_cmd_kpa > self._u_hi:
            self._u_hi = u_cmd_kpa
        if self._unchanged >= self.window and self._u_hi - self._u_lo > self.min_sweep_kpa:
            raise SafetyError(
                "encoder frozen: angle unchanged while the pressure command swept "
                f"{self._u_hi - self._u_lo:.0f} kPa"
            )
