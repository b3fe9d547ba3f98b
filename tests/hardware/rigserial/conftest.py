"""Fixtures of the serial rig tests: the firmware-in-the-loop rig and a link that corrupts or goes silent."""
from __future__ import annotations

import random
import time
from collections.abc import Iterator

import pytest
import serial
from rigserial_support import needs_firmware_build

from hardware.rigserial.driver import SerialRig
from hardware.rigserial.fil import FirmwareInLoopRig


class FlakyLink:
    """A pyserial port wrapper: flips each byte with probability ``rate`` both ways, or drops all when silent."""

    def __init__(self, inner, *, rate: float = 0.0, seed: int = 0):
        self.inner = inner
        self.rate = rate
        self.silent = False
        self.cut_next_write = False
        """Send only the first half of the next write, then raise pyserial's write timeout."""
        self.flipped = 0
        self._rng = random.Random(seed)

    def _corrupt(self, data: bytes) -> bytes:
        if not self.rate or not data:
            return data
        out = bytearray(data)
        for i in range(len(out)):
            if self._rng.random() < self.rate:
                out[i] ^= self._rng.randrange(1, 256)
                self.flipped += 1
        return bytes(out)

    def write(self, data: bytes) -> int:
        if self.silent:
            return len(data)
        if self.cut_next_write:
            self.cut_next_write = False
            self.inner.write(data[: len(data) // 2])
            raise serial.SerialTimeoutException("Write timeout")
        return self.inner.write(self._corrupt(data))

    def read(self, size: int = 1) -> bytes:
        data = self.inner.read(size)
        if self.silent:
            time.sleep(0.001)
            return b""
        return self._corrupt(data)

    @property
    def in_waiting(self) -> int:
        return 0 if self.silent else self.inner.in_waiting

    def reset_input_buffer(self) -> None:
        self.inner.reset_input_buffer()

    def close(self) -> None:
        self.inner.close()


@pytest.fixture
def flaky_links(monkeypatch) -> list[FlakyLink]:
    """Every SerialRig opened in the test talks through a FlakyLink (rate 0 until the test sets it)."""
    links: list[FlakyLink] = []
    original = SerialRig._open_port

    def wrapped(self):
        link = FlakyLink(original(self), seed=len(links))
        links.append(link)
        return link

    monkeypatch.setattr(SerialRig, "_open_port", wrapped)
    return links


@pytest.fixture
def fil_factory() -> Iterator:
    """``fil_factory(**kwargs)`` builds an opened FirmwareInLoopRig; all are closed at the end."""
    needs_firmware_build()
    rigs: list[FirmwareInLoopRig] = []

    def make(**kwargs) -> FirmwareInLoopRig:
        rig = FirmwareInLoopRig(participant_id=kwargs.pop("participant_id", "FIL01"), **kwargs)
        rigs.append(rig)
        return rig.open()

    yield make
    for rig in rigs:
        rig.close()
