"""Reference trajectories shown on the participant's screen (Sections IV-A and V-A)."""
from __future__ import annotations

__all__ = ["sine_deg", "triangle_deg", "triangle_period_s", "TargetSequence"]

import math
from collections.abc import Sequence
from dataclasses import dataclass, field


def sine_deg(t_s: float, amplitude_deg: float, frequency_hz: float) -> float:
    """Study 1 reference (Section IV-A): ``A sin(2 pi f t)``, starting at 0 deg."""
    return amplitude_deg * math.sin(2.0 * math.pi * frequency_hz * t_s)


def triangle_period_s(amplitude_deg: float, speed_dps: float) -> float:
    """Period of a triangle of amplitude A at constant speed v: 4 A / v (8 deg/s at 20 deg: 10 s)."""
    return 4.0 * amplitude_deg / speed_dps


def triangle_deg(t_s: float, amplitude_deg: float, speed_dps: float) -> float:
    """Study 2 reference (Section V-A): triangular wave of amplitude A at speed v,
    starting at 0 deg and rising first (0 -> +A -> -A -> 0 per period)."""
    period = triangle_period_s(amplitude_deg, speed_dps)
    phase = (t_s / period + 0.25) % 1.0          # 0.25 puts t=0 at the rising zero crossing
    if phase < 0.5:
        return amplitude_deg * (4.0 * phase - 1.0)
    return amplitude_deg * (3.0 - 4.0 * phase)


@dataclass
class TargetSequence:
    """Target reaching state machine (Section V-A).

    A target counts as reached once the angle has stayed within
    ``tolerance_deg`` for ``dwell_s`` without leaving; then the next target
    is shown. A target not reached within ``timeout_s`` is skipped (logged by
    the caller). ``update`` returns the target to show now, or ``None`` when
    the sequence is finished.
    """

    targets_deg: Sequence[float]
    tolerance_deg: float
    dwell_s: float
    timeout_s: float
    index: int = 0
    shown_at_s: float = 0.0
    inside_since_s: float | None = None
    outcomes: list[dict] = field(default_factory=list)

    @property
    def done(self) -> bool:
        return self.index >= len(self.targets_deg)

    @property
    def current_deg(self) -> float | None:
        return None if self.done else float(self.targets_deg[self.index])

    def update(self, t_s: float, theta_deg: float) -> float | None:
        if self.done:
            return None
        target = float(self.targets_deg[self.index])
        if abs(theta_deg - target) <= self.tolerance_deg:
            if self.inside_since_s is None:
                self.inside_since_s = t_s
            if t_s - self.inside_since_s >= self.dwell_s - 1e-9:
                self._advance(t_s, reached=True)
                return self.current_deg
        else:
            self.inside_since_s = None
        if t_s - self.shown_at_s >= self.timeout_s - 1e-9:
            self._advance(t_s, reached=False)
        return self.current_deg

    def close(self, t_s: float) -> None:
        """The trial ended: the target on screen and any not yet shown count as not reached."""
        while not self.done:
            self._advance(t_s, reached=False)

    def _advance(self, t_s: float, *, reached: bool) -> None:
        self.outcomes.append(
            {
                "target_deg": float(self.targets_deg[self.index]),
                "reached": reached,
                "shown_at_s": round(self.shown_at_s, 6),
                "time_s": round(t_s - self.shown_at_s, 6),
            }
        )
        self.index += 1
        self.shown_at_s = t_s
        self.inside_since_s = None
