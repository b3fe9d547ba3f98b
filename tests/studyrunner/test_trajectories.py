"""Reference trajectories and the target-reaching state machine (Sections IV-A, V-A)."""
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from studyrunner.trajectories import TargetSequence, sine_deg, triangle_deg, triangle_period_s


def test_sine_matches_numpy():
    t = np.linspace(0, 10, 1001)
    ours = np.array([sine_deg(x, 20.0, 0.1) for x in t])
    np.testing.assert_allclose(ours, 20.0 * np.sin(2 * np.pi * 0.1 * t), atol=1e-12)


@pytest.mark.parametrize("speed", [8.0, 40.0, 80.0, 120.0])
def test_triangle_speed_amplitude_and_start(speed):
    amp = 20.0
    period = triangle_period_s(amp, speed)
    assert period == pytest.approx(80.0 / speed)
    dt = period / 4000
    t = np.arange(0, 2 * period, dt)
    y = np.array([triangle_deg(x, amp, speed) for x in t])
    assert y[0] == pytest.approx(0.0, abs=1e-9)
    assert y[1] > y[0]                                  # rises first
    assert y.max() == pytest.approx(amp, abs=speed * dt)
    assert y.min() == pytest.approx(-amp, abs=speed * dt)
    slopes = np.abs(np.diff(y) / dt)
    # constant speed everywhere except the samples that straddle a turning point
    assert np.mean(np.isclose(slopes, speed, rtol=1e-6)) > 0.99


def test_triangle_paper_frequencies():
    # Section V-A: 8 deg/s is 0.1 Hz and 120 deg/s is 1.5 Hz at 20 deg amplitude
    assert 1 / triangle_period_s(20, 8) == pytest.approx(0.1)
    assert 1 / triangle_period_s(20, 120) == pytest.approx(1.5)


def _run(seq, theta_of_t, rate=100.0, t_end=60.0):
    shown = []
    for k in range(int(t_end * rate)):
        t = k / rate
        target = seq.update(t, theta_of_t(t, seq))
        shown.append(target)
        if target is None:
            break
    return shown


def test_target_advances_only_after_dwell_inside_tolerance():
    seq = TargetSequence([10.0, -10.0], tolerance_deg=2.5, dwell_s=0.5, timeout_s=20.0)
    # the wrist jumps into tolerance at 1.0 s, leaves at 1.3 s (before the dwell), re-enters at 2.0 s
    def theta(t, s):
        if s.index == 0:
            return 10.0 if (1.0 <= t < 1.3 or t >= 2.0) else 0.0
        return -11.0
    _run(seq, theta)
    first = seq.outcomes[0]
    assert first["reached"] is True
    assert first["time_s"] == pytest.approx(2.5, abs=0.011)   # 2.0 s re-entry + 0.5 s dwell
    assert seq.outcomes[1]["reached"] is True
    assert seq.done


def test_timeout_moves_on_and_is_reported():
    seq = TargetSequence([20.0, 0.0], tolerance_deg=2.5, dwell_s=0.5, timeout_s=3.0)
    _run(seq, lambda t, s: 0.0)
    assert [o["reached"] for o in seq.outcomes] == [False, True]
    assert seq.outcomes[0]["time_s"] == pytest.approx(3.0, abs=0.011)


@given(st.lists(st.floats(-20, 20, allow_nan=False), min_size=1, max_size=6),
       st.floats(0.5, 5.0), st.floats(0.1, 1.0))
def test_reaching_never_advances_without_full_dwell(targets, tol, dwell):
    # a wrist that is always exactly on target: every target takes exactly the dwell time
    seq = TargetSequence(targets, tolerance_deg=tol, dwell_s=dwell, timeout_s=100.0)
    _run(seq, lambda t, s: s.current_deg if s.current_deg is not None else math.nan, rate=1000.0)
    assert len(seq.outcomes) == len(targets)
    for outcome in seq.outcomes:
        assert outcome["reached"]
        assert outcome["time_s"] >= dwell - 1e-9
        # the tick that shows a target does not count towards its dwell: at most two ticks extra
        assert outcome["time_s"] <= dwell + 0.0021
