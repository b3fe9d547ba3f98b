"""Simulated power: the published effects re-estimated on bootstrap resamples of the participants.

``studyrunner simulate-study`` dry-runs N simulated participants and analyses them; this
module then asks how sure that study would be of each published number (Sections IV-B,
V-B, ``published_values.csv``). A cluster bootstrap: each resample draws N participants
with replacement from the simulated ones (a participant drawn twice counts as two
participants, with their own random intercept in the study-2 mixed models), recomputes the
condition summary, the study-2 mixed models and contrasts, and the replication table
(:func:`analysis.published.replication_table`), exactly as ``analyze`` does on the data.

For each published number the result gives the estimate on all participants, the 2.5 and
97.5 percentiles of the resampled estimates (a percentile 95 % interval) and, for the
numbers the paper tested, ``significant_fraction``: the fraction of resamples whose p value
(Benjamini-Hochberg adjusted for contrasts, as in the replication table) is below 0.05 with
the estimate on the published side of zero; a resample whose model could not be fitted
counts as one without the effect. That fraction is the simulated power of a study of N
participants like these to find the effect (at the effect these participants show: a
bootstrap of one sample, not of the population). A significant bound such as "< 1 deg"
increase has its value's side, as in the replication table. Where the paper gives no side (a
number reported as not significant) it is the fraction with p < 0.05 on either side: for a
published null, the chance of a significant result that contradicts it.
"""
from __future__ import annotations

__all__ = ["POWER_COLUMNS", "bootstrap_replication", "check_bootstrap", "replication_of"]

import math
import warnings
from collections.abc import Callable

import numpy as np
import pandas as pd

from .columns import METRICS_STUDY2, STUDY2_MODEL_COLUMNS
from .errors import AnalysisError
from .mixed import study2_tables
from .parallel import resolve_jobs, worker_pool
from .pipeline import per_group
from .published import load_published, replication_table
from .tables import condition_summary, study_rows

POWER_COLUMNS: tuple[str, ...] = (
    "study_id", "actuator", "metric", "trajectory", "condition", "reference", "quantity", "published",
    "published_p", "this_study", "this_p", "ci_low", "ci_high", "significant_fraction", "resamples",
    "n_participants", "source",
)
ALPHA = 0.05
_KEY = ["study_id", "actuator", "metric", "trajectory", "condition", "reference", "quantity"]


def _published_pairs() -> set[tuple[str, str]]:
    """The (metric, trajectory) pairs of study 2 that the paper reports a number for."""
    published = load_published()
    study2 = published.loc[published["study"] == 2]
    return set(zip(study2["metric"], study2["trajectory"], strict=True))


def _published_only(metrics: pd.DataFrame) -> pd.DataFrame:
    """Study-2 metrics blanked where the paper reports nothing: their mixed models are not fitted.

    Each (metric, trajectory) has its own model and its own Benjamini-Hochberg family, so the
    published pairs' estimates and p values are what they are on the whole table.
    """
    pairs = _published_pairs()
    out = metrics.copy()
    trajectory = out["trajectory"].astype(str)
    for metric in METRICS_STUDY2:
        keep = trajectory.map(lambda t, m=metric: (m, t) in pairs)
        out.loc[~keep, metric] = np.nan
    return out


def replication_of(metrics: pd.DataFrame) -> pd.DataFrame:
    """The replication table (published number beside this data's estimate) of a trial-metrics table."""
    summary = condition_summary(metrics)
    study2 = per_group(study_rows(_published_only(metrics), 2), study2_tables, STUDY2_MODEL_COLUMNS)
    models2 = study2[0] if study2 else pd.DataFrame(columns=["study", "actuator"])
    contrasts2 = study2[1] if study2 else pd.DataFrame(columns=["study", "actuator", "contrast"])
    return replication_table(summary, contrasts2, models2)


def _resample(metrics: pd.DataFrame, participants: np.ndarray, rng: np.random.Generator) -> pd.DataFrame:
    """One cluster-bootstrap sample: participants drawn with replacement, each draw a new participant."""
    drawn = rng.choice(participants, size=participants.size, replace=True)
    groups = dict(tuple(metrics.groupby("participant", sort=False)))
    parts = []
    for k, pid in enumerate(drawn):
        rows = groups[pid].copy()
        rows["participant"] = f"{pid}b{k}"
        parts.append(rows)
    return pd.concat(parts, ignore_index=True)


def _estimates(metrics: pd.DataFrame, key: pd.DataFrame, seed: int,
               indices: range) -> tuple[np.ndarray, np.ndarray]:
    """Estimates and p values of the published numbers (rows of ``key``) on resamples ``indices``.

    Resample ``b`` draws with ``default_rng([seed, b])``: the same participants whichever worker
    computes it, so the result does not depend on the number of workers.
    """
    participants = np.array(sorted(metrics["participant"].unique()))
    estimates = np.full((len(indices), len(key)), np.nan)
    p_values = np.full((len(indices), len(key)), np.nan)
    for i, b in enumerate(indices):
        table = replication_of(_resample(metrics, participants, np.random.default_rng([seed, b])))
        aligned = key.merge(table, on=_KEY, how="left")  # published order, whatever came back
        estimates[i] = aligned["this_study"].to_numpy(dtype=float)
        p_values[i] = aligned["this_p"].to_numpy(dtype=float)
    return estimates, p_values


def _published_sign(published: str, published_p: float = math.nan) -> float:
    """+1 or -1: the side of zero of a published finding (``-64``, ``~-70``, ``<1`` with p < 0.05).

    NaN when it has no side: a value reported as not significant (``n.s.``, ``-14 (n.s.)``, or a
    published p of 0.05 or more) or nothing. A bound on a significant effect has its value's side,
    as the replication table's ``agrees`` reads it (``published._agrees``): Section V-B-2's static
    "< 1 deg increase" in tracking error (p = 0.015) is an increase.
    """
    text = str(published).strip()
    if "n.s." in text or text.lower() in ("", "nan"):
        return math.nan  # "-14 (n.s.)": reported, and not significant: no side either
    if math.isfinite(published_p) and published_p >= ALPHA:
        return math.nan
    try:
        value = float(text.lstrip("<>~"))
    except ValueError:
        return math.nan
    return math.copysign(1.0, value) if value != 0 else math.nan


def _significant(estimates: np.ndarray, p: np.ndarray, sign: float) -> np.ndarray:
    """p < ALPHA, with a finite estimate on the ``sign`` side of zero where the paper gives a side."""
    hit = np.isfinite(p) & (p < ALPHA)
    if math.isfinite(sign):
        hit &= np.isfinite(estimates) & (np.sign(estimates) == sign)
    return hit


def check_bootstrap(resamples: int, seed: int) -> None:
    """Refuse settings :func:`bootstrap_replication` cannot take (before a long simulation, too)."""
    if isinstance(resamples, bool) or not isinstance(resamples, int) or resamples < 10:
        raise AnalysisError(f"resamples must be a whole number >= 10, got {resamples!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise AnalysisError(f"the bootstrap seed must be a whole number >= 0, got {seed!r}")


def bootstrap_replication(metrics: pd.DataFrame, *, resamples: int = 100, seed: int = 0,
                          progress: Callable[[str], None] | None = None, jobs: int | None = 1) -> pd.DataFrame:
    """Each published number with its estimate, percentile 95 % CI and simulated power (module docstring).

    ``metrics`` is ``analyze``'s trial-metrics table (``AnalysisResult.metrics``) of one
    simulated study. The result is a function of the data, ``resamples`` and ``seed`` alone;
    ``jobs`` worker processes share the resamples (None: one per core). ``progress`` gets a
    line per finished batch of resamples.
    """
    check_bootstrap(resamples, seed)
    if metrics["participant"].nunique() < 2:
        raise AnalysisError(f"a bootstrap over participants needs at least 2, got {metrics['participant'].nunique()}")
    full = replication_of(metrics)
    if full.empty:
        raise AnalysisError("no published number applies to these data (a shipped study protocol's study_id)")
    say = progress or (lambda message: None)
    key = full[_KEY]
    batch = max(1, min(10, resamples // 10))
    batches = [range(start, min(start + batch, resamples)) for start in range(0, resamples, batch)]
    parts: list[tuple[np.ndarray, np.ndarray]] = []
    with worker_pool(resolve_jobs(jobs)) as pool:
        futures = [pool.submit(_estimates, metrics, key, seed, indices) for indices in batches]
        for future, indices in zip(futures, batches, strict=True):
            parts.append(future.result())
            say(f"bootstrap {indices[-1] + 1}/{resamples}")
    estimates = np.vstack([e for e, _ in parts])
    p_values = np.vstack([p for _, p in parts])
    return _power_table(full, estimates, p_values)


def _power_table(full: pd.DataFrame, estimates: np.ndarray, p_values: np.ndarray) -> pd.DataFrame:
    """The interval over the resamples that gave an estimate; the fraction over all resamples.

    ``resamples``: how many gave a p value (a tested number) or an estimate (a mean). A resample
    whose model could not be fitted (no p) counts as one in which the number was not found, so
    the fraction is over every resample, as the command's footer says; ``resamples`` below their
    number shows how many failed. A trial slope whose term the likelihood-ratio test dropped has
    a p value (the test's, >= 0.05) and no estimate: the slope was not found. Its interval is
    given only when every resample kept the slope: over the ones that kept it, it would leave out
    the small slopes and pass for an interval it is not.
    """
    out = full.copy()
    with warnings.catch_warnings():  # a number no resample could estimate has no interval: NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        out["ci_low"] = np.nanpercentile(estimates, 2.5, axis=0)
        out["ci_high"] = np.nanpercentile(estimates, 97.5, axis=0)
    partial_slope = (full["quantity"] == "slope_per_trial").to_numpy() & ~np.isfinite(estimates).all(axis=0)
    out.loc[partial_slope, ["ci_low", "ci_high"]] = math.nan
    tested = (full["quantity"].isin(["percent_change", "difference", "slope_per_trial"])
              & (full["reference"] != "small_pouch")).to_numpy()
    counted = np.where(tested, np.isfinite(p_values), np.isfinite(estimates))
    out["resamples"] = counted.sum(axis=0)
    fractions = []
    for j, row in enumerate(full.itertuples(index=False)):
        if not tested[j] or not counted[:, j].any():
            fractions.append(math.nan)
            continue
        sign = _published_sign(row.published, float(row.published_p))
        with np.errstate(invalid="ignore"):
            hits = _significant(estimates[:, j], p_values[:, j], sign)  # no p: not significant
        fractions.append(float(hits.mean()))
    out["significant_fraction"] = fractions
    return out[list(POWER_COLUMNS)]
