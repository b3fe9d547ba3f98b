"""Column names of every analysis table, in one place (Sections IV-A and V-A).

Every table the analysis writes takes its column names from the tuples here,
and :data:`COLUMN_MEANING` documents each name once, so a name never drifts
between tables (``p_unc`` is always the uncorrected p-value, ``p_bh`` always
the Benjamini-Hochberg adjusted one).

Tables:

- the per-trial metrics table (:data:`TRIAL_METRICS_COLUMNS`): one row per
  trial, identification columns :data:`ID_COLUMNS` then the metrics;
- :func:`analysis.stats.shapiro_wilk` (:data:`SHAPIRO_COLUMNS`) and
  :func:`analysis.stats.paired_test` (:data:`PAIRED_TEST_COLUMNS`);
- :func:`analysis.stats.study1_paired_tests` (:data:`STUDY1_COLUMNS`);
- :func:`analysis.mixed.study2_tables` (:data:`STUDY2_MODEL_COLUMNS` and
  :data:`STUDY2_CONTRAST_COLUMNS`).
"""

from __future__ import annotations

import re

from data_schema.channels import CONDITIONS, MODEL_NAMES, MUSCLES

__all__ = [
    "ID_COLUMNS",
    "METRICS_STUDY1",
    "METRICS_STUDY2",
    "METRICS_STUDY2_DESCRIPTIVE",
    "METRIC_COLUMNS",
    "TRIAL_METRICS_COLUMNS",
    "STUDY1_CONDITIONS",
    "STUDY1_PAIRS",
    "STUDY2_CONDITIONS",
    "REFERENCE_CONDITION",
    "STUDY2_CONTRASTS",
    "REACHING_TRAJECTORY",
    "SHAPIRO_COLUMNS",
    "PAIRED_TEST_COLUMNS",
    "STUDY1_COLUMNS",
    "STUDY2_MODEL_COLUMNS",
    "STUDY2_CONTRAST_COLUMNS",
    "FIXED_EFFECT_COLUMNS",
    "COLUMN_MEANING",
    "TEST_NAMES",
    "contrast_label",
    "pair_label",
    "trajectory_sort_key",
]

ID_COLUMNS: tuple[str, ...] = (
    "study",
    "participant",
    "session",
    "block",
    "trajectory",
    "condition",
    "trial",
    "simulated",
)
"""Identification columns of the per-trial metrics table, in this order."""

METRICS_STUDY1: tuple[str, ...] = ("nrmse", "lag_norm")
"""Study 1 metrics (Section IV-A): normalised RMSE and normalised lag."""

METRICS_STUDY2: tuple[str, ...] = (
    "torque_mean_abs_nm",
    *(f"emg_{muscle}" for muscle in MUSCLES),
    "tracking_rmse_deg",
    "accel_mean_abs_deg_s2",
    "finish_time_s",
)
"""Study 2 metrics (Section V-A/V-B), in the order the tables list them."""

METRICS_STUDY2_DESCRIPTIVE: tuple[str, ...] = ("reach_speed_deg_s",)
"""Study 2 metrics summarised (condition summary, per-participant normalisation) but not modelled:
the self-selected movement speed of the target-reaching task (Section V-A: "at a speed they were
comfortable with")."""

METRIC_COLUMNS: tuple[str, ...] = METRICS_STUDY1 + METRICS_STUDY2 + METRICS_STUDY2_DESCRIPTIVE
"""Every metric column of the per-trial metrics table (NaN where one does not apply)."""

TRIAL_METRICS_COLUMNS: tuple[str, ...] = ID_COLUMNS + METRIC_COLUMNS
"""All columns of the per-trial metrics table, in order."""

STUDY1_CONDITIONS: tuple[str, ...] = MODEL_NAMES
"""Values of ``condition`` in study 1 rows: the six models S1-S3, D1-D3."""

STUDY1_PAIRS: tuple[tuple[str, str], ...] = (("S1", "D1"), ("S2", "D2"), ("S3", "D3"))
"""Static/dynamic model pairs compared in study 1 (Section IV-A)."""

STUDY2_CONDITIONS: tuple[str, ...] = CONDITIONS
"""Values of ``condition`` in study 2 rows (Section V-A)."""

REFERENCE_CONDITION = "none"
"""Treatment-coding reference of the study 2 mixed models: no assistance."""

STUDY2_CONTRASTS: tuple[tuple[str, str], ...] = (
    ("static", "none"),
    ("dynamic", "none"),
    ("dynamic", "static"),
    ("dynamic_nolpv", "none"),
    ("dynamic", "dynamic_nolpv"),
)
"""Pairwise condition contrasts of study 2 (Section V-B), ``(a, b)`` meaning a - b: each assisted
condition against no control, and between controllers (static vs dynamic at every speed, dynamic
vs dynamic without the LPV filter where that condition ran, 8 deg/s; Fig. 6b's black marks)."""

REACHING_TRAJECTORY = "reaching"
"""``trajectory`` of the target-reaching trials (Section V-A)."""

TEST_NAMES: tuple[str, ...] = ("paired_t", "wilcoxon", "none")
"""Values of the ``test`` column: which paired test ran ("none": input degenerate)."""

SHAPIRO_COLUMNS: tuple[str, ...] = ("n", "W", "p_unc")
"""Columns of :func:`analysis.stats.shapiro_wilk`."""

_TEST_OUTCOME_COLUMNS: tuple[str, ...] = (
    "W", "p_shapiro", "test", "reason", "statistic", "p_unc", "cohens_dz", "dz_ci_low", "dz_ci_high"
)
"""What a paired test found (Shapiro-Wilk, the test chosen and why, its statistic and p, the
effect size d_z with its 95 % CI)."""

PAIRED_TEST_COLUMNS: tuple[str, ...] = ("n", "n_dropped", "mean_x", "mean_y", *_TEST_OUTCOME_COLUMNS)
"""Columns of :func:`analysis.stats.paired_test`."""

STUDY1_COLUMNS: tuple[str, ...] = (
    "trajectory",
    "metric",
    "pair",
    "static_model",
    "dynamic_model",
    "n",
    "n_dropped",
    "mean_static",
    "mean_dynamic",
    *_TEST_OUTCOME_COLUMNS,
    "p_bh",
    "bh_family",
    "significant",
)
"""Columns of :func:`analysis.stats.study1_paired_tests`."""

STUDY2_MODEL_COLUMNS: tuple[str, ...] = (
    "metric",
    "trajectory",
    "final_formula",
    "lrt_interaction_stat",
    "lrt_interaction_df",
    "lrt_interaction_p",
    "lrt_trial_stat",
    "lrt_trial_df",
    "lrt_trial_p",
    "trial_slope",
    "trial_slope_se",
    "trial_slope_df",
    "trial_slope_p",
    "trial_slope_ci_low",
    "trial_slope_ci_high",
    "inference",
    "var_participant",
    "var_residual",
    "n_participants",
    "n_obs",
    "converged",
    "singular",
    "warnings",
    "reason",
)
"""Columns of the models table of :func:`analysis.mixed.study2_tables`."""

STUDY2_CONTRAST_COLUMNS: tuple[str, ...] = (
    "metric",
    "trajectory",
    "contrast",
    "estimate",
    "se",
    "df",
    "statistic",
    "p_unc",
    "p_bh",
    "bh_family",
    "ci_low",
    "ci_high",
    "inference",
    "none_mean_pred",
    "percent_change_vs_none",
    "significant",
    "note",
)
"""Columns of the contrasts table of :func:`analysis.mixed.study2_tables`."""

FIXED_EFFECT_COLUMNS: tuple[str, ...] = (
    "term", "estimate", "se", "df", "statistic", "p_unc", "ci_low", "ci_high", "inference"
)
"""Columns of ``LMMFit.fixed_effects()`` / ``LMMSelection.fixed_effects()`` (analysis.mixed)."""

COLUMN_MEANING: dict[str, str] = {
    # per-trial metrics table
    "study": "study identifier of the session's protocol",
    "participant": "participant identifier (the random-effect group in study 2)",
    "session": "session folder name",
    "block": "protocol block identifier",
    "trajectory": "reference trajectory: sine_<f>Hz, triangle_<speed>dps or reaching",
    "condition": "model (S1..D3, study 1) or control condition (none/static/dynamic/dynamic_nolpv, study 2)",
    "trial": "repetition number 1..n within participant, trajectory and condition",
    "simulated": "True when the session ran on the simulated participant",
    "nrmse": "RMSE between reference and wrist angle over the reference's peak-to-peak amplitude",
    "lag_norm": "delay at the cross-correlation peak over the reference period (positive: wrist lags)",
    "torque_mean_abs_nm": "mean absolute interaction torque, N m",
    **{
        f"emg_{m}": f"mean RMS envelope of {m} (20-450 Hz, 300 ms window) as a fraction of MVC"
        for m in MUSCLES
    },
    "tracking_rmse_deg": "RMSE between reference and wrist angle, degrees",
    "accel_mean_abs_deg_s2": "mean absolute wrist angular acceleration, deg/s^2",
    "finish_time_s": "time to complete the target-reaching sequence, s",
    "reach_speed_deg_s": (
        "self-selected reaching speed: mean over the targets of the distance from the wrist to the "
        "target's tolerance band when it appeared over the time to first come within it, deg/s"
    ),
    # test tables
    "n": "number of complete observations (pairs for paired tests) the test used",
    "n_dropped": "number of pairs dropped because one or both values were NaN",
    "W": "Shapiro-Wilk statistic (of the paired differences in paired tests)",
    "p_unc": "uncorrected two-sided p-value",
    "mean_x": "mean of x over the complete pairs",
    "mean_y": "mean of y over the complete pairs",
    "p_shapiro": "Shapiro-Wilk p-value of the paired differences",
    "test": "which test ran: paired_t, wilcoxon, or none when the input was degenerate",
    "reason": "why that test (or model) was chosen, or why none could be run",
    "statistic": (
        "test statistic: t (paired_t), min(W+, W-) signed-rank sum (wilcoxon, as scipy); "
        "study 2 estimates and contrasts: t = estimate / se (inference satterthwaite) or Wald z (wald)"
    ),
    "cohens_dz": (
        "Cohen's d_z of the paired differences x - y (static - dynamic in study 1): mean over SD, "
        "NaN with fewer than 3 pairs or no spread (computed whichever test ran)"
    ),
    "dz_ci_low": "lower end of the exact 95 % CI of d_z (noncentral t inversion; assumes normal differences)",
    "dz_ci_high": "upper end of that interval",
    "df": (
        "degrees of freedom of the t reference: Satterthwaite's (inference satterthwaite, as R lmerTest), "
        "inf for Wald z (normal reference)"
    ),
    "ci_low": "lower end of the 95 % confidence interval of the estimate (t quantile with df, or z for wald)",
    "ci_high": "upper end of that interval",
    "inference": "how estimates are tested: satterthwaite (t, Satterthwaite df) or wald (z)",
    "p_bh": "Benjamini-Hochberg adjusted p-value within the family named in bh_family",
    "bh_family": (
        "the Benjamini-Hochberg family of p_bh: every test of one metric at one trajectory (study 1: the "
        "static/dynamic pairs; study 2: the contrasts, vs no control and between controllers), with its size"
    ),
    "significant": "p_bh < alpha (0.05)",
    "metric": "metric column the row is about",
    "pair": "study 1 model pair, static-dynamic, e.g. S1-D1",
    "static_model": "static model of the pair (S1-S3)",
    "dynamic_model": "dynamic model of the pair (D1-D3)",
    "mean_static": "mean over participants of the per-participant mean of the static model",
    "mean_dynamic": "mean over participants of the per-participant mean of the dynamic model",
    # study 2 models table
    "final_formula": "selected model in lme4 notation; empty when no model could be fitted",
    "lrt_interaction_stat": "ML likelihood-ratio statistic, condition * trial vs condition + trial",
    "lrt_interaction_df": "degrees of freedom of that test",
    "lrt_interaction_p": "chi-square p-value of that test",
    "lrt_trial_stat": "ML likelihood-ratio statistic, condition + trial vs condition (NaN if not reached)",
    "lrt_trial_df": "degrees of freedom of that test",
    "lrt_trial_p": "chi-square p-value of that test",
    "trial_slope": "REML estimate of the trial coefficient (metric units per trial; reference condition if the interaction is kept)",
    "trial_slope_se": "its standard error",
    "trial_slope_df": "its degrees of freedom (Satterthwaite, or inf for wald)",
    "trial_slope_p": "its two-sided p-value (t with trial_slope_df, or Wald z)",
    "trial_slope_ci_low": "lower end of its 95 % confidence interval",
    "trial_slope_ci_high": "upper end of its 95 % confidence interval",
    "var_participant": "REML random-intercept variance of the final model",
    "var_residual": "REML residual variance of the final model",
    "n_participants": "participants with at least one value of the metric",
    "n_obs": "observations used by the model",
    "converged": "every fit in the selection converged",
    "singular": "final fit on the boundary: random-intercept SD below 1e-4 residual SDs (lme4 isSingular)",
    "warnings": "warnings caught while fitting, '; '-separated",
    # study 2 contrasts table
    "contrast": "condition difference 'a - b'",
    "estimate": (
        "REML estimate of the difference of model-predicted means at the mean trial number "
        "(contrasts), or of the coefficient (fixed-effects table), metric units"
    ),
    "se": "its standard error",
    "none_mean_pred": "model-predicted mean of the no-assistance condition at the mean trial number",
    "percent_change_vs_none": "100 * estimate / none_mean_pred (for 'dynamic - static': the difference of the two percent changes)",
    "note": "why the row has no estimate, empty otherwise",
    # fixed-effects table
    "term": "fixed-effect coefficient in lme4 naming: (Intercept), condition<level>, trial, condition<level>:trial",
}
"""Meaning of every column name used by any analysis table."""


def pair_label(static_model: str, dynamic_model: str) -> str:
    """Label of a study 1 pair: ``("S1", "D1") -> "S1-D1"``."""
    return f"{static_model}-{dynamic_model}"


def contrast_label(a: str, b: str) -> str:
    """Label of a study 2 contrast: ``("dynamic", "none") -> "dynamic - none"``."""
    return f"{a} - {b}"


_TRAJECTORY = re.compile(r"^(sine|triangle)_([0-9]+(?:\.[0-9]+)?)(Hz|dps)$")
_KIND_ORDER = {"sine": 0, "triangle": 1}


def trajectory_sort_key(name: str) -> tuple[int, float, str]:
    """Sort key putting trajectories in the paper's order.

    Sinusoids by frequency, then triangles by speed (``triangle_8dps`` before
    ``triangle_40dps``, which plain string order gets wrong), then
    ``reaching``, then anything else by name.
    """
    match = _TRAJECTORY.match(name)
    if match:
        return (_KIND_ORDER[match.group(1)], float(match.group(2)), name)
    if name == REACHING_TRAJECTORY:
        return (2, 0.0, name)
    return (3, 0.0, name)
