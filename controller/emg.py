"""EMG envelope of Section V-A: band-pass 20-450 Hz, 300 ms moving RMS.

Pure computation shared by the runner (MVC values shown and stored during a
session) and the analysis (normalised activation), so both use one filter.
"""
from __future__ import annotations

__all__ = ["bandpass_emg", "rms_envelope", "EMG_BAND_HZ", "RMS_WINDOW_S"]

import numpy as np
from scipy import signal

EMG_BAND_HZ = (20.0, 450.0)
RMS_WINDOW_S = 0.300
_FILTER_ORDER = 4  # scipy butter N for a band-pass: an 8th-order filter, applied forward-backward


def bandpass_emg(emg_mv: np.ndarray, rate_hz: float, band_hz: tuple[float, float] = EMG_BAND_HZ) -> np.ndarray:
    """Zero-phase Butterworth band-pass along axis 0 (Section V-A: 20-450 Hz), order 4 per edge.

    The upper edge is limited to 0.95 of Nyquist so the filter exists at any
    rate (at 1037 Hz Nyquist is 518.5 Hz and 450 Hz is kept).
    """
    data = np.asarray(emg_mv, dtype=float)
    nyquist = rate_hz / 2.0
    high = min(band_hz[1], 0.95 * nyquist)
    sos = signal.butter(_FILTER_ORDER, [band_hz[0], high], btype="bandpass", fs=rate_hz, output="sos")
    padlen = min(3 * (2 * len(sos) + 1), data.shape[0] - 1)
    return signal.sosfiltfilt(sos, data, axis=0, padlen=max(padlen, 0))


def rms_envelope(emg_mv: np.ndarray, rate_hz: float, window_s: float = RMS_WINDOW_S,
                 band_hz: tuple[float, float] = EMG_BAND_HZ) -> np.ndarray:
    """Band-pass then centred moving RMS over ``window_s`` (Section V-A: 300 ms).

    Returns an array of the input's shape in the input's unit (mV). The
    window is shortened symmetrically at the ends (mean over the samples
    available), so the envelope has no zero-padding dip.
    """
    data = np.asarray(emg_mv, dtype=float)
    squeeze = data.ndim == 1
    if squeeze:
        data = data[:, None]
    filtered = bandpass_emg(data, rate_hz, band_hz)
    n = max(1, int(round(window_s * rate_hz)))
    power = np.square(filtered)
    csum = np.vstack([np.zeros((1, power.shape[1])), np.cumsum(power, axis=0)])
    idx = np.arange(power.shape[0])
    lo = np.clip(idx - n // 2, 0, power.shape[0])
    hi = np.clip(idx - n // 2 + n, 0, power.shape[0])
    env = np.sqrt((csum[hi] - csum[lo]) / (hi - lo)[:, None])
    return env[:, 0] if squeeze else env
