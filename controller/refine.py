"""Joint refinement of the Hammerstein model N(u) -> P(z) from the whole calibration (Sections III-B, IV-A).

The paper identifies the model in two steps (Section III-B): the static map N
from the four slow loops, then P(z) of Eq. 15 by output error on the chirp
(Eq. 13) with the input mapped through N. Both steps lean on the other's errors:

- the loops (0.05 Hz) are slow but not static: P's phase lag there (a few degrees
  for poles near 0.5-1 Hz) widens the measured loops, so N takes up part of P's
  dynamics as hysteresis;
- the chirp's minor loops meet N where the loops did not measure it (a Preisach
  surface is interpolated between the concentric loops' contours), and where N's
  minor loops are not the plant's, P takes up the difference, which can move P's
  zero across the origin or off by tens of degrees of phase.

:func:`refine_hammerstein` starts from that two-step estimate and

1. fits P(z) on the chirp with the static part left free
   (:func:`controller.chirp_plant.fit_plant_rate_independent`: the chirp's loop is
   the same at every frequency, P's effect is not), started from the two-step P;
2. takes P's dynamics out of the loops, ``v = P^-1 theta``
   (:func:`deconvolve`: zero-phase low-pass at :data:`DECONVOLUTION_CUTOFF_HZ`,
   then ``A(z) / B(z)`` with ``B`` minimum phase, from rest), and refits the static
   map on ``(u, v)`` by the paper's own loop procedure (same map type, so the model
   keeps the structure of S1-S3).

P is not fitted again after the new map: a P fitted after a map whose minor loops miss the
plant's is what step 1 avoids. The refinement stands in for the two-step estimate when
step 1's model explains the settled chirp at least as well as the two-step model does on
the same samples (it must, having the freer static part: otherwise the chirp is not what
the calibration plays, and the two-step estimate is kept). :func:`joint_nrmse` (the whole
model over the whole recording, P at rest at the first loop) is reported before and after.
Normalisation (the split of gain between N and P is not identifiable): P(1) = 1, the static
map carries the gain (as :mod:`controller.identify` stores it).
"""
from __future__ import annotations

__all__ = [
    "DECONVOLUTION_CUTOFF_HZ",
    "MAX_ZERO_RADIUS",
    "PlantFit",
    "Refinement",
    "deconvolve",
    "fit_plant",
    "joint_nrmse",
    "refine_hammerstein",
]

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import signal

from .chirp_plant import MAX_ZERO_RADIUS, ChirpPlant, fit_plant_rate_independent, neutral_plant
from .errors import IdentificationError
from .lti import DiscreteTF, OEFit, fit_output_error, oe_fit_figures
from .static_maps import StaticMap

DECONVOLUTION_CUTOFF_HZ = 2.0
"""Low-pass before ``P^-1`` on the loops (40 times the 0.05 Hz loop rate; keeps noise from being amplified)."""


@dataclass(frozen=True)
class PlantFit:
    """P(z) normalised to unit DC gain, its DC gain as fitted (after the joint refinement, the
    least-squares scale of the model's chirp response onto the angle, :func:`_fixed_plant`), and the
    output-error fit itself."""

    plant: DiscreteTF
    p_dc_gain: float
    oe: OEFit


@dataclass(frozen=True)
class Refinement:
    """Result of :func:`refine_hammerstein`.

    ``v``: the map's output from the first loop to the chirp's end; ``joint``: the refinement
    stands (False: the two-step estimate is returned); ``chirp``: step 1's fit (None when it
    was not run or failed); ``joint_nrmse_two_step`` / ``joint_nrmse``: :func:`joint_nrmse`
    of the two-step and of the returned model.
    """

    static: StaticMap
    fit: PlantFit
    v: np.ndarray
    joint: bool
    chirp: ChirpPlant | None
    joint_nrmse_two_step: float
    joint_nrmse: float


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
    if not _regular_tf(fits[0].tf):
        fits += [fit_output_error(v, y, dt, init=neutral_plant(f, dt), segment="chirp",
                                  max_zero_radius=MAX_ZERO_RADIUS) for f in (0.5, 1.0, 2.0, 4.0)]
    good = [f for f in fits if _regular_tf(f.tf)]
    if not good:
        gain = fits[0].tf.dc_gain()
        raise IdentificationError(
            f"P(z) fitted after the {static_name} map has DC gain {gain:.3g}: the map and the chirp "
            "response disagree (sign or scale)", "chirp")
    oe = min(good, key=lambda f: f.nrmse)
    gain = float(oe.tf.dc_gain())
    return PlantFit(DiscreteTF([b / gain for b in oe.tf.num], oe.tf.den, dt), gain, oe)


def _regular_tf(tf: DiscreteTF) -> bool:
    """A usable P: positive finite DC gain, poles off the parameterisation's rim (|p| < 1 - 1e-6)."""
    gain = tf.dc_gain() if sum(tf.den) != 0.0 else float("nan")
    poles = tf.poles()
    return bool(np.isfinite(gain) and gain > 0.0 and (poles.size == 0 or np.max(np.abs(poles)) < 1.0 - 1e-6))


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


def refine_hammerstein(
    u: np.ndarray,
    y: np.ndarray,
    loop_spans: Sequence[tuple[int, int]],
    chirp_span: tuple[int, int],
    dt: float,
    static: StaticMap,
    refit: Callable[[list[tuple[np.ndarray, np.ndarray]]], StaticMap],
    *,
    joint: bool = True,
) -> Refinement:
    """The two-step estimate (``static``, then P on the chirp), refined when ``joint`` (module docstring).

    ``u``, ``y``: the recording from the first loop's start to the chirp's end; ``loop_spans``
    and ``chirp_span``: index spans ``(i0, i1)`` into them; ``refit`` fits the same kind of
    static map on loops ``[(u, v), ...]`` (:func:`controller.static_models.fit_static_map`).
    The returned map has a fresh memory.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    c0, c1 = chirp_span
    loops_end = max(i1 for _, i1 in loop_spans)
    v = _mapped(static, u)
    fit = fit_plant(v[c0:c1], y[c0:c1], dt, static_name=static.name)
    cost = joint_nrmse(y, v, fit.plant)
    two_step = Refinement(static, fit, v, False, None, cost, cost)
    if not joint or c0 < loops_end:  # the loops do not come first: nothing to deconvolve from rest
        return two_step
    try:
        chirp = fit_plant_rate_independent(u[c0:c1], y[c0:c1], dt, init=fit.oe.tf)
        if not _regular_tf(chirp.plant) or not chirp.nrmse <= _settled_nrmse(fit, v[c0:c1], y[c0:c1], chirp.first):
            return dataclasses.replace(two_step, chirp=chirp)
        v_loops = deconvolve(y[:loops_end], chirp.plant)
        candidate = refit([(u[i0:i1], v_loops[i0:i1]) for i0, i1 in loop_spans])
    except IdentificationError:
        return two_step  # no usable chirp fit, or the deconvolved loops make no map
    v_new = _mapped(candidate, u)
    plant_fit = _fixed_plant(chirp, v_new[c0:c1], y[c0:c1])
    return Refinement(candidate, plant_fit, v_new, True, chirp, cost, joint_nrmse(y, v_new, chirp.plant))


def _mapped(n: StaticMap, u: np.ndarray) -> np.ndarray:
    """``n`` over ``u`` from its start state, which it is left in."""
    n.reset()
    try:
        return np.asarray(n.forward_array(u), dtype=float)
    finally:
        n.reset()


def _settled_nrmse(fit: PlantFit, v: np.ndarray, y: np.ndarray, first: int) -> float:
    """The two-step model's chirp NRMSE on the samples step 1 fitted (from ``first`` on)."""
    pred = v[0] + fit.plant.simulate(v - v[0])
    err, centred = y[first:] - pred[first:], y[first:] - np.mean(y[first:])
    return float(np.linalg.norm(err) / np.linalg.norm(centred))


def _fixed_plant(chirp: ChirpPlant, v: np.ndarray, y: np.ndarray) -> PlantFit:
    """Step 1's P after the refitted map: its fit figures on the chirp, and the DC gain that would
    scale it onto the measured angle (least squares with an offset; a diagnostic, P keeps unit gain)."""
    oe = oe_fit_figures(chirp.plant, v, y, 3, chirp.n_eval, chirp.converged)
    response = v[0] + chirp.plant.simulate(v - v[0])
    design = np.c_[np.ones(v.size), response - np.mean(response)]
    gain = float(np.linalg.lstsq(design, y, rcond=None)[0][1])
    return PlantFit(chirp.plant, gain, oe)
