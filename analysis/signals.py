"""Signal processing behind the per-trial metrics (Sections IV-A, V-A).

- :func:`emg_envelope`: band-pass 20-450 Hz then 300 ms moving RMS (Section V-A),
  the same filter the runner used for the MVC values (``controller.emg``).
- :func:`mvc_fraction`: mean envelope as a fraction of the participant's MVC.
- :func:`second_derivative`: Savitzky-Golay second derivative of the encoder
  angle, for the mean absolute acceleration of Section V-B-1 (Fig. 6).
- :func:`xcorr_lag_s`: delay at the cross-correlation peak (Section IV-A).
- :func:`nrmse` / :func:`rmse`: tracking error, normalised by the reference's
  peak-to-peak amplitude (Section IV-A).
"""
from __future__ import annotations

__all__ = [
    "ACCEL_WINDOW_S",
    "ACCEL_POLYORDER",
    "emg_envelope",
    "mvc_fraction",
    "second_derivative",
    "xcorr_lag_s",
    "rmse",
    "nrmse",
]

import math

import numpy as np
from scipy import signal

from controller.emg import EMG_BAND_HZ, RMS_WINDOW_S, rms_envelope

from .errors import AnalysisError

ACCEL_WINDOW_S = 0.1
"""Savitzky-Golay window for the acceleration (about 0.1 s; 11 samples at 100 Hz)."""
ACCEL_POLYORDER = 3
"""Local cubic fit (for the even 2nd derivative this equals a quadratic fit)."""


def emg_envelope(emg_mv: np.ndarray, rate_hz: float) -> np.ndarray:
    """RMS envelope of raw EMG in mV (Section V-A).

    Zero-phase Butterworth band-pass 20-450 Hz (order 4 per edge: 8th-order band-pass) (second-order
    sections through ``scipy.signal.sosfiltfilt``, so the magnitude response is
    squared and there is no phase lag), then a centred 300 ms moving RMS whose
    window shrinks symmetrically at the ends. The computation lives in
    :mod:`controller.emg` so the runner's MVC values and the analysis use one
    filter; this function checks the input and forwards. Works along axis 0.
    """
    data = np.asarray(emg_mv, dtype=float)
    if data.ndim not in (1, 2):
        raise AnalysisError(f"EMG must be 1-D or 2-D (samples x channels), got {data.ndim}-D")
    if not rate_hz > 2.0 * EMG_BAND_HZ[0]:
        raise AnalysisError(f"EMG rate {rate_hz:g} Hz is too low for the {EMG_BAND_HZ[0]:g} Hz high-pass")
    min_samples = int(round(RMS_WINDOW_S * rate_hz))
    if data.shape[0] < min_samples:
        raise AnalysisError(
            f"EMG has {data.shape[0]} samples, fewer than one {RMS_WINDOW_S * 1000:.0f} ms window "
            f"({min_samples} samples at {rate_hz:g} Hz)"
        )
    if not np.all(np.isfinite(data)):
        raise AnalysisError("EMG contains non-finite samples")
    return rms_envelope(data, rate_hz)


def mvc_fraction(envelope_mv: np.ndarray, mvc_mv: float) -> float:
    """Mean of an RMS envelope as a fraction of the MVC envelope peak (Section V-A).

    ``mvc_mv`` is the peak of the same envelope during the maximal voluntary
    contraction; 1.0 means "as active as the MVC on average".
    """
    if not (math.isfinite(mvc_mv) and mvc_mv > 0.0):
        raise AnalysisError(f"MVC must be a positive number of mV, got {mvc_mv!r}")
    env = np.asarray(envelope_mv, dtype=float)
    if env.size == 0:
        raise AnalysisError("empty EMG envelope")
    return float(np.mean(env) / mvc_mv)


def second_derivative(x: np.ndarray, rate_hz: float, window_s: float = ACCEL_WINDOW_S,
                      polyorder: int = ACCEL_POLYORDER) -> np.ndarray:
    """Second time derivative of a uniformly sampled signal (unit per s^2).

    Used for the mean absolute acceleration (smoothness score of Section
    V-B-1, Fig. 6). Double differencing a quantised encoder angle (14 bit:
    0.022 deg steps) at 100 Hz amplifies the step noise by 1/dt^2; instead a
    Savitzky-Golay filter fits a local cubic over ``window_s`` (rounded to an
    odd number of samples, at least ``polyorder + 2``) and takes its second
    derivative (``scipy.signal.savgol_filter``, ``deriv=2``, ``mode="interp"``
    at the ends). It is exact for polynomials up to degree ``polyorder``; its
    -3 dB band edge is about 13 Hz at 100 Hz with 11 samples, above the
    oscillations of Fig. 6a, and quantisation alone leaves a floor near
    3.5 deg/s^2 in the mean absolute value.
    """
    data = np.asarray(x, dtype=float)
    if data.ndim != 1:
        raise AnalysisError("second_derivative takes a 1-D signal")
    if not rate_hz > 0:
        raise AnalysisError(f"sample rate must be positive, got {rate_hz!r}")
    n = int(round(window_s * rate_hz))
    n = max(n, polyorder + 2)
    if n % 2 == 0:
        n += 1
    if data.size < n:
        raise AnalysisError(f"signal has {data.size} samples, fewer than the {n}-sample derivative window")
    return signal.savgol_filter(data, n, polyorder, deriv=2, delta=1.0 / rate_hz, mode="interp")


def xcorr_lag_s(reference: np.ndarray, measured: np.ndarray, rate_hz: float, max_lag_s: float,
                max_lead_s: float | None = None) -> float:
    """Delay of ``measured`` behind ``reference`` at the cross-correlation peak (Section IV-A).

    For every integer delay ``k`` from ``-max_lead_s`` (default ``max_lag_s``)
    to ``+max_lag_s`` the Pearson
    correlation of ``reference[i]`` with ``measured[i + k]`` over their
    overlap is computed (sums from an FFT cross-correlation and running sums,
    so a shrinking overlap does not pull the peak toward zero, unlike the raw
    correlation sum). The delay with the largest score is refined by a
    parabola through it and its two neighbours (the paper takes the integer
    delay; the refinement moves it by less than one sample). Positive when
    the measured signal lags the reference. For a periodic reference use
    ``max_lag_s`` below half the period so the peak is unique.
    """
    ref = np.asarray(reference, dtype=float)
    mea = np.asarray(measured, dtype=float)
    if ref.shape != mea.shape or ref.ndim != 1:
        raise AnalysisError(f"reference and measured must be 1-D of equal length, got {ref.shape} and {mea.shape}")
    n = ref.size
    max_lag = min(int(math.floor(max_lag_s * rate_hz)), n // 2)
    max_lead = min(int(math.floor((max_lag_s if max_lead_s is None else max_lead_s) * rate_hz)), n // 2)
    if max_lag < 1 or max_lead < 0 or n < 4:
        raise AnalysisError(f"cannot estimate a lag from {n} samples with max lag {max_lag_s:g} s")
    if not (np.all(np.isfinite(ref)) and np.all(np.isfinite(mea))):
        raise AnalysisError("lag estimate needs finite signals")
    lags = np.arange(-max_lead, max_lag + 1)
    # c[k] = sum_i ref[i] * mea[i + k]; scipy's correlate(mea, ref) puts lag k at index k + n - 1
    full = signal.correlate(mea, ref, mode="full", method="auto")
    sxy = full[lags + n - 1]
    cr = np.concatenate([[0.0], np.cumsum(ref)])
    cr2 = np.concatenate([[0.0], np.cumsum(ref * ref)])
    cm = np.concatenate([[0.0], np.cumsum(mea)])
    cm2 = np.concatenate([[0.0], np.cumsum(mea * mea)])
    # overlap: i in [max(0, -k), min(n, n - k)), measured index i + k
    r_lo = np.maximum(0, -lags)
    r_hi = np.minimum(n, n - lags)
    m_lo = r_lo + lags
    m_hi = r_hi + lags
    count = (r_hi - r_lo).astype(float)
    sx = cr[r_hi] - cr[r_lo]
    sx2 = cr2[r_hi] - cr2[r_lo]
    sy = cm[m_hi] - cm[m_lo]
    sy2 = cm2[m_hi] - cm2[m_lo]
    cov = sxy - sx * sy / count
    var = (sx2 - sx * sx / count) * (sy2 - sy * sy / count)
    with np.errstate(invalid="ignore", divide="ignore"):
        score = np.where(var > 0, cov / np.sqrt(np.where(var > 0, var, 1.0)), -np.inf)
    if not np.any(np.isfinite(score)):
        raise AnalysisError("lag estimate needs signals that vary")
    best = int(np.argmax(score))
    offset = 0.0
    if 0 < best < lags.size - 1 and np.all(np.isfinite(score[best - 1: best + 2])):
        y0, y1, y2 = score[best - 1], score[best], score[best + 1]
        denom = y0 - 2.0 * y1 + y2
        if denom < 0:
            offset = float(np.clip(0.5 * (y0 - y2) / denom, -0.5, 0.5))
    return float((lags[best] + offset) / rate_hz)


def rmse(reference: np.ndarray, measured: np.ndarray) -> float:
    """Root mean squared error between two equally long signals (Section IV-A)."""
    ref = np.asarray(reference, dtype=float)
    mea = np.asarray(measured, dtype=float)
    if ref.shape != mea.shape or ref.size == 0:
        raise AnalysisError(f"RMSE needs two non-empty signals of one shape, got {ref.shape} and {mea.shape}")
    return float(np.sqrt(np.mean(np.square(mea - ref))))


def nrmse(reference: np.ndarray, measured: np.ndarray, peak_to_peak: float | None = None) -> float:
    """RMSE over the reference's peak-to-peak amplitude (Section IV-A, Fig. 5).

    ``peak_to_peak`` defaults to ``max(reference) - min(reference)``; the
    metrics pass the nominal ``2 * amplitude_deg`` of the trajectory.
    """
    ref = np.asarray(reference, dtype=float)
    span = float(np.ptp(ref)) if peak_to_peak is None else float(peak_to_peak)
    if not span > 0:
        raise AnalysisError(f"NRMSE needs a reference with a positive peak-to-peak amplitude, got {span:g}")
    return rmse(ref, measured) / span
