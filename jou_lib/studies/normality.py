"""Normal-theory checks of the leg errors of a group: is e ~ N₃(µ, Σ), and do µ̂, Σ̂ match a truth?

The thesis judges the normality of each group's error vectors by eye (§6.4.3: the pairs of
components "lie mostly within the 2σ-ellipses of confidence … and do not form visible distinct
sets of points"). This module puts numbers on that judgement:

* :func:`mardia_test`: Mardia's (1970) tests of multivariate skewness and kurtosis;
* :func:`ellipse_radius`, :func:`ellipse_mass`, :func:`mahalanobis_sq`, :func:`coverage`: the
  σ-ellipses drawn in the report, the probability mass each holds, and the share of legs inside;
* :func:`mean_test`, :func:`covariance_test`, :func:`sampling_z_scores`: whether a group's
  estimated µ̂ and Σ̂ differ from a known truth (the simulated experiment's published statistics)
  by more than sampling error.

Conventions: ``X`` is (n, p), one row per leg, SI units (m, m, rad). Σ̂ is the unbiased sample
covariance (``numpy.cov``), as in :mod:`jou_lib.core.statistics`, except inside Mardia's statistics,
which are defined with the maximum-likelihood 1/n covariance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy import stats as _sps

from ..core.statistics import COV_KEYS, GroupStats

__all__ = [
    "MardiaResult",
    "mardia_test",
    "mahalanobis_sq",
    "ellipse_radius",
    "ellipse_mass",
    "coverage",
    "mean_test",
    "covariance_test",
    "sampling_z_scores",
    "compare_with_truth",
    "squared_radius_quantiles",
    "Z_KEYS",
    "exceedance_counts",
]


class MardiaResult(NamedTuple):
    """Mardia's tests of one sample (see :func:`mardia_test`)."""

    n: int
    dim: int
    b1: float  # multivariate skewness b_{1,p}
    b2: float  # multivariate kurtosis b_{2,p}
    skewness: float  # the χ² statistic of b1
    skewness_df: int  # p(p + 1)(p + 2)/6
    skewness_p: float  # upper tail of χ²(skewness_df)
    kurtosis: float  # the standard-normal statistic of b2
    kurtosis_p: float  # two-sided

    @property
    def p_value(self) -> float:
        """The combined p-value: Bonferroni over the two tests, ``min(1, 2 min(p_skew, p_kurt))``."""
        return min(1.0, 2.0 * min(self.skewness_p, self.kurtosis_p))


def _as_sample(X: ArrayLike, min_rows: int) -> NDArray[np.float64]:
    X = np.asarray(X, dtype=float)
    if X.ndim != 2:
        raise ValueError(f"the sample must be 2-D (n, p), got shape {X.shape}")
    n, dim = X.shape
    if n < min_rows or n <= dim:
        raise ValueError(f"{n} rows are too few for a {dim}-dimensional test (need at least {max(min_rows, dim + 1)})")
    if not np.all(np.isfinite(X)):
        raise ValueError("the sample has non-finite values")
    return X


def mardia_test(X: ArrayLike, small_sample: bool = True) -> MardiaResult:
    """Mardia's tests of multivariate normality: skewness b₁,ₚ and kurtosis b₂,ₚ.

    scipy has no multivariate normality test (``scipy.stats.normaltest`` and ``shapiro`` are
    univariate, and testing each component alone misses a non-normal joint law), so the
    closed-form statistics are written out here (K. V. Mardia 1970, *Biometrika* 57(3), 519–530;
    small-sample forms: Mardia 1974, *Sankhyā B* 36(2), 115–128). With the centred rows
    ``d_i = x_i − x̄`` and the maximum-likelihood covariance ``S = (1/n) Σ d_i d_iᵀ``,
    ``g_ij = d_iᵀ S⁻¹ d_j``:

    * skewness ``b₁ = (1/n²) Σ_i Σ_j g_ij³``; under normality ``A = n b₁ / 6`` is asymptotically
      χ² with ``p(p + 1)(p + 2)/6`` degrees of freedom (10 for p = 3). ``small_sample`` multiplies
      A by Mardia's (1974) ``k = (p + 1)(n + 1)(n + 3) / (n[(n + 1)(p + 1) − 6])``, which corrects
      the conservative χ² at small n;
    * kurtosis ``b₂ = (1/n) Σ_i g_ii²``; under normality ``E b₂ = p(p + 2)(n − 1)/(n + 1)`` exactly
      and ``B = (b₂ − E b₂) / √(8p(p + 2)/n)`` is asymptotically standard normal (two-sided
      p-value). Without ``small_sample`` the asymptotic mean p(p + 2) is used.

    Parameters
    ----------
    X : array, shape (n, p)
        One row per observation; n > p + 1 (n ≥ 8 recommended for p = 3).
    small_sample : bool
        Use Mardia's small-sample skewness factor and the exact mean of b₂.

    Returns
    -------
    MardiaResult

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> r = mardia_test(rng.standard_normal((200, 3)))
    >>> r.skewness_df, bool(r.skewness_p > 0.01 and r.kurtosis_p > 0.01)
    (10, True)
    """
    X = _as_sample(X, 4)
    n, dim = X.shape
    D = X - X.mean(axis=0)
    S = D.T @ D / n  # the ML covariance of Mardia's definition
    G = D @ np.linalg.solve(S, D.T)  # g_ij = d_iᵀ S⁻¹ d_j, (n, n)
    b1 = float(np.sum(G**3) / n**2)
    b2 = float(np.mean(np.diag(G) ** 2))
    df = dim * (dim + 1) * (dim + 2) // 6
    k = (dim + 1) * (n + 1) * (n + 3) / (n * ((n + 1) * (dim + 1) - 6)) if small_sample else 1.0
    A = n * b1 / 6.0 * k
    if small_sample:  # the exact mean and variance of b2 under normality (Mardia 1974)
        mean_b2 = dim * (dim + 2) * (n - 1) / (n + 1)
        var_b2 = 8.0 * dim * (dim + 2) * (n - 3) * (n - dim - 1) * (n - dim + 1) / ((n + 1) ** 2 * (n + 3) * (n + 5))
    else:
        mean_b2, var_b2 = dim * (dim + 2), 8.0 * dim * (dim + 2) / n
    B = (b2 - mean_b2) / math.sqrt(var_b2)
    return MardiaResult(
        n=n, dim=dim, b1=b1, b2=b2,
        skewness=float(A), skewness_df=df, skewness_p=float(_sps.chi2.sf(A, df)),
        kurtosis=float(B), kurtosis_p=float(2.0 * _sps.norm.sf(abs(B))),
    )  # fmt: skip


def squared_radius_quantiles(n: int, dim: int = 3) -> NDArray[np.float64]:
    """Expected order statistics of the in-sample squared Mahalanobis distances of n normal rows.

    With the sample's own mean and unbiased covariance, ``d_i² ~ (n − 1)²/n · Beta(p/2,
    (n − p − 1)/2)`` exactly (Gnanadesikan & Kettenring 1972, *Biometrics* 28, 81–124), not
    χ²(p); the quantiles at the plotting positions (i − ½)/n are returned, for a Q–Q plot.
    """
    if n <= dim + 1:
        raise ValueError(f"n = {n} is too small for {dim} dimensions")
    u = (np.arange(1, n + 1) - 0.5) / n
    return (n - 1) ** 2 / n * _sps.beta.ppf(u, dim / 2, (n - dim - 1) / 2)


def mahalanobis_sq(points: ArrayLike, mean: ArrayLike, cov: ArrayLike) -> NDArray[np.float64]:
    """Squared Mahalanobis distances ``(x − µ)ᵀ Σ⁻¹ (x − µ)`` of the rows of ``points`` (n, p)."""
    P = np.atleast_2d(np.asarray(points, dtype=float))
    d = P - np.asarray(mean, dtype=float)
    return np.einsum("ij,ij->i", d, np.linalg.solve(np.asarray(cov, dtype=float), d.T).T)


def ellipse_mass(radius: float | ArrayLike, dim: int = 2) -> NDArray[np.float64] | float:
    """Probability mass of N_dim(µ, Σ) inside the ellipsoid of Mahalanobis radius ``radius``.

    ``P(d² ≤ r²) = F_χ²(dim)(r²)``; for dim = 2 that is ``1 − exp(−r²/2)``: 39.3 %, 86.5 % and
    98.9 % for r = 1, 2, 3 (the thesis's "σ-ellipses", if read as Mahalanobis radius k).
    """
    return _sps.chi2.cdf(np.square(radius), dim)


def ellipse_radius(k: float | ArrayLike, dim: int = 2, convention: str = "mass") -> NDArray[np.float64] | float:
    """Mahalanobis radius of the "kσ" ellipse (dim = 2) or ellipsoid, in one of two conventions.

    ``"mass"`` (the report's): the ellipse holding the same probability as ±kσ of a 1-D normal
    (68.27 %, 95.45 %, 99.73 % for k = 1, 2, 3), radius ``√F⁻¹_χ²(dim)(F_χ²(1)(k²))`` — 1.515,
    2.486 and 3.439 for dim = 2. ``"radius"``: the ellipse of Mahalanobis radius k itself, whose
    mass is :func:`ellipse_mass` (39.3 %, 86.5 %, 98.9 % for dim = 2).
    """
    k = np.asarray(k, dtype=float)
    if convention == "radius":
        r = k
    elif convention == "mass":
        r = np.sqrt(_sps.chi2.ppf(_sps.chi2.cdf(k**2, 1), dim))
    else:
        raise ValueError(f"convention must be 'mass' or 'radius', got {convention!r}")
    return float(r) if r.ndim == 0 else r


def coverage(points: ArrayLike, mean: ArrayLike, cov: ArrayLike, radii: Sequence[float]) -> NDArray[np.float64]:
    """Share of the rows of ``points`` inside the ellipsoids of Mahalanobis radii ``radii``."""
    d2 = mahalanobis_sq(points, mean, cov)
    return np.array([float(np.mean(d2 <= r**2)) for r in radii])


def mean_test(mean_hat: ArrayLike, n: int, mean: ArrayLike, cov: ArrayLike) -> tuple[float, float]:
    """Test of ``µ = mean`` for the mean of n i.i.d. N_p(µ, cov) rows with cov known.

    ``n (µ̂ − µ)ᵀ Σ⁻¹ (µ̂ − µ) ~ χ²(p)`` exactly. Returns the statistic and its upper-tail p-value.
    """
    d = np.asarray(mean_hat, dtype=float) - np.asarray(mean, dtype=float)
    q = float(n * d @ np.linalg.solve(np.asarray(cov, dtype=float), d))
    return q, float(_sps.chi2.sf(q, d.size))


def covariance_test(cov_hat: ArrayLike, n: int, cov: ArrayLike) -> tuple[float, float]:
    """Likelihood-ratio test of ``Σ = cov`` from the unbiased sample covariance of n normal rows.

    With ν = n − 1 and ``M = Σ₀⁻¹ Σ̂``, the modified likelihood-ratio statistic
    ``ν [tr M − ln det M − p]`` times Bartlett's factor ``ρ = 1 − (2p² + 3p − 1)/(6ν(p + 1))``
    is χ² with p(p + 1)/2 degrees of freedom to O(ν⁻²) (R. J. Muirhead 1982, *Aspects of
    Multivariate Statistical Theory*, Thm. 8.4.7; T. W. Anderson 2003, §10.8). Returns the
    corrected statistic and its upper-tail p-value.
    """
    S = np.asarray(cov_hat, dtype=float)
    S0 = np.asarray(cov, dtype=float)
    dim = S.shape[0]
    nu = n - 1
    if nu <= dim:
        raise ValueError(f"n = {n} is too small for a {dim} × {dim} covariance test")
    M = np.linalg.solve(S0, S)
    sign, logdet = np.linalg.slogdet(M)
    if sign <= 0:
        raise ValueError("the sample covariance is not positive definite")
    rho = 1.0 - (2 * dim**2 + 3 * dim - 1) / (6.0 * nu * (dim + 1))
    stat = float(rho * nu * (np.trace(M) - logdet - dim))
    return stat, float(_sps.chi2.sf(stat, dim * (dim + 1) // 2))


#: The nine components compared by :func:`sampling_z_scores`: the mean, then Σ's m1 … m6 (4.59).
Z_KEYS = ("e_x", "e_y", "e_theta") + COV_KEYS


def sampling_z_scores(estimate: GroupStats, truth: GroupStats) -> dict[str, float]:
    """Differences estimate − truth of µ and of each entry of Σ, in standard errors of the estimate.

    The standard errors are those of an estimate from ``estimate.n`` i.i.d. N₃(µ, Σ) legs with
    the truth's µ, Σ: ``SE(µ̂_i) = √(Σ_ii / n)`` and, for the unbiased covariance (Wishart,
    ``(n − 1) Σ̂ ~ W₃(Σ, n − 1)``), ``SE(Σ̂_ij) = √((Σ_ij² + Σ_ii Σ_jj) / (n − 1))``. For a pipeline
    that recovers the truth each value is approximately standard normal.
    """
    n = estimate.n
    S = truth.cov
    idx = {"e_x": 0, "e_y": 1, "e_theta": 2}
    out = {}
    for key, i in idx.items():
        out[key] = (getattr(estimate, key) - getattr(truth, key)) / math.sqrt(S[i, i] / n)
    iu, ju = np.triu_indices(3)
    for key, i, j in zip(COV_KEYS, iu, ju, strict=True):
        se = math.sqrt((S[i, j] ** 2 + S[i, i] * S[j, j]) / (n - 1))
        out[key] = (getattr(estimate, key) - getattr(truth, key)) / se
    return out


def _key(g: GroupStats) -> tuple:
    return (g.trajectory, g.vx, g.vtheta, g.imu_ok)


def compare_with_truth(estimates: Sequence[GroupStats], truths: Sequence[GroupStats]) -> pd.DataFrame:
    """Each truth group (in its order) beside its estimate: sizes, z-scores and the two tests.

    Groups are matched by (trajectory, vx, vtheta, imu_ok). Columns: the keys, ``n``,
    ``n_outliers`` (the estimate's), ``n_truth``, ``n_outliers_truth``, ``z_<component>`` for
    the nine :data:`Z_KEYS` (:func:`sampling_z_scores`), ``mean_p`` (:func:`mean_test` with the
    truth's Σ) and ``cov_p`` (:func:`covariance_test`). A truth group without an estimate
    gets ``n`` 0 and NaN.
    """
    est = {_key(g): g for g in estimates}
    rows = []
    for t in truths:
        row = {"trajectory": t.trajectory, "vx": t.vx, "vtheta": t.vtheta, "imu_ok": t.imu_ok,
               "n_truth": t.n, "n_outliers_truth": t.n_outliers}  # fmt: skip
        e = est.get(_key(t))
        if e is None:
            rows.append(row | {"n": 0, "n_outliers": 0})
            continue
        row |= {"n": e.n, "n_outliers": e.n_outliers}
        row |= {f"z_{k}": v for k, v in sampling_z_scores(e, t).items()}
        row["mean_p"] = mean_test(e.mean, e.n, t.mean, t.cov)[1]
        row["cov_p"] = covariance_test(e.cov, e.n, t.cov)[1]
        rows.append(row)
    cols = ["trajectory", "vx", "vtheta", "imu_ok", "n", "n_outliers", "n_truth", "n_outliers_truth"]
    cols += [f"z_{k}" for k in Z_KEYS] + ["mean_p", "cov_p"]
    return pd.DataFrame(rows).reindex(columns=cols)


def exceedance_counts(
    truths: Sequence[GroupStats], sizes: Sequence[int], threshold: float = 2.0, n_rep: int = 2000, seed: int = 0
) -> NDArray[np.int64]:
    """How many z-scores of :func:`sampling_z_scores` exceed ``threshold`` in one draw, over many.

    For each of ``n_rep`` replicates, every truth group gets ``sizes[i]`` i.i.d. N₃(µ, Σ) legs
    (its µ, Σ); the nine z-scores of µ̂ and Σ̂ (unbiased) against the truth are formed as in
    :func:`sampling_z_scores`, and the ones with ``|z| > threshold`` counted over all groups. The
    spread of this count is what one draw's count (e.g. notebook 03's extracted − published) is
    to be read against: the z-scores of one group are correlated and those of Σ̂ are skewed, so
    the count is not Binomial(9·groups, P(|N(0, 1)| > threshold)).

    Returns
    -------
    ndarray of int, shape (n_rep,)
    """
    rng = np.random.default_rng(seed)
    iu, ju = np.triu_indices(3)
    counts = np.zeros(n_rep, dtype=np.int64)
    for g, n in zip(truths, sizes, strict=True):
        n = int(n)
        S, mu = g.cov, g.mean
        X = rng.standard_normal((n_rep, n, 3)) @ np.linalg.cholesky(S).T + mu
        m = X.mean(axis=1)
        D = X - m[:, None, :]
        C = np.swapaxes(D, 1, 2) @ D / (n - 1)
        z_mean = (m - mu) / np.sqrt(np.diag(S) / n)
        se = np.sqrt((S[iu, ju] ** 2 + S[iu, iu] * S[ju, ju]) / (n - 1))
        z_cov = (C[:, iu, ju] - S[iu, ju]) / se
        counts += (np.abs(z_mean) > threshold).sum(axis=1) + (np.abs(z_cov) > threshold).sum(axis=1)
    return counts
