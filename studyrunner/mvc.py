"""Per-muscle maximal voluntary contraction (Section V-A).

The envelope is the one the analysis uses: band-pass 20-450 Hz, then a
300 ms moving RMS; the MVC value of a trial is the envelope's peak.
"""
from __future__ import annotations

__all__ = ["mvc_peak_mv"]

import numpy as np

from controller.emg import rms_envelope


def mvc_peak_mv(emg_mv: np.ndarray, rate_hz: float, channels: list[str]) -> dict[str, float]:
    """Peak of each channel's RMS envelope over one MVC trial, in mV."""
    data = np.asarray(emg_mv, dtype=float)
    if data.ndim != 2 or data.shape[1] != len(channels) or data.shape[0] < int(0.6 * rate_hz):
        return {}
    envelope = rms_envelope(data, rate_hz)
    return {name: float(np.nanmax(envelope[:, i])) for i, name in enumerate(channels)}
