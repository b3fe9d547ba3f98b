"""The session's LSL outlets, recorded by inlets in the same test (on 127.0.0.1, ``conftest.py``).

Every kinematic row pushed arrives (sequence numbers complete, values exact), the EMG
blocks arrive with their spacing kept, every marker arrives in order with its stamp,
and the stream descriptions carry the labels and units of ``kin.tsv`` and ``emg.tsv``.
"""
from __future__ import annotations

import json
import time
import uuid

import numpy as np
import pytest

from data_schema.channels import KIN_COLUMNS
from data_schema.lsl import LSLOutletSettings, outlet_source_id
from studyrunner.lsl_outlets import LSLOutletError, SessionOutlets, marker_text

pylsl = pytest.importorskip("pylsl", reason="the LSL outlets need pylsl (pip install -e '.[dev]')")

MUSCLES = ["FCU", "FCR", "ECU", "ECR"]
EMG_RATE_HZ = 1037.0
SESSION = "sub-T01_ses-20261215T090000sim"


@pytest.fixture
def outlets():
    prefix = f"test{uuid.uuid4().hex[:8]}"
    made = SessionOutlets(session_id=SESSION, loop_rate_hz=100.0, emg_channels=MUSCLES, emg_rate_hz=EMG_RATE_HZ,
                          settings=LSLOutletSettings(outlets=True, name_prefix=prefix))
    yield made
    made.close()


def _inlet(outlets: SessionOutlets, kind: str):
    found = pylsl.resolve_byprop("source_id", outlets.streams[kind]["source_id"], 1, 5.0)
    assert len(found) == 1
    inlet = pylsl.StreamInlet(found[0], max_buflen=360, recover=False)  # 36 000 kin rows: more than a test sends
    inlet.open_stream(timeout=5.0)
    return inlet


def _pull(inlet, n_total: int, timeout_s: float = 10.0) -> tuple[list, list]:
    samples, stamps = [], []
    deadline = time.monotonic() + timeout_s
    while len(stamps) < n_total and time.monotonic() < deadline:
        data, ts = inlet.pull_chunk(timeout=0.05, max_samples=4096)
        samples.extend(data)
        stamps.extend(ts)
    return samples, stamps


def _channels(inlet) -> list[tuple[str, str]]:
    info = inlet.info(timeout=5.0)
    return list(zip(info.get_channel_labels(), info.get_channel_units(), strict=True))


def _kin_row(k: int) -> tuple:
    return (0.01 * k, k, 10.0 * np.sin(0.1 * k), 9.5 + 1e-7 * k, -3.25, 0.0, 3.25, 0.1, 3.0, 0.02 * k,
            np.nan, 1.5, 0.5, k % 2, 64 * (k % 3 == 0))


def test_streams_are_named_from_the_session_and_describe_their_channels(outlets):
    prefix = outlets.streams["kin"]["name"].removesuffix("_kin")
    assert outlets.streams["kin"]["source_id"] == outlet_source_id(prefix, SESSION, "kin")
    assert [outlets.streams[k]["type"] for k in ("kin", "emg", "markers")] == ["Kinematics", "EMG", "Markers"]
    kin, emg = _inlet(outlets, "kin"), _inlet(outlets, "emg")
    kin_channels = _channels(kin)
    assert [label for label, _ in kin_channels] == list(KIN_COLUMNS)
    assert dict(kin_channels)["u_kpa"] == "kPa"
    assert dict(kin_channels)["torque_nm"] == "N m"
    assert dict(kin_channels)["t"] == "s"
    assert _channels(emg) == [(m, "mV") for m in MUSCLES]
    assert kin.info().nominal_srate() == 100.0
    assert emg.info().nominal_srate() == EMG_RATE_HZ
    assert _inlet(outlets, "markers").info().channel_format() == pylsl.cf_string


def test_every_kinematic_row_arrives_in_order_with_its_values(outlets):
    inlet = _inlet(outlets, "kin")
    rows = [_kin_row(k) for k in range(3000)]
    for row in rows:
        outlets.push_kin(row)
    samples, stamps = _pull(inlet, len(rows))
    assert [int(s[1]) for s in samples] == list(range(3000))  # sequence numbers complete
    np.testing.assert_array_equal(np.array(samples), np.array(rows, dtype=float))
    assert np.all(np.diff(stamps) >= 0)


def test_emg_blocks_arrive_exactly_with_their_spacing_kept(outlets):
    inlet = _inlet(outlets, "emg")
    rng = np.random.default_rng(3)
    sizes, t_next, blocks = [1, 9, 10, 11, 200, 3], 0.0, []
    for n in sizes:
        t = t_next + np.arange(n) / EMG_RATE_HZ
        t_next = t[-1] + 1.0 / EMG_RATE_HZ
        index = np.arange(n) + sum(b.shape[0] for b in blocks)
        block = np.column_stack([t, index, index / EMG_RATE_HZ, rng.normal(size=(n, len(MUSCLES)))])
        outlets.push_emg(block)
        blocks.append(block)
    samples, stamps = _pull(inlet, sum(sizes))
    sent = np.vstack(blocks)
    np.testing.assert_array_equal(np.array(samples), sent[:, 3:])  # the muscles, after t, index, source time
    # within a block the stamps keep the t column's spacing exactly (to double rounding)
    first = 0
    for n in sizes:
        spacing = np.diff(stamps[first:first + n])
        np.testing.assert_allclose(spacing, np.diff(sent[first:first + n, 0]), rtol=0, atol=1e-9)
        first += n


def test_every_marker_arrives_in_order_stamped_at_its_session_time(outlets):
    inlet = _inlet(outlets, "markers")
    now = time.perf_counter()
    texts = [marker_text("trial_started", trial_index=k, message="", condition="dynamic") for k in range(5)]
    for k, text in enumerate(texts):
        outlets.push_marker(text, t_s=now - 1.0 + 0.1 * k)  # clock defaults to perf_counter
    outlets.push_marker(marker_text("operator_abort", message="Ctrl-C"))
    samples, stamps = _pull(inlet, 6)
    assert [s[0] for s in samples] == [*texts, marker_text("operator_abort", message="Ctrl-C")]
    assert json.loads(samples[0][0]) == {"condition": "dynamic", "event": "trial_started", "message": "",
                                         "trial_index": 0}
    # spacing from t_s, up to the time between the two clock readings of each push (microseconds)
    np.testing.assert_allclose(np.diff(stamps[:5]), 0.1, atol=1e-4)
    lsl_minus_perf = pylsl.local_clock() - time.perf_counter()
    assert abs(stamps[0] - (now - 1.0 + lsl_minus_perf)) < 0.01


def test_close_pushes_what_is_queued_and_then_pushing_is_an_error(outlets):
    inlet = _inlet(outlets, "kin")
    for k in range(200):
        outlets.push_kin(_kin_row(k))
    outlets.close()
    assert outlets.pushed[0] == 200
    with pytest.raises(LSLOutletError, match="closed"):
        outlets.push_kin(_kin_row(0))
    outlets.close()  # idempotent
    assert inlet is not None


def test_a_row_of_the_wrong_length_is_refused_at_once(outlets):
    with pytest.raises(LSLOutletError, match="15 values, got 3"):
        outlets.push_kin((1.0, 2.0, 3.0))
    with pytest.raises(LSLOutletError, match=r"shape \(n, 7\)"):
        outlets.push_emg(np.zeros((4, 5)))


def test_a_failure_in_the_pushing_thread_is_raised_by_the_next_push():
    outlets = SessionOutlets(session_id=SESSION, loop_rate_hz=100.0,
                             settings=LSLOutletSettings(name_prefix=f"fail{uuid.uuid4().hex[:6]}"))
    outlets.push_kin(("not a number",) * len(KIN_COLUMNS))
    deadline = time.monotonic() + 5.0
    while outlets._error is None and time.monotonic() < deadline:
        time.sleep(0.01)
    with pytest.raises(LSLOutletError, match="feeding the LSL outlets failed"):
        outlets.push_marker("x")
    with pytest.raises(LSLOutletError, match="feeding the LSL outlets failed"):
        outlets.close()


def test_a_session_without_emg_has_no_emg_outlet():
    with SessionOutlets(session_id=SESSION, loop_rate_hz=100.0,
                        settings=LSLOutletSettings(name_prefix=f"noemg{uuid.uuid4().hex[:6]}")) as outlets:
        assert sorted(outlets.streams) == ["kin", "markers"]
        with pytest.raises(LSLOutletError, match="no EMG outlet"):
            outlets.push_emg(np.zeros((1, 7)))


def test_pushing_costs_the_caller_microseconds(outlets):
    inlet = _inlet(outlets, "kin")
    rows = [_kin_row(k) for k in range(10_000)]
    costs = np.empty(len(rows))
    for k, row in enumerate(rows):
        began = time.perf_counter()
        outlets.push_kin(row)
        costs[k] = time.perf_counter() - began
    samples, _ = _pull(inlet, len(rows))
    print(f"\npush_kin: median {np.median(costs) * 1e6:.2f} us, p99 {np.percentile(costs, 99) * 1e6:.2f} us, "
          f"max {costs.max() * 1e6:.1f} us over {len(rows)} rows")
    assert len(samples) == len(rows)
