"""Satterthwaite degrees of freedom for contrasts of a random-intercept LMM (Section V-A).

The study 2 models (Section V-A) are ``y = X beta + Z b + e`` with one
random intercept per participant, ``b ~ N(0, tau^2 I)``, ``e ~ N(0, sigma^2
I)``, fitted by REML. A contrast ``L' beta`` is tested with
``t = L' beta_hat / sqrt(L' C L)``, ``C = (X' V^-1 X)^-1`` the REML
covariance of ``beta_hat`` and ``V = sigma^2 I + tau^2 Z Z'``. Its reference
distribution is a t with Satterthwaite's (1946) degrees of freedom, as R's
lmerTest reports them (``ddf = "Satterthwaite"``, its default; Kuznetsova,
Brockhoff and Christensen 2017, J. Stat. Softw. 82(13), Eq. 5-6):

.. math:: \\nu = \\frac{2 f(\\hat\\varphi)^2}{g' A g}, \\quad
          f(\\varphi) = L' C(\\varphi) L, \\quad g = \\nabla_\\varphi f,

``A`` the asymptotic covariance of the variance parameters: twice the
inverse Hessian of the REML deviance ``-2 l_R``, i.e. the inverse observed
information.

Derivation, in ``varphi = (sigma^2, tau^2)`` with ``V_1 = dV/dsigma^2 = I``
and ``V_2 = dV/dtau^2 = Z Z'`` (``V`` is linear in ``varphi``):

- Gradient. ``dC/dvarphi_k = -C (X' dV^-1/dvarphi_k X) C = C X' V^-1 V_k
  V^-1 X C``, so with ``u = V^-1 X C L``

  .. math:: g_1 = u'u, \\qquad g_2 = u' Z Z' u = \\sum_i \\Big(\\sum_{j \\in i} u_j\\Big)^2.

- Information. With ``P = V^-1 - V^-1 X C X' V^-1`` the REML
  log-likelihood ``l_R = -1/2 (log|V| + log|X'V^-1X| + y'Py) + const`` has
  ``dl_R/dvarphi_k = -1/2 tr(P V_k) + 1/2 y'P V_k P y`` and, because
  ``d^2 V = 0`` and ``dP/dvarphi_k = -P V_k P``,

  .. math:: I_{kl} = -\\frac{\\partial^2 l_R}{\\partial\\varphi_k\\partial\\varphi_l}
            = -\\tfrac12 \\operatorname{tr}(P V_k P V_l) + y' P V_k P V_l P y,

  and ``A = I^-1`` (= 2 H^-1, ``H`` the Hessian of the deviance, lmerTest's
  ``vcov_varpar``). Like lmerTest, a Hessian that is not positive definite
  is inverted on its positive eigenvalues (Moore-Penrose).

- Parametrisation. lmerTest works in ``psi = (theta, sigma)``,
  ``tau^2 = theta^2 sigma^2``, with numerical derivatives (numDeriv). For a
  smooth map with Jacobian ``J = d varphi / d psi``, ``g_psi = J' g`` and, at
  a stationary point of ``l_R`` (the gradient term of the chain rule
  vanishes), ``H_psi = J' H J``; so ``g_psi' H_psi^-1 g_psi = g' H^-1 g``
  whenever ``J`` is invertible, and ``nu`` does not depend on the
  parametrisation. Here ``det J = -4 theta sigma^3``: invertible for every
  interior fit. The analytic derivatives here are exact where lmerTest's
  finite differences agree to about 1e-9.

- Boundary (a singular fit, ``tau^2 = 0``). ``J`` is singular there and
  ``varphi`` is not at a stationary point, so the interior formula in
  ``varphi`` does not reproduce lmerTest. lmerTest (checked with lmerTest
  3.1-3 on ``tests/analysis/r/lmm_singular.csv``) evaluates at lme4's
  ``theta = 0``: the REML deviance is even in ``theta``, so the Hessian is
  block-diagonal with a positive ``theta`` entry, and ``C`` depends on
  ``theta^2`` only, so ``df/dtheta = 0``. The random-intercept variance then
  drops out and ``nu`` is that of ``sigma^2`` alone: with ``V = sigma^2 I``,
  ``f = sigma^2 k``, ``g_1 = k``, ``I_11 = (n - p) / (2 sigma^4)`` at the
  REML ``sigma^2 = RSS / (n - p)``, so ``nu = n - p``, the residual df of the
  fixed-effects-only model, for every contrast (lmerTest prints 48, 50 and 51
  to 1e-9 on that data set). :class:`Satterthwaite` with ``boundary=True``
  does exactly this: ``tau^2`` is held at 0 and only ``sigma^2`` is
  estimated, which is also the sensible reading of a zero variance estimate
  (the participants add no information about the variance).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .errors import AnalysisError

__all__ = ["Satterthwaite"]

_EIGEN_RTOL = 1e-10
"""Eigenvalues of the information below this fraction of the largest count as zero."""


class Satterthwaite:
    """Satterthwaite df of contrasts ``L' beta`` of one REML random-intercept fit (Section V-A).

    Parameters
    ----------
    x : (n, p) array
        Fixed-effect design matrix (full column rank).
    y : (n,) array
        Response.
    groups : (n,) array
        Random-intercept group (participant) of each row.
    sigma2, tau2 : float
        REML residual and random-intercept variances of the fit.
    boundary : bool
        True for a singular fit: ``tau^2`` is held at 0 (see the module
        docstring), ``tau2`` is ignored.

    ``cov_beta`` is ``C`` (lme4's ``vcov``), ``information`` the observed
    REML information and ``cov_varpar`` its (pseudo-)inverse ``A``. The
    matrices are dense ``n x n``, which suits study sizes (hundreds of rows).

    Examples
    --------
    >>> y = np.random.default_rng(1).standard_normal(12)
    >>> g = np.repeat(np.arange(4), 3)
    >>> sw = Satterthwaite(np.ones((12, 1)), y, g, np.var(y, ddof=1), 0.0, boundary=True)
    >>> round(sw.df([1.0]), 6)  # boundary, REML sigma^2 = RSS / (n - p): df = n - p
    11.0
    """

    def __init__(self, x: np.ndarray, y: np.ndarray, groups: np.ndarray, sigma2: float, tau2: float,
                 *, boundary: bool = False) -> None:
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.ndim != 2 or y.shape != (x.shape[0],) or len(groups) != x.shape[0]:
            raise AnalysisError(
                f"x (n, p), y (n,) and groups (n,) must agree, got {x.shape}, {y.shape}, {len(groups)}"
            )
        if not (np.isfinite(sigma2) and sigma2 > 0.0):
            raise AnalysisError(f"residual variance must be positive, got {sigma2}")
        if not boundary and not (np.isfinite(tau2) and tau2 >= 0.0):
            raise AnalysisError(f"random-intercept variance must be >= 0, got {tau2}")
        codes = np.asarray(pd.factorize(pd.Series(groups), sort=True)[0])
        self.boundary = bool(boundary)
        self.sigma2 = float(sigma2)
        self.tau2 = 0.0 if boundary else float(tau2)
        self._z = (codes[:, None] == np.arange(codes.max() + 1)[None, :]).astype(float)
        n_i = self._z.sum(axis=0)
        c = self.tau2 / (self.sigma2 + n_i * self.tau2)          # V_i^-1 = (I - c_i 1 1') / sigma^2
        self._vinv = (np.eye(x.shape[0]) - (self._z * c) @ self._z.T) / self.sigma2
        vinv_x = self._vinv @ x
        self.cov_beta = np.linalg.inv(x.T @ vinv_x)              # C
        self._vinv_x_c = vinv_x @ self.cov_beta                  # V^-1 X C
        p_mat = self._vinv - self._vinv_x_c @ vinv_x.T           # P
        self.information = self._information(p_mat, y)
        self.cov_varpar = self._pseudo_inverse(self.information)  # A

    def _information(self, p_mat: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Observed REML information of ``(sigma^2, tau^2)`` (only ``sigma^2`` at the boundary)."""
        z = self._z
        a = p_mat @ y                                # P y
        va = [a, z @ (z.T @ a)]                      # V_k P y
        pz = p_mat @ z
        traces = np.array(
            [[np.sum(p_mat * p_mat), np.sum(pz * pz)],
             [np.sum(pz * pz), np.sum((z.T @ pz) ** 2)]]
        )                                            # tr(P V_k P V_l)
        quad = np.array([[va[k] @ p_mat @ va[m] for m in range(2)] for k in range(2)])
        info = -0.5 * traces + quad
        return info[:1, :1] if self.boundary else info

    @staticmethod
    def _pseudo_inverse(info: np.ndarray) -> np.ndarray:
        """``A``: the inverse on the positive eigenvalues. An eigenvalue is small against the largest
        also when the two variances differ by orders of magnitude (a residual SD thousands of times
        below the participants': information 1e16 against 10), so before dropping one the matrix is
        scaled to a unit diagonal; when that is positive definite its exact inverse is used (a scaling
        is a reparametrisation, which leaves ``nu`` unchanged, see the module docstring)."""
        values, vectors = np.linalg.eigh(info)
        keep = values > _EIGEN_RTOL * max(float(np.max(np.abs(values))), np.finfo(float).tiny)
        if not keep.all() and np.all(np.diag(info) > 0.0):
            d = 1.0 / np.sqrt(np.diag(info))
            scaled = info * d[:, None] * d[None, :]
            scaled_values, scaled_vectors = np.linalg.eigh(scaled)
            if np.all(scaled_values > _EIGEN_RTOL * float(np.max(np.abs(scaled_values)))):
                return d[:, None] * ((scaled_vectors / scaled_values) @ scaled_vectors.T) * d[None, :]
        return (vectors[:, keep] / values[keep]) @ vectors[:, keep].T

    def variance(self, contrast: np.ndarray | list[float]) -> float:
        """``f = L' C L`` at the fitted variances."""
        weights = self._weights(contrast)
        return float(weights @ self.cov_beta @ weights)

    def gradient(self, contrast: np.ndarray | list[float]) -> np.ndarray:
        """``g = d(L' C L) / d(sigma^2, tau^2)`` (only the ``sigma^2`` entry at the boundary)."""
        u = self._vinv_x_c @ self._weights(contrast)
        zu = self._z.T @ u
        g = np.array([u @ u, zu @ zu])
        return g[:1] if self.boundary else g

    def df(self, contrast: np.ndarray | list[float]) -> float:
        """Satterthwaite degrees of freedom ``2 f^2 / (g' A g)`` of ``L' beta`` (module docstring).

        NaN when ``g' A g`` is not positive (the contrast's variance does not
        depend on the estimated variances).
        """
        f = self.variance(contrast)
        g = self.gradient(contrast)
        denominator = float(g @ self.cov_varpar @ g)
        if not denominator > 0.0:
            return np.nan
        return 2.0 * f * f / denominator

    def _weights(self, contrast: np.ndarray | list[float]) -> np.ndarray:
        weights = np.asarray(contrast, dtype=float).ravel()
        if weights.shape != (self.cov_beta.shape[0],):
            raise AnalysisError(
                f"contrast needs {self.cov_beta.shape[0]} weights, got {weights.size}"
            )
        return weights
