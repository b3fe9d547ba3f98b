"""A known Hammerstein system (relay Preisach hysteresis, then a 2 Hz second-order P(z))
shared by the identification tests and benchmarks/bench_controller.py."""
from __future__ import annotations

import numpy as np
from scipy import signal

DT = 0.01
MAX_FLEX_KPA, MAX_EXT_KPA = 60.0, 45.0


def preisach_system(u_kpa: np.ndarray, n_grid: int = 24, span_deg: float = 30.0) -> np.ndarray:
    """Static hysteresis: relay hysterons (alpha >= beta) on a grid, Gaussian weights near the diagonal."""
    scale = max(MAX_FLEX_KPA, MAX_EXT_KPA)
    x = np.asarray(u_kpa, dtype=float) / scale
    levels = np.linspace(-1.0, 1.0, n_grid)
    a, b = np.meshgrid(levels, levels, indexing="ij")
    keep = a >= b
    alpha, beta = a[keep], b[keep]
    weight = np.exp(-((alpha - beta) / 0.5) ** 2) * (1.0 + 0.3 * (alpha + beta))
    weight /= weight.sum()
    state = np.where(alpha + beta < 0.0, 1.0, -1.0)  # demagnetised start (staircase on alpha = -beta)
    out = np.empty(x.size)
    for i, xi in enumerate(x):
        state[xi >= alpha] = 1.0
        state[xi <= beta] = -1.0
        out[i] = 0.6 * float(weight @ state) + 0.4 * xi
    return span_deg * out


def true_plant(dt: float = DT, bandwidth_hz: float = 2.0, zeta: float = 0.7) -> tuple[list[float], list[float]]:
    """P(z) = (b0 + b1 z^-1) / (1 + a1 z^-1 + a2 z^-2): poles of a 2 Hz second-order system, zero at -0.3, DC 1."""
    wn = 2.0 * np.pi * bandwidth_hz
    p = np.exp((-zeta * wn + 1j * wn * np.sqrt(1 - zeta**2)) * dt)
    a = [1.0, -2.0 * p.real, abs(p) ** 2]
    b0 = sum(a) / 1.3
    return [b0, 0.3 * b0], a


def simulate(u: np.ndarray, seed: int = 0) -> np.ndarray:
    """The system's angle for input ``u`` with 30 dB measurement noise."""
    b, a = true_plant()
    clean = signal.lfilter(b, a, preisach_system(u))
    noise = np.random.default_rng(seed).normal(scale=np.std(clean) * 10 ** (-30 / 20), size=u.size)
    return clean + noise
