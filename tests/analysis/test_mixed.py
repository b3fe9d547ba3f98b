"""Tests of analysis.mixed and analysis.lmm_fit (Section V-A), verified against R lme4.

Reference values come from tests/analysis/r/lmm_reference.R (R 4, lme4
1.1-31) run on the checked-in CSVs in tests/analysis/r/ (written once by
generate_lmm_data.py). The R call is written above each block of values.
The acceptance tolerance is 1e-4 relative; the fits agree far closer, so the
tests check 1e-6.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from statsmodels.stats.multitest import multipletests

from analysis.columns import (
    COLUMN_MEANING,
    FIXED_EFFECT_COLUMNS,
    METRICS_STUDY2,
    STUDY2_CONTRAST_COLUMNS,
    STUDY2_CONTRASTS,
    STUDY2_MODEL_COLUMNS,
    contrast_label,
)
from analysis.errors import AnalysisError
from analysis.lmm_fit import P_FLOOR, _Profile, fit_lmm, reference_test
from analysis.mixed import fit_selected_lmm, study2_tables

R_DIR = Path(__file__).resolve().parent / "r"
RTOL = 1e-6


def _load(name: str) -> pd.DataFrame:
    return pd.read_csv(R_DIR / name)


# lmer(y ~ condition * trial + (1 | participant), REML = TRUE) and friends,
# condition = factor(levels = c("none", "static", "dynamic", "dynamic_nolpv"))
# {data set: {model: {term: (estimate, se)}}}
R_REML = {
    "lmm_additive.csv": {
        # lmer(y ~ condition * trial + (1 | participant), data = d, REML = TRUE)
        "interaction": {
            "(Intercept)": (9.638666667, 0.8174473647),
            "conditionstatic": (-3.2348375, 0.7105992496),
            "conditiondynamic": (-4.1697875, 0.7105992496),
            "conditiondynamic_nolpv": (0.7658333333, 0.7105992496),
            "trial": (-0.7767875, 0.2325982036),
            "conditionstatic:trial": (0.23148125, 0.3289435341),
            "conditiondynamic:trial": (0.07533125, 0.3289435341),
            "conditiondynamic_nolpv:trial": (0.14678125, 0.3289435341),
        },
        # lmer(y ~ condition + trial + (1 | participant), data = d, REML = TRUE)
        "additive": {
            "(Intercept)": (9.411869792, 0.7096058746),
            "conditionstatic": (-2.771875, 0.2646237866),
            "conditiondynamic": (-4.019125, 0.2646237866),
            "conditiondynamic_nolpv": (1.059395833, 0.2646237866),
            "trial": (-0.6633890625, 0.1145854608),
        },
        # lmer(y ~ condition + (1 | participant), data = d, REML = TRUE)
        "condition": {
            "(Intercept)": (8.085091667, 0.6790193183),
            "conditionstatic": (-2.771875, 0.311151241),
            "conditiondynamic": (-4.019125, 0.311151241),
            "conditiondynamic_nolpv": (1.059395833, 0.311151241),
        },
    },
    "lmm_interaction.csv": {
        "interaction": {
            "(Intercept)": (10.03585, 0.5565638387),
            "conditionstatic": (-2.56651875, 0.4503466382),
            "conditiondynamic": (-3.44036875, 0.4503466382),
            "trial": (-0.084415, 0.116279002),
            "conditionstatic:trial": (-0.79639875, 0.1644433416),
            "conditiondynamic:trial": (0.92451875, 0.1644433416),
        },
        "additive": {
            "(Intercept)": (9.929083333, 0.5508208578),
            "conditionstatic": (-4.557515625, 0.2768383067),
            "conditiondynamic": (-1.129071875, 0.2768383067),
            "trial": (-0.04170833333, 0.1010870569),
        },
        "condition": {
            "(Intercept)": (9.8248125, 0.4891737245),
            "conditionstatic": (-4.557515625, 0.2754995454),
            "conditiondynamic": (-1.129071875, 0.2754995454),
        },
    },
    # every fit here: "boundary (singular) fit", isSingular(m) == TRUE
    "lmm_singular.csv": {
        "interaction": {
            "(Intercept)": (9.781294444, 0.4774296593),
            "conditionstatic": (-1.586933333, 0.6751874993),
            "conditiondynamic": (-2.223466667, 0.6751874993),
            "trial": (0.208275, 0.2210069874),
            "conditionstatic:trial": (0.09253333333, 0.312551079),
            "conditiondynamic:trial": (0.0159, 0.312551079),
        },
        "additive": {
            "(Intercept)": (9.709005556, 0.3065558489),
            "conditionstatic": (-1.401866667, 0.2503018025),
            "conditiondynamic": (-2.191666667, 0.2503018025),
            "trial": (0.2444194444, 0.1251509013),
        },
        "condition": {
            "(Intercept)": (10.19784444, 0.1818077275),
            "conditionstatic": (-1.401866667, 0.2571149539),
            "conditiondynamic": (-2.191666667, 0.2571149539),
        },
    },
}

# as.data.frame(VarCorr(m))$vcov of the REML fits: (participant, residual)
R_REML_VARIANCES = {
    ("lmm_additive.csv", "interaction"): (3.325956379, 0.8656307888),
    ("lmm_additive.csv", "additive"): (3.328066494, 0.8403089812),
    ("lmm_additive.csv", "condition"): (3.301277498, 1.161781137),
    ("lmm_interaction.csv", "interaction"): (1.666858074, 0.5408322521),
    ("lmm_interaction.csv", "additive"): (1.609741494, 1.226231169),
    ("lmm_interaction.csv", "condition"): (1.610727464, 1.214399992),
    ("lmm_singular.csv", "interaction"): (0.0, 0.5861290619),
    ("lmm_singular.csv", "additive"): (0.0, 0.5638589311),
    ("lmm_singular.csv", "condition"): (0.0, 0.5949728958),
}

# logLik(update(m, REML = FALSE)) for the three models of each data set
R_ML_LOGLIK = {
    ("lmm_additive.csv", "interaction"): -140.5203406,
    ("lmm_additive.csv", "additive"): -140.8142089,
    ("lmm_additive.csv", "condition"): -155.5882815,
    ("lmm_interaction.csv", "interaction"): -118.1558175,
    ("lmm_interaction.csv", "additive"): -155.2215117,
    ("lmm_interaction.csv", "condition"): -155.3095464,
    ("lmm_singular.csv", "interaction"): -59.0187265,
    ("lmm_singular.csv", "additive"): -59.0750508,
    ("lmm_singular.csv", "condition"): -61.05993907,
}

# anova(m_add, m_full) and anova(m_cond, m_add) (refit = TRUE: ML): (Chisq, Df, Pr(>Chisq))
R_ANOVA = {
    "lmm_additive.csv": {
        "interaction": (0.5877366427, 3, 0.8992339604),
        "trial": (29.54814516, 1, 5.454482642e-08),
    },
    "lmm_interaction.csv": {
        "interaction": (74.13138846, 2, 7.99049212e-17),
        "trial": (0.1760693557, 1, 0.6747731648),
    },
    "lmm_singular.csv": {
        "interaction": (0.1126485919, 2, 0.9452325511),
        "trial": (3.969776551, 1, 0.04632391921),
    },
}

_KINDS = {
    "interaction": {"trial": True, "interaction": True},
    "additive": {"trial": True, "interaction": False},
    "condition": {"trial": False, "interaction": False},
}
_CASES = [(name, kind) for name in R_REML for kind in _KINDS]


@pytest.mark.parametrize(("name", "kind"), _CASES)
def test_reml_fixed_effects_match_lme4(name, kind):
    fit = fit_lmm(_load(name), "y", reml=True, **_KINDS[kind])
    assert fit.error is None and fit.converged
    table = fit.fixed_effects().set_index("term")
    assert tuple(fit.fixed_effects().columns) == FIXED_EFFECT_COLUMNS
    expected = R_REML[name][kind]
    assert sorted(table.index) == sorted(expected)
    for term, (estimate, se) in expected.items():
        assert table.loc[term, "estimate"] == pytest.approx(estimate, rel=RTOL), term
        assert table.loc[term, "se"] == pytest.approx(se, rel=RTOL), term
    var_participant, var_residual = R_REML_VARIANCES[(name, kind)]
    assert fit.result.scale == pytest.approx(var_residual, rel=RTOL)
    cov_re = float(np.asarray(fit.result.cov_re)[0, 0])
    if var_participant == 0.0:
        assert fit.singular and cov_re < 1e-8 * var_residual
        assert any("singular fit" in w for w in fit.warnings)
        # what the tables report: lme4's 0 at the boundary, not statsmodels' floor (review: 4e-11)
        assert fit.participant_variance < 1e-15 * var_residual
    else:
        assert not fit.singular
        assert cov_re == pytest.approx(var_participant, rel=RTOL)
        assert fit.participant_variance == cov_re


@pytest.mark.parametrize(("name", "kind"), _CASES)
def test_ml_loglik_matches_lme4(name, kind):
    fit = fit_lmm(_load(name), "y", reml=False, **_KINDS[kind])
    # R: as.numeric(logLik(update(m, REML = FALSE)))
    assert fit.llf == pytest.approx(R_ML_LOGLIK[(name, kind)], rel=1e-8)


@pytest.mark.parametrize("name", list(R_ANOVA))
def test_selection_lrt_matches_anova(name):
    selection = fit_selected_lmm(_load(name), "y")
    steps = {s["step"]: s for s in selection.steps}
    # R: anova(m_add, m_full) -> Chisq, Df, Pr(>Chisq)
    statistic, df, p = R_ANOVA[name]["interaction"]
    assert steps["interaction"]["statistic"] == pytest.approx(statistic, rel=1e-6)
    assert steps["interaction"]["df"] == df
    assert steps["interaction"]["p"] == pytest.approx(p, rel=1e-6)
    if p < 0.05:
        assert steps["interaction"]["decision"] == "kept" and "trial" not in steps
        assert selection.final_formula == "y ~ condition * trial + (1 | participant)"
        return
    assert steps["interaction"]["decision"] == "dropped"
    # R: anova(m_cond, m_add)
    statistic, df, p = R_ANOVA[name]["trial"]
    assert steps["trial"]["statistic"] == pytest.approx(statistic, rel=1e-6)
    assert steps["trial"]["df"] == df
    assert steps["trial"]["p"] == pytest.approx(p, rel=1e-6)
    expected_kind = "additive" if p < 0.05 else "condition"
    assert steps["trial"]["decision"] == ("kept" if p < 0.05 else "dropped")
    assert selection.final_kind == expected_kind
    # the final model is the REML fit lme4 gives for that formula
    table = selection.fixed_effects().set_index("term")
    for term, (estimate, se) in R_REML[name][expected_kind].items():
        assert table.loc[term, "estimate"] == pytest.approx(estimate, rel=RTOL)
        assert table.loc[term, "se"] == pytest.approx(se, rel=RTOL)
    assert selection.result.method == "REML"


# Contrasts at the mean trial number: R refits with trial_c = trial - mean(trial)
# (lmm_reference.R, "contrasts" section); ref=none gives "<level> - none" and the
# intercept is the predicted mean of none; relevel(condition, "static") gives
# "dynamic - static". z = estimate / se, p = 2 * pnorm(-|z|): the inference="wald"
# option (the Satterthwaite default is checked against lmerTest in test_satterthwaite.py).
R_CONTRASTS = {
    # lmer(y ~ condition + trial_c + (1 | participant), REML = TRUE), trial_c = trial - 2
    "lmm_additive.csv": {
        "none_mean": 8.085091667,
        "static - none": (-2.771875, 0.2646237866, -10.47477642, 1.128038389e-25),
        "dynamic - none": (-4.019125, 0.2646237866, -15.18807153, 4.242173031e-52),
        "dynamic - static": (-1.24725, 0.2646237866, -4.713295112, 2.437427936e-06),
        "dynamic_nolpv - none": (1.059395833, 0.2646237866, 4.003403651, 6.243763627e-05),
    },
    # lmer(y ~ condition * trial_c + (1 | participant), REML = TRUE), trial_c = trial - 2.5
    "lmm_interaction.csv": {
        "none_mean": 9.8248125,
        "static - none": (-4.557515625, 0.183853245, -24.78887781, 1.181693849e-135),
        "dynamic - none": (-1.129071875, 0.183853245, -6.141158264, 8.192191066e-10),
        "dynamic - static": (3.42844375, 0.1838532452, 18.64771953, 1.317794889e-77),
    },
    # lmer(y ~ condition + trial_c + (1 | participant), REML = TRUE): singular
    "lmm_singular.csv": {
        "none_mean": 10.19784444,
        "static - none": (-1.401866667, 0.2503018025, -5.600705439, 2.134812339e-08),
        "dynamic - none": (-2.191666667, 0.2503018025, -8.756096219, 2.021291833e-18),
        "dynamic - static": (-0.7898, 0.2503018025, -3.155390781, 0.001602832648),
    },
}


@pytest.mark.parametrize("name", list(R_CONTRASTS))
def test_contrasts_match_lme4_centred_refit(name):
    selection = fit_selected_lmm(_load(name), "y", inference="wald")
    pairs = [tuple(k.split(" - ")) for k in R_CONTRASTS[name] if k != "none_mean"]
    contrasts = selection.contrasts(pairs).set_index("contrast")
    expected = R_CONTRASTS[name]
    assert sorted(contrasts.index) == sorted(k for k in expected if k != "none_mean")
    assert selection.none_mean_pred == pytest.approx(expected["none_mean"], rel=RTOL)
    for label, values in expected.items():
        if label == "none_mean":
            continue
        estimate, se, z, p = values
        row = contrasts.loc[label]
        assert row["estimate"] == pytest.approx(estimate, rel=RTOL)
        assert row["se"] == pytest.approx(se, rel=RTOL)
        assert row["statistic"] == pytest.approx(z, rel=RTOL)
        assert row["p_unc"] == pytest.approx(p, rel=1e-4)
        assert np.isinf(row["df"]) and row["inference"] == "wald"
        half = 1.959963984540054 * se  # R: qnorm(0.975) * se
        assert row["ci_low"] == pytest.approx(estimate - half, rel=RTOL)
        assert row["ci_high"] == pytest.approx(estimate + half, rel=RTOL)
        assert row["percent_change_vs_none"] == pytest.approx(
            100 * estimate / expected["none_mean"], rel=RTOL
        )
        assert row["note"] == ""
    # "dynamic - static" percent change is the difference of the two percent changes
    assert contrasts.loc["dynamic - static", "percent_change_vs_none"] == pytest.approx(
        contrasts.loc["dynamic - none", "percent_change_vs_none"]
        - contrasts.loc["static - none", "percent_change_vs_none"]
    )


def test_trial_slope_matches_lme4():
    selection = fit_selected_lmm(_load("lmm_additive.csv"), "y", inference="wald")
    slope = selection.trial_slope
    # R: lmer(y ~ condition + trial_c + (1 | participant)): trial_c estimate, se, 2 * pnorm(-|z|)
    assert slope["estimate"] == pytest.approx(-0.6633890625, rel=RTOL)
    assert slope["se"] == pytest.approx(0.1145854608, rel=RTOL)
    assert slope["p"] == pytest.approx(7.060895921e-09, rel=1e-4)
    dropped = fit_lmm(_load("lmm_interaction.csv"), "y", trial=False)
    assert "trial" not in set(dropped.fixed_effects()["term"])


def test_scale_free_singular_check():
    """Small-valued metrics (EMG fractions) are not flagged as boundary fits."""
    data = _load("lmm_additive.csv")
    small = data.assign(y=data["y"] * 1e-3)
    fit_small = fit_lmm(small, "y")
    fit_unit = fit_lmm(data, "y")
    assert not fit_small.singular and fit_small.warnings == []
    # equivariance: estimates and SEs scale with the response
    np.testing.assert_allclose(
        fit_small.fixed_effects()[["estimate", "se"]].to_numpy(),
        1e-3 * fit_unit.fixed_effects()[["estimate", "se"]].to_numpy(),
        rtol=1e-6,
    )


# --------------------------------------------------------------------------- degenerate cases
def test_too_few_participants_reported():
    data = _load("lmm_additive.csv")
    two = data[data["participant"].isin(["P01", "P02"])]
    selection = fit_selected_lmm(two, "y")
    assert not selection.fitted and selection.final_formula == ""
    assert selection.n_participants == 2
    assert any("too few participants (2 < 3)" in r for r in selection.reasons)
    contrasts = selection.contrasts()
    assert len(contrasts) == len(STUDY2_CONTRASTS) and contrasts["estimate"].isna().all()
    assert contrasts["note"].str.contains("too few participants").all()
    assert selection.trial_slope is None and selection.fixed_effects().empty


def test_missing_condition_level_reported():
    data = _load("lmm_additive.csv")
    data.loc[data["condition"] == "static", "y"] = np.nan
    selection = fit_selected_lmm(data, "y")
    assert selection.fitted
    assert "static" in selection.levels and "static" not in selection.levels_with_data
    assert any("condition level 'static' has no y data" in w for w in selection.warnings)
    contrasts = selection.contrasts().set_index("contrast")
    for label in ("static - none", "dynamic - static"):
        assert np.isnan(contrasts.loc[label, "estimate"])
        assert "'static' has no y data" in contrasts.loc[label, "note"]
    # the model is the one fitted without the static rows at all
    without = fit_selected_lmm(data[data["condition"] != "static"], "y")
    assert contrasts.loc["dynamic - none", "estimate"] == pytest.approx(
        without.contrasts().set_index("contrast").loc["dynamic - none", "estimate"], rel=1e-10
    )
    assert "conditionstatic" not in set(selection.fixed_effects()["term"])


def test_reference_level_without_data_reported():
    data = _load("lmm_additive.csv")
    data.loc[data["condition"] == "none", "y"] = np.nan
    selection = fit_selected_lmm(data, "y")
    assert not selection.fitted
    assert any("reference condition 'none' has no y data" in r for r in selection.reasons)


def test_single_trial_number_skips_trial_steps():
    data = _load("lmm_additive.csv")
    first = data[data["trial"] == 1]
    selection = fit_selected_lmm(first, "y")
    assert [s["decision"] for s in selection.steps] == ["not tested", "not tested"]
    assert all("rank-deficient" in s["reason"] for s in selection.steps)
    assert selection.final_kind == "condition" and selection.trial_slope is None
    direct = fit_lmm(first, "y", trial=False)
    np.testing.assert_allclose(
        selection.fixed_effects()["estimate"], direct.fixed_effects()["estimate"], rtol=1e-12
    )


def test_missing_column_raises():
    with pytest.raises(AnalysisError, match="trial"):
        fit_selected_lmm(_load("lmm_additive.csv").drop(columns=["trial"]), "y")


# --------------------------------------------------------------------------- study 2 tables
def _metrics_table() -> pd.DataFrame:
    """A study-2 metrics table built from the checked-in data sets.

    triangle_8dps: the additive set (four conditions incl. dynamic_nolpv) as
    torque, emg_FCU = torque / 100, tracking with static missing;
    triangle_40dps: the interaction set as torque, emg_FCU with only two
    participants; reaching: the singular set as finish_time_s. Study 1 rows
    are added and must be ignored.
    """
    frames = []
    base = _load("lmm_additive.csv")
    slow = pd.DataFrame(
        {
            "participant": base["participant"],
            "trajectory": "triangle_8dps",
            "condition": base["condition"],
            "trial": base["trial"],
            "torque_mean_abs_nm": base["y"],
            "emg_FCU": base["y"] / 100.0,
            "tracking_rmse_deg": np.where(base["condition"] == "static", np.nan, base["y"]),
        }
    )
    frames.append(slow)
    inter = _load("lmm_interaction.csv")
    frames.append(
        pd.DataFrame(
            {
                "participant": inter["participant"],
                "trajectory": "triangle_40dps",
                "condition": inter["condition"],
                "trial": inter["trial"],
                "torque_mean_abs_nm": inter["y"],
                "emg_FCU": np.where(inter["participant"].isin(["P01", "P02"]), inter["y"], np.nan),
            }
        )
    )
    sing = _load("lmm_singular.csv")
    frames.append(
        pd.DataFrame(
            {
                "participant": sing["participant"],
                "trajectory": "reaching",
                "condition": sing["condition"],
                "trial": sing["trial"],
                "finish_time_s": sing["y"],
            }
        )
    )
    frames.append(
        pd.DataFrame(
            {
                "participant": ["P01", "P01"],
                "trajectory": ["sine_1.0Hz", "sine_1.0Hz"],
                "condition": ["S1", "D1"],
                "trial": [1, 1],
                "nrmse": [0.3, 0.2],
            }
        )
    )
    table = pd.concat(frames, ignore_index=True)
    for column in METRICS_STUDY2:
        if column not in table:
            table[column] = np.nan
    table["study"] = "study2"
    return table


@pytest.fixture(scope="module")
def study2():
    return study2_tables(_metrics_table())


def test_study2_table_shape_and_order(study2):
    models, contrasts = study2
    assert tuple(models.columns) == STUDY2_MODEL_COLUMNS
    assert tuple(contrasts.columns) == STUDY2_CONTRAST_COLUMNS
    assert all(c in COLUMN_MEANING for c in (*models.columns, *contrasts.columns))
    # metric order of METRICS_STUDY2, then trajectory in paper order; all-NaN pairs skipped
    assert list(zip(models["metric"], models["trajectory"], strict=True)) == [
        ("torque_mean_abs_nm", "triangle_8dps"),
        ("torque_mean_abs_nm", "triangle_40dps"),
        ("emg_FCU", "triangle_8dps"),
        ("emg_FCU", "triangle_40dps"),
        ("tracking_rmse_deg", "triangle_8dps"),
        ("finish_time_s", "reaching"),
    ]
    slow = contrasts[
        (contrasts["metric"] == "torque_mean_abs_nm") & (contrasts["trajectory"] == "triangle_8dps")
    ]
    # every contrast of STUDY2_CONTRASTS in its order; those with dynamic_nolpv only where it ran
    assert list(slow["contrast"]) == [contrast_label(a, b) for a, b in STUDY2_CONTRASTS]
    assert {"static - none", "dynamic - none", "dynamic - static", "dynamic_nolpv - none"} <= set(
        slow["contrast"]
    )
    fast = contrasts[
        (contrasts["metric"] == "torque_mean_abs_nm")
        & (contrasts["trajectory"] == "triangle_40dps")
    ]
    assert list(fast["contrast"]) == [
        contrast_label(a, b) for a, b in STUDY2_CONTRASTS if "dynamic_nolpv" not in (a, b)
    ]


def test_study2_values_match_lme4(study2):
    models, contrasts = study2
    row = models[
        (models["metric"] == "torque_mean_abs_nm") & (models["trajectory"] == "triangle_8dps")
    ].iloc[0]
    assert row["final_formula"] == "torque_mean_abs_nm ~ condition + trial + (1 | participant)"
    # R: anova(m_add, m_full) and anova(m_cond, m_add) on lmm_additive.csv
    assert row["lrt_interaction_stat"] == pytest.approx(0.5877366427, rel=1e-6)
    assert row["lrt_interaction_df"] == 3
    assert row["lrt_trial_p"] == pytest.approx(5.454482642e-08, rel=1e-6)
    # R: trial coefficient of lmer(y ~ condition + trial + (1 | participant))
    assert row["trial_slope"] == pytest.approx(-0.6633890625, rel=RTOL)
    assert row["trial_slope_se"] == pytest.approx(0.1145854608, rel=RTOL)
    # R: as.data.frame(VarCorr(m_add))$vcov
    assert row["var_participant"] == pytest.approx(3.328066494, rel=RTOL)
    assert row["var_residual"] == pytest.approx(0.8403089812, rel=RTOL)
    assert row["n_participants"] == 8 and row["n_obs"] == 96
    assert bool(row["converged"]) and not bool(row["singular"])
    inter = models[
        (models["metric"] == "torque_mean_abs_nm") & (models["trajectory"] == "triangle_40dps")
    ].iloc[0]
    assert inter["final_formula"].endswith("condition * trial + (1 | participant)")
    assert np.isnan(inter["lrt_trial_stat"])  # not reached: the interaction was kept
    slow = contrasts[
        (contrasts["metric"] == "torque_mean_abs_nm") & (contrasts["trajectory"] == "triangle_8dps")
    ]
    slow = slow.set_index("contrast")
    # R: conditiondynamic of lmer(y ~ condition + trial_c + (1 | participant)), trial_c = trial - 2
    assert slow.loc["dynamic - none", "estimate"] == pytest.approx(-4.019125, rel=RTOL)
    assert slow.loc["dynamic - none", "percent_change_vs_none"] == pytest.approx(
        100 * -4.019125 / 8.085091667, rel=RTOL
    )


def test_study2_bh_per_metric_and_trajectory(study2):
    _, contrasts = study2
    for (metric, trajectory), group in contrasts.groupby(["metric", "trajectory"], sort=False):
        finite = group["p_unc"].notna().to_numpy()
        if finite.any():
            reference = multipletests(group["p_unc"].to_numpy()[finite], method="fdr_bh")[1]
            np.testing.assert_allclose(group["p_bh"].to_numpy()[finite], reference, rtol=1e-12)
        assert group["p_bh"].isna().to_numpy().tolist() == (~finite).tolist(), (metric, trajectory)
        assert (group["significant"] == (group["p_bh"] < 0.05)).all()


def test_study2_degenerate_cases_reported(study2):
    models, contrasts = study2
    few = models[(models["metric"] == "emg_FCU") & (models["trajectory"] == "triangle_40dps")].iloc[
        0
    ]
    assert few["final_formula"] == "" and "too few participants (2 < 3)" in few["reason"]
    few_rows = contrasts[
        (contrasts["metric"] == "emg_FCU") & (contrasts["trajectory"] == "triangle_40dps")
    ]
    assert few_rows["estimate"].isna().all() and few_rows["note"].str.contains("too few").all()
    assert not few_rows["significant"].any()

    missing = models[models["metric"] == "tracking_rmse_deg"].iloc[0]
    assert "condition level 'static' has no tracking_rmse_deg data" in missing["warnings"]
    rows = contrasts[contrasts["metric"] == "tracking_rmse_deg"].set_index("contrast")
    assert np.isnan(rows.loc["static - none", "estimate"]) and np.isfinite(
        rows.loc["dynamic - none", "estimate"]
    )

    singular = models[models["metric"] == "finish_time_s"].iloc[0]
    assert bool(singular["singular"]) and "singular fit" in singular["warnings"]
    assert singular["trajectory"] == "reaching"
    # small-valued EMG (torque / 100) is not a boundary fit
    emg = models[(models["metric"] == "emg_FCU") & (models["trajectory"] == "triangle_8dps")].iloc[
        0
    ]
    assert not bool(emg["singular"]) and emg["warnings"] == ""


def test_study2_satterthwaite_default_and_wald_option(study2):
    models, contrasts = study2
    assert (models["inference"] == "satterthwaite").all()
    assert (contrasts["inference"] == "satterthwaite").all()
    fitted = contrasts[contrasts["estimate"].notna()]
    assert (np.isfinite(fitted["df"]) & (fitted["df"] > 0)).all()
    assert (fitted["ci_low"] < fitted["estimate"]).all() and (fitted["estimate"] < fitted["ci_high"]).all()
    # R (lmerTest): contest1D(lmer(y ~ condition + trial + (1 | participant), lmm_additive.csv),
    #   L = x(dynamic, 2) - x(none, 2)) -> df = 84.0000000029893, CI (-4.54535842, -3.49289158)
    slow = contrasts[(contrasts["metric"] == "torque_mean_abs_nm") & (contrasts["trajectory"] == "triangle_8dps")]
    row = slow.set_index("contrast").loc["dynamic - none"]
    assert row["df"] == pytest.approx(84.0000000029893, rel=1e-6)
    assert row["ci_low"] == pytest.approx(-4.54535842014637, rel=1e-6)
    assert row["ci_high"] == pytest.approx(-3.49289157985366, rel=1e-6)
    row_model = models[(models["metric"] == "torque_mean_abs_nm") & (models["trajectory"] == "triangle_8dps")].iloc[0]
    assert row_model["trial_slope_ci_low"] < row_model["trial_slope"] < row_model["trial_slope_ci_high"]
    assert np.isfinite(row_model["trial_slope_df"])
    wald_models, wald_contrasts = study2_tables(_metrics_table(), inference="wald")
    assert (wald_contrasts["inference"] == "wald").all() and (wald_models["inference"] == "wald").all()
    np.testing.assert_allclose(wald_contrasts["estimate"], contrasts["estimate"], rtol=1e-12)
    np.testing.assert_allclose(wald_contrasts["se"], contrasts["se"], rtol=1e-12)
    both = contrasts["p_unc"].notna().to_numpy()
    assert (wald_contrasts["p_unc"].to_numpy()[both] < contrasts["p_unc"].to_numpy()[both]).all()
    assert np.isinf(wald_contrasts.loc[both, "df"]).all()


def test_study2_unknown_inference_raises():
    with pytest.raises(AnalysisError, match="inference must be one of satterthwaite, wald, got 'z'"):
        study2_tables(_metrics_table(), inference="z")


def test_study2_missing_metric_column_raises():
    with pytest.raises(AnalysisError, match="finish_time_s"):
        study2_tables(_metrics_table().drop(columns=["finish_time_s"]))


def test_study2_no_study2_rows_gives_empty_tables():
    table = _metrics_table()
    models, contrasts = study2_tables(table[table["condition"].isin(["S1", "D1"])])
    assert models.empty and contrasts.empty
    assert tuple(models.columns) == STUDY2_MODEL_COLUMNS
    assert tuple(contrasts.columns) == STUDY2_CONTRAST_COLUMNS


# --------------------------------------------------------------------------- fitting strategy
def _random_study(seed: int, sd_participant: float) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(int(rng.integers(3, 10))):
        intercept = sd_participant * rng.standard_normal()
        for condition, effect in (("none", 0.0), ("static", -1.0), ("dynamic", -0.5)):
            for trial in (1, 2, 3):
                y = 5.0 + intercept + effect - 0.2 * trial + rng.standard_normal()
                rows.append((f"P{p}", condition, trial, y))
    return pd.DataFrame(rows, columns=["participant", "condition", "trial", "y"])


@pytest.mark.parametrize("seed", range(8))
def test_near_boundary_fits_converge_and_nest(seed):
    """statsmodels' default start fails on about half of these; the profiled start must not."""
    data = _random_study(seed, sd_participant=0.1 if seed % 2 else 0.0)
    selection = fit_selected_lmm(data, "y")
    assert selection.fitted and selection.converged
    assert not any("differs from the profile optimum" in w for w in selection.warnings)
    full, additive, condition = (
        fit_lmm(data, "y", reml=False, **_KINDS[k])
        for k in ("interaction", "additive", "condition")
    )
    # nested ML fits: the larger model's maximised likelihood is never lower
    assert full.llf >= additive.llf - 1e-9 and additive.llf >= condition.llf - 1e-9


def test_profile_loglike_matches_dense_normal_density():
    """The profiled ML/REML formula against a dense multivariate normal at arbitrary theta."""
    from scipy import stats as sps

    data = _random_study(11, sd_participant=1.0)
    x = np.column_stack(
        [np.ones(len(data)), (data["condition"] == "static"), data["trial"]]
    ).astype(float)
    y = data["y"].to_numpy()
    groups = data["participant"].to_numpy()
    z = (groups[:, None] == np.unique(groups)[None, :]).astype(float)
    for theta in (0.0, 0.3, 2.5):
        v = np.eye(len(y)) + theta**2 * z @ z.T  # V / sigma^2
        vinv = np.linalg.inv(v)
        beta = np.linalg.solve(x.T @ vinv @ x, x.T @ vinv @ y)
        r = y - x @ beta
        n, p = x.shape
        sigma2_ml = r @ vinv @ r / n
        dense_ml = sps.multivariate_normal(x @ beta, sigma2_ml * v).logpdf(y)
        assert _Profile(x, y, groups, reml=False).loglike(theta) == pytest.approx(
            dense_ml, rel=1e-10
        )
        # REML (Harville 1974) with Sigma = sigma2 V, sigma2 = r' V^-1 r / (n - p):
        # -1/2 [log|Sigma| + log|X' Sigma^-1 X| + r' Sigma^-1 r + (n - p) log(2 pi)]
        sigma = (r @ vinv @ r / (n - p)) * v
        sigma_inv = np.linalg.inv(sigma)
        dense_reml = -0.5 * (
            np.linalg.slogdet(sigma)[1]
            + np.linalg.slogdet(x.T @ sigma_inv @ x)[1]
            + r @ sigma_inv @ r
            + (n - p) * np.log(2 * np.pi)
        )
        assert _Profile(x, y, groups, reml=True).loglike(theta) == pytest.approx(
            dense_reml, rel=1e-10
        )


def test_constant_metric_reported():
    data = _load("lmm_additive.csv").assign(y=1.0)
    selection = fit_selected_lmm(data, "y")
    assert not selection.fitted and any("no variance" in r for r in selection.reasons)


def test_p_value_never_underflows_to_zero():
    out = reference_test(100.0, 1.0, np.inf)   # z = 100: 2 (1 - Phi(100)) is far below 1e-308
    assert out["statistic"] == pytest.approx(100.0)
    assert out["p_unc"] == P_FLOOR
    assert P_FLOOR > 0
    # ordinary values untouched; R: 2 * pnorm(-2), 2 * pt(-2, 5)
    assert reference_test(2.0, 1.0, np.inf)["p_unc"] == pytest.approx(0.04550026390, rel=1e-8)
    assert reference_test(2.0, 1.0, 5.0)["p_unc"] == pytest.approx(0.1019394788, rel=1e-8)


def test_an_aliased_interaction_column_is_dropped_as_lme4_does():
    """Review: with dynamic_nolpv at trial 1 only, its interaction column is aliased; the whole
    interaction model was refused, the interaction "not tested; dropped" and the contrasts came from
    y ~ condition (dynamic_nolpv - none 1.04, p 7e-5) where lme4 drops that one column and keeps the
    interaction (chi2 22.1, df 2): dynamic_nolpv - none 0.411, p 0.104.
    R: tests/analysis/r/lmm_rank_deficient_reference.R (anova of ML fits, contest1D of the REML fit)."""
    selection = fit_selected_lmm(_load("lmm_nolpv_one_trial.csv"), "y")
    interaction = selection.steps[0]
    assert interaction["decision"] == "kept"
    assert interaction["df"] == 2
    assert interaction["statistic"] == pytest.approx(22.10169, rel=1e-5)
    assert interaction["llf_full"] == pytest.approx(-70.90251801, rel=1e-8)
    assert interaction["llf_reduced"] == pytest.approx(-81.95336532, rel=1e-8)
    assert selection.final_kind == "interaction"
    assert any("dropping 1 column(s): conditiondynamic_nolpv:trial" in w for w in selection.warnings)
    contrasts = selection.contrasts().set_index("contrast")
    r_values = {  # estimate, SE, Satterthwaite df, p
        "static - none": (0.33581830625, 0.151270438933, 66.0000000032, 0.0298596064867),
        "dynamic - none": (-0.903881108333, 0.151270438933, 66.0000000206, 1.02221532129e-07),
        "dynamic_nolpv - none": (0.411029708333, 0.248993146208, 66.0000000121, 0.103537245443),
    }
    for name, (estimate, se, df, p) in r_values.items():
        row = contrasts.loc[name]
        assert row["estimate"] == pytest.approx(estimate, rel=1e-6), name
        assert row["se"] == pytest.approx(se, rel=1e-6), name
        assert row["df"] == pytest.approx(df, rel=1e-6), name
        assert row["p_unc"] == pytest.approx(p, rel=1e-5), name
