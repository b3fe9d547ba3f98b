"""Tests of controller/lti.py: DiscreteTF, TFStepper, stable parameterisation, output-error fit.

References: scipy.signal.freqz / tf2zpk / lfilter, a hand-written difference equation,
finite differences, and known plants generated here (Eq. 15 structure) driven by the
shared calibration chirp.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from controller.errors import IdentificationError, ModelError
from controller.excitation import calibration_excitation
from controller.lti import (
    DiscreteTF,
    fit_output_error,
    poly_from_reflection,
    reflect_unstable,
    reflection_from_poly,
)

DT = 0.01


def known_plant(bandwidth_hz: float = 2.0, zeta: float = 0.7, zero: float = -0.5, gain: float = 0.4) -> DiscreteTF:
    """Eq. 15 plant with complex poles (natural frequency ``bandwidth_hz``) and one real zero."""
    wn = 2 * np.pi * bandwidth_hz
    pole = np.exp(DT * wn * (-zeta + 1j * np.sqrt(1 - zeta**2)))
    a = np.real(np.poly([pole, np.conj(pole)]))
    b = np.array([1.0, -zero])
    b = b * gain * np.sum(a) / np.sum(b)
    return DiscreteTF(b, a, DT)


def chirp_input() -> np.ndarray:
    excitation = calibration_excitation(60.0, 40.0, DT)
    return excitation.u_kpa[excitation.segment_slice("chirp")]


def static_map(u_kpa: np.ndarray) -> np.ndarray:
    """A smooth monotone nonlinearity in front of P (Hammerstein), degrees per kPa."""
    return 0.5 * u_kpa + 0.004 * u_kpa**2 - 0.00002 * u_kpa**3


def noisy(y: np.ndarray, seed: int, snr_db: float = 30.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return y + rng.normal(0.0, np.std(y) / 10 ** (snr_db / 20), y.size)


# -- DiscreteTF construction ---------------------------------------------------------
def test_constructor_normalises_leading_denominator():
    tf = DiscreteTF([2.0, 1.0], [2.0, -1.0, 0.5], 0.01)
    assert tf.den == (1.0, -0.5, 0.25)
    assert tf.num == (1.0, 0.5)
    assert tf.dt == 0.01


@pytest.mark.parametrize(
    ("num", "den", "dt", "match"),
    [
        ([1.0], [0.0, 1.0], 0.01, r"den: den\[0\] is 0"),
        ([1.0, math.nan], [1.0, -0.5], 0.01, r"num: coefficient num\[1\] is not finite"),
        ([1.0], [1.0, math.inf], 0.01, r"den: coefficient den\[1\] is not finite"),
        ([], [1.0], 0.01, "num: needs a non-empty 1-D sequence"),
        ([[1.0, 2.0]], [1.0], 0.01, "num: needs a non-empty 1-D sequence"),
        (["a"], [1.0], 0.01, "num: not a sequence of numbers"),
        ([1.0], [1.0], 0.0, "dt: must be a finite sample time > 0 s, got 0.0"),
        ([1.0], [1.0], -0.01, "dt: must be a finite sample time > 0 s"),
        ([1.0], [1.0], math.nan, "dt: must be a finite sample time > 0 s"),
        ([1.0], [1.0], "fast", "dt: not a number"),
    ],
)
def test_constructor_rejects_bad_input_naming_it(num, den, dt, match):
    with pytest.raises(ModelError, match=match):
        DiscreteTF(num, den, dt)


def test_immutable_and_compared_by_value():
    tf = known_plant()
    assert tf == DiscreteTF(tf.num, tf.den, tf.dt)
    with pytest.raises(AttributeError):
        tf.dt = 0.02  # type: ignore[misc]


def test_dict_round_trip_and_errors():
    tf = known_plant()
    assert DiscreteTF.from_dict(tf.to_dict()) == tf
    assert DiscreteTF.from_dict({"num": list(tf.num), "den": list(tf.den)}, dt=DT) == tf
    with pytest.raises(ModelError, match="no 'dt'"):
        DiscreteTF.from_dict({"num": [1.0], "den": [1.0]})
    with pytest.raises(ModelError, match=r"unknown keys \['gain'\]"):
        DiscreteTF.from_dict({"num": [1.0], "den": [1.0], "dt": 0.1, "gain": 2})
    with pytest.raises(ModelError, match=r"missing keys \['den'\]"):
        DiscreteTF.from_dict({"num": [1.0], "dt": 0.1})


# -- frequency and time domain -------------------------------------------------------
def test_freqresp_matches_scipy_freqz():
    tf = DiscreteTF([0.2, -0.1, 0.05], [1.0, -1.2, 0.5, -0.1], 0.005)
    f = np.linspace(0.0, 99.0, 57)
    _, h_ref = signal.freqz(tf.num, tf.den, worN=f, fs=1 / tf.dt)
    np.testing.assert_allclose(tf.freqresp(f), h_ref, rtol=1e-12, atol=1e-14)


def test_simulate_matches_difference_equation():
    tf = known_plant()
    u = np.random.default_rng(3).normal(size=300)
    b, a = tf.num, tf.den
    y = np.zeros_like(u)
    for t in range(u.size):
        acc = sum(b[i] * u[t - i] for i in range(len(b)) if t - i >= 0)
        acc -= sum(a[i] * y[t - i] for i in range(1, len(a)) if t - i >= 0)
        y[t] = acc
    np.testing.assert_allclose(tf.simulate(u), y, rtol=1e-12, atol=1e-14)


def test_dc_gain_poles_zeros_stability():
    tf = DiscreteTF([0.3, 0.15, 0.0], [1.0, -1.2, 0.52], DT)
    assert tf.dc_gain() == pytest.approx(tf.freqresp(np.array([0.0]))[0].real, rel=1e-14)
    z_ref, p_ref, _ = signal.tf2zpk(tf.num, tf.den)
    np.testing.assert_allclose(np.sort_complex(tf.poles()), np.sort_complex(p_ref), atol=1e-12)
    np.testing.assert_allclose(np.sort_complex(tf.zeros()), np.sort_complex(z_ref), atol=1e-12)
    assert tf.is_stable()
    assert not DiscreteTF([1.0], [1.0, -1.1], DT).is_stable()
    assert not DiscreteTF([1.0], [1.0, 0.0, 1.0], DT).is_stable()  # poles on the unit circle
    with pytest.raises(ModelError, match="pole at z = 1"):
        DiscreteTF([1.0], [1.0, -1.0], DT).dc_gain()


# -- stepper -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("num", "den"),
    [([0.2, 0.1], [1.0, -1.5, 0.7]), ([4.6, -8.1, 3.6], [1.0, -1.68, 0.79]), ([0.5], [1.0]), ([1.0, 2.0, 3.0], [1.0])],
)
def test_stepper_matches_lfilter(num, den):
    tf = DiscreteTF(num, den, DT)
    x = np.random.default_rng(1).normal(size=500)
    stepper = tf.stepper()
    y = np.array([stepper.step(float(v)) for v in x])
    np.testing.assert_allclose(y, signal.lfilter(tf.num, tf.den, x), rtol=1e-12, atol=1e-12)
    stepper.reset()
    y2 = np.array([stepper.step(float(v)) for v in x])
    np.testing.assert_array_equal(y, y2)


def test_stepper_reset_to_steady_state():
    tf = known_plant()
    stepper = tf.stepper()
    stepper.reset(12.5)
    out = [stepper.step(12.5) for _ in range(50)]
    np.testing.assert_allclose(out, tf.dc_gain() * 12.5, rtol=1e-12)


def test_stepper_refuses_non_finite_input_and_keeps_state():
    tf = known_plant()
    stepper = tf.stepper()
    reference = tf.stepper()
    for v in (1.0, 2.0, 3.0):
        stepper.step(v)
        reference.step(v)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ModelError, match="not finite"):
            stepper.step(bad)
    assert stepper.step(4.0) == reference.step(4.0)


# -- stable parameterisation ---------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-0.99, 0.99), min_size=1, max_size=4))
def test_reflection_coefficients_give_stable_polynomials(k):
    a, jac = poly_from_reflection(np.array(k))
    assert a[0] == 1.0
    assert np.max(np.abs(np.roots(a))) < 1.0
    np.testing.assert_allclose(reflection_from_poly(a), k, atol=1e-9)
    eps = 1e-6
    for j in range(len(k)):
        step = np.zeros(len(k))
        step[j] = eps
        fd = (poly_from_reflection(np.array(k) + step)[0] - poly_from_reflection(np.array(k) - step)[0]) / (2 * eps)
        np.testing.assert_allclose(jac[:, j], fd, atol=1e-7)


def test_reflection_from_unstable_polynomial_is_an_error_and_reflect_fixes_it():
    unstable = np.real(np.poly([1.25, 0.5]))
    with pytest.raises(ModelError, match="not stable"):
        reflection_from_poly(unstable)
    fixed = reflect_unstable(unstable)
    np.testing.assert_allclose(np.sort(np.roots(fixed)), [0.5, 0.8], atol=1e-12)


# -- output-error identification (Eq. 13, 15) -----------------------------------------
def _normalised_errors(true: DiscreteTF, fitted: DiscreteTF, f_max_hz: float) -> tuple[float, float]:
    f = np.linspace(0.0, f_max_hz, 501)
    h_true = true.freqresp(f) / true.dc_gain()
    h_fit = fitted.freqresp(f) / fitted.dc_gain()
    mag_err = float(np.max(np.abs(np.abs(h_fit) / np.abs(h_true) - 1.0)))
    phase_err = float(np.max(np.abs(np.degrees(np.angle(h_fit / h_true)))))
    return mag_err, phase_err


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_identifies_known_plant_from_chirp_with_30db_noise(seed):
    plant = known_plant()
    u_tilde = static_map(chirp_input())
    y = noisy(plant.simulate(u_tilde), seed)
    fit = fit_output_error(u_tilde, y, DT)
    assert fit.converged
    mag_err, phase_err = _normalised_errors(plant, fit.tf, 5.0)
    assert mag_err < 0.02, mag_err
    assert phase_err < 2.0, phase_err
    assert fit.tf.dc_gain() == pytest.approx(plant.dc_gain(), rel=0.02)
    poles = fit.tf.poles()
    assert np.all(np.abs(poles.imag) > 0) and np.all(np.abs(poles) < 1)
    # the fit is a least-squares optimum: no worse than the true parameters on the same data
    def cost(tf: DiscreteTF) -> float:
        zi = signal.lfilter_zi(tf.num, tf.den) * u_tilde[0]
        return float(np.sum((y - signal.lfilter(tf.num, tf.den, u_tilde, zi=zi)[0]) ** 2))

    assert cost(fit.tf) <= cost(plant) * (1 + 1e-9)
    # 30 dB noise is an NRMSE floor of 10^(-30/20) = 0.0316
    assert fit.nrmse == pytest.approx(10 ** (-30 / 20), rel=0.1)
    assert fit.vaf_percent == pytest.approx(100 * (1 - fit.nrmse**2), abs=0.05)


def test_fit_metrics_match_independent_computation():
    plant = known_plant(zero=0.3)
    u = chirp_input()
    y = noisy(plant.simulate(u), seed=7, snr_db=20.0)
    fit = fit_output_error(u, y, DT)
    zi = signal.lfilter_zi(fit.tf.num, fit.tf.den) * u[0]
    e = y - signal.lfilter(fit.tf.num, fit.tf.den, u, zi=zi)[0]
    assert fit.nrmse == pytest.approx(np.linalg.norm(e) / np.linalg.norm(y - y.mean()), rel=1e-9)
    assert fit.vaf_percent == pytest.approx(100 * (1 - np.var(e) / np.var(y)), rel=1e-9)
    assert fit.residual_std == pytest.approx(np.std(e, ddof=4), rel=1e-9)
    np.testing.assert_allclose(fit.predict(u), y - e, rtol=1e-10, atol=1e-10)
    data = fit.to_dict()
    assert DiscreteTF.from_dict(data["tf"]) == fit.tf
    assert data["n_samples"] == u.size


@pytest.mark.parametrize(
    "init",
    [([1.0, 0.0], [1.0, -0.5, 0.1]), ([0.01, 0.01], [1.0, 0.5, 0.3]), ([1.0, 1.0], [1.0, -1.99, 0.995])],
)
def test_converges_to_same_optimum_from_poor_starts(init):
    plant = known_plant()
    u = chirp_input()
    y = noisy(plant.simulate(u), seed=4)
    reference = fit_output_error(u, y, DT)
    fit = fit_output_error(u, y, DT, init=DiscreteTF(init[0], init[1], DT))
    assert fit.converged
    np.testing.assert_allclose(fit.tf.den, reference.tf.den, atol=1e-6)
    np.testing.assert_allclose(fit.tf.num, reference.tf.num, rtol=1e-4)


def test_init_with_wrong_order_is_rejected():
    u = chirp_input()
    y = known_plant().simulate(u)
    with pytest.raises(ModelError, match="init: expected 2 numerator and 3 denominator"):
        fit_output_error(u, y, DT, init=DiscreteTF([1.0], [1.0, -0.5], DT))


def _bad_data_cases():
    u = chirp_input()
    y = known_plant().simulate(u)
    with_nan = y.copy()
    with_nan[100] = np.nan
    with_inf = u.copy()
    with_inf[5] = np.inf
    loops = calibration_excitation(60.0, 40.0, DT)
    slow_u = loops.u_kpa[loops.segment_slice("loop1")]
    clipped = np.clip(y, None, 0.3 * np.max(y))
    return [
        ("too short", u[:150], y[:150], r"too short: 150 samples \(1.50 s\), need at least 200"),
        ("length mismatch", u, y[:-1], "input has 6000 samples but output has 5999"),
        ("nan output", u, with_nan, r"output has 1 non-finite values \(NaN or inf\), first at sample 100"),
        ("inf input", with_inf, y, r"input has 1 non-finite values \(NaN or inf\), first at sample 5"),
        ("flat input", np.full(u.size, 3.0), y, "input is flat"),
        ("slow input", slow_u, known_plant().simulate(slow_u), "no excitation above 1 Hz in the input"),
        ("flat output", u, np.full(u.size, 7.0), "output is flat"),
        ("saturated output", u, clipped, r"output is saturated: \d+ % of samples sit at its maximum"),
    ]


@pytest.mark.parametrize(("label", "u", "y", "match"), _bad_data_cases(), ids=[c[0] for c in _bad_data_cases()])
def test_bad_data_raises_identification_error_naming_the_chirp(label, u, y, match):
    with pytest.raises(IdentificationError, match=match) as info:
        fit_output_error(u, y, DT)
    assert info.value.segment == "chirp"
    assert str(info.value).startswith("chirp: ")


def test_segment_name_is_passed_through():
    with pytest.raises(IdentificationError, match="^loop2: too short") as info:
        fit_output_error(np.ones(10), np.ones(10), DT, segment="loop2")
    assert info.value.segment == "loop2"


def test_bad_orders_and_sample_time():
    u = chirp_input()
    with pytest.raises(ModelError, match="nb and na must be >= 1"):
        fit_output_error(u, u, DT, na=0)
    with pytest.raises(ModelError, match="dt: must be a finite sample time"):
        fit_output_error(u, u, -1.0)


def test_quantised_output_is_not_mistaken_for_saturation():
    # a 14-bit encoder (0.022 deg steps) on a small response must still fit
    plant = known_plant()
    u = 0.2 * chirp_input()
    y = np.round(plant.simulate(u) / (360 / 2**14)) * (360 / 2**14)
    fit = fit_output_error(u, y, DT)
    mag_err, phase_err = _normalised_errors(plant, fit.tf, 2.0)
    assert mag_err < 0.05 and phase_err < 3.0
