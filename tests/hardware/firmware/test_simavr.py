"""The ATmega328P firmware image (``hardware/firmware/build/avr/rig.elf``) running in simavr.

Issue 9, item 5: the image the lab flashes, not the host build, answers the wire protocol of
``hardware/firmware/PROTOCOL.md`` over its UART0, bridged to a pty by the simavr board
``hardware/firmware/simavr/rig_board.c`` (AMT22 on SPI, two MCP4725 on TWI, the regulators'
feedback on the ADC, two HX711 bit-banged). Frames are built here from PROTOCOL.md alone
(``cobs``, ``binascii.crc_hqx``, ``struct``), not with the project's host driver.

simavr may run slower than real time on a loaded machine, so every timing check uses the
rig's own ``device_time_us`` (or the board's AVR cycle clock) and never the wall clock;
wall-clock timeouts only guard against a hung simulator.
"""
from __future__ import annotations

import binascii
import ctypes.util
import itertools
import os
import queue
import re
import shutil
import struct
import subprocess
import threading
import time
from collections import namedtuple
from pathlib import Path

import pytest
import serial
from cobs import cobs

from hardware.rigserial.fil import run_make

REPO = Path(__file__).resolve().parents[3]
FW_DIR = REPO / "hardware" / "firmware"
BOARD_DIR = FW_DIR / "simavr"
RIG_ELF = FW_DIR / "build" / "avr" / "rig.elf"
BOARD = FW_DIR / "build" / "simavr" / "rig_board"
SELFTEST_ELF = FW_DIR / "build" / "simavr" / "selftest.elf"

pytestmark = pytest.mark.skipif(
    shutil.which("avr-gcc") is None
    or shutil.which("make") is None
    or not os.path.exists("/usr/include/simavr/sim_avr.h")
    or ctypes.util.find_library("simavr") is None,
    reason="avr-gcc/simavr not installed",
)

WALL_TIMEOUT_S = 20.0  # a hung simulator, never a timing check

# PROTOCOL.md, message types and layouts (little-endian).
HELLO, COMMAND, VENT, POLL = 0x01, 0x02, 0x03, 0x04
HELLO_REPLY, SAMPLE = 0x81, 0x82
HELLO_FMT = "<BHHH"
COMMAND_FMT = "<HHH"
SEQ_FMT = "<H"
HELLO_REPLY_FMT = "<BBBBBHHHHHHBBH"
SAMPLE_FMT = "<HIHBiiHHHHHHHB"
HELLO_REPLY_FIELDS = (
    "protocol_version fw_major fw_minor fw_patch encoder_bits dac_full_scale_counts "
    "dac_full_scale_dkpa adc_full_scale_counts adc_full_scale_dkpa max_dkpa watchdog_ms "
    "configured reset_cause baud_div"
).split()

# PROTOCOL.md, SAMPLE flags.
VENTED, WATCHDOG, ENCODER_ERROR, OVER_LIMIT = 1 << 0, 1 << 1, 1 << 2, 1 << 3
BOTH_SIDES, LOADCELL_ERROR = 1 << 4, 1 << 8

# What the simulated rig is wired to (rig_board options below).
ENCODER_POS = 5000
LOADCELL_1, LOADCELL_2 = 123456, -65432
ADC_FLEX_MV, ADC_EXT_MV = 1200, 2500
AVCC_MV = 5000
LIMIT_DKPA = 1500


# PROTOCOL.md, SAMPLE fields in wire order.
Sample = namedtuple(
    "Sample",
    "seq device_time_us encoder_word encoder_ok loadcell_1 loadcell_2 p_flex_adc p_ext_adc "
    "cmd_flex_dkpa cmd_ext_dkpa flags frame_errors last_cmd_seq refused_commands",
)


def frame(msg_type: int, body: bytes, *, corrupt_crc: bool = False) -> bytes:
    """COBS(type | body | crc16_le) 0x00, CRC-16/CCITT-FALSE over type | body."""
    data = bytes([msg_type]) + body
    crc = binascii.crc_hqx(data, 0xFFFF) ^ (0x0001 if corrupt_crc else 0)
    return cobs.encode(data + struct.pack("<H", crc)) + b"\x00"


def amt22_word(position: int) -> int:
    """AMT22 reply for a 14-bit position: K1 (bit 15) odd parity over bits 13, 11, ..., 1 and
    K0 (bit 14) odd parity over bits 12, 10, ..., 0 (the check bit makes each group odd)."""
    odd_ones = sum((position >> bit) & 1 for bit in range(1, 14, 2))
    even_ones = sum((position >> bit) & 1 for bit in range(0, 14, 2))
    k1 = 1 - odd_ones % 2
    k0 = 1 - even_ones % 2
    return (k1 << 15) | (k0 << 14) | position


class Board:
    """rig_board running one ELF: its pty, its DAC log, and stdin held open (its lifetime)."""

    def __init__(self, elf: Path, *options: str) -> None:
        self._stderr = open(BOARD.parent / f"{elf.stem}.stderr.txt", "w")
        self.proc = subprocess.Popen(
            [str(BOARD), *options, str(elf)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr, text=True,
        )
        self._lines: queue.Queue[str] = queue.Queue()
        self.dac_log: list[tuple[int, int, int]] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._read_stdout, daemon=True).start()
        first = self._lines.get(timeout=WALL_TIMEOUT_S).split()
        assert first[0] == "PTY"
        self.port = serial.serial_for_url(first[1], baudrate=115200, timeout=WALL_TIMEOUT_S)

    def _read_stdout(self) -> None:
        for line in self.proc.stdout:
            if line.startswith("D "):
                _, t_us, flex, ext = line.split()
                with self._lock:
                    self.dac_log.append((int(t_us), int(flex), int(ext)))
            else:
                self._lines.put(line)

    def dac_writes(self) -> list[tuple[int, int, int]]:
        """(board device time in us, flex counts, ext counts) after every DAC write so far."""
        with self._lock:
            return list(self.dac_log)

    def close(self) -> None:
        self.port.close()
        self.proc.stdin.close()  # the board exits when its stdin closes
        try:
            self.proc.wait(timeout=WALL_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._stderr.close()


class Rig:
    """The host side of PROTOCOL.md over the board's pty."""

    def __init__(self, board: Board) -> None:
        self.board = board
        self._seq = itertools.count(1)

    def next_seq(self) -> int:
        return next(self._seq) % 65536

    def send(self, *frames: bytes) -> None:
        self.board.port.write(b"".join(frames))

    def receive(self) -> tuple[int, bytes]:
        raw = self.board.port.read_until(b"\x00")
        assert raw.endswith(b"\x00"), f"no frame from the rig within {WALL_TIMEOUT_S} s"
        data = cobs.decode(raw[:-1])
        assert struct.unpack("<H", data[-2:])[0] == binascii.crc_hqx(data[:-2], 0xFFFF)
        return data[0], data[1:-2]

    def hello(self) -> dict[str, int]:
        self.send(frame(HELLO, struct.pack(HELLO_FMT, 1, 100, LIMIT_DKPA, LIMIT_DKPA)))
        msg_type, body = self.receive()
        assert msg_type == HELLO_REPLY
        return dict(zip(HELLO_REPLY_FIELDS, struct.unpack(HELLO_REPLY_FMT, body), strict=True))

    def poll_frame(self, seq: int) -> bytes:
        return frame(POLL, struct.pack(SEQ_FMT, seq))

    def read_sample(self) -> Sample:
        msg_type, body = self.receive()
        assert msg_type == SAMPLE
        return Sample(*struct.unpack(SAMPLE_FMT, body))

    def poll(self) -> Sample:
        self.send(self.poll_frame(self.next_seq()))
        return self.read_sample()

    def command_then_poll(self, flex_dkpa: int, ext_dkpa: int, *, corrupt_crc: bool = False):
        """COMMAND and POLL in one write: the SAMPLE shows the command's effect at once.
        Returns (command seq, sample)."""
        seq = self.next_seq()
        body = struct.pack(COMMAND_FMT, seq, flex_dkpa, ext_dkpa)
        self.send(frame(COMMAND, body, corrupt_crc=corrupt_crc), self.poll_frame(self.next_seq()))
        return seq, self.read_sample()


def build(*make_args: str) -> None:
    done = run_make(*make_args)  # locked: two test workers never build at once
    if done.returncode != 0:
        pytest.fail(f"make {' '.join(make_args)} failed:\n{done.stdout}\n{done.stderr}")


@pytest.fixture(scope="module")
def built() -> None:
    build("-C", str(FW_DIR), "avr")  # make rebuilds nothing that is up to date
    build("-C", str(BOARD_DIR), "board", "selftest")


@pytest.fixture(scope="module")
def rig(built):
    board = Board(
        RIG_ELF,
        "--encoder-pos", str(ENCODER_POS),
        "--loadcell1", str(LOADCELL_1), "--loadcell2", str(LOADCELL_2),
        "--adc", f"0={ADC_FLEX_MV}", "--adc", f"1={ADC_EXT_MV}",
    )
    rig = Rig(board)
    rig.hello_reply = rig.hello()
    yield rig
    board.close()


def fw_config_value(name: str) -> int:
    text = (FW_DIR / "src" / "fw_config.h").read_text()
    return int(re.search(rf"#define {name} (\d+)u", text).group(1))


def expected_dac_counts(dkpa: int, reply: dict[str, int]) -> int:
    return round(dkpa * reply["dac_full_scale_counts"] / reply["dac_full_scale_dkpa"])


def adc_counts_near(counts: int, millivolts: int) -> bool:
    """ATmega328P datasheet: ADC = Vin * 1024 / Vref, absolute accuracy 2 LSB."""
    return abs(counts - millivolts * 1024 / AVCC_MV) <= 2.0


def test_hello_reply_reports_the_versions_and_scales(rig):
    reply = rig.hello_reply
    assert reply["protocol_version"] == 1
    assert (reply["fw_major"], reply["fw_minor"], reply["fw_patch"]) == (
        fw_config_value("FW_VERSION_MAJOR"),
        fw_config_value("FW_VERSION_MINOR"),
        fw_config_value("FW_VERSION_PATCH"),
    )
    assert reply["encoder_bits"] == 14
    assert reply["dac_full_scale_counts"] == 4095
    assert reply["adc_full_scale_counts"] == 1023
    assert reply["watchdog_ms"] == 100
    assert reply["configured"] == 1
    assert reply["reset_cause"] & 0x01  # simavr powers the chip on
    assert reply["baud_div"] == 16  # UBRR0 for 115200 baud with U2X at 16 MHz


def test_poll_answers_a_sample_with_verified_sensors(rig):
    seq = rig.next_seq()
    rig.send(rig.poll_frame(seq))
    sample = rig.read_sample()
    assert sample.seq == seq
    assert sample.encoder_word == amt22_word(ENCODER_POS)
    assert sample.encoder_ok == 1
    assert sample.flags & (ENCODER_ERROR | LOADCELL_ERROR) == 0
    assert (sample.loadcell_1, sample.loadcell_2) == (LOADCELL_1, LOADCELL_2)
    assert adc_counts_near(sample.p_flex_adc, ADC_FLEX_MV)
    assert adc_counts_near(sample.p_ext_adc, ADC_EXT_MV)


def test_command_is_applied_and_written_to_the_dac(rig):
    seq, sample = rig.command_then_poll(0, 700)
    assert (sample.cmd_flex_dkpa, sample.cmd_ext_dkpa) == (0, 700)
    assert sample.last_cmd_seq == seq
    assert sample.flags & (VENTED | WATCHDOG | OVER_LIMIT | BOTH_SIDES) == 0
    # the SAMPLE left after the DAC write, so the board has logged it
    assert rig.board.dac_writes()[-1][1:] == (0, expected_dac_counts(700, rig.hello_reply))


def test_frame_with_a_bad_crc_is_counted_and_not_acted_on(rig):
    applied_seq, before = rig.command_then_poll(300, 0)
    writes_before = len(rig.board.dac_writes())
    _, after = rig.command_then_poll(900, 0, corrupt_crc=True)
    assert before.cmd_flex_dkpa == 300
    assert after.cmd_flex_dkpa == 300
    assert after.last_cmd_seq == applied_seq
    assert after.frame_errors == (before.frame_errors + 1) % 65536
    assert len(rig.board.dac_writes()) == writes_before


def test_switching_sides_never_sets_both_regulators_at_once(rig):
    """PROTOCOL.md mutual exclusion on the DACs themselves: the side going to zero is written first
    (each DAC is its own TWI write, so the order shows in the board's log of every write)."""
    rig.command_then_poll(0, 0)
    start = len(rig.board.dac_writes())
    for flex, ext in ((0, 700), (700, 0), (0, 500), (0, 0), (400, 0), (0, 900)):
        _, sample = rig.command_then_poll(flex, ext)
        assert (sample.cmd_flex_dkpa, sample.cmd_ext_dkpa) == (flex, ext)
    states = [w[1:] for w in rig.board.dac_writes()[start:]]
    assert (0, expected_dac_counts(900, rig.hello_reply)) == states[-1]
    assert [s for s in states if s[0] and s[1]] == []
    # every switch went through (0, 0): the zero side's write, then the other's
    assert states.count((0, 0)) >= 4


def poll_until_watchdog(rig, since_us: int, poll_interval_s: float) -> list[Sample]:
    """POLL until a SAMPLE shows WATCHDOG, at most 300 ms of device time after since_us."""
    samples = []
    while not samples or not samples[-1].flags & WATCHDOG:
        time.sleep(poll_interval_s)
        samples.append(rig.poll())
        assert samples[-1].device_time_us - since_us < 300_000, "no watchdog vent in 300 ms"
    return samples


def test_watchdog_vents_both_sides_within_100_ms_of_the_last_command(rig):
    _, commanded = rig.command_then_poll(600, 0)
    t_cmd_us = commanded.device_time_us  # the COMMAND was applied just before this
    samples = poll_until_watchdog(rig, t_cmd_us, poll_interval_s=0.005)
    vented, last_live = samples[-1], ([commanded] + samples)[-2]
    assert commanded.cmd_flex_dkpa == 600
    assert (vented.cmd_flex_dkpa, vented.cmd_ext_dkpa) == (0, 0)
    assert vented.flags & VENTED
    # seen vented no later than 100 ms plus one poll interval after the command
    assert last_live.device_time_us - t_cmd_us <= 100_000
    # and not early: every sample up to 95 ms still held the set point
    early = [s for s in samples if s.device_time_us - t_cmd_us < 95_000]
    assert all(s.cmd_flex_dkpa == 600 and not s.flags & WATCHDOG for s in early)


def test_watchdog_vent_reaches_the_dac_within_100_ms(rig):
    set_counts = expected_dac_counts(450, rig.hello_reply)
    rig.command_then_poll(450, 0)
    poll_until_watchdog(rig, rig.poll().device_time_us, poll_interval_s=0.005)
    writes = rig.board.dac_writes()
    t_set_us = max(t for t, flex, _ in writes if flex == set_counts)
    t_vent_us = min(t for t, flex, _ in writes if flex == 0 and t > t_set_us)
    assert 95_000 <= t_vent_us - t_set_us <= 100_000  # board's AVR cycle clock


def test_board_parts_answer_a_plain_avr_program(built):
    """The board alone, against selftest_avr.c: AMT22 word, MCP4725 acks, HX711, ADC."""
    board = Board(SELFTEST_ELF, "--encoder-pos", "1234", "--loadcell1", "-7", "--adc", "1=3000")
    try:
        replies = {}
        for command in "ehta":
            board.port.write(command.encode())
            replies[command] = board.port.read_until(b"\n").decode().split()
        assert int(replies["e"][1], 16) == amt22_word(1234)
        assert replies["t"] == ["T", "1", "1"]
        assert [w[1:] for w in board.dac_writes()][-1] == (0x123, 0x456)
        assert replies["h"] == ["H", "-7", "-80000"]
        assert adc_counts_near(int(replies["a"][2]), 3000)
    finally:
        board.close()


def test_encoder_failing_its_check_bits_vents_the_rig(built):
    board = Board(RIG_ELF, "--encoder-bad", "--encoder-pos", str(ENCODER_POS))
    try:
        rig = Rig(board)
        rig.hello()
        _, sample = rig.command_then_poll(500, 0)
        assert sample.encoder_word == amt22_word(ENCODER_POS) ^ 0x8000
        assert sample.encoder_ok == 0
        assert sample.flags & ENCODER_ERROR
        assert (sample.cmd_flex_dkpa, sample.cmd_ext_dkpa) == (0, 0)
    finally:
        board.close()
