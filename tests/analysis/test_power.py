"""``analysis.power``: published numbers re-estimated on bootstrap resamples of the participants.

The resampling and the summary are checked on data written here; the whole bootstrap on a
synthetic study 2 (``fixtures.build_study2``, whose dynamic condition lowers the torque
strongly) is ``-m slow``: it fits the study's mixed models once per resample.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from fixtures import build_study2
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.errors import AnalysisError
from analysis.metrics import metrics_table
from analysis.power import (
    POWER_COLUMNS,
    _power_table,
    _published_sign,
    _resample,
    bootstrap_replication,
)
from analysis.sessions import load_sessions


@pytest.mark.parametrize(("published", "published_p", "sign"), [
    ("-64", math.nan, -1.0), ("12", math.nan, 1.0), ("~-70", math.nan, -1.0), ("-14 (n.s.)", math.nan, math.nan),
    ("n.s.", math.nan, math.nan), ("", math.nan, math.nan), ("0", math.nan, math.nan), ("nan", math.nan, math.nan),
    # a significant bound has its value's side: Section V-B-2's "< 1 deg increase" (p = 0.015)
    ("<1", 0.015, 1.0), (">0.5", math.nan, 1.0), ("-8", 0.2, math.nan),
])
def test_the_published_side_of_zero(published, published_p, sign):
    got = _published_sign(published, published_p)
    assert (math.isnan(got) and math.isnan(sign)) or got == sign


@settings(max_examples=40, deadline=None)
@given(rows=st.lists(st.integers(min_value=1, max_value=4), min_size=2, max_size=6), seed=st.integers(0, 2**32 - 1))
def test_a_resample_draws_as_many_participants_each_with_all_its_rows(rows, seed):
    metrics = pd.DataFrame({"participant": [f"P{i}" for i, n in enumerate(rows) for _ in range(n)],
                            "value": [float(10 * i + j) for i, n in enumerate(rows) for j in range(n)]})
    sample = _resample(metrics, np.array(sorted(metrics["participant"].unique())), np.random.default_rng(seed))
    assert sample["participant"].nunique() == len(rows)  # a participant drawn twice is two participants
    for label, got in sample.groupby("participant"):
        original = label.rsplit("b", 1)[0]
        expected = metrics.loc[metrics["participant"] == original, "value"].to_numpy()
        np.testing.assert_array_equal(got["value"].to_numpy(), expected)


def _full(quantity: str, published: str, reference: str = "none") -> pd.DataFrame:
    return pd.DataFrame([{
        "study_id": "study2_assistance", "actuator": "small_pouch", "metric": "torque_mean_abs_nm",
        "trajectory": "triangle_8dps", "condition": "dynamic", "reference": reference, "quantity": quantity,
        "published": published, "published_p": math.nan, "this_study": -50.0, "this_p": 0.001,
        "n_participants": 8, "source": "Section V-B"}])


def test_the_fraction_counts_significant_resamples_on_the_published_side():
    estimates = np.array([[-40.0], [-60.0], [-10.0], [5.0], [np.nan]])
    p_values = np.array([[0.01], [0.001], [0.2], [0.01], [np.nan]])
    table = _power_table(_full("percent_change", "-64"), estimates, p_values)
    assert list(table.columns) == list(POWER_COLUMNS)
    row = table.iloc[0]
    assert row["significant_fraction"] == pytest.approx(2 / 5)  # -40 and -60; the unfitted one is not found
    assert row["resamples"] == 4  # resamples that gave a p
    assert row["ci_low"] == pytest.approx(np.percentile([-40, -60, -10, 5], 2.5))
    assert row["ci_high"] == pytest.approx(np.percentile([-40, -60, -10, 5], 97.5))


def test_a_published_null_counts_significance_on_either_side():
    estimates = np.array([[-40.0], [30.0], [-10.0]])
    p_values = np.array([[0.01], [0.001], [0.2]])
    table = _power_table(_full("percent_change", "n.s."), estimates, p_values)
    assert table.iloc[0]["significant_fraction"] == pytest.approx(2 / 3)


def test_a_dropped_trial_slope_counts_as_a_resample_without_the_slope():
    # seven resamples whose likelihood-ratio test dropped the trial term (no slope, p = 0.3),
    # three that kept it (slope -0.9, p = 0.01): the slope is found in 3 of 10
    estimates = np.array([[np.nan]] * 7 + [[-0.9]] * 3)
    p_values = np.array([[0.3]] * 7 + [[0.01]] * 3)
    table = _power_table(_full("slope_per_trial", "-0.448", reference=""), estimates, p_values)
    assert table.iloc[0]["significant_fraction"] == pytest.approx(0.3)
    assert table.iloc[0]["resamples"] == 10
    assert math.isnan(table.iloc[0]["ci_low"]) and math.isnan(table.iloc[0]["ci_high"])  # not over 3 of 10


def test_a_trial_slope_every_resample_kept_has_its_interval():
    estimates = np.array([[-0.9], [-0.5], [-0.2], [-1.1]])
    table = _power_table(_full("slope_per_trial", "-0.448", reference=""), estimates, np.full((4, 1), 0.01))
    assert table.iloc[0]["ci_low"] == pytest.approx(np.percentile(estimates, 2.5))
    assert table.iloc[0]["ci_high"] == pytest.approx(np.percentile(estimates, 97.5))


def test_a_significant_bound_counts_its_side_only():
    # "static increases the tracking error by < 1 deg" (p = 0.015): a significant decrease is not the finding
    full = _full("difference", "<1").assign(published_p=0.015)
    table = _power_table(full, np.array([[-0.4], [0.3], [0.5]]), np.array([[0.001], [0.01], [0.3]]))
    assert table.iloc[0]["significant_fraction"] == pytest.approx(1 / 3)


def test_a_mean_has_an_interval_and_no_fraction():
    table = _power_table(_full("mean", "0.13", reference=""), np.array([[0.1], [0.2]]), np.full((2, 1), np.nan))
    assert math.isnan(table.iloc[0]["significant_fraction"])
    assert table.iloc[0]["ci_low"] == pytest.approx(np.percentile([0.1, 0.2], 2.5))


def test_too_few_resamples_or_participants_are_refused():
    metrics = pd.DataFrame({"participant": ["P1", "P1"]})
    with pytest.raises(AnalysisError, match="resamples"):
        bootstrap_replication(metrics, resamples=5)
    with pytest.raises(AnalysisError, match="seed must be a whole number >= 0, got -1"):
        bootstrap_replication(metrics, resamples=10, seed=-1)
    with pytest.raises(AnalysisError, match="at least 2"):
        bootstrap_replication(metrics, resamples=10)


@pytest.mark.slow  # fits the study-2 mixed models 2 x 10 times
@pytest.mark.long(115)
def test_a_strong_effect_is_found_in_every_resample_and_workers_do_not_change_the_result(tmp_path):
    build_study2(tmp_path, participants=["01", "02", "03", "04"], speeds_dps=(8.0,), trials_per_condition=2)
    sessions, _ = load_sessions(tmp_path)
    metrics = metrics_table(sessions).frame
    one = bootstrap_replication(metrics, resamples=10, seed=3, jobs=1)
    two = bootstrap_replication(metrics, resamples=10, seed=3, jobs=2)
    pd.testing.assert_frame_equal(one, two)
    torque = one.loc[(one["metric"] == "torque_mean_abs_nm") & (one["trajectory"] == "triangle_8dps")
                     & (one["condition"] == "dynamic") & (one["quantity"] == "percent_change")].iloc[0]
    assert torque["this_study"] < 0
    assert torque["ci_low"] <= torque["this_study"] <= torque["ci_high"]
    assert torque["significant_fraction"] == 1.0


@pytest.mark.slow  # fits every study-2 mixed model once, and those of the published pairs once more
def test_leaving_out_the_unpublished_models_changes_no_published_number(tmp_path):
    from analysis.columns import STUDY2_MODEL_COLUMNS
    from analysis.mixed import study2_tables
    from analysis.pipeline import per_group
    from analysis.power import replication_of
    from analysis.published import replication_table
    from analysis.tables import condition_summary, study_rows

    build_study2(tmp_path, participants=["01", "02", "03"], speeds_dps=(8.0, 40.0), trials_per_condition=2)
    metrics = metrics_table(load_sessions(tmp_path)[0]).frame
    models, contrasts = per_group(study_rows(metrics, 2), study2_tables, STUDY2_MODEL_COLUMNS)
    pd.testing.assert_frame_equal(replication_of(metrics),
                                  replication_table(condition_summary(metrics), contrasts, models))
