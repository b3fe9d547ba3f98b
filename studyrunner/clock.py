"""What time it is for the fixed-rate loop: the wall clock or virtual time.

DESIGN.md "The control loop": a ``Clock`` decides what time it is. The loop
code is the same for both; ``RealClock`` runs the rig at the paper's 100 Hz
(Section III-A), ``SimClock`` lets a dry run go as fast as the machine allows.
Times are seconds as floats on the clock's own time base (not wall-clock dates).
"""
from __future__ import annotations

__all__ = ["Clock", "RealClock", "SimClock"]

import math
import time
from abc import ABC, abstractmethod

from .errors import LoopError


class Clock(ABC):
    """Source of time for the loop.

    ``now()`` is monotonic; ``sleep_until(t)`` returns once ``now() >= t``
    (at once when ``t`` has passed). ``realtime`` tells whether the clock
    follows physical time (True) or is virtual (False).
    """

    realtime: bool

    @abstractmethod
    def now(self) -> float:
        """Current time in seconds on this clock's time base."""

    @abstractmethod
    def sleep_until(self, t: float) -> None:
        """Block until ``now() >= t``; never returns early."""


class RealClock(Clock):
    """Monotonic wall clock (``time.perf_counter``) with absolute deadlines.

    ``sleep_until`` sleeps with ``time.sleep`` until about ``spin_s`` before
    the deadline (the OS wakes threads late by up to a millisecond or so), then
    busy-waits on ``perf_counter`` until the deadline has passed. A larger
    ``spin_s`` buys lower lateness for more CPU.
    """

    realtime = True

    def __init__(self, spin_s: float = 0.002):
        if not (math.isfinite(spin_s) and spin_s >= 0):
            raise LoopError(f"spin_s must be a finite number >= 0, got {spin_s!r}")
        self.spin_s = float(spin_s)

    def now(self) -> float:
        return time.perf_counter()

    def sleep_until(self, t: float) -> None:
        if not math.isfinite(t):
            raise LoopError(f"sleep_until needs a finite deadline, got {t!r}")
        remaining = t - time.perf_counter()
        if remaining > self.spin_s:
            time.sleep(remaining - self.spin_s)
        while time.perf_counter() < t:
            pass


class SimClock(Clock):
    """Virtual time starting at ``start_s`` (0.0 by default).

    ``sleep_until(t)`` jumps to ``t`` at once and never moves time backwards
    (a deadline in the past leaves the time as it is). ``advance(dt_s)`` lets a
    simulated tick consume time, e.g. to exercise overrun handling.
    """

    realtime = False

    def __init__(self, start_s: float = 0.0):
        if not math.isfinite(start_s):
            raise LoopError(f"start_s must be finite, got {start_s!r}")
        self._t = float(start_s)

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        if not math.isfinite(t):
            raise LoopError(f"sleep_until needs a finite deadline, got {t!r}")
        if t > self._t:
            self._t = float(t)

    def advance(self, dt_s: float) -> None:
        """Move virtual time forward by ``dt_s`` >= 0 seconds."""
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise LoopError(f"advance needs a finite dt_s >= 0, got {dt_s!r}")
        self._t += float(dt_s)
