"""Device interfaces: ``Rig`` and ``EMGSource`` (DESIGN.md "Hardware package").

One abstract base class per kind of device does lifecycle, timeouts and
limits once; each backend fills in the transport (``_open_internal``,
``_read_internal``, ``_command_internal``, ``_vent_internal``,
``_close_internal``). Backends register by name and are chosen by the
protocol's ``rig.driver`` / ``emg.driver``.
"""
from __future__ import annotations

__all__ = ["Rig", "EMGSource", "register_rig", "register_emg", "rig_backends", "emg_backends", "make_rig", "make_emg"]

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np

from data_schema.rig import ParticipantTask, RigSample, split_signed_pressure

from .errors import RigCommandError, RigNotOpenError, RigTimeoutError, UnknownBackendError

_RIGS: dict[str, type[Rig]] = {}
_EMGS: dict[str, type[EMGSource]] = {}


def register_rig(name: str) -> Callable[[type[Rig]], type[Rig]]:
    def deco(cls: type[Rig]) -> type[Rig]:
        _RIGS[name] = cls
        return cls

    return deco


def register_emg(name: str) -> Callable[[type[EMGSource]], type[EMGSource]]:
    def deco(cls: type[EMGSource]) -> type[EMGSource]:
        _EMGS[name] = cls
        return cls

    return deco


def rig_backends() -> list[str]:
    _load_builtin_backends()
    return sorted(_RIGS)


def emg_backends() -> list[str]:
    _load_builtin_backends()
    return sorted(_EMGS)


def _load_builtin_backends() -> None:
    # Importing registers them; imported lazily so ``hardware.base`` stays light.
    import importlib

    for module in ("hardware.sim",):
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as error:  # a backend package that is not built yet
            if error.name != module:
                raise


def make_rig(driver: str, **kwargs: Any) -> Rig:
    """Instantiate the rig backend registered as ``driver`` with ``kwargs``."""
    _load_builtin_backends()
    try:
        cls = _RIGS[driver]
    except KeyError:
        raise UnknownBackendError(f"no rig backend '{driver}' (available: {sorted(_RIGS)})") from None
    return cls(**kwargs)


def make_emg(driver: str, **kwargs: Any) -> EMGSource:
    """Instantiate the EMG backend registered as ``driver`` with ``kwargs``."""
    _load_builtin_backends()
    try:
        cls = _EMGS[driver]
    except KeyError:
        raise UnknownBackendError(f"no EMG backend '{driver}' (available: {sorted(_EMGS)})") from None
    return cls(**kwargs)


class Rig(ABC):
    """The exosuit test rig: read one sample, command the signed pressure, vent.

    Use as a context manager: ``__exit__`` always vents and closes, exception
    or not. ``command(u_kpa)`` takes the signed input of Section III-A
    (>0 flexor pouch, <0 extensor pouch, never both), clamps it to
    ``hardware_max_pressure_kpa`` and vents on a non-finite value.
    """

    def __init__(self, *, hardware_max_pressure_kpa: float = 200.0, read_timeout_s: float = 0.1):
        if not (math.isfinite(hardware_max_pressure_kpa) and hardware_max_pressure_kpa > 0):
            raise ValueError(f"hardware_max_pressure_kpa must be > 0, got {hardware_max_pressure_kpa}")
        self.hardware_max_pressure_kpa = float(hardware_max_pressure_kpa)
        self.read_timeout_s = float(read_timeout_s)
        self._is_open = False
        self.last_command_kpa: tuple[float, float] = (0.0, 0.0)
        self.last_command_clamped = False
        """True when the last command exceeded the hardware limit (``RigFlag.COMMAND_CLAMPED``)."""

    # lifecycle -----------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self._is_open

    def open(self) -> Rig:
        if not self._is_open:
            self._open_internal()
            self._is_open = True
        return self

    def close(self) -> None:
        if self._is_open:
            try:
                self._vent_internal()
            finally:
                self._close_internal()
                self._is_open = False

    def __enter__(self) -> Rig:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # the loop's three calls ----------------------------------------------
    def read(self, timeout_s: float | None = None) -> RigSample:
        """The newest sample; raises ``RigTimeoutError`` when none arrives in time."""
        self._require_open()
        sample = self._read_internal(self.read_timeout_s if timeout_s is None else timeout_s)
        if sample is None:
            raise RigTimeoutError(f"no rig sample within {self.read_timeout_s if timeout_s is None else timeout_s:g} s")
        return sample

    def command(self, u_kpa: float) -> tuple[float, float]:
        """Send the signed pressure; returns the (p_flex_cmd_kpa, p_ext_cmd_kpa) sent."""
        self._require_open()
        try:
            u_kpa = float(u_kpa)
        except (TypeError, ValueError):
            self.vent()
            raise RigCommandError(f"pressure command {u_kpa!r} is not a number; actuators vented") from None
        if not math.isfinite(u_kpa):
            self.vent()
            raise RigCommandError(f"pressure command {u_kpa!r} is not finite; actuators vented")
        limit = self.hardware_max_pressure_kpa
        clamped = min(max(u_kpa, -limit), limit)
        p_flex, p_ext = split_signed_pressure(clamped)
        self._command_internal(p_flex, p_ext)
        self.last_command_kpa = (p_flex, p_ext)
        self.last_command_clamped = clamped != u_kpa
        return p_flex, p_ext

    def vent(self) -> None:
        """Open both regulators to atmosphere at once."""
        if self._is_open:
            self._vent_internal()
        self.last_command_kpa = (0.0, 0.0)
        self.last_command_clamped = False

    def cue(self, target_deg: float | None, task: ParticipantTask) -> None:
        """What the screen shows and what the participant was asked to do.

        The real rig ignores it; the simulated participant follows it.
        """
        return None

    def _require_open(self) -> None:
        if not self._is_open:
            raise RigNotOpenError(f"{type(self).__name__} is not open")

    # backend hooks -------------------------------------------------------
    @abstractmethod
    def _open_internal(self) -> None: ...

    @abstractmethod
    def _read_internal(self, timeout_s: float) -> RigSample | None: ...

    @abstractmethod
    def _command_internal(self, p_flex_kpa: float, p_ext_kpa: float) -> None: ...

    @abstractmethod
    def _vent_internal(self) -> None: ...

    def _close_internal(self) -> None:
        """Release the transport (default: nothing to release)."""
        return None


class EMGSource(ABC):
    """A multi-channel EMG stream with a device sample counter.

    ``read_available()`` returns ``(first_sample_index, samples)`` where
    ``samples`` has shape ``(n, len(channels))`` in mV; sample ``i`` was taken
    at device time ``i / rate_hz``. The runner maps the counter onto the loop
    clock; packet arrival times are never used.
    """

    def __init__(self, *, channels: list[str], rate_hz: float):
        if rate_hz <= 0 or not math.isfinite(rate_hz):
            raise ValueError(f"EMG rate_hz must be > 0, got {rate_hz}")
        if not channels:
            raise ValueError("an EMG source needs at least one channel")
        self.channels = list(channels)
        self.rate_hz = float(rate_hz)
        self._started = False

    def start(self) -> EMGSource:
        if not self._started:
            self._start_internal()
            self._started = True
        return self

    def stop(self) -> None:
        if self._started:
            try:
                self._stop_internal()
            finally:
                self._started = False

    def __enter__(self) -> EMGSource:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def read_available(self) -> tuple[int, np.ndarray]:
        if not self._started:
            raise RigNotOpenError(f"{type(self).__name__} is not started")
        first, data = self._read_internal()
        data = np.asarray(data, dtype=float).reshape(-1, len(self.channels))
        return first, data

    @abstractmethod
    def _start_internal(self) -> None: ...

    @abstractmethod
    def _read_internal(self) -> tuple[int, np.ndarray]: ...

    def _stop_internal(self) -> None:
        """Release the connection (default: nothing to release)."""
        return None



