"""The serial driver: unit conversion, flags, handshake errors, and the firmware in the loop.

The firmware tests run the driver against ``fw_host`` (the firmware's C core compiled for
the host, PROTOCOL.md "Firmware-in-the-loop link") and judge timing by the firmware's
own ``device_time_us`` and the DAC writes it sends to the plant.
"""
from __future__ import annotations

import math
import os
import threading
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from data_schema.protocol import RigCalibration
from data_schema.rig import RigFlag, RigSample
from hardware.errors import RigConfigError, RigFaultError, RigTimeoutError
from hardware.rigserial.codec import StreamDecoder, encode_frame
from hardware.rigserial.driver import SerialRig, flags_from_firmware
from hardware.rigserial.errors import ProtocolVersionError, RigLinkError
from hardware.rigserial.fil import PlantEncoder
from hardware.rigserial.messages import Command, FwFlag, Hello, HelloReply, Poll, Sample

STEP_DEG = 360.0 / 16384


def _raw(line: str, **fields) -> Sample:
    word, lc1, lc2, adc_f, adc_e = (int(v) for v in line.split())
    base = dict(seq=1, device_time_us=0, encoder_word=word, encoder_ok=1, loadcell_1=lc1, loadcell_2=lc2,
                p_flex_adc=adc_f, p_ext_adc=adc_e, cmd_flex_dkpa=0, cmd_ext_dkpa=0, flags=0, frame_errors=0,
                last_cmd_seq=0, refused_commands=0)
    return Sample(**{**base, **fields})


calibrations = st.builds(
    RigCalibration,
    encoder_zero_counts=st.integers(0, 16383), encoder_sign=st.sampled_from([1, -1]),
    lever_arm_m=st.floats(0.05, 0.2), loadcell_n_per_count_1=st.floats(1e-4, 1e-2),
    loadcell_n_per_count_2=st.floats(1e-4, 1e-2), loadcell_offset_counts_1=st.integers(-10**6, 10**6),
    loadcell_offset_counts_2=st.integers(-10**6, 10**6), adc_kpa_per_count_flex=st.floats(0.15, 0.3),
    adc_kpa_per_count_ext=st.floats(0.15, 0.3), adc_offset_counts_flex=st.integers(0, 50),
    adc_offset_counts_ext=st.integers(0, 50),
)


@given(cal=calibrations, counts=st.integers(-8191, 8192), torque=st.floats(-20, 20),
       flex_frac=st.floats(0, 1), ext_frac=st.floats(0, 1))
def test_driver_conversion_inverts_the_plant_encoding_within_one_count(cal, counts, torque, flex_frac, ext_frac):
    theta = counts * STEP_DEG  # an angle the 14-bit encoder can read exactly
    # pressures the 10-bit ADC can represent with this offset and scale
    p_flex = flex_frac * (1022.5 - cal.adc_offset_counts_flex) * cal.adc_kpa_per_count_flex
    p_ext = ext_frac * (1022.5 - cal.adc_offset_counts_ext) * cal.adc_kpa_per_count_ext
    line = PlantEncoder(cal).line(RigSample(0.0, 0, theta, torque, p_flex, p_ext))
    sample = SerialRig(calibration=cal)._convert(_raw(line))
    assert sample.theta_deg == pytest.approx(theta, abs=1e-9)
    lc_step = cal.lever_arm_m * max(cal.loadcell_n_per_count_1, cal.loadcell_n_per_count_2)
    assert sample.torque_nm == pytest.approx(torque, abs=0.5 * lc_step + 1e-12)
    assert sample.p_flex_kpa == pytest.approx(p_flex, abs=0.5 * cal.adc_kpa_per_count_flex + 1e-12)
    assert sample.p_ext_kpa == pytest.approx(p_ext, abs=0.5 * cal.adc_kpa_per_count_ext + 1e-12)


def test_conversion_by_hand_with_the_protocol_formulas():
    cal = RigCalibration(encoder_zero_counts=16000, encoder_sign=-1, lever_arm_m=0.1, loadcell_n_per_count_1=0.002,
                         loadcell_offset_counts_1=100, adc_kpa_per_count_flex=0.2, adc_offset_counts_flex=10)
    raw = _raw("0 1100 0 110 0", encoder_word=(1 << 15) | 200)  # position 200, check bits ignored here
    sample = SerialRig(calibration=cal)._convert(raw)
    # counts - zero = 200 - 16000 = -15800 -> wrapped +584 -> * -1 -> -584 counts
    assert sample.theta_deg == pytest.approx(-584 * 360 / 16384)
    assert sample.torque_nm == pytest.approx(0.1 * 0.002 * 1000)   # 0.2 Nm, flexion
    assert sample.p_flex_kpa == pytest.approx(0.2 * 100)            # 20 kPa
    assert sample.p_ext_kpa == 0.0


@pytest.mark.parametrize(("fw", "rig"), [
    (FwFlag.VENTED, RigFlag.VENTED), (FwFlag.WATCHDOG, RigFlag.WATCHDOG),
    (FwFlag.ENCODER_ERROR, RigFlag.ENCODER_FAULT), (FwFlag.OVER_LIMIT, RigFlag.COMMAND_CLAMPED),
    (FwFlag.LOADCELL_ERROR, RigFlag.LOADCELL_FAULT), (FwFlag.BOOT, RigFlag.OK), (FwFlag.UNCONFIGURED, RigFlag.OK),
])
def test_firmware_flags_map_onto_rig_flags(fw, rig):
    assert flags_from_firmware(int(fw), 1) == int(rig)


def test_encoder_check_failure_is_an_encoder_fault_with_no_angle():
    assert flags_from_firmware(0, 0) == int(RigFlag.ENCODER_FAULT)
    sample = SerialRig()._convert(_raw("5 0 0 0 0", encoder_ok=0))
    assert math.isnan(sample.theta_deg)
    assert sample.has_fault


def test_both_sides_flag_raises_a_fault():
    with pytest.raises(RigFaultError, match="both sides"):
        flags_from_firmware(int(FwFlag.BOTH_SIDES | FwFlag.VENTED), 1)


def test_device_time_is_unwrapped_across_the_u32_wrap():
    rig = SerialRig()
    times = [rig.device_time_s(_raw("0 0 0 0 0", device_time_us=us)) for us in (2**32 - 1000, 500, 2000)]
    assert times == pytest.approx([0.0, 1500e-6, 3000e-6])


def test_missing_port_raises_a_link_error_wrapping_the_os_error(tmp_path):
    with pytest.raises(RigLinkError) as info:
        SerialRig(port_url=str(tmp_path / "no-such-tty")).open()
    assert info.value.__cause__ is not None
    assert isinstance(info.value, RigFaultError)


def test_no_firmware_behind_the_port_is_a_timeout_naming_it():
    with pytest.raises(RigTimeoutError, match="loop://"):
        SerialRig(port_url="loop://", open_timeout_s=0.3).open()


def _fake_firmware(master_fd: int, reply: HelloReply, stop: threading.Event) -> None:
    decoder = StreamDecoder()
    while not stop.is_set():
        try:
            data = os.read(master_fd, 256)
        except OSError:
            return
        for message in decoder.feed(data):
            if isinstance(message, Hello):
                os.write(master_fd, encode_frame(reply))


def test_other_protocol_version_is_refused_naming_both_versions():
    master, slave = os.openpty()
    stop = threading.Event()
    reply = HelloReply(2, 3, 1, 0, 14, 4095, 2000, 1023, 2000, 2000, 100, 0, 1, 16)
    thread = threading.Thread(target=_fake_firmware, args=(master, reply, stop), daemon=True)
    thread.start()
    try:
        with pytest.raises(ProtocolVersionError) as info:
            SerialRig(port_url=os.ttyname(slave), open_timeout_s=2.0).open()
    finally:
        stop.set()
        os.close(slave)
        os.close(master)
    message = str(info.value)
    assert "protocol version 2" in message
    assert "version 1" in message
    assert "3.1.0" in message


# firmware in the loop -------------------------------------------------------------------
def _poll_raw(rig) -> Sample:
    """One POLL/SAMPLE exchange below the driver's checks (tests of the firmware's own rules)."""
    seq = rig._next_seq()
    rig._send(Poll(seq))
    deadline = time.monotonic() + 0.5
    while (message := rig._receive(deadline)) is not None or time.monotonic() < deadline:
        if isinstance(message, Sample) and message.seq == seq:
            return message
    raise AssertionError("no SAMPLE from the firmware")


def _hold_and_stop(rig, u_kpa: float, ticks: int = 20) -> tuple[float, float]:
    """Command ``u_kpa`` for ``ticks``, then stop sending; device times (s) of the samples around the last command."""
    before = after = 0.0
    for _ in range(ticks):
        raw_before = _poll_raw(rig)
        rig.command(u_kpa)
        raw_after = _poll_raw(rig)
        before, after = raw_before.device_time_us * 1e-6, raw_after.device_time_us * 1e-6
        time.sleep(0.008)
    return before, after


def test_stopping_the_host_vents_both_sides_within_100_ms_of_device_time(fil_factory):
    rig = fil_factory()
    before, after = _hold_and_stop(rig, 40.0)
    time.sleep(0.3)  # the host is silent: no COMMAND, no VENT
    vents = [(t * 1e-6, f, e) for t, f, e in rig.plant_dac_writes if t * 1e-6 > after and f == e == 0]
    assert vents, "the firmware never vented"
    t_vent = vents[0][0]
    # the last COMMAND arrived between the two samples around it: before <= t_cmd <= after
    assert t_vent - after <= 0.100
    assert t_vent - before >= 0.090  # the watchdog (fires after 95 ms on the host build), not an earlier vent
    raw = _poll_raw(rig)
    assert raw.flags & FwFlag.WATCHDOG
    assert raw.flags & FwFlag.VENTED
    assert (raw.cmd_flex_dkpa, raw.cmd_ext_dkpa) == (0, 0)
    assert rig.plant_setpoints_kpa == (0.0, 0.0)


def test_without_the_watchdog_build_the_silent_host_is_not_vented(fil_factory):
    rig = fil_factory(watchdog=False)
    _hold_and_stop(rig, 40.0)
    time.sleep(0.3)
    raw = _poll_raw(rig)
    assert raw.cmd_flex_dkpa == 400
    assert not raw.flags & FwFlag.WATCHDOG


def test_command_above_the_configured_limit_is_clamped_and_flagged_by_the_firmware(fil_factory):
    rig = fil_factory(hardware_max_pressure_kpa=50.0)
    rig._command_internal(80.0, 0.0)  # bypasses the host's clamp to 50 kPa
    raw = _poll_raw(rig)
    assert raw.cmd_flex_dkpa == 500
    assert raw.flags & FwFlag.OVER_LIMIT
    assert rig._convert(raw).flags & RigFlag.COMMAND_CLAMPED
    assert rig.plant_setpoints_kpa[0] == pytest.approx(50.0, abs=0.05)
    rig._command_internal(0.0, 30.0)
    raw = _poll_raw(rig)
    assert (raw.cmd_flex_dkpa, raw.cmd_ext_dkpa) == (0, 300)
    assert not raw.flags & FwFlag.OVER_LIMIT


@pytest.fixture(scope="module")
def shared_fil():
    from rigserial_support import needs_firmware_build

    needs_firmware_build()
    from hardware.rigserial.fil import FirmwareInLoopRig

    rig = FirmwareInLoopRig(participant_id="FIL02", hardware_max_pressure_kpa=120.0).open()
    yield rig
    rig.close()


dkpa = st.one_of(st.just(0), st.integers(0, 65535), st.integers(1, 1500))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(dkpa, dkpa), min_size=1, max_size=12))
def test_the_two_sides_are_never_non_zero_in_the_same_sample(shared_fil, commands):
    rig = shared_fil
    for flex, ext in commands:  # raw frames, both sides non-zero included: the firmware's rule is under test
        rig._send(Command(rig._next_seq(), flex, ext))
        raw = _poll_raw(rig)
        assert raw.cmd_flex_dkpa == 0 or raw.cmd_ext_dkpa == 0
        if flex and ext:
            assert raw.flags & FwFlag.BOTH_SIDES
            assert (raw.cmd_flex_dkpa, raw.cmd_ext_dkpa) == (0, 0)
        assert min(rig.plant_setpoints_kpa) == 0.0
    assert rig._plant_error is None
    assert all(f == 0 or e == 0 for _, f, e in rig.plant_dac_writes)


def test_corrupted_link_keeps_sampling_and_counts_errors(fil_factory, flaky_links):
    rig = fil_factory()
    flaky_links[-1].rate = 3e-3
    rig.link_stats()
    for k in range(300):
        sample = rig.read()
        rig.command(20.0 * math.sin(0.05 * k))
        assert math.isfinite(sample.theta_deg)
    stats = rig.link_stats()
    assert flaky_links[-1].flipped > 0
    assert stats["frame_errors"] + stats["fw_frame_errors"] > 0
    assert stats["frames_received"] >= 300


def test_silent_link_times_out_and_the_firmware_vents(fil_factory, flaky_links):
    rig = fil_factory()
    _hold_and_stop(rig, 30.0, ticks=5)
    flaky_links[-1].silent = True
    with pytest.raises(RigTimeoutError):
        rig.read()
    assert rig.link_stats()["missed_samples"] == 1
    time.sleep(0.15)
    assert rig.plant_setpoints_kpa == (0.0, 0.0)


def test_close_vents_terminates_and_reaps_the_firmware(fil_factory):
    rig = fil_factory()
    rig.command(25.0)
    rig.read()
    pid = rig.firmware_pid
    rig.close()
    assert rig.plant_dac_writes[-1][1:] == (0, 0)
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)  # already reaped: no zombie left
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_a_real_time_loop_gives_the_firmware_and_the_plant_thread_the_priority_below_it(fil_factory):
    """A microcontroller has its own core: opened from a SCHED_FIFO thread (the session's loop),
    fw_host and the plant thread run SCHED_FIFO one priority below it, so other work on the
    machine cannot hold back the firmware's replies; from a normal thread they stay normal."""
    found: dict[str, object] = {}

    def open_from_a_fifo_thread() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
        except OSError as error:
            found["refused"] = error
            return
        try:
            rig = fil_factory()
            found["firmware"] = (os.sched_getscheduler(rig.firmware_pid), os.sched_getparam(rig.firmware_pid))
            tid = rig._thread.native_id
            found["plant"] = (os.sched_getscheduler(tid), os.sched_getparam(tid))
        finally:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))

    opener = threading.Thread(target=open_from_a_fifo_thread)
    opener.start()
    opener.join()
    if "refused" in found:
        pytest.skip(f"SCHED_FIFO not permitted here ({found['refused']}); CI runs as root")
    for name in ("firmware", "plant"):
        policy, param = found[name]
        assert policy == os.SCHED_FIFO, name
        assert param.sched_priority == 19, name
    normal = fil_factory()
    assert os.sched_getscheduler(normal.firmware_pid) == os.SCHED_OTHER


def test_a_frame_cut_short_does_not_take_the_vent_after_it_down(fil_factory, flaky_links):
    """A COMMAND whose write times out half way, then the fault path's VENT (PROTOCOL.md "Framing":
    the host's frames start with a delimiter, so the half frame ends there as one frame error)."""
    rig = fil_factory()
    for _ in range(5):
        rig.read()
        rig.command(60.0)
    rig.read()
    rig.link_stats()
    flaky_links[-1].cut_next_write = True
    with pytest.raises(RigLinkError, match="Write timeout"):
        rig.command(61.0)
    rig.vent()
    raw = _poll_raw(rig)  # the firmware acts on frames in order: this SAMPLE comes after the VENT
    assert raw.last_cmd_seq == rig._last_cmd_seq
    assert (raw.cmd_flex_dkpa, raw.cmd_ext_dkpa) == (0, 0)
    assert not raw.flags & FwFlag.WATCHDOG  # vented by the VENT, not 95 ms later by the watchdog
    rig.read()
    assert rig.link_stats()["fw_frame_errors"] == 1


def test_a_firmware_that_loses_its_configuration_mid_trial_is_a_fault(fil_factory):
    """What an AVR reset leaves (UNCONFIGURED, every COMMAND refused and the rig vented); a HELLO of
    another protocol version unconfigures the host build the same way."""
    rig = fil_factory()
    for _ in range(3):
        rig.read()
        rig.command(50.0)
    rig._send(Hello(2, 100, 2000, 2000))
    with pytest.raises(RigFaultError, match="restarted"):
        for _ in range(3):
            rig.read()
            rig.command(50.0)


def test_a_watchdog_vent_while_assisting_is_a_fault(fil_factory):
    rig = fil_factory()
    for _ in range(3):
        rig.read()
        rig.command(30.0)
    time.sleep(0.2)  # the host stalls past the firmware's watchdog
    with pytest.raises(RigFaultError, match="watchdog vented"):
        rig.read()


@pytest.mark.parametrize("last", ["vent", "zero command"])
def test_a_watchdog_vent_after_the_host_stopped_asking_for_pressure_is_no_fault(fil_factory, last):
    """Between trials and at prompts the host is silent after venting: the watchdog fires, harmlessly."""
    rig = fil_factory()
    rig.read()
    rig.command(30.0)
    rig.read()
    rig.vent() if last == "vent" else rig.command(0.0)
    time.sleep(0.2)
    assert rig.read().flags & RigFlag.WATCHDOG
    rig.command(20.0)  # clears WATCHDOG in the firmware
    assert not rig.read().flags & RigFlag.WATCHDOG


def test_a_loop_slower_than_twice_the_watchdog_is_refused_at_the_handshake(fil_factory):
    with pytest.raises(RigConfigError, match=r"vents when no command arrives for 100 ms.*loop_rate_hz >= 20"):
        fil_factory(loop_rate_hz=10.0)
