"""The ``serial`` rig backend: the host side of ``hardware/firmware/PROTOCOL.md``.

Host-paced exchange (PROTOCOL.md "Who paces the loop"): ``read()`` sends
``POLL`` and waits for the ``SAMPLE`` that echoes its sequence number;
``command()`` sends ``COMMAND``; ``vent()`` sends ``VENT``. ``open()`` does the
``HELLO`` handshake (protocol version check, per-session pressure limits).
Raw counts become degrees, Nm and kPa with the protocol's ``rig.calibration``
constants (:class:`data_schema.protocol.RigCalibration`), the signed input of
Section III-A becomes two set points in 0.1 kPa of which at most one is
non-zero, and every frame that fails its checks is dropped and counted.
``link_stats()`` returns the counters since its previous call (the runner
records them in ``trial.json`` as ``rig_link``).

The port is opened with ``serial.serial_for_url``, so a device path
(``/dev/ttyACM0``), a pty path, ``loop://`` or ``socket://host:port`` all work.
"""
from __future__ import annotations

__all__ = ["SerialRig", "LINK_COUNTERS", "flags_from_firmware"]

import contextlib
import math
import time
from collections import deque
from collections.abc import Iterator
from typing import Any

import serial
from pydantic import ValidationError

from data_schema.protocol import FIRMWARE_WATCHDOG_MS, RigCalibration, serial_loop_too_slow
from data_schema.rig import RigFlag, RigSample

from ..base import Rig
from ..errors import RigCommandError, RigConfigError, RigFaultError, RigTimeoutError
from .codec import StreamDecoder, encode_frame
from .errors import ProtocolVersionError, RigLinkError
from .messages import (
    PROTOCOL_VERSION,
    Command,
    FwFlag,
    Hello,
    HelloReply,
    Message,
    Poll,
    Sample,
    Vent,
)

LINK_COUNTERS = (
    "frames_sent", "frames_received", "frame_errors", "crc_errors", "cobs_errors", "overlong_frames",
    "malformed_frames", "stale_samples", "repolls", "missed_samples", "commands_lost",
    "fw_frame_errors", "fw_refused_commands",
)
"""Keys of ``link_stats()``: host-side counts, then the firmware's own (deltas of its counters)."""
_DECODER_KEYS = {"crc": "crc_errors", "cobs": "cobs_errors", "overlong": "overlong_frames",
                 "type": "malformed_frames", "length": "malformed_frames"}
_U16 = 0xFFFF
_HELLO_RETRY_S = 0.25
_FRAME_START = b"\x00"
"""Sent before every frame (PROTOCOL.md "Framing": an empty run is no error): a frame cut short by a
write timeout or a Ctrl-C ends at it, one frame error, instead of swallowing the next frame (a VENT)."""
_FLAG_MAP = (
    (FwFlag.VENTED, RigFlag.VENTED),
    (FwFlag.WATCHDOG, RigFlag.WATCHDOG),
    (FwFlag.ENCODER_ERROR, RigFlag.ENCODER_FAULT),
    (FwFlag.OVER_LIMIT, RigFlag.COMMAND_CLAMPED),
    (FwFlag.LOADCELL_ERROR, RigFlag.LOADCELL_FAULT),
    (FwFlag.DAC_ERROR, RigFlag.PRESSURE_FAULT),
)


def flags_from_firmware(fw_flags: int, encoder_ok: int) -> int:
    """``RigFlag`` bits of a SAMPLE's ``flags``; ``BOTH_SIDES`` raises (the host never sends it)."""
    if fw_flags & FwFlag.BOTH_SIDES:
        raise RigFaultError("rig firmware vented on a command with both sides non-zero, which this host never sends")
    out = 0
    for fw_bit, rig_bit in _FLAG_MAP:
        if fw_flags & fw_bit:
            out |= rig_bit
    if not encoder_ok:
        out |= RigFlag.ENCODER_FAULT
    return int(out)


class SerialRig(Rig):
    """The rig behind a serial link speaking PROTOCOL.md version 1 (see the module docstring)."""

    def __init__(self, *, port_url: str = "/dev/ttyACM0", baud_rate: int = 115200,
                 calibration: RigCalibration | dict[str, Any] | None = None, loop_rate_hz: float = 100.0,
                 hardware_max_pressure_kpa: float = 200.0, read_timeout_s: float = 0.1,
                 open_timeout_s: float = 3.0, poll_retry_s: float = 0.01):
        try:
            super().__init__(hardware_max_pressure_kpa=hardware_max_pressure_kpa, read_timeout_s=read_timeout_s)
            self.calibration = (calibration if isinstance(calibration, RigCalibration)
                                else RigCalibration.model_validate(calibration or {}))
        except (ValueError, ValidationError) as error:
            raise RigConfigError(f"serial rig: {error}") from None
        for name, value in (("loop_rate_hz", loop_rate_hz), ("open_timeout_s", open_timeout_s),
                            ("poll_retry_s", poll_retry_s), ("read_timeout_s", read_timeout_s)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise RigConfigError(f"serial rig: {name} must be a number > 0, got {value!r}")
        self.port_url = str(port_url)
        self.baud_rate = int(baud_rate)
        self.loop_rate_hz = float(loop_rate_hz)
        self.open_timeout_s = float(open_timeout_s)
        self.poll_retry_s = float(poll_retry_s)
        self.hello: HelloReply | None = None
        """The firmware's HELLO_REPLY of the last ``open()``."""
        self.last_raw: Sample | None = None
        """The last SAMPLE as received (raw counts, device time, applied set points, flags)."""
        self._ser: Any = None
        self._watchdog_expected = False
        self._reset_link()

    def _reset_link(self) -> None:
        self._decoder = StreamDecoder(accept=frozenset((HelloReply.TYPE, Sample.TYPE)))
        self._inbox: deque[Message] = deque()
        self._seq = 0
        self._last_cmd_seq: int | None = None
        self._sent_dkpa = (0, 0)
        self._lost_seen: int | None = None
        self._counts = dict.fromkeys(LINK_COUNTERS, 0)
        self._reported = dict.fromkeys(LINK_COUNTERS, 0)
        self._fw_prev: tuple[int, int] | None = None
        self._dev_prev_us: int | None = None
        self._dev_wraps = 0
        self._dev_first_us: int | None = None
        self._n_samples = 0

    # transport -------------------------------------------------------------
    def _open_port(self) -> Any:
        """The pyserial port object (tests wrap it to corrupt or silence the link)."""
        return serial.serial_for_url(self.port_url, baudrate=self.baud_rate, timeout=0.001, write_timeout=0.5)

    def _send(self, message: Message) -> None:
        try:
            self._ser.write(_FRAME_START + encode_frame(message))
        except (serial.SerialException, OSError) as error:
            raise RigLinkError(f"writing to the rig on {self.port_url} failed: {error}") from error
        self._counts["frames_sent"] += 1

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & _U16
        return self._seq

    def _receive(self, deadline: float) -> Message | None:
        """The next valid message, or None at ``deadline`` (monotonic s) or when a bad frame arrives."""
        while not self._inbox:
            errors = self._decoder.error_count
            try:
                chunk = self._ser.read(self._ser.in_waiting or 1)
            except (serial.SerialException, OSError) as error:
                raise RigLinkError(f"reading from the rig on {self.port_url} failed: {error}") from error
            if chunk:
                self._inbox.extend(self._decoder.feed(chunk))
                if self._decoder.error_count != errors:
                    self._sync_decoder_counts()
                    if not self._inbox:
                        return None
            if not self._inbox and time.monotonic() >= deadline:
                return None
        self._counts["frames_received"] += 1
        return self._inbox.popleft()

    def _sync_decoder_counts(self) -> None:
        counts = self._counts
        for key in set(_DECODER_KEYS.values()):
            counts[key] = 0
        for kind, n in self._decoder.errors.items():
            counts[_DECODER_KEYS[kind]] += n
        counts["frame_errors"] = self._decoder.error_count

    # lifecycle -------------------------------------------------------------
    def _open_internal(self) -> None:
        self._reset_link()
        try:
            self._ser = self._open_port()
            self._ser.reset_input_buffer()
        except (serial.SerialException, OSError, ValueError) as error:
            raise RigLinkError(f"cannot open the rig's serial port {self.port_url}: {error}") from error
        try:
            self.hello = self._handshake()
        except BaseException:
            self._close_internal()
            raise

    def _handshake(self) -> HelloReply:
        """HELLO until HELLO_REPLY (an Arduino reboots when its port opens); checks versions and limits."""
        limit_dkpa = min(round(10.0 * self.hardware_max_pressure_kpa), _U16)
        hello = Hello(PROTOCOL_VERSION, min(round(self.loop_rate_hz), _U16), limit_dkpa, limit_dkpa)
        end = time.monotonic() + self.open_timeout_s
        while time.monotonic() < end:
            self._send(hello)
            retry = min(end, time.monotonic() + _HELLO_RETRY_S)
            while (message := self._receive(retry)) is not None or time.monotonic() < retry:
                if isinstance(message, HelloReply):
                    return self._accept_hello(message, limit_dkpa)
        raise RigTimeoutError(f"no HELLO_REPLY from the rig on {self.port_url} within {self.open_timeout_s:g} s "
                              f"(is the firmware flashed and the baud rate {self.baud_rate}?)")

    def _accept_hello(self, reply: HelloReply, limit_dkpa: int) -> HelloReply:
        if reply.protocol_version != PROTOCOL_VERSION:
            raise ProtocolVersionError(
                f"rig firmware {reply.firmware_version} speaks protocol version {reply.protocol_version}, "
                f"this host speaks version {PROTOCOL_VERSION}: flash the firmware of this checkout "
                f"(hardware/firmware, README) or use a host that speaks version {reply.protocol_version}")
        if not reply.configured:
            raise RigFaultError(f"rig firmware {reply.firmware_version} did not accept the HELLO")
        too_slow = serial_loop_too_slow(self.loop_rate_hz, reply.watchdog_ms) if reply.watchdog_ms else None
        if too_slow:
            raise RigConfigError(f"rig firmware {reply.firmware_version}: {too_slow} (rig.loop_rate_hz)")
        if reply.max_dkpa < limit_dkpa:  # the firmware lowered the limit: clamp on the host alike
            self.hardware_max_pressure_kpa = reply.max_dkpa / 10.0
        return reply

    def _close_internal(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            # closing a port that already failed: nothing is left to release
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()

    # the loop's calls ------------------------------------------------------
    def _read_internal(self, timeout_s: float) -> RigSample | None:
        """POLL, and the SAMPLE echoing it; re-POLL after a bad frame or ``poll_retry_s`` of silence."""
        now = time.monotonic()
        deadline = now + timeout_s
        polls: set[int] = set()
        while now < deadline:
            seq = self._next_seq()
            self._send(Poll(seq))
            polls.add(seq)
            retry = min(deadline, now + self.poll_retry_s)
            while (message := self._receive(retry)) is not None:
                if isinstance(message, Sample) and message.seq in polls:
                    return self._convert(message)
                self._counts["stale_samples"] += 1
            now = time.monotonic()
            if now < deadline:
                self._counts["repolls"] += 1
        self._counts["missed_samples"] += 1
        return None

    def _command_internal(self, p_flex_kpa: float, p_ext_kpa: float) -> None:
        flex, ext = (min(max(round(10.0 * p), 0), _U16) for p in (p_flex_kpa, p_ext_kpa))
        if flex and ext:
            self._vent_internal()
            raise RigCommandError(f"refused to send both set points non-zero ({p_flex_kpa}, {p_ext_kpa} kPa); vented")
        seq = self._next_seq()
        self._send(Command(seq, flex, ext))
        self._last_cmd_seq = seq
        self._sent_dkpa = (flex, ext)

    def _vent_internal(self) -> None:
        seq = self._next_seq()
        self._sent_dkpa = (0, 0)
        self._send(Vent(seq))
        self._last_cmd_seq = seq

    # samples -----------------------------------------------------------------
    def _convert(self, raw: Sample) -> RigSample:
        """Raw counts to units (PROTOCOL.md "Unit conversion on the host")."""
        self.last_raw = raw
        self._firmware_counters(raw)
        self._check_firmware_state(raw)
        flags = flags_from_firmware(raw.flags, raw.encoder_ok)
        if self.last_command_clamped:
            flags |= RigFlag.COMMAND_CLAMPED
        cal = self.calibration
        bits = self.hello.encoder_bits if self.hello else 14
        span = 1 << bits
        if raw.encoder_ok:
            counts = cal.encoder_sign * ((raw.encoder_word & (span - 1)) - cal.encoder_zero_counts)
            theta = 360.0 * (((counts + span // 2 - 1) % span) - span // 2 + 1) / span  # (-180, 180]
        else:
            theta = math.nan
        torque = cal.lever_arm_m * (cal.loadcell_n_per_count_1 * (raw.loadcell_1 - cal.loadcell_offset_counts_1)
                                    - cal.loadcell_n_per_count_2 * (raw.loadcell_2 - cal.loadcell_offset_counts_2))
        p_flex = cal.adc_kpa_per_count_flex * (raw.p_flex_adc - cal.adc_offset_counts_flex)
        p_ext = cal.adc_kpa_per_count_ext * (raw.p_ext_adc - cal.adc_offset_counts_ext)
        self._n_samples += 1
        return RigSample(self.device_time_s(raw), self._n_samples, theta, torque, p_flex, p_ext, flags)

    def _check_firmware_state(self, raw: Sample) -> None:
        """Faults only the flags' history shows (PROTOCOL.md "flags bits"): a firmware that restarted or
        lost its HELLO (UNCONFIGURED: it has vented and refuses every COMMAND), and a watchdog vent while
        this host was commanding a pressure (WATCHDOG stays set until the next COMMAND, so a vent
        between trials, after the host's own VENT or a zero command, is no fault)."""
        if raw.flags & FwFlag.UNCONFIGURED:
            cause = " after a watchdog reset" if raw.flags & FwFlag.WDT_RESET else ""
            raise RigFaultError(f"the rig's firmware restarted{cause} or lost its configuration during the "
                                "session: it has vented and refuses commands (check its power and cable)")
        if raw.flags & FwFlag.WATCHDOG and any(self._sent_dkpa) and not self._watchdog_expected:
            watchdog_ms = self.hello.watchdog_ms if self.hello else FIRMWARE_WATCHDOG_MS
            raise RigFaultError(f"the rig's firmware watchdog vented the actuators: no command reached it for "
                                f"{watchdog_ms} ms while a pressure was commanded (a stalled host or link)")

    @contextlib.contextmanager
    def watchdog_expected(self) -> Iterator[None]:
        """Within it, a watchdog vent while commanding is no fault (``studyrunner rig-check`` provokes
        one on purpose: it commands a pressure, then only polls)."""
        self._watchdog_expected = True
        try:
            yield
        finally:
            self._watchdog_expected = False

    def device_time_s(self, raw: Sample) -> float:
        """``raw.device_time_us`` unwrapped (u32 wraps after 71.6 min), seconds since the first sample.

        Call it once per sample, in arrival order (``read()`` does).
        """
        us = raw.device_time_us
        if self._dev_prev_us is not None and us < self._dev_prev_us:
            self._dev_wraps += 1
        self._dev_prev_us = us
        full = us + (self._dev_wraps << 32)
        if self._dev_first_us is None:
            self._dev_first_us = full
        return (full - self._dev_first_us) * 1e-6

    def _firmware_counters(self, raw: Sample) -> None:
        counts = self._counts
        if self._fw_prev is not None:
            counts["fw_frame_errors"] += (raw.frame_errors - self._fw_prev[0]) & _U16
            counts["fw_refused_commands"] += (raw.refused_commands - self._fw_prev[1]) & 0xFF
        self._fw_prev = (raw.frame_errors, raw.refused_commands)
        if self._last_cmd_seq is not None and raw.last_cmd_seq != self._last_cmd_seq:
            if self._lost_seen != self._last_cmd_seq:  # count each lost COMMAND/VENT once
                counts["commands_lost"] += 1
                self._lost_seen = self._last_cmd_seq

    def link_stats(self) -> dict[str, int]:
        """Counters since the previous call (``LINK_COUNTERS``); ``fw_*`` are the firmware's own."""
        now = dict(self._counts)
        delta = {k: now[k] - self._reported[k] for k in LINK_COUNTERS}
        self._reported = now
        return delta
