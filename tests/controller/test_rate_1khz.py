"""The controller at a 1 ms sample time (issue 17: a 1 kHz loop), against continuous-time references.

The plant is defined here in continuous time, G(s) = wn^2 (s / z_c + 1) / (s^2 + 2 zeta wn s
+ wn^2) (2 Hz, zeta 0.7, a zero at 8 Hz), and discretised in the structure of Eq. 15 by
matching its poles and zero (z = e^{s dt}) and its DC gain, at 10 ms (the paper's loop) and
1 ms. References: scipy.signal.freqs of G(s) and of the analog Butterworth filters,
scipy.signal.freqz / lfilter, and the identification and design at 10 ms of the same G(s).
"""
from __future__ import annotations

import numpy as np
import pytest
from hammerstein_testsystem import MAX_EXT_KPA, MAX_FLEX_KPA, preisach_system
from scipy import signal

from controller.errors import IdentificationError
from controller.excitation import calibration_excitation
from controller.hammerstein import HammersteinModel
from controller.identify import identify
from controller.inverse import butterworth_m, fit_inverse, lowpass_l
from controller.laws import make_law
from controller.lpv import GAMMA_DT_S, LPVFilter
from controller.lti import DiscreteTF, fit_output_error
from controller.static_maps import fit_linear_spring

DT_1K, DT_100 = 0.001, 0.01
WN = 2 * np.pi * 2.0
ZETA = 0.7
ZERO_RAD_S = 2 * np.pi * 8.0
BAND_HZ = np.linspace(0.05, 5.0, 100)


def analog_plant(f_hz: np.ndarray) -> np.ndarray:
    """G(j 2 pi f) by scipy.signal.freqs."""
    _, h = signal.freqs([WN**2 / ZERO_RAD_S, WN**2], [1.0, 2 * ZETA * WN, WN**2], worN=2 * np.pi * f_hz)
    return h


def by_imag(poles: np.ndarray) -> np.ndarray:
    return poles[np.argsort(poles.imag)]


def continuous_poles() -> np.ndarray:
    return by_imag(np.roots([1.0, 2 * ZETA * WN, WN**2]))


def sampled_plant(dt: float) -> DiscreteTF:
    """G(s) at sample time ``dt`` in the Eq. 15 structure: poles and zero by z = e^{s dt}, DC gain 1."""
    a = np.real(np.poly(np.exp(continuous_poles() * dt)))
    b = np.array([1.0, -np.exp(-ZERO_RAD_S * dt)])
    return DiscreteTF(b * np.sum(a) / np.sum(b), a, dt)


def chirp(dt: float) -> np.ndarray:
    excitation = calibration_excitation(60.0, 40.0, dt)
    return excitation.u_kpa[excitation.segment_slice("chirp")]


def identified(dt: float, seed: int = 3) -> DiscreteTF:
    """P(z) fitted by output error to the sampled plant's response to the chirp, 30 dB noise."""
    u = chirp(dt)
    y = sampled_plant(dt).simulate(u)
    y = y + np.random.default_rng(seed).normal(0.0, np.std(y) / 10 ** 1.5, y.size)
    return fit_output_error(u, y, dt).tf


def s_plane(tf: DiscreteTF) -> np.ndarray:
    """The poles of ``tf`` mapped back to continuous time, ln(z) / dt, sorted by imaginary part."""
    return by_imag(np.log(tf.poles().astype(complex)) / tf.dt)


@pytest.fixture(scope="module")
def plant_1k() -> DiscreteTF:
    return identified(DT_1K)


@pytest.fixture(scope="module")
def inverse_1k(plant_1k) -> DiscreteTF:
    return fit_inverse(plant_1k)


@pytest.fixture(scope="module")
def designs() -> dict[float, DiscreteTF]:
    """F(z) of Eq. 17 for the true plant sampled at 1 ms and at 10 ms."""
    return {dt: fit_inverse(sampled_plant(dt)).tf for dt in (DT_1K, DT_100)}


def test_sampled_plant_matches_the_continuous_one_at_1ms():
    # the discretisation itself: at 1 ms the matched plant is within 1 % and 1.5 deg of G(s) to 5 Hz
    h = sampled_plant(DT_1K).freqresp(BAND_HZ)
    g = analog_plant(BAND_HZ)
    np.testing.assert_allclose(np.abs(h), np.abs(g), rtol=0.01)
    np.testing.assert_allclose(np.angle(h, deg=True), np.angle(g, deg=True), atol=1.5)


def test_output_error_fit_at_1ms_recovers_the_continuous_plant(plant_1k):
    # poles near z = 1 (|z| = 0.991) and 60 000 samples: the fit must still find G(s)
    np.testing.assert_allclose(s_plane(plant_1k), continuous_poles(), rtol=0.05)
    h = plant_1k.freqresp(BAND_HZ) / plant_1k.dc_gain()
    g = analog_plant(BAND_HZ)
    np.testing.assert_allclose(np.abs(h), np.abs(g), rtol=0.03)
    np.testing.assert_allclose(np.angle(h, deg=True), np.angle(g, deg=True), atol=2.0)
    assert plant_1k.dc_gain() == pytest.approx(1.0, abs=0.02)


def test_fits_at_1ms_and_10ms_describe_the_same_plant(plant_1k):
    plant_100 = identified(DT_100)
    np.testing.assert_allclose(s_plane(plant_1k), s_plane(plant_100), rtol=0.05)


@pytest.mark.slow  # Eq. 17 solved at 1 ms and 10 ms, about 10 s: CI runs it (-m slow)
def test_inverse_designed_at_1ms_inverts_the_plant_as_the_10ms_design_does(designs, inverse_1k):
    # Eq. 17 at each sample time, for the true plant sampled at each. A 2-zero 2-pole F cannot
    # cancel the 8 Hz zero: |M - F P| measured 0.055 / 0.057 to 0.5 Hz, 0.124 / 0.151 to 2 Hz
    # (1 ms / 10 ms); F = 1 would leave 0.66 at 2 Hz
    f_hz = np.linspace(0.0, 2.0, 81)
    fits = designs
    err = {dt: np.abs(butterworth_m(dt).freqresp(f_hz) - f.freqresp(f_hz) * sampled_plant(dt).freqresp(f_hz))
           for dt, f in fits.items()}
    assert np.max(err[DT_1K][f_hz <= 0.5]) < 0.06
    assert np.max(err[DT_1K]) <= np.max(err[DT_100])
    for f in fits.values():
        assert f.dc_gain() == pytest.approx(1.0, abs=1e-12)
        assert f.is_stable()
    # the two F(z) have the same continuous-time response where L puts its weight (measured 1.5 %, 3.7 deg)
    ratio = fits[DT_1K].freqresp(f_hz) / fits[DT_100].freqresp(f_hz)
    np.testing.assert_allclose(np.abs(ratio), 1.0, atol=0.03)
    np.testing.assert_allclose(np.angle(ratio, deg=True), 0.0, atol=5.0)
    # and the design from the identified 1 ms plant is the design from the true one
    np.testing.assert_allclose(inverse_1k.tf.freqresp(f_hz), fits[DT_1K].freqresp(f_hz), rtol=0.03)


@pytest.mark.slow
def test_inverse_at_1ms_does_not_depend_on_the_frequency_grid(plant_1k, inverse_1k):
    # 2048 points from 0 to 500 Hz are 0.24 Hz apart, about L's 0.5 Hz corner: F must not move
    # on a finer grid (the reported weighted error, a sum over the grid, moves by a few %)
    coarse, fine = inverse_1k, fit_inverse(plant_1k, n_freq=4096)
    np.testing.assert_allclose(coarse.tf.num, fine.tf.num, rtol=1e-4)
    np.testing.assert_allclose(coarse.tf.den, fine.tf.den, rtol=1e-6)
    assert coarse.weighted_error == pytest.approx(fine.weighted_error, rel=0.1)


def test_m_and_l_at_1ms_are_the_analog_butterworth_filters():
    f_hz = np.linspace(0.0, 30.0, 121)
    w = 2 * np.pi * f_hz
    _, m_ref = signal.freqs(*signal.butter(4, 2 * np.pi * 10.0, analog=True), worN=w)
    _, l_ref = signal.freqs(*signal.butter(1, 2 * np.pi * 0.5, analog=True), worN=w)
    m, l_filter = butterworth_m(DT_1K), lowpass_l(DT_1K)
    np.testing.assert_allclose(np.abs(m.freqresp(f_hz)), np.abs(m_ref), atol=0.005)
    np.testing.assert_allclose(np.abs(l_filter.freqresp(f_hz)), np.abs(l_ref), atol=0.005)
    np.testing.assert_allclose(np.angle(m.freqresp(f_hz[f_hz < 10])), np.angle(m_ref[f_hz < 10]), atol=0.01)


def _lpv_response(lpv: LPVFilter, rho: float, f_hz: np.ndarray) -> np.ndarray:
    """Frequency response of H(z, rho) from its pole at this rho, checked by lfilter on an impulse."""
    g = lpv.pole(rho)
    impulse = np.zeros(50)
    impulse[0] = 1.0
    lpv.reset(0.0)
    delta = np.interp(rho, [0.0, 1.0], [lpv.lower_deg, lpv.upper_deg])
    stepped = [lpv.step(float(x), float(delta))[0] for x in impulse]
    np.testing.assert_allclose(stepped, signal.lfilter([1 - g], [1.0, -g], impulse), rtol=1e-12, atol=1e-15)
    _, h = signal.freqz([1 - g], [1.0, -g], worN=f_hz, fs=1.0 / lpv.dt_s)
    return h


@pytest.mark.parametrize("rho", [0.0, 0.3, 0.5, 0.7, 0.9])
def test_lpv_at_1ms_keeps_the_phase_of_the_100hz_filter(rho):
    # gamma = 0.83 is a pole per 10 ms sample; taken per 1 ms sample it would lag 10 times less
    f_hz = np.linspace(0.05, 2.0, 40)
    paper = LPVFilter(0.83, 5.0, 10.0)  # dt = GAMMA_DT_S: Eq. 19 as written
    assert paper.dt_s == GAMMA_DT_S == DT_100
    assert paper.pole(rho) == 0.83 * (1.0 - rho)
    fast = LPVFilter(0.83, 5.0, 10.0, dt_s=DT_1K)
    h_ref, h = _lpv_response(paper, rho, f_hz), _lpv_response(fast, rho, f_hz)
    np.testing.assert_allclose(np.angle(h, deg=True), np.angle(h_ref, deg=True), atol=1.0)
    np.testing.assert_allclose(np.abs(h), np.abs(h_ref), atol=0.03)
    naive = LPVFilter(0.83 * (1.0 - rho), 0.0, 1.0, dt_s=GAMMA_DT_S)  # the 100 Hz pole taken per 1 ms
    _, h_naive = signal.freqz([1 - naive.pole(0.0)], [1.0, -naive.pole(0.0)], worN=f_hz, fs=1.0 / DT_1K)
    if rho < 0.9:
        assert np.max(np.abs(np.angle(h_naive, deg=True) - np.angle(h_ref, deg=True))) > 1.0


def test_lpv_rejects_a_bad_sample_time():
    with pytest.raises(Exception, match="dt_s: must be a finite sample time"):
        LPVFilter(0.83, 5.0, 10.0, dt_s=0.0)


def test_make_law_designs_the_lpv_filter_for_the_model_sample_time(plant_1k, inverse_1k):
    u = np.linspace(-40.0, 60.0, 201)
    plant = DiscreteTF(np.asarray(plant_1k.num) / plant_1k.dc_gain(), plant_1k.den, DT_1K)
    model = HammersteinModel("D3", fit_linear_spring(u, 0.5 * u), plant, inverse_1k.tf)
    law = make_law("dynamic", {"D3": model}, alpha=0.3, lpv_gamma=0.83, lpv_lower_deg=5.0,
                   lpv_upper_deg=10.0, u_range_kpa=(-40.0, 60.0))
    assert law.lpv.dt_s == DT_1K
    assert law.settings()["lpv_pole_rho0"] == pytest.approx(10 * 0.83 / (0.17 + 10 * 0.83), rel=1e-12)


@pytest.fixture(scope="module")
def recording_1k():
    """A short calibration (8 s loops, 30 s chirp) at 1 ms on the shared Hammerstein system."""
    exc = calibration_excitation(MAX_FLEX_KPA, MAX_EXT_KPA, DT_1K, loop_period_s=8.0, chirp_duration_s=30.0)
    y = sampled_plant(DT_1K).simulate(preisach_system(exc.u_kpa))
    y = y + np.random.default_rng(0).normal(0.0, np.std(y) / 10 ** 1.5, y.size)
    return exc, y


@pytest.mark.slow
def test_identify_at_1ms_recovers_the_plant_behind_the_hysteresis(recording_1k):
    exc, y = recording_1k
    result = identify(exc.t_s, exc.u_kpa, y, exc.segments, dt_s=DT_1K)
    d3 = result.models["D3"]
    assert result.dt_s == DT_1K and d3.plant.dt == DT_1K and d3.inverse.dt == DT_1K
    # the paper's two-step estimate: 1.5 %; with P fitted on the chirp with the static part left
    # free (controller.chirp_plant, issue 12) and the map refitted after it: measured 0.54 %
    np.testing.assert_allclose(s_plane(d3.plant), continuous_poles(), rtol=0.015)
    # measured 0.3 % and 0.6 deg to 3 Hz (the two-step estimate: 1.9 % and 5.5 deg)
    h, g = d3.plant.freqresp(BAND_HZ[BAND_HZ < 3.0]), analog_plant(BAND_HZ[BAND_HZ < 3.0])
    np.testing.assert_allclose(np.abs(h), np.abs(g), rtol=0.015)
    np.testing.assert_allclose(np.angle(h, deg=True), np.angle(g, deg=True), atol=2.0)
    assert d3.fit["vaf_percent"] > 95.0


@pytest.mark.slow
def test_a_1khz_calibration_tolerates_the_stall_a_100hz_one_does(recording_1k):
    # 30 ms is 3 periods at 100 Hz (accepted up to there) and 30 periods at 1 kHz
    exc, y = recording_1k
    keep = np.ones(exc.t_s.size, dtype=bool)
    keep[20_000:20_019] = False  # a 20 ms stall: resampled, not refused
    result = identify(exc.t_s[keep], exc.u_kpa[keep], y[keep], exc.segments, dt_s=DT_1K)
    assert result.sampling.late_intervals == 1
    keep[20_000:20_030] = False  # 31 ms
    with pytest.raises(IdentificationError, match=r"each under 30 periods \(30 ms\)"):
        identify(exc.t_s[keep], exc.u_kpa[keep], y[keep], exc.segments, dt_s=DT_1K)
