"""Tests of analysis.published.reproduced: this study's verdict on each published finding."""
from __future__ import annotations

import math

import pytest

from analysis.published import CHANGE_TOLERANCE_POINTS, reproduced


@pytest.mark.parametrize("value, agrees, expected", [
    (-64.0, "yes", "yes"),
    (-64.0 + CHANGE_TOLERANCE_POINTS - 0.1, "yes", "yes"),
    (-64.0 + CHANGE_TOLERANCE_POINTS + 0.1, "yes", "no"),   # right direction, too far
    (-64.0, "no", "no"),                                     # close, but significance disagrees
    (math.nan, "", ""),                                      # no estimate
])
def test_a_change_vs_no_control_must_agree_and_be_close(value, agrees, expected):
    assert reproduced("percent_change", "eq", -64.0, agrees, value) == expected


def test_a_change_reported_as_not_significant_without_a_number_needs_only_agreement():
    assert reproduced("percent_change", "ns", math.nan, "yes", 30.0) == "yes"
    assert reproduced("percent_change", "ns", math.nan, "no", 3.0) == "no"


def test_a_pouch_change_has_no_test_and_is_judged_by_distance():
    assert reproduced("percent_change", "eq", 12.0, "", 20.0) == "yes"
    assert reproduced("percent_change", "eq", 12.0, "", 40.0) == "no"


@pytest.mark.parametrize("relation, published, value, expected", [
    ("eq", 0.13, 0.15, "yes"), ("eq", 0.13, 0.2, "no"), ("lt", 0.07, 0.05, "yes"), ("lt", 0.07, 0.08, "no"),
    ("gt", 0.4, 0.5, "yes"), ("gt", 0.4, 0.3, "no"), ("eq", 0.13, math.nan, ""),
])
def test_a_mean_is_within_its_tolerance_or_on_the_side_of_its_bound(relation, published, value, expected):
    assert reproduced("mean", relation, published, "", value) == expected


def test_slopes_and_differences_follow_agreement():
    assert reproduced("slope_per_trial", "eq", -3.2, "yes", -1.0) == "yes"
    assert reproduced("difference", "eq", 1.0, "no", 0.2) == "no"
    # the trial term was dropped (no slope) but the LRT p agrees with "no learning effect"
    assert reproduced("slope_per_trial", "ns", math.nan, "yes", math.nan) == "yes"
