"""Per-trial metrics on synthetic trials whose answers are known from how they were generated."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from fixtures import (
    LOOP_RATE_HZ,
    TrialSpec,
    emg_frame,
    kin_frame,
    reaching_kin,
    tracking_kin,
    write_session,
)

from analysis.columns import ID_COLUMNS, METRIC_COLUMNS
from analysis.errors import AnalysisError
from analysis.metrics import (
    TABLE_COLUMNS,
    TRANSIENT_FRACTION,
    metrics_table,
    trajectory_name,
    trial_metrics,
)
from analysis.sessions import load_sessions
from data_schema.channels import MUSCLES
from data_schema.session import PlannedTrial

MVC = {"FCU": 0.5, "FCR": 0.4, "ECU": 0.45, "ECR": 0.35}


def _planned(index: int, kind: str, condition: str | None, value: float | None, unit: str | None,
             repetition: int = 1, block: str = "b") -> PlannedTrial:
    details = {"amplitude_deg": 20.0} if unit else {}
    return PlannedTrial(index=index, block_id=block, kind=kind, condition=condition, parameter_value=value,
                        parameter_unit=unit, repetition=repetition, planned_duration_s=10.0, details=details)


def _sine_spec(index: int, freq: float, condition: str = "D3", **kin) -> TrialSpec:
    duration = kin.pop("duration_s", 10.0)
    return TrialSpec(planned=_planned(index, "feedforward_tracking", condition, freq, "hz"),
                     kin=tracking_kin("sine", freq, duration, **kin),
                     reference={"kind": "sine", "amplitude_deg": 20.0, "frequency_hz": freq}, emg_rate_hz=None)


def _triangle_spec(index: int, speed: float, condition: str = "none", repetition: int = 1, emg=None, **kin) -> TrialSpec:
    duration = kin.pop("duration_s", 20.0)
    return TrialSpec(planned=_planned(index, "assisted_tracking", condition, speed, "dps", repetition),
                     kin=tracking_kin("triangle", speed, duration, **kin), emg=emg,
                     reference={"kind": "triangle", "amplitude_deg": 20.0, "speed_dps": speed})


def _load(tmp_path, trials, **session):
    write_session(tmp_path, study_id="s", participant_id="01", trials=trials, **session)
    sessions, _ = load_sessions(tmp_path)
    return sessions[0]


def _metrics(tmp_path, spec, mvc=None, **session):
    session = _load(tmp_path, [spec], mvc_mv=mvc, **session)
    return trial_metrics(session.trials[0], mvc), session.trials[0]


def test_known_lag_gives_normalised_lag(tmp_path):
    values, trial = _metrics(tmp_path, _sine_spec(1, 1.0, lag_s=0.12))
    assert values["lag_norm"] == pytest.approx(0.12 / 1.0, abs=0.002)
    assert trajectory_name(trial) == "sine_1.0Hz"


def test_lag_of_triangle_normalised_by_its_period(tmp_path):
    values, trial = _metrics(tmp_path, _triangle_spec(1, 40.0, lag_s=0.3))
    assert values["lag_norm"] == pytest.approx(0.3 / 2.0, abs=0.002)  # period 4 A / v = 2 s
    assert trajectory_name(trial) == "triangle_40dps"


def test_nrmse_and_tracking_rmse_of_known_offset(tmp_path):
    values, _ = _metrics(tmp_path, _sine_spec(1, 0.1, offset_deg=2.0, duration_s=30.0))
    # quantisation of 0.022 deg adds at most a few thousandths of a degree
    assert values["tracking_rmse_deg"] == pytest.approx(2.0, abs=0.01)
    assert values["nrmse"] == pytest.approx(2.0 / 40.0, abs=3e-4)
    assert values["lag_norm"] == pytest.approx(0.0, abs=1e-3)


def test_start_transient_is_discarded(tmp_path):
    """An error only in the first 10 % of the trial does not reach the tracking metrics."""
    duration = 10.0
    kin = tracking_kin("sine", 1.0, duration)
    early = kin["t"] < TRANSIENT_FRACTION * duration * 0.9
    kin.loc[early, "theta_deg"] += 15.0
    spec = TrialSpec(planned=_planned(1, "feedforward_tracking", "S1", 1.0, "hz"), kin=kin,
                     reference={"kind": "sine", "amplitude_deg": 20.0, "frequency_hz": 1.0}, emg_rate_hz=None)
    values, _ = _metrics(tmp_path, spec)
    assert values["tracking_rmse_deg"] < 0.01
    assert values["nrmse"] < 1e-3


def test_torque_mean_absolute_of_sinusoid(tmp_path):
    values, _ = _metrics(tmp_path, _triangle_spec(1, 8.0, torque_amp_nm=0.6, duration_s=40.0))
    # the window after the 10 % transient holds 3.6 periods of the 0.1 Hz torque
    t = np.arange(int(40.0 * LOOP_RATE_HZ)) / LOOP_RATE_HZ
    keep = t >= 0.1 * t[-1]
    expected = np.mean(np.abs(0.6 * np.sin(2 * np.pi * 0.1 * t[keep])))
    assert values["torque_mean_abs_nm"] == pytest.approx(expected, rel=1e-4)
    assert expected == pytest.approx(2 * 0.6 / np.pi, rel=0.02)


def test_emg_as_fraction_of_mvc(tmp_path):
    levels = {"FCU": 0.1, "FCR": 0.2, "ECU": 0.09, "ECR": 0.07}
    spec = _triangle_spec(1, 40.0, duration_s=10.0, emg=emg_frame(10.0, levels, seed=1))
    values, _ = _metrics(tmp_path, spec, mvc=MVC)
    for muscle in MUSCLES:
        assert values[f"emg_{muscle}"] == pytest.approx(levels[muscle] / MVC[muscle], rel=0.01)


def test_acceleration_of_known_sinusoid(tmp_path):
    """theta = 20 sin(2 pi 0.5 t): mean |theta''| = 2 A w^2 / pi (encoder quantisation adds little)."""
    spec = _sine_spec(1, 0.5, duration_s=20.0)
    values, _ = _metrics(tmp_path, spec)
    w = 2 * np.pi * 0.5
    assert values["accel_mean_abs_deg_s2"] == pytest.approx(2 * 20.0 * w**2 / np.pi, rel=0.02)


def test_acceleration_of_parabola(tmp_path):
    t = np.arange(1000) / LOOP_RATE_HZ
    theta = 1.5 * t**2
    kin = kin_frame(t, np.full(t.size, np.nan), theta)
    spec = TrialSpec(planned=_planned(1, "target_reaching", "none", None, None), kin=kin,
                     reference={"kind": "targets"}, results={"finish_time_s": 9.5})
    values, _ = _metrics(tmp_path, spec)
    # kin.tsv keeps six significant digits (the runner's %.6g): 1e-3 deg steps at 150 deg
    assert values["accel_mean_abs_deg_s2"] == pytest.approx(3.0, rel=5e-3)


def test_reaching_finish_time_from_results_and_metrics_that_do_not_apply(tmp_path):
    kin = reaching_kin([10.0, -10.0, 0.0], hold_s=2.0, torque_amp_nm=0.2)
    spec = TrialSpec(planned=_planned(1, "target_reaching", "static", None, None), kin=kin,
                     reference={"kind": "targets", "targets_deg": [10.0, -10.0, 0.0]},
                     results={"finish_time_s": 5.87, "targets": []})
    values, trial = _metrics(tmp_path, spec)
    assert values["finish_time_s"] == 5.87
    assert math.isnan(values["nrmse"]) and math.isnan(values["lag_norm"])
    assert all(math.isnan(values[f"emg_{m}"]) for m in MUSCLES)  # no emg.tsv: empty, not zero
    target, theta = kin["target_deg"].to_numpy(), kin["theta_deg"].to_numpy()
    assert values["tracking_rmse_deg"] == pytest.approx(np.sqrt(np.mean((theta - target) ** 2)), rel=1e-5)
    assert trajectory_name(trial) == "reaching"


def test_reaching_without_finish_time_leaves_it_empty(tmp_path):
    spec = TrialSpec(planned=_planned(1, "target_reaching", "none", None, None), kin=reaching_kin([5.0, 0.0]),
                     reference={"kind": "targets"}, results={"finish_time_s": None})
    values, _ = _metrics(tmp_path, spec)
    assert math.isnan(values["finish_time_s"])


def test_table_rows_columns_trial_numbers_and_sorting(tmp_path):
    trials = [
        TrialSpec(planned=_planned(1, "calibration", None, None, None),
                  kin=kin_frame(np.arange(500) / 100, np.full(500, np.nan), np.zeros(500)), emg_rate_hz=None),
        _triangle_spec(2, 8.0, "static", 1, duration_s=10.0),
        _triangle_spec(3, 8.0, "none", 1, duration_s=10.0),
        _triangle_spec(4, 8.0, "static", 2, duration_s=10.0),
        _triangle_spec(5, 40.0, "static", 1, duration_s=10.0),
        _triangle_spec(6, 8.0, "static", 3, duration_s=10.0),
    ]
    session = _load(tmp_path, trials)
    table = metrics_table([session])
    frame = table.frame
    assert list(frame.columns) == list(TABLE_COLUMNS)
    assert list(frame.columns[: len(ID_COLUMNS)]) == list(ID_COLUMNS)
    assert len(frame) == 5  # calibration is not a metric row
    static8 = frame.loc[(frame["trajectory"] == "triangle_8dps") & (frame["condition"] == "static")]
    assert static8["trial"].tolist() == [1, 2, 3]
    assert static8["trial_index"].tolist() == [2, 4, 6]
    assert frame.loc[frame["condition"] == "none", "trial"].tolist() == [1]
    assert frame["finish_time_s"].isna().all()
    assert not frame["simulated"].any()
    assert set(frame["source"]) == {session.rel}
    for _, row in frame.iterrows():
        assert table.trial_for(row).sidecar.trial.index == row["trial_index"]
    expected = frame.sort_values(list(ID_COLUMNS), kind="mergesort").reset_index(drop=True)
    pd.testing.assert_frame_equal(frame.drop(columns=["trial_index"]), expected.drop(columns=["trial_index"]))


def test_trial_with_bad_stream_is_excluded_with_reason(tmp_path):
    good = _triangle_spec(1, 8.0, duration_s=10.0)
    bad = _triangle_spec(2, 40.0, duration_s=10.0)
    session = _load(tmp_path, [good, bad])
    kin_path = session.trials[1].folder / "kin.tsv"
    kin_path.write_text(kin_path.read_text().replace("\t", "\tx", 5))
    table = metrics_table([session])
    assert len(table.frame) == 1
    (excluded,) = [e for e in table.exclusions if e.level == "trial"]
    assert "sha256" in excluded.reason and excluded.path.endswith("002_b_none_40dps")


def test_missing_mvc_leaves_emg_empty_and_is_reported(tmp_path):
    spec = _triangle_spec(1, 40.0, duration_s=5.0, emg=emg_frame(5.0, {m: 0.1 for m in MUSCLES}))
    session = _load(tmp_path, [spec], mvc_mv=None)
    table = metrics_table([session])
    row = table.frame.iloc[0]
    assert all(math.isnan(row[f"emg_{m}"]) for m in MUSCLES)
    assert math.isfinite(row["torque_mean_abs_nm"])
    assert any(e.level == "metric" and "no MVC" in e.reason for e in table.exclusions)
    assert table.mvc_sources[session.rel] == "none"


def test_metric_columns_are_the_shared_ones():
    assert list(TABLE_COLUMNS[len(ID_COLUMNS): len(ID_COLUMNS) + len(METRIC_COLUMNS)]) == list(METRIC_COLUMNS)


# --- self-selected reaching speed (Section V-A) ------------------------------------------

def _reaching_trace(speeds_dps, targets_deg, tolerance_deg=2.5, dwell_s=0.5, rate_hz=100.0):
    """A wrist moving at constant speed to each target, dwelling, then the next target appears."""
    t, theta, target = [], [], []
    now, position = 0.0, 0.0
    dt = 1.0 / rate_hz
    for speed, goal in zip(speeds_dps, targets_deg, strict=True):
        entered = None
        while True:
            t.append(now)
            theta.append(position)
            target.append(goal)
            if abs(position - goal) <= tolerance_deg and entered is None:
                entered = now
            if entered is not None and now - entered >= dwell_s:
                break
            step = min(speed * dt, abs(goal - position))
            position += step if goal > position else -step
            now += dt
        now += dt
    return np.array(t), np.array(theta), np.array(target)


def test_reach_speed_is_the_mean_speed_to_each_targets_band():
    from analysis.metrics import reach_speed_deg_s

    speeds = (20.0, 40.0, 10.0, 30.0)
    t, theta, target = _reaching_trace(speeds, (20.0, -10.0, 0.0, 10.0))
    assert reach_speed_deg_s(t, theta, target, 2.5) == pytest.approx(np.mean(speeds), rel=0.02)


def test_reach_speed_leaves_out_targets_already_reached_and_timeouts():
    from analysis.metrics import reach_speed_deg_s

    t, theta, target = _reaching_trace((20.0, 20.0), (20.0, 21.0))  # second target: already inside
    assert reach_speed_deg_s(t, theta, target, 2.5) == pytest.approx(20.0, rel=0.02)
    never = np.full_like(t, 30.0)
    assert np.isnan(reach_speed_deg_s(t, theta * 0.0, never, 2.5))  # wrist never moves: no reach timed
    assert np.isnan(reach_speed_deg_s(t[:1], theta[:1], target[:1], 2.5))


def test_an_emg_stream_without_activation_empties_only_the_emg_columns(tmp_path):
    """Review: an EMG stream shorter than the 300 ms window (or ending before the start transient)
    dropped the whole trial, torque, tracking error and acceleration with it."""
    spec = _triangle_spec(1, 40.0, duration_s=5.0, emg=emg_frame(0.2, {m: 0.1 for m in MUSCLES}))
    session = _load(tmp_path, [spec], mvc_mv=MVC)
    table = metrics_table([session])
    assert len(table.frame) == 1
    row = table.frame.iloc[0]
    assert all(math.isnan(row[f"emg_{m}"]) for m in MUSCLES)
    assert math.isfinite(row["torque_mean_abs_nm"]) and math.isfinite(row["accel_mean_abs_deg_s2"])
    (note,) = [e for e in table.exclusions if e.path.endswith("001_b_none_40dps")]
    assert note.level == "metric" and note.reason.startswith("EMG columns left empty: ")
    assert "300 ms" in note.reason
    with pytest.raises(AnalysisError, match="300 ms"):  # called alone, it still says so
        trial_metrics(session.trials[0], MVC)


def test_ticks_the_loop_skipped_do_not_change_acceleration_or_lag(tmp_path):
    """Review: after an overrun the loop drops deadlines, leaving gaps in t; the Savitzky-Golay filter
    and the cross-correlation assumed even sampling (1 % skipped ticks: +72 % acceleration)."""
    full = _triangle_spec(1, 8.0, duration_s=30.0, lag_s=0.2)
    whole, _ = _metrics(tmp_path / "whole", full)
    gappy = _triangle_spec(1, 8.0, duration_s=30.0, lag_s=0.2)
    rng = np.random.default_rng(3)
    skipped = rng.choice(np.arange(10, len(gappy.kin) - 10), size=len(gappy.kin) // 100, replace=False)
    gappy = TrialSpec(planned=gappy.planned, kin=gappy.kin.drop(index=gappy.kin.index[skipped]).reset_index(drop=True),
                      reference=gappy.reference, emg=gappy.emg)
    with_gaps, _ = _metrics(tmp_path / "gaps", gappy)
    assert with_gaps["accel_mean_abs_deg_s2"] == pytest.approx(whole["accel_mean_abs_deg_s2"], rel=0.02)
    assert with_gaps["lag_norm"] == pytest.approx(whole["lag_norm"], abs=1e-3)
