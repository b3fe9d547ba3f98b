"""Study 1 statistics: Shapiro-Wilk, paired t or Wilcoxon, Benjamini-Hochberg (Section IV-A).

"To compare the performance of the different models, we first used the
Shapiro-Wilk test to evaluate normality in our data. If the data followed a
normal distribution, we conducted a paired T-test for each static and dynamic
model pair [...]. If the data was not normally distributed, we used the
Wilcoxon Signed-Rank Test. We used a significance threshold of 0.05 and
corrected the P-values [...] for each reference trajectory using the false
discovery rate and Benjamini-Hochberg procedure." (Section IV-A)

Beside each test the effect size Cohen's d_z of the paired differences is
reported with an exact 95 % confidence interval (:func:`cohens_dz_ci`).

One function is one test and returns a tidy DataFrame whose columns come from
:mod:`analysis.columns`. Degenerate input (too few values, no variance) gives
a :class:`DegenerateInputWarning` and NaN, never an exception; the table
builders record the reason in the ``reason`` column instead of warning.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats as sps

from .columns import (
    METRICS_STUDY1,
    PAIRED_TEST_COLUMNS,
    SHAPIRO_COLUMNS,
    STUDY1_COLUMNS,
    STUDY1_PAIRS,
    pair_label,
    trajectory_sort_key,
)
from .errors import AnalysisError

__all__ = [
    "DegenerateInputWarning",
    "shapiro_wilk",
    "paired_test",
    "cohens_dz_ci",
    "bh_correct",
    "study1_paired_tests",
]

MIN_N = 3
"""Fewest values Shapiro-Wilk (and so the paired-test choice) accepts."""

DZ_CI_LEVEL = 0.95
"""Coverage of the confidence interval of Cohen's d_z."""

EXACT_WILCOXON_BELOW_N = 50
"""The exact Wilcoxon null distribution is used below this many non-zero differences, when
none are zero and none tie (R's ``wilcox.test``, ``exact = NULL``)."""


class DegenerateInputWarning(UserWarning):
    """A test got input it cannot be computed on; its result is NaN."""


def _as_float_1d(values: object, name: str) -> np.ndarray:
    try:
        array = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as error:
        raise AnalysisError(f"{name} must be numeric, got {type(values).__name__}") from error
    if array.ndim != 1:
        raise AnalysisError(f"{name} must be one-dimensional, got shape {array.shape}")
    return array


def _fmt_p(p: float) -> str:
    return f"{p:.2g}"


def shapiro_wilk(x: Sequence[float] | np.ndarray | pd.Series) -> pd.DataFrame:
    """Shapiro-Wilk test of normality (Section IV-A), NaN values dropped.

    The statistic is

    .. math:: W = \\frac{(\\sum_i a_i x_{(i)})^2}{\\sum_i (x_i - \\bar x)^2}

    with the Royston (1995) coefficients ``a_i`` and p-value, as
    ``scipy.stats.shapiro`` and R's ``shapiro.test``.

    Returns
    -------
    pandas.DataFrame
        One row, columns :data:`analysis.columns.SHAPIRO_COLUMNS`: ``n``
        (finite values used), ``W``, ``p_unc``. With fewer than 3 values or
        zero variance: a :class:`DegenerateInputWarning` and NaN ``W`` and
        ``p_unc``.

    Examples
    --------
    >>> int(shapiro_wilk([2.1, 2.5, 1.9, 2.8, 2.2, 2.4]).loc[0, "n"])
    6
    """
    values = _as_float_1d(x, "x")
    values = values[np.isfinite(values)]
    n = int(values.size)
    w = p = np.nan
    if n < MIN_N:
        warnings.warn(
            f"Shapiro-Wilk needs at least {MIN_N} values, got {n}; W and p are NaN",
            DegenerateInputWarning,
            stacklevel=2,
        )
    elif np.ptp(values) == 0.0:
        warnings.warn(
            "Shapiro-Wilk is undefined for values with zero variance; W and p are NaN",
            DegenerateInputWarning,
            stacklevel=2,
        )
    else:
        result = sps.shapiro(values)
        w, p = float(result.statistic), float(result.pvalue)
    return pd.DataFrame([{"n": n, "W": w, "p_unc": p}], columns=list(SHAPIRO_COLUMNS))


def _wilcoxon(d: np.ndarray) -> tuple[float, float, str]:
    """Two-sided Wilcoxon signed-rank test of the differences ``d``."""
    nonzero = d[d != 0.0]
    n_zero = int(d.size - nonzero.size)
    ties = np.unique(np.abs(nonzero)).size < nonzero.size
    exact = nonzero.size < EXACT_WILCOXON_BELOW_N and not ties and not n_zero
    if exact:
        result = sps.wilcoxon(d, zero_method="wilcox", method="exact")
        note = "exact p"
    else:  # R: the zeros dropped, tie-corrected variance, continuity correction
        result = sps.wilcoxon(d, zero_method="wilcox", method="asymptotic", correction=True)
        why = [w for w, on in (("ties", ties), ("zero differences", n_zero)) if on] or [f"n >= {EXACT_WILCOXON_BELOW_N}"]
        note = f"normal approximation with continuity correction ({', '.join(why)})"
    if n_zero:
        note += f"; {n_zero} zero difference(s) dropped"
    return float(result.statistic), float(result.pvalue), note


def _illinois(func, lower: np.ndarray, upper: np.ndarray, tol: float = 1e-12,
              max_iter: int = 200) -> np.ndarray:
    """Roots of the decreasing ``func`` in ``[lower, upper]``, element-wise (Illinois regula falsi).

    Brackets are widened (doubling) until ``func(lower) > 0 > func(upper)``.
    """
    a, b = lower.astype(float), upper.astype(float)
    fa, fb = func(a), func(b)
    for _ in range(60):
        bad_a, bad_b = fa < 0.0, fb > 0.0
        if not (bad_a.any() or bad_b.any()):
            break
        width = b - a
        a = np.where(bad_a, a - width, a)
        b = np.where(bad_b, b + width, b)
        fa, fb = func(a), func(b)
    for _ in range(max_iter):
        c = np.where(fb != fa, b - fb * (b - a) / (fb - fa), 0.5 * (a + b))
        fc = func(c)
        crossed = np.sign(fc) != np.sign(fb)
        fa, a = np.where(crossed, fb, 0.5 * fa), np.where(crossed, b, a)
        b, fb = c, fc
        if np.all((np.abs(b - a) <= tol * (1.0 + np.abs(b))) | (fc == 0.0)):
            break
    return b


def cohens_dz_ci(dz: float | np.ndarray, n: int, level: float = DZ_CI_LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """Exact confidence interval of Cohen's d_z from ``n`` paired differences (Section IV-A).

    With ``d_z = \\bar d / s_d`` (Cohen 1988; Lakens 2013, Front. Psychol.
    4:863, Eq. 5) the paired t statistic is ``t = d_z \\sqrt n`` and follows a
    noncentral t with ``n - 1`` degrees of freedom and noncentrality
    ``\\delta \\sqrt n`` (``delta`` the population d_z) when the differences
    are normal. The interval inverts that distribution (Steiger and Fouladi
    1997, "Noncentrality interval estimation and the evaluation of
    statistical models", in *What if there were no significance tests?*,
    pp. 221-257; Cumming and Finch 2001, Educ. Psychol. Meas. 61:532-574;
    for d_z: Algina and Keselman 2003, Educ. Psychol. Meas. 63:537-553):

    .. math:: F_{n-1,\\lambda_L}(t) = \\tfrac{1+\\mathrm{level}}{2}, \\quad
              F_{n-1,\\lambda_U}(t) = \\tfrac{1-\\mathrm{level}}{2}, \\quad
              \\mathrm{CI} = [\\lambda_L, \\lambda_U] / \\sqrt n,

    ``F`` the CDF of ``scipy.stats.nct``, decreasing in the noncentrality;
    the roots are found by a bracketed regula falsi to 1e-12. Vectorised
    over ``dz``; NaN where ``dz`` is not finite or ``n < 2``.

    Examples
    --------
    >>> low, high = cohens_dz_ci(0.8, 10)
    >>> round(float(low[0]), 3), round(float(high[0]), 3)
    (0.065, 1.503)
    """
    if not 0.0 < level < 1.0:
        raise AnalysisError(f"level must be in (0, 1), got {level}")
    values = np.atleast_1d(np.asarray(dz, dtype=float))
    low = np.full(values.shape, np.nan)
    high = np.full(values.shape, np.nan)
    ok = np.isfinite(values)
    if n < 2 or not ok.any():
        return low, high
    df = n - 1
    t = values[ok] * np.sqrt(n)
    spread = 5.0 * np.sqrt(1.0 + t * t / (2.0 * df)) + 1.0
    for target, out in (((1.0 + level) / 2.0, low), ((1.0 - level) / 2.0, high)):
        root = _illinois(lambda nc, q=target: sps.nct.cdf(t, df, nc) - q, t - spread, t + spread)
        out[ok] = root / np.sqrt(n)
    return low, high


def _cohens_dz(d: np.ndarray) -> dict[str, float]:
    """``cohens_dz`` (mean over SD of ``d``) and its :func:`cohens_dz_ci`; NaN with < 3 values or no spread."""
    out = {"cohens_dz": np.nan, "dz_ci_low": np.nan, "dz_ci_high": np.nan}
    if d.size < MIN_N or np.ptp(d) == 0.0:
        return out
    dz = float(np.mean(d) / np.std(d, ddof=1))
    low, high = cohens_dz_ci(dz, int(d.size))
    out.update(cohens_dz=dz, dz_ci_low=float(low[0]), dz_ci_high=float(high[0]))
    return out


def paired_test(
    x: Sequence[float] | np.ndarray | pd.Series,
    y: Sequence[float] | np.ndarray | pd.Series,
    *,
    alpha: float = 0.05,
) -> pd.DataFrame:
    """Paired t-test or Wilcoxon signed-rank test, chosen by Shapiro-Wilk (Section IV-A).

    The differences ``d = x - y`` of the complete pairs (pairs with a NaN in
    either value are dropped and counted) are tested for normality with
    :func:`shapiro_wilk`. If ``p_shapiro >= alpha`` the paired t-test runs,

    .. math:: t = \\frac{\\bar d}{s_d / \\sqrt{n}}, \\quad \\nu = n - 1,

    otherwise the Wilcoxon signed-rank test as R's ``wilcox.test(x, y, paired =
    TRUE)``: zero differences dropped; the exact null distribution for fewer than
    50 non-zero differences when none is zero and none tie, else the normal
    approximation with tie-corrected variance and continuity correction. Both are
    two-sided. If the differences are all equal but not zero, normality cannot
    be tested and the Wilcoxon test is used.

    The effect size is Cohen's d_z of the differences,

    .. math:: d_z = \\bar d / s_d = t / \\sqrt n,

    with its exact 95 % interval (:func:`cohens_dz_ci`), reported whichever
    test ran (the interval assumes normal differences).

    Returns
    -------
    pandas.DataFrame
        One row, columns :data:`analysis.columns.PAIRED_TEST_COLUMNS`: ``n``
        complete pairs, ``n_dropped``, ``mean_x``, ``mean_y``, ``W`` and
        ``p_shapiro`` (Shapiro-Wilk on x - y), ``test`` ("paired_t",
        "wilcoxon" or "none"), ``reason``, ``statistic`` (t, or scipy's
        min(W+, W-)), ``p_unc``. Fewer than 3 pairs or all differences zero:
        a :class:`DegenerateInputWarning`, ``test`` "none", NaN statistic
        and p, and the reason; ``cohens_dz``, ``dz_ci_low``,
        ``dz_ci_high`` (NaN with fewer than 3 pairs or no spread in the
        differences).

    Examples
    --------
    >>> row = paired_test([1.0, 2.0, 3.0, 4.0, 5.0], [1.2, 2.1, 3.5, 4.2, 5.9])
    >>> row.loc[0, "test"]
    'paired_t'
    """
    xa, ya, n_dropped = _complete_pairs(x, y, alpha)
    n = int(xa.size)
    row: dict[str, object] = {
        "n": n,
        "n_dropped": n_dropped,
        "mean_x": float(np.mean(xa)) if n else np.nan,
        "mean_y": float(np.mean(ya)) if n else np.nan,
        "W": np.nan,
        "p_shapiro": np.nan,
        "test": "none",
        "reason": "",
        "statistic": np.nan,
        "p_unc": np.nan,
        **_cohens_dz(xa - ya),
    }
    if n < MIN_N:
        row["reason"] = f"fewer than {MIN_N} complete pairs (n={n})"
    elif np.all(xa - ya == 0.0):
        row["reason"] = "all differences are zero"
    if row["reason"]:
        warnings.warn(f"paired test not run: {row['reason']}", DegenerateInputWarning, stacklevel=2)
    else:
        row.update(_shapiro_then_test(xa, ya, alpha))
    return pd.DataFrame([row], columns=list(PAIRED_TEST_COLUMNS))


def _complete_pairs(x: Sequence[float] | np.ndarray | pd.Series, y: Sequence[float] | np.ndarray | pd.Series,
                    alpha: float) -> tuple[np.ndarray, np.ndarray, int]:
    """The pairs without a NaN in either value, and how many were dropped (arguments checked)."""
    xa, ya = _as_float_1d(x, "x"), _as_float_1d(y, "y")
    if xa.size != ya.size:
        raise AnalysisError(f"x and y must pair up: x has {xa.size} values, y has {ya.size}")
    if not 0.0 < alpha < 1.0:
        raise AnalysisError(f"alpha must be in (0, 1), got {alpha}")
    keep = np.isfinite(xa) & np.isfinite(ya)
    return xa[keep], ya[keep], int(keep.size - np.count_nonzero(keep))


def _shapiro_then_test(xa: np.ndarray, ya: np.ndarray, alpha: float) -> dict[str, object]:
    """The choice of :func:`paired_test` on testable pairs: ``W``, ``p_shapiro``, ``test``, ``statistic``,
    ``p_unc`` and the ``reason`` for the choice."""
    d = xa - ya
    if np.ptp(d) == 0.0:
        statistic, p, note = _wilcoxon(d)
        return {"test": "wilcoxon", "statistic": statistic, "p_unc": p,
                "reason": f"differences all equal ({d[0]:.3g}): normality not testable; Wilcoxon signed-rank, {note}"}
    shapiro = sps.shapiro(d)
    w, p_shapiro = float(shapiro.statistic), float(shapiro.pvalue)
    if p_shapiro >= alpha:
        result = sps.ttest_rel(xa, ya)
        return {"W": w, "p_shapiro": p_shapiro, "test": "paired_t", "statistic": float(result.statistic),
                "p_unc": float(result.pvalue),
                "reason": f"differences normal (Shapiro-Wilk p={_fmt_p(p_shapiro)} >= {alpha:g}): paired t-test"}
    statistic, p, note = _wilcoxon(d)
    return {"W": w, "p_shapiro": p_shapiro, "test": "wilcoxon", "statistic": statistic, "p_unc": p,
            "reason": f"differences not normal (Shapiro-Wilk p={_fmt_p(p_shapiro)} < {alpha:g}): "
                      f"Wilcoxon signed-rank, {note}"}


def bh_correct(p: Sequence[float] | np.ndarray | pd.Series) -> np.ndarray:
    """Benjamini-Hochberg adjusted p-values (false discovery rate; Sections IV-A, V-A).

    With the ``m`` finite p-values sorted, :math:`p_{(1)} \\le \\dots \\le p_{(m)}`,

    .. math:: \\tilde p_{(i)} = \\min\\Big(1, \\min_{j \\ge i} \\frac{m}{j} p_{(j)}\\Big),

    which is monotone in ``p`` and equals
    ``statsmodels.stats.multitest.multipletests(p, method="fdr_bh")[1]``
    (Benjamini and Hochberg, 1995); computed by
    ``scipy.stats.false_discovery_control(p, method="bh")`` on the finite
    values. NaN entries are not counted in ``m`` and stay NaN in the output,
    which has the input's shape and order.

    Examples
    --------
    >>> bh_correct([0.01, 0.04, 0.03]).round(3).tolist()
    [0.03, 0.04, 0.04]
    """
    values = np.asarray(p, dtype=float)
    flat = values.ravel()
    out = np.full(flat.shape, np.nan)
    finite = np.isfinite(flat)
    if np.any(np.isinf(flat)):
        raise AnalysisError("p-values must be finite or NaN, got an infinite value")
    chosen = flat[finite]
    if np.any((chosen < 0.0) | (chosen > 1.0)):
        raise AnalysisError(
            f"p-values must lie in [0, 1], got {chosen[(chosen < 0) | (chosen > 1)]}"
        )
    if chosen.size:
        out[finite] = sps.false_discovery_control(chosen, method="bh")
    return out.reshape(values.shape)


_REQUIRED_STUDY1 = ("participant", "trajectory", "condition")


def _participant_means(rows: pd.DataFrame, model: str, metric: str) -> pd.Series:
    chosen = rows.loc[rows["condition"] == model, ["participant", metric]]
    return chosen.groupby("participant", sort=True)[metric].mean()


def study1_paired_tests(metrics: pd.DataFrame, *, alpha: float = 0.05) -> pd.DataFrame:
    """Static vs dynamic model comparisons of study 1 (Section IV-A).

    Rows of ``metrics`` whose ``condition`` is one of the six models are used.
    For each trajectory (in :func:`analysis.columns.trajectory_sort_key`
    order), each metric of :data:`analysis.columns.METRICS_STUDY1` and each
    pair (S1, D1), (S2, D2), (S3, D3) with at least one of its two models
    present at that trajectory, the metric is averaged over repetitions
    within each participant (NaN values ignored), the two models are paired
    by participant, and :func:`paired_test` runs with x = static and
    y = dynamic. ``p_bh`` is :func:`bh_correct` over the pairs of that
    trajectory and metric; ``significant`` is ``p_bh < alpha``.

    Pass one actuator's rows at a time: rows are grouped by trajectory only,
    so small- and large-pouch trials of the same trajectory in one table
    would be averaged together.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`analysis.columns.STUDY1_COLUMNS`; rows ordered by
        trajectory, then metric, then pair. Degenerate comparisons have
        ``test`` "none" and say why in ``reason``; they never raise.
    """
    missing = [c for c in (*_REQUIRED_STUDY1, *METRICS_STUDY1) if c not in metrics.columns]
    if missing:
        raise AnalysisError(f"metrics table lacks column(s) {missing} needed for study 1")
    models = {m for pair in STUDY1_PAIRS for m in pair}
    study1 = metrics.loc[metrics["condition"].isin(models)]
    rows: list[dict[str, object]] = []
    trajectories = sorted(study1["trajectory"].astype(str).unique(), key=trajectory_sort_key)
    for trajectory in trajectories:
        at = study1.loc[study1["trajectory"].astype(str) == trajectory]
        present = set(at["condition"])
        for metric in METRICS_STUDY1:
            family: list[dict[str, object]] = []
            for static_model, dynamic_model in STUDY1_PAIRS:
                if static_model not in present and dynamic_model not in present:
                    continue
                static = _participant_means(at, static_model, metric)
                dynamic = _participant_means(at, dynamic_model, metric)
                paired = pd.concat([static.rename("x"), dynamic.rename("y")], axis=1, sort=True)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", DegenerateInputWarning)
                    test = paired_test(paired["x"], paired["y"], alpha=alpha).iloc[0]
                row = {
                    "trajectory": trajectory,
                    "metric": metric,
                    "pair": pair_label(static_model, dynamic_model),
                    "static_model": static_model,
                    "dynamic_model": dynamic_model,
                    **test.to_dict(),
                }
                row["mean_static"] = row.pop("mean_x")
                row["mean_dynamic"] = row.pop("mean_y")
                family.append(row)
            adjusted = bh_correct([float(r["p_unc"]) for r in family])
            m = int(np.isfinite(np.asarray([float(r["p_unc"]) for r in family], dtype=float)).sum())
            for row, p_bh in zip(family, adjusted, strict=True):
                row["p_bh"] = float(p_bh)
                row["significant"] = bool(p_bh < alpha)
                row["bh_family"] = f"{metric} at {trajectory}: {m} pair{'s' if m != 1 else ''}"
            rows.extend(family)
    table = pd.DataFrame(rows, columns=list(STUDY1_COLUMNS))
    return table.astype({"n": int, "n_dropped": int, "significant": bool})
