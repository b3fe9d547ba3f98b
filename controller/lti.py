"""Discrete-time linear dynamics P(z) and its output-error identification (Section III-B-2).

``DiscreteTF`` holds a rational transfer function in powers of ``z^-1``,

.. math:: H(z) = \\frac{n_0 + n_1 z^{-1} + \\dots}{1 + d_1 z^{-1} + \\dots}

with the sample time ``dt`` in seconds. ``fit_output_error`` identifies the residual
dynamics of the Hammerstein model, Eq. 15 / Eq. 13 of the paper:

.. math:: P(z, \\lambda) = \\frac{b_0 + b_1 z^{-1}}{1 + a_1 z^{-1} + a_2 z^{-2}}, \\qquad
          e(t, \\lambda) = \\theta(t) - P(z, \\lambda) \\tilde u_r(t)

by least squares on the output error (the paper used Gauss-Newton in the Matlab System
Identification Toolbox; here Levenberg-Marquardt, ``scipy.optimize.least_squares``).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from scipy import optimize, signal

from ._validate import positive
from .errors import IdentificationError, ModelError

__all__ = [
    "DiscreteTF",
    "TFStepper",
    "OEFit",
    "fit_output_error",
    "poly_from_reflection",
    "reflection_from_poly",
    "reflect_unstable",
    "stable_params",
    "unpack_stable_params",
    "levenberg_marquardt",
    "fit_to_dict",
    "oe_fit_figures",
]

_MIN_SAMPLES = 200
_MIN_HF_POWER_FRACTION = 0.01
_HF_LIMIT_HZ = 1.0
_SATURATION_FRACTION = 0.2
_K_LIMIT = 1.0 - 1e-9  # reflection coefficients are kept strictly inside (-1, 1)


def _coefficients(values: Any, name: str) -> tuple[float, ...]:
    try:
        array = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as error:
        raise ModelError(f"DiscreteTF {name}: not a sequence of numbers ({values!r})") from error
    if array.ndim != 1 or array.size == 0:
        raise ModelError(f"DiscreteTF {name}: needs a non-empty 1-D sequence, got shape {array.shape}")
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        raise ModelError(
            f"DiscreteTF {name}: coefficient {name}[{bad[0]}] is not finite ({array[bad[0]]})"
        )
    return tuple(float(v) for v in array)


@dataclass(frozen=True, init=False)
class DiscreteTF:
    """Rational discrete-time transfer function in powers of ``z^-1`` (Eq. 15, Eq. 16).

    ``num`` and ``den`` are coefficient tuples of ``z^0, z^-1, ...``; the constructor
    divides both by ``den[0]`` so that ``den[0] == 1`` (a zero ``den[0]`` is rejected),
    rejects non-finite coefficients and a sample time ``dt`` that is not a finite
    number of seconds > 0. Instances are immutable and compare by value.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    dt: float

    def __init__(self, num: Sequence[float], den: Sequence[float], dt: float):
        num_t = _coefficients(num, "num")
        den_t = _coefficients(den, "den")
        if den_t[0] == 0.0:
            raise ModelError("DiscreteTF den: den[0] is 0; the leading denominator coefficient must be nonzero")
        dt_f = positive("DiscreteTF", "dt", dt, what="sample time", unit=" s")
        if den_t[0] != 1.0:
            scale = den_t[0]
            num_t = tuple(v / scale for v in num_t)
            den_t = tuple(v / scale for v in den_t)
        object.__setattr__(self, "num", num_t)
        object.__setattr__(self, "den", den_t)
        object.__setattr__(self, "dt", dt_f)

    # -- frequency and time domain -------------------------------------------------
    def freqresp(self, f_hz: np.ndarray) -> np.ndarray:
        """Complex response ``H(e^{j 2 pi f dt})`` at the frequencies ``f_hz`` (Hz)."""
        f = np.asarray(f_hz, dtype=float)
        if not np.all(np.isfinite(f)):
            raise ModelError("DiscreteTF.freqresp f_hz: frequencies must be finite")
        zinv = np.exp(-2j * np.pi * f * self.dt)
        return np.polyval(self.num[::-1], zinv) / np.polyval(self.den[::-1], zinv)

    def simulate(self, u: np.ndarray) -> np.ndarray:
        """Response to the input sequence ``u`` from zero initial state (``scipy.signal.lfilter``)."""
        x = np.asarray(u, dtype=float)
        if x.ndim != 1:
            raise ModelError(f"DiscreteTF.simulate u: needs a 1-D array, got shape {x.shape}")
        return signal.lfilter(self.num, self.den, x)

    def dc_gain(self) -> float:
        """Steady-state gain ``H(1) = sum(num) / sum(den)``; a pole at z = 1 is a ModelError."""
        den_sum = math.fsum(self.den)
        if den_sum == 0.0:
            raise ModelError("DiscreteTF.dc_gain: pole at z = 1, the DC gain is unbounded")
        return math.fsum(self.num) / den_sum

    def _padded(self) -> tuple[np.ndarray, np.ndarray]:
        n = max(len(self.num), len(self.den))
        num = np.zeros(n)
        den = np.zeros(n)
        num[: len(self.num)] = self.num
        den[: len(self.den)] = self.den
        return num, den

    def poles(self) -> np.ndarray:
        """Poles in the z-plane (num and den padded to equal length, so poles at 0 count)."""
        _, den = self._padded()
        return np.roots(den)

    def zeros(self) -> np.ndarray:
        """Finite zeros in the z-plane (num and den padded to equal length, so zeros at 0 count)."""
        num, _ = self._padded()
        if not np.any(num):
            return np.zeros(0, dtype=complex)
        return np.roots(num)

    def is_stable(self) -> bool:
        """True when every pole lies strictly inside the unit circle."""
        poles = self.poles()
        return bool(poles.size == 0 or np.max(np.abs(poles)) < 1.0)

    def stepper(self) -> TFStepper:
        """Per-sample filter object for the control loop (direct form II transposed)."""
        return TFStepper(self)

    # -- serialisation -------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """``{"num": [...], "den": [...], "dt": dt}`` (plain floats, JSON-able)."""
        return {"num": list(self.num), "den": list(self.den), "dt": self.dt}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], dt: float | None = None) -> DiscreteTF:
        """Inverse of ``to_dict``; ``dt`` supplies the sample time when ``data`` has none."""
        if not isinstance(data, Mapping):
            raise ModelError(f"DiscreteTF.from_dict: expected a mapping, got {type(data).__name__}")
        unknown = set(data) - {"num", "den", "dt"}
        if unknown:
            raise ModelError(f"DiscreteTF.from_dict: unknown keys {sorted(unknown)}")
        missing = {"num", "den"} - set(data)
        if missing:
            raise ModelError(f"DiscreteTF.from_dict: missing keys {sorted(missing)}")
        sample_time = data.get("dt", dt)
        if sample_time is None:
            raise ModelError("DiscreteTF.from_dict: no 'dt' in the data and none given")
        return cls(data["num"], data["den"], sample_time)


class TFStepper:
    """One-sample-at-a-time filter state of a ``DiscreteTF`` (direct form II transposed).

    Pure-Python scalar arithmetic (no numpy per call) for the 100 Hz control loop:

    .. math:: y = n_0 x + s_0,\\quad s_i = n_{i+1} x - d_{i+1} y + s_{i+1},\\quad
              s_{N-1} = n_N x - d_N y

    ``step`` refuses a non-finite input (ModelError, state unchanged) so one bad sample
    cannot poison the state. ``reset(x0)`` sets the state to the steady state of a
    constant input ``x0`` (0 by default: zero state).
    """

    __slots__ = ("_b", "_a", "_s", "_order", "tf")

    def __init__(self, tf: DiscreteTF):
        num, den = tf._padded()
        self.tf = tf
        self._b = [float(v) for v in num]
        self._a = [float(v) for v in den]
        self._order = len(self._b) - 1
        self._s = [0.0] * max(self._order, 1)

    def step(self, x: float) -> float:
        """Filter one sample ``x`` and return the output."""
        if x - x != 0.0:
            raise ModelError(f"TFStepper.step: input is not finite ({x}); filter state unchanged")
        b = self._b
        s = self._s
        n = self._order
        if n == 0:
            return b[0] * x
        a = self._a
        y = b[0] * x + s[0]
        for i in range(n - 1):
            s[i] = b[i + 1] * x - a[i + 1] * y + s[i + 1]
        s[n - 1] = b[n] * x - a[n] * y
        return y

    def reset(self, x0: float = 0.0) -> None:
        """Zero state, or the steady state for a constant input ``x0`` (output ``dc_gain * x0``)."""
        n = self._order
        if x0 == 0.0 or n == 0:
            self._s = [0.0] * max(n, 1)
            return
        y = self.tf.dc_gain() * x0
        s = [0.0] * n
        s[n - 1] = self._b[n] * x0 - self._a[n] * y
        for i in range(n - 2, -1, -1):
            s[i] = self._b[i + 1] * x0 - self._a[i + 1] * y + s[i + 1]
        self._s = s


# -- stable polynomial parameterisation (shared with the inverse fit) ----------------
def poly_from_reflection(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Monic polynomial ``[1, a_1..a_n]`` from reflection coefficients (Levinson step-up).

    The polynomial is stable (roots strictly inside the unit circle) iff every
    ``|k_i| < 1`` (Schur-Cohn). Returns ``(a, da_dk)`` with ``da_dk`` of shape
    ``(n + 1, n)``, the exact Jacobian of the step-up recursion
    ``a^(m) = [a^(m-1), 0] + k_m reversed([a^(m-1), 0])``.
    """
    k = np.asarray(k, dtype=float)
    n = k.size
    a = np.zeros(n + 1)
    a[0] = 1.0
    jac = np.zeros((n + 1, n))
    for m in range(1, n + 1):
        prev = a[: m + 1].copy()
        prev_jac = jac[: m + 1].copy()
        a[: m + 1] = prev + k[m - 1] * prev[::-1]
        jac[: m + 1] = prev_jac + k[m - 1] * prev_jac[::-1]
        jac[: m + 1, m - 1] += prev[::-1]
    return a, jac


def reflection_from_poly(a: Sequence[float]) -> np.ndarray:
    """Reflection coefficients of a stable monic polynomial (Levinson step-down)."""
    a = np.asarray(a, dtype=float)
    cur = a / a[0]
    n = cur.size - 1
    k = np.zeros(n)
    for m in range(n, 0, -1):
        km = cur[m]
        if abs(km) >= 1.0:
            raise ModelError(f"reflection_from_poly: polynomial {list(a)} is not stable (|k_{m}| >= 1)")
        k[m - 1] = km
        cur = (cur[:m] - km * cur[m:0:-1]) / (1.0 - km * km)
    return k


def reflect_unstable(a: Sequence[float], radius_limit: float = 0.999) -> np.ndarray:
    """Mirror roots outside the unit circle to ``1 / conj(p)`` and pull roots on it inside."""
    a = np.asarray(a, dtype=float)
    if a.size <= 1:
        return a.copy()
    roots = np.roots(a)
    mag = np.abs(roots)
    outside = mag > 1.0
    roots[outside] = 1.0 / np.conj(roots[outside])
    mag = np.abs(roots)
    big = mag > radius_limit
    roots[big] *= radius_limit / mag[big]
    return np.real(np.poly(roots)) * a[0]



def stable_params(free: np.ndarray, den: Sequence[float]) -> np.ndarray:
    """Parameter vector ``(free..., artanh k...)`` of a fit whose denominator ``den`` (stable) is
    parameterised by its reflection coefficients ``k`` (clipped to 0.999 at the start)."""
    k0 = np.clip(reflection_from_poly(den), -0.999, 0.999)
    return np.concatenate((np.asarray(free, dtype=float), np.arctanh(k0)))


def unpack_stable_params(
    x: np.ndarray, n_free: int, k_limit: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`stable_params`: ``(free, den, k, dden_dk)``, ``k = tanh(theta)`` kept within
    ``+-k_limit`` so every iterate is stable, ``dden_dk`` from :func:`poly_from_reflection`."""
    k = np.clip(np.tanh(x[n_free:]), -k_limit, k_limit)
    den, dden_dk = poly_from_reflection(k)
    return x[:n_free], den, k, dden_dk


def levenberg_marquardt(
    residual: Callable[[np.ndarray], np.ndarray], jacobian: Callable[[np.ndarray], np.ndarray], x0: np.ndarray
) -> tuple[optimize.OptimizeResult, int]:
    """``scipy.optimize.least_squares`` by Levenberg-Marquardt with the analytic Jacobian and tight
    tolerances, as both fits of this package use it; returns the result and its iteration count."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        result = optimize.least_squares(
            residual, x0, jac=jacobian, method="lm", x_scale="jac", max_nfev=2000,
            xtol=1e-12, ftol=1e-12, gtol=1e-12,
        )
    return result, int(result.njev if result.njev is not None else result.nfev)



def fit_to_dict(fit: Any) -> dict[str, Any]:
    """JSON-able dict of a fit result dataclass (:class:`OEFit`, ``InverseFit``): its fields in
    order, a :class:`DiscreteTF` as its own ``to_dict``."""
    out = {}
    for f in fields(fit):
        value = getattr(fit, f.name)
        out[f.name] = value.to_dict() if isinstance(value, DiscreteTF) else value
    return out


# -- output-error identification (Eq. 13, Eq. 15) -----------------------------------
@dataclass(frozen=True)
class OEFit:
    """Result of ``fit_output_error``.

    ``nrmse = ||y - y_hat|| / ||y - mean(y)||`` (0 is perfect), ``vaf_percent =
    100 (1 - var(y - y_hat) / var(y))``, ``residual_std`` the standard deviation of the
    output error with ``len(params)`` degrees of freedom removed, ``n_iter`` Jacobian
    evaluations of the Levenberg-Marquardt solver, ``converged`` its convergence flag.
    """

    tf: DiscreteTF
    nrmse: float
    vaf_percent: float
    residual_std: float
    n_iter: int
    converged: bool
    n_samples: int

    def predict(self, u: np.ndarray) -> np.ndarray:
        """Model output for input ``u``, started at the steady state of ``u[0]`` (as fitted)."""
        u = np.asarray(u, dtype=float)
        return _simulate_from_rest(self.tf.num, self.tf.den, u)

    def to_dict(self) -> dict[str, Any]:
        return fit_to_dict(self)


def _simulate_from_rest(b: Sequence[float], a: Sequence[float], u: np.ndarray) -> np.ndarray:
    """y = P(u - u[0]) + P(1) u[0]: the system at rest under the constant input u[0] before t=0."""
    u0 = float(u[0])
    gain = math.fsum(b) / math.fsum(a)
    return signal.lfilter(b, a, u - u0) + gain * u0


def _check_data(u: np.ndarray, y: np.ndarray, dt: float, n_params: int, segment: str) -> None:
    def fail(message: str) -> None:
        raise IdentificationError(message, segment=segment)

    if u.ndim != 1 or y.ndim != 1:
        fail(f"input and output must be 1-D arrays, got shapes {u.shape} and {y.shape}")
    if u.size != y.size:
        fail(f"input has {u.size} samples but output has {y.size}")
    need = max(_MIN_SAMPLES, 20 * n_params)
    if u.size < need:
        fail(f"too short: {u.size} samples ({u.size * dt:.2f} s), need at least {need}")
    for label, x in (("input", u), ("output", y)):
        bad = np.flatnonzero(~np.isfinite(x))
        if bad.size:
            fail(f"{label} has {bad.size} non-finite values (NaN or inf), first at sample {bad[0]}")
    u_ptp = float(np.ptp(u))
    if u_ptp <= 1e-9 * max(1.0, float(np.max(np.abs(u)))):
        fail(f"input is flat (peak-to-peak {u_ptp:.3g}); nothing excites the dynamics")
    spectrum = np.abs(np.fft.rfft(u - np.mean(u))) ** 2
    freqs = np.fft.rfftfreq(u.size, dt)
    total = float(np.sum(spectrum[1:]))
    high = float(np.sum(spectrum[freqs > _HF_LIMIT_HZ]))
    fraction = high / total if total > 0 else 0.0
    if fraction < _MIN_HF_POWER_FRACTION:
        fail(
            f"no excitation above {_HF_LIMIT_HZ:g} Hz in the input "
            f"({100 * fraction:.2g} % of its power, need {100 * _MIN_HF_POWER_FRACTION:g} %)"
        )
    y_ptp = float(np.ptp(y))
    if y_ptp <= 1e-9 * max(1.0, float(np.max(np.abs(y)))):
        fail(f"output is flat (peak-to-peak {y_ptp:.3g}); the plant did not respond")
    tol = 1e-3 * y_ptp
    for label, extreme in (("maximum", float(np.max(y))), ("minimum", float(np.min(y)))):
        share = float(np.mean(np.abs(y - extreme) <= tol))
        if share >= _SATURATION_FRACTION:
            fail(
                f"output is saturated: {100 * share:.0f} % of samples sit at its {label} "
                f"{extreme:.4g} (limit {100 * _SATURATION_FRACTION:.0f} %)"
            )


def _arx(u: np.ndarray, y: np.ndarray, nb: int, na: int) -> tuple[np.ndarray, np.ndarray]:
    """Equation-error least squares y[t] + a_1 y[t-1].. = b_0 u[t] + b_1 u[t-1].."""
    start = max(na, nb - 1)
    rows = u.size - start
    cols = [-y[start - i : start - i + rows] for i in range(1, na + 1)]
    cols += [u[start - i : start - i + rows] for i in range(nb)]
    phi = np.column_stack(cols)
    theta, *_ = np.linalg.lstsq(phi, y[start:], rcond=None)
    a = np.concatenate(([1.0], theta[:na]))
    return theta[na:], a


def _initial_estimate(u: np.ndarray, y: np.ndarray, nb: int, na: int) -> tuple[np.ndarray, np.ndarray]:
    """ARX start refined by Steiglitz-McBride iterations, poles kept stable by reflection."""
    v = u - u[0]
    w = y - y[0]
    b, a = _arx(v, w, nb, na)
    a = reflect_unstable(a)
    best = (np.inf, b, a)
    for _ in range(30):
        cost = float(np.sum((w - signal.lfilter(b, a, v)) ** 2))
        if cost < best[0]:
            best = (cost, b, a)
        b_new, a_new = _arx(signal.lfilter([1.0], a, v), signal.lfilter([1.0], a, w), nb, na)
        a_new = reflect_unstable(a_new)
        done = np.allclose(a_new, a, rtol=0, atol=1e-10) and np.allclose(b_new, b, rtol=0, atol=1e-10)
        b, a = b_new, a_new
        if done:
            break
    cost = float(np.sum((w - signal.lfilter(b, a, v)) ** 2))
    if cost < best[0]:
        best = (cost, b, a)
    return best[1], best[2]


class _OutputError:
    """Residual and Jacobian of the output error on the scaled signals (Eq. 13).

    The model starts at rest under ``u0 = us[0]``: ``y_hat = (B/A)(us - u0) + (B(1)/A(1)) u0``.
    Parameters ``x = (b_0..b_{nb-1}, artanh k_A...)``; :class:`_MinPhaseOutputError` parameterises
    ``B`` too.
    """

    def __init__(self, us: np.ndarray, ys: np.ndarray, nb: int, na: int) -> None:
        self.ys, self.nb, self.na = ys, nb, na
        self.u0 = float(us[0])
        self.v = us - self.u0
        self.n_num = nb  # numerator parameters (min phase: the gain and nb - 1 reflection coefficients)

    def numerator(self, free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``B`` from its free parameters and ``dB/dfree`` (the identity here)."""
        return free, np.eye(self.nb)

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        free, a, k, da_dk = unpack_stable_params(x, self.n_num, _K_LIMIT)
        return self.numerator(free)[0], a, k, da_dk

    def residual(self, x: np.ndarray) -> np.ndarray:
        b, a, _, _ = self.unpack(x)
        return self.ys - (signal.lfilter(b, a, self.v) + (np.sum(b) / np.sum(a)) * self.u0)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        free, a, k, da_dk = unpack_stable_params(x, self.n_num, _K_LIMIT)
        b, db_dfree = self.numerator(free)
        v, u0, n = self.v, self.u0, self.v.size
        w = signal.lfilter(b, a, v)
        vf = signal.lfilter([1.0], a, v)
        wf = signal.lfilter([1.0], a, w)
        sum_a = float(np.sum(a))
        sum_b = float(np.sum(b))
        jb = np.empty((n, self.nb))
        for i in range(self.nb):
            jb[:, i] = np.concatenate((np.zeros(i), vf[: n - i])) + u0 / sum_a
        ja = np.empty((n, self.na))
        for i in range(1, self.na + 1):
            ja[:, i - 1] = -np.concatenate((np.zeros(i), wf[: n - i])) - u0 * sum_b / sum_a**2
        jtheta = (ja @ da_dk[1:]) * (1.0 - k**2)
        return -np.hstack((jb @ db_dfree, jtheta))


class _MinPhaseOutputError(_OutputError):
    """:class:`_OutputError` with every zero of ``B`` inside the radius ``r``: ``b_i = g r^i c_i``,
    ``x = (g, artanh k_B..., artanh k_A...)``, the monic ``c`` from reflection coefficients
    ``k_B = tanh(.)`` (Schur-Cohn, as for ``A``; the roots of ``B`` are ``r`` times those of ``c``)."""

    def __init__(self, us: np.ndarray, ys: np.ndarray, nb: int, na: int, radius: float) -> None:
        super().__init__(us, ys, nb, na)
        self.powers = radius ** np.arange(nb)

    def numerator(self, free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g, theta = float(free[0]), free[1:]
        kb = np.clip(np.tanh(theta), -_K_LIMIT, _K_LIMIT)
        monic, dmonic_dk = poly_from_reflection(kb)
        jac = np.empty((self.nb, self.nb))
        jac[:, 0] = monic * self.powers
        jac[:, 1:] = g * dmonic_dk * (1.0 - kb**2) * self.powers[:, None]
        return g * monic * self.powers, jac

    @staticmethod
    def params(b: Sequence[float], radius: float) -> np.ndarray:
        """Free numerator parameters of ``b``, zeros beyond ``radius`` mirrored and pulled inside
        (0.999 of it), the DC gain kept."""
        b = np.asarray(b, dtype=float)
        if b.size == 1:
            return b.copy()
        if b[0] == 0.0:  # zero at infinity: start near the rim instead
            b = np.r_[1e-3 * np.sum(np.abs(b)), b[1:]]
        powers = radius ** np.arange(b.size)
        monic = reflect_unstable(b / powers) / b[0]
        total = float(np.sum(monic * powers))
        g = float(np.sum(b)) / total if total != 0.0 else float(b[0])
        k0 = np.clip(reflection_from_poly(monic), -0.999, 0.999)
        return np.r_[g, np.arctanh(k0)]


def _oe_start(
    us: np.ndarray, ys: np.ndarray, nb: int, na: int, init: DiscreteTF | None, su: float, sy: float,
    zero_radius: float | None = None,
) -> np.ndarray:
    """Start vector: ``init`` (rescaled to the signals scaled by ``su``, ``sy``) or ARX + Steiglitz-McBride;
    with ``zero_radius`` the numerator as :meth:`_MinPhaseOutputError.params`."""
    if init is None:
        b0, a0 = _initial_estimate(us, ys, nb, na)
    else:
        if len(init.num) != nb or len(init.den) != na + 1:
            raise ModelError(
                f"fit_output_error init: expected {nb} numerator and {na + 1} denominator "
                f"coefficients, got {len(init.num)} and {len(init.den)}"
            )
        b0, a0 = np.asarray(init.num) * su / sy, reflect_unstable(init.den)
    free = b0 if zero_radius is None else _MinPhaseOutputError.params(b0, zero_radius)
    return stable_params(free, a0)


def oe_fit_figures(tf: DiscreteTF, u: np.ndarray, y: np.ndarray, n_params: int, n_iter: int, converged: bool) -> OEFit:
    """Fit figures of the identified ``tf`` on the unscaled data (see :class:`OEFit`)."""
    error = y - _simulate_from_rest(tf.num, tf.den, u)
    centred = y - np.mean(y)
    nrmse = float(np.linalg.norm(error) / np.linalg.norm(centred))
    vaf = float(100.0 * (1.0 - np.var(error) / np.var(y)))
    dof = max(u.size - n_params, 1)
    residual_std = float(np.sqrt(np.sum((error - np.mean(error)) ** 2) / dof))
    return OEFit(tf, nrmse, vaf, residual_std, n_iter, converged, int(u.size))


def fit_output_error(
    u: np.ndarray,
    y: np.ndarray,
    dt: float,
    nb: int = 2,
    na: int = 2,
    init: DiscreteTF | None = None,
    *,
    segment: str = "chirp",
    max_zero_radius: float | None = None,
) -> OEFit:
    """Output-error identification of P(z), Eq. 13 with the structure of Eq. 15.

    Minimises ``sum_t (y[t] - (B/A) u[t])^2`` over ``B = b_0 + .. + b_{nb-1} z^-(nb-1)``
    and ``A = 1 + a_1 z^-1 + .. + a_na z^-na``. The model starts at rest under the
    constant input ``u[0]`` (``y_hat = P(u - u[0]) + P(1) u[0]``), which is how the
    calibration chirp begins. Start: equation-error (ARX) least squares refined by
    Steiglitz-McBride iterations with unstable roots reflected, or ``init``. Then
    Levenberg-Marquardt with the analytic Jacobian; ``A`` is parameterised by
    reflection coefficients ``k_i = tanh(theta_i)`` so every iterate is stable.
    Signals are scaled to unit standard deviation internally. ``max_zero_radius`` (in (0, 1]):
    the zeros of ``B`` are kept within that radius the same way (``b_i = g r^i c_i``, ``c`` monic
    from reflection coefficients in (-1, 1)), for a minimum-phase P(z) with "a single real-value
    zero" (Section III-B-2) that its inverse F(z) of Eq. 16-18 can follow; a start with zeros
    beyond it is mirrored and pulled inside.

    Raises IdentificationError (``segment`` names the data, "chirp" by default) when the
    data are too short, contain NaN/inf, the input is flat or has under 1 % of its
    power above 1 Hz, or the output is flat or saturated (20 % of samples at an extreme).
    """
    if nb < 1 or na < 1:
        raise ModelError(f"fit_output_error: nb and na must be >= 1, got nb={nb}, na={na}")
    dt_f = positive("fit_output_error", "dt", dt, what="sample time", unit=" s")
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    _check_data(u, y, dt_f, nb + na, segment)

    su = float(np.std(u))
    sy = float(np.std(y))
    us = u / su
    ys = y / sy
    if max_zero_radius is not None and not 0.0 < max_zero_radius <= 1.0:
        raise ModelError(f"fit_output_error: max_zero_radius must be in (0, 1], got {max_zero_radius!r}")
    x0 = _oe_start(us, ys, nb, na, init, su, sy, max_zero_radius)
    problem = (_OutputError(us, ys, nb, na) if max_zero_radius is None
               else _MinPhaseOutputError(us, ys, nb, na, max_zero_radius))
    result, n_iter = levenberg_marquardt(problem.residual, problem.jacobian, x0)
    if not np.all(np.isfinite(result.x)) or not np.all(np.isfinite(result.fun)):
        raise IdentificationError("the output-error fit diverged (non-finite parameters)", segment=segment)
    b, a, _, _ = problem.unpack(result.x)
    return oe_fit_figures(DiscreteTF(b * sy / su, a, dt_f), u, y, nb + na, n_iter, bool(result.status > 0))
