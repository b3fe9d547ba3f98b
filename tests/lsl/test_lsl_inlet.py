"""The ``lsl`` EMG backend against an outlet the test publishes on 127.0.0.1 (``conftest.py``).

The outlet sends known values (:func:`lsl_loopback.emg_value`, exact in float32), so
samples, their order and their indices are compared exactly; labels, rate and unit
mismatches and a missing or vanished stream must each give an ``EMGError`` that says
what is wrong. The clock mapping is checked against values worked out by hand.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from lsl_loopback import EMGTestOutlet, emg_value

from hardware.base import make_emg
from hardware.errors import EMGError, RigConfigError, RigNotOpenError
from hardware.lsl_inlet import LSLInletEMG, lsl_local_clock, lsl_to_local_s

pylsl = pytest.importorskip("pylsl", reason="the lsl EMG backend needs pylsl (pip install -e '.[dev]')")

RATE_HZ = 1037.0


@pytest.fixture
def outlets():
    made: list[EMGTestOutlet] = []

    def make(labels=("ECR", "X", "FCU"), rate_hz=RATE_HZ, **kwargs) -> EMGTestOutlet:
        made.append(EMGTestOutlet(list(labels), rate_hz, **kwargs))
        return made[-1]

    yield make
    for outlet in made:
        outlet.close()


@pytest.fixture
def sources():
    made: list[LSLInletEMG] = []

    def make(outlet: EMGTestOutlet, channels=("FCU", "ECR"), **options) -> LSLInletEMG:
        options.setdefault("source_id", outlet.source_id)
        options.setdefault("resolve_timeout_s", 5.0)
        made.append(make_emg("lsl", channels=list(channels), rate_hz=RATE_HZ, **options))
        return made[-1]

    yield make
    for source in made:
        source.stop()


def _read_until(source: LSLInletEMG, n_total: int, timeout_s: float = 5.0) -> list[tuple[int, np.ndarray]]:
    blocks, have = [], 0
    deadline = time.monotonic() + timeout_s
    while have < n_total and time.monotonic() < deadline:
        first, data = source.read_available()
        if data.shape[0]:
            blocks.append((first, data))
            have += data.shape[0]
        time.sleep(0.002)
    return blocks


def _expected(index: np.ndarray, column: int) -> np.ndarray:
    return emg_value(index, column).astype(np.float32).astype(float)


# samples and indices ---------------------------------------------------------------------
def test_samples_arrive_exactly_in_protocol_order_with_contiguous_indices(outlets, sources):
    outlet = outlets()  # stream columns: ECR, X, FCU
    source = sources(outlet).start()
    for n in (1, 250, 37, 1000, 3):
        outlet.push(n)
    blocks = _read_until(source, outlet.sent)
    firsts = [first for first, _ in blocks]
    sizes = [data.shape[0] for _, data in blocks]
    assert firsts == list(np.concatenate(([0], np.cumsum(sizes)[:-1])))
    data = np.vstack([d for _, d in blocks])
    index = np.arange(outlet.sent)
    assert data.shape == (outlet.sent, 2)
    np.testing.assert_array_equal(data[:, 0], _expected(index, 2))  # FCU is the stream's third channel
    np.testing.assert_array_equal(data[:, 1], _expected(index, 0))  # ECR its first


def test_a_read_with_nothing_new_returns_an_empty_block_at_the_next_index(outlets, sources):
    outlet = outlets()
    source = sources(outlet).start()
    outlet.push(10)
    _read_until(source, 10)
    first, data = source.read_available()
    assert (first, data.shape) == (10, (0, 2))


def test_more_than_one_pull_of_samples_is_read_in_one_call(outlets, sources):
    outlet = outlets()
    source = sources(outlet).start()
    outlet.push(20_000)  # more than one pull_chunk (8192) holds
    time.sleep(0.3)
    blocks = _read_until(source, 20_000)
    assert blocks[0][0] == 0
    assert sum(d.shape[0] for _, d in blocks) == 20_000
    np.testing.assert_array_equal(np.vstack([d for _, d in blocks])[:, 1], _expected(np.arange(20_000), 0))


def test_a_restart_counts_from_zero_again(outlets, sources):
    outlet = outlets()
    source = sources(outlet).start()
    outlet.push(50)
    _read_until(source, 50)
    source.stop()
    source.start()
    outlet.push(5)
    blocks = _read_until(source, 5)
    assert blocks[0][0] == 0
    assert source.timestamps_since_start().shape == (5,)


# labels, units, rate ---------------------------------------------------------------------
def test_labels_option_maps_muscles_to_the_streams_channel_names(outlets, sources):
    outlet = outlets(labels=("EMG 1", "EMG 2"))
    source = sources(outlet, labels={"FCU": "EMG 2", "ECR": "EMG 1"}).start()
    outlet.push(4)
    data = np.vstack([d for _, d in _read_until(source, 4)])
    np.testing.assert_array_equal(data[:, 0], _expected(np.arange(4), 1))
    assert source.stream["labels"] == ["EMG 2", "EMG 1"]


def test_missing_labels_are_named_in_the_error(outlets, sources):
    outlet = outlets(labels=("FCU", "FCR"))
    source = sources(outlet, channels=("FCU", "ECU", "ECR"))
    with pytest.raises(EMGError, match=r"\['ECU', 'ECR'\]") as raised:
        source.start()
    assert "FCR" in str(raised.value)  # the labels the stream has are listed too


def test_a_label_the_stream_has_twice_is_an_error(outlets, sources):
    outlet = outlets(labels=("FCU", "FCU", "ECR"))
    with pytest.raises(EMGError, match=r"no single channel labelled \['FCU'\]"):
        sources(outlet).start()


def test_a_nominal_rate_unlike_the_protocols_is_an_error(outlets, sources):
    outlet = outlets(rate_hz=2000.0)
    with pytest.raises(EMGError, match=r"2000 Hz but emg.rate_hz is 1037 Hz"):
        sources(outlet).start()


def test_a_rate_within_the_tolerance_is_accepted(outlets, sources):
    outlet = outlets(rate_hz=RATE_HZ * (1 + 5e-5))
    assert sources(outlet).start().stream["nominal_rate_hz"] == pytest.approx(RATE_HZ * (1 + 5e-5))


def test_samples_in_volts_are_converted_to_millivolts(outlets, sources):
    outlet = outlets(unit="V")
    source = sources(outlet).start()
    outlet.push(3)
    data = np.vstack([d for _, d in _read_until(source, 3)])
    np.testing.assert_allclose(data[:, 1], 1000.0 * _expected(np.arange(3), 0), rtol=1e-12)


def test_a_stream_without_units_needs_the_unit_option(outlets, sources):
    outlet = outlets(unit=None)
    with pytest.raises(EMGError, match="set emg.options.unit"):
        sources(outlet).start()
    source = sources(outlet, unit="uV").start()
    assert source.stream["scale_to_mv"] == [1e-3, 1e-3]


def test_a_unit_that_is_not_a_voltage_is_an_error(outlets, sources):
    with pytest.raises(EMGError, match="'counts', not a voltage unit"):
        sources(outlets(unit="counts")).start()


# lost, missing, stalled ------------------------------------------------------------------
def test_no_stream_found_within_the_timeout_is_an_error(monkeypatch):
    import pylsl

    asked = []
    real = pylsl.resolve_bypred

    def resolve(predicate, minimum, timeout):  # the real search, with the timeout it was given noted
        asked.append(timeout)
        return real(predicate, minimum, timeout)

    monkeypatch.setattr(pylsl, "resolve_bypred", resolve)
    source = LSLInletEMG(channels=["FCU"], rate_hz=RATE_HZ, source_id="nobody-streams-this", resolve_timeout_s=0.3)
    with pytest.raises(EMGError, match=r"no LSL stream source_id='nobody-streams-this' found within 0.3 s"):
        source.start()
    assert asked == [0.3]  # the protocol's timeout, not the 5 s default (no wall-clock bound: shared machines)
    with pytest.raises(RigNotOpenError):
        source.read_available()


def test_an_outlet_that_disappears_mid_stream_is_an_emg_error_and_the_data_so_far_is_kept(outlets, sources):
    outlet = outlets()
    source = sources(outlet).start()
    outlet.push(300)
    kept = _read_until(source, 300)
    outlet.close()
    with pytest.raises(EMGError, match="lost after 300 samples"):
        for _ in range(500):
            source.read_available()
            time.sleep(0.01)
    assert sum(d.shape[0] for _, d in kept) == 300
    assert source.timestamps_since_start().shape == (300,)
    source.stop()  # stopping a lost stream is harmless


def test_no_sample_for_the_stall_timeout_is_an_error(outlets, sources):
    outlet = outlets()
    source = sources(outlet, stall_timeout_s=0.2).start()
    outlet.push(5)
    _read_until(source, 5)
    time.sleep(0.3)
    with pytest.raises(EMGError, match="no sample from LSL stream 'TestEMG' for 0.2 s"):
        source.read_available()


@pytest.mark.parametrize(("options", "message"), [
    ({}, "at least one of name, type, source_id"),
    ({"name": "Trig'no"}, "quote characters"),
    ({"type": "EMG", "labels": {"ECU": "EMG 3"}}, r"\['ECU'\] that emg.channels does not record"),
    ({"type": "EMG", "unit": "counts"}, "unknown EMG unit"),
    ({"type": "EMG", "colour": "red"}, "colour"),
])
def test_invalid_options_are_config_errors(options, message):
    with pytest.raises(RigConfigError, match=message):
        LSLInletEMG(channels=["FCU", "ECR"], rate_hz=RATE_HZ, **options)


# timestamps and clock offsets ------------------------------------------------------------
def test_lsl_timestamps_are_kept_one_per_sample_index(outlets, sources):
    outlet = outlets()
    source = sources(outlet).start()
    stamps = 1000.0 + np.arange(40) / RATE_HZ
    outlet.push(40, timestamps=stamps)
    _read_until(source, 40)
    np.testing.assert_array_equal(source.timestamps_since_start(), stamps)


def test_clock_offsets_are_recorded_periodically_and_near_zero_on_one_machine(outlets, sources):
    outlet = outlets()
    source = sources(outlet, offset_interval_s=0.05).start()
    time.sleep(0.4)
    offsets = source.clock_offsets()
    assert offsets.shape[0] >= 3
    assert np.all(np.diff(offsets[:, 0]) > 0)
    assert np.all(np.abs(offsets[:, 1]) < 0.005)  # sender and receiver share this machine's clock
    assert abs(offsets[-1, 0] - lsl_local_clock()) < 0.5


def test_local_times_of_samples_are_their_timestamps_plus_the_offset(outlets, sources):
    outlet = outlets()
    source = sources(outlet).start()
    outlet.push(6)
    _read_until(source, 6)
    offset_s = source.clock_offsets()[0, 1]
    np.testing.assert_allclose(source.local_times_s(2, 3), source.timestamps_since_start()[2:5] + offset_s,
                               rtol=0, atol=1e-12)
    with pytest.raises(EMGError, match="have not been read"):
        source.local_times_s(4, 5)


def test_lsl_to_local_interpolates_the_offset_over_sender_time():
    # estimates at local 10 s (offset 1 s) and 20 s (offset 2 s) hold at sender times 9 s and 18 s:
    # 9 -> 9 + 1, 13.5 -> 13.5 + 1.5, 18 -> 18 + 2; before and after the ends the offset is held
    offsets = np.array([[20.0, 2.0], [10.0, 1.0]])
    mapped = lsl_to_local_s(np.array([0.0, 9.0, 13.5, 18.0, 30.0]), offsets)
    np.testing.assert_allclose(mapped, [1.0, 10.0, 15.0, 20.0, 32.0], rtol=0, atol=1e-12)


def test_lsl_to_local_without_an_offset_is_an_error():
    with pytest.raises(EMGError, match="no clock offset"):
        lsl_to_local_s(np.array([1.0]), np.zeros((0, 2)))
