"""Joint refinement of the Hammerstein model N(u) -> P(z) from the whole calibration (Sections III-B, IV-A).

The paper identifies the model in two steps (Section III-B): the static map N
from the four slow loops, then P(z) of Eq. 15 by output error on the chirp
(Eq. 13) with the input mapped through N. The loops (0.05 Hz) are slow but
not static: P's phase lag there (a few degrees for poles near 0.5-1 Hz) widens
the measured loops, so N takes up part of P's dynamics as hysteresis and the
chirp fit of P then compensates, which can move P's zero across the origin.

:func:`refine_hammerstein` starts from that two-step estimate and alternates

1. the loops' output with the dynamics removed, ``v = P^-1 theta``
   (:func:`deconvolve`: zero-phase low-pass at :data:`DECONVOLUTION_CUTOFF_HZ`,
   then ``A(z) / B(z)`` with ``B`` minimum phase, from rest), and the static map
   refitted on ``(u, v)`` by the paper's own loop procedure (same map type, so the
   model keeps the structure of S1-S3);
2. P(z) refitted by output error on the chirp after the new map, started from
   the previous P (:func:`fit_plant`);

while the output error of the whole model over the whole recording
(:func:`joint_nrmse`, P at rest at the first loop) falls, for at most
:data:`MAX_ITERATIONS` steps or until P moves by less than
:data:`CONVERGENCE_TOLERANCE` (relative, over 0.1 Hz to 0.8 Nyquist). The
estimate is never worse than the two-step one by that criterion. Normalisation
(the split of gain between N and P is not identifiable): P(1) = 1 at every
step, the static map carries the gain (as :mod:`controller.identify` stores it).
"""
from __future__ import annotations

__all__ = [
    "CONVERGENCE_TOLERANCE",
    "DECONVOLUTION_CUTOFF_HZ",
    "MAX_ITERATIONS",
    "MAX_ZERO_RADIUS",
    "PlantFit",
    "Refinement",
    "deconvolve",
    "fit_plant",
    "joint_nrmse",
    "refine_hammerstein",
]

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import signal

from .errors import IdentificationError
from .lti import DiscreteTF, OEFit, fit_output_error
from .static_maps import StaticMap

MAX_ITERATIONS = 2
"""Most refinement steps (each one static-map fit and one P fit); the first does most of the work."""
MAX_ZERO_RADIUS = 0.99
"""P's zero is kept within this radius: minimum phase, and never cancelling a pole near z = 1."""
CONVERGENCE_TOLERANCE = 1e-3
"""Stop when P's frequency response moves by less than this (relative) in one step."""
DECONVOLUTION_CUTOFF_HZ = 2.0
"""Low-pass before ``P^-1`` on the loops (40 times the 0.05 Hz loop rate; keeps noise from being amplified)."""


@dataclass(frozen=True)
class PlantFit:
    """P(z) normalised to unit DC gain, its DC gain as fitted, and the output-error fit itself."""

    plant: DiscreteTF
    p_dc_gain: float
    oe: OEFit


@dataclass(frozen=True)
class Refinement:
    """Result of :func:`refine_hammerstein`.

    ``v``: the refined map's output from the first loop to the chirp's end;
    ``iterations``: refinement steps kept (0: the two-step estimate stood);
    ``joint_nrmse_two_step`` / ``joint_nrmse``: :func:`joint_nrmse` before and after;
    ``converged``: P settled within :data:`CONVERGENCE_TOLERANCE`.
    """

    static: StaticMap
    fit: PlantFit
    v: np.ndarray
    iterations: int
    joint_nrmse_two_step: float
    joint_nrmse: float
    converged: bool


def fit_plant(v: np.ndarray, y: np.ndarray, dt: float, init: DiscreteTF | None = None,
              static_name: str = "static") -> PlantFit:
    """P(z) by output error on the chirp (Eq. 13, 15), minimum phase, normalised to unit DC gain.

    Started from ``init`` when given, else from ARX + Steiglitz-McBride
    (:func:`~controller.lti.fit_output_error`), with its zero kept inside the unit
    circle (within :data:`MAX_ZERO_RADIUS`; the paper's single real zero, which F(z) of Eq. 16-18
    follows). When that start ends with a DC gain that is not positive or a pole on the rim of
    the stable parameterisation (a local minimum), the fit is
    restarted from neutral second-order starts (poles of 0.5, 1, 2 and 4 Hz at
    damping 0.7, zero at 0, unit DC gain) and the usable fit of least error is kept.
    Raises :class:`IdentificationError` when no fit is usable.
    """
    fits = [fit_output_error(v, y, dt, init=init, segment="chirp", max_zero_radius=MAX_ZERO_RADIUS)]
    if not _regular(fits[0]):
        fits += [fit_output_error(v, y, dt, init=_neutral_start(f, dt), segment="chirp",
                                  max_zero_radius=MAX_ZERO_RADIUS) for f in (0.5, 1.0, 2.0, 4.0)]
    good = [f for f in fits if _regular(f)]
    if not good:
        gain = fits[0].tf.dc_gain()
        raise IdentificationError(
            f"P(z) fitted after the {static_name} map has DC gain {gain:.3g}: the map and the chirp "
            "response disagree (sign or scale)", "chirp")
    oe = min(good, key=lambda f: f.nrmse)
    gain = float(oe.tf.dc_gain())
    return PlantFit(DiscreteTF([b / gain for b in oe.tf.num], oe.tf.den, dt), gain, oe)


def _regular(fit: OEFit) -> bool:
    """A usable P: positive finite DC gain, poles off the parameterisation's rim (|p| < 1 - 1e-6)."""
    gain = fit.tf.dc_gain() if sum(fit.tf.den) != 0.0 else float("nan")
    poles = fit.tf.poles()
    return bool(np.isfinite(gain) and gain > 0.0 and (poles.size == 0 or np.max(np.abs(poles)) < 1.0 - 1e-6))


def _neutral_start(f_hz: float, dt: float) -> DiscreteTF:
    wn = 2.0 * np.pi * f_hz
    pole = np.exp((-0.7 * wn + 1j * wn * np.sqrt(1.0 - 0.49)) * dt)
    den = [1.0, -2.0 * pole.real, abs(pole) ** 2]
    return DiscreteTF([sum(den), 0.0], den, dt)


def deconvolve(theta: np.ndarray, plant: DiscreteTF, cutoff_hz: float = DECONVOLUTION_CUTOFF_HZ) -> np.ndarray:
    """``P^-1 theta`` for a recording that starts at rest: ``theta`` low-passed without phase
    (4th-order Butterworth at ``cutoff_hz``, at most 0.4 of Nyquist, forward-backward), then
    ``A(z) / B(z)`` from rest at its first value. ``plant`` has unit DC gain and a minimum-phase
    numerator (so ``1 / B`` is stable)."""
    theta = np.asarray(theta, dtype=float)
    nyquist = 0.5 / plant.dt
    sos = signal.butter(4, min(cutoff_hz, 0.4 * nyquist), fs=1.0 / plant.dt, output="sos")
    smooth = signal.sosfiltfilt(sos, theta)
    start = float(smooth[0])
    gain = plant.dc_gain()
    return start + signal.lfilter(plant.den, plant.num, smooth - start) * gain


def joint_nrmse(y: np.ndarray, v: np.ndarray, plant: DiscreteTF) -> float:
    """``rms(y - y_hat) / std(y)`` of the whole model over the whole record, ``y_hat = v0 + P(v - v0)``
    with P (unit DC gain) at rest under the first mapped input ``v0``."""
    pred = v[0] + plant.simulate(v - v[0])
    return float(np.sqrt(np.mean((y - pred) ** 2)) / np.std(y))


def _moved(a: DiscreteTF, b: DiscreteTF) -> float:
    f = np.geomspace(0.1, 0.4 / a.dt, 64)
    ha = a.freqresp(f)
    return float(np.max(np.abs(b.freqresp(f) - ha) / np.abs(ha)))


def refine_hammerstein(
    u: np.ndarray,
    y: np.ndarray,
    loop_spans: Sequence[tuple[int, int]],
    chirp_span: tuple[int, int],
    dt: float,
    static: StaticMap,
    refit: Callable[[list[tuple[np.ndarray, np.ndarray]]], StaticMap],
    *,
    max_iterations: int = MAX_ITERATIONS,
) -> Refinement:
    """The two-step estimate (``static``, then P on the chirp) refined jointly (module docstring).

    ``u``, ``y``: the recording from the first loop's start to the chirp's end; ``loop_spans``
    and ``chirp_span``: index spans ``(i0, i1)`` into them; ``refit`` fits the same kind of
    static map on loops ``[(u, v), ...]`` (:func:`controller.static_models.fit_static_map`).
    The returned map has a fresh memory.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    c0, c1 = chirp_span
    loops_end = max(i1 for _, i1 in loop_spans)

    def mapped(n: StaticMap) -> np.ndarray:
        n.reset()
        try:
            return np.asarray(n.forward_array(u), dtype=float)
        finally:
            n.reset()

    if c0 < loops_end:  # the loops do not come first: nothing to deconvolve from rest
        max_iterations = 0
    v = mapped(static)
    fit = fit_plant(v[c0:c1], y[c0:c1], dt, static_name=static.name)
    cost = cost_two_step = joint_nrmse(y, v, fit.plant)
    kept, converged = 0, False
    for _ in range(max_iterations):
        v_loops = deconvolve(y[:loops_end], fit.plant)
        try:
            candidate = refit([(u[i0:i1], v_loops[i0:i1]) for i0, i1 in loop_spans])
            v_new = mapped(candidate)
            fit_new = fit_plant(v_new[c0:c1], y[c0:c1], dt, init=fit.oe.tf, static_name=static.name)
        except IdentificationError:
            break  # the deconvolved loops do not make a map: keep the last good estimate
        cost_new = joint_nrmse(y, v_new, fit_new.plant)
        if not cost_new < cost:
            break
        moved = _moved(fit.plant, fit_new.plant)
        static, fit, v, cost, kept = candidate, fit_new, v_new, cost_new, kept + 1
        if moved < CONVERGENCE_TOLERANCE:
            converged = True
            break
    return Refinement(static, fit, v, kept, cost_two_step, cost, converged)
