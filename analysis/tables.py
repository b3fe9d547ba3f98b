"""Tables: deterministic CSV writing, condition summaries, summary.md and summary.tex.

CSV files are byte-identical for identical input: rows are sorted, floats are
written with :data:`FLOAT_FORMAT`, NaN as an empty field, ``\\n`` line ends,
no index and no timestamps.

The summaries follow the results paragraphs of Sections IV-B and V-B: mean
+- SD over participants (each participant's trials averaged first) per
condition and trajectory, the model-based percent change against no
assistance from :func:`analysis.mixed.study2_tables`, and significance marks
from the Benjamini-Hochberg adjusted p-values (``*`` p_bh < 0.05, ``**``
< 0.01, ``***`` < 0.001).
"""
from __future__ import annotations

__all__ = [
    "FLOAT_FORMAT",
    "SUMMARY_COLUMNS",
    "write_csv",
    "study_rows",
    "condition_summary",
    "significance_mark",
    "summary_markdown",
    "summary_latex",
]

import math
import re
from pathlib import Path

import numpy as np
import pandas as pd

from .columns import (
    METRICS_STUDY1,
    METRICS_STUDY2,
    METRICS_STUDY2_DESCRIPTIVE,
    REFERENCE_CONDITION,
    STUDY1_CONDITIONS,
    STUDY1_PAIRS,
    STUDY2_CONDITIONS,
    contrast_label,
    pair_label,
    trajectory_sort_key,
)

FLOAT_FORMAT = "%.6g"
"""Six significant digits: p-values near 1e-30 survive, reruns give the same bytes."""

SUMMARY_COLUMNS: tuple[str, ...] = (
    "study", "actuator", "trajectory", "condition", "metric", "n_participants", "n_trials", "mean", "sd",
)
"""Columns of ``condition_summary.csv``: mean and SD over participants of per-participant means."""

METRIC_LABELS: dict[str, str] = {
    "nrmse": "NRMSE",
    "lag_norm": "normalised lag",
    "torque_mean_abs_nm": "interaction torque",
    "emg_FCU": "FCU activation",
    "emg_FCR": "FCR activation",
    "emg_ECU": "ECU activation",
    "emg_ECR": "ECR activation",
    "tracking_rmse_deg": "tracking RMSE",
    "accel_mean_abs_deg_s2": "mean absolute acceleration",
    "finish_time_s": "finish time",
    "reach_speed_deg_s": "reaching speed",
}
METRIC_UNITS: dict[str, str] = {
    "torque_mean_abs_nm": "N m",
    "tracking_rmse_deg": "deg",
    "accel_mean_abs_deg_s2": "deg/s^2",
    "finish_time_s": "s",
    "reach_speed_deg_s": "deg/s",
}


def write_csv(frame: pd.DataFrame, path: Path, sort_by: list[str] | None = None) -> Path:
    """Write ``frame`` deterministically (see the module docstring); returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = frame
    if sort_by:
        keys = [c for c in sort_by if c in out.columns]
        if keys:
            out = out.sort_values(keys, kind="mergesort", key=_sort_key)
    text = _formatted_floats(out).to_csv(index=False, float_format=FLOAT_FORMAT, na_rep="", lineterminator="\n")
    path.write_text(text, encoding="utf-8", errors="backslashreplace", newline="\n")  # as report.md
    return path


def _formatted_floats(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` with its float64 columns turned into the text ``to_csv`` would write for them
    (:data:`FLOAT_FORMAT`, NaN as an empty field): one ``%`` per value instead of pandas'
    per-value formatter, several times faster on the long sample tables beside the figures."""
    positions = [k for k, dtype in enumerate(frame.dtypes) if dtype == np.float64]
    if not positions:
        return frame
    out = frame.copy(deep=False)
    for k in positions:
        values = frame.iloc[:, k].to_numpy()
        text = np.array([FLOAT_FORMAT % value for value in values.tolist()], dtype=object)
        text[np.isnan(values)] = ""
        out.isetitem(k, text)
    return out


def _sort_key(column: pd.Series) -> pd.Series:
    if column.name == "trajectory":
        return column.map(lambda name: trajectory_sort_key(str(name)))
    return column


def study_rows(metrics: pd.DataFrame, study: int) -> pd.DataFrame:
    """Rows of study 1 (condition is a model S1-D3) or study 2 (a control condition)."""
    conditions = STUDY1_CONDITIONS if study == 1 else STUDY2_CONDITIONS
    return metrics.loc[metrics["condition"].isin(conditions)]


def condition_summary(metrics: pd.DataFrame) -> pd.DataFrame:
    """Mean +- SD (ddof 1) over participants of each participant's mean, per condition and trajectory.

    Metrics are those of the row's study (:data:`analysis.columns.METRICS_STUDY1`
    or ``METRICS_STUDY2``); a metric with no value in a group is left out.
    """
    rows = []
    for study, metric_names in ((1, METRICS_STUDY1), (2, METRICS_STUDY2 + METRICS_STUDY2_DESCRIPTIVE)):
        part = study_rows(metrics, study)
        if part.empty:
            continue
        keys = ["study", "actuator", "trajectory", "condition"]
        for key, group in part.groupby(keys, sort=True):
            for metric in metric_names:
                values = group[["participant", metric]].dropna()
                if values.empty:
                    continue
                per_person = values.groupby("participant", sort=True)[metric].mean()
                rows.append({
                    **dict(zip(keys, key, strict=True)),
                    "metric": metric,
                    "n_participants": int(per_person.size),
                    "n_trials": int(len(values)),
                    "mean": float(per_person.mean()),
                    "sd": float(per_person.std(ddof=1)) if per_person.size > 1 else math.nan,
                })
    frame = pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))
    if frame.empty:
        return frame
    return _sorted(frame, ["study", "actuator", "metric", "trajectory", "condition"])


def _sorted(frame: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    return frame.sort_values(keys, kind="mergesort", key=_sort_key).reset_index(drop=True)


def significance_mark(p_bh: float) -> str:
    """``***`` < 0.001, ``**`` < 0.01, ``*`` < 0.05, else empty (also for NaN)."""
    if p_bh is None or not math.isfinite(p_bh):
        return ""
    if p_bh < 0.001:
        return "***"
    if p_bh < 0.01:
        return "**"
    if p_bh < 0.05:
        return "*"
    return ""


def _fmt(value: float, digits: int = 3) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value:.{digits}g}"


def _fmt_p(p: float) -> str:
    if p is None or not math.isfinite(p):
        return "n/a"
    return f"{p:.2g}" if p >= 1e-3 else f"{p:.1e}"


def _mean_sd(summary: pd.DataFrame, **where: str) -> str:
    row = _one(summary, **where)
    if row is None:
        return "n/a"
    return f"{_fmt(row['mean'])} +- {_fmt(row['sd'])}"


def _one(frame: pd.DataFrame, **where: str) -> pd.Series | None:
    if frame is None or frame.empty:
        return None
    mask = np.ones(len(frame), dtype=bool)
    for column, value in where.items():
        if column not in frame.columns:
            return None
        mask &= (frame[column] == value).to_numpy()
    chosen = frame.loc[mask]
    return None if chosen.empty else chosen.iloc[0]


def _trajectories(frame: pd.DataFrame) -> list[str]:
    return sorted(frame["trajectory"].astype(str).unique(), key=trajectory_sort_key)


def _groups(summary: pd.DataFrame, study: int) -> list[tuple[str, str, pd.DataFrame]]:
    part = study_rows(summary, study) if not summary.empty else summary
    if part.empty:
        return []
    groups = [(s, a, g) for (s, a), g in part.groupby(["study", "actuator"], sort=True)]
    return sorted(groups, key=lambda item: (item[0], item[1] != "small_pouch", item[1]))


def _select(frame: pd.DataFrame | None, study: str, actuator: str) -> pd.DataFrame:
    if frame is None or frame.empty:
        return pd.DataFrame()
    mask = np.ones(len(frame), dtype=bool)
    if "study" in frame.columns:
        mask &= (frame["study"] == study).to_numpy()
    if "actuator" in frame.columns:
        mask &= (frame["actuator"] == actuator).to_numpy()
    return frame.loc[mask]


def summary_markdown(summary: pd.DataFrame, study1: pd.DataFrame | None, models: pd.DataFrame | None,
                     contrasts: pd.DataFrame | None) -> str:
    """``summary.md``: tables and sentences shaped like the paper's results (Sections IV-B, V-B)."""
    lines = ["# Summary of results", "",
             "Mean +- SD over participants (each participant's trials averaged first). "
             "Marks: `*` p_bh < 0.05, `**` < 0.01, `***` < 0.001 (Benjamini-Hochberg per trajectory).", ""]
    for study, actuator, group in _groups(summary, 1):
        lines += _study1_markdown(study, actuator, group, _select(study1, study, actuator))
        if actuator != "small_pouch":
            lines += _pouch_sentences(summary.loc[summary["study"] == study], actuator)
    for study, actuator, group in _groups(summary, 2):
        lines += _study2_markdown(study, actuator, group, _select(models, study, actuator),
                                  _select(contrasts, study, actuator))
    if len(lines) == 4:
        lines.append("No metric rows to summarise.")
    return "\n".join(lines).rstrip() + "\n"


def _study1_markdown(study: str, actuator: str, group: pd.DataFrame, tests: pd.DataFrame) -> list[str]:
    lines = [f"## {study} ({actuator}): inverse-plant models as feedforward controllers (Section IV-B)", "",
             "| trajectory | model | NRMSE | normalised lag | n |", "|---|---|---|---|---|"]
    for trajectory in _trajectories(group):
        for model in STUDY1_CONDITIONS:
            row = _one(group, trajectory=trajectory, condition=model, metric="nrmse")
            if row is None:
                continue
            lag = _mean_sd(group, trajectory=trajectory, condition=model, metric="lag_norm")
            nrmse = _mean_sd(group, trajectory=trajectory, condition=model, metric="nrmse")
            lines.append(f"| {trajectory} | {model} | {nrmse} | {lag} | {int(row['n_participants'])} |")
    lines.append("")
    for trajectory in _trajectories(group):
        lines.append(_study1_sentence(trajectory, group, tests))
        lines.append("")
    return lines


def _study1_sentence(trajectory: str, group: pd.DataFrame, tests: pd.DataFrame) -> str:
    parts = []
    for metric in METRICS_STUDY1:
        static = group.loc[(group["trajectory"] == trajectory) & (group["metric"] == metric)
                           & group["condition"].str.startswith("S"), "mean"]
        dynamic = group.loc[(group["trajectory"] == trajectory) & (group["metric"] == metric)
                            & group["condition"].str.startswith("D"), "mean"]
        if static.size or dynamic.size:
            parts.append(f"{METRIC_LABELS[metric]} {_fmt(static.mean())} for the static models on average "
                         f"and {_fmt(dynamic.mean())} for the dynamic models")
    best = group.loc[(group["trajectory"] == trajectory) & (group["metric"] == "nrmse")]
    text = f"For the {trajectory} trajectory: " + "; ".join(parts) + "."
    if not best.empty:
        winner = best.sort_values(["mean", "condition"], kind="mergesort").iloc[0]
        text += f" Lowest NRMSE: {winner['condition']} ({_fmt(winner['mean'])})."
    tested = []
    for static_model, dynamic_model in STUDY1_PAIRS:
        for metric in METRICS_STUDY1:
            row = _one(tests, trajectory=trajectory, metric=metric, pair=pair_label(static_model, dynamic_model))
            if row is None or row["test"] == "none":
                continue
            tested.append(f"{row['pair']} {METRIC_LABELS[metric]}: p_bh = {_fmt_p(row['p_bh'])}"
                          f"{' ' + significance_mark(row['p_bh']) if significance_mark(row['p_bh']) else ''}"
                          f" ({row['test']})")
    if tested:
        text += " Static vs dynamic: " + "; ".join(tested) + "."
    return text


def _pouch_sentences(summary: pd.DataFrame, actuator: str) -> list[str]:
    """Section IV-B, Fig. 5b: each model's change on ``actuator`` relative to the small pouch."""
    lines = []
    other = summary.loc[summary["actuator"] == actuator]
    for trajectory in _trajectories(other):
        parts = []
        for model in STUDY1_CONDITIONS:
            changes = []
            for metric in METRICS_STUDY1:
                large = _one(other, trajectory=trajectory, condition=model, metric=metric)
                small = _one(summary, actuator="small_pouch", trajectory=trajectory, condition=model, metric=metric)
                if large is None or small is None or not small["mean"]:
                    continue
                change = 100.0 * (large["mean"] - small["mean"]) / small["mean"]
                changes.append(f"{METRIC_LABELS[metric]} {change:+.0f} % ({_fmt(large['mean'])})")
            if changes:
                parts.append(f"{model}: " + ", ".join(changes))
        if parts:
            lines += [f"{actuator} vs small_pouch at {trajectory}: " + "; ".join(parts) + ".", ""]
    return lines


def _study2_markdown(study: str, actuator: str, group: pd.DataFrame, models: pd.DataFrame,
                     contrasts: pd.DataFrame) -> list[str]:
    lines = [f"## {study} ({actuator}): human-in-the-loop assistance (Section V-B)", "",
             "Cells: mean +- SD over participants, then the mixed model's change vs no control with its mark; "
             "p_bh is Benjamini-Hochberg over the contrasts of one metric at one trajectory (each assisted "
             "condition vs no control and the controllers against each other, as `study2_contrasts.csv`'s "
             "`bh_family` names them). Each participant's own normalisation to no control is in "
             "`study2_normalised_summary.csv`.", ""]
    conditions = [c for c in STUDY2_CONDITIONS if c in set(group["condition"])]
    for metric in METRICS_STUDY2 + METRICS_STUDY2_DESCRIPTIVE:
        part = group.loc[group["metric"] == metric]
        if part.empty:
            continue
        unit = METRIC_UNITS.get(metric, "fraction of MVC" if metric.startswith("emg_") else "")
        lines += [f"### {METRIC_LABELS[metric]} ({unit})", "",
                  "| trajectory | " + " | ".join(conditions) + " |", "|---|" + "---|" * len(conditions)]
        for trajectory in _trajectories(part):
            cells = []
            for condition in conditions:
                cell = _mean_sd(part, trajectory=trajectory, condition=condition)
                if condition != REFERENCE_CONDITION and cell != "n/a":
                    change = _change(contrasts, metric, trajectory, condition)
                    if change:
                        cell += f" ({change})"
                cells.append(cell)
            lines.append(f"| {trajectory} | " + " | ".join(cells) + " |")
        lines.append("")
        for trajectory in _trajectories(part):
            sentence = _study2_sentence(metric, trajectory, contrasts, models)
            if sentence:
                lines.append(sentence)
        lines.append("")
    return lines


def _change(contrasts: pd.DataFrame, metric: str, trajectory: str, condition: str) -> str:
    row = _one(contrasts, metric=metric, trajectory=trajectory, contrast=contrast_label(condition, REFERENCE_CONDITION))
    if row is None or not math.isfinite(row["percent_change_vs_none"]):
        return ""
    return f"{row['percent_change_vs_none']:+.0f} %{significance_mark(row['p_bh'])}"


_BETWEEN_CONTROLLERS = (("dynamic", "static", "Dynamic vs static"),
                        ("dynamic", "dynamic_nolpv", "Dynamic vs dynamic without LPV"))


def _study2_sentence(metric: str, trajectory: str, contrasts: pd.DataFrame, models: pd.DataFrame) -> str:
    parts = []
    for condition in ("static", "dynamic", "dynamic_nolpv"):
        row = _one(contrasts, metric=metric, trajectory=trajectory,
                   contrast=contrast_label(condition, REFERENCE_CONDITION))
        if row is None or not math.isfinite(row["percent_change_vs_none"]):
            continue
        verb = "reduced" if row["percent_change_vs_none"] < 0 else "increased"
        parts.append(f"the {condition} controller {verb} the {METRIC_LABELS[metric]} by "
                     f"{abs(row['percent_change_vs_none']):.0f} % "
                     f"(p_bh = {_fmt_p(row['p_bh'])}{' ' + significance_mark(row['p_bh']) if significance_mark(row['p_bh']) else ', n.s.'})")
    text = ""
    if parts:
        text = f"For {trajectory}, relative to no control, " + "; ".join(parts) + "."
    for a, b, label in _BETWEEN_CONTROLLERS:
        between = _one(contrasts, metric=metric, trajectory=trajectory, contrast=contrast_label(a, b))
        if between is not None and math.isfinite(between["p_bh"]):
            same = "no significant difference" if not between["p_bh"] < 0.05 else "a significant difference"
            text += f" {label}: {same} (p_bh = {_fmt_p(between['p_bh'])})."
    model = _one(models, metric=metric, trajectory=trajectory)
    if model is not None and isinstance(model["final_formula"], str) and "trial" in model["final_formula"]:
        text += (f" Trial number kept in the model: {_fmt(model['trial_slope'])} per trial "
                 f"(p = {_fmt_p(model['trial_slope_p'])}).")
    return text.strip()


def summary_latex(summary: pd.DataFrame, contrasts: pd.DataFrame | None) -> str:
    """``summary.tex``: one booktabs table per study and actuator (mean +- SD, percent change, marks)."""
    out = ["% Generated by the exosuit analysis (tables/summary.tex); needs \\usepackage{booktabs}.", ""]
    for study, actuator, group in _groups(summary, 1):
        out += [f"% {study} ({actuator}), Section IV-B", "\\begin{tabular}{llll}", "\\toprule",
                "Trajectory & Model & NRMSE & Normalised lag \\\\", "\\midrule"]
        for trajectory in _trajectories(group):
            for model in STUDY1_CONDITIONS:
                if _one(group, trajectory=trajectory, condition=model, metric="nrmse") is None:
                    continue
                cells = [_tex_mean_sd(group, trajectory=trajectory, condition=model, metric=m) for m in METRICS_STUDY1]
                out.append(f"{_tex(trajectory)} & {model} & " + " & ".join(cells) + " \\\\")
        out += ["\\bottomrule", "\\end{tabular}", ""]
    for study, actuator, group in _groups(summary, 2):
        contrast_part = _select(contrasts, study, actuator)
        conditions = [c for c in STUDY2_CONDITIONS if c in set(group["condition"])]
        out += [f"% {study} ({actuator}), Section V-B", "\\begin{tabular}{ll" + "l" * len(conditions) + "}",
                "\\toprule", "Metric & Trajectory & " + " & ".join(_tex(c) for c in conditions) + " \\\\",
                "\\midrule"]
        for metric in METRICS_STUDY2:
            part = group.loc[group["metric"] == metric]
            for trajectory in _trajectories(part):
                cells = []
                for condition in conditions:
                    cell = _tex_mean_sd(part, trajectory=trajectory, condition=condition)
                    change = _change(contrast_part, metric, trajectory, condition) if condition != "none" else ""
                    if change and cell != "--":
                        cell += f" ({_tex(change)})"
                    cells.append(cell)
                out.append(f"{_tex(METRIC_LABELS[metric])} & {_tex(trajectory)} & " + " & ".join(cells) + " \\\\")
        out += ["\\bottomrule", "\\end{tabular}", ""]
    return "\n".join(out).rstrip() + "\n"


def _tex_mean_sd(summary: pd.DataFrame, **where: str) -> str:
    row = _one(summary, **where)
    if row is None:
        return "--"
    return f"${_fmt(row['mean'])} \\pm {_fmt(row['sd'])}$"


def _tex(text: str) -> str:
    for char, escaped in (("\\", "\\textbackslash{}"), ("_", "\\_"), ("%", "\\%"), ("&", "\\&"), ("#", "\\#"),
                          ("^", "\\^{}")):
        text = text.replace(char, escaped)
    return re.sub(r"\*+", lambda match: f"$^{{{match.group(0)}}}$", text)
