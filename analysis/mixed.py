"""Study 2 linear mixed models, backward selection and contrasts (Section V-A).

"We used a linear mixed effect model [...] fixed effects as the control
condition [...] and the trial number to account for any potential learning
effects [...]. We set the random effect as the user [...]. We first fit a
linear mixed-effects model that included the interaction effect between the
controller condition and the trial number [...]. If the interaction was not
statistically significant, we removed it from the model. [...] If trial number
was not significant [...], it was also removed [...]. We used a significance
threshold of 0.05 and corrected the P-values for multiple comparison between
the control conditions for each reference trajectory using the false
discovery rate and Benjamini-Hochberg procedure." (Section V-A)

Model: ``metric ~ condition * trial + (1 | participant)`` fitted with
``statsmodels.formula.api.mixedlm`` (groups = participant, condition coded
``C(condition, Treatment(reference="none"))``, trial numeric).

The selection compares nested fixed-effect structures, so each
likelihood-ratio test uses maximum-likelihood fits (REML likelihoods of
models with different fixed effects are not comparable; statsmodels issue
#4655, and lme4's ``anova()`` refits by ML for the same reason). The selected
model is then refitted by REML for estimates, standard errors and contrasts.
How one model is fitted (and why statsmodels is started from a profiled
optimum) is in :mod:`analysis.lmm_fit`.

Contrasts are differences of model-predicted means at the mean trial number
of the data (the same value for every contrast; with the interaction kept the
condition difference depends on the trial). Their estimates and standard
errors come from statsmodels' t test on the REML fit, given lme4's
covariance ``(X' V^-1 X)^-1`` of the fixed effects (why not statsmodels'
``cov_params()``: :mod:`analysis.lmm_fit`); by
default they are t tests with Satterthwaite degrees of freedom, as R's
lmerTest reports them (``inference="satterthwaite"``, see
:mod:`analysis.satterthwaite`), or Wald z tests (``inference="wald"``), each
with a 95 % confidence interval (:meth:`analysis.lmm_fit.LMMFit.test`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps

from .columns import (
    FIXED_EFFECT_COLUMNS,
    METRICS_STUDY2,
    REFERENCE_CONDITION,
    STUDY2_CONDITIONS,
    STUDY2_CONTRAST_COLUMNS,
    STUDY2_CONTRASTS,
    STUDY2_MODEL_COLUMNS,
    contrast_label,
    trajectory_sort_key,
)
from .errors import AnalysisError
from .lmm_fit import (
    LMMFit,
    check_inference,
    design_row,
    fit_prepared,
    fixed_effects,
    prepare_lmm_data,
)
from .stats import bh_correct

__all__ = ["LMMSelection", "fit_selected_lmm", "study2_tables"]

_SMALLER = {"interaction": "additive", "additive": "condition"}
_LLF_TOLERANCE = 1e-6
"""Relative tolerance below which a negative LRT statistic counts as rounding."""


@dataclass
class LMMSelection:
    """Outcome of :func:`fit_selected_lmm`: the selected model and how it was chosen.

    ``final_formula`` is in lme4 notation ("" when no model could be fitted);
    ``steps`` holds one dict per likelihood-ratio step (keys ``step``
    ("interaction" or "trial"), ``full``, ``reduced``, ``llf_full``,
    ``llf_reduced``, ``statistic``, ``df``, ``p``, ``decision`` ("kept",
    "dropped" or "not tested"), ``reason``); ``result`` is the REML
    ``MixedLMResults`` of the final model; ``converged`` is True when every
    fit used converged; ``singular`` refers to the final fit; ``warnings``
    and ``reasons`` are readable sentences; ``trial_ref`` is the mean trial
    number at which contrasts are evaluated; ``inference`` ("satterthwaite"
    or "wald") is how the fixed effects, contrasts and trial slope are
    tested; ``final_fit`` is the :class:`~analysis.lmm_fit.LMMFit` behind
    ``result``.
    """

    metric: str
    reference: str
    alpha: float
    levels: list[str]
    levels_with_data: list[str]
    n_participants: int
    n_obs: int
    trial_ref: float
    final_formula: str = ""
    final_kind: str | None = None
    steps: list[dict[str, Any]] = field(default_factory=list)
    converged: bool = False
    singular: bool = False
    warnings: list[str] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)
    inference: str = "satterthwaite"
    final_fit: LMMFit | None = None

    @property
    def result(self) -> Any:
        """statsmodels ``MixedLMResults`` of the final REML model (None when not fitted)."""
        return None if self.final_fit is None else self.final_fit.result

    @property
    def fitted(self) -> bool:
        """True when a final REML model exists."""
        return self.result is not None

    def _design_row(self, level: str, trial: float) -> np.ndarray:
        """Fixed-effect design row of ``level`` at trial number ``trial``."""
        names, _ = fixed_effects(self.result)
        return design_row(names, level, trial)

    def fixed_effects(self) -> pd.DataFrame:
        """Coefficients of the final REML model, tested by ``inference`` (see :meth:`LMMFit.fixed_effects`)."""
        if not self.fitted:
            return pd.DataFrame(columns=list(FIXED_EFFECT_COLUMNS))
        return self.final_fit.fixed_effects(self.inference)

    @property
    def none_mean_pred(self) -> float:
        """Model-predicted mean of the reference condition at ``trial_ref`` (NaN if not fitted)."""
        if not self.fitted:
            return np.nan
        _, beta = fixed_effects(self.result)
        return float(self._design_row(self.reference, self.trial_ref) @ beta)

    def contrasts(self, pairs: Sequence[tuple[str, str]] | None = None) -> pd.DataFrame:
        """Pairwise condition contrasts of the final REML model (Section V-B).

        For each ``(a, b)`` (default: :data:`analysis.columns.STUDY2_CONTRASTS`
        whose two levels occur in the data) the estimate is
        ``L beta`` with ``L = x(a, t) - x(b, t)``, ``x`` the fixed-effect
        design row and ``t = trial_ref``; estimate and ``se = sqrt(L C L')``
        (``C = (X' V^-1 X)^-1`` the REML covariance of the fixed effects, as
        lme4) come from statsmodels' t test. With ``inference="satterthwaite"``
        ``statistic`` is t, ``df`` Satterthwaite's and ``p_unc = 2 P(T_df >
        |t|)``; with ``"wald"`` it is z, ``df`` infinite and ``p_unc = 2 (1 -
        Phi(|z|))``; ``ci_low``/``ci_high`` are the 95 % interval
        ``estimate -/+ q_0.975 se`` (:meth:`LMMFit.test`). ``percent_change_vs_none``
        is ``100 * estimate / none_mean_pred``; for a contrast between two
        assisted conditions that is the difference of their percent changes.
        Rows that cannot be estimated (no fit, a level without data) have NaN
        and say why in ``note``.
        """
        if pairs is None:
            pairs = [(a, b) for a, b in STUDY2_CONTRASTS if a in self.levels and b in self.levels]
        columns = [
            c
            for c in STUDY2_CONTRAST_COLUMNS
            if c not in ("metric", "trajectory", "p_bh", "bh_family", "significant")
        ]
        rows = []
        reference_mean = self.none_mean_pred
        for a, b in pairs:
            row: dict[str, Any] = dict.fromkeys(columns, np.nan)
            row["contrast"] = contrast_label(a, b)
            row["note"] = ""
            row["inference"] = self.inference
            absent = [lv for lv in (a, b) if lv not in self.levels_with_data]
            if not self.fitted:
                row["note"] = "; ".join(self.reasons) or "no model"
            elif absent:
                row["note"] = "; ".join(
                    f"condition level '{lv}' has no {self.metric} data" for lv in absent
                )
            else:
                contrast = self._design_row(a, self.trial_ref) - self._design_row(b, self.trial_ref)
                row.update(self.final_fit.test(contrast, self.inference))
                row["none_mean_pred"] = reference_mean
                if reference_mean != 0.0:
                    row["percent_change_vs_none"] = 100.0 * row["estimate"] / reference_mean
            rows.append(row)
        return pd.DataFrame(rows, columns=columns)

    @property
    def trial_slope(self) -> dict[str, Any] | None:
        """Test of the REML trial coefficient (:meth:`LMMFit.test`), None when trial was dropped.

        Keys estimate, se, df, statistic, p (= ``p_unc``), ci_low, ci_high,
        inference. With the interaction kept this is the slope in the
        reference condition.
        """
        if not self.fitted or self.final_kind == "condition":
            return None
        names, _ = fixed_effects(self.result)
        weights = np.zeros(len(names))
        weights[names.index("trial")] = 1.0
        test = self.final_fit.test(weights, self.inference)
        test["p"] = test.pop("p_unc")
        return test


def _lrt_step(step: str, full: LMMFit, reduced: LMMFit, alpha: float, what: str) -> dict[str, Any]:
    record: dict[str, Any] = {
        "step": step,
        "full": full.formula,
        "reduced": reduced.formula,
        "llf_full": full.llf,
        "llf_reduced": reduced.llf,
        "statistic": np.nan,
        "df": full.k_fe - reduced.k_fe,
        "p": np.nan,
    }
    failed = full.error or reduced.error
    if failed:
        record.update(decision="not tested", reason=f"{what} not tested: {failed}; dropped")
        return record
    if record["df"] <= 0:  # every column of the term is aliased with others (one trial number)
        record.update(decision="not tested",
                      reason=f"{what} not tested: the design is rank-deficient and none of its columns is "
                             f"estimable ({', '.join(full.dropped)} aliased); dropped")
        return record
    raw = 2.0 * (full.llf - reduced.llf)
    statistic = max(raw, 0.0)
    p = float(sps.chi2.sf(statistic, record["df"]))
    record.update(statistic=statistic, p=p)
    test = f"ML LRT chi2={statistic:.3g}, df={record['df']}, p={p:.2g}"
    if raw < -_LLF_TOLERANCE * max(1.0, abs(full.llf)):
        test += f"; the larger model's likelihood was lower (2 dl = {raw:.3g}), set to 0"
    if p < alpha:
        record.update(decision="kept", reason=f"{what} significant ({test} < {alpha:g}): kept")
    else:
        record.update(
            decision="dropped", reason=f"{what} not significant ({test} >= {alpha:g}): dropped"
        )
    return record


def fit_selected_lmm(
    data: pd.DataFrame,
    metric: str,
    *,
    reference: str = REFERENCE_CONDITION,
    alpha: float = 0.05,
    inference: str = "satterthwaite",
) -> LMMSelection:
    """Backward selection of the study 2 mixed model, then a REML refit (Section V-A).

    1. ML fits of ``metric ~ condition * trial`` and ``metric ~ condition +
       trial`` (random intercept per participant); likelihood-ratio test
       ``2 (l_full - l_reduced)`` against chi-square with the difference in
       fixed effects as df. ``p < alpha`` keeps the interaction (and so
       trial) and ends the selection.
    2. Otherwise the same test of ``condition + trial`` against ``condition``;
       ``p >= alpha`` drops trial.
    3. The selected model is refitted by REML (``.result``); its
       coefficients, contrasts and trial slope are tested by ``inference``
       ("satterthwaite": t with Satterthwaite df, the default; "wald": z),
       an unknown value raises :class:`~analysis.errors.AnalysisError`.

    ``data`` holds one trajectory's rows (columns participant, condition,
    trial, ``metric``); NaN metric rows are dropped. Degenerate data is
    reported in ``reasons``/``warnings`` and never raises: fewer than 3
    participants, the reference level without data, or a single level give
    no model; a condition level without data is left out of the model (its
    contrasts are NaN); aliased design columns are dropped as lme4 does (the likelihood-ratio df
    is the rank difference), and a term none of whose columns is estimable is not tested.
    """
    if not 0.0 < alpha < 1.0:
        raise AnalysisError(f"alpha must be in (0, 1), got {alpha}")
    check_inference(inference)
    prepared = prepare_lmm_data(data, metric, reference)
    frame = prepared.frame
    selection = LMMSelection(
        metric=metric,
        reference=reference,
        alpha=alpha,
        levels=prepared.levels,
        levels_with_data=prepared.levels_with_data,
        n_participants=int(frame["participant"].nunique()),
        n_obs=int(len(frame)),
        trial_ref=float(frame["trial"].mean()) if len(frame) else np.nan,
        warnings=list(prepared.problems),
        reasons=list(prepared.problems),
        inference=inference,
    )
    if prepared.fatal:
        selection.reasons.append(f"no model: {prepared.fatal}")
        return selection

    kind, used = _backward_select(selection, frame, metric, reference, alpha)
    final = fit_prepared(frame, metric, kind, True, reference)
    used.append(final)
    for fit in used:
        selection.warnings.extend(fit.warnings)
    selection.converged = all(f.converged for f in used if f.error is None)
    if final.error:
        selection.reasons.append(f"no model: {final.error}")
        selection.converged = False
        return selection
    selection.final_kind = kind
    selection.final_formula = final.formula
    selection.final_fit = final
    selection.singular = final.singular
    selection.reasons.append(f"final model {final.formula} refitted by REML")
    return selection


def _backward_select(selection: LMMSelection, frame: pd.DataFrame, metric: str, reference: str,
                     alpha: float) -> tuple[str, list[LMMFit]]:
    """Steps 1-2 of :func:`fit_selected_lmm`: the LRTs by ML; returns the selected kind and the ML fits made."""
    used: list[LMMFit] = []
    ml: dict[str, LMMFit] = {}

    def ml_fit(kind: str) -> LMMFit:
        if kind not in ml:
            ml[kind] = fit_prepared(frame, metric, kind, False, reference)
            used.append(ml[kind])
        return ml[kind]

    kind = "interaction"
    for step, what in (("interaction", "interaction condition:trial"), ("trial", "trial")):
        full, reduced = ml_fit(kind), ml_fit(_SMALLER[kind])
        record = _lrt_step(step, full, reduced, alpha, what)
        selection.steps.append(record)
        selection.reasons.append(record["reason"])
        if record["decision"] == "kept":
            break
        kind = _SMALLER[kind]
    if kind == "interaction":
        selection.reasons.append("trial kept: it is part of the significant interaction")
    return kind, used


def _model_row(selection: LMMSelection, trajectory: str) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(STUDY2_MODEL_COLUMNS, np.nan)
    row.update(
        metric=selection.metric, trajectory=trajectory, final_formula=selection.final_formula
    )
    for record in selection.steps:
        prefix = f"lrt_{record['step']}"
        if record["decision"] != "not tested":
            row[f"{prefix}_stat"] = record["statistic"]
            row[f"{prefix}_df"] = record["df"]
            row[f"{prefix}_p"] = record["p"]
    slope = selection.trial_slope
    if slope is not None:
        row.update(
            trial_slope=slope["estimate"], trial_slope_se=slope["se"], trial_slope_df=slope["df"],
            trial_slope_p=slope["p"], trial_slope_ci_low=slope["ci_low"],
            trial_slope_ci_high=slope["ci_high"],
        )
    if selection.fitted:
        row["var_participant"] = selection.final_fit.participant_variance
        row["var_residual"] = float(selection.result.scale)
    row.update(
        inference=selection.inference,
        n_participants=selection.n_participants,
        n_obs=selection.n_obs,
        converged=selection.converged,
        singular=selection.singular,
        warnings="; ".join(selection.warnings),
        reason="; ".join(selection.reasons),
    )
    return row


def bh_family(metric: str, trajectory: str, p_unc: pd.Series) -> str:
    """The Benjamini-Hochberg family of a contrast, as the tables state it (Section V-A: "corrected
    the P-values for multiple comparison between the control conditions for each reference
    trajectory"): every contrast of one metric at one trajectory that has a p-value."""
    m = int(np.isfinite(pd.to_numeric(p_unc, errors="coerce").to_numpy(dtype=float)).sum())
    return f"{metric} at {trajectory}: {m} contrast{'s' if m != 1 else ''}"


def study2_tables(
    metrics: pd.DataFrame, *, alpha: float = 0.05, inference: str = "satterthwaite"
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Mixed-model tables of study 2 (Sections V-A, V-B).

    Rows whose ``condition`` is one of none/static/dynamic/dynamic_nolpv are
    used. Every (metric, trajectory) pair with at least one value gets
    :func:`fit_selected_lmm` on that trajectory's rows; metrics all NaN at a
    trajectory (``finish_time_s`` outside reaching) are skipped.
    ``inference`` chooses how estimates and contrasts are tested:
    "satterthwaite" (default; t with Satterthwaite df as R lmerTest) or
    "wald" (z); anything else raises :class:`~analysis.errors.AnalysisError`.
    Every estimate and contrast has a 95 % confidence interval.

    Returns
    -------
    (models, contrasts) : tuple of pandas.DataFrame
        ``models`` has columns :data:`analysis.columns.STUDY2_MODEL_COLUMNS`,
        one row per (metric, trajectory); LRT columns are NaN for steps not
        reached, trial_slope columns NaN when trial was dropped; ``inference``
        names the method.
        ``contrasts`` has :data:`analysis.columns.STUDY2_CONTRAST_COLUMNS`,
        one row per contrast whose levels occur at that trajectory
        ("dynamic_nolpv - none" only where that level exists); ``p_bh`` is
        Benjamini-Hochberg over that metric's contrasts at that trajectory,
        ``significant`` is ``p_bh < alpha``. Rows are ordered by metric
        (:data:`analysis.columns.METRICS_STUDY2` order), trajectory, and
        contrast. Degenerate cases are reported in ``reason``/``note``.
    """
    check_inference(inference)
    missing = [
        c
        for c in ("participant", "trajectory", "condition", "trial", *METRICS_STUDY2)
        if c not in metrics.columns
    ]
    if missing:
        raise AnalysisError(f"metrics table lacks column(s) {missing} needed for study 2")
    study2 = metrics.loc[metrics["condition"].isin(STUDY2_CONDITIONS)]
    trajectories = sorted(study2["trajectory"].astype(str).unique(), key=trajectory_sort_key)
    model_rows: list[dict[str, Any]] = []
    contrast_frames: list[pd.DataFrame] = []
    for metric in METRICS_STUDY2:
        for trajectory in trajectories:
            at = study2.loc[study2["trajectory"].astype(str) == trajectory]
            if not pd.to_numeric(at[metric], errors="coerce").notna().any():
                continue
            selection = fit_selected_lmm(at, metric, alpha=alpha, inference=inference)
            model_rows.append(_model_row(selection, trajectory))
            contrasts = selection.contrasts()
            contrasts.insert(0, "trajectory", trajectory)
            contrasts.insert(0, "metric", metric)
            contrasts["p_bh"] = bh_correct(contrasts["p_unc"].to_numpy(dtype=float))
            contrasts["significant"] = contrasts["p_bh"].to_numpy(dtype=float) < alpha
            contrasts["bh_family"] = bh_family(metric, trajectory, contrasts["p_unc"])
            contrast_frames.append(contrasts)
    models = pd.DataFrame(model_rows, columns=list(STUDY2_MODEL_COLUMNS))
    if contrast_frames:
        contrasts_table = pd.concat(contrast_frames, ignore_index=True)[
            list(STUDY2_CONTRAST_COLUMNS)
        ]
    else:
        contrasts_table = pd.DataFrame(columns=list(STUDY2_CONTRAST_COLUMNS))
    return models, contrasts_table
