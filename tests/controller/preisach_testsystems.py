"""Known hysteretic systems and calibration inputs for the static-map tests.

:class:`RelayPreisach` is a genuine discrete Preisach model: individual relay
hysterons (+1/-1) on a grid of thresholds ``alpha > beta``, switched one by
one, plus reversible relays on the diagonal. It shares no code with
``controller.preisach`` (no Everett function, no memory staircase), so it is
an independent reference for it.
"""
from __future__ import annotations

import numpy as np

P_FLEX_KPA = 60.0
P_EXT_KPA = 40.0
N_PER_LOOP = 2000  # 20 s at 100 Hz


class RelayPreisach:
    """Relays on ``[lo, hi]^2`` (``alpha > beta``) with a Gaussian weight density plus reversible relays.

    Density: Gaussian in the relay centre ``(alpha + beta) / 2`` (around
    ``centre_kpa``, spread ``spread_kpa``) times a Gaussian in its half-width
    ``(alpha - beta) / 2`` (around ``half_width_kpa``, spread ``width_spread_kpa``).
    A fraction ``reversible`` of the weight sits on single-threshold relays
    (``alpha = beta``). Output ``offset_deg + gain_deg * sum(w s)``.
    The start state is demagnetised by a decaying alternating input.
    """

    def __init__(
        self,
        lo_kpa: float = -P_EXT_KPA,
        hi_kpa: float = P_FLEX_KPA,
        n: int = 140,
        centre_kpa: float = 5.0,
        spread_kpa: float = 30.0,
        half_width_kpa: float = 12.0,
        width_spread_kpa: float = 8.0,
        reversible: float = 0.35,
        gain_deg: float = 80.0,
        offset_deg: float = 3.0,
    ):
        x = np.linspace(lo_kpa, hi_kpa, n)
        a, b = np.meshgrid(x, x, indexing="ij")
        keep = a > b
        self.alpha, self.beta = a[keep], b[keep]
        centre, half = 0.5 * (a + b)[keep], 0.5 * (a - b)[keep]
        w = np.exp(-0.5 * ((centre - centre_kpa) / spread_kpa) ** 2) * np.exp(
            -0.5 * ((half - half_width_kpa) / width_spread_kpa) ** 2
        )
        wd = np.exp(-0.5 * ((x - centre_kpa) / (1.2 * spread_kpa)) ** 2)
        self.w = (1.0 - reversible) * w / w.sum()
        self.threshold = x
        self.wd = reversible * wd / wd.sum()
        self.gain_deg, self.offset_deg = gain_deg, offset_deg
        self.lo_kpa, self.hi_kpa = lo_kpa, hi_kpa
        self.state = -np.ones(self.alpha.size)
        self.demagnetise()

    def step(self, u_kpa: float) -> float:
        s = self.state
        s[u_kpa >= self.alpha] = 1.0
        s[u_kpa <= self.beta] = -1.0
        sd = np.where(u_kpa >= self.threshold, 1.0, -1.0)
        return self.offset_deg + self.gain_deg * float(self.w @ s + self.wd @ sd)

    def run(self, u_kpa: np.ndarray) -> np.ndarray:
        return np.array([self.step(float(v)) for v in u_kpa])

    def demagnetise(self, steps: int = 50) -> None:
        self.state[:] = -1.0
        for k in range(steps):
            f = 1.0 - k / steps
            self.step(self.hi_kpa * f)
            self.step(self.lo_kpa * f)
        self.step(0.0)

    def everett(self, a_kpa: float, b_kpa: float) -> float:
        """Output drop from ``a`` down to ``b`` after positive saturation then rising from the minimum."""
        saved = self.state.copy()
        self.step(self.hi_kpa)
        self.step(self.lo_kpa)
        top = self.step(a_kpa)
        bottom = self.step(b_kpa)
        self.state = saved
        return top - bottom


def concentric_inputs(
    n_loops: int = 4, p_flex: float = P_FLEX_KPA, p_ext: float = P_EXT_KPA, n: int = N_PER_LOOP
) -> list[np.ndarray]:
    """One sine period per loop, starting at 0 kPa and rising, amplitudes ``1 - i / n_loops`` of each side."""
    s = np.sin(2.0 * np.pi * np.arange(n) / n)
    return [np.where(s >= 0.0, (1.0 - i / n_loops) * p_flex * s, (1.0 - i / n_loops) * p_ext * s) for i in range(n_loops)]


def calibration(
    system: RelayPreisach, noise_db: float | None = 30.0, seed: int = 0, n_loops: int = 4
) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray, np.ndarray]:
    """Drive ``system`` (from its present state) through the loops back to back.

    Returns ``(loops, u_all, theta_clean)``; ``loops`` carry the noisy angle
    (Gaussian noise ``noise_db`` below the angle's RMS) unless ``noise_db`` is None.
    """
    inputs = concentric_inputs(n_loops)
    u_all = np.concatenate(inputs)
    clean = system.run(u_all)
    theta = clean.copy()
    if noise_db is not None:
        rng = np.random.default_rng(seed)
        theta += rng.normal(0.0, np.sqrt(np.mean(clean**2)) * 10 ** (-noise_db / 20), clean.size)
    n = inputs[0].size
    loops = [(u_all[i * n : (i + 1) * n], theta[i * n : (i + 1) * n]) for i in range(n_loops)]
    return loops, u_all, clean
