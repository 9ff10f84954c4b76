"""Small-sample cluster-robust inference (jou_lib.studies.clustered): CR2 with Bell–McCaffrey degrees of
freedom and the cluster jackknife against independent oracles — the dense matrix formulas (scipy's
matrix square root, the n × n residual maker), least squares refitted without each cluster, the closed
form of the mean (the t test of the cluster means for equal sizes), and a Monte Carlo with few clusters in
which CR1 with G − 1 degrees of freedom under-covers and CR2 with Bell–McCaffrey degrees of freedom
holds its nominal level; and what the design can detect."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import linalg, stats

from jou_lib.studies.clustered import (
    cluster_robust_mean, clustered_anees, clustered_mean_test, cr2_regression, detectable_anees,
)  # fmt: skip


def _design(rng, sizes, k=3):
    g = np.repeat(np.arange(len(sizes)), sizes)
    X = np.column_stack([np.ones(len(g))] + [rng.normal(size=len(g)) + rng.normal(size=len(sizes))[g] for _ in range(k - 1)])
    y = X @ np.arange(1.0, k + 1) + rng.normal(size=len(sizes))[g] + rng.normal(size=len(g)) * (1 + g % 2)
    return X, y, g


def _dense_oracle(X, y, g):
    """The textbook formulas with every matrix formed: A_g = (I − H_gg)^(-1/2) by scipy's sqrtm, the
    Bell–McCaffrey G matrix with the n × n residual maker, the jackknife by refitting."""
    n, k = X.shape
    B = np.linalg.inv(X.T @ X)
    beta = B @ X.T @ y
    r = y - X @ beta
    M = np.eye(n) - X @ B @ X.T
    ids = np.unique(g)
    meat = np.zeros((k, k))
    cols = {j: [] for j in range(k)}
    for c in ids:
        s = g == c
        A = np.real(linalg.sqrtm(np.linalg.inv(M[np.ix_(s, s)])))
        u = X[s].T @ A @ r[s]
        meat += np.outer(u, u)
        for j in range(k):
            col = np.zeros(n)
            col[s] = A @ X[s] @ B[:, j]
            cols[j].append(M @ col)
    cr2 = B @ meat @ B
    dof = []
    for j in range(k):
        Gm = np.column_stack(cols[j])
        lam = np.linalg.eigvalsh(Gm.T @ Gm)
        dof.append(lam.sum() ** 2 / (lam**2).sum())
    loo = np.array([np.linalg.lstsq(X[g != c], y[g != c], rcond=None)[0] for c in ids])
    d = loo - loo.mean(axis=0)
    jack = (len(ids) - 1) / len(ids) * d.T @ d
    return r, cr2, np.array(dof), jack, loo - beta


def test_cr2_the_bell_mccaffrey_dof_and_the_jackknife_are_the_dense_formulas():
    rng = np.random.default_rng(11)
    X, y, g = _design(rng, [3, 8, 5, 12, 4, 7])
    r, cr2, dof, jack, loo = _dense_oracle(X, y, g)
    out = cr2_regression(X, r, [f"u{c}" for c in g])
    np.testing.assert_allclose(out["cr2"], cr2, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(out["dof"], dof, rtol=1e-9)
    np.testing.assert_allclose(out["jackknife"], jack, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(out["leave_out"], loo, rtol=1e-9, atol=1e-12)
    # CR1: the sandwich with G/(G − 1)
    B = np.linalg.inv(X.T @ X)
    S = np.array([X[g == c].T @ r[g == c] for c in range(6)])
    np.testing.assert_allclose(out["cr1"], B @ S.T @ S @ B * 6 / 5, rtol=1e-12)
    assert np.all(out["dof"] < 5)  # unequal clusters: fewer degrees of freedom than G − 1
    assert np.all(np.diag(out["cr2"]) > np.diag(out["cr1"]) * 0.9)


def test_the_mean_is_the_intercept_only_regression_and_equal_sizes_give_the_t_test():
    rng = np.random.default_rng(2)
    sizes = [4, 9, 2, 6, 5]
    g = np.repeat(np.arange(5), sizes)
    x = rng.normal(size=len(g)) + rng.normal(size=5)[g]
    m = cluster_robust_mean(x, g)
    reg = cr2_regression(np.ones((len(x), 1)), x - x.mean(), g)
    assert m["se"] == pytest.approx(math.sqrt(reg["cr2"][0, 0]), rel=1e-12)
    assert m["dof"] == pytest.approx(reg["dof"][0], rel=1e-12)
    assert m["se_jackknife"] == pytest.approx(math.sqrt(reg["jackknife"][0, 0]), rel=1e-12)
    # equal sizes: CR2 = CR1 = the SD of the cluster means / √G, Bell–McCaffrey dof = G − 1
    xe = rng.normal(size=(6, 5)) + rng.normal(size=(6, 1))
    ge = np.repeat(np.arange(6), 5)
    eq = clustered_mean_test(xe.ravel(), ge, 0.0)
    ref = stats.ttest_1samp(xe.mean(axis=1), 0.0)
    assert eq["dof"] == pytest.approx(5.0, rel=1e-12) and eq["p"] == pytest.approx(ref.pvalue, rel=1e-10)
    assert eq["se"] == pytest.approx(cluster_robust_mean(xe.ravel(), ge, method="CR1")["se"], rel=1e-12)


def test_fewer_than_three_clusters_give_no_standard_error_and_an_untestable_verdict():
    r = cluster_robust_mean([1.0, 2.0, 3.0, 4.0], ["a", "a", "b", "b"])
    assert r["clusters"] == 2 and all(math.isnan(r[k]) for k in ("se", "lo", "hi", "dof"))
    v = clustered_anees([2.0, 40.0, 3.0, 90.0], ["a", "a", "b", "b"])
    assert v["verdict"] == "untestable here"


def test_what_the_design_can_detect():
    """One unit holding nearly all the NEES: the relative SE exceeds 1/t, no ANEES could be rejected,
    the verdict is 'untestable here' however large the mean; units that agree make a mean of 8 a
    rejection, and the detectable ANEES is where the t statistic crosses its quantile."""
    units = np.repeat(["a", "b", "c", "d", "e"], 4)
    one = np.where(units == "a", 5000.0, 3.0) + np.tile([0.0, 0.5, -0.5, 0.1], 5)
    v = clustered_anees(one, units)
    assert v["anees"] > 1000 and v["detectable"] == math.inf and v["verdict"] == "untestable here"
    agree = 8.0 + np.tile([0.0, 0.5, -0.5, 0.1], 5) + np.repeat([0.2, -0.1, 0.0, 0.3, -0.4], 4)
    w = clustered_anees(agree, units)
    assert w["verdict"] == "rejected" and 3 < w["detectable"] < w["anees"]
    # at the detectable ANEES the t statistic with the same relative SE is exactly the quantile
    rho = w["se"] / w["anees"]
    A = w["detectable"]
    assert (A - 3) / (rho * A) == pytest.approx(stats.t.ppf(0.975, w["dof"]), rel=1e-10)
    assert detectable_anees(math.nan, 5.0, 4.0) != detectable_anees(math.nan, 5.0, 4.0)  # NaN without an SE


def test_with_few_unequal_clusters_cr2_bm_holds_its_level_where_cr1_does_not():
    """Six clusters, one holding the covariate's extreme (high leverage), cluster effects: the 95 %
    interval of the slope by CR1 with G − 1 dof covers the truth visibly less often than 95 %; by CR2
    with Bell–McCaffrey dof within Monte Carlo error of it (or above: it is conservative)."""
    rng = np.random.default_rng(5)
    sizes = np.array([2, 3, 4, 6, 10, 15])
    g = np.repeat(np.arange(6), sizes)
    xg = np.array([4.0, 0.3, -0.2, 0.1, -0.4, 0.2])  # the first (small) cluster carries the slope
    X = np.column_stack([np.ones(len(g)), xg[g] + 0.3 * rng.normal(size=len(g))])
    B = np.linalg.inv(X.T @ X)
    cover1 = cover2 = 0
    reps = 1500
    for _ in range(reps):
        y = X @ [1.0, 0.5] + rng.normal(size=6)[g] + rng.normal(size=len(g))
        beta = B @ X.T @ y
        out = cr2_regression(X, y - X @ beta, g)
        h1 = stats.t.ppf(0.975, 5) * math.sqrt(out["cr1"][1, 1])
        h2 = stats.t.ppf(0.975, out["dof"][1]) * math.sqrt(out["cr2"][1, 1])
        cover1 += abs(beta[1] - 0.5) < h1
        cover2 += abs(beta[1] - 0.5) < h2
    mc = 2 * math.sqrt(0.95 * 0.05 / reps)
    assert cover1 / reps < 0.95 - 2 * mc, cover1 / reps
    assert cover2 / reps > 0.95 - mc, cover2 / reps
