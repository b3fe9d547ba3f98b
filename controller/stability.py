"""Stability of the assisted loop under plant uncertainty, Section II-B, Eq. 6-8 (and Eq. 11).

The paper's model: the plant with uncertainty ``P = 1 / (lam (b s + k))`` (Eq. 6), the
human's feedback ``B = Kp``, and the closed loop's characteristic equation (Eq. 7)

.. math:: 1 - P C + B P = 0.

Away from the plant's pole ``s = -k / b`` it may be multiplied by ``lam (b s + k)``:

.. math:: \\lambda (b s + k) - C(s) + K_p = 0,

a polynomial in ``s`` whose roots are the closed-loop poles. Each assistance law has its
own ``C`` built from the identified model ``1 / (b s + k)`` (``lam = 1`` is a perfect
model, ``lam < 1`` a model that overestimates the true impedance):

Dynamic law, ``C = (1 - alpha) (b s + k)`` (Eq. 2; the conditions ``dynamic`` and
``dynamic_nolpv``, D3). With ``m = lam + alpha - 1`` the equation is ``m (b s + k) + Kp = 0``:

.. math:: s = -\\frac{(\\lambda + \\alpha - 1)^{-1} K_p + k}{b}     \\qquad \\text{(Eq. 8)}

- ``m > 0``: the root is in the left half-plane (stable);
- ``m = 0``: the equation reduces to ``Kp = 0``, no finite root (it has moved to minus
  infinity); the paper counts ``lam + alpha >= 1`` as stable and so do we;
- ``-Kp / k < m < 0``: the root is in the right half-plane (unstable): the assistance
  cancels more damping and stiffness than the plant has;
- ``m < -Kp / k`` (possible only for ``Kp < k``, since ``m > -1``): both coefficients are
  negative and the root is in the left half-plane again.

The margin reported is the paper's ``m = lam + alpha - 1``; ``stable`` is decided by the root.

Static law, ``C = (1 - alpha) k`` (Eq. 11: only the identified stiffness is inverted; the
condition ``static``, S3). The equation is ``lam b s + (lam + alpha - 1) k + Kp = 0``:

.. math:: s = -\\frac{(\\lambda + \\alpha - 1) k + K_p}{\\lambda b}

Its leading coefficient ``lam b`` is positive, so the root is in the left half-plane exactly
when ``(lam + alpha - 1) k + Kp > 0``; the margin reported is ``lam + alpha - 1 + Kp / k``
(stable when positive, the root at ``s = 0`` when zero). The damping is left to the plant,
so Eq. 8's condition does not apply: the static law is unstable only when the assistive
negative stiffness ``(1 - alpha) k`` exceeds the true stiffness plus the human's feedback,
``lam < 1 - alpha - Kp / k``. Because ``lam + alpha - 1 > -1``, it is stable for every
``lam > 0`` whenever ``Kp >= k`` (Section II-C: ``Kp = 50``, ``k = 1.5``).

When ``lam`` is not known it is estimated from the calibration fit of the law's own model
(:data:`LAW_FIT`): a model whose only error is a gain overestimate by the factor ``1 / lam``
predicts ``theta_hat = lam theta``, so its output-error NRMSE is ``1 - lam``; the worst case
consistent with a fit NRMSE is therefore ``lam = 1 - fit_nrmse``. The static law inverts S3,
whose fit error is taken on the quasi-static loops it models (``loops_nrmse``); the dynamic
laws invert D3, whose error is taken on the chirp (``nrmse``). :func:`law_stability` is the
one check, used by the runner before every assisted trial and by
:meth:`controller.identify.IdentificationResult.stability`.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from functools import partial
from typing import Any

from ._validate import positive
from .errors import ModelError

__all__ = [
    "LAWS",
    "LAW_FIT",
    "StabilityReport",
    "characteristic_coefficients",
    "characteristic_root",
    "law_stability",
    "stability_margin",
]

LAWS: tuple[str, ...] = ("static", "dynamic", "dynamic_nolpv")
"""The assistance laws that feed back the measured angle (Eq. 2) and so have a stability condition."""

LAW_FIT: dict[str, tuple[str, str]] = {
    "static": ("S3", "loops_nrmse"),
    "dynamic": ("D3", "nrmse"),
    "dynamic_nolpv": ("D3", "nrmse"),
}
"""Law -> (the model it inverts, the fit figure of that model that estimates lambda)."""

_CONTROLLER_TEXT = {"static": "C = (1 - alpha) k", "dynamic": "C = (1 - alpha) (b s + k)"}
_MARGIN_TEXT = {"static": "lambda + alpha - 1 + Kp/k", "dynamic": "lambda + alpha - 1"}


@dataclass(frozen=True)
class StabilityReport:
    """Outcome of :func:`stability_margin` (module docstring).

    ``law`` the assistance law; ``margin`` ``lam + alpha - 1`` (dynamic laws, Eq. 8) or
    ``lam + alpha - 1 + Kp / k`` (static law), positive on the stable side; ``zero_s`` the
    closed-loop root in 1/s (``-inf`` when a dynamic law's margin is 0); ``stable`` True when
    it lies in the open left half-plane; ``lam_source`` "given" or "fit_nrmse"; ``model`` and
    ``fit_nrmse`` the model and fit figure lambda came from (:func:`law_stability`);
    ``message`` one sentence.
    """

    law: str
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
    model: str | None = None
    fit_nrmse: float | None = None

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        if math.isinf(self.zero_s):
            data["zero_s"] = None
        return data


def _kind(law: str) -> str:
    """``static`` or ``dynamic``: which controller ``C`` the law builds."""
    if law not in LAWS:
        raise ModelError(f"stability: law must be one of {list(LAWS)} (a law that feeds back the angle), got {law!r}")
    return "static" if law == "static" else "dynamic"


def characteristic_coefficients(law: str, alpha: float, lam: float, k: float, b: float,
                                kp: float) -> tuple[float, float]:
    """``(c1, c0)`` of ``c1 s + c0 = 0``: Eq. 7 for the law's ``C`` times ``lam (b s + k)`` (module docstring)."""
    if _kind(law) == "static":  # lam (b s + k) - (1 - alpha) k + Kp
        return lam * b, (lam + alpha - 1.0) * k + kp
    margin = lam + alpha - 1.0  # lam (b s + k) - (1 - alpha) (b s + k) + Kp
    return margin * b, margin * k + kp


def characteristic_root(law: str, alpha: float, lam: float, k: float, b: float, kp: float) -> float:
    """The closed-loop root of the law's characteristic equation (Eq. 8 for the dynamic laws).

    ``-inf`` when the equation has no finite root (a dynamic law with ``lam + alpha == 1``).
    """
    c1, c0 = characteristic_coefficients(law, alpha, lam, k, b, kp)
    if c1 == 0.0:
        return -math.inf
    return -c0 / c1


_positive_param = partial(positive, "stability_margin")


def stability_margin(
    law: str,
    alpha: float,
    lam: float | None = None,
    *,
    fit_nrmse: float | None = None,
    k: float = 1.5,
    b: float = 0.03,
    kp: float = 50.0,
) -> StabilityReport:
    """Stability of assistance ``alpha`` under ``law`` for plant uncertainty ``lam``, Eq. 6-8 and Eq. 11.

    ``law``: ``static`` (``C = (1 - alpha) k``) or ``dynamic`` / ``dynamic_nolpv``
    (``C = (1 - alpha) (b s + k)``); each has its own condition, derived in the module
    docstring. Give ``lam`` directly or ``fit_nrmse`` (the output-error NRMSE of the
    identified model, in [0, 1)), from which the worst case ``lam = 1 - fit_nrmse`` is
    taken. ``k``, ``b``, ``kp`` default to the values of Section II-C. Raises
    :class:`ModelError` for an unknown law, ``alpha`` outside (0, 1], both or neither of
    ``lam`` and ``fit_nrmse``, ``fit_nrmse`` outside [0, 1), or non-positive parameters.
    """
    kind = _kind(law)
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
    if kind == "static":
        margin += kp_f / k_f
    zero_s = characteristic_root(law, alpha_f, lam_f, k_f, b_f, kp_f)
    stable = zero_s < 0.0
    lam_text = f"lambda = {lam_f:.3g}" + (" (1 - fit NRMSE)" if source == "fit_nrmse" else "")
    if math.isinf(zero_s):
        where = "the closed-loop root has moved to minus infinity"
    else:
        where = f"the closed-loop root is at s = {zero_s:.4g} 1/s"
    verdict = "stable" if stable else "UNSTABLE"
    message = (
        f"{law} assistance ({_CONTROLLER_TEXT[kind]}) with alpha = {alpha_f:.3g} and {lam_text} is {verdict}: "
        f"margin {_MARGIN_TEXT[kind]} = {margin:+.3g} and {where}."
    )
    return StabilityReport(law, alpha_f, lam_f, margin, stable, zero_s, message, source, k_f, b_f, kp_f)


def law_stability(law: str, alpha: float, models: Mapping[str, Any], **params: float) -> StabilityReport:
    """The stability check of assistance ``alpha`` under ``law`` with identified ``models``.

    ``models``: by name, each with a ``fit`` mapping (:class:`controller.hammerstein.HammersteinModel`).
    Lambda comes from the fit error of the law's own model (:data:`LAW_FIT`: S3's
    ``loops_nrmse`` for ``static``, D3's chirp ``nrmse`` for the dynamic laws), then
    :func:`stability_margin` with ``params`` (``k``, ``b``, ``kp``). Raises :class:`ModelError`
    when that fit error is missing or not in [0, 1) (stability cannot be shown), naming it.
    """
    _kind(law)
    name, key = LAW_FIT[law]
    model = models.get(name)
    if model is None:
        raise ModelError(f"the {law} law needs model {name}, which is missing; stability not shown")
    value = model.fit.get(key)
    usable = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) \
        and 0.0 <= value < 1.0
    if not usable:
        raise ModelError(f"{name} has no usable fit error ({key}={value}); stability not shown")
    report = stability_margin(law, alpha, fit_nrmse=float(value), **params)
    return replace(report, model=name, fit_nrmse=float(value),
                   message=report.message.replace("(1 - fit NRMSE)", f"(1 - {name} {key})"))
