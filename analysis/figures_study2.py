"""Study 2 figures (Section V-B): smoothness (Fig. 6b), change vs no control per speed (Fig. 7) and
target reaching (Fig. 8b-c).

Bars of a metric (Fig. 6b, finish time) are mean +- SD over participants; bars of a change
(Figs. 7, 8) are the mixed model's percent change vs no control +- SE (``study2_contrasts.csv``).
Each participant is a point on every bar: their own mean, or their own percent change against
their own no-control mean, joined across the conditions of one speed or muscle (every
participant ran every condition). Only conditions that were run get a bar and a legend entry.
"""
from __future__ import annotations

__all__ = ["EMG_METRICS", "CHANGE_METRICS", "fig6_acceleration", "fig7_assistance_change", "fig8_reaching"]

import math
from pathlib import Path

import pandas as pd

from .columns import REFERENCE_CONDITION, contrast_label
from .figures import (
    CONDITION_COLORS,
    Marks,
    draw_participants,
    legend_below,
    new_figure,
    participant_changes,
    participant_means,
    pick,
    save_figure,
    trajectories_of,
    value_of,
    with_layers,
)
from .figures_catalog import figure_title, study_stem
from .tables import METRIC_LABELS, significance_mark, study_rows

EMG_METRICS = ("emg_FCU", "emg_FCR", "emg_ECU", "emg_ECR")
CHANGE_METRICS = ("torque_mean_abs_nm", *EMG_METRICS)
ASSISTED = ("static", "dynamic", "dynamic_nolpv")
LEGEND_BOTTOM_IN = 0.95


def _change_rows(contrasts: pd.DataFrame, study: str, actuator: str, metric: str, trajectory: str,
                 conditions: tuple[str, ...]) -> list[dict]:
    """Percent change vs no control (+- SE in percent of the no-control prediction) from the contrasts."""
    rows = []
    between = value_of(contrasts, "p_bh", study=study, actuator=actuator, metric=metric, trajectory=trajectory,
                       contrast=contrast_label("dynamic", "static"))
    for condition in conditions:
        sel = pick(contrasts, study=study, actuator=actuator, metric=metric, trajectory=trajectory,
                   contrast=contrast_label(condition, REFERENCE_CONDITION))
        if sel.empty:
            continue
        row = sel.iloc[0]
        base = float(row["none_mean_pred"])
        se_pct = 100.0 * float(row["se"]) / abs(base) if math.isfinite(base) and base != 0 else math.nan
        rows.append({"trajectory": trajectory, "metric": metric, "condition": condition,
                     "percent_change_vs_none": float(row["percent_change_vs_none"]), "se_percent": se_pct,
                     "p_bh_vs_none": float(row["p_bh"]), "mark_vs_none": significance_mark(float(row["p_bh"])),
                     "p_bh_dynamic_vs_static": between, "mark_dynamic_vs_static": significance_mark(between)})
    return rows


def _change_panel(ax, data: pd.DataFrame, points: pd.DataFrame, groups: list[str], group_column: str,
                  ylabel: str) -> None:
    """Bars of percent change vs no control (+- SE) per group and condition, marks, participants' changes."""
    marks = Marks(ax)
    conditions = [c for c in ASSISTED if c in set(data["condition"])]
    width = 0.8 / max(1, len(conditions))

    def x_of(group: str, condition: str) -> float:
        return groups.index(group) - 0.4 + (conditions.index(condition) + 0.5) * width

    for condition in conditions:
        sel = data.loc[data["condition"] == condition]
        marks.bars([x_of(g, condition) for g in sel[group_column]], sel["percent_change_vs_none"],
                   sel["se_percent"], width, CONDITION_COLORS[condition], condition)
    mine = points.loc[points["condition"].isin(conditions) & points[group_column].isin(groups)]
    draw_participants(marks, mine, [x_of(g, c) for g, c in zip(mine[group_column], mine["condition"], strict=True)],
                      ["participant", group_column])
    for condition in conditions:
        sel = data.loc[data["condition"] == condition]
        for group, p_bh in zip(sel[group_column], sel["p_bh_vs_none"], strict=True):
            marks.at_bar(x_of(group, condition), p_bh, CONDITION_COLORS[condition])
    if "static" in conditions and "dynamic" in conditions:
        for group in groups:
            sel = data.loc[data[group_column] == group, "p_bh_dynamic_vs_static"]
            if not sel.empty:
                marks.bracket(x_of(group, "static"), x_of(group, "dynamic"), float(sel.iloc[0]))
    marks.finish()
    ax.axhline(0.0, color="black", lw=0.6)
    ax.set_xticks(range(len(groups)), [g.replace("triangle_", "").replace("emg_", "") for g in groups])
    ax.set_ylabel(ylabel)


def _condition_bars(ax, data: pd.DataFrame, points: pd.DataFrame, between: float = math.nan) -> None:
    """Mean +- SD bars, one per condition in ``data``'s order, participants joined, marks vs no control."""
    marks = Marks(ax)
    conditions = list(data["condition"])
    for x, (_, row) in enumerate(data.iterrows()):
        marks.bars([x], [row["mean"]], [row["sd"]], 0.7, CONDITION_COLORS[row["condition"]], row["condition"])
    mine = points.loc[points["condition"].isin(conditions)]
    draw_participants(marks, mine, [conditions.index(c) for c in mine["condition"]], ["participant"])
    for x, (_, row) in enumerate(data.iterrows()):
        marks.at_bar(x, row.get("p_bh_vs_none", math.nan), CONDITION_COLORS[row["condition"]])
    if "static" in conditions and "dynamic" in conditions:
        marks.bracket(conditions.index("static"), conditions.index("dynamic"), between)
    marks.finish()
    ax.set_xticks(range(len(conditions)), [c.replace("_", "\n") for c in conditions])


def _metric_rows(summary: pd.DataFrame, contrasts: pd.DataFrame, study: str, actuator: str, metric: str,
                 trajectory: str) -> pd.DataFrame:
    """Mean +- SD per condition run (``condition_summary.csv``) with its contrast vs no control."""
    part = pick(study_rows(summary, 2), study=study, actuator=actuator, trajectory=trajectory, metric=metric)
    rows = []
    for condition in [c for c in CONDITION_COLORS if c in set(part.get("condition", []))]:
        stats = part.loc[part["condition"] == condition].iloc[0]
        change = _change_rows(contrasts, study, actuator, metric, trajectory, (condition,))
        extra = {k: v for k, v in change[0].items() if k not in ("trajectory", "metric", "condition")} if change else {}
        rows.append({"trajectory": trajectory, "metric": metric, "condition": condition,
                     "n_participants": int(stats["n_participants"]), "mean": float(stats["mean"]),
                     "sd": float(stats["sd"]), **extra})
    return pd.DataFrame(rows)


def _participants(metrics: pd.DataFrame, study: str, actuator: str, trajectory: str, metric: str) -> pd.DataFrame:
    means = pick(participant_means(metrics, study), actuator=actuator, trajectory=trajectory, metric=metric)
    return means.drop(columns="actuator")


def _normalised_rows(data: pd.DataFrame, points: pd.DataFrame) -> pd.DataFrame:
    """Mean +- SD over participants of each one's percent change vs their own no control (Section V-B-1)."""
    rows = []
    for _, row in data.loc[data["condition"] != REFERENCE_CONDITION].iterrows():
        values = points.loc[points["condition"] == row["condition"], "value"].dropna()
        rows.append({**row.to_dict(), "n_participants": int(values.size),
                     "mean": float(values.mean()) if values.size else math.nan,
                     "sd": float(values.std(ddof=1)) if values.size > 1 else math.nan})
    return pd.DataFrame(rows)


def fig6_acceleration(summary: pd.DataFrame, contrasts: pd.DataFrame, metrics: pd.DataFrame, out_dir: Path,
                      study: str, actuator: str = "small_pouch", trajectory: str = "triangle_8dps") -> list[Path]:
    """Fig. 6b: mean absolute acceleration per condition at 8 deg/s (Section V-B-1), participants joined.

    Left: the raw values (mean +- SD over participants); right: each condition normalised to the
    participant's own no control, as the paper does ("We normalized each of the controller
    conditions with the no control case"), as percent change (mean +- SD over participants).
    The CSV's ``panel`` column says which (``raw``, ``normalised``).
    """
    metric = "accel_mean_abs_deg_s2"
    data = _metric_rows(summary, contrasts, study, actuator, metric, trajectory)
    if data.empty:
        return []
    points = _participants(metrics, study, actuator, trajectory, metric)
    changes = pick(_changes(metrics, study, actuator), trajectory=trajectory, metric=metric)
    normalised = _normalised_rows(data, changes)
    between = value_of(contrasts, "p_bh", study=study, actuator=actuator, metric=metric, trajectory=trajectory,
                       contrast=contrast_label("dynamic", "static"))
    fig = new_figure(7.6, 3.6)
    ax_raw, ax_norm = fig.subplots(1, 2)
    _condition_bars(ax_raw, data, points, between)
    ax_raw.set_ylabel("mean |acceleration| (deg/s$^2$)")
    ax_raw.set_title("raw", fontsize=9)
    if not normalised.empty:
        _condition_bars(ax_norm, normalised, changes, between)
        ax_norm.axhline(0.0, color="black", lw=0.6)
    ax_norm.set_ylabel("change vs own no control (%)")
    ax_norm.set_title("normalised to no control", fontsize=9)
    title = f"smoothness at {trajectory.replace('triangle_', '')} (points: participants)"
    fig.suptitle(figure_title("acceleration_by_condition", title), fontsize=10)
    table = pd.concat([with_layers(data, points).assign(panel="raw"),
                       with_layers(normalised, changes).assign(panel="normalised")], ignore_index=True)
    table = table[["panel", *[c for c in table.columns if c != "panel"]]]
    return save_figure(fig, table, out_dir, study_stem(study, "acceleration_by_condition"), bottom_in=0.75)


def _changes(metrics: pd.DataFrame, study: str, actuator: str) -> pd.DataFrame:
    return pick(participant_changes(participant_means(metrics, study)), actuator=actuator).drop(columns="actuator")


def fig7_assistance_change(contrasts: pd.DataFrame, metrics: pd.DataFrame, out_dir: Path, study: str,
                           actuator: str = "small_pouch") -> list[Path]:
    """Fig. 7: change of interaction torque and per-muscle activation vs no control, per speed."""
    part = pick(contrasts, study=study, actuator=actuator)
    if part.empty:
        return []
    trajectories = [t for t in trajectories_of(part) if t.startswith("triangle_")]
    rows = [r for metric in CHANGE_METRICS for t in trajectories
            for r in _change_rows(part, study, actuator, metric, t, ASSISTED)]
    if not rows:
        return []
    data = pd.DataFrame(rows)
    points = _changes(metrics, study, actuator)
    points = points.loc[points["metric"].isin(CHANGE_METRICS) & points["trajectory"].isin(trajectories)]
    fig = new_figure(3.0 * len(CHANGE_METRICS), 3.6)
    axes = fig.subplots(1, len(CHANGE_METRICS), squeeze=False)[0]
    for ax, metric in zip(axes, CHANGE_METRICS, strict=True):
        _change_panel(ax, data.loc[data["metric"] == metric], points.loc[points["metric"] == metric], trajectories,
                      "trajectory", f"change in {METRIC_LABELS[metric]} (%)")
        ax.set_xlabel("reference speed")
    legend_below(fig, axes[0])
    title = "change vs no control (bars: model estimate +- SE; points: each participant's own change)"
    fig.suptitle(figure_title("torque_emg_change_by_speed", title), fontsize=10)
    return save_figure(fig, with_layers(data, points), out_dir, study_stem(study, "torque_emg_change_by_speed"),
                       bottom_in=LEGEND_BOTTOM_IN)


def fig8_reaching(summary: pd.DataFrame, contrasts: pd.DataFrame, metrics: pd.DataFrame, out_dir: Path,
                  study: str, actuator: str = "small_pouch", trajectory: str = "reaching") -> list[Path]:
    """Fig. 8b-c: change of torque and muscle activation in target reaching, and finish time."""
    changes = pd.DataFrame([r for metric in CHANGE_METRICS
                            for r in _change_rows(contrasts, study, actuator, metric, trajectory, ("static", "dynamic"))])
    times = _metric_rows(summary, contrasts, study, actuator, "finish_time_s", trajectory)
    if changes.empty and times.empty:
        return []
    points = _changes(metrics, study, actuator)
    points = points.loc[(points["trajectory"] == trajectory) & points["metric"].isin(CHANGE_METRICS)]
    time_points = _participants(metrics, study, actuator, trajectory, "finish_time_s")
    fig = new_figure(11.0, 3.6)
    ax_torque, ax_emg, ax_time = fig.subplots(1, 3, width_ratios=[1, 2.2, 1.2])
    if not changes.empty:
        torque = changes.loc[changes["metric"] == "torque_mean_abs_nm"]
        _change_panel(ax_torque, torque, points.loc[points["metric"] == "torque_mean_abs_nm"], [trajectory],
                      "trajectory", "change in interaction torque (%)")
        emg = changes.loc[changes["metric"].isin(EMG_METRICS)]
        muscles = [m for m in EMG_METRICS if m in set(emg["metric"])]
        _change_panel(ax_emg, emg, points.loc[points["metric"].isin(muscles)], muscles, "metric",
                      "change in activation (%)")
    if not times.empty:
        _condition_bars(ax_time, times, time_points)
        ax_time.set_ylabel("finish time (s)")
    legend_below(fig, ax_emg if not changes.empty else ax_time)
    title = "target reaching (change vs no control, model estimate +- SE; finish time mean +- SD; points: participants)"
    fig.suptitle(figure_title("reaching_change_and_finish_time", title), fontsize=10)
    data = pd.concat([f for f in (changes, times) if not f.empty], ignore_index=True)
    return save_figure(fig, with_layers(data, pd.concat([points, time_points], ignore_index=True)), out_dir,
                       study_stem(study, "reaching_change_and_finish_time"), bottom_in=LEGEND_BOTTOM_IN)
