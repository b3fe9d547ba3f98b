"""Random Hammerstein test plants that the identification was not tuned on.

Shared by ``test_identify_foreign_plants.py`` and ``benchmarks/bench_identification.py``
(which puts this folder on ``sys.path``, as ``bench_controller.py`` does for
``hammerstein_testsystem``). Neither the simulator of ``hardware/sim`` nor a Preisach
model: the static part is one of

- ``play``: a generalised Prandtl-Ishlinskii operator, a weighted sum of play
  (backlash) operators of random widths, then a random monotone (saturating or
  stiffening, asymmetric) output function;
- ``bouc-wen``: the rate-independent Bouc-Wen model ``dz/dx = A - (beta sign(dx z) + gamma) |z|^n``
  in the normalised input ``x``, integrated with RK4 on sub-steps of the input,
  output a linear part plus the hysteretic state;

followed by a second-order ``P(z) = b0 (1 - q z^-1) / (1 + a1 z^-1 + a2 z^-2)`` with unit DC
gain, complex poles of a continuous second-order system with natural frequency
0.5-3 Hz (damping 0.25-0.9, mapped by ``z = exp(s dt)``) and its zero ``q`` anywhere in
(-0.9, 0.9). The calibration recording is the runner's excitation
(:func:`controller.excitation.calibration_excitation`: four loops then the chirp) for a
random per-user pressure range; the angle carries white sensor noise, a slow
coloured drift (the wrist is never perfectly still) and the quantisation of the
AMT22 14-bit absolute encoder (360 / 2^14 deg).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from controller.excitation import Excitation, calibration_excitation

__all__ = ["DT", "ENCODER_STEP_DEG", "ForeignPlant", "Recording", "random_plant", "plant_set", "frequency_errors"]

DT = 0.01
ENCODER_STEP_DEG = 360.0 / 2**14
KINDS = ("play", "bouc-wen")


@dataclass(frozen=True)
class Recording:
    """One calibration trial of a plant: what ``identify`` gets, and the true intermediate signal."""

    excitation: Excitation
    theta_deg: np.ndarray  # measured: noisy, quantised
    v_deg: np.ndarray  # true output of the static part (not measurable)

    @property
    def t_s(self) -> np.ndarray:
        return self.excitation.t_s

    @property
    def u_kpa(self) -> np.ndarray:
        return self.excitation.u_kpa

    @property
    def segments(self) -> list[dict]:
        return self.excitation.segments


@dataclass(frozen=True)
class ForeignPlant:
    """A random hysteresis + P(z) plant (module docstring); ``params`` those of the hysteresis."""

    kind: str
    seed: int
    max_flex_kpa: float
    max_ext_kpa: float
    params: dict
    num: tuple[float, float]
    den: tuple[float, float, float]
    fn_hz: float
    zeta: float
    zero: float
    noise_deg: float
    drift_deg: float
    dt: float = DT

    # -- the static part -----------------------------------------------------------
    def static(self, u_kpa: np.ndarray) -> np.ndarray:
        """The hysteresis output ``v`` (deg) for the input sequence, from the demagnetised start at 0."""
        x = np.asarray(u_kpa, dtype=float) / max(self.max_flex_kpa, self.max_ext_kpa)
        p = self.params
        if self.kind == "play":
            h = _play_sum(x, np.asarray(p["radii"]), np.asarray(p["weights"]))
            s = p["lin"] * x + h
        else:
            s = p["lin"] * x + p["hyst"] * _bouc_wen(x, p["beta"], p["gamma"], p["n"])
        # monotone output function s + c2 s|s| + c3 s^3 (random_plant keeps its slope >= 0.2)
        out = s + p["c2"] * s * np.abs(s) + p["c3"] * s**3
        return p["span_deg"] * out + p["offset_deg"]

    # -- the dynamics ----------------------------------------------------------------
    def freqresp(self, f_hz: np.ndarray) -> np.ndarray:
        """True ``P(e^{j 2 pi f dt})`` (unit DC gain)."""
        _, h = signal.freqz(self.num, self.den, worN=np.asarray(f_hz, dtype=float), fs=1.0 / self.dt)
        return h

    def lti(self, v: np.ndarray) -> np.ndarray:
        """``P`` applied to ``v`` with the plant at rest under ``v[0]`` before the start."""
        v = np.asarray(v, dtype=float)
        return v[0] + signal.lfilter(self.num, self.den, v - v[0])

    # -- a calibration trial ---------------------------------------------------------
    def recording(self, noise_seed: int | None = None) -> Recording:
        """The 140 s calibration (loops + chirp) at ``dt`` with noise, drift and quantisation."""
        exc = calibration_excitation(self.max_flex_kpa, self.max_ext_kpa, self.dt)
        v = self.static(exc.u_kpa)
        clean = self.lti(v)
        rng = np.random.default_rng(self.seed + 7919 if noise_seed is None else noise_seed)
        white = rng.normal(scale=self.noise_deg, size=clean.size)
        pole = np.exp(-2.0 * np.pi * 0.2 * self.dt)  # drift: first-order noise below 0.2 Hz
        drift = signal.lfilter([1.0], [1.0, -pole], rng.normal(size=clean.size))
        drift *= self.drift_deg / max(float(np.std(drift)), 1e-12)
        theta = ENCODER_STEP_DEG * np.round((clean + white + drift) / ENCODER_STEP_DEG)
        return Recording(exc, theta, v)


def _play_sum(x: np.ndarray, radii: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``sum_i w_i F_{r_i}[x]``, each play operator started at 0 (vectorised over the operators)."""
    state = np.zeros(radii.size)
    out = np.empty(x.size)
    for k, xk in enumerate(x):
        state = np.minimum(np.maximum(state, xk - radii), xk + radii)
        out[k] = weights @ state
    return out


def _bouc_wen(x: np.ndarray, beta: float, gamma: float, n: float) -> np.ndarray:
    """State ``z`` of ``dz/dx = 1 - (beta sign(dx z) + gamma) |z|^n`` (A = 1), normalised to its
    saturation ``(beta + gamma)^(-1/n)``; RK4 on input sub-steps of at most 0.005."""
    z_sat = (beta + gamma) ** (-1.0 / n)

    def rate(z: float, direction: float) -> float:
        return 1.0 - (beta * np.sign(direction * z) + gamma) * abs(z) ** n

    z = 0.0
    out = np.empty(x.size)
    prev = 0.0
    for k, xk in enumerate(x.tolist()):
        dx = xk - prev
        m = max(1, int(np.ceil(abs(dx) / 0.005)))
        h = dx / m
        for _ in range(m):
            k1 = rate(z, h)
            k2 = rate(z + 0.5 * h * k1, h)
            k3 = rate(z + 0.5 * h * k2, h)
            k4 = rate(z + h * k3, h)
            z += h * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0
        prev = xk
        out[k] = z / z_sat
    return out


def _second_order(fn_hz: float, zeta: float, zero: float, dt: float) -> tuple[tuple, tuple]:
    wn = 2.0 * np.pi * fn_hz
    pole = np.exp((-zeta * wn + 1j * wn * np.sqrt(1.0 - zeta**2)) * dt)
    den = (1.0, -2.0 * pole.real, abs(pole) ** 2)
    b0 = sum(den) / (1.0 - zero)
    return (b0, -zero * b0), den


def random_plant(seed: int, kind: str | None = None) -> ForeignPlant:
    """One random plant (module docstring); ``kind`` alternates with the seed unless given."""
    rng = np.random.default_rng(seed)
    kind = kind or KINDS[seed % 2]
    if kind == "play":
        n_ops = 8
        r_max = rng.uniform(0.1, 0.4)
        radii = np.linspace(0.0, r_max, n_ops)
        weights = np.exp(-rng.uniform(0.0, 4.0) * np.arange(n_ops) / n_ops)
        weights *= rng.uniform(0.4, 0.8) / weights.sum()
        params: dict = {"radii": radii.tolist(), "weights": weights.tolist(), "lin": 0.0}
        params["lin"] = 1.0 - float(weights.sum())
    else:
        beta = rng.uniform(0.5, 3.0)
        params = {"beta": beta, "gamma": rng.uniform(-0.5, 0.5) * beta, "n": float(rng.choice([1.0, 2.0])),
                  "hyst": rng.uniform(0.3, 0.7)}
        params["lin"] = 1.0 - params["hyst"]
    # |s| <= 1, so s + c2 s|s| + c3 s^3 has slope >= 1 - 2 |c2| - 3 max(-c3, 0) >= 0.2
    params |= {"c2": rng.uniform(-0.25, 0.25), "c3": rng.uniform(-0.1, 0.3),
               "span_deg": rng.uniform(12.0, 30.0), "offset_deg": rng.uniform(-3.0, 3.0)}
    fn_hz = rng.uniform(0.5, 3.0)
    zeta = rng.uniform(0.25, 0.9)
    zero = rng.uniform(-0.9, 0.9)
    num, den = _second_order(fn_hz, zeta, zero, DT)
    return ForeignPlant(
        kind=kind, seed=seed, max_flex_kpa=rng.uniform(40.0, 80.0), max_ext_kpa=rng.uniform(30.0, 60.0),
        params=params, num=num, den=den, fn_hz=fn_hz, zeta=zeta, zero=zero,
        noise_deg=rng.uniform(0.02, 0.1), drift_deg=rng.uniform(0.02, 0.1),
    )


def plant_set(n: int, first_seed: int = 0) -> list[ForeignPlant]:
    """``n`` plants of seeds ``first_seed, first_seed + 1, ...`` (play and Bouc-Wen alternating)."""
    return [random_plant(s) for s in range(first_seed, first_seed + n)]


def frequency_errors(num, den, plant: ForeignPlant, f_lo_hz: float = 0.1, f_hi_hz: float = 5.0,
                     n: int = 200) -> tuple[float, float]:
    """Worst relative gain error and worst phase error (deg) of ``num/den`` against the plant's
    unit-DC ``P`` on a log grid from ``f_lo_hz`` to ``f_hi_hz``."""
    f = np.geomspace(f_lo_hz, f_hi_hz, n)
    h_true = plant.freqresp(f)
    _, h = signal.freqz(num, den, worN=f, fs=1.0 / plant.dt)
    ratio = h / h_true
    return float(np.max(np.abs(np.abs(ratio) - 1.0))), float(np.max(np.abs(np.angle(ratio, deg=True))))
