"""Tests of controller/lpv.py: the schedule of Eq. 20 and the LPV filter of Eq. 19.

Reference: scipy.signal.lfilter for the rho = 0 low-pass (pole gamma).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import signal

from controller.errors import LawError
from controller.lpv import LPVFilter, rho_schedule


def test_schedule_is_exact_at_the_bounds_and_linear_between():
    assert rho_schedule(5.0, 5.0, 10.0) == 0.0
    assert rho_schedule(10.0, 5.0, 10.0) == 1.0
    assert rho_schedule(7.5, 5.0, 10.0) == 0.5
    assert rho_schedule(0.0, 5.0, 10.0) == 0.0
    assert rho_schedule(4.999, 5.0, 10.0) == 0.0
    assert rho_schedule(1e6, 5.0, 10.0) == 1.0
    assert rho_schedule(0.3, 0.1, 0.7) == pytest.approx(1 / 3, rel=1e-15)


@given(st.floats(0.0, 3.0), st.floats(0.1, 5.0), st.floats(-1.0, 10.0))
def test_schedule_bounds_exact_for_any_bounds(lower, width, delta):
    upper = lower + width
    assert rho_schedule(lower, lower, upper) == 0.0
    assert rho_schedule(upper, lower, upper) == 1.0
    assert 0.0 <= rho_schedule(delta, lower, upper) <= 1.0


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((1.0, 10.0, 5.0), "need finite 0 <= lower_deg < upper_deg"),
        ((1.0, 5.0, 5.0), "need finite 0 <= lower_deg < upper_deg"),
        ((1.0, -1.0, 5.0), "need finite 0 <= lower_deg < upper_deg"),
        ((math.nan, 5.0, 10.0), "delta_theta_deg: not finite"),
    ],
)
def test_schedule_rejects_bad_input(args, match):
    with pytest.raises(LawError, match=match):
        rho_schedule(*args)


def test_rho_one_is_identity():
    x = np.random.default_rng(0).normal(0.0, 20.0, 400)
    lpv = LPVFilter(0.83, 5.0, 10.0)
    out = [lpv.step(float(v), 10.0) for v in x]
    assert [rho for _, rho in out] == [1.0] * x.size
    np.testing.assert_array_equal([y for y, _ in out], x)


@pytest.mark.parametrize("gamma", [0.0, 0.5, 0.83, 0.99])
def test_rho_zero_is_a_first_order_low_pass_with_pole_gamma(gamma):
    x = np.random.default_rng(1).normal(0.0, 10.0, 500) + 20.0
    lpv = LPVFilter(gamma, 5.0, 10.0)
    y = np.array([lpv.step(float(v), 0.0)[0] for v in x])
    # first step starts at rest on the input: y[-1] = x[0], i.e. lfilter state gamma * x[0]
    ref, _ = signal.lfilter([1 - gamma], [1.0, -gamma], x, zi=[gamma * x[0]])
    np.testing.assert_allclose(y, ref, rtol=1e-12, atol=1e-12)
    # from zero state the impulse response decays by gamma per sample
    lpv.reset(0.0)
    impulse = [lpv.step(1.0 if i == 0 else 0.0, 0.0)[0] for i in range(20)]
    np.testing.assert_allclose(impulse, (1 - gamma) * gamma ** np.arange(20), rtol=1e-12, atol=1e-300)


def test_intermediate_rho_scales_the_pole():
    lpv = LPVFilter(0.8, 5.0, 10.0)
    lpv.reset(2.0)
    y, rho = lpv.step(4.0, 7.5)
    assert rho == 0.5
    g = 0.8 * (1 - 0.5)
    assert y == pytest.approx(g * 2.0 + (1 - g) * 4.0, rel=1e-15)
    assert lpv.y == y


def test_first_step_after_reset_has_no_transient():
    lpv = LPVFilter(0.9, 5.0, 10.0)
    assert lpv.y is None
    assert lpv.step(25.0, 0.0) == (25.0, 0.0)
    lpv.step(30.0, 0.0)
    lpv.reset()
    assert lpv.step(-12.0, 0.0)[0] == -12.0


def test_non_finite_input_raises_and_keeps_state():
    lpv = LPVFilter(0.83, 5.0, 10.0)
    lpv.step(1.0, 0.0)
    lpv.step(2.0, 0.0)
    state = lpv.y
    for x, delta in ((math.nan, 0.0), (1.0, math.inf), (-math.inf, 1.0)):
        with pytest.raises(LawError, match="non-finite input"):
            lpv.step(x, delta)
    assert lpv.y == state


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((1.0, 5.0, 10.0), r"gamma: must lie in \[0, 1\)"),
        ((-0.1, 5.0, 10.0), r"gamma: must lie in \[0, 1\)"),
        ((0.5, 6.0, 5.0), "lower_deg < upper_deg"),
    ],
)
def test_constructor_rejects_bad_settings(args, match):
    with pytest.raises(LawError, match=match):
        LPVFilter(*args)
    with pytest.raises(LawError, match="reset y0: not finite"):
        LPVFilter(0.5, 5.0, 10.0).reset(math.nan)
