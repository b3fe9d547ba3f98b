"""Firmware-in-the-loop: the serial driver, the firmware's C core on a pty, the simulated wrist.

``runner -> SerialRig -> pty -> fw_host (the firmware core compiled for the host)
-> plant thread -> SimulatedRig physics`` (PROTOCOL.md "Firmware-in-the-loop link").
:class:`FirmwareInLoopRig` builds ``hardware/firmware/build/host/fw_host`` with
``make`` when it is missing or outdated, starts it, reads its ``PTY <path>``
line and opens the serial driver on that pty. A plant thread answers the
firmware's sensor reads (``S <t_us>``) by stepping a
:class:`~hardware.sim.rig.SimulatedRig` to that device time and encoding its
angle, torque and pressures as the real sensors deliver them (AMT22 word with
check bits, load-cell counts, ADC counts) with the same calibration constants the
driver converts with; the firmware's DAC writes (``D <t_us> <flex> <ext>``)
become the simulated regulators' set points. The simulated rig's own watchdog
is off: the firmware's is the one under test.

The firmware's ``device_time_us`` is ``CLOCK_MONOTONIC`` since it started, so
the simulated physics runs on the wall clock. A microcontroller has its own core; on
the host its stand-ins (the fw_host process and the plant thread) share the
computer's: when the thread that opens the rig runs with real-time scheduling (the
session's loop, ``studyrunner.realtime``), both get ``SCHED_FIFO`` one priority
below it (:func:`_scheduling_below`), so other work on a loaded machine cannot
delay the firmware's replies past the driver's read timeout. ``cue()`` goes straight to the
simulated participant, and ``make_emg("simulated", rig=fil_rig.sim)`` gives the
same person's EMG.
"""
from __future__ import annotations

__all__ = ["FirmwareInLoopRig", "PlantEncoder", "encoder_word", "firmware_binary", "FIRMWARE_DIR"]

import contextlib
import fcntl
import os
import select
import shutil
import subprocess
import threading
from pathlib import Path
from typing import Any

from data_schema.protocol import RigCalibration
from data_schema.rig import ParticipantTask, RigSample

from ..errors import RigFaultError
from ..sim.rig import SimulatedRig
from .driver import SerialRig
from .errors import FirmwareBuildError

FIRMWARE_DIR = Path(__file__).resolve().parents[1] / "firmware"
_START_TIMEOUT_S = 5.0
_STOP_TIMEOUT_S = 2.0
_DAC_FULL_SCALE = (4095, 2000)  # counts, 0.1 kPa (PROTOCOL.md HELLO_REPLY; replaced by the rig's reply)


def _scheduling_below() -> int | None:
    """The ``SCHED_FIFO`` priority for the firmware's stand-ins: one below the calling thread's
    when it runs ``SCHED_FIFO`` (the loop's thread with real-time granted), else None."""
    try:
        if os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0) != os.SCHED_FIFO:
            return None
        return max(1, os.sched_getparam(0).sched_priority - 1)
    except (AttributeError, OSError):
        return None


def _set_fifo(pid: int, priority: int | None) -> None:
    """``SCHED_FIFO`` at ``priority`` for ``pid`` (a process or a thread's native id); nothing when
    None or refused."""
    if priority is not None:
        with contextlib.suppress(AttributeError, OSError):
            os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(priority))


def run_make(*args: str, timeout_s: float = 300.0) -> subprocess.CompletedProcess:
    """``make ARGS`` with an exclusive lock on the firmware folder, so two processes (two test
    workers, two rehearsals) never build the same targets at once; output captured as text."""
    FIRMWARE_DIR.joinpath("build").mkdir(exist_ok=True)
    with open(FIRMWARE_DIR / "build" / ".make.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        return subprocess.run(["make", *args], capture_output=True, text=True, timeout=timeout_s, check=False)


def firmware_binary(*, watchdog: bool = True) -> Path:
    """``build/host/fw_host`` (or ``fw_host_nowd``), built with ``make`` when missing or outdated."""
    target, name = ("host", "fw_host") if watchdog else ("host-nowatchdog", "fw_host_nowd")
    missing = [tool for tool in ("make", "gcc") if shutil.which(tool) is None]
    if missing:
        raise FirmwareBuildError(f"firmware-in-the-loop needs {' and '.join(missing)} on PATH to build "
                                 f"{FIRMWARE_DIR / 'build/host' / name} (Debian: apt-get install gcc make)")
    try:
        done = run_make("-s", "-C", str(FIRMWARE_DIR), target)
    except (OSError, subprocess.SubprocessError) as error:
        raise FirmwareBuildError(f"make {target} in {FIRMWARE_DIR} failed: {error}") from error
    binary = FIRMWARE_DIR / "build" / "host" / name
    if done.returncode != 0 or not binary.is_file():
        tail = (done.stderr or done.stdout).strip().splitlines()[-3:]
        raise FirmwareBuildError(f"make {target} in {FIRMWARE_DIR} failed (exit {done.returncode}): "
                                 + " | ".join(tail))
    return binary


def encoder_word(counts: int) -> int:
    """The AMT22's 16-bit reply for position ``counts`` (14 bits) with its two check bits.

    Bit 15 is odd parity over bits 13, 11, ..., 1 and bit 14 odd parity over bits
    12, 10, ..., 0 (AMT22 datasheet, checkbit formula).
    """
    counts &= 0x3FFF
    odd = bin(counts & 0x2AAA).count("1") & 1
    even = bin(counts & 0x1555).count("1") & 1
    return counts | ((even ^ 1) << 14) | ((odd ^ 1) << 15)


class PlantEncoder:
    """Units to raw sensor values: the inverse of the driver's conversion (PROTOCOL.md)."""

    def __init__(self, calibration: RigCalibration):
        self.cal = calibration

    def line(self, sample: RigSample) -> str:
        """``<encoder_word> <loadcell_1> <loadcell_2> <p_flex_adc> <p_ext_adc>`` for one sample."""
        cal = self.cal
        counts = round(cal.encoder_sign * sample.theta_deg * 16384.0 / 360.0) + cal.encoder_zero_counts
        lc1, lc2 = cal.loadcell_offset_counts_1, cal.loadcell_offset_counts_2
        torque = sample.torque_nm
        if torque >= 0.0:
            lc1 += round(torque / (cal.lever_arm_m * cal.loadcell_n_per_count_1))
        else:
            lc2 += round(-torque / (cal.lever_arm_m * cal.loadcell_n_per_count_2))
        adc_f = round(sample.p_flex_kpa / cal.adc_kpa_per_count_flex) + cal.adc_offset_counts_flex
        adc_e = round(sample.p_ext_kpa / cal.adc_kpa_per_count_ext) + cal.adc_offset_counts_ext
        lc1, lc2 = (min(max(v, -(2**31)), 2**31 - 1) for v in (lc1, lc2))
        adc_f, adc_e = (min(max(v, 0), 1023) for v in (adc_f, adc_e))
        return f"{encoder_word(counts % 16384)} {lc1} {lc2} {adc_f} {adc_e}\n"


class _FirmwareDrivenSim(SimulatedRig):
    """The simulated rig as the plant behind the firmware: own watchdog off, one lock for two threads.

    The plant thread steps and commands it; the runner's thread cues the person and
    reads the EMG through it. Every entry point that touches the physics holds ``lock``.
    """

    def __init__(self, **kwargs: Any):
        super().__init__(**kwargs)
        self.lock = threading.RLock()

    def _command_internal(self, p_flex_kpa: float, p_ext_kpa: float) -> None:
        super()._command_internal(p_flex_kpa, p_ext_kpa)
        self._armed = False  # the C firmware runs the 100 ms watchdog, not the simulation
        self._process_events()

    def cue(self, target_deg: float | None, task: ParticipantTask) -> None:
        with self.lock:
            super().cue(target_deg, task)

    def _emg_start(self, source) -> float:
        with self.lock:
            return super()._emg_start(source)

    def _emg_release(self, source) -> None:
        with self.lock:
            super()._emg_release(source)

    def _emg_horizon_s(self) -> float:
        with self.lock:
            return super()._emg_horizon_s()

    def _activation_history(self) -> tuple[list[float], list[float], list[float]]:
        with self.lock:
            return tuple(list(h) for h in super()._activation_history())

    def _emg_consumed(self, source) -> None:
        with self.lock:
            super()._emg_consumed(source)


class FirmwareInLoopRig(SerialRig):
    """The ``serial`` driver against the firmware's core on a pty, with a simulated participant.

    ``participant_id``, ``seed``, ``actuator``, ``springs``, ``emg_channels``,
    ``emg_rate_hz`` and further keyword options go to the simulated rig;
    ``watchdog=False`` runs the ``fw_host_nowd`` build (no 100 ms watchdog).
    """

    def __init__(self, *, participant_id: str = "SIM01", seed: int = 0, actuator: str = "small_pouch",
                 springs: bool = False, hardware_max_pressure_kpa: float = 200.0,
                 calibration: RigCalibration | dict[str, Any] | None = None, loop_rate_hz: float = 100.0,
                 read_timeout_s: float = 0.1, watchdog: bool = True, **sim_options: Any):
        super().__init__(port_url="(pty of fw_host, known at open)", calibration=calibration,
                         loop_rate_hz=loop_rate_hz, hardware_max_pressure_kpa=hardware_max_pressure_kpa,
                         read_timeout_s=read_timeout_s)
        self.watchdog = bool(watchdog)
        self._device_s = 0.0
        self.sim = _FirmwareDrivenSim(participant_id=participant_id, seed=seed, actuator=actuator, springs=springs,
                                      hardware_max_pressure_kpa=_DAC_FULL_SCALE[1] / 10.0,
                                      time_source=self._device_clock, **sim_options)
        self._encoder = PlantEncoder(self.calibration)
        self._proc: subprocess.Popen | None = None
        self._thread: threading.Thread | None = None
        self._plant_error: BaseException | None = None
        self.plant_dac_writes: list[tuple[int, int, int]] = []
        """Every ``(device_time_us, flex_counts, ext_counts)`` the firmware wrote to its DACs."""

    def _device_clock(self) -> float:
        return self._device_s

    # lifecycle -------------------------------------------------------------
    def _open_internal(self) -> None:
        binary = firmware_binary(watchdog=self.watchdog)
        self._plant_error = None
        self._device_s = 0.0
        self.plant_dac_writes = []
        self.sim.open()
        priority = _scheduling_below()
        try:
            # own session: a terminal's Ctrl-C reaches the runner, which vents and closes the
            # link; the firmware exits by itself when its stdin (the plant) closes, parent killed or not
            self._proc = subprocess.Popen([str(binary)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0,
                                          start_new_session=True)
            _set_fifo(self._proc.pid, priority)
            self.port_url = self._read_pty_line()
            self._thread = threading.Thread(target=self._serve, name="fil-plant", daemon=True)
            self._thread.start()
            _set_fifo(self._thread.native_id, priority)
            super()._open_internal()
        except BaseException:
            self._stop_firmware()
            raise
        self._dac = (self.hello.dac_full_scale_counts, self.hello.dac_full_scale_dkpa)

    def _read_pty_line(self) -> str:
        out = self._proc.stdout
        ready, _, _ = select.select([out], [], [], _START_TIMEOUT_S)
        line = out.readline().decode("ascii", "replace").strip() if ready else ""
        if not line.startswith("PTY "):
            raise RigFaultError(f"fw_host did not announce its pty within {_START_TIMEOUT_S:g} s (got {line!r})")
        return line[4:]

    def _close_internal(self) -> None:
        try:
            super()._close_internal()
        finally:
            self._stop_firmware()

    def _stop_firmware(self) -> None:
        """End of stdin tells fw_host to vent and exit; terminate, then kill, if it does not; reap it."""
        proc, self._proc = self._proc, None
        if proc is not None:
            with contextlib.suppress(OSError):  # the firmware already went away: its pipe is broken
                proc.stdin.close()
            try:
                proc.wait(_STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.terminate()
                try:
                    proc.wait(_STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        if self._thread is not None:  # it reads the firmware's last lines (its exit vent) up to EOF
            self._thread.join(_STOP_TIMEOUT_S)
            self._thread = None
        if proc is not None:
            proc.stdout.close()
        self.sim.close()

    # the plant thread ----------------------------------------------------------
    _dac = _DAC_FULL_SCALE

    def _serve(self) -> None:
        proc = self._proc
        stdin, stdout, sim = proc.stdin, proc.stdout, self.sim
        try:
            for raw in stdout:
                parts = raw.split()
                if not parts:
                    continue
                kind, t_us = parts[0], int(parts[1])
                with sim.lock:
                    self._device_s = max(self._device_s, t_us * 1e-6)
                    if kind == b"S":
                        reply = self._encoder.line(sim.read())
                    elif kind == b"D":
                        self._apply_dac(t_us, int(parts[2]), int(parts[3]))
                        continue
                    else:
                        continue
                stdin.write(reply.encode("ascii"))
        except (OSError, ValueError, IndexError) as error:  # closed pipes at shutdown, or a line we cannot parse
            if self._proc is not None:
                self._plant_error = error
        except BaseException as error:  # anything else from the physics: the driver reports it
            self._plant_error = error

    def _apply_dac(self, t_us: int, flex_counts: int, ext_counts: int) -> None:
        self.plant_dac_writes.append((t_us, flex_counts, ext_counts))
        counts, dkpa = self._dac
        p_flex, p_ext = (c * dkpa / counts / 10.0 for c in (flex_counts, ext_counts))
        if p_flex > 0.0 and p_ext > 0.0:
            raise RigFaultError(f"firmware wrote both DACs non-zero ({flex_counts}, {ext_counts}) at {t_us} us")
        if p_flex == 0.0 and p_ext == 0.0:
            self.sim.vent()
        else:
            self.sim.command(p_flex - p_ext)

    # the loop's calls ----------------------------------------------------------
    def _read_internal(self, timeout_s: float) -> RigSample | None:
        if self._plant_error is not None:
            raise RigFaultError(f"firmware-in-the-loop plant failed: {self._plant_error!r}") from self._plant_error
        return super()._read_internal(timeout_s)

    def cue(self, target_deg: float | None, task: ParticipantTask) -> None:
        """What the screen shows goes straight to the simulated participant."""
        self.sim.cue(target_deg, task)

    @property
    def plant_setpoints_kpa(self) -> tuple[float, float]:
        """The set points the simulated regulators hold now (what the firmware's DACs say)."""
        with self.sim.lock:
            state = self.sim.state
        return state["p_flex_setpoint_kpa"], state["p_ext_setpoint_kpa"]

    def dac_setpoints_kpa(self) -> tuple[float, float]:
        """The set points the firmware last wrote to its DACs, kPa (0 before any write).

        On an open rig a POLL round trip first makes sure the firmware has acted on every
        frame sent before and the plant has received the DAC writes that followed.
        """
        if self.is_open:
            self.read()
        if not self.plant_dac_writes:
            return 0.0, 0.0
        _, flex, ext = self.plant_dac_writes[-1]
        counts, dkpa = self._dac
        return flex * dkpa / counts / 10.0, ext * dkpa / counts / 10.0

    @property
    def firmware_pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def __repr__(self) -> str:
        return f"FirmwareInLoopRig(port={self.port_url!r}, watchdog={self.watchdog}, open={self.is_open})"

