"""Tests of controller/inverse.py: M(z), L(z) and the approximate inverse F(z), Eq. 16-18.

References: scipy.signal.freqz for every response, a known exactly-invertible plant
(answer known in closed form), and scipy.optimize.minimize (Nelder-Mead, a different
solver on a differently coded objective) to confirm the fitted F is a minimum.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize, signal

from controller.errors import ModelError
from controller.inverse import butterworth_m, fit_inverse, lowpass_l
from controller.lti import DiscreteTF

DT = 0.01
FS = 1 / DT


def known_plant(bandwidth_hz: float = 2.0, zeta: float = 0.7, zero: float = -0.5, gain: float = 0.4) -> DiscreteTF:
    wn = 2 * np.pi * bandwidth_hz
    pole = np.exp(DT * wn * (-zeta + 1j * np.sqrt(1 - zeta**2)))
    a = np.real(np.poly([pole, np.conj(pole)]))
    b = np.array([1.0, -zero])
    return DiscreteTF(b * gain * np.sum(a) / np.sum(b), a, DT)


def weighted_rms(f_tf: DiscreteTF, plant: DiscreteTF, f_max_hz: float) -> float:
    """sqrt(sum Phi_L |M - F P_n|^2 / sum Phi_L) on [0, f_max_hz], from scipy.signal.freqz."""
    f = np.linspace(0.0, f_max_hz, 1001)
    b_m, a_m = signal.butter(4, 10.0, fs=FS)
    b_l, a_l = signal.butter(1, 0.5, fs=FS)
    _, m = signal.freqz(b_m, a_m, worN=f, fs=FS)
    _, l_resp = signal.freqz(b_l, a_l, worN=f, fs=FS)
    _, p = signal.freqz(plant.num, plant.den, worN=f, fs=FS)
    _, h = signal.freqz(f_tf.num, f_tf.den, worN=f, fs=FS)
    p = p / p[0].real
    w = np.abs(l_resp) ** 2
    return float(np.sqrt(np.sum(w * np.abs(m - h * p) ** 2) / np.sum(w)))


def test_reference_and_shaping_filters():
    m = butterworth_m(DT)
    l_filter = lowpass_l(DT)
    assert len(m.den) == 5 and len(l_filter.den) == 2
    gains = np.abs(m.freqresp(np.array([0.0, 10.0, 20.0])))
    assert gains[0] == pytest.approx(1.0, abs=1e-12)
    assert gains[1] == pytest.approx(1 / np.sqrt(2), rel=1e-9)  # -3 dB at the cut-off
    assert gains[2] < 0.1  # 4th order roll-off
    l_gains = np.abs(l_filter.freqresp(np.array([0.0, 0.5])))
    np.testing.assert_allclose(l_gains, [1.0, 1 / np.sqrt(2)], rtol=1e-9)
    assert l_filter.is_stable() and m.is_stable()
    with pytest.raises(ModelError, match=r"butterworth_m cutoff_hz: must lie in \(0, 50\) Hz"):
        butterworth_m(DT, cutoff_hz=60.0)
    with pytest.raises(ModelError, match="lowpass_l dt: must be a finite sample time"):
        lowpass_l(0.0)
    with pytest.raises(ModelError, match="butterworth_m order: must be an integer >= 1"):
        butterworth_m(DT, order=0)


def test_exactly_invertible_plant_gives_its_inverse():
    # with M = 1 the optimum of Eq. 17 is F = A / B_n (B minimum phase, one pole), zero error
    plant = known_plant(zero=-0.5)
    identity = DiscreteTF([1.0], [1.0], DT)
    fit = fit_inverse(plant, m=identity)
    b = np.asarray(plant.num) / plant.dc_gain()
    np.testing.assert_allclose(fit.tf.den, [1.0, b[1] / b[0], 0.0], atol=1e-8)
    np.testing.assert_allclose(fit.tf.num, np.asarray(plant.den) / b[0], rtol=1e-8)
    assert fit.weighted_error < 1e-10


@pytest.mark.parametrize(
    "plant_args",
    [
        {"zero": -0.5},  # 2 Hz, damped, zero on the negative axis
        {"zero": 0.5},  # zero near the poles
        {"zero": -1.5},  # non-minimum-phase zero: exact inverse unstable
        {"bandwidth_hz": 1.0, "zeta": 0.3, "zero": -0.9},  # lightly damped
        {"bandwidth_hz": 0.5, "zeta": 1.0, "zero": 0.0},  # slow pneumatic-like plant
    ],
)
def test_inverse_has_unit_dc_gain_stable_poles_and_small_weighted_error(plant_args):
    plant = known_plant(**plant_args)
    fit = fit_inverse(plant)
    f = fit.tf
    assert f.dc_gain() == pytest.approx(1.0, abs=1e-12)
    assert f.is_stable()
    assert len(f.num) == 3 and len(f.den) == 3
    assert f.num[0] == pytest.approx(1 + f.den[1] + f.den[2] - f.num[1] - f.num[2], abs=1e-12)  # Eq. 18
    assert fit.plant_dc_gain == pytest.approx(0.4)
    # measured 0.025-0.060 for these plants: a 2-pole/2-zero F cannot follow M / P exactly
    # (M adds a 4th-order phase lag, P's zero is not cancelled); 0.08 leaves headroom and
    # still fails any F that is not an inverse (F = 1 gives 0.26-0.87 here)
    assert weighted_rms(f, plant, 2.0) < 0.08
    assert weighted_rms(DiscreteTF([1.0], [1.0], DT), plant, 2.0) > 0.25


def test_default_plant_meets_the_stated_band_error():
    # the 2 Hz, zeta 0.7 plant of the identification test: measured weighted RMS 0.028 to
    # 2 Hz (0.086 over the whole band to Nyquist) and at most 0.031 below 0.5 Hz
    plant = known_plant()
    fit = fit_inverse(plant)
    assert weighted_rms(fit.tf, plant, 2.0) < 0.05
    assert fit.weighted_error < 0.1
    f = np.linspace(0.0, 0.5, 51)
    err = np.abs(butterworth_m(DT).freqresp(f) - fit.tf.freqresp(f) * plant.freqresp(f) / plant.dc_gain())
    assert np.max(err) < 0.04  # within 4 % of M where L puts most of its weight


def test_fit_is_a_minimum_of_eq17_checked_by_another_solver():
    plant = known_plant(zero=0.5)
    fit = fit_inverse(plant)
    f_grid = np.linspace(0.0, 50.0, 2048)
    b_m, a_m = signal.butter(4, 10.0, fs=FS)
    b_l, a_l = signal.butter(1, 0.5, fs=FS)
    _, m = signal.freqz(b_m, a_m, worN=f_grid, fs=FS)
    _, l_resp = signal.freqz(b_l, a_l, worN=f_grid, fs=FS)
    _, p = signal.freqz(plant.num, plant.den, worN=f_grid, fs=FS)
    p = p / p[0].real
    phi = np.abs(l_resp) ** 2

    def cost(x):
        c1, c2, d1, d2 = x
        if np.max(np.abs(np.roots([1.0, d1, d2]))) >= 1.0:
            return np.inf
        num = [1 + d1 + d2 - c1 - c2, c1, c2]
        _, h = signal.freqz(num, [1.0, d1, d2], worN=f_grid, fs=FS)
        return float(np.sum(phi * np.abs(m - h * p) ** 2))

    x_fit = np.array([fit.tf.num[1], fit.tf.num[2], fit.tf.den[1], fit.tf.den[2]])
    best = cost(x_fit)
    rng = np.random.default_rng(0)
    for _ in range(3):
        start = x_fit + rng.normal(0, 0.05, 4) * np.maximum(np.abs(x_fit), 0.1)
        result = optimize.minimize(cost, start, method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-14, "maxiter": 20000})
        assert result.fun >= best * (1 - 1e-6)


def test_dc_normalisation_makes_the_plant_gain_irrelevant():
    plant = known_plant(gain=0.4)
    scaled = DiscreteTF(np.asarray(plant.num) * 7.5, plant.den, DT)
    a, b = fit_inverse(plant), fit_inverse(scaled)
    np.testing.assert_allclose(a.tf.num, b.tf.num, rtol=1e-6)
    np.testing.assert_allclose(a.tf.den, b.tf.den, atol=1e-8)
    assert b.plant_dc_gain == pytest.approx(3.0)


def test_to_dict_round_trip():
    fit = fit_inverse(known_plant())
    data = fit.to_dict()
    assert DiscreteTF.from_dict(data["tf"]) == fit.tf
    assert data["weighted_error"] == fit.weighted_error and data["n_freq"] == 2048


def test_bad_plants_and_settings():
    with pytest.raises(ModelError, match="plant: P\\(z\\) is not stable"):
        fit_inverse(DiscreteTF([1.0, 0.0], [1.0, -2.5, 1.5625], DT))
    with pytest.raises(ModelError, match="DC gain 0.0 cannot be normalised"):
        fit_inverse(DiscreteTF([1.0, -1.0], [1.0, -0.5], DT))
    with pytest.raises(ModelError, match="m: sample time 0.005 s differs from the plant's 0.01 s"):
        fit_inverse(known_plant(), m=butterworth_m(0.005))
    with pytest.raises(ModelError, match="n_freq: must be an integer >= 16"):
        fit_inverse(known_plant(), n_freq=8)
    with pytest.raises(ModelError, match="plant: expected a DiscreteTF"):
        fit_inverse({"num": [1.0], "den": [1.0]})  # type: ignore[arg-type]
