"""P(z) from the chirp with the static part left free (controller/chirp_plant.py).

References are built here: a backlash (play) operator and a memoryless saturation as static
parts (neither is the Preisach map the identification builds), P(z) from a continuous
second-order system with a zero discretised by ``scipy.signal.cont2discrete``, the runner's
chirp (``calibration_excitation``) and white sensor noise.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from controller.chirp_plant import SETTLE_CYCLES, branch_basis, fit_plant_rate_independent
from controller.errors import IdentificationError
from controller.excitation import calibration_excitation
from controller.lti import DiscreteTF

DT = 0.01
F_HZ = np.geomspace(0.1, 5.0, 60)


def _plant(fn_hz: float, zeta: float, zero_s: float) -> DiscreteTF:
    """ZOH discretisation of ``wn^2 (1 + s / zero_s) / (s^2 + 2 zeta wn s + wn^2)`` (unit DC gain)."""
    wn = 2.0 * np.pi * fn_hz
    num, den, _ = signal.cont2discrete(([wn**2 / zero_s, wn**2], [1.0, 2.0 * zeta * wn, wn**2]), DT)
    num = np.trim_zeros(np.ravel(num), "f")
    return DiscreteTF(list(num), list(den), DT)


def _play(u: np.ndarray, radius: float) -> np.ndarray:
    out, state = np.empty(u.size), 0.0
    for k, x in enumerate(u):
        state = min(max(state, x - radius), x + radius)
        out[k] = state
    return out


def _chirp(static, plant: DiscreteTF, noise: float = 0.02, seed: int = 0):
    exc = calibration_excitation(40.0, 30.0, DT)
    chirp = exc.segment_slice("chirp")
    u = exc.u_kpa[chirp]
    v = static(u)
    y = v[0] + plant.simulate(v - v[0])
    y = y + np.random.default_rng(seed).normal(scale=noise * np.std(y), size=y.size)
    return u, y


def _errors(tf: DiscreteTF, truth: DiscreteTF) -> tuple[float, float]:
    h, g = tf.freqresp(F_HZ), truth.freqresp(F_HZ)
    return float(np.max(np.abs(np.abs(h) / np.abs(g) - 1.0))), float(np.max(np.abs(np.angle(h / g, deg=True))))


@pytest.mark.parametrize(("name", "static"), [
    ("backlash", lambda u: 0.5 * _play(u, 8.0) + 0.1 * u),
    ("saturation", lambda u: 20.0 * np.tanh(u / 25.0)),
])
def test_the_plant_comes_back_whatever_the_static_part(name, static):
    truth = _plant(1.2, 0.45, 2.0 * np.pi * 3.0)
    u, y = _chirp(static, truth)
    fit = fit_plant_rate_independent(u, y, DT)
    gain, phase = _errors(fit.plant, truth)
    assert gain < 0.01 and phase < 1.0, (name, gain, phase)
    assert fit.plant.dc_gain() == pytest.approx(1.0, abs=1e-12)
    assert fit.nrmse < 0.03  # the noise is 2 % of the output
    assert fit.converged


def test_a_start_far_off_still_finds_the_plant():
    truth = _plant(0.6, 0.3, 2.0 * np.pi * 1.5)
    u, y = _chirp(lambda u: _play(u, 5.0), truth)
    far = _plant(4.0, 0.9, 2.0 * np.pi * 20.0)
    gain, phase = _errors(fit_plant_rate_independent(u, y, DT, init=far).plant, truth)
    assert gain < 0.01 and phase < 1.0


def test_the_settling_cycles_are_left_out():
    u, y = _chirp(lambda u: _play(u, 5.0), _plant(1.0, 0.5, 20.0))
    fit = fit_plant_rate_independent(u, y, DT)
    peaks = signal.find_peaks(u)[0]
    assert fit.first == peaks[SETTLE_CYCLES - 1]


def test_a_chirp_too_short_for_its_settling_cycles_is_refused():
    u, y = _chirp(lambda u: _play(u, 5.0), _plant(1.0, 0.5, 20.0))
    peaks = signal.find_peaks(u)[0]
    with pytest.raises(IdentificationError, match="cycles"):  # fewer maxima than settling cycles
        fit_plant_rate_independent(u[: peaks[SETTLE_CYCLES - 2] + 5], y[: peaks[SETTLE_CYCLES - 2] + 5], DT)
    with pytest.raises(IdentificationError, match="too few"):  # settled, but too little is left
        fit_plant_rate_independent(u[: peaks[SETTLE_CYCLES - 1] + 50], y[: peaks[SETTLE_CYCLES - 1] + 50], DT)
    with pytest.raises(IdentificationError, match="flat"):
        fit_plant_rate_independent(np.zeros(4000), y[:4000], DT)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-50.0, 50.0, allow_nan=False), min_size=3, max_size=60),
       st.integers(3, 12))
def test_branch_hats_rebuild_any_piecewise_linear_pair_of_branches(values, nodes):
    u = np.asarray(values)
    if np.ptp(u) == 0.0:
        with pytest.raises(IdentificationError):
            branch_basis(u, nodes)
        return
    basis = branch_basis(u, nodes)
    np.testing.assert_allclose(basis.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    grid = np.linspace(u.min(), u.max(), nodes)
    rise, fall = np.sin(grid / 7.0), np.cos(grid / 5.0)
    step = np.sign(np.diff(u, prepend=u[0]))
    direction = []
    for s in step:  # the direction before a held sample, rising at the start
        direction.append(s > 0 if s != 0 else (direction[-1] if direction else True))
    expected = np.where(direction, np.interp(u, grid, rise), np.interp(u, grid, fall))
    np.testing.assert_allclose(basis @ np.r_[rise, fall], expected, atol=1e-9)
