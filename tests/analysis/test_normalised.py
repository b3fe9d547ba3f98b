"""Tests of analysis.normalised: each study-2 condition over the participant's own no control (Section V-B)."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from analysis.columns import METRIC_COLUMNS
from analysis.normalised import normalised_tables, participant_changes, participant_means


def _metrics(rng: np.random.Generator, participants=("P01", "P02", "P03"), simulated=False) -> pd.DataFrame:
    rows = []
    for p_index, participant in enumerate(participants):
        for trajectory in ("triangle_8dps", "triangle_40dps"):
            for condition, factor in (("none", 1.0), ("static", 0.4), ("dynamic", 0.3)):
                for trial in (1, 2, 3):
                    row = dict.fromkeys(METRIC_COLUMNS, math.nan)
                    row.update(study="study2_assistance", simulated=simulated, actuator="small_pouch",
                               participant=participant, trajectory=trajectory, condition=condition, trial=trial)
                    row["torque_mean_abs_nm"] = (1.0 + p_index) * factor * (1.0 + 0.1 * rng.standard_normal())
                    rows.append(row)
    return pd.DataFrame(rows)


def test_each_condition_is_divided_by_the_same_participants_no_control_mean():
    metrics = _metrics(np.random.default_rng(1))
    people, summary = normalised_tables(metrics)
    # independent route: a pivot of trial means per participant
    means = metrics.groupby(["participant", "trajectory", "condition"])["torque_mean_abs_nm"].mean().unstack()
    for _, row in people.loc[people["metric"] == "torque_mean_abs_nm"].iterrows():
        expected = means.loc[(row["participant"], row["trajectory"]), row["condition"]] / \
            means.loc[(row["participant"], row["trajectory"]), "none"]
        assert row["ratio_to_none"] == pytest.approx(expected, rel=1e-12)
        assert row["percent_change_vs_none"] == pytest.approx(100 * (expected - 1), rel=1e-12)
    assert set(people["condition"]) == {"static", "dynamic"}
    one = summary.loc[(summary["metric"] == "torque_mean_abs_nm") & (summary["trajectory"] == "triangle_8dps")
                      & (summary["condition"] == "static")].iloc[0]
    ratios = (means.xs("triangle_8dps", level="trajectory")["static"]
              / means.xs("triangle_8dps", level="trajectory")["none"]).to_numpy()
    assert one["n_participants"] == 3
    assert one["mean_ratio_to_none"] == pytest.approx(ratios.mean(), rel=1e-12)
    assert one["sd_percent_change_vs_none"] == pytest.approx(100 * np.std(ratios, ddof=1), rel=1e-12)
    assert one["se_percent_change_vs_none"] == pytest.approx(100 * np.std(ratios, ddof=1) / math.sqrt(3), rel=1e-12)
    # the participants' different baselines (1x, 2x, 3x) are gone: ratios sit near 0.4
    assert one["mean_ratio_to_none"] == pytest.approx(0.4, abs=0.1)


def test_summary_orders_trajectories_by_speed_and_conditions_as_the_paper():
    _, summary = normalised_tables(_metrics(np.random.default_rng(2)))
    torque = summary.loc[summary["metric"] == "torque_mean_abs_nm"]
    assert list(torque["trajectory"]) == ["triangle_8dps"] * 2 + ["triangle_40dps"] * 2
    assert list(torque["condition"]) == ["static", "dynamic"] * 2


def test_a_participant_without_no_control_gets_nan_and_is_left_out_of_the_mean():
    metrics = _metrics(np.random.default_rng(3))
    metrics = metrics.loc[~((metrics["participant"] == "P02") & (metrics["condition"] == "none"))]
    people, summary = normalised_tables(metrics)
    p02 = people.loc[people["participant"] == "P02"]
    assert p02["ratio_to_none"].isna().all()
    assert (summary.loc[summary["metric"] == "torque_mean_abs_nm", "n_participants"] == 2).all()


def test_a_dry_run_is_never_normalised_with_a_real_session():
    rng = np.random.default_rng(4)
    real = _metrics(rng)
    sim = _metrics(rng, simulated=True)
    sim.loc[sim["condition"] == "none", "torque_mean_abs_nm"] *= 10.0
    people, summary = normalised_tables(pd.concat([real, sim], ignore_index=True))
    assert set(summary["simulated"]) == {False, True}
    real_ratio = summary.loc[~summary["simulated"].astype(bool), "mean_ratio_to_none"]
    sim_ratio = summary.loc[summary["simulated"].astype(bool), "mean_ratio_to_none"]
    assert (real_ratio.to_numpy() > 0.2).all() and (sim_ratio.to_numpy() < 0.06).all()


def test_participant_changes_are_the_normalised_percent_changes():
    metrics = _metrics(np.random.default_rng(5))
    people, _ = normalised_tables(metrics)
    changes = participant_changes(participant_means(metrics, "study2_assistance"))
    merged = changes.merge(people, on=["actuator", "trajectory", "condition", "metric", "participant"])
    assert len(merged) == len(changes) == len(people)
    np.testing.assert_allclose(merged["value_x"], merged["percent_change_vs_none"], rtol=1e-12)


def test_empty_input_gives_empty_tables_with_their_columns():
    people, summary = normalised_tables(_metrics(np.random.default_rng(6)).iloc[0:0])
    assert people.empty and summary.empty
    assert "ratio_to_none" in people.columns and "mean_ratio_to_none" in summary.columns
