"""Error tree of the hardware package (after python-can's ``CanError``).

``HardwareError`` is the root. Low-level errors (serial, socket) are wrapped
with ``raise ... from error``.
"""
from __future__ import annotations

__all__ = [
    "HardwareError",
    "RigNotOpenError",
    "RigTimeoutError",
    "RigCommandError",
    "RigFaultError",
    "UnknownBackendError",
    "EMGError",
    "RigConfigError",
]


class HardwareError(RuntimeError):
    """Root of all hardware errors."""


class RigNotOpenError(HardwareError):
    """A rig or EMG source was used before ``open()``/``start()`` or after ``close()``."""


class RigTimeoutError(HardwareError, TimeoutError):
    """No sample arrived within the read timeout."""


class RigCommandError(HardwareError, ValueError):
    """A pressure command was not a finite number; the rig was vented."""


class RigFaultError(HardwareError):
    """The rig reported a fault (encoder, pressure, load cell) or an injected fault."""


class UnknownBackendError(HardwareError, LookupError):
    """No backend is registered under the requested driver name."""


class EMGError(HardwareError):
    """The EMG source failed (connection lost, counter jump, overflow)."""


class RigConfigError(HardwareError, ValueError):
    """A backend was given an unknown option or an invalid value (options, fault kinds, tasks)."""
