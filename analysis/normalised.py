"""Each participant's values normalised to their own no-control condition (Section V-B, Figs. 6-7).

"We normalized each of the controller conditions with the no control case to minimize any
variance due to the baseline performance of the user." (Section V-B-1). For every participant,
trajectory and metric the trials of a condition are averaged first (as for the condition summary),
then divided by the same participant's no-control mean:

    ratio_to_none = mean_condition / mean_none,   percent_change_vs_none = 100 (ratio_to_none - 1)

:func:`participant_means` and :func:`participant_changes` are also the points of the bar figures
(:mod:`analysis.figures`); :func:`normalised_tables` writes them out as
``study2_normalised_participants.csv`` and their mean +- SD over participants as
``study2_normalised_summary.csv``, beside the raw ``condition_summary.csv``. A participant with no
no-control value, or a zero one, has NaN there (and is left out of the summary's mean).
"""
from __future__ import annotations

__all__ = [
    "PARTICIPANT_KEYS",
    "NORMALISED_PARTICIPANT_COLUMNS",
    "NORMALISED_SUMMARY_COLUMNS",
    "participant_means",
    "participant_changes",
    "normalised_tables",
]

import math

import numpy as np
import pandas as pd

from .columns import METRIC_COLUMNS, REFERENCE_CONDITION, STUDY2_CONDITIONS, trajectory_sort_key

PARTICIPANT_KEYS: tuple[str, ...] = ("actuator", "trajectory", "condition", "metric", "participant")
"""Columns that identify one participant's point: :func:`participant_means` adds ``value``."""

NORMALISED_PARTICIPANT_COLUMNS: tuple[str, ...] = (
    "study", "simulated", "actuator", "trajectory", "metric", "condition", "participant", "value", "none_value",
    "ratio_to_none", "percent_change_vs_none",
)
"""Columns of ``study2_normalised_participants.csv``: one row per participant and assisted condition."""

NORMALISED_SUMMARY_COLUMNS: tuple[str, ...] = (
    "study", "simulated", "actuator", "trajectory", "metric", "condition", "n_participants", "mean_ratio_to_none",
    "sd_ratio_to_none", "mean_percent_change_vs_none", "sd_percent_change_vs_none", "se_percent_change_vs_none",
)
"""Columns of ``study2_normalised_summary.csv``: mean, SD (ddof 1) and SE over participants."""


def participant_means(metrics: pd.DataFrame, study: str) -> pd.DataFrame:
    """Each participant's mean of every metric per actuator, trajectory and condition (trials averaged).

    The values behind ``condition_summary.csv``'s mean +- SD (Sections IV-B, V-B): one row per
    :data:`PARTICIPANT_KEYS` with ``value``; metrics a participant has no value of are left out.
    """
    columns = [*PARTICIPANT_KEYS, "value"]
    if metrics is None or "study" not in metrics.columns:
        return pd.DataFrame(columns=columns)
    part = metrics.loc[(metrics["study"] == study).to_numpy()]
    if part.empty:
        return pd.DataFrame(columns=columns)
    keys = ["actuator", "trajectory", "condition", "participant"]
    names = [m for m in METRIC_COLUMNS if m in part.columns]
    means = part.assign(participant=part["participant"].astype(str)).groupby(keys, sort=True)[names].mean()
    long = means.reset_index().melt(id_vars=keys, value_vars=names, var_name="metric", value_name="value")
    return long.dropna(subset=["value"])[columns].reset_index(drop=True)


def _with_reference(means: pd.DataFrame) -> pd.DataFrame:
    keys = ["actuator", "trajectory", "metric", "participant"]
    reference = means.loc[means["condition"] == REFERENCE_CONDITION, [*keys, "value"]]
    merged = means.loc[means["condition"] != REFERENCE_CONDITION].merge(
        reference.rename(columns={"value": "none_value"}), on=keys, how="left")
    base = merged["none_value"].where(merged["none_value"] != 0)
    merged["ratio_to_none"] = merged["value"] / base
    merged["percent_change_vs_none"] = 100.0 * (merged["ratio_to_none"] - 1.0)
    return merged.reset_index(drop=True)


def participant_changes(means: pd.DataFrame) -> pd.DataFrame:
    """Each participant's percent change against their own no-control mean (the points of Figs. 6-8).

    ``value = 100 (mean_condition / mean_none - 1)`` per actuator, trajectory and metric; NaN
    where the participant has no no-control value or it is zero. No-control rows are left out.
    """
    merged = _with_reference(means)
    merged["value"] = merged["percent_change_vs_none"]
    return merged[[*PARTICIPANT_KEYS, "value"]]


def _sorted(frame: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    order = {c: i for i, c in enumerate(STUDY2_CONDITIONS)}

    def key(column: pd.Series) -> pd.Series:
        if column.name == "trajectory":
            return column.map(lambda name: trajectory_sort_key(str(name)))
        if column.name == "condition":
            return column.map(lambda name: order.get(name, len(order)))
        return column

    return frame.sort_values(keys, kind="mergesort", key=key).reset_index(drop=True)


def normalised_tables(metrics: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(per participant, summary)`` of study 2's conditions normalised to no control (Section V-B).

    ``metrics`` is the per-trial metrics table; only rows whose condition is a study-2 control
    condition are used, each study id on its own and a dry run never with a real session. See the module docstring for the definitions.
    """
    rows = metrics.loc[metrics["condition"].isin(STUDY2_CONDITIONS)] if not metrics.empty else metrics
    parts = []
    for (study, simulated), group in rows.groupby(["study", "simulated"], sort=True) if not rows.empty else []:
        merged = _with_reference(participant_means(group, study))
        if not merged.empty:
            parts.append(merged.assign(study=study, simulated=simulated))
    keys = ["study", "simulated", "actuator", "metric", "trajectory", "condition", "participant"]
    if not parts:
        return (pd.DataFrame(columns=list(NORMALISED_PARTICIPANT_COLUMNS)),
                pd.DataFrame(columns=list(NORMALISED_SUMMARY_COLUMNS)))
    people = _sorted(pd.concat(parts, ignore_index=True)[list(NORMALISED_PARTICIPANT_COLUMNS)], keys)
    summary_rows = []
    for key, group in people.groupby(keys[:-1], sort=False):
        ratio = group["ratio_to_none"].dropna().to_numpy(dtype=float)
        change = 100.0 * (ratio - 1.0)
        n = int(ratio.size)
        sd = float(np.std(change, ddof=1)) if n > 1 else math.nan
        summary_rows.append({
            **dict(zip(keys[:-1], key, strict=True)),
            "n_participants": n,
            "mean_ratio_to_none": float(ratio.mean()) if n else math.nan,
            "sd_ratio_to_none": float(np.std(ratio, ddof=1)) if n > 1 else math.nan,
            "mean_percent_change_vs_none": float(change.mean()) if n else math.nan,
            "sd_percent_change_vs_none": sd,
            "se_percent_change_vs_none": sd / math.sqrt(n) if n > 1 else math.nan,
        })
    summary = _sorted(pd.DataFrame(summary_rows, columns=list(NORMALISED_SUMMARY_COLUMNS)), keys[:-1])
    return people, summary
