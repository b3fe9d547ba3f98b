"""One trial on the rig (studyrunner.trial): the tick, the EMG recorder, finalize, the sidecar, the runner.

Each piece is tested alone with small hand-written devices whose every value is
known here (``ScriptedRig``, ``CounterEMG``, ``ScriptedStep``, plain lists as
stream writers), so an expected row or time is arithmetic written in the test;
the real simulated rig and EMG (``hardware.sim``) on a ``SimClock`` run the
end-to-end trials on a :class:`~studyrunner.storage.store.SessionStore` in ``tmp_path``.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from data_schema.channels import KIN_COLUMNS, KIN_UNITS
from data_schema.layout import EMG_FILE, KIN_FILE, SIDECAR_FILE
from data_schema.protocol import Protocol
from data_schema.rig import ParticipantTask, RigFlag, RigSample
from data_schema.session import LoopTiming, PlannedTrial, TrialRecord
from hardware.base import EMGSource, Rig, make_emg, make_rig
from hardware.errors import RigTimeoutError
from hardware.sim.rig import ENCODER_STEP_DEG
from studyrunner.clock import SimClock
from studyrunner.display import NullDisplay
from studyrunner.errors import OPERATOR_ABORT, SafetyError, TrialAborted
from studyrunner.loop import LoopStats, run_fixed_rate
from studyrunner.observer import RunObserver
from studyrunner.safety import PressureLimiter
from studyrunner.steps import ExcitationStep, Step
from studyrunner.storage.store import SessionStore
from studyrunner.trial import (
    LIVE_EVERY_S,
    VIRTUAL_EMG_READ_S,
    EMGRecorder,
    TrialData,
    TrialEnd,
    TrialRunner,
    TrialTick,
    build_sidecar,
    run_finalize,
)

RATE_HZ = 100.0
PERIOD_S = 1.0 / RATE_HZ
EMG_RATE_HZ = 1000.0
EMG_CHANNELS = ["FCU", "ECR"]


# ------------------------------------------------------------------ hand-written devices


def scripted_sample(seq: int, flags: int = 0) -> RigSample:
    """Sample number ``seq`` of :class:`ScriptedRig`: every value a known function of ``seq``."""
    return RigSample(t=0.0, seq=seq, theta_deg=2.0 + 0.5 * seq, torque_nm=-0.1 * seq,
                     p_flex_kpa=10.0 + seq, p_ext_kpa=0.5 * seq, flags=flags)


class ScriptedRig(Rig):
    """A rig whose samples are :func:`scripted_sample`; every call the runner makes is logged.

    ``fail_after``: reads after that many raise ``RigTimeoutError`` (a lost link);
    ``flags``: status flags of every sample. ``link_stats`` counts reads since its last call.
    """

    def __init__(self, *, fail_after: int | None = None, flags: int = 0):
        super().__init__(hardware_max_pressure_kpa=200.0)
        self.log: list[tuple] = []
        self.seq = 0
        self.reads_since_stats = 0
        self.fail_after = fail_after
        self.flags = flags

    def _open_internal(self) -> None:
        return None

    def _read_internal(self, timeout_s: float) -> RigSample:
        if self.fail_after is not None and self.seq >= self.fail_after:
            raise RigTimeoutError("link lost")
        self.seq += 1
        self.reads_since_stats += 1
        return scripted_sample(self.seq, self.flags)

    def _command_internal(self, p_flex_kpa: float, p_ext_kpa: float) -> None:
        self.log.append(("command", p_flex_kpa, p_ext_kpa))

    def _vent_internal(self) -> None:
        self.log.append(("vent",))

    def cue(self, target_deg: float | None, task: ParticipantTask) -> None:
        self.log.append(("cue", target_deg, task))

    def link_stats(self) -> dict[str, int]:
        stats, self.reads_since_stats = {"frames_rx": self.reads_since_stats}, 0
        return stats

    def commands(self) -> list[tuple]:
        return [entry for entry in self.log if entry[0] == "command"]


class ScriptedStep(Step):
    """Target ``4 + t`` deg, a constant command, signals (0.1, 0.2, 0.3).

    ``finish_at_s``: ``finished`` from then on; ``fault_at_s``: the law's fault flag set
    from then on; ``raises`` is raised by ``command`` from ``raise_at_s`` on.
    """

    task = ParticipantTask.TRACK
    tolerance_deg = 1.5

    def __init__(self, duration_s: float = 1.0, u_kpa: float = 12.0, *, finish_at_s: float = math.inf,
                 fault_at_s: float = math.inf, raises: BaseException | None = None,
                 raise_at_s: float = math.inf):
        super().__init__(duration_s)
        self.u_kpa = u_kpa
        self.finish_at_s = finish_at_s
        self.fault_at_s = fault_at_s
        self.raises = raises
        self.raise_at_s = raise_at_s
        self.signals = (0.1, 0.2, 0.3)
        self.closed_at_s: float | None = None

    def target(self, t_s: float, theta_deg: float) -> float:
        return 4.0 + t_s

    def command(self, theta_deg: float, target_deg: float, t_s: float) -> float:
        if self.raises is not None and t_s >= self.raise_at_s - 1e-9:
            raise self.raises
        self.fault = t_s >= self.fault_at_s - 1e-9
        return self.u_kpa

    def finished(self, t_s: float) -> bool:
        return t_s >= self.finish_at_s - 1e-9

    def close(self, t_s: float) -> None:
        self.closed_at_s = t_s

    def reference(self) -> dict:
        return {"kind": "constant", "u_kpa": self.u_kpa}

    def results(self) -> dict:
        return {"u_kpa": self.u_kpa}


class CounterEMG(EMGSource):
    """EMG whose reads deliver the scripted block sizes in turn; sample ``i`` is ``(i/1000, -i/500)`` mV."""

    def __init__(self, block_sizes: list[int]):
        super().__init__(channels=EMG_CHANNELS, rate_hz=EMG_RATE_HZ)
        self.block_sizes = list(block_sizes)
        self.next_index = 0

    def _start_internal(self) -> None:
        return None

    def _read_internal(self) -> tuple[int, np.ndarray]:
        n = self.block_sizes.pop(0) if self.block_sizes else 0
        first = self.next_index
        self.next_index += n
        return first, counter_values(first, n)


def counter_values(first: int, n: int) -> np.ndarray:
    index = np.arange(first, first + n, dtype=float)
    return np.column_stack((index / 1000.0, -index / 500.0))


class BlockList(list):
    """A stream writer for EMG blocks: ``append_block`` keeps a copy of each block."""

    def append_block(self, block) -> None:
        self.append(np.array(block))


class Screen(NullDisplay):
    def __init__(self) -> None:
        self.shown: list[tuple[float, float, float]] = []

    def show(self, target_deg: float, theta_deg: float, tolerance_deg: float = math.nan,
             dwell_fraction: float = math.nan) -> None:
        self.shown.append((target_deg, theta_deg, tolerance_deg))


@dataclass
class Bench:
    """A TrialTick on a ScriptedRig and a SimClock at 0, with lists for its outputs."""

    step: Step
    limiter: PressureLimiter = field(default_factory=lambda: PressureLimiter(50.0, 40.0, 200.0))
    rig: Rig = field(default_factory=lambda: ScriptedRig().open())
    clock: SimClock = field(default_factory=SimClock)
    emg: EMGRecorder | None = None
    keep_signals: bool = False
    rate_hz: float = RATE_HZ
    rows: list = field(default_factory=list)
    screen: Screen = field(default_factory=Screen)
    live: list = field(default_factory=list)

    def __post_init__(self) -> None:
        self.tick = TrialTick(rig=self.rig, step=self.step, limiter=self.limiter, clock=self.clock,
                              rate_hz=self.rate_hz, kin=self.rows, emg=self.emg, display=self.screen,
                              keep_signals=self.keep_signals, live=lambda *args: self.live.append(args))

    def run(self, n_ticks: int) -> list[bool]:
        """Ticks ``k = 0 .. n_ticks - 1``, each on time; their return values."""
        returned = []
        for k in range(n_ticks):
            self.clock.sleep_until(k / self.rate_hz)
            returned.append(self.tick(k, k / self.rate_hz))
        return returned

    def row(self, i: int = -1) -> dict:
        assert len(self.rows[i]) == len(KIN_COLUMNS)
        return dict(zip(KIN_COLUMNS, self.rows[i], strict=True))


# ------------------------------------------------------------------ TrialTick


def test_tick_row_holds_sample_target_command_and_signals_in_kin_column_order():
    flags = int(RigFlag.COMMAND_CLAMPED | RigFlag.JOINT_LIMIT)  # the rig's own flags, as it reported them
    bench = Bench(ScriptedStep(u_kpa=12.0), clock=SimClock(2.0), rig=ScriptedRig(flags=flags).open())
    bench.tick.t0 = 2.0
    bench.clock.sleep_until(2.03)
    assert bench.tick(3, 2.03) is True
    expected = {"t": 0.03, "seq": 1, "target_deg": 4.03, "theta_deg": 2.5, "u_kpa": 12.0,
                "p_flex_cmd_kpa": 12.0, "p_ext_cmd_kpa": 0.0, "p_flex_kpa": 11.0, "p_ext_kpa": 0.5,
                "torque_nm": -0.1, "inv_out": 0.1, "filt_out": 0.2, "rho": 0.3, "overrun": 0,
                "rig_flags": flags}
    assert bench.row() == pytest.approx(expected, abs=1e-12)
    assert bench.tick.t == pytest.approx(0.03, abs=1e-12)


@pytest.mark.parametrize(("u_kpa", "sent_kpa", "recorded_kpa", "clamped_ticks"), [
    (12.0, (12.0, 0.0), 12.0, 0),
    (-7.0, (0.0, 7.0), -7.0, 0),
    (300.0, (50.0, 0.0), 50.0, 1),     # above the user's flexor range (50), below the rig's 200
    (-300.0, (0.0, 40.0), -40.0, 1),   # beyond the user's extensor range (40)
])
def test_command_is_clamped_to_the_user_range_before_the_rig_gets_it(u_kpa, sent_kpa, recorded_kpa,
                                                                     clamped_ticks):
    bench = Bench(ScriptedStep(u_kpa=u_kpa))
    bench.run(1)
    assert bench.rig.commands() == [("command", *sent_kpa)]
    assert bench.rig.last_command_clamped is False  # the rig's own limit had nothing left to do
    row = bench.row()
    assert (row["u_kpa"], row["p_flex_cmd_kpa"], row["p_ext_cmd_kpa"]) == (recorded_kpa, *sent_kpa)
    assert bench.tick.last_u == recorded_kpa
    assert bench.limiter.clamped_ticks == clamped_ticks


@pytest.mark.parametrize(("late_s", "flag"), [(0.0, 0), (0.125, 0), (0.25, 0), (0.2500001, 1), (0.75, 1)])
def test_overrun_flag_when_the_tick_starts_more_than_one_period_late(late_s, flag):
    bench = Bench(ScriptedStep(), rate_hz=4.0)  # period 0.25 s, exact in binary
    bench.clock.sleep_until(1.0 + late_s)
    bench.tick(4, 1.0)
    assert bench.row()["overrun"] == flag
    assert bench.tick.overruns == flag


def test_tick_counts_ticks_and_keeps_the_last_time():
    bench = Bench(ScriptedStep())
    bench.run(4)
    assert bench.tick.ticks == 4
    assert bench.tick.t == pytest.approx(0.03, abs=1e-12)
    assert [row[0] for row in bench.rows] == pytest.approx([0.0, 0.01, 0.02, 0.03], abs=1e-12)
    assert [row[1] for row in bench.rows] == [1, 2, 3, 4]


def test_tick_returns_false_on_the_tick_where_the_step_has_finished():
    bench = Bench(ScriptedStep(finish_at_s=0.02))
    assert bench.run(3) == [True, True, False]
    assert len(bench.rows) == 3  # the last tick is recorded too


def test_law_fault_raises_after_the_command_is_computed_and_before_the_rig_gets_it():
    bench = Bench(ScriptedStep(u_kpa=9.0, fault_at_s=0.01))
    bench.run(1)
    bench.clock.sleep_until(0.01)
    with pytest.raises(SafetyError, match="non-finite angle or target"):
        bench.tick(1, 0.01)
    assert bench.rig.commands() == [("command", 9.0, 0.0)]
    assert len(bench.rows) == 1
    assert bench.tick.ticks == 1


def test_sample_with_a_fault_flag_stops_the_tick_before_any_command():
    bench = Bench(ScriptedStep(), rig=ScriptedRig(flags=int(RigFlag.PRESSURE_FAULT)).open())
    with pytest.raises(SafetyError, match="pressure_fault"):
        bench.run(1)
    assert bench.rig.commands() == []
    assert bench.rows == []


def test_tick_cues_the_rig_and_shows_target_angle_and_tolerance():
    bench = Bench(ScriptedStep())
    bench.run(2)
    cues = [entry for entry in bench.rig.log if entry[0] == "cue"]
    assert cues == [("cue", 4.0, ParticipantTask.TRACK), ("cue", 4.01, ParticipantTask.TRACK)]
    assert bench.screen.shown == [(4.0, 2.5, 1.5), (4.01, 3.0, 1.5)]


def test_live_callback_every_quarter_second_with_sample_target_and_overruns():
    bench = Bench(ScriptedStep())
    bench.run(61)  # t = 0 .. 0.6 s
    assert LIVE_EVERY_S == 0.25
    assert [call[0] for call in bench.live] == [0.0, 0.25, 0.5]
    t_s, sample, target, overruns = bench.live[1]
    assert sample == scripted_sample(26)
    assert target == pytest.approx(4.25)
    assert overruns == 0


def test_kept_signals_are_what_the_rows_recorded():
    bench = Bench(ScriptedStep(u_kpa=300.0), keep_signals=True)
    bench.run(3)
    data = bench.tick.trial_data(None, None, {"a": 1})
    np.testing.assert_allclose(data.t_s, [0.0, 0.01, 0.02], atol=1e-12)
    np.testing.assert_array_equal(data.u_kpa, [50.0, 50.0, 50.0])  # the clamped command
    np.testing.assert_array_equal(data.theta_deg, [2.5, 3.0, 3.5])
    assert data.results == {"a": 1}
    assert data.emg_mv is None


def test_nothing_is_kept_in_memory_unless_asked():
    bench = Bench(ScriptedStep())
    bench.run(3)
    data = bench.tick.trial_data(None, None, {})
    assert (data.t_s.size, data.u_kpa.size, data.theta_deg.size) == (0, 0, 0)
    assert data.emg_mv is None


class WallClockLike(SimClock):
    """A SimClock that says it is the wall clock (``realtime``), as a RealClock does."""

    realtime = True


def test_tick_on_a_real_clock_reads_the_emg_block_of_each_tick():
    clock = WallClockLike()
    source = CounterEMG([10, 10, 10]).start()
    recorder = EMGRecorder(source, BlockList(), clock, keep=True)
    bench = Bench(ScriptedStep(), clock=clock, emg=recorder)
    bench.run(3)
    assert recorder.rows == 30
    np.testing.assert_array_equal(bench.tick.trial_data(None, None, {}).emg_mv, counter_values(0, 30))


def test_tick_on_a_virtual_clock_reads_the_emg_every_tenth_of_a_second():
    clock = SimClock()
    source = CounterEMG([100, 100, 100]).start()
    written = BlockList()
    recorder = EMGRecorder(source, written, clock, keep=True)
    bench = Bench(ScriptedStep(), clock=clock, emg=recorder)
    assert bench.tick.emg_every == round(VIRTUAL_EMG_READ_S * RATE_HZ) == 10
    bench.run(21)  # reads at ticks 0, 10 and 20
    assert [block.shape[0] for block in written] == [100, 100, 100]
    np.testing.assert_array_equal(bench.tick.trial_data(None, None, {}).emg_mv, counter_values(0, 300))


def test_tick_on_the_simulated_rig_records_its_sensors_and_sends_the_command():
    clock = SimClock()
    rig = make_rig("simulated", participant_id="TICK01", time_source=clock.now).open()
    step = ExcitationStep(0.5, lambda t_s: 30.0, {"kind": "constant"})
    bench = Bench(step, limiter=PressureLimiter(100.0, 100.0, 200.0), rig=rig, clock=clock)
    stats = run_fixed_rate(clock, RATE_HZ, bench.tick, max_ticks=50, t0=0.0)
    kin = pd.DataFrame(bench.rows, columns=list(KIN_COLUMNS))
    assert stats.ticks == len(kin) == 50
    np.testing.assert_allclose(kin["t"], np.arange(50) / RATE_HZ, atol=1e-12)
    assert np.all(np.diff(kin["seq"]) > 0)
    assert (kin["p_flex_cmd_kpa"] == 30.0).all()
    assert (kin["p_ext_cmd_kpa"] == 0.0).all()
    assert rig.last_command_kpa == (30.0, 0.0)
    counts = kin["theta_deg"] / ENCODER_STEP_DEG
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)  # 14-bit encoder steps
    assert kin["theta_deg"].iloc[-1] - kin["theta_deg"].iloc[0] > 5.0  # 30 kPa flexes the wrist


# ------------------------------------------------------------------ EMGRecorder


def record_blocks(block_sizes: list[int], latencies_s: list[float], *, keep: bool = False,
                  drift: float = 0.0, t_dev0_s: float = 5.0):
    """Feed the recorder blocks whose last sample ``i`` was taken at ``t_dev0 + i (1 + drift) / rate``
    and arrived ``latency`` later; the loop's ``t0`` is ``t_dev0``. Returns recorder and written blocks."""
    clock = SimClock(t_dev0_s)
    source = CounterEMG(block_sizes).start()
    written = BlockList()
    recorder = EMGRecorder(source, written, clock, keep=keep)
    last = -1
    for n, latency in zip(block_sizes, latencies_s, strict=True):
        last += n
        clock.sleep_until(t_dev0_s + last * (1.0 + drift) / EMG_RATE_HZ + latency)
        recorder.read(t_dev0_s)
    return recorder, written


def test_emg_times_come_from_the_device_counter_not_from_arrival():
    # the fastest packet (2 ms) fixes the map; later, slower packets do not move the times
    recorder, written = record_blocks([10, 3, 25, 7], [0.002, 0.009, 0.004, 0.002])
    times = np.concatenate([block[:, 0] for block in written])
    np.testing.assert_allclose(times, 0.002 + np.arange(45) / EMG_RATE_HZ, atol=1e-9)
    assert recorder.last_t == pytest.approx(times[-1])


def test_emg_times_stay_increasing_when_a_faster_packet_moves_the_map_back():
    recorder, written = record_blocks([10, 20], [0.006, 0.001])
    first, second = (block[:, 0] for block in written)
    np.testing.assert_allclose(first, 0.006 + np.arange(10) / EMG_RATE_HZ, atol=1e-9)
    naive = 0.001 + np.arange(10, 30) / EMG_RATE_HZ  # the moved map: 5 ms earlier
    floor = first[-1] + 0.1 / EMG_RATE_HZ * np.arange(1, 21)
    np.testing.assert_allclose(second, np.maximum(naive, floor), atol=1e-9)
    assert second[0] > first[-1]
    assert second[-1] == pytest.approx(naive[-1], abs=1e-9)  # caught up with the map by the block's end


@settings(max_examples=40, deadline=None)
@given(blocks=st.lists(st.tuples(st.integers(0, 40), st.floats(0.0, 0.01)), min_size=1, max_size=300),
       drift=st.floats(-0.01, 0.01))
def test_emg_times_strictly_increase_through_refits(blocks, drift):
    sizes = [n for n, _ in blocks]
    recorder, written = record_blocks(sizes, [latency for _, latency in blocks], drift=drift)
    times = np.concatenate([block[:, 0] for block in written]) if written else np.empty(0)
    assert recorder.rows == sum(sizes) == times.size
    assert np.all(np.diff(times) > 0)


def test_emg_times_stay_increasing_when_a_refit_moves_the_map_back():
    rng = np.random.default_rng(1)  # 300 jittery reads over ~6 s: refits at reads 100, 200, 300
    sizes = rng.integers(1, 40, size=300).tolist()
    recorder, written = record_blocks(sizes, rng.uniform(0.0, 0.01, size=300).tolist(), drift=0.005)
    gaps = np.array([b[0, 0] - a[-1, 0] for a, b in zip(written, written[1:], strict=False)])
    assert np.any(np.isclose(gaps, 0.1 / EMG_RATE_HZ, rtol=0, atol=1e-12))  # a block pushed past the last time
    times = np.concatenate([block[:, 0] for block in written])
    assert times.size == recorder.rows == sum(sizes)
    assert np.all(np.diff(times) > 0)


def test_emg_rows_carry_the_device_values_and_are_counted():
    recorder, written = record_blocks([4, 0, 6], [0.001, 0.001, 0.001])
    assert [block.shape for block in written] == [(4, 5), (6, 5)]  # an empty read writes nothing
    rows = np.vstack(written)
    np.testing.assert_array_equal(rows[:, 3:], counter_values(0, 10))
    assert recorder.rows == 10


def test_drain_records_nothing_taken_after_the_last_tick():
    clock = SimClock(5.0)
    written = BlockList()
    recorder = EMGRecorder(CounterEMG([40]).start(), written, clock, keep=True)
    clock.sleep_until(5.0 + 39 / EMG_RATE_HZ + 0.001)  # 40 samples, the last one taken 1 ms ago
    end_s = 20 / EMG_RATE_HZ  # the trial's last tick
    recorder.drain(5.0, end_s, wait_s=0.0)
    times = 0.001 + np.arange(40) / EMG_RATE_HZ  # the fastest (only) packet fixes the map
    kept = int(np.sum(times <= end_s + 0.5 / EMG_RATE_HZ))
    assert recorder.rows == kept == np.vstack(written).shape[0] == recorder.kept_mv().shape[0]
    assert np.vstack(written)[-1, 0] <= end_s + 0.5 / EMG_RATE_HZ


def test_emg_rows_carry_the_device_index_and_time_beside_the_mapped_time():
    recorder, written = record_blocks([4, 0, 6], [0.001, 0.001, 0.001])
    rows = np.vstack(written)
    np.testing.assert_array_equal(rows[:, 1], np.arange(10))  # sample_index
    np.testing.assert_allclose(rows[:, 2], np.arange(10) / EMG_RATE_HZ, rtol=0, atol=1e-12)  # source_time_s
    rule = recorder.clock(5.0)  # the loop t0 of record_blocks
    assert rule["kind"] == "device_counter"
    # the recorded rule gives back every row's t from its source time
    np.testing.assert_allclose(rule["offset_s"] + rule["drift"] * rows[:, 2], rows[:, 0], rtol=0, atol=1e-9)


@pytest.mark.parametrize("keep", [True, False])
def test_emg_blocks_are_kept_in_memory_only_when_asked(keep):
    recorder, written = record_blocks([4, 6], [0.001, 0.002], keep=keep)
    kept = recorder.kept_mv()
    if keep:
        np.testing.assert_array_equal(kept, counter_values(0, 10))
    else:
        assert kept is None
    assert sum(len(block) for block in written) == 10


def test_emg_recorder_before_any_sample():
    recorder, written = record_blocks([0], [0.0], keep=True)
    assert (recorder.rows, len(written), recorder.last_t) == (0, 0, -math.inf)


# ------------------------------------------------------------------ run_finalize


def finalize_case(returns=None, raises: BaseException | None = None):
    """A finalize that records the results it saw, then returns ``returns`` or raises ``raises``."""
    seen: list[dict] = []

    def finalize(data: TrialData):
        seen.append(dict(data.results))
        if raises is not None:
            raise raises
        return returns

    return finalize, seen, TrialData(record=None, writer=None, results={"a": 1})


def test_finalize_is_skipped_for_an_aborted_trial():
    finalize, seen, data = finalize_case({"b": 2})
    end = TrialEnd("aborted", "safety: rig reported pressure_fault")
    run_finalize(finalize, data, end)
    assert seen == []
    assert data.results == {"a": 1}
    assert (end.status, end.reason) == ("aborted", "safety: rig reported pressure_fault")


def test_no_finalize_leaves_the_trial_as_it_is():
    data = TrialData(record=None, writer=None, results={"a": 1})
    end = TrialEnd()
    run_finalize(None, data, end)
    assert data.results == {"a": 1}
    assert (end.status, end.reason) == ("complete", "completed")


@pytest.mark.parametrize(("returns", "results"), [({"b": 2, "a": 3}, {"a": 3, "b": 2}), (None, {"a": 1})])
def test_finalize_results_are_merged_into_the_trial_results(returns, results):
    finalize, seen, data = finalize_case(returns)
    end = TrialEnd()
    run_finalize(finalize, data, end)
    assert seen == [{"a": 1}]
    assert data.results == results
    assert end.status == "complete"


def test_trial_aborted_in_finalize_ends_the_trial_aborted_with_its_reason():
    finalize, _, data = finalize_case(raises=TrialAborted("operator rejected the pressure range"))
    end = TrialEnd()
    run_finalize(finalize, data, end)
    assert (end.status, end.reason) == ("aborted", "operator rejected the pressure range")
    assert data.results == {"a": 1}


def test_other_errors_in_finalize_propagate():
    finalize, _, data = finalize_case(raises=ValueError("fit diverged"))
    end = TrialEnd()
    with pytest.raises(ValueError, match="fit diverged"):
        run_finalize(finalize, data, end)
    assert end.status == "complete"


# ------------------------------------------------------------------ build_sidecar

PLANNED = PlannedTrial(index=2, block_id="track", kind="tracking", condition="none", parameter_value=0.5,
                       parameter_unit="hz", repetition=2, planned_duration_s=3.0,
                       details={"amplitude_deg": 20.0})


def sidecar_of(bench: Bench, end: TrialEnd, **overrides):
    record = TrialRecord(**PLANNED.model_dump(), status="running", folder="trials/002_track_none_0.5hz")
    kwargs = dict(started_at="2026-12-12T11:00:00+01:00", simulated=True, rate_hz=RATE_HZ, emg_rate_hz=None,
                  step=bench.step, results={"u_kpa": 12.0}, controller=None, segments=None,
                  rig_link={"frames_rx": 3, "crc_errors": 0})
    kwargs.update(overrides)
    return build_sidecar(record, bench.tick, end, **kwargs)


def test_sidecar_from_tick_counts_without_loop_stats():
    bench = Bench(ScriptedStep())
    bench.tick(0, 0.0)
    bench.clock.sleep_until(0.03)
    bench.tick(1, 0.01)  # two periods late: an overrun
    sidecar = sidecar_of(bench, TrialEnd())
    assert sidecar.trial == PLANNED
    assert (sidecar.status, sidecar.end_reason, sidecar.simulated) == ("complete", "completed", True)
    assert sidecar.duration_s == pytest.approx(0.04, abs=1e-9)  # last t + one period
    assert (sidecar.samples_kin, sidecar.samples_emg) == (2, 0)
    assert sidecar.loop_timing == LoopTiming(ticks=2, overruns=1)
    assert (sidecar.loop_rate_hz, sidecar.emg_rate_hz) == (RATE_HZ, None)
    assert sidecar.rig_link == {"frames_rx": 3, "crc_errors": 0}
    assert sidecar.units == KIN_UNITS
    assert sidecar.reference == {"kind": "constant", "u_kpa": 12.0}
    assert (sidecar.results, sidecar.controller, sidecar.segments) == ({"u_kpa": 12.0}, {}, [])
    assert sidecar.started_at == "2026-12-12T11:00:00+01:00"
    assert sidecar.ended_at is not None


def test_sidecar_loop_timing_from_loop_stats_and_the_end():
    bench = Bench(ScriptedStep())
    bench.run(3)
    stats = LoopStats(ticks=3, overruns=0, skipped=0, lateness_s=np.array([0.0, 0.001, 0.003]),
                      period_s=np.array([0.010, 0.012]))
    end = TrialEnd("aborted", "safety: link lost", stats)
    sidecar = sidecar_of(bench, end, controller={"law": "none", "alpha": 0.3},
                         segments=[{"name": "loop1", "t_start_s": 0.0, "t_end_s": 0.02}])
    timing = sidecar.loop_timing
    assert (timing.ticks, timing.overruns) == (3, 0)
    assert timing.period_mean_s == pytest.approx(0.011)
    assert timing.period_std_s == pytest.approx(0.001)
    assert timing.lateness_max_s == pytest.approx(0.003)
    assert timing.lateness_p50_s == pytest.approx(0.001)
    assert (sidecar.status, sidecar.end_reason) == ("aborted", "safety: link lost")
    assert sidecar.duration_s == pytest.approx(0.03, abs=1e-9)
    assert sidecar.controller == {"law": "none", "alpha": 0.3}
    assert [s.name for s in sidecar.segments] == ["loop1"]


def test_sidecar_of_a_trial_without_ticks():
    clock = SimClock()
    recorder = EMGRecorder(CounterEMG([]).start(), BlockList(), clock, keep=False)
    bench = Bench(ScriptedStep(), clock=clock, emg=recorder)
    sidecar = sidecar_of(bench, TrialEnd(), emg_rate_hz=EMG_RATE_HZ)
    assert sidecar.duration_s == 0.0
    assert (sidecar.samples_kin, sidecar.samples_emg) == (0, 0)
    assert sidecar.emg_rate_hz == EMG_RATE_HZ


def test_sidecar_counts_the_emg_rows():
    clock = WallClockLike()
    recorder = EMGRecorder(CounterEMG([7, 5]).start(), BlockList(), clock, keep=False)
    bench = Bench(ScriptedStep(), clock=clock, emg=recorder)
    bench.run(2)
    assert sidecar_of(bench, TrialEnd()).samples_emg == 12


# ------------------------------------------------------------------ TrialRunner.run

PROTOCOL = {"study_id": "trialtest", "version": "1", "emg": {"channels": EMG_CHANNELS, "rate_hz": EMG_RATE_HZ},
            "blocks": [{"kind": "rest", "id": "rest1", "duration_s": 0.5}]}


class Watcher(RunObserver):
    """Records the runner's hooks."""

    def __init__(self) -> None:
        self.events: list[tuple] = []
        self.live_status: list = []

    def trial_started(self, index: int, n_trials: int, label: str, planned_s: float) -> None:
        self.events.append(("started", index, n_trials, label, planned_s))

    def live(self, status) -> None:
        self.live_status.append(status)

    def trial_finished(self, index: int, status: str, reason: str | None) -> None:
        self.events.append(("finished", index, status, reason))


@dataclass
class Session:
    """A one-trial session in ``data_dir`` and a runner on ``rig`` (and ``emg``) with ``clock``."""

    data_dir: Path
    rig: Rig
    clock: SimClock
    emg: EMGSource | None = None
    watcher: Watcher = field(default_factory=Watcher)

    def __post_init__(self) -> None:
        plan = [PlannedTrial(index=1, block_id="rest1", kind="rest", planned_duration_s=0.5,
                             details={"rest_after_s": 2.0})]
        self.store = SessionStore.create(
            self.data_dir, protocol_bytes=yaml.safe_dump(PROTOCOL).encode(), plan=plan, participant_id="P07",
            seed=7, protocol=Protocol.model_validate(PROTOCOL), simulated=True,
            software_version="0.1.0")
        self.runner = TrialRunner(store=self.store, rig=self.rig, emg=self.emg, clock=self.clock,
                                  rate_hz=RATE_HZ, display=Screen(), observer=self.watcher, simulated=True,
                                  n_trials=1, session_total_s=2.5)

    @property
    def record(self) -> TrialRecord:
        return self.store.manifest.trials[0]

    def file(self, name: str) -> Path:
        return self.store.path / self.record.folder / name

    def kin(self) -> pd.DataFrame:
        return pd.read_csv(self.file(KIN_FILE), sep="\t")

    def trial_json(self) -> dict:
        return json.loads(self.file(SIDECAR_FILE).read_text())


def simulated_session(tmp_path: Path) -> Session:
    clock = SimClock()
    rig = make_rig("simulated", participant_id="P07", time_source=clock.now, emg_channels=EMG_CHANNELS,
                   emg_rate_hz=EMG_RATE_HZ).open()
    return Session(tmp_path, rig, clock, emg=make_emg("simulated", rig=rig))


def test_complete_trial_returns_its_sidecar_and_the_manifest_marks_it_complete(tmp_path):
    session = simulated_session(tmp_path)
    step = ExcitationStep(0.5, lambda t_s: 20.0, {"kind": "constant"})
    sidecar = session.runner.run(session.record, step, PressureLimiter(100.0, 100.0, 200.0),
                                 finalize=lambda data: {"theta_end_deg": float(data.theta_deg[-1])},
                                 keep_signals=True)
    assert (sidecar.status, sidecar.end_reason) == ("complete", "completed")
    assert (session.record.status, session.record.end_reason) == ("complete", "completed")
    assert set(session.record.files) == {KIN_FILE, EMG_FILE, SIDECAR_FILE}
    kin = session.kin()
    assert tuple(kin.columns) == KIN_COLUMNS
    assert sidecar.samples_kin == len(kin) == 50
    assert sidecar.duration_s == pytest.approx(0.5)
    emg = pd.read_csv(session.file(EMG_FILE), sep="\t")
    assert sidecar.samples_emg == len(emg)
    assert len(emg) > 0
    assert np.all(np.diff(emg["t"]) > 0)
    assert sidecar.results["theta_end_deg"] == pytest.approx(kin["theta_deg"].iloc[-1], abs=1e-4)
    assert sidecar.results["pressure_clamped_ticks"] == 0
    on_disk = session.trial_json()
    assert (on_disk["status"], on_disk["samples_kin"], on_disk["samples_emg"]) == ("complete", 50, len(emg))
    assert session.rig.last_command_kpa == (0.0, 0.0)  # vented after the trial


def test_complete_trial_reports_to_the_observer_and_counts_session_time(tmp_path):
    session = simulated_session(tmp_path)
    session.runner.run(session.record, ScriptedStep(0.5, 250.0), PressureLimiter(30.0, 30.0, 200.0))
    assert session.watcher.events == [("started", 1, 1, "001_rest1", 0.5), ("finished", 1, "complete", "completed")]
    assert [status.t_s for status in session.watcher.live_status] == pytest.approx([0.0, 0.25])
    assert session.watcher.live_status[1].session_done_s == pytest.approx(0.25)
    assert session.runner.session_done_s == pytest.approx(2.5)  # planned 0.5 s + rest after 2 s
    assert session.trial_json()["results"] == {"u_kpa": 250.0, "pressure_clamped_ticks": 50}


def aborted_reason(session: Session, step: Step) -> str:
    """Run ``step`` as the session's trial; the reason of the TrialAborted it must raise."""
    try:
        session.runner.run(session.record, step, PressureLimiter(50.0, 50.0, 200.0))
    except TrialAborted as stopped:
        return stopped.reason
    except KeyboardInterrupt:
        pytest.fail("Ctrl-C escaped the runner instead of ending the trial aborted")
    pytest.fail("the trial ended without TrialAborted")


@pytest.mark.parametrize(("rig_options", "step_options", "rows", "reason"), [
    ({"fail_after": 7}, {}, 7, "safety: link lost"),
    ({}, {"fault_at_s": 0.05}, 5, "safety: control law received a non-finite angle or target"),
    ({}, {"raises": KeyboardInterrupt(), "raise_at_s": 0.03}, 3, OPERATOR_ABORT),
], ids=["rig-read-fails", "law-fault", "ctrl-c"])
def test_a_stop_in_the_loop_vents_keeps_the_rows_and_records_an_aborted_trial(tmp_path, rig_options,
                                                                              step_options, rows, reason):
    session = Session(tmp_path, ScriptedRig(**rig_options).open(), SimClock())
    step = ScriptedStep(1.0, 12.0, **step_options)
    assert aborted_reason(session, step) == reason
    assert (session.record.status, session.record.end_reason) == ("aborted", reason)
    assert session.kin()["seq"].tolist() == list(range(1, rows + 1))
    on_disk = session.trial_json()
    assert (on_disk["status"], on_disk["end_reason"], on_disk["samples_kin"]) == ("aborted", reason, rows)
    assert on_disk["duration_s"] == pytest.approx(rows * PERIOD_S)
    log = session.rig.log
    last_command = max(i for i, entry in enumerate(log) if entry[0] == "command")
    after = [entry for entry in log[last_command + 1:] if entry[0] != "cue" or math.isnan(entry[1])]
    assert after[0] == ("vent",)  # the first rig call once the loop stops (a faulted tick's cue aside)
    assert log[-1][::2] == ("cue", ParticipantTask.REST)  # then the participant is told to rest
    assert session.rig.last_command_kpa == (0.0, 0.0)
    assert session.watcher.events[-1] == ("finished", 1, "aborted", reason)
    assert step.closed_at_s == pytest.approx((rows - 1) * PERIOD_S)


def test_a_bug_in_the_loop_is_recorded_as_an_abort_and_raised(tmp_path):
    session = Session(tmp_path, ScriptedRig().open(), SimClock())
    step = ScriptedStep(raises=ZeroDivisionError("float division by zero"), raise_at_s=0.02)
    with pytest.raises(ZeroDivisionError):
        session.runner.run(session.record, step, PressureLimiter(50.0, 50.0, 200.0))
    reason = "ZeroDivisionError: float division by zero"
    assert (session.record.status, session.record.end_reason) == ("aborted", reason)
    assert len(session.kin()) == 2
    assert session.rig.last_command_kpa == (0.0, 0.0)
    assert session.watcher.events[-1] == ("finished", 1, "aborted", reason)


def test_trial_aborted_in_finalize_records_the_trial_aborted_with_its_rows(tmp_path):
    session = Session(tmp_path, ScriptedRig().open(), SimClock())

    def finalize(data: TrialData):
        raise TrialAborted("identification failed")

    with pytest.raises(TrialAborted, match="identification failed"):
        session.runner.run(session.record, ScriptedStep(0.2), PressureLimiter(50.0, 50.0, 200.0),
                           finalize=finalize)
    assert (session.record.status, session.record.end_reason) == ("aborted", "identification failed")
    assert session.trial_json()["samples_kin"] == len(session.kin()) == 20


def test_link_counters_cover_this_trial_only(tmp_path):
    rig = ScriptedRig().open()
    rig.read()
    rig.read()  # reads before the trial: not this trial's
    session = Session(tmp_path, rig, SimClock())
    sidecar = session.runner.run(session.record, ScriptedStep(0.1), PressureLimiter(50.0, 50.0, 200.0))
    assert sidecar.rig_link == {"frames_rx": 10}


class StartInterrupted(Watcher):
    def trial_started(self, index: int, n_trials: int, label: str, planned_s: float) -> None:
        raise KeyboardInterrupt


def test_ctrl_c_while_the_trial_is_announced_still_ends_the_trial(tmp_path):
    session = Session(tmp_path, ScriptedRig().open(), SimClock(), watcher=StartInterrupted())
    with pytest.raises(KeyboardInterrupt):
        session.runner.run(session.record, ScriptedStep(0.1), PressureLimiter(50.0, 50.0, 200.0))
    assert (session.record.status, session.record.end_reason) == ("aborted", OPERATOR_ABORT)


def test_an_aborted_dry_run_trial_keeps_the_emg_up_to_its_last_tick(tmp_path):
    # read every 10 ticks on a virtual clock: a Ctrl-C at tick 25 must not lose ticks 20-25's EMG
    session = simulated_session(tmp_path)
    step = ScriptedStep(1.0, 12.0, raises=KeyboardInterrupt(), raise_at_s=0.25)
    assert aborted_reason(session, step) == OPERATOR_ABORT
    emg = pd.read_csv(session.file(EMG_FILE), sep="\t")
    last_tick_s = float(session.kin()["t"].iloc[-1])
    # up to the last recorded tick at least, and at most the aborting tick's read (one tick on)
    assert last_tick_s - 1.5 / EMG_RATE_HZ <= emg["t"].iloc[-1] <= last_tick_s + PERIOD_S + 1.5 / EMG_RATE_HZ
    np.testing.assert_array_equal(np.diff(emg["sample_index"]), 1)
