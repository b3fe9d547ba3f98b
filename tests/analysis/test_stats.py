"""Tests of analysis.stats (Section IV-A), verified against scipy, statsmodels and R.

R values come from tests/analysis/r/stats_reference.R (base R 4, stats
package) and, for Cohen's d_z, tests/analysis/r/dz_reference.R (base R
4.2.2: the interval inverts R's own noncentral t, ``pt(q, df, ncp)``); the
R call is written above each assertion that uses one.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps
from statsmodels.stats.multitest import multipletests

from analysis.columns import (
    COLUMN_MEANING,
    METRICS_STUDY1,
    PAIRED_TEST_COLUMNS,
    SHAPIRO_COLUMNS,
    STUDY1_COLUMNS,
)
from analysis.errors import AnalysisError
from analysis.stats import (
    DegenerateInputWarning,
    bh_correct,
    cohens_dz_ci,
    paired_test,
    shapiro_wilk,
    study1_paired_tests,
)

# Data set A: normal differences (same numbers as stats_reference.R)
X_A = np.array([0.21, 0.18, 0.25, 0.19, 0.23, 0.20, 0.22, 0.17, 0.24, 0.26, 0.19, 0.21])
Y_A = np.array([0.14, 0.13, 0.16, 0.15, 0.12, 0.14, 0.17, 0.11, 0.13, 0.18, 0.15, 0.12])
# Data set B: one outlying difference, no ties, no zero differences
X_B = np.array([0.322, 0.311, 0.342, 0.324, 0.287, 0.335, 0.331, 0.345, 0.347, 0.269, 0.7, 0.319])
Y_B = np.array([0.31, 0.28, 0.35, 0.30, 0.27, 0.33, 0.29, 0.36, 0.32, 0.26, 0.34, 0.30])

RTOL = 1e-9


# --------------------------------------------------------------------------- shapiro_wilk
def test_shapiro_matches_scipy_and_r():
    table = shapiro_wilk(X_A)
    assert tuple(table.columns) == SHAPIRO_COLUMNS
    reference = sps.shapiro(X_A)
    assert table.loc[0, "n"] == 12
    assert table.loc[0, "W"] == pytest.approx(reference.statistic, rel=RTOL)
    assert table.loc[0, "p_unc"] == pytest.approx(reference.pvalue, rel=RTOL)
    # R: shapiro.test(x_a) -> W = 0.969110397965, p = 0.901264115722
    assert table.loc[0, "W"] == pytest.approx(0.969110397965, rel=1e-9)
    assert table.loc[0, "p_unc"] == pytest.approx(0.901264115722, rel=1e-6)


def test_shapiro_drops_nan():
    with_nan = np.concatenate([X_B, [np.nan, np.nan]])
    table = shapiro_wilk(with_nan)
    reference = sps.shapiro(X_B)
    assert table.loc[0, "n"] == X_B.size
    assert table.loc[0, "W"] == pytest.approx(reference.statistic, rel=RTOL)


@pytest.mark.parametrize("values", [[1.0, 2.0], [np.nan, 1.0, np.nan], [3.0, 3.0, 3.0, 3.0]])
def test_shapiro_degenerate_warns_and_gives_nan(values):
    with pytest.warns(DegenerateInputWarning):
        table = shapiro_wilk(values)
    assert np.isnan(table.loc[0, "W"]) and np.isnan(table.loc[0, "p_unc"])


# --------------------------------------------------------------------------- paired_test
def test_paired_t_when_differences_normal():
    table = paired_test(X_A, Y_A)
    assert tuple(table.columns) == PAIRED_TEST_COLUMNS
    row = table.iloc[0]
    shapiro = sps.shapiro(X_A - Y_A)
    ttest = sps.ttest_rel(X_A, Y_A)
    assert row["test"] == "paired_t"
    assert row["W"] == pytest.approx(shapiro.statistic, rel=RTOL)
    assert row["p_shapiro"] == pytest.approx(shapiro.pvalue, rel=RTOL)
    assert row["statistic"] == pytest.approx(ttest.statistic, rel=RTOL)
    assert row["p_unc"] == pytest.approx(ttest.pvalue, rel=RTOL)
    assert row["mean_x"] == pytest.approx(X_A.mean()) and row["mean_y"] == pytest.approx(Y_A.mean())
    assert row["reason"].startswith("differences normal (Shapiro-Wilk p=0.26 >= 0.05)")
    # R: shapiro.test(x_a - y_a) -> W = 0.916825871872, p = 0.260703261857
    assert row["W"] == pytest.approx(0.916825871872, rel=1e-9)
    assert row["p_shapiro"] == pytest.approx(0.260703261857, rel=1e-6)
    # R: t.test(x_a, y_a, paired = TRUE) -> t = 9.80307924873, df = 11, p = 9.01517169569e-07
    assert row["statistic"] == pytest.approx(9.80307924873, rel=1e-9)
    assert row["p_unc"] == pytest.approx(9.01517169569e-07, rel=1e-6)


def test_wilcoxon_when_differences_not_normal():
    row = paired_test(X_B, Y_B).iloc[0]
    reference = sps.wilcoxon(X_B, Y_B)
    assert row["test"] == "wilcoxon"
    assert row["statistic"] == pytest.approx(reference.statistic, rel=RTOL)
    assert row["p_unc"] == pytest.approx(reference.pvalue, rel=RTOL)
    assert "not normal (Shapiro-Wilk p=1.2e-05 < 0.05)" in row["reason"]
    assert "exact p" in row["reason"]
    # R: shapiro.test(x_b - y_b) -> W = 0.479251500602, p = 1.24739358317e-05
    assert row["W"] == pytest.approx(0.479251500602, rel=1e-9)
    assert row["p_shapiro"] == pytest.approx(1.24739358317e-05, rel=1e-5)
    # R: wilcox.test(x_b, y_b, paired = TRUE, exact = TRUE) -> V = 71, p = 0.00927734375;
    #    scipy's statistic is min(V, n (n + 1) / 2 - V) = min(71, 78 - 71) = 7
    assert row["statistic"] == 7.0
    assert row["p_unc"] == pytest.approx(0.00927734375, rel=1e-9)


def test_alpha_moves_the_choice():
    # Shapiro p of A's differences is 0.26: with alpha 0.3 they count as not normal
    row = paired_test(X_A, Y_A, alpha=0.3).iloc[0]
    assert row["test"] == "wilcoxon"
    assert "< 0.3" in row["reason"]
    assert "normal approximation with continuity correction (ties)" in row["reason"]  # |differences| tie
    # R: wilcox.test(x_a, y_a, paired = TRUE) -> V = 78, p = 0.00249720955144 (stats_reference.R, F)
    assert row["p_unc"] == pytest.approx(0.00249720955144, rel=1e-9)


def test_nan_pairs_dropped_and_counted():
    x = np.concatenate([X_A, [np.nan, 0.3, np.nan]])
    y = np.concatenate([Y_A, [0.1, np.nan, np.nan]])
    row = paired_test(x, y).iloc[0]
    complete = paired_test(X_A, Y_A).iloc[0]
    assert row["n"] == 12 and row["n_dropped"] == 3
    assert row["p_unc"] == complete["p_unc"] and row["statistic"] == complete["statistic"]


def test_zero_differences_dropped_by_wilcoxon():
    x = np.concatenate([X_B, [0.5, 0.6]])
    y = np.concatenate([Y_B, [0.5, 0.6]])
    row = paired_test(x, y).iloc[0]
    assert row["test"] == "wilcoxon"
    assert "2 zero difference(s) dropped" in row["reason"]
    # with zeros R leaves the exact distribution (of the 12 others: p = 0.00928) for the normal one:
    # R: wilcox.test(x_d, y_d, paired = TRUE) -> V = 71, p = 0.0134711970182 (stats_reference.R, D)
    assert "normal approximation with continuity correction (zero differences)" in row["reason"]
    assert row["statistic"] == 7.0
    assert row["p_unc"] == pytest.approx(0.0134711970182, rel=1e-9)


def test_tied_differences_take_r_s_normal_approximation_with_continuity_correction():
    # the first two |differences| tie: R's default p (0.0526) is above 0.05 where the uncorrected one
    # (0.0467) was below. R: wilcox.test(x_c, y_c, paired = TRUE) -> V = 47, p = 0.0526332123314
    x = 0.2 + np.array([0.01, 0.01, 0.03, 0.04, 0.05, 0.06, 0.07, -0.08, 0.09, 0.50])
    row = paired_test(x, np.full(10, 0.2)).iloc[0]
    assert row["test"] == "wilcoxon"
    assert row["statistic"] == 8.0  # min(V, 55 - V)
    assert row["p_unc"] == pytest.approx(0.0526332123314, rel=1e-9)


def test_constant_nonzero_differences_use_wilcoxon():
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    row = paired_test(x, x - 0.5).iloc[0]
    assert row["test"] == "wilcoxon" and np.isnan(row["p_shapiro"])
    assert "normality not testable" in row["reason"]
    # all |differences| tie, so the normal approximation runs; W+ = 15 of max 15, W- = 0
    # R: wilcox.test(x_e, x_e - 0.5, paired = TRUE) -> V = 15, p = 0.036888425707 (stats_reference.R, E)
    assert "normal approximation" in row["reason"] and row["statistic"] == 0.0
    assert row["p_unc"] == pytest.approx(0.036888425707, rel=1e-9)


@pytest.mark.parametrize(
    ("x", "y", "reason"),
    [
        ([1.0, 2.0], [1.5, 2.5], "fewer than 3 complete pairs (n=2)"),
        ([1.0, np.nan, 3.0, 4.0], [2.0, 2.0, np.nan, 1.0], "fewer than 3 complete pairs (n=2)"),
        ([1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0, 4.0], "all differences are zero"),
    ],
)
def test_paired_degenerate(x, y, reason):
    with pytest.warns(DegenerateInputWarning):
        row = paired_test(x, y).iloc[0]
    assert row["test"] == "none" and row["reason"] == reason
    assert np.isnan(row["statistic"]) and np.isnan(row["p_unc"])


def test_paired_rejects_mismatched_lengths_and_bad_alpha():
    with pytest.raises(AnalysisError, match="pair up"):
        paired_test([1.0, 2.0, 3.0], [1.0, 2.0])
    with pytest.raises(AnalysisError, match="alpha"):
        paired_test(X_A, Y_A, alpha=1.5)


# --------------------------------------------------------------------------- Cohen's d_z
# R (dz_reference.R): d = x - y; dz = mean(d) / sd(d); t = dz * sqrt(n);
#   low  = uniroot(function(ncp) pt(t, n - 1, ncp) - 0.975, ...)$root / sqrt(n)
#   high = uniroot(function(ncp) pt(t, n - 1, ncp) - 0.025, ...)$root / sqrt(n)
R_DZ = {
    "small": (
        np.array([1.0, 2.0, 3.0, 4.0, 5.0]) - np.array([1.2, 2.1, 3.5, 4.2, 5.9]),
        (-1.16169389698, -2.29649388166, 0.0444480564238),
    ),
    "medium": (
        np.array([0.31, -0.12, 0.55, 0.08, 0.47, 0.22, -0.05, 0.39, 0.61, 0.15]),
        (1.04943381034, 0.2492888933, 1.81399114659),
    ),
    "large": (np.array([2.1, 1.8, 2.6, 2.2, 1.9, 2.4]), (7.19562094501, 2.84486447922, 11.591099932)),
    "negative": (
        np.array([-0.8, -1.1, 0.2, -0.5, -1.4, -0.3, -0.9, 0.1, -0.7, -1.2, -0.6, -0.4]),
        (-1.29115703226, -2.05301118626, -0.498809669283),
    ),
}


@pytest.mark.parametrize("name", list(R_DZ))
def test_cohens_dz_matches_r_noncentral_t_inversion(name):
    d, (dz, low, high) = R_DZ[name]
    row = paired_test(d, np.zeros_like(d)).iloc[0]
    assert row["cohens_dz"] == pytest.approx(dz, rel=1e-10)
    assert row["dz_ci_low"] == pytest.approx(low, rel=1e-9)
    assert row["dz_ci_high"] == pytest.approx(high, rel=1e-9)


def test_cohens_dz_is_t_over_sqrt_n_and_inverts_the_noncentral_t():
    row = paired_test(X_A, Y_A).iloc[0]
    n = int(row["n"])
    assert row["test"] == "paired_t"
    assert row["cohens_dz"] == pytest.approx(row["statistic"] / np.sqrt(n), rel=1e-12)
    # the ends are the noncentralities at which the observed t is the 97.5 % / 2.5 % quantile
    t = row["statistic"]
    assert sps.nct.cdf(t, n - 1, row["dz_ci_low"] * np.sqrt(n)) == pytest.approx(0.975, abs=1e-10)
    assert sps.nct.cdf(t, n - 1, row["dz_ci_high"] * np.sqrt(n)) == pytest.approx(0.025, abs=1e-10)
    # d_z = 0 gives an interval symmetric about 0; a 90 % interval lies inside the 95 % one
    low, high = cohens_dz_ci(0.0, 9)
    assert low[0] == pytest.approx(-high[0], rel=1e-10)
    low90, high90 = cohens_dz_ci(0.7, 9, level=0.90)
    low95, high95 = cohens_dz_ci(0.7, 9)
    assert low95[0] < low90[0] < 0.7 < high90[0] < high95[0]


def test_cohens_dz_interval_covers_at_its_level():
    """Simulated coverage with a fixed seed: 4000 samples of n = 8 normal differences, delta = 0.6.

    Coverage must be 0.95 within 3 binomial SEs (0.010), and each tail miss 0.025 within 3 SEs.
    """
    rng = np.random.default_rng(20240611)
    n, delta, reps = 8, 0.6, 4000
    d = rng.normal(delta, 1.0, size=(reps, n))
    dz = d.mean(axis=1) / d.std(axis=1, ddof=1)
    low, high = cohens_dz_ci(dz, n)
    miss_low, miss_high = np.mean(low > delta), np.mean(high < delta)
    se_cover = np.sqrt(0.95 * 0.05 / reps)
    se_tail = np.sqrt(0.025 * 0.975 / reps)
    assert abs(1.0 - miss_low - miss_high - 0.95) < 3 * se_cover
    assert abs(miss_low - 0.025) < 3 * se_tail and abs(miss_high - 0.025) < 3 * se_tail


def test_cohens_dz_degenerate_is_nan():
    with pytest.warns(DegenerateInputWarning):
        row = paired_test([1.0, 2.0], [0.5, 0.5]).iloc[0]
    assert np.isnan(row["cohens_dz"]) and np.isnan(row["dz_ci_low"])
    # equal non-zero differences: Wilcoxon runs, d_z (no spread) is NaN
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    row = paired_test(x, x - 0.5).iloc[0]
    assert row["test"] == "wilcoxon" and np.isnan(row["cohens_dz"])
    # reported whichever test ran
    row = paired_test(X_B, Y_B).iloc[0]
    assert row["test"] == "wilcoxon" and np.isfinite(row["cohens_dz"])
    assert np.isnan(cohens_dz_ci(np.nan, 10)[0][0]) and np.isnan(cohens_dz_ci(0.5, 1)[1][0])
    with pytest.raises(AnalysisError, match="level"):
        cohens_dz_ci(0.5, 10, level=95)


# --------------------------------------------------------------------------- bh_correct
def test_bh_hand_computed():
    p = [0.01, 0.04, 0.03, 0.005, 0.2, np.nan, 0.04]
    # m = 6 finite values; sorted with ranks i and p * m / i:
    #   0.005 (1): 0.005*6/1 = 0.030     0.01 (2): 0.01*6/2 = 0.030
    #   0.03  (3): 0.03*6/3  = 0.060     0.04 (4): 0.04*6/4 = 0.060
    #   0.04  (5): 0.04*6/5  = 0.048     0.2  (6): 0.2*6/6  = 0.200
    # running minimum from the largest rank down: 0.2, 0.048, 0.048, 0.048, 0.03, 0.03
    expected = [0.03, 0.048, 0.048, 0.03, 0.2, np.nan, 0.048]
    np.testing.assert_allclose(bh_correct(p), expected, rtol=1e-12)
    # R: p.adjust(c(0.01, 0.04, 0.03, 0.005, 0.2, NA, 0.04), "BH")
    #    -> 0.03 0.048 0.048 0.03 0.2 NA 0.048
    np.testing.assert_allclose(bh_correct(p), [0.03, 0.048, 0.048, 0.03, 0.2, np.nan, 0.048])


def test_bh_caps_at_one_and_handles_empty():
    # 0.9 * 2 / 1 = 1.8 and 0.95 * 2 / 2 = 0.95: min(0.95, 1.8) = 0.95 for both
    np.testing.assert_allclose(bh_correct([0.95, 0.9]), [0.95, 0.95])
    # a single p of 0.7 with m = 1 stays 0.7; 0.6 * 3 / 1 = 1.8 is capped by the running min
    np.testing.assert_allclose(bh_correct([0.6, 0.7, 0.8]), [0.8, 0.8, 0.8])
    assert bh_correct([]).shape == (0,)
    assert np.isnan(bh_correct([np.nan, np.nan])).all()


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.one_of(st.floats(0.0, 1.0, allow_nan=False), st.just(float("nan"))),
        min_size=1,
        max_size=30,
    )
)
def test_bh_matches_statsmodels(p_list):
    p = np.array(p_list)
    adjusted = bh_correct(p)
    finite = np.isfinite(p)
    assert np.array_equal(np.isnan(adjusted), ~finite)
    if finite.any():
        reference = multipletests(p[finite], method="fdr_bh")[1]
        np.testing.assert_allclose(adjusted[finite], reference, rtol=1e-12, atol=1e-15)
        chosen, raw = adjusted[finite], p[finite]
        order = np.argsort(raw, kind="stable")
        assert np.all(np.diff(chosen[order]) >= -1e-15)  # monotone in p
        assert np.all(chosen >= raw - 1e-15) and np.all(chosen <= 1.0)


def test_bh_rejects_out_of_range():
    with pytest.raises(AnalysisError):
        bh_correct([0.5, 1.2])
    with pytest.raises(AnalysisError):
        bh_correct([0.5, -0.1])
    with pytest.raises(AnalysisError):
        bh_correct([0.5, np.inf])


# --------------------------------------------------------------------------- study 1 table
def _study1_table(rng: np.random.Generator) -> pd.DataFrame:
    """Two repetitions per participant, model and trajectory; D-models better at 1 Hz."""
    rows = []
    dynamic_gain = {"sine_0.1Hz": 0.0, "sine_1.0Hz": 0.15}
    for p in range(1, 9):
        base = 0.2 + 0.03 * rng.standard_normal()
        for trajectory, gain in dynamic_gain.items():
            for model in ("S1", "S2", "S3", "D1", "D2", "D3"):
                for trial in (1, 2):
                    nrmse = base + (0.0 if model.startswith("S") else -gain)
                    nrmse += 0.02 * rng.standard_normal()
                    lag = 0.05 + 0.01 * rng.standard_normal()
                    rows.append(
                        {
                            "study": "study1",
                            "participant": f"P{p:02d}",
                            "session": "ses-1",
                            "block": "ff",
                            "trajectory": trajectory,
                            "condition": model,
                            "trial": trial,
                            "simulated": True,
                            "nrmse": nrmse,
                            "lag_norm": lag,
                        }
                    )
    table = pd.DataFrame(rows)
    # large-pouch style trajectory with only S3 and D3; participant P01 lacks D3
    extra = table.loc[
        (table["trajectory"] == "sine_1.0Hz") & table["condition"].isin(["S3", "D3"])
    ].copy()
    extra["trajectory"] = "sine_2.0Hz"
    extra = extra.loc[~((extra["participant"] == "P01") & (extra["condition"] == "D3"))]
    # study 2 rows must be ignored
    study2 = table.iloc[:4].copy()
    study2["condition"] = "static"
    return pd.concat([table, extra, study2], ignore_index=True)


def _expected_row(table: pd.DataFrame, trajectory: str, metric: str, s: str, d: str) -> dict:
    """Independent reference: per-participant means by hand, then scipy."""
    at = table[(table["trajectory"] == trajectory)]
    means = {}
    for model in (s, d):
        sub = at[at["condition"] == model]
        means[model] = {pid: grp[metric].mean() for pid, grp in sub.groupby("participant")}
    common = sorted(set(means[s]) & set(means[d]))
    x = np.array([means[s][pid] for pid in common])
    y = np.array([means[d][pid] for pid in common])
    normal = sps.shapiro(x - y).pvalue >= 0.05
    ref = sps.ttest_rel(x, y) if normal else sps.wilcoxon(x, y)
    return {"n": len(common), "p": ref.pvalue, "stat": ref.statistic, "normal": normal, "x": x, "y": y}


def test_study1_table_against_scipy_and_statsmodels():
    table = _study1_table(np.random.default_rng(5))
    result = study1_paired_tests(table)
    assert tuple(result.columns) == STUDY1_COLUMNS
    assert all(c in COLUMN_MEANING for c in result.columns)
    # deterministic order: trajectory (paper order), metric, pair
    keys = list(zip(result["trajectory"], result["metric"], result["pair"], strict=True))
    expected_keys = [
        (t, m, pair)
        for t in ("sine_0.1Hz", "sine_1.0Hz")
        for m in METRICS_STUDY1
        for pair in ("S1-D1", "S2-D2", "S3-D3")
    ] + [("sine_2.0Hz", m, "S3-D3") for m in METRICS_STUDY1]
    assert keys == expected_keys
    for trajectory in ("sine_0.1Hz", "sine_1.0Hz", "sine_2.0Hz"):
        for metric in METRICS_STUDY1:
            family = result[(result["trajectory"] == trajectory) & (result["metric"] == metric)]
            for _, row in family.iterrows():
                ref = _expected_row(
                    table, trajectory, metric, row["static_model"], row["dynamic_model"]
                )
                assert row["n"] == ref["n"]
                assert row["test"] == ("paired_t" if ref["normal"] else "wilcoxon")
                assert row["p_unc"] == pytest.approx(ref["p"], rel=1e-10)
                assert row["statistic"] == pytest.approx(ref["stat"], rel=1e-10)
                assert row["mean_static"] == pytest.approx(ref["x"].mean(), rel=1e-12)
                diff = ref["x"] - ref["y"]
                assert row["cohens_dz"] == pytest.approx(diff.mean() / diff.std(ddof=1), rel=1e-10)
                assert row["dz_ci_low"] < row["cohens_dz"] < row["dz_ci_high"]
            reference_bh = multipletests(family["p_unc"].to_numpy(), method="fdr_bh")[1]
            np.testing.assert_allclose(family["p_bh"].to_numpy(), reference_bh, rtol=1e-12)
            assert (family["significant"] == (family["p_bh"] < 0.05)).all()
    # the dynamic models were made better at 1 Hz: NRMSE differences detected
    fast = result[(result["trajectory"] == "sine_1.0Hz") & (result["metric"] == "nrmse")]
    assert fast["significant"].all()
    only_s3 = result[(result["trajectory"] == "sine_2.0Hz") & (result["metric"] == "nrmse")].iloc[0]
    assert only_s3["n"] == 7 and only_s3["n_dropped"] == 1
    assert only_s3["p_bh"] == only_s3["p_unc"]  # a family of one


def test_study1_degenerate_pair_reported_not_raised():
    table = _study1_table(np.random.default_rng(6))
    # only two participants have D1 data at 0.1 Hz
    drop = (table["condition"] == "D1") & (table["trajectory"] == "sine_0.1Hz")
    drop &= ~table["participant"].isin(["P01", "P02"])
    table.loc[drop, "nrmse"] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("error", DegenerateInputWarning)
        result = study1_paired_tests(table)
    row = result[
        (result["trajectory"] == "sine_0.1Hz")
        & (result["metric"] == "nrmse")
        & (result["pair"] == "S1-D1")
    ].iloc[0]
    assert row["test"] == "none" and row["n"] == 2 and row["n_dropped"] == 6
    assert "fewer than 3" in row["reason"] and np.isnan(row["p_bh"]) and not row["significant"]
    others = result[
        (result["trajectory"] == "sine_0.1Hz")
        & (result["metric"] == "nrmse")
        & (result["pair"] != "S1-D1")
    ]
    # BH over the two remaining p-values only
    np.testing.assert_allclose(
        others["p_bh"], multipletests(others["p_unc"], method="fdr_bh")[1], rtol=1e-12
    )


def test_study1_missing_column_raises():
    table = _study1_table(np.random.default_rng(7)).drop(columns=["lag_norm"])
    with pytest.raises(AnalysisError, match="lag_norm"):
        study1_paired_tests(table)


def test_study1_empty_table_has_columns():
    empty = pd.DataFrame(columns=["participant", "trajectory", "condition", *METRICS_STUDY1])
    result = study1_paired_tests(empty)
    assert result.empty and tuple(result.columns) == STUDY1_COLUMNS
