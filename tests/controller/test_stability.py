"""Tests of controller/stability.py: Eq. 6-8.

Reference: a direct numerical root (scipy.optimize.brentq) of the characteristic
equation 1 - (1 - alpha)/lam + Kp/(lam (b s + k)) = 0 as written in Eq. 7.
"""
from __future__ import annotations

import math

import pytest
from scipy import optimize

from controller.errors import ModelError
from controller.stability import stability_margin


def direct_root(alpha: float, lam: float, k: float, b: float, kp: float) -> float:
    """Real root of Eq. 7 found by bracketing on each side of its pole s = -k/b."""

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


@pytest.mark.parametrize(
    ("alpha", "lam"),
    [(0.3, 1.0), (0.3, 0.8), (0.3, 0.71), (0.3, 0.69), (0.3, 0.5), (0.1, 0.2), (1.0, 0.3), (0.83, 0.9), (0.5, 1.4)],
)
@pytest.mark.parametrize(("k", "b", "kp"), [(1.5, 0.03, 50.0), (4.0, 0.1, 20.0)])
def test_zero_matches_direct_root_of_the_characteristic_equation(alpha, lam, k, b, kp):
    report = stability_margin(alpha, lam, k=k, b=b, kp=kp)
    assert report.zero_s == pytest.approx(direct_root(alpha, lam, k, b, kp), rel=1e-9)
    assert report.margin == pytest.approx(lam + alpha - 1)
    assert report.stable == (lam + alpha >= 1)
    assert (report.zero_s < 0) == report.stable


@pytest.mark.parametrize(("alpha", "lam"), [(0.3, 0.6), (0.1, 0.85), (0.5, 0.2)])
def test_lam_plus_alpha_below_one_is_unstable_with_the_zero_in_the_rhp(alpha, lam):
    report = stability_margin(alpha, lam)
    assert not report.stable
    assert report.zero_s > 0
    assert report.margin < 0
    assert "UNSTABLE" in report.message and f"{report.zero_s:.4g}" in report.message


def test_no_uncertainty_is_stable_for_any_alpha():
    for alpha in (0.01, 0.3, 0.83, 1.0):
        report = stability_margin(alpha, 1.0)
        assert report.stable and report.zero_s < 0
        assert report.message.startswith(f"Assistance alpha = {alpha:.3g} with lambda = 1 is stable")


def test_boundary_lam_plus_alpha_equal_one_is_stable_with_no_finite_root():
    report = stability_margin(0.25, 0.75)
    assert report.margin == 0.0
    assert report.stable
    assert report.zero_s == -math.inf
    assert report.to_dict()["zero_s"] is None
    assert "minus infinity" in report.message


def test_lam_from_fit_nrmse_is_the_worst_case_overestimate():
    stable = stability_margin(0.3, fit_nrmse=0.2)
    assert stable.lam == pytest.approx(0.8) and stable.lam_source == "fit_nrmse"
    assert stable.stable and stable.margin == pytest.approx(0.1)
    assert "(1 - fit NRMSE)" in stable.message
    unstable = stability_margin(0.3, fit_nrmse=0.45)
    assert not unstable.stable and unstable.zero_s > 0
    data = unstable.to_dict()
    assert data["lam"] == pytest.approx(0.55) and data["stable"] is False and data["alpha"] == 0.3


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        ((0.0, 1.0), {}, r"alpha: must lie in \(0, 1\]"),
        ((1.2, 1.0), {}, r"alpha: must lie in \(0, 1\]"),
        ((0.3,), {}, "give exactly one of lam and fit_nrmse"),
        ((0.3, 0.9), {"fit_nrmse": 0.1}, "give exactly one of lam and fit_nrmse"),
        ((0.3,), {"fit_nrmse": 1.0}, r"fit_nrmse: must lie in \[0, 1\)"),
        ((0.3, -0.5), {}, "lam: must be a finite number > 0"),
        ((0.3, 1.0), {"kp": 0.0}, "kp: must be a finite number > 0"),
        ((0.3, 1.0), {"b": math.nan}, "b: must be a finite number > 0"),
    ],
)
def test_bad_input(args, kwargs, match):
    with pytest.raises(ModelError, match=match):
        stability_margin(*args, **kwargs)
