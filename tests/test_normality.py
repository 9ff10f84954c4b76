"""Tests of jou_lib.studies.normality. Oracles: direct (loop) computations of Mardia's statistics,
scipy's distributions, the uniformity of p-values on Gaussian samples (KS test across seeds),
and samples that are clearly not normal."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as sps

from jou_lib.studies.normality import (
    Z_KEYS,
    compare_with_truth,
    coverage,
    covariance_test,
    ellipse_mass,
    ellipse_radius,
    mahalanobis_sq,
    mardia_test,
    mean_test,
    sampling_z_scores,
    squared_radius_quantiles,
)
from jou_lib.core.statistics import GroupStats, cov_to_vec, mean_and_covariance

# a correlated 3-D law with the scales of a leg error (m, m, rad)
L = np.array([[3e-3, 0.0, 0.0], [-1e-3, 5e-3, 0.0], [-1e-3, 2e-3, 4e-3]])
SIGMA = L @ L.T
MU = np.array([0.048, -0.009, -0.007])


def _gauss(seed, n):
    return MU + np.random.default_rng([seed, n]).standard_normal((n, 3)) @ L.T


def _direct_mardia(X):
    """Mardia's b1, b2 written with explicit loops over the pairs, from the 1/n covariance."""
    n = len(X)
    xbar = X.mean(axis=0)
    S = sum(np.outer(x - xbar, x - xbar) for x in X) / n
    Si = np.linalg.inv(S)
    b1 = sum(float((X[i] - xbar) @ Si @ (X[j] - xbar)) ** 3 for i in range(n) for j in range(n)) / n**2
    b2 = sum(float((x - xbar) @ Si @ (x - xbar)) ** 2 for x in X) / n
    return b1, b2


def test_mardia_statistics_match_a_direct_computation():
    X = _gauss(0, 23)
    r = mardia_test(X, small_sample=False)
    b1, b2 = _direct_mardia(X)
    assert r.b1 == pytest.approx(b1, rel=1e-10) and r.b2 == pytest.approx(b2, rel=1e-10)
    assert (r.n, r.dim, r.skewness_df) == (23, 3, 10)
    assert r.skewness == pytest.approx(23 * b1 / 6, rel=1e-12)
    assert r.kurtosis == pytest.approx((b2 - 15) / math.sqrt(8 * 15 / 23), rel=1e-12)
    assert r.skewness_p == pytest.approx(sps.chi2.sf(23 * b1 / 6, 10), rel=1e-12)
    assert r.kurtosis_p == pytest.approx(2 * sps.norm.sf(abs(r.kurtosis)), rel=1e-12)
    # the small-sample forms (Mardia 1974): skewness factor, exact mean and variance of b2
    s = mardia_test(X)
    n, p = 23, 3
    k = (p + 1) * (n + 1) * (n + 3) / (n * ((n + 1) * (p + 1) - 6))
    var = 8 * p * (p + 2) * (n - 3) * (n - p - 1) * (n - p + 1) / ((n + 1) ** 2 * (n + 3) * (n + 5))
    assert s.skewness == pytest.approx(k * n * b1 / 6, rel=1e-12)
    assert s.kurtosis == pytest.approx((b2 - p * (p + 2) * (n - 1) / (n + 1)) / math.sqrt(var), rel=1e-12)


def test_mardia_is_affine_invariant():
    X = _gauss(1, 40)
    A = np.array([[2.0, 0.3, -1.0], [0.0, -0.5, 0.2], [1.0, 1.0, 4.0]])
    r, s = mardia_test(X), mardia_test(X @ A.T + [5.0, -3.0, 1.0])
    assert (s.b1, s.b2) == pytest.approx((r.b1, r.b2), rel=1e-8)


def test_mardia_b2_bounds_and_one_dimensional_case():
    # p = 1: b1 is the squared sample skewness and b2 the sample kurtosis (scipy's, biased)
    x = np.random.default_rng(3).gamma(2.0, size=(300, 1))
    r = mardia_test(x, small_sample=False)
    assert r.b1 == pytest.approx(sps.skew(x[:, 0]) ** 2, rel=1e-10)
    assert r.b2 == pytest.approx(sps.kurtosis(x[:, 0], fisher=False), rel=1e-10)
    assert r.skewness_df == 1


@pytest.mark.parametrize("n", [20, 60])
def test_mardia_p_values_are_uniform_on_gaussian_samples(n):
    res = [mardia_test(_gauss(seed, n)) for seed in range(300)]
    for name in ("skewness_p", "kurtosis_p"):
        pv = np.array([getattr(r, name) for r in res])
        assert sps.kstest(pv, "uniform").pvalue > 0.01, name
        assert 0.02 < np.mean(pv < 0.05) < 0.09, name
    assert np.mean([r.p_value < 0.05 for r in res]) < 0.1


@pytest.mark.parametrize(
    "draw",
    [
        lambda rng, n: rng.exponential(size=(n, 3)),  # skewed
        lambda rng, n: rng.standard_t(3, size=(n, 3)),  # heavy tails
        # contaminated: 10 % of the legs 6σ off in one component (a cluster of gross errors)
        lambda rng, n: rng.standard_normal((n, 3)) + (rng.random((n, 1)) < 0.1) * np.array([6.0, 0.0, 0.0]),
    ],
    ids=["exponential", "student-t3", "mixture"],
)
def test_mardia_rejects_clearly_non_normal_samples(draw):
    r = mardia_test(draw(np.random.default_rng(7), 200))
    assert r.p_value < 1e-6


def test_mardia_input_errors():
    with pytest.raises(ValueError, match="too few"):
        mardia_test(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="2-D"):
        mardia_test(np.zeros(10))
    with pytest.raises(ValueError, match="non-finite"):
        mardia_test(np.full((10, 3), np.nan))


def test_ellipse_conventions():
    # mass: the 1-D ±kσ probabilities in 2-D; radius: k itself, holding 1 − exp(−k²/2)
    r = ellipse_radius([1, 2, 3])
    np.testing.assert_allclose(ellipse_mass(r), [0.682689, 0.954500, 0.997300], atol=1e-6)
    np.testing.assert_allclose(r, [1.515, 2.486, 3.439], atol=1e-3)
    np.testing.assert_allclose(ellipse_radius([1, 2, 3], convention="radius"), [1, 2, 3])
    np.testing.assert_allclose(ellipse_mass([1.0, 2.0, 3.0]), 1 - np.exp(-np.array([1, 4, 9]) / 2))
    assert ellipse_radius(1.0, dim=1) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="convention"):
        ellipse_radius(1, convention="sigma")


def test_mahalanobis_and_coverage():
    X = np.random.default_rng(4).standard_normal((20000, 2)) @ L[:2, :2].T
    d2 = mahalanobis_sq(X[:5], [0, 0], SIGMA[:2, :2])
    direct = [x @ np.linalg.inv(SIGMA[:2, :2]) @ x for x in X[:5]]
    np.testing.assert_allclose(d2, direct, rtol=1e-10)
    cov = coverage(X, [0, 0], SIGMA[:2, :2], ellipse_radius([1, 2, 3]))
    np.testing.assert_allclose(cov, [0.6827, 0.9545, 0.9973], atol=0.01)


def _stats(X, n_outliers=0):
    mu, S = mean_and_covariance(X)
    v = cov_to_vec(S)
    return GroupStats("t", 0.5, 0.0, True, len(X), n_outliers, 3.0, *mu, *v)


TRUTH = GroupStats("t", 0.5, 0.0, True, 40, 0, 3.0, *MU, *cov_to_vec(SIGMA))


def test_sampling_z_scores_are_standard_normal_and_exact_on_the_truth():
    z = {k: [] for k in Z_KEYS}
    pm, pc = [], []
    for seed in range(400):
        X = _gauss(seed, 40)
        est = _stats(X)
        for k, v in sampling_z_scores(est, TRUTH).items():
            z[k].append(v)
        pm.append(mean_test(est.mean, est.n, MU, SIGMA)[1])
        pc.append(covariance_test(est.cov, est.n, SIGMA)[1])
    for k, v in z.items():
        assert abs(np.mean(v)) < 0.2 and 0.85 < np.std(v) < 1.15, k
    assert sps.kstest(pm, "uniform").pvalue > 0.01
    assert sps.kstest(pc, "uniform").pvalue > 0.01
    assert all(v == 0 for v in sampling_z_scores(TRUTH, TRUTH).values())


def test_mean_and_covariance_tests_detect_a_wrong_truth():
    X = _gauss(9, 60)
    est = _stats(X)
    assert mean_test(est.mean, 60, MU + [0.003, 0, 0], SIGMA)[1] < 1e-6  # 1σ of one leg off
    assert covariance_test(est.cov, 60, SIGMA * 3.0)[1] < 1e-6
    q, pv = mean_test(est.mean, 60, MU, SIGMA)
    d = est.mean - MU
    assert q == pytest.approx(60 * d @ np.linalg.inv(SIGMA) @ d) and pv == pytest.approx(sps.chi2.sf(q, 3))
    # the LR statistic against a direct formula
    M = np.linalg.inv(SIGMA) @ est.cov
    rho = 1 - (2 * 9 + 9 - 1) / (6 * 59 * 4)
    expect = rho * 59 * (np.trace(M) - np.log(np.linalg.det(M)) - 3)
    assert covariance_test(est.cov, 60, SIGMA)[0] == pytest.approx(expect, rel=1e-10)
    with pytest.raises(ValueError, match="too small"):
        covariance_test(est.cov, 4, SIGMA)


def test_squared_radius_quantiles_are_the_exact_law_of_in_sample_distances():
    n = 25
    d2 = []
    for seed in range(400):
        X = _gauss(seed, n)
        mu, S = mean_and_covariance(X)
        d2.append(np.sort(mahalanobis_sq(X, mu, S)))
    d2 = np.array(d2)
    assert np.allclose(d2.sum(axis=1), (n - 1) * 3)  # Σ d² = (n − 1) p identically
    q = squared_radius_quantiles(n)
    # the mean order statistics follow the Beta quantiles closely (not χ²(3)'s)
    np.testing.assert_allclose(d2.mean(axis=0)[5:], q[5:], rtol=0.04)
    assert q[-1] < (n - 1) ** 2 / n and np.all(np.diff(q) > 0)
    pooled = d2.ravel() / ((n - 1) ** 2 / n)
    assert sps.kstest(pooled[::7], sps.beta(1.5, (n - 4) / 2).cdf).pvalue > 0.01
    with pytest.raises(ValueError):
        squared_radius_quantiles(4)


def test_compare_with_truth_matches_groups_by_key():
    est = [_stats(_gauss(1, 40))]
    other = GroupStats("missing", 0.5, 0.2, True, 30, 0, 3.0, *MU, *cov_to_vec(SIGMA))
    df = compare_with_truth(est[:1], [other, TRUTH])
    assert df["trajectory"].tolist() == ["missing", "t"]
    assert df.loc[0, "n"] == 0 and np.isnan(df.loc[0, "z_e_x"])
    z = sampling_z_scores(est[0], TRUTH)
    assert [df.loc[1, f"z_{k}"] for k in Z_KEYS] == [z[k] for k in Z_KEYS]
    assert df.loc[1, "mean_p"] == mean_test(est[0].mean, 40, MU, SIGMA)[1]
    assert df.loc[1, "cov_p"] == covariance_test(est[0].cov, 40, SIGMA)[1]
    assert (df.loc[1, "n"], df.loc[1, "n_truth"]) == (40, 40)
