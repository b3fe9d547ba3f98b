"""Stability of the assisted loop under plant uncertainty, Section II-B, Eq. 6-8.

With the plant ``P = 1 / (lam (b s + k))`` (Eq. 6), the controller ``C = (1 - alpha)
(b s + k)`` built from the identified model (Eq. 2) and the human's feedback
``B = Kp``, the characteristic equation (Eq. 7)

.. math:: 1 - PC + BP = 1 - \\frac{1 - \\alpha}{\\lambda} + \\frac{K_p}{\\lambda (b s + k)} = 0

has the single root (Eq. 8)

.. math:: s = -\\frac{(\\lambda + \\alpha - 1)^{-1} K_p + k}{b}

``lam < 1`` means the identified model overestimates the true plant impedance. The
root is in the left half-plane for every ``lam + alpha >= 1`` (stable; at equality
the root has moved to minus infinity) and in the right half-plane for ``lam + alpha <
1`` whenever ``|lam + alpha - 1| < Kp / k``, which always holds for the paper's
``Kp > k`` because ``lam + alpha - 1 > -1``. ``stable`` is decided by the root itself.

When ``lam`` is not known it is estimated from the calibration fit: a model whose only
error is a gain overestimate by the factor ``1 / lam`` predicts ``theta_hat = lam
theta``, so its output-error NRMSE is ``1 - lam``; the worst case consistent with a fit
NRMSE is therefore ``lam = 1 - fit_nrmse``.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import partial
from typing import Any

from ._validate import positive
from .errors import ModelError

__all__ = ["StabilityReport", "stability_margin", "characteristic_root"]


@dataclass(frozen=True)
class StabilityReport:
    """Outcome of ``stability_margin``: ``margin = lam + alpha - 1`` (Eq. 8), ``zero_s`` the
    root of Eq. 7 in 1/s (``-inf`` when ``margin == 0``), ``stable`` True when it lies in
    the open left half-plane, ``lam_source`` "given" or "fit_nrmse", ``message`` one sentence."""

    alpha: float
    lam: float
    margin: float
    stable: bool
    zero_s: float
    message: str
    lam_source: str
    k: float
    b: float
    kp: float

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        if math.isinf(self.zero_s):
            data["zero_s"] = None
        return data




def characteristic_root(alpha: float, lam: float, k: float, b: float, kp: float) -> float:
    """Root of the characteristic equation, Eq. 8 (``-inf`` when ``lam + alpha == 1``)."""
    margin = lam + alpha - 1.0
    if margin == 0.0:
        return -math.inf
    return -(kp / margin + k) / b


_positive_param = partial(positive, "stability_margin")


def stability_margin(
    alpha: float,
    lam: float | None = None,
    *,
    fit_nrmse: float | None = None,
    k: float = 1.5,
    b: float = 0.03,
    kp: float = 50.0,
) -> StabilityReport:
    """Stability margin of assistance ``alpha`` for plant uncertainty ``lam``, Eq. 6-8.

    Give ``lam`` directly or ``fit_nrmse`` (the output-error NRMSE of the identified
    model, in [0, 1)), from which the worst case ``lam = 1 - fit_nrmse`` is taken (see
    the module docstring). ``k``, ``b``, ``kp`` default to the values of Section II-C.
    Raises ModelError for ``alpha`` outside (0, 1], both or neither of ``lam`` and
    ``fit_nrmse``, ``fit_nrmse`` outside [0, 1), or non-positive parameters.
    """
    alpha_f = float(alpha)
    if not math.isfinite(alpha_f) or not 0.0 < alpha_f <= 1.0:
        raise ModelError(f"stability_margin alpha: must lie in (0, 1], got {alpha_f}")
    k_f, b_f, kp_f = _positive_param("k", k), _positive_param("b", b), _positive_param("kp", kp)
    if (lam is None) == (fit_nrmse is None):
        raise ModelError("stability_margin: give exactly one of lam and fit_nrmse")
    if lam is not None:
        lam_f = _positive_param("lam", lam)
        source = "given"
    else:
        nrmse = float(fit_nrmse)
        if not math.isfinite(nrmse) or not 0.0 <= nrmse < 1.0:
            raise ModelError(
                f"stability_margin fit_nrmse: must lie in [0, 1) (a fit with NRMSE >= 1 explains nothing), got {nrmse}"
            )
        lam_f = 1.0 - nrmse
        source = "fit_nrmse"
    margin = lam_f + alpha_f - 1.0
    zero_s = characteristic_root(alpha_f, lam_f, k_f, b_f, kp_f)
    stable = zero_s < 0.0
    lam_text = f"lambda = {lam_f:.3g}" + (" (1 - fit NRMSE)" if source == "fit_nrmse" else "")
    if margin == 0.0:
        where = "the closed-loop root has moved to minus infinity"
    else:
        where = f"the closed-loop root is at s = {zero_s:.4g} 1/s"
    verdict = "stable" if stable else "UNSTABLE"
    message = (
        f"Assistance alpha = {alpha_f:.3g} with {lam_text} is {verdict}: "
        f"margin lambda + alpha - 1 = {margin:+.3g} and {where}."
    )
    return StabilityReport(alpha_f, lam_f, margin, stable, zero_s, message, source, k_f, b_f, kp_f)
