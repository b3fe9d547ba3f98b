"""The bench test an operator runs before a participant arrives (``studyrunner rig-check``).

Against a serial rig (or the firmware-in-the-loop target): firmware and protocol
version, live encoder angle, load cells, both pressures at rest, a short low-pressure
pulse on each side with the measured pressure response, the firmware's watchdog vent
(the host stops commanding and only polls; both sides must read vented within 100 ms of
the last command plus the regulators' lag, judged on the firmware's ``device_time_us``),
and the link's frame error counts. Every check is a :class:`CheckResult`; nothing prints.
"""
from __future__ import annotations

__all__ = ["CheckResult", "CheckSettings", "run_rig_check", "open_check_rig"]

import math
import time
from dataclasses import dataclass
from typing import Any

from data_schema.protocol import RigCalibration
from data_schema.rig import RigFlag, RigSample
from hardware.base import make_rig
from hardware.errors import HardwareError

FIL_PORTS = {"fil": True, "fil-nowatchdog": False}
"""``--port`` values that start the firmware-in-the-loop target (value: watchdog compiled in)."""


@dataclass(frozen=True)
class CheckResult:
    name: str
    ok: bool
    detail: str

    def line(self) -> str:
        return f"{'ok  ' if self.ok else 'FAIL'}  {self.name}: {self.detail}"


@dataclass(frozen=True)
class CheckSettings:
    """Pulse and timing of the checks (defaults: the paper's rig, 100 Hz polling)."""

    pulse_kpa: float = 20.0
    pulse_s: float = 0.5
    pulse_tolerance: float = 0.25
    """A pulse passes when its last 0.1 s read within this fraction of ``pulse_kpa``."""
    rest_max_kpa: float = 3.0
    """A vented side reads below this."""
    watchdog_s: float = 0.100
    regulator_lag_s: float = 0.100
    poll_s: float = 0.01
    watchdog_poll_s: float = 0.002


def open_check_rig(port: str, *, baud_rate: int = 115200, calibration: RigCalibration | None = None,
                   hardware_max_pressure_kpa: float = 200.0) -> Any:
    """The rig behind ``port``: a pyserial URL, or ``fil`` / ``fil-nowatchdog`` (firmware in the loop)."""
    common: dict[str, Any] = {"calibration": calibration, "hardware_max_pressure_kpa": hardware_max_pressure_kpa}
    if port in FIL_PORTS:
        return make_rig("fil", participant_id="RIGCHECK", watchdog=FIL_PORTS[port], **common)
    return make_rig("serial", port_url=port, baud_rate=baud_rate, **common)


def _paced(rig, seconds: float, period_s: float, u_kpa: float | None) -> list[RigSample]:
    """Read (and command ``u_kpa`` unless None) every ``period_s`` for ``seconds``."""
    out: list[RigSample] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out.append(rig.read())
        if u_kpa is not None:
            rig.command(u_kpa)
        time.sleep(period_s)
    return out


def _sensor_checks(rig, cfg: CheckSettings) -> list[CheckResult]:
    samples = _paced(rig, 0.2, cfg.poll_s, 0.0)
    last, raw = samples[-1], rig.last_raw
    encoder_ok = not any(s.flags & RigFlag.ENCODER_FAULT for s in samples) and math.isfinite(last.theta_deg)
    loadcell_ok = not any(s.flags & RigFlag.LOADCELL_FAULT for s in samples)
    rest_ok = max(last.p_flex_kpa, last.p_ext_kpa) < cfg.rest_max_kpa
    return [
        CheckResult("encoder", encoder_ok, f"{last.theta_deg:+.2f} deg (word 0x{raw.encoder_word:04x}, "
                                           f"check bits {'ok' if raw.encoder_ok else 'bad'})"),
        CheckResult("load cells", loadcell_ok, f"{raw.loadcell_1} / {raw.loadcell_2} counts, "
                                               f"torque {last.torque_nm:+.3f} Nm"),
        CheckResult("pressures at rest", rest_ok, f"flexor {last.p_flex_kpa:.1f} kPa, extensor {last.p_ext_kpa:.1f} kPa "
                                                  f"(vented reads below {cfg.rest_max_kpa:g})"),
    ]


def _pulse_check(rig, cfg: CheckSettings, sign: float) -> CheckResult:
    name = "flexor pulse" if sign > 0 else "extensor pulse"
    samples = _paced(rig, cfg.pulse_s, cfg.poll_s, sign * cfg.pulse_kpa)
    rig.vent()
    _paced(rig, 0.3, cfg.poll_s, None)  # let it vent before the next check
    own = [(s.t, s.p_flex_kpa if sign > 0 else s.p_ext_kpa) for s in samples]
    other = max((s.p_ext_kpa if sign > 0 else s.p_flex_kpa) for s in samples)
    t0 = own[0][0]
    tail = [p for t, p in own if t >= own[-1][0] - 0.1]
    held = sum(tail) / len(tail)
    rise = next((t - t0 for t, p in own if p >= 0.63 * cfg.pulse_kpa), math.nan)
    ok = abs(held - cfg.pulse_kpa) <= cfg.pulse_tolerance * cfg.pulse_kpa and other < cfg.rest_max_kpa
    return CheckResult(name, ok, f"{cfg.pulse_kpa:g} kPa for {cfg.pulse_s:g} s: held {held:.1f} kPa, "
                                 f"63 % after {rise * 1e3:.0f} ms, other side max {other:.1f} kPa")


def _watchdog_check(rig, cfg: CheckSettings) -> CheckResult:
    """Command, then only poll: the firmware must vent by itself (judged on its device time)."""
    _paced(rig, 0.2, cfg.poll_s, cfg.pulse_kpa)
    t_last = rig.read().t  # the last COMMAND goes out after this sample
    rig.command(cfg.pulse_kpa)
    limit_s = cfg.watchdog_s + cfg.regulator_lag_s
    t_cmd_zero = t_vented = None
    with rig.watchdog_expected():  # in a session a watchdog vent while commanding is a rig fault
        while True:
            sample = rig.read()
            raw = rig.last_raw
            if t_cmd_zero is None and raw.cmd_flex_dkpa == raw.cmd_ext_dkpa == 0 and sample.flags & RigFlag.WATCHDOG:
                t_cmd_zero = sample.t
            if t_cmd_zero is not None and max(sample.p_flex_kpa, sample.p_ext_kpa) < cfg.rest_max_kpa:
                t_vented = sample.t
            if t_vented is not None or sample.t - t_last > 4 * limit_s:
                break
            time.sleep(cfg.watchdog_poll_s)
    rig.vent()
    if t_cmd_zero is None:
        return CheckResult("watchdog vent", False, f"the rig did not vent within {4 * limit_s * 1e3:.0f} ms "
                                                   "of the host going silent (watchdog off or broken)")
    cut_ms, vent_ms = (t_cmd_zero - t_last) * 1e3, (t_vented - t_last) * 1e3 if t_vented else math.inf
    ok = cut_ms <= (cfg.watchdog_s + 2 * cfg.watchdog_poll_s) * 1e3 and vent_ms <= limit_s * 1e3
    return CheckResult("watchdog vent", ok, f"set points cut {cut_ms:.1f} ms and both sides below "
                                            f"{cfg.rest_max_kpa:g} kPa {vent_ms:.1f} ms after the last command "
                                            f"(allowed {cfg.watchdog_s * 1e3:.0f} ms + {cfg.regulator_lag_s * 1e3:.0f} ms lag)")


def run_rig_check(rig, settings: CheckSettings | None = None) -> list[CheckResult]:
    """Open ``rig`` (a serial or firmware-in-the-loop rig), run every check, vent and close it."""
    cfg = settings or CheckSettings()
    results: list[CheckResult] = []
    try:
        rig.open()
    except HardwareError as error:
        return [CheckResult("link", False, str(error))]
    try:
        hello = rig.hello
        results.append(CheckResult("firmware", bool(hello.configured),
                                   f"firmware {hello.firmware_version}, protocol {hello.protocol_version}, "
                                   f"watchdog {hello.watchdog_ms} ms, limit {hello.max_dkpa / 10:g} kPa"))
        rig.link_stats()
        results += _sensor_checks(rig, cfg)
        results += [_pulse_check(rig, cfg, +1.0), _pulse_check(rig, cfg, -1.0), _watchdog_check(rig, cfg)]
        stats = rig.link_stats()
        errors = stats["frame_errors"] + stats["fw_frame_errors"]
        results.append(CheckResult("frame errors", errors == 0,
                                   f"host {stats['frame_errors']}, firmware {stats['fw_frame_errors']}, "
                                   f"lost commands {stats['commands_lost']}, over {stats['frames_received']} frames"))
    except HardwareError as error:
        results.append(CheckResult("link", False, f"{type(error).__name__}: {error}"))
    finally:
        rig.close()
    return results
