"""P(z) from the chirp alone, whatever the hysteresis before it (Sections III-B-2, IV-A).

The paper fits P(z) (Eq. 15) by output error (Eq. 13) on the chirp with the input mapped
through the static map identified from the loops. Where the map's minor loops are not the
plant's (a Preisach surface from concentric loops holds a Bouc-Wen plant's chirp loops only
approximately), P(z) takes up the difference, and no refinement of the map within the
Preisach class removes it: the joint optimum of map and P is then not the plant.

The Hammerstein model's own assumption gives P without the map. The static part is rate
independent, and the chirp has one amplitude: once the first cycles have settled the
minor loop (:data:`SETTLE_CYCLES`), the intermediate signal ``v`` is the same function of
the input on every rising half-cycle and another one on every falling half-cycle, at every
frequency, while P's effect changes with frequency. So

    v[t] = g_rise(u[t]) while the input rises,  g_fall(u[t]) while it falls,

with each branch piecewise linear on :data:`N_NODES` nodes over the chirp's input range
(hat functions: ``v = H c``, linear in the node values ``c``), and the measured angle is
``theta = P(H) c`` (P at rest under the chirp's first value, unit DC gain: the branches carry
the gain). For a given P the node values are a linear least-squares problem; P's three
parameters (two reflection coefficients of its denominator, so every iterate is stable, and
its real zero within :data:`MAX_ZERO_RADIUS`) are found by Levenberg-Marquardt on the
residual left after that projection (variable projection, Golub and Pereyra 1973), run from
whichever start leaves the least residual: the paper's estimate or a neutral second-order P
with poles of 0.25-8 Hz (damping 0.7). The fit uses the samples
after the settling cycles only; the branches themselves are not a model the controller
uses (they are the chirp's loop, not a map of every input history).
"""
from __future__ import annotations

__all__ = ["MAX_ZERO_RADIUS", "N_NODES", "SETTLE_CYCLES", "ChirpPlant", "branch_basis", "fit_plant_rate_independent",
           "neutral_plant"]

from dataclasses import dataclass

import numpy as np
from scipy import optimize, signal

from .errors import IdentificationError
from .lti import DiscreteTF

N_NODES = 40
"""Nodes of each branch (rising, falling) over the chirp's input range."""
SETTLE_CYCLES = 4
"""Chirp cycles (input maxima) left out at the start: the minor loop settles in them."""
MAX_ZERO_RADIUS = 0.99
"""P's zero is kept within this radius (minimum phase, never cancelling a pole near z = 1); both P fits use it."""
_RIDGE = 1e-9  # relative ridge on the node values: a node the chirp never reaches stays finite
_START_HZ = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)  # neutral starts: poles at these frequencies, damping 0.7
_REFINED_STARTS = 1  # starts of least residual that the solver is run from (24 of 24 test plants need no second)


@dataclass(frozen=True)
class ChirpPlant:
    """Result of :func:`fit_plant_rate_independent`.

    ``plant``: P(z) with unit DC gain; ``nrmse``: ``rms(theta - theta_hat) / std(theta)`` of the
    branch model over the fitted samples; ``first``: index of the first of them (after the
    settling cycles); ``n_eval``: residual evaluations of the solver; ``converged``: its flag.
    """

    plant: DiscreteTF
    nrmse: float
    first: int
    n_eval: int
    converged: bool


def branch_basis(u: np.ndarray, n_nodes: int = N_NODES) -> np.ndarray:
    """Hat functions of ``u`` on ``n_nodes`` nodes over ``[min u, max u]``, one set for the samples
    where the input rises and one where it falls (``(len(u), 2 n_nodes)``; a sample where the input
    does not move keeps the direction before it, the first sample counts as rising)."""
    u = np.asarray(u, dtype=float)
    lo, hi = float(np.min(u)), float(np.max(u))
    if not hi > lo:
        raise IdentificationError("the chirp's input is flat", "chirp")
    step = np.sign(np.diff(u, prepend=u[0]))
    moving = np.flatnonzero(step)
    rising = np.ones(u.size, dtype=bool)
    if moving.size:  # carry the last direction forward over samples where the input holds still
        last = np.maximum.accumulate(np.where(step != 0, np.arange(u.size), -1))
        rising = np.where(last >= 0, step[np.maximum(last, 0)] > 0, True)
    pos = np.clip((u - lo) / (hi - lo) * (n_nodes - 1), 0.0, n_nodes - 1 - 1e-12)
    i = pos.astype(int)
    f = pos - i
    col = i + np.where(rising, 0, n_nodes)
    basis = np.zeros((u.size, 2 * n_nodes))
    rows = np.arange(u.size)
    basis[rows, col] = 1.0 - f
    basis[rows, col + 1] += f
    return basis


def _settled_from(u: np.ndarray, cycles: int) -> int:
    """Index of the ``cycles``-th maximum of the input; IdentificationError when it has fewer."""
    d = np.diff(u)
    peaks = np.flatnonzero((d[:-1] > 0) & (d[1:] <= 0)) + 1
    if peaks.size < max(cycles, 1):
        raise IdentificationError(
            f"the chirp has {peaks.size} cycles: P(z) is fitted after the first {cycles}, where the "
            "minor loop settles", "chirp")
    return int(peaks[cycles - 1]) if cycles > 0 else 0


def _tf(p: np.ndarray, dt: float) -> DiscreteTF:
    """P(z) of the three free parameters: reflection coefficients of A(z), then the zero."""
    k1, k2 = np.tanh(p[0]), np.tanh(p[1])
    den = [1.0, k1 * (1.0 + k2), k2]
    q = MAX_ZERO_RADIUS * np.tanh(p[2])
    gain = (1.0 + den[1] + den[2]) / (1.0 - q)
    return DiscreteTF([gain, -gain * q], den, dt)


def _params(tf: DiscreteTF) -> np.ndarray:
    """Inverse of :func:`_tf` for a second-order P with one zero (clipped inside the ranges)."""
    a1, a2 = float(tf.den[1]) / tf.den[0], float(tf.den[2]) / tf.den[0]
    k2 = float(np.clip(a2, -0.999999, 0.999999))
    k1 = float(np.clip(a1 / (1.0 + k2), -0.999999, 0.999999))
    q = float(np.clip(-tf.num[1] / tf.num[0] / MAX_ZERO_RADIUS, -0.999, 0.999)) if tf.num[0] else 0.0
    return np.array([np.arctanh(k1), np.arctanh(k2), np.arctanh(q)])


def neutral_plant(f_hz: float, dt: float) -> DiscreteTF:
    """A start for a P(z) fit: second-order poles at ``f_hz`` with damping 0.7, zero at 0, unit DC gain."""
    wn = 2.0 * np.pi * f_hz
    pole = np.exp((-0.7 * wn + 1j * wn * np.sqrt(1.0 - 0.49)) * dt)
    den = [1.0, -2.0 * pole.real, abs(pole) ** 2]
    return DiscreteTF([sum(den), 0.0], den, dt)


def fit_plant_rate_independent(u: np.ndarray, y: np.ndarray, dt: float, init: DiscreteTF | None = None, *,
                               n_nodes: int = N_NODES, settle_cycles: int = SETTLE_CYCLES) -> ChirpPlant:
    """P(z) from the chirp ``u`` -> ``y`` with the static part left free (module docstring).

    ``init``: a second-order P(z) with one zero to start from (the paper's estimate); the neutral
    starts are tried as well, and the solver runs from the one with the least residual. Raises
    :class:`IdentificationError` (segment "chirp") when the chirp is too short for the
    settling cycles and the parameters, or the input is flat.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    basis = branch_basis(u, n_nodes)
    first = _settled_from(u, settle_cycles)
    n_fit = u.size - first
    if n_fit < 4 * basis.shape[1]:
        raise IdentificationError(
            f"the chirp has {n_fit} samples after its first {settle_cycles} cycles: too few to fit P(z) "
            f"with {basis.shape[1]} branch nodes", "chirp")
    target = y[first:]
    scale = float(np.std(target)) or 1.0
    columns = np.ascontiguousarray(basis.T)  # one row per node: filtered along the last axis
    at_rest = columns[:, :1]

    def residual(p: np.ndarray) -> np.ndarray:
        tf = _tf(p, dt)
        a = (at_rest + signal.lfilter(tf.num, tf.den, columns - at_rest, axis=-1))[:, first:]
        gram = a @ a.T
        ridge = _RIDGE * float(np.trace(gram)) / gram.shape[0]
        c = np.linalg.solve(gram + ridge * np.eye(gram.shape[0]), a @ target)
        return (target - c @ a) / scale

    starts = ([_params(init)] if init is not None else []) + [_params(neutral_plant(f, dt)) for f in _START_HZ]
    costs = [float(np.sum(residual(p0) ** 2)) for p0 in starts]
    best, evaluations = None, len(starts)
    for k in np.argsort(costs)[:_REFINED_STARTS]:  # Levenberg-Marquardt from the most promising starts
        sol = optimize.least_squares(residual, starts[k], method="lm")
        evaluations += int(sol.nfev)
        if best is None or sol.cost < best.cost:
            best = sol
    plant = _tf(best.x, dt)
    nrmse = float(np.sqrt(2.0 * best.cost / n_fit) * scale / (np.std(target) or 1.0))
    return ChirpPlant(plant, nrmse, first, evaluations, bool(best.status > 0))
