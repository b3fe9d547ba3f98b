"""Tests of controller/stability.py: Eq. 6-8 for the dynamic laws, Eq. 6-7 with Eq. 11 for the static law.

Reference: the closed-loop poles computed numerically. The characteristic equation
1 - P C + B P = 0 (Eq. 7) is built here from its parts as polynomials in s, independently
of the closed forms in the module: P = 1 / (lam (b s + k)) (Eq. 6), B = Kp, and the law's
C, (1 - alpha) (b s + k) (Eq. 2, dynamic) or (1 - alpha) k (Eq. 11, static). Its numerator
den_P - num_P C + Kp num_P is handed to numpy.roots. For the dynamic law the root is also
found by bracketing Eq. 7 as written (scipy.optimize.brentq).
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.polynomial import polynomial as npoly
from scipy import optimize

from controller.errors import ModelError
from controller.stability import LAWS, law_stability, stability_margin

SECTION_II_C = {"k": 1.5, "b": 0.03, "kp": 50.0}


def closed_loop_poles(law: str, alpha: float, lam: float, k: float, b: float, kp: float) -> np.ndarray:
    """Roots of the numerator of 1 - P C + B P, from the transfer functions (ascending coefficients)."""
    num_p, den_p = np.array([1.0]), lam * np.array([k, b])  # P = 1 / (lam (k + b s))
    c = (1 - alpha) * (np.array([k]) if law == "static" else np.array([k, b]))
    char = npoly.polyadd(npoly.polysub(den_p, npoly.polymul(num_p, c)), kp * num_p)
    char = np.trim_zeros(char, "b")  # a vanishing s term lowers the degree
    return np.roots(char[::-1]) if char.size > 1 else np.array([])


def direct_root(alpha: float, lam: float, k: float, b: float, kp: float) -> float:
    """Real root of Eq. 7 (dynamic law) found by bracketing on each side of its pole s = -k/b."""

    def char(s: float) -> float:
        return 1 - (1 - alpha) / lam + kp / (lam * (b * s + k))

    pole = -k / b
    span = 1e7
    for lo, hi in ((pole + 1e-9, pole + span), (pole - span, pole - 1e-9)):
        if char(lo) * char(hi) < 0:
            root = optimize.brentq(char, lo, hi, xtol=1e-12, rtol=1e-14, maxiter=500)
            if abs(char(root)) < 1e-6:
                return root
    raise AssertionError("no root found")


@settings(max_examples=300, deadline=None)
@given(
    law=st.sampled_from(LAWS),
    alpha=st.floats(0.01, 1.0),
    lam=st.floats(0.05, 2.0),
    k=st.floats(0.1, 10.0),
    b=st.floats(0.005, 1.0),
    kp=st.floats(0.1, 100.0),
)
def test_stable_exactly_when_every_closed_loop_pole_is_in_the_left_half_plane(law, alpha, lam, k, b, kp):
    margin_dyn = lam + alpha - 1
    assume(law == "static" or abs(margin_dyn) > 1e-6)  # a vanishing leading coefficient is the next test's
    assume(abs(margin_dyn * k + kp) > 1e-6 * (k + kp))  # the constant term of either law: no root at s = 0
    report = stability_margin(law, alpha, lam, k=k, b=b, kp=kp)
    poles = closed_loop_poles(law, alpha, lam, k, b, kp)
    assert poles.size == 1
    assert report.stable == bool(np.all(poles.real < 0))
    assert report.zero_s == pytest.approx(float(poles[0].real), rel=1e-9)
    expected_margin = margin_dyn + (kp / k if law == "static" else 0.0)
    assert report.margin == pytest.approx(expected_margin, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("law", ["dynamic", "dynamic_nolpv"])
def test_dynamic_law_at_lam_plus_alpha_one_has_no_finite_pole_and_counts_as_stable(law):
    assert closed_loop_poles(law, 0.25, 0.75, **SECTION_II_C).size == 0
    report = stability_margin(law, 0.25, 0.75)
    assert report.margin == 0.0 and report.stable and report.zero_s == -math.inf
    assert report.to_dict()["zero_s"] is None
    assert "minus infinity" in report.message


@pytest.mark.parametrize(
    ("alpha", "lam"),
    [(0.3, 1.0), (0.3, 0.8), (0.3, 0.71), (0.3, 0.69), (0.3, 0.5), (0.1, 0.2), (1.0, 0.3), (0.83, 0.9), (0.5, 1.4)],
)
@pytest.mark.parametrize(("k", "b", "kp"), [(1.5, 0.03, 50.0), (4.0, 0.1, 20.0)])
def test_dynamic_root_is_eq8_and_the_root_of_eq7_as_written(alpha, lam, k, b, kp):
    report = stability_margin("dynamic", alpha, lam, k=k, b=b, kp=kp)
    assert report.zero_s == pytest.approx(direct_root(alpha, lam, k, b, kp), rel=1e-9)
    assert report.zero_s == pytest.approx(-(kp / (lam + alpha - 1) + k) / b, rel=1e-12)  # Eq. 8
    assert report.margin == pytest.approx(lam + alpha - 1)
    assert report.stable == (lam + alpha >= 1)  # Kp > k: the paper's condition is exact


@pytest.mark.parametrize(("alpha", "lam"), [(0.3, 0.6), (0.1, 0.85), (0.5, 0.2)])
def test_paper_values_dynamic_unstable_below_one_static_stable_for_any_lam(alpha, lam):
    """Kp = 50 > k = 1.5 (Section II-C): Eq. 8 forbids lam + alpha < 1, the static law never fails."""
    dynamic = stability_margin("dynamic", alpha, lam)
    assert not dynamic.stable and dynamic.zero_s > 0 and dynamic.margin < 0
    assert "UNSTABLE" in dynamic.message and f"{dynamic.zero_s:.4g}" in dynamic.message
    static = stability_margin("static", alpha, lam)
    assert static.stable and static.zero_s < 0
    assert static.margin == pytest.approx(lam + alpha - 1 + 50.0 / 1.5)
    assert static.zero_s == pytest.approx(-((lam + alpha - 1) * 1.5 + 50.0) / (lam * 0.03))
    assert "C = (1 - alpha) k" in static.message and "Kp/k" in static.message


def test_weak_human_feedback_static_law_can_fail_and_dynamic_law_recovers_far_below():
    """Kp < k: the static law is unstable for lam < 1 - alpha - Kp/k; the dynamic law is stable there
    again once lam + alpha - 1 < -Kp/k (both coefficients negative)."""
    params = {"k": 10.0, "b": 0.1, "kp": 1.0}  # Kp/k = 0.1
    static = stability_margin("static", 0.1, 0.5, **params)  # margin 0.5 + 0.1 - 1 + 0.1 = -0.3
    assert not static.stable and static.zero_s > 0 and static.margin == pytest.approx(-0.3)
    assert np.all(closed_loop_poles("static", 0.1, 0.5, **params).real > 0)
    assert stability_margin("static", 0.1, 0.85, **params).stable  # margin +0.05
    dynamic = stability_margin("dynamic", 0.1, 0.2, **params)  # margin -0.7 < -0.1
    assert dynamic.stable and dynamic.zero_s < 0 and dynamic.margin == pytest.approx(-0.7)
    assert not stability_margin("dynamic", 0.1, 0.85, **params).stable  # margin -0.05 in (-0.1, 0)


def test_static_margin_zero_puts_the_root_at_the_origin():
    report = stability_margin("static", 0.5, 0.6, k=10.0, b=0.1, kp=1.0)  # 0.6 + 0.5 - 1 + 0.1 = 0.2
    assert report.stable and report.margin == pytest.approx(0.2)
    boundary = stability_margin("static", 0.5, 0.4, k=10.0, b=0.1, kp=1.0)  # 0.4 + 0.5 - 1 + 0.1 = 0
    assert boundary.margin == pytest.approx(0.0, abs=1e-12)
    assert boundary.zero_s == pytest.approx(0.0, abs=1e-9)


def test_no_uncertainty_is_stable_for_any_alpha_and_law():
    for law in LAWS:
        for alpha in (0.01, 0.3, 0.83, 1.0):
            report = stability_margin(law, alpha, 1.0)
            assert report.stable and report.zero_s < 0 and report.law == law
            assert f"with alpha = {alpha:.3g} and lambda = 1 is stable" in report.message


def test_lam_from_fit_nrmse_is_the_worst_case_overestimate():
    stable = stability_margin("dynamic", 0.3, fit_nrmse=0.2)
    assert stable.lam == pytest.approx(0.8) and stable.lam_source == "fit_nrmse"
    assert stable.stable and stable.margin == pytest.approx(0.1)
    assert "(1 - fit NRMSE)" in stable.message
    unstable = stability_margin("dynamic", 0.3, fit_nrmse=0.45)
    assert not unstable.stable and unstable.zero_s > 0
    data = unstable.to_dict()
    assert data["lam"] == pytest.approx(0.55) and data["stable"] is False and data["alpha"] == 0.3
    assert data["law"] == "dynamic"


def _models(s3_loops_nrmse, d3_nrmse):
    return {"S3": SimpleNamespace(fit={"nrmse": 0.9, "loops_nrmse": s3_loops_nrmse}),
            "D3": SimpleNamespace(fit={"nrmse": d3_nrmse, "loops_nrmse": 0.9})}


def test_law_stability_takes_lambda_from_the_laws_own_model():
    models = _models(0.05, 0.45)
    static = law_stability("static", 0.3, models)
    assert static.model == "S3" and static.fit_nrmse == 0.05 and static.lam == pytest.approx(0.95)
    assert static.stable
    assert "(1 - S3 loops_nrmse)" in static.message
    for law in ("dynamic", "dynamic_nolpv"):
        report = law_stability(law, 0.3, models)
        assert report.model == "D3" and report.fit_nrmse == 0.45 and report.lam == pytest.approx(0.55)
        assert not report.stable and "(1 - D3 nrmse)" in report.message
        direct = stability_margin(law, 0.3, fit_nrmse=0.45)
        assert (report.margin, report.zero_s, report.stable) == (direct.margin, direct.zero_s, direct.stable)


@pytest.mark.parametrize("value", [None, 1.0, float("nan"), -0.1])
def test_law_stability_without_a_usable_fit_error_says_so(value):
    with pytest.raises(ModelError, match=r"D3 has no usable fit error \(nrmse=.*\); stability not shown"):
        law_stability("dynamic", 0.3, _models(0.05, value))
    with pytest.raises(ModelError, match="needs model S3, which is missing"):
        law_stability("static", 0.3, {"D3": SimpleNamespace(fit={"nrmse": 0.1})})


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        (("none", 0.3, 1.0), {}, "law must be one of"),
        (("D3", 0.3, 1.0), {}, "law must be one of"),
        (("dynamic", 0.0, 1.0), {}, r"alpha: must lie in \(0, 1\]"),
        (("static", 1.2, 1.0), {}, r"alpha: must lie in \(0, 1\]"),
        (("dynamic", 0.3), {}, "give exactly one of lam and fit_nrmse"),
        (("dynamic", 0.3, 0.9), {"fit_nrmse": 0.1}, "give exactly one of lam and fit_nrmse"),
        (("dynamic", 0.3), {"fit_nrmse": 1.0}, r"fit_nrmse: must lie in \[0, 1\)"),
        (("static", 0.3, -0.5), {}, "lam: must be a finite number > 0"),
        (("dynamic", 0.3, 1.0), {"kp": 0.0}, "kp: must be a finite number > 0"),
        (("static", 0.3, 1.0), {"b": math.nan}, "b: must be a finite number > 0"),
    ],
)
def test_bad_input(args, kwargs, match):
    with pytest.raises(ModelError, match=match):
        stability_margin(*args, **kwargs)
    if args[0] not in LAWS:
        with pytest.raises(ModelError, match=match):
            law_stability(args[0], 0.3, _models(0.1, 0.1))
