"""Injected faults of the simulated rig (DESIGN.md "Hardware package"; opensourceleg habit).

Each fault is a window on the rig's sample clock (``RigSample.t``):

``sensor_dropout``
    No frame arrives: ``read()`` returns no sample, so the base class raises
    ``RigTimeoutError``. On virtual time the read does not sleep; on the wall
    clock it blocks for the timeout as a serial read would. The sample
    counter keeps counting, so ``seq`` jumps after the dropout.
``frozen_encoder``
    The angle stops changing at its value at the window's start. The
    firmware cannot tell a frozen reading from a still wrist, so no flag.
``stuck_valve``
    One regulator (``side``: ``"flex"`` or ``"ext"``) ignores set points,
    vents included, and keeps regulating to the set point it had. The
    firmware compares each regulator's feedback with a model of the healthy
    regulator driven by the commands; ``PRESSURE_FAULT`` is set once they
    disagree by more than ``PRESSURE_FAULT_KPA`` for more than
    ``PRESSURE_FAULT_DELAY_S`` (a command that equals the stuck set point
    cannot be told apart). After the window the regulator follows commands again.
``noise_burst``
    Large sensor noise on angle (``NOISE_BURST_THETA_DEG``) and torque
    (``NOISE_BURST_TORQUE_NM``); no flag.
"""
from __future__ import annotations

__all__ = [
    "FAULT_KINDS",
    "Fault",
    "FaultSchedule",
    "NOISE_BURST_THETA_DEG",
    "NOISE_BURST_TORQUE_NM",
    "PRESSURE_FAULT_KPA",
    "PRESSURE_FAULT_DELAY_S",
]

import math
from dataclasses import dataclass

from ..errors import RigConfigError

FAULT_KINDS: tuple[str, ...] = ("sensor_dropout", "frozen_encoder", "stuck_valve", "noise_burst")
NOISE_BURST_THETA_DEG = 5.0
NOISE_BURST_TORQUE_NM = 1.0
PRESSURE_FAULT_KPA = 5.0
PRESSURE_FAULT_DELAY_S = 0.2


@dataclass
class Fault:
    """One injected fault; ``start_step``/``end_step`` are set when the rig is open."""

    kind: str
    t_start_s: float
    duration_s: float
    side: str = "flex"
    start_step: int | None = None
    end_step: int | None = None
    started: bool = False
    ended: bool = False
    frozen_theta_deg: float | None = None

    @property
    def t_end_s(self) -> float:
        return self.t_start_s + self.duration_s

    def covers(self, t_s: float) -> bool:
        return self.t_start_s <= t_s < self.t_end_s


class FaultSchedule:
    """The faults injected into one rig, in sample-clock seconds."""

    def __init__(self) -> None:
        self.faults: list[Fault] = []

    def add(self, kind: str, t_start_s: float, duration_s: float, side: str = "flex") -> Fault:
        if kind not in FAULT_KINDS:
            raise RigConfigError(f"unknown fault kind {kind!r} (known: {', '.join(FAULT_KINDS)})")
        if not math.isfinite(t_start_s):
            raise RigConfigError(f"fault {kind}: t_start_s must be finite, got {t_start_s!r}")
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise RigConfigError(f"fault {kind}: duration_s must be > 0, got {duration_s!r}")
        if side not in ("flex", "ext"):
            raise RigConfigError(f"fault {kind}: side must be 'flex' or 'ext', got {side!r}")
        fault = Fault(kind, float(t_start_s), float(duration_s), side)
        self.faults.append(fault)
        return fault

    def active(self, kind: str, t_s: float) -> Fault | None:
        """The first fault of ``kind`` whose window covers ``t_s``."""
        for fault in self.faults:
            if fault.kind == kind and fault.covers(t_s):
                return fault
        return None

    def place(self, t_origin_s: float, dt_s: float) -> None:
        """Map every window onto integration steps (called at ``open()``)."""
        for fault in self.faults:
            self._place_one(fault, t_origin_s, dt_s)

    @staticmethod
    def _place_one(fault: Fault, t_origin_s: float, dt_s: float) -> None:
        fault.start_step = math.ceil((fault.t_start_s - t_origin_s) / dt_s - 1e-9)
        fault.end_step = math.ceil((fault.t_end_s - t_origin_s) / dt_s - 1e-9)
        fault.started = fault.ended = False
        fault.frozen_theta_deg = None

    def next_step(self, after_step: int) -> int | None:
        """The first start/end step after ``after_step`` that is still to be processed."""
        best = None
        for f in self.faults:
            if f.start_step is None:
                continue
            for step, done in ((f.start_step, f.started), (f.end_step, f.ended)):
                if not done and step > after_step and (best is None or step < best):
                    best = step
        return best
