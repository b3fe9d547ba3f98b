"""Satterthwaite t tests of the study 2 mixed models (Section V-A), verified against R lmerTest.

Reference values: tests/analysis/r/lmertest_reference.csv, written by
tests/analysis/r/lmertest_reference.R (R 4.2.2, lme4 1.1-31, lmerTest 3.1-3)
from the checked-in data sets (generate_lmm_data.py): balanced additive and
interaction sets, a singular (boundary) set and an unbalanced set with
unequal trials per participant and condition and empty participant x
condition cells. Each row of the CSV carries the exact R call in its
``r_call`` column:

- coefficients: ``summary(lmer(y ~ <terms> + (1 | participant), REML =
  TRUE))$coefficients`` (Satterthwaite df), CI from ``contest1D(m, L,
  ddf = "Satterthwaite", confint = TRUE)`` with the unit vector L;
- contrasts: ``contest1D(m, L, ddf = "Satterthwaite", confint = TRUE)``
  with ``L = x(a, mean(trial)) - x(b, mean(trial))``.

Acceptance: estimate, SE, df, t, p and CI agree to 1e-4 relative.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from analysis.errors import AnalysisError
from analysis.lmm_fit import design_row, fit_lmm, fixed_effects, reference_test
from analysis.mixed import fit_selected_lmm
from analysis.satterthwaite import Satterthwaite

R_DIR = Path(__file__).resolve().parent / "r"
RTOL = 1e-4
KINDS = {
    "interaction": {"trial": True, "interaction": True},
    "additive": {"trial": True, "interaction": False},
    "condition": {"trial": False, "interaction": False},
}
R_REFERENCE = pd.read_csv(R_DIR / "lmertest_reference.csv", comment="#")
CASES = sorted({(d, m) for d, m in zip(R_REFERENCE["data_set"], R_REFERENCE["model"], strict=True)})


def _load(name: str) -> pd.DataFrame:
    return pd.read_csv(R_DIR / name)


def _reference(data_set: str, model: str, what: str) -> pd.DataFrame:
    rows = R_REFERENCE[
        (R_REFERENCE["data_set"] == data_set)
        & (R_REFERENCE["model"] == model)
        & (R_REFERENCE["what"] == what)
    ]
    assert len(rows) > 0
    return rows


def _assert_matches(got: dict, expected: pd.Series) -> None:
    """One test result against one lmerTest row (the R call is in the message)."""
    where = f"{expected['term']}: {expected['r_call']}"
    for ours, theirs in (("estimate", "estimate"), ("se", "se"), ("df", "df"),
                         ("statistic", "t"), ("p_unc", "p")):
        assert got[ours] == pytest.approx(expected[theirs], rel=RTOL), f"{ours} of {where}"
    for end in ("ci_low", "ci_high"):
        assert got[end] == pytest.approx(expected[end], rel=RTOL, abs=RTOL * expected["se"]), where
    assert got["inference"] == "satterthwaite"


def test_reference_covers_the_required_data_sets():
    assert sorted({d for d, _ in CASES}) == [
        "lmm_additive.csv", "lmm_interaction.csv", "lmm_singular.csv", "lmm_unbalanced.csv"
    ]
    assert {m for _, m in CASES} == set(KINDS)
    # the unbalanced set is unbalanced: unequal cells and empty participant x condition cells
    counts = _load("lmm_unbalanced.csv").groupby(["participant", "condition"]).size().unstack()
    assert counts.isna().any().any() and counts.stack().nunique() > 1


@pytest.mark.parametrize(("data_set", "model"), CASES)
def test_fixed_effects_match_lmertest(data_set, model):
    fit = fit_lmm(_load(data_set), "y", **KINDS[model])
    expected = _reference(data_set, model, "coefficient").set_index("term", drop=False)
    assert fit.singular == bool(expected["boundary"].iloc[0])
    table = fit.fixed_effects().set_index("term")
    assert sorted(table.index) == sorted(expected.index)
    for term, row in expected.iterrows():
        _assert_matches(table.loc[term].to_dict(), row)


@pytest.mark.parametrize(("data_set", "model"), CASES)
def test_contrasts_match_lmertest(data_set, model):
    data = _load(data_set)
    fit = fit_lmm(data, "y", **KINDS[model])
    names, _ = fixed_effects(fit.result)
    trial_ref = float(data["trial"].mean())
    expected = _reference(data_set, model, "contrast")
    assert expected["trial_ref"].iloc[0] == pytest.approx(trial_ref, rel=1e-12)
    for _, row in expected.iterrows():
        a, b = row["term"].split(" - ")
        weights = design_row(names, a, trial_ref) - design_row(names, b, trial_ref)
        _assert_matches(fit.test(weights), row)


@pytest.mark.parametrize("data_set", sorted({d for d, _ in CASES}))
def test_selected_model_contrasts_match_lmertest(data_set):
    """The contrast table of the selection path (LMMSelection.contrasts) gives lmerTest's values."""
    selection = fit_selected_lmm(_load(data_set), "y")
    expected = _reference(data_set, selection.final_kind, "contrast")
    pairs = [tuple(label.split(" - ")) for label in expected["term"]]
    table = selection.contrasts(pairs).set_index("contrast")
    for _, row in expected.iterrows():
        _assert_matches(table.loc[row["term"]].to_dict(), row)
    slope = selection.trial_slope
    if slope is not None:
        coefficient = _reference(data_set, selection.final_kind, "coefficient")
        trial = coefficient[coefficient["term"] == "trial"].iloc[0]
        assert slope["df"] == pytest.approx(trial["df"], rel=RTOL)
        assert slope["p"] == pytest.approx(trial["p"], rel=RTOL)


def test_unbalanced_df_differ_between_contrasts():
    """Unbalanced data: each contrast gets its own df (a single residual df would be wrong)."""
    rows = _reference("lmm_unbalanced.csv", "additive", "contrast")
    assert rows["df"].nunique() == len(rows)


# --------------------------------------------------------------------------- closed forms
def _balanced(seed: int, n_participants: int = 6, n_trials: int = 3) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(n_participants):
        intercept = 1.5 * rng.standard_normal()
        for condition, effect in (("none", 0.0), ("static", -1.0), ("dynamic", -0.4)):
            for trial in range(1, n_trials + 1):
                rows.append((f"P{p}", condition, trial, 5 + intercept + effect + rng.standard_normal()))
    return pd.DataFrame(rows, columns=["participant", "condition", "trial", "y"])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_balanced_design_gives_anova_df(seed):
    """Balanced one-way within-participant design, interior REML fit (= ANOVA estimates; 1e-7:
    the precision of the fitted variances):
    a within-participant contrast has the error df n - N - (k - 1) and the grand mean N - 1."""
    data = _balanced(seed)
    fit = fit_lmm(data, "y", trial=False)
    assert not fit.singular
    n, n_participants, k = len(data), data["participant"].nunique(), 3
    names, _ = fixed_effects(fit.result)
    within = design_row(names, "static", 0.0) - design_row(names, "none", 0.0)
    grand_mean = np.mean([design_row(names, c, 0.0) for c in ("none", "static", "dynamic")], axis=0)
    assert fit.satterthwaite.df(within) == pytest.approx(n - n_participants - (k - 1), rel=1e-7)
    assert fit.satterthwaite.df(grand_mean) == pytest.approx(n_participants - 1, rel=1e-7)


def test_boundary_fit_gives_residual_df():
    """Singular fit: tau^2 held at 0, every df is n - p (lmerTest: 48, 50, 51 on lmm_singular.csv)."""
    data = _load("lmm_singular.csv")
    for model, kwargs in KINDS.items():
        fit = fit_lmm(data, "y", **kwargs)
        assert fit.singular
        table = fit.fixed_effects()
        p = len(table)
        np.testing.assert_allclose(table["df"], len(data) - p, rtol=1e-12, err_msg=model)


def test_satterthwaite_matches_numerical_derivatives():
    """Analytic gradient and information against finite differences of f and of the REML
    log-likelihood written densely (an independent check of the algebra)."""
    data = _load("lmm_unbalanced.csv")
    fit = fit_lmm(data, "y", trial=True)
    model = fit.result.model
    x, y, groups = model.exog, model.endog, np.asarray(model.groups)
    z = (groups[:, None] == np.unique(groups)[None, :]).astype(float)
    s2, t2 = fit.result.scale, float(np.asarray(fit.result.cov_re)[0, 0])
    weights = np.linspace(-1.0, 1.0, x.shape[1])

    def f(phi):
        v = phi[0] * np.eye(len(y)) + phi[1] * z @ z.T
        return weights @ np.linalg.inv(x.T @ np.linalg.solve(v, x)) @ weights

    def reml(phi):
        v = phi[0] * np.eye(len(y)) + phi[1] * z @ z.T
        vinv = np.linalg.inv(v)
        c = np.linalg.inv(x.T @ vinv @ x)
        r = y - x @ c @ x.T @ vinv @ y
        return -0.5 * (np.linalg.slogdet(v)[1] + np.linalg.slogdet(x.T @ vinv @ x)[1] + r @ vinv @ r)

    sw = Satterthwaite(x, y, groups, s2, t2)
    phi = np.array([s2, t2])
    h = 1e-5 * phi
    grad = [(f(phi + h[k] * np.eye(2)[k]) - f(phi - h[k] * np.eye(2)[k])) / (2 * h[k]) for k in range(2)]
    np.testing.assert_allclose(sw.gradient(weights), grad, rtol=1e-6)
    h = 5e-4 * phi  # second differences: truncation O(h^2) against round-off O(eps / h^2)
    hess = np.empty((2, 2))
    for k in range(2):
        for m in range(2):
            ek, em = h[k] * np.eye(2)[k], h[m] * np.eye(2)[m]
            hess[k, m] = (reml(phi + ek + em) - reml(phi + ek - em) - reml(phi - ek + em)
                          + reml(phi - ek - em)) / (4 * h[k] * h[m])
    np.testing.assert_allclose(sw.information, -hess, rtol=1e-5, atol=1e-6 * np.abs(hess).max())
    assert sw.variance(weights) == pytest.approx(f(phi), rel=1e-10)


# --------------------------------------------------------------------------- wald option, errors
def test_wald_option_uses_the_normal_reference():
    data = _load("lmm_unbalanced.csv")
    fit = fit_lmm(data, "y", trial=True)
    sat = fit.fixed_effects("satterthwaite").set_index("term")
    wald = fit.fixed_effects("wald").set_index("term")
    np.testing.assert_allclose(wald["estimate"], sat["estimate"], rtol=1e-12)
    np.testing.assert_allclose(wald["se"], sat["se"], rtol=1e-12)
    assert np.isinf(wald["df"]).all() and (wald["inference"] == "wald").all()
    z = wald["estimate"] / wald["se"]
    np.testing.assert_allclose(wald["p_unc"], 2 * sps.norm.sf(np.abs(z)), rtol=1e-10)
    np.testing.assert_allclose(wald["ci_high"] - wald["estimate"], sps.norm.ppf(0.975) * wald["se"], rtol=1e-10)
    # same estimate, heavier tails: Satterthwaite p-values are larger
    assert (sat["p_unc"] > wald["p_unc"]).all()
    # R: z = Estimate / Std. Error of summary(lmer(y ~ condition + trial + (1 | participant))),
    # p = 2 * pnorm(-|z|)
    r = _reference("lmm_unbalanced.csv", "additive", "coefficient").set_index("term")
    z_r = r["estimate"] / r["se"]
    np.testing.assert_allclose(wald.loc[r.index, "statistic"], z_r, rtol=RTOL)
    np.testing.assert_allclose(wald.loc[r.index, "p_unc"], 2 * sps.norm.sf(np.abs(z_r)), rtol=RTOL)


def test_unknown_inference_raises():
    data = _load("lmm_additive.csv")
    fit = fit_lmm(data, "y")
    with pytest.raises(AnalysisError, match="inference must be one of satterthwaite, wald"):
        fit.fixed_effects("kenward-roger")
    with pytest.raises(AnalysisError, match="inference"):
        fit.test(np.ones(5), "z")
    with pytest.raises(AnalysisError, match="inference"):
        fit_selected_lmm(data, "y", inference="normal")


def test_reference_test_degenerate_and_floor():
    assert np.isnan(reference_test(1.0, 0.0, 10.0)["p_unc"])
    assert np.isnan(reference_test(1.0, 1.0, np.nan)["ci_low"])
    assert reference_test(100.0, 1.0, np.inf)["p_unc"] == np.finfo(float).tiny
    out = reference_test(2.0, 0.5, 7.0)
    assert out["p_unc"] == pytest.approx(2 * sps.t.sf(4.0, 7.0), rel=1e-12)
    assert out["ci_low"] == pytest.approx(2.0 - sps.t.ppf(0.975, 7.0) * 0.5, rel=1e-12)


def test_satterthwaite_rejects_bad_input():
    x = np.ones((6, 1))
    with pytest.raises(AnalysisError, match="residual variance"):
        Satterthwaite(x, np.arange(6.0), np.repeat([0, 1, 2], 2), 0.0, 1.0)
    sw = Satterthwaite(x, np.arange(6.0), np.repeat([0, 1, 2], 2), 1.0, 0.5)
    with pytest.raises(AnalysisError, match="contrast needs 1 weights"):
        sw.df([1.0, 0.0])


def test_ml_fit_allows_wald_only():
    fit = fit_lmm(_load("lmm_additive.csv"), "y", reml=False)
    with pytest.raises(AnalysisError, match="REML fits only"):
        fit.fixed_effects()
    wald = fit.fixed_effects("wald")
    assert np.isinf(wald["df"]).all() and wald["se"].gt(0).all()


def test_a_participant_sd_thousands_of_residual_sds_matches_lmertest():
    """Review: the variance-ratio search stopped at theta = 1000 (R: 5120) and the information of
    the two variances (1e16 against 10) lost the participants' one as "zero": intercept df 2e16 and
    p 1e-323 against lmerTest's 7.08 and 4e-9. The likelihood is flat to 1e-12 near the optimum, so
    both optimisers stop within about 1e-4 of each other in theta: tolerances to match.
    R: tests/analysis/r/lmm_huge_theta_reference.R, lmer(y ~ condition + trial + (1 | participant))."""
    fit = fit_lmm(_load("lmm_huge_theta.csv"), "y", trial=True)
    assert fit.error is None
    assert fit.theta == pytest.approx(5120.11281984, rel=2e-4)
    table = fit.fixed_effects().set_index("term")
    r_values = {  # estimate, SE, Satterthwaite df, p
        "(Intercept)": (10.426777845192, 3.05318821956e-01, 7.0788425860, 4.04664371090e-09),
        "conditionstatic": (-1.500114333333, 4.86887224391e-05, 61.0006929003, 4.43870115109e-221),
        "trial": (-0.200057270833, 2.43443612196e-05, 61.0006929034, 4.54971482047e-186),
    }
    for term, (estimate, se, df, p) in r_values.items():
        row = table.loc[term]
        assert row["estimate"] == pytest.approx(estimate, rel=1e-6), term
        assert row["se"] == pytest.approx(se, rel=2e-4), term
        assert row["df"] == pytest.approx(df, rel=2e-2), term
        assert np.log10(row["p_unc"]) == pytest.approx(np.log10(p), rel=2e-2), term
