"""The loop's safety layers: pressure clamp, fault flags, stale and frozen sensors."""
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from data_schema.rig import RigFlag, RigSample
from studyrunner.errors import SafetyError
from studyrunner.safety import PressureLimiter, SensorWatch


@given(st.floats(allow_nan=False, allow_infinity=False, width=64),
       st.floats(0, 300), st.floats(0, 300), st.floats(1, 250))
def test_clamp_always_within_user_and_hardware_limits(u, flex, ext, hw):
    lim = PressureLimiter(flex, ext, hw)
    out = lim.clamp(u)
    assert -min(ext, hw) <= out <= min(flex, hw)
    if -min(ext, hw) <= u <= min(flex, hw):
        assert out == u


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_command_is_a_fault(bad):
    with pytest.raises(SafetyError, match="non-finite"):
        PressureLimiter(50, 50, 200).clamp(bad)


def test_negative_limit_rejected():
    with pytest.raises(SafetyError, match="flex_max_kpa"):
        PressureLimiter(-1, 50, 200)


def _sample(seq, theta=0.0, flags=0, torque=0.0):
    return RigSample(t=seq * 0.01, seq=seq, theta_deg=theta, torque_nm=torque, p_flex_kpa=0, p_ext_kpa=0, flags=flags)


def test_fault_flag_aborts_with_its_name():
    watch = SensorWatch(100)
    with pytest.raises(SafetyError, match="encoder_fault"):
        watch.check(_sample(1, flags=int(RigFlag.ENCODER_FAULT)), 0.0)


def test_vented_flag_is_not_a_fault():
    SensorWatch(100).check(_sample(1, flags=int(RigFlag.VENTED)), 0.0)


def test_non_finite_reading_aborts():
    with pytest.raises(SafetyError, match="torque_nm"):
        SensorWatch(100).check(_sample(1, torque=math.nan), 0.0)


def test_stale_sequence_detected():
    watch = SensorWatch(100, stale_ticks=3)
    watch.check(_sample(7), 0.0)
    watch.check(_sample(7), 0.0)
    watch.check(_sample(7), 0.0)
    with pytest.raises(SafetyError, match="stale"):
        watch.check(_sample(7), 0.0)


def test_frozen_encoder_needs_a_pressure_sweep():
    watch = SensorWatch(100, frozen_window_s=1.0, frozen_min_sweep_kpa=20)
    for k in range(300):          # wrist at rest, no pressure: an unchanging angle is fine
        watch.check(_sample(k, theta=3.0), 0.0)
    watch = SensorWatch(100, frozen_window_s=1.0, frozen_min_sweep_kpa=20)
    with pytest.raises(SafetyError, match="frozen"):
        for k in range(300):
            watch.check(_sample(k, theta=3.0), 40.0 * (k % 100) / 100)
