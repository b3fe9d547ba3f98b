"""The paper's published results and the replication table (Sections IV-B and V-B).

``published_values.csv`` (shipped beside this module) holds every number the
results paragraphs report, one per row, with the section it comes from:

- ``study``: 1 (Section IV, model evaluation) or 2 (Section V, assistance);
- ``actuator``, ``metric``, ``trajectory`` (this analysis's names), ``condition``
  (a model or control condition; ``;``-separated models mean "the average of
  these models"), ``reference`` (what a change is relative to: ``none``,
  ``static`` or ``small_pouch``);
- ``quantity``: ``mean`` (a metric's value), ``percent_change`` (vs the
  reference), ``difference`` (vs the reference, in the metric's unit) or
  ``slope_per_trial`` (the trial-number effect of the mixed model);
- ``relation``: ``eq``, ``approx`` ("approximately"), ``lt``/``gt`` (the paper
  gives a bound), ``ns`` (reported as not significant; ``value`` may be empty);
- ``value``, ``p_value`` (as printed; empty when not given), ``source``.

:func:`replication_table` puts this study's estimate of each published number
beside it, for data from the shipped protocols (:data:`SHIPPED_STUDIES`).
"""
from __future__ import annotations

__all__ = ["PUBLISHED_COLUMNS", "REPLICATION_COLUMNS", "SHIPPED_STUDIES", "CHANGE_TOLERANCE_POINTS",
           "MEAN_TOLERANCE_FRACTION", "load_published", "replication_table", "reproduced"]

import io
import math
from importlib import resources

import numpy as np
import pandas as pd

from .columns import contrast_label
from .errors import AnalysisError

PUBLISHED_COLUMNS: tuple[str, ...] = (
    "study", "actuator", "metric", "trajectory", "condition", "reference", "quantity", "relation", "value",
    "p_value", "source",
)
REPLICATION_COLUMNS: tuple[str, ...] = (
    "study", "study_id", "actuator", "metric", "trajectory", "condition", "reference", "quantity",
    "published", "published_p", "this_study", "this_p", "n_participants", "agrees", "reproduced", "source",
)
"""``published``: the paper's value with its relation (``-64``, ``<0.07``, ``~-70``, ``n.s.``);
``this_study``/``this_p``: our estimate and its p (p_bh for contrasts, the slope's own p for slopes, Satterthwaite t unless --inference wald; when
the trial term was dropped the slope is empty and ``this_p`` is the likelihood-ratio p that dropped it);
``agrees``: for changes, slopes and differences, ``yes`` when direction and
significance (p < 0.05) match the paper, ``no`` otherwise, empty when either
side is missing; for means, empty. ``reproduced``: this study's verdict on the finding (see
:func:`reproduced`): ``yes``, ``no``, or empty when this study has no estimate of it."""

CHANGE_TOLERANCE_POINTS = 15.0
"""A percent change is reproduced within this many percentage points of the published one (issue 13's
criterion for the simulated participant)."""
MEAN_TOLERANCE_FRACTION = 0.2
"""A published mean (relation ``eq``/``approx``) is reproduced within this fraction of its value."""
SHIPPED_STUDIES: dict[str, int] = {"study1_model_comparison": 1, "study2_assistance": 2}
"""study_id of the shipped protocols -> which of the paper's studies they replicate."""

_QUANTITIES = {"mean", "percent_change", "difference", "slope_per_trial"}
_RELATIONS = {"eq": "", "approx": "~", "lt": "<", "gt": ">", "ns": ""}


def load_published() -> pd.DataFrame:
    """The published values, checked (columns, quantities, relations, a source on every row)."""
    text = resources.files("analysis").joinpath("published_values.csv").read_text(encoding="utf-8")
    frame = pd.read_csv(io.StringIO(text), dtype={"condition": str, "reference": str}, keep_default_na=False,
                        na_values={"value": [""], "p_value": [""]})
    if tuple(frame.columns) != PUBLISHED_COLUMNS:
        raise AnalysisError(f"published_values.csv has columns {list(frame.columns)}, expected {list(PUBLISHED_COLUMNS)}")
    bad = frame.loc[~frame["quantity"].isin(_QUANTITIES) | ~frame["relation"].isin(_RELATIONS)
                    | (frame["source"].str.strip() == "")]
    if not bad.empty:
        raise AnalysisError(f"published_values.csv rows {list(bad.index + 2)} have an unknown quantity/relation "
                            "or no source")
    return frame


def _published_text(row: pd.Series) -> str:
    if row["relation"] == "ns" and not math.isfinite(row["value"]):
        return "n.s."
    text = f"{_RELATIONS[row['relation']]}{row['value']:g}"
    return text + (" (n.s.)" if row["relation"] == "ns" else "")


def _pick(frame: pd.DataFrame | None, **where) -> pd.DataFrame:
    if frame is None or frame.empty:
        return pd.DataFrame()
    mask = np.ones(len(frame), dtype=bool)
    for column, value in where.items():
        mask &= (frame[column] == value).to_numpy()
    return frame.loc[mask]


def _mean_of(summary: pd.DataFrame, study_id: str, actuator: str, metric: str, trajectory: str,
             models: list[str]) -> tuple[float, int]:
    means, ns = [], []
    for model in models:
        sel = _pick(summary, study=study_id, actuator=actuator, metric=metric, trajectory=trajectory, condition=model)
        if sel.empty:
            return math.nan, 0
        means.append(float(sel.iloc[0]["mean"]))
        ns.append(int(sel.iloc[0]["n_participants"]))
    return float(np.mean(means)), min(ns)


def _agrees(published_value: float, published_significant: bool, value: float, p: float) -> str:
    if not math.isfinite(p):
        return ""
    significant = p < 0.05
    if significant != published_significant:
        return "no"
    if significant and math.isfinite(published_value) and math.isfinite(value) \
            and np.sign(published_value) != np.sign(value):
        return "no"
    return "yes"


def reproduced(quantity: str, relation: str, published_value: float, agrees: str, value: float) -> str:
    """Whether this study reproduces one published finding: ``yes``, ``no`` or ``""`` (no estimate).

    - a percent change vs a condition: direction and significance agree (``agrees``) and the value
      is within :data:`CHANGE_TOLERANCE_POINTS` percentage points (the paper's own number when it
      gives one; reported-as-n.s. findings without a number need only ``agrees``);
    - a percent change vs the small pouch (no test in the paper): within the same points;
    - a slope or a difference: ``agrees``;
    - a mean: on the right side of a published bound (``lt``/``gt``), else within
      :data:`MEAN_TOLERANCE_FRACTION` of the published value.
    """
    if not math.isfinite(value) and not (quantity in ("percent_change", "slope_per_trial", "difference") and agrees):
        return ""
    if quantity == "mean":
        if relation == "lt":
            return "yes" if value < published_value else "no"
        if relation == "gt":
            return "yes" if value > published_value else "no"
        return "yes" if abs(value - published_value) <= MEAN_TOLERANCE_FRACTION * abs(published_value) else "no"
    close = not math.isfinite(published_value) or (
        math.isfinite(value) and abs(value - published_value) <= CHANGE_TOLERANCE_POINTS)
    if quantity == "percent_change" and not agrees:  # vs the small pouch: no significance to compare
        return "yes" if close else "no"
    if quantity == "percent_change":
        return "yes" if agrees == "yes" and close else "no"
    return agrees


def replication_table(summary: pd.DataFrame, contrasts: pd.DataFrame, models: pd.DataFrame) -> pd.DataFrame:
    """Each published number beside this study's estimate, for the shipped study ids present.

    ``summary`` is :func:`analysis.tables.condition_summary`; ``contrasts`` and
    ``models`` are the study 2 tables with ``study`` and ``actuator`` columns.
    """
    published = load_published()
    present = set(summary["study"]) if not summary.empty else set()
    rows = []
    for study_id, number in SHIPPED_STUDIES.items():
        if study_id not in present:
            continue
        for _, pub in published.loc[published["study"] == number].iterrows():
            value, p, n = math.nan, math.nan, 0
            where = {"study": study_id, "actuator": pub["actuator"], "metric": pub["metric"],
                     "trajectory": pub["trajectory"]}
            conditions = [c for c in pub["condition"].split(";") if c]
            if pub["quantity"] == "mean":
                value, n = _mean_of(summary, study_id, pub["actuator"], pub["metric"], pub["trajectory"], conditions)
            elif pub["quantity"] == "percent_change" and pub["reference"] == "small_pouch":
                large, n = _mean_of(summary, study_id, pub["actuator"], pub["metric"], pub["trajectory"], conditions)
                small, _ = _mean_of(summary, study_id, "small_pouch", pub["metric"], pub["trajectory"], conditions)
                value = 100.0 * (large - small) / small if small else math.nan
            elif pub["quantity"] in ("percent_change", "difference"):
                sel = _pick(contrasts, **where, contrast=contrast_label(pub["condition"], pub["reference"]))
                if not sel.empty:
                    column = "percent_change_vs_none" if pub["quantity"] == "percent_change" else "estimate"
                    value, p = float(sel.iloc[0][column]), float(sel.iloc[0]["p_bh"])
                    n = _n_participants(models, where)
            elif pub["quantity"] == "slope_per_trial":
                sel = _pick(models, **where)
                if not sel.empty:
                    formula = sel.iloc[0]["final_formula"]
                    kept = isinstance(formula, str) and "trial" in formula
                    value = float(sel.iloc[0]["trial_slope"]) if kept else math.nan
                    p = float(sel.iloc[0]["trial_slope_p"]) if kept else float(sel.iloc[0]["lrt_trial_p"])
                    n = int(sel.iloc[0]["n_participants"])
            published_significant = pub["relation"] != "ns" and (
                not math.isfinite(pub["p_value"]) or pub["p_value"] < 0.05)
            agrees = "" if pub["quantity"] == "mean" or pub["reference"] == "small_pouch" else _agrees(
                pub["value"], published_significant, value, p)
            rows.append({"study": number, "study_id": study_id, "actuator": pub["actuator"], "metric": pub["metric"],
                         "trajectory": pub["trajectory"], "condition": pub["condition"],
                         "reference": pub["reference"], "quantity": pub["quantity"],
                         "published": _published_text(pub), "published_p": pub["p_value"], "this_study": value,
                         "this_p": p, "n_participants": n, "agrees": agrees,
                         "reproduced": reproduced(pub["quantity"], pub["relation"], pub["value"], agrees, value),
                         "source": pub["source"]})
    return pd.DataFrame(rows, columns=list(REPLICATION_COLUMNS))


def _n_participants(models: pd.DataFrame, where: dict) -> int:
    sel = _pick(models, **where)
    if sel.empty or not math.isfinite(float(sel.iloc[0]["n_participants"])):
        return 0
    return int(sel.iloc[0]["n_participants"])
