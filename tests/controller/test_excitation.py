"""Tests of controller/excitation.py: the Section III-B calibration signal.

References: the segment layout of Section III-B/III-C (4 x 20 s loops + 60 s chirp =
140 s), turning points counted from the signal, the chirp's zero-crossing times
against the closed form of a logarithmic sweep f0 (f1/f0)^(t/T).
"""
from __future__ import annotations

import numpy as np
import pytest

from controller.errors import ControllerError
from controller.excitation import calibration_excitation

DT = 0.01


def turning_points(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of interior local maxima and minima (a plateau counts once)."""
    mid, left, right = u[1:-1], u[:-2], u[2:]
    maxima = np.flatnonzero((mid > left) & (mid >= right)) + 1
    minima = np.flatnonzero((mid < left) & (mid <= right)) + 1
    return maxima, minima


def test_default_layout_is_140_s_with_five_segments():
    ex = calibration_excitation(60.0, 40.0, DT)
    assert ex.duration_s == pytest.approx(140.0)
    assert ex.t_s.size == ex.u_kpa.size == 14000
    np.testing.assert_allclose(np.diff(ex.t_s), DT)
    names = [s["name"] for s in ex.segments]
    assert names == ["loop1", "loop2", "loop3", "loop4", "chirp"]
    starts = [s["t_start_s"] for s in ex.segments]
    ends = [s["t_end_s"] for s in ex.segments]
    assert starts == [0.0, 20.0, 40.0, 60.0, 80.0]
    assert ends == [20.0, 40.0, 60.0, 80.0, 140.0]
    sizes = [ex.segment_slice(n).stop - ex.segment_slice(n).start for n in names]
    assert sizes == [2000, 2000, 2000, 2000, 6000]


def test_loops_are_concentric_with_one_reversal_at_each_extreme():
    max_flex, max_ext = 60.0, 40.0
    ex = calibration_excitation(max_flex, max_ext, DT)
    peaks, troughs = [], []
    for i in range(4):
        u = ex.u_kpa[ex.segment_slice(f"loop{i + 1}")]
        maxima, minima = turning_points(u)
        assert maxima.size == 1 and minima.size == 1
        assert maxima[0] < minima[0]  # up to the flexor extreme first, then to the extensor one
        peaks.append(u.max())
        troughs.append(u.min())
        assert abs(u[0]) < 1e-9 and abs(u[-1]) < 0.05 * max_flex  # starts at 0 kPa, ends next to it
    np.testing.assert_allclose(peaks, [60.0, 45.0, 30.0, 15.0], rtol=1e-6)
    np.testing.assert_allclose(troughs, [-40.0, -30.0, -20.0, -10.0], rtol=1e-6)
    loop_part = ex.u_kpa[: ex.segment_slice("chirp").start]
    assert np.max(np.abs(np.diff(loop_part))) < 2 * np.pi * max_flex * DT / 20.0 * 1.01  # no jumps


def test_chirp_stays_in_range_and_sweeps_logarithmically():
    ex = calibration_excitation(50.0, 50.0, DT, chirp_amplitude_fraction=0.5)
    u = ex.u_kpa[ex.segment_slice("chirp")]
    assert np.max(u) <= 25.0 + 1e-9 and np.min(u) >= -25.0 - 1e-9
    assert abs(u[0]) < 1e-9
    # zero crossings: the phase 2 pi f0 T / ln(r) (r^(t/T) - 1) of a log sweep passes k pi at
    # t_k = T / ln(r) ln(1 + k ln(r) / (2 f0 T)), r = f1 / f0
    sign = np.signbit(u[1:])
    cross = np.flatnonzero(sign[1:] != sign[:-1]) + 1
    t_cross = (cross + u[cross] / (u[cross] - u[cross + 1])) * DT
    k = np.arange(1, t_cross.size + 1)
    r = 10.0 / 0.1
    expected = 60.0 / np.log(r) * np.log1p(k * np.log(r) / (2 * 0.1 * 60.0))
    assert t_cross.size == int((0.1 * 60.0 / np.log(r)) * (r - 1) * 2)  # number of half cycles
    np.testing.assert_allclose(t_cross, expected, atol=2e-3)
    spectrum = np.abs(np.fft.rfft(u)) ** 2
    freqs = np.fft.rfftfreq(u.size, DT)
    assert spectrum[freqs > 1.0].sum() / spectrum.sum() > 0.3
    assert spectrum[freqs > 12.0].sum() / spectrum.sum() < 1e-3


def test_chirp_scales_each_side_to_its_own_range():
    ex = calibration_excitation(80.0, 20.0, DT, chirp_amplitude_fraction=0.25)
    u = ex.u_kpa[ex.segment_slice("chirp")]
    assert np.max(u) == pytest.approx(20.0, rel=1e-3)
    assert np.min(u) == pytest.approx(-5.0, rel=1e-3)


def test_u_at_reproduces_the_samples_and_is_zero_outside():
    ex = calibration_excitation(60.0, 40.0, DT, loops=3, loop_period_s=8.0, chirp_duration_s=30.0)
    values = np.array([ex.u_at(t) for t in ex.t_s])
    np.testing.assert_allclose(values, ex.u_kpa, atol=1e-9)
    assert ex.u_at(-0.5) == 0.0
    assert ex.u_at(ex.duration_s) == 0.0
    assert ex.u_at(1e6) == 0.0
    # between samples it is the continuous waveform (quarter period of loop 1 is its peak)
    assert ex.u_at(2.0) == pytest.approx(60.0)
    assert ex.u_at(6.0) == pytest.approx(-40.0)
    assert ex.u_at(8.0 + 2.0) == pytest.approx(60.0 * 2 / 3)


def test_protocol_style_short_calibration():
    ex = calibration_excitation(30.0, 30.0, 0.005, loops=4, loop_period_s=8.0, chirp_duration_s=30.0)
    assert ex.duration_s == pytest.approx(62.0)
    assert ex.t_s.size == 12400
    assert [s["name"] for s in ex.segments][-1] == "chirp"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_flex_kpa": 0.0}, "max_flex_kpa: must be a finite number > 0"),
        ({"max_ext_kpa": -10.0}, "max_ext_kpa: must be a finite number > 0"),
        ({"dt": float("nan")}, "dt: must be a finite number > 0"),
        ({"loops": 1}, "loops: must be an integer >= 2"),
        ({"loops": 2.5}, "loops: must be an integer >= 2"),
        ({"chirp_end_hz": 50.0}, "chirp_end_hz: 50.0 Hz is not below the Nyquist frequency 50 Hz"),
        ({"chirp_start_hz": 10.0}, r"chirp_start_hz \(10.0\) must be below chirp_end_hz \(10.0\)"),
        ({"chirp_amplitude_fraction": 1.5}, "chirp_amplitude_fraction: must be <= 1"),
        ({"loop_period_s": 0.05}, "loop_period_s: 0.05 s is under 8 samples"),
    ],
)
def test_bad_settings_raise_controller_error_naming_them(kwargs, match):
    args = {"max_flex_kpa": 60.0, "max_ext_kpa": 40.0, "dt": DT}
    args.update(kwargs)
    positional = [args.pop("max_flex_kpa"), args.pop("max_ext_kpa"), args.pop("dt")]
    with pytest.raises(ControllerError, match=match):
        calibration_excitation(*positional, **args)


def test_unknown_segment():
    ex = calibration_excitation(60.0, 40.0, DT)
    with pytest.raises(ControllerError, match="no segment 'loop9'"):
        ex.segment_slice("loop9")
