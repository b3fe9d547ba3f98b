"""One linear mixed model fit with a random intercept per participant (Section V-A).

``metric ~ condition [+ trial | * trial] + (1 | participant)``, fitted with
``statsmodels.formula.api.mixedlm`` (groups = participant, condition coded
``C(condition, Treatment(reference="none"))``, trial numeric). The backward
selection and the study 2 tables built on it are in :mod:`analysis.mixed`.

How a fit is made, and why:

- With one random intercept the only non-linear parameter is the ratio
  ``theta`` of the random-intercept SD to the residual SD. statsmodels' own
  gradient search, started at ``theta = 1``, stops with errors of order 1e-4
  in the variance (standard errors off lme4 by up to 5e-5 relative), fails to
  converge for about half of the fits whose variance estimate is near zero,
  can lose up to 0.4 log-likelihood units there, and occasionally raises
  ``LinAlgError``. So :class:`_Profile` first maximises the exact
  profiled (RE)ML log-likelihood over ``theta >= 0`` (a grid, then bounded
  Brent), and statsmodels' fit starts from that optimum; its log-likelihood
  is checked against the profile value.
- A fit is *singular* when ``theta < 1e-4`` (lme4's ``isSingular``
  tolerance). statsmodels' own "MLE may be on the boundary" warning tests the
  variance against 0.01 in the metric's units, which fires for every metric
  with small values (EMG fractions of MVC); it is replaced by the scale-free
  test. Every other statsmodels warning is recorded.
- Fixed effects are named as lme4 names them (``(Intercept)``,
  ``conditionstatic``, ``trial``, ``conditionstatic:trial``).

Inference on a linear combination ``L' beta`` of the fixed effects
(:meth:`LMMFit.test`): estimate and standard error come from statsmodels'
t test (``LikelihoodModelResults.t_test``, the method
``MixedLMResults.t_test`` calls, with ``L`` padded with zeros for the
variance parameters as it does) given the covariance of lme4 and lmerTest,
``C = (X' V^-1 X)^-1`` at the REML variances. ``MixedLMResults.t_test``
itself uses ``cov_params()``, the inverse of statsmodels' joint observed
Hessian of fixed effects and variances, whose cross terms vanish in
balanced data only (there it gives lme4's SEs) and not otherwise (0.5 % off
lme4 on ``tests/analysis/r/lmm_unbalanced.csv``); REML estimates ``beta`` by GLS
given ``V``, and ``C`` is its covariance, so ``C`` is passed as ``cov_p``.
The reference distribution is chosen by ``inference``:

- ``"satterthwaite"`` (default): t with Satterthwaite degrees of freedom, as
  R lmerTest reports them (:mod:`analysis.satterthwaite`);
- ``"wald"``: the standard normal (Wald z, the reference of statsmodels'
  own p-values), ``df`` reported as infinite.

Both give a two-sided p-value and a 95 % confidence interval
``estimate -/+ q_0.975 se`` with the t (or normal) quantile.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
import statsmodels.api as sm
import statsmodels.formula.api as smf
from scipy import optimize
from scipy import stats as sps
from statsmodels.base.model import LikelihoodModelResults

from .columns import FIXED_EFFECT_COLUMNS, REFERENCE_CONDITION, STUDY2_CONDITIONS
from .errors import AnalysisError
from .satterthwaite import Satterthwaite

__all__ = [
    "MIN_PARTICIPANTS",
    "SINGULAR_THETA",
    "MODEL_TERMS",
    "INFERENCE_METHODS",
    "CI_LEVEL",
    "P_FLOOR",
    "LMMFit",
    "PreparedData",
    "prepare_lmm_data",
    "fit_prepared",
    "fit_lmm",
    "check_inference",
    "design_row",
    "fixed_effects",
    "reference_test",
]

MIN_PARTICIPANTS = 3
"""Fewest participants a mixed model is fitted with."""

SINGULAR_THETA = 1e-4
"""Random-intercept SD over residual SD below which a fit is singular (lme4 default)."""

MODEL_TERMS: dict[str, str] = {
    "interaction": "condition * trial",
    "additive": "condition + trial",
    "condition": "condition",
}
"""Fixed-effect terms of each model kind, in lme4 notation."""

_THETA_FLOOR = 1e-5
"""Smallest theta handed to statsmodels, which inverts the random-effect covariance."""
_THETA_MAX = 1e8
"""Largest random-intercept SD over residual SD searched (beyond it the residual is numerically 0)."""

_LLF_TOLERANCE = 1e-6
_BOUNDARY_MESSAGE = "The MLE may be on the boundary of the parameter space."
_LEVEL = re.compile(r"\[T\.(?P<level>[^\]]+)\]")


P_FLOOR = float(np.finfo(float).tiny)
"""Smallest p reported (2.2e-308): a p-value that underflows to 0 means p below this."""

INFERENCE_METHODS: tuple[str, ...] = ("satterthwaite", "wald")
"""Values of ``inference``: t with Satterthwaite df (default, as lmerTest) or Wald z."""

CI_LEVEL = 0.95
"""Coverage of the confidence intervals of estimates and contrasts."""


def _term_name(name: str) -> str:
    """statsmodels/patsy coefficient name -> lme4's (``conditionstatic:trial``)."""
    if name == "Intercept":
        return "(Intercept)"
    if name == "trial":
        return "trial"
    match = _LEVEL.search(name)
    if match is None:
        raise AnalysisError(f"unexpected fixed-effect name {name!r}")
    rest = name.replace(match.group(0), "")
    return f"condition{match.group('level')}" + (":trial" if "trial" in rest else "")


def check_inference(inference: str) -> str:
    """``inference`` if it is one of :data:`INFERENCE_METHODS`, else :class:`~analysis.errors.AnalysisError`."""
    if inference not in INFERENCE_METHODS:
        raise AnalysisError(
            f"inference must be one of {', '.join(INFERENCE_METHODS)}, got {inference!r}"
        )
    return inference


def reference_test(estimate: float, se: float, df: float) -> dict[str, float]:
    """Two-sided test and 95 % CI of ``estimate`` with standard error ``se`` (Section V-A).

    .. math:: T = \\hat\\theta / \\mathrm{se}, \\quad p = 2 P(|T_\\nu| > |T|), \\quad
              \\mathrm{CI} = \\hat\\theta \\mp q_{\\nu}(0.975)\\, \\mathrm{se},

    ``T_nu`` a t variable with ``df = nu`` degrees of freedom, the standard
    normal for ``df = inf`` (Wald z). Returns ``statistic``, ``p_unc``,
    ``ci_low``, ``ci_high``; NaN where ``se`` or ``df`` is not a positive
    number. A p-value that underflows is reported as :data:`P_FLOOR` (read
    it as "p < 2.2e-308").

    Examples
    --------
    >>> round(reference_test(2.0, 1.0, np.inf)["p_unc"], 4)
    0.0455
    """
    out = dict.fromkeys(("statistic", "p_unc", "ci_low", "ci_high"), np.nan)
    if not (se > 0.0 and df > 0.0 and np.isfinite(se) and np.isfinite(estimate)):
        return out
    dist = sps.norm() if np.isinf(df) else sps.t(df)
    statistic = estimate / se
    p = float(2.0 * dist.sf(abs(statistic)))
    if p == 0.0:  # below double precision: report the smallest normal double, not 0
        p = P_FLOOR
    half = float(dist.ppf(0.5 + CI_LEVEL / 2.0)) * se
    out.update(statistic=float(statistic), p_unc=p, ci_low=estimate - half, ci_high=estimate + half)
    return out


def fixed_effects(result: Any) -> tuple[list[str], np.ndarray]:
    """lme4-style names and estimates of the fixed effects of a ``MixedLMResults``."""
    names = [_term_name(n) for n in result.model.exog_names]
    return names, np.asarray(result.fe_params, dtype=float)


def design_row(names: Sequence[str], level: str, trial: float) -> np.ndarray:
    """Fixed-effect design row (lme4 term ``names``) of condition ``level`` at trial number ``trial``."""
    row = np.zeros(len(names))
    for j, name in enumerate(names):
        if name == "(Intercept)":
            row[j] = 1.0
        elif name == "trial":
            row[j] = trial
        elif name == f"condition{level}":
            row[j] = 1.0
        elif name == f"condition{level}:trial":
            row[j] = trial
    return row


def estimable_columns(x: np.ndarray, tol: float = 1e-7) -> list[int]:
    """Indices of the columns of ``x`` that lme4 keeps (``lme4:::chkRank.drop.cols``: ``qr(X, tol =
    1e-7)``, whose limited pivoting moves a column to the end when what is left of it after the
    columns before it is below ``tol`` times its norm; those columns are dropped, the others kept in
    order)."""
    kept: list[int] = []
    basis = np.zeros((x.shape[0], 0))
    for j in range(x.shape[1]):
        column = x[:, j]
        norm = float(np.linalg.norm(column))
        rest = column - basis @ (basis.T @ column)
        rest = rest - basis @ (basis.T @ rest)  # twice is enough (Gram-Schmidt re-orthogonalised)
        if norm > 0.0 and float(np.linalg.norm(rest)) > tol * norm:
            kept.append(j)
            basis = np.column_stack([basis, rest / np.linalg.norm(rest)])
    return kept


def _r_formula(metric: str, kind: str) -> str:
    return f"{metric} ~ {MODEL_TERMS[kind]} + (1 | participant)"


def _patsy_formula(kind: str, reference: str) -> str:
    condition = f"C(condition, Treatment(reference={reference!r}))"
    return {
        "interaction": f"y ~ {condition} * trial",
        "additive": f"y ~ {condition} + trial",
        "condition": f"y ~ {condition}",
    }[kind]


class _Profile:
    """Profiled (RE)ML log-likelihood of the random-intercept model as a function of ``theta``.

    With ``lambda = theta^2`` and ``V_i = sigma^2 (I + lambda 1 1')`` for the
    ``n_i`` rows of group ``i``, ``V_i^{-1} = sigma^{-2} (I - c_i 1 1')`` with
    ``c_i = lambda / (1 + n_i lambda)`` and ``log|V_i| = n_i log sigma^2 +
    log(1 + n_i lambda)``. The GLS estimate ``beta`` and ``sigma^2 = Q / n``
    (ML) or ``Q / (n - p)`` (REML), ``Q`` the weighted residual sum of
    squares, are profiled out; REML adds ``-1/2 log|X' V^{-1} X|`` (unscaled),
    the criterion of lme4 and statsmodels.
    """

    def __init__(self, x: np.ndarray, y: np.ndarray, groups: np.ndarray, reml: bool) -> None:
        codes, uniques = pd.factorize(pd.Series(groups), sort=True)
        self.codes = np.asarray(codes)
        self.n_groups = len(uniques)
        self.x, self.y, self.reml = x, y, reml
        self.n_i = np.bincount(self.codes, minlength=self.n_groups).astype(float)
        self.sums_x = np.zeros((self.n_groups, x.shape[1]))
        np.add.at(self.sums_x, self.codes, x)
        self.sums_y = np.bincount(self.codes, weights=y, minlength=self.n_groups)
        self.xtx = x.T @ x
        self.xty = x.T @ y

    def loglike(self, theta: float) -> float:
        """Log-likelihood at ``theta`` (random-intercept SD over residual SD)."""
        lam = theta * theta
        n, p = self.x.shape
        c = lam / (1.0 + self.n_i * lam)
        weighted = self.sums_x.T * c
        xtwx = self.xtx - weighted @ self.sums_x
        xtwy = self.xty - weighted @ self.sums_y
        beta = np.linalg.solve(xtwx, xtwy)
        resid = self.y - self.x @ beta
        sums_r = np.bincount(self.codes, weights=resid, minlength=self.n_groups)
        q = float(resid @ resid - np.sum(c * sums_r * sums_r))
        dof = n - p if self.reml else n
        llf = -0.5 * dof * np.log(2.0 * np.pi * q / dof) - 0.5 * dof
        llf -= 0.5 * float(np.sum(np.log1p(self.n_i * lam)))
        if self.reml:
            llf -= 0.5 * float(np.linalg.slogdet(xtwx)[1])
        return float(llf)

    def maximise(self) -> tuple[float, float]:
        """``(theta, llf)`` at the maximum over [0, inf): a grid from 1e-3 to 1e3, extended a decade at a
        time while its best point is the last one (a participant SD thousands of residual SDs, up to
        :data:`_THETA_MAX`), then bounded Brent around the best point."""

        def nll(theta: float) -> float:
            return -self.loglike(theta)

        grid = np.concatenate([[0.0], np.geomspace(1e-3, 1e3, 61)])
        values = np.array([nll(t) for t in grid])
        k = int(np.argmin(values))
        while k == grid.size - 1 and grid[-1] < _THETA_MAX:
            more = grid[-1] * np.geomspace(10 ** 0.1, 10.0, 10)
            grid = np.concatenate([grid, more])
            values = np.concatenate([values, [nll(t) for t in more]])
            k = int(np.argmin(values))
        lower, upper = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        best_theta, best_nll = float(grid[k]), float(values[k])
        refined = optimize.minimize_scalar(
            nll, bounds=(lower, upper), method="bounded", options={"xatol": 1e-12}
        )
        if refined.fun < best_nll:
            best_theta, best_nll = float(refined.x), float(refined.fun)
        return best_theta, -best_nll


@dataclass
class LMMFit:
    """One fit of ``metric ~ <terms> + (1 | participant)`` (Section V-A).

    ``result`` is the statsmodels ``MixedLMResults`` (None when the model is
    not estimable or the fit failed; ``error`` then says why). ``theta`` is
    the random-intercept SD over the residual SD, ``singular`` is
    ``theta < SINGULAR_THETA``, ``warnings`` the messages caught while
    fitting (statsmodels' plus the singular note).
    """

    kind: str
    formula: str
    reml: bool
    result: Any = None
    llf: float = np.nan
    k_fe: int = 0
    dropped: list[str] = field(default_factory=list)
    """lme4 names of the design's columns left out as aliased with earlier ones (:func:`estimable_columns`)."""
    converged: bool = False
    singular: bool = False
    theta: float = np.nan
    warnings: list[str] = field(default_factory=list)
    error: str | None = None
    _satterthwaite: Satterthwaite | None = field(default=None, init=False, repr=False)

    @property
    def label(self) -> str:
        """``"ML condition * trial"`` style name used in messages."""
        return f"{'REML' if self.reml else 'ML'} {MODEL_TERMS[self.kind]}"

    @property
    def participant_variance(self) -> float:
        """The random-intercept variance as lme4 reports it: ``theta^2 sigma^2`` at the profile optimum
        when that is below the floor statsmodels is started from (0 at the boundary, where statsmodels'
        own value is the floor's 1e-10 residual variances), statsmodels' value otherwise."""
        if self.result is None:
            return np.nan
        if self.theta < _THETA_FLOOR:
            return float(self.theta) ** 2 * float(self.result.scale)
        return float(np.asarray(self.result.cov_re)[0, 0])

    @property
    def satterthwaite(self) -> Satterthwaite:
        """Covariance ``C`` and Satterthwaite df of this fit (made once; singular: ``tau^2 = 0``).

        Its df use the REML information, so they belong to REML fits only
        (:meth:`test` refuses them for an ML fit); ``C`` is the covariance
        lme4 reports for either.
        """
        if self.result is None:
            raise AnalysisError(f"{self.label} has no fit: {self.error}")
        if self._satterthwaite is None:
            model = self.result.model
            self._satterthwaite = Satterthwaite(
                np.asarray(model.exog, dtype=float),
                np.asarray(model.endog, dtype=float),
                np.asarray(model.groups),
                float(self.result.scale),
                float(np.asarray(self.result.cov_re)[0, 0]),
                boundary=self.singular,
            )
        return self._satterthwaite

    def test(self, weights: np.ndarray, inference: str = "satterthwaite") -> dict[str, Any]:
        """Test of ``L' beta`` for fixed-effect ``weights`` L (module docstring, Section V-A).

        ``estimate`` and ``se`` from statsmodels' t test with the covariance
        ``C = (X' V^-1 X)^-1`` (module docstring); ``df`` from
        :class:`~analysis.satterthwaite.Satterthwaite` (``inference=
        "satterthwaite"``) or infinite (``"wald"``); then
        :func:`reference_test`. Keys are the contrast/fixed-effect column
        names: estimate, se, df, statistic, p_unc, ci_low, ci_high, inference.
        """
        check_inference(inference)
        if self.result is None:
            raise AnalysisError(f"{self.label} has no fit: {self.error}")
        if inference == "satterthwaite" and not self.reml:
            raise AnalysisError(
                f"{self.label}: Satterthwaite df are computed for REML fits only; use inference='wald'"
            )
        weights = np.asarray(weights, dtype=float).ravel()
        results = getattr(self.result, "_results", self.result)  # statsmodels' unwrapped results
        k_fe, k_all = int(results.k_fe), len(results.params)
        if weights.size != k_fe:
            raise AnalysisError(f"contrast needs {k_fe} weights, got {weights.size}")
        padded = np.zeros((1, k_all))
        padded[0, :k_fe] = weights
        cov_p = np.zeros((k_all, k_all))
        cov_p[:k_fe, :k_fe] = self.satterthwaite.cov_beta
        contrast = LikelihoodModelResults.t_test(results, padded, cov_p=cov_p, use_t=False)
        estimate = float(np.asarray(contrast.effect).ravel()[0])
        se = float(np.asarray(contrast.sd).ravel()[0])
        df = self.satterthwaite.df(weights) if inference == "satterthwaite" else np.inf
        return {"estimate": estimate, "se": se, "df": df,
                **reference_test(estimate, se, df), "inference": inference}

    def fixed_effects(self, inference: str = "satterthwaite") -> pd.DataFrame:
        """Coefficients with t (Satterthwaite df) or Wald z tests and 95 % CIs.

        One :meth:`test` per coefficient; columns
        :data:`analysis.columns.FIXED_EFFECT_COLUMNS`. Empty when there is no
        fit.
        """
        check_inference(inference)
        if self.result is None:
            return pd.DataFrame(columns=list(FIXED_EFFECT_COLUMNS))
        names = [_term_name(n) for n in self.result.model.exog_names]
        unit = np.eye(len(names))
        rows = [{"term": name, **self.test(unit[j], inference)} for j, name in enumerate(names)]
        return pd.DataFrame(rows, columns=list(FIXED_EFFECT_COLUMNS))


def fit_prepared(frame: pd.DataFrame, metric: str, kind: str, reml: bool, reference: str) -> LMMFit:
    """Fit model ``kind`` (a key of :data:`MODEL_TERMS`) to a :class:`PreparedData` frame.

    Columns of the design aliased with earlier ones (a condition with one trial number: its
    interaction column) are left out as lme4 does (:func:`estimable_columns`, listed in
    ``dropped`` and the warnings). Not estimable (too few rows, an exact fit) or a failed fit gives
    an :class:`LMMFit` with ``error`` set; never raises for data reasons.
    """
    fit = LMMFit(kind=kind, formula=_r_formula(metric, kind), reml=reml)
    model = smf.mixedlm(_patsy_formula(kind, reference), frame, groups=frame["participant"])
    x = np.asarray(model.exog, dtype=float)
    y = np.asarray(model.endog, dtype=float)
    keep = estimable_columns(x)
    if len(keep) < x.shape[1]:  # as lme4: the aliased columns are left out, the rest is fitted
        names = list(model.exog_names)
        fit.dropped = [_term_name(n) for j, n in enumerate(names) if j not in keep]
        x = x[:, keep]
        model = sm.MixedLM(pd.Series(y), pd.DataFrame(x, columns=[names[j] for j in keep]),
                           groups=frame["participant"].to_numpy())
    fit.k_fe = x.shape[1]
    if y.size <= x.shape[1] + 1:
        fit.error = f"{y.size} observations are too few for {x.shape[1]} fixed effects"
        return fit
    ols_resid = y - x @ np.linalg.lstsq(x, y, rcond=None)[0]
    if float(ols_resid @ ols_resid) <= 1e-20 * float(np.sum((y - y.mean()) ** 2)):
        fit.error = f"{MODEL_TERMS[kind]} explains the data exactly (no residual variance)"
        return fit
    theta, profile_llf = _Profile(x, y, frame["participant"].to_numpy(), reml).maximise()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = model.fit(reml=reml, start_params=np.array([max(theta, _THETA_FLOOR)]))
        except (np.linalg.LinAlgError, ValueError) as error:
            fit.error = f"{fit.label} fit failed: {error}"
            return fit
    messages = []
    if fit.dropped:
        messages.append(f"fixed-effect model matrix is rank deficient so dropping {len(fit.dropped)} "
                        f"column(s): {', '.join(fit.dropped)}")
    for item in caught:
        text = str(item.message)
        if text != _BOUNDARY_MESSAGE and text not in messages:
            messages.append(text)
    fit.result = result
    fit.llf = float(result.llf)
    fit.converged = bool(result.converged)
    # theta of the profile optimum: statsmodels got at least _THETA_FLOOR
    fit.theta = theta
    fit.singular = theta < SINGULAR_THETA
    if fit.singular:
        messages.append(
            f"singular fit: random-intercept SD estimate is {theta:.2g} residual SDs "
            f"(< {SINGULAR_THETA:g}, boundary)"
        )
    if abs(fit.llf - profile_llf) > _LLF_TOLERANCE * max(1.0, abs(profile_llf)):
        # statsmodels stopped short of the optimum: its standard errors and df would be reported as if
        # it had not (review: intercept df 2e16 and p 1e-323 where lmerTest has 7.1 and 4e-9)
        fit.result = None
        fit.error = (f"{fit.label} fit did not reach the likelihood's maximum (statsmodels {fit.llf:.8g}, "
                     f"profile {profile_llf:.8g})")
    fit.warnings = [f"{fit.label}: {m}" for m in messages]
    return fit


def _ordered_levels(values: Sequence[str]) -> list[str]:
    present = set(values)
    known = [c for c in STUDY2_CONDITIONS if c in present]
    return known + sorted(present.difference(known))


@dataclass
class PreparedData:
    """Rows ready for fitting and what was found while preparing them.

    ``frame`` has columns participant, condition (str), trial (float) and
    ``y`` (the metric), NaN metric rows dropped; ``levels`` are the
    condition levels in the input rows, ``levels_with_data`` those with a
    metric value; ``problems`` are non-fatal findings, ``fatal`` (or None)
    says why no model can be fitted.
    """

    frame: pd.DataFrame
    levels: list[str]
    levels_with_data: list[str]
    problems: list[str]
    fatal: str | None


def prepare_lmm_data(data: pd.DataFrame, metric: str, reference: str) -> PreparedData:
    """Validate and tidy one trajectory's rows for :func:`fit_prepared` (Section V-A).

    Missing or non-numeric columns raise :class:`~analysis.errors.AnalysisError`;
    degenerate data (fewer than :data:`MIN_PARTICIPANTS` participants, the
    reference level or all but one level without data, a constant metric)
    is reported in ``fatal``.
    """
    missing = [c for c in ("participant", "condition", "trial", metric) if c not in data.columns]
    if missing:
        raise AnalysisError(f"data lacks column(s) {missing} needed for the mixed model")
    try:
        trial = pd.to_numeric(data["trial"], errors="raise").astype(float)
        values = pd.to_numeric(data[metric], errors="raise").astype(float)
    except (TypeError, ValueError) as error:
        raise AnalysisError(f"trial and {metric} must be numeric: {error}") from error
    frame = pd.DataFrame(
        {
            "participant": data["participant"].astype(str).to_numpy(dtype=object),
            "condition": data["condition"].astype(str).to_numpy(dtype=object),
            "trial": trial.to_numpy(),
            "y": values.to_numpy(),
        }
    )
    levels = _ordered_levels(frame["condition"].tolist())
    problems: list[str] = []
    bad_trial = frame["y"].notna() & frame["trial"].isna()
    if bad_trial.any():
        problems.append(f"{int(bad_trial.sum())} row(s) without a trial number dropped")
    frame = frame.loc[np.isfinite(frame["y"]) & np.isfinite(frame["trial"])].reset_index(drop=True)
    with_data = _ordered_levels(frame["condition"].tolist())
    for level in levels:
        if level not in with_data:
            problems.append(f"condition level '{level}' has no {metric} data")
    fatal = None
    n_participants = frame["participant"].nunique()
    if reference not in with_data:
        fatal = f"reference condition '{reference}' has no {metric} data"
    elif len(with_data) < 2:
        fatal = f"only one condition level ('{with_data[0]}') has {metric} data"
    elif n_participants < MIN_PARTICIPANTS:
        fatal = f"too few participants ({n_participants} < {MIN_PARTICIPANTS})"
    elif np.ptp(frame["y"].to_numpy()) == 0.0:
        fatal = f"{metric} has no variance"
    return PreparedData(frame, levels, with_data, problems, fatal)


def fit_lmm(
    data: pd.DataFrame,
    metric: str,
    *,
    trial: bool = True,
    interaction: bool = False,
    reml: bool = True,
    reference: str = REFERENCE_CONDITION,
) -> LMMFit:
    """Fit one model ``metric ~ condition [+ trial | * trial] + (1 | participant)`` (Section V-A).

    ``data`` needs columns participant, condition, trial and ``metric``; rows
    with a NaN metric are dropped. Degenerate data (fewer than 3
    participants, the reference level without data, a rank-deficient design)
    gives an :class:`LMMFit` whose ``error`` says why and whose ``result`` is
    None. Missing columns raise :class:`~analysis.errors.AnalysisError`.
    """
    if interaction and not trial:
        raise AnalysisError("an interaction with trial needs trial in the model")
    kind = "interaction" if interaction else ("additive" if trial else "condition")
    prepared = prepare_lmm_data(data, metric, reference)
    if prepared.fatal:
        return LMMFit(kind=kind, formula=_r_formula(metric, kind), reml=reml, error=prepared.fatal)
    return fit_prepared(prepared.frame, metric, kind, reml, reference)
