"""jou_lib.studies.clustered: the cluster-robust mean against known answers — the exact identity with the
one-sample t test of the cluster means (scipy) for equal cluster sizes, and a Monte Carlo with a known
intra-cluster correlation in which the cluster-robust standard error matches the true spread of the mean
and the naive one is too small by the design effect 1 + (m − 1)ρ; the test's size; Holm's adjustment on a
hand-computed family; the NEES verdicts with failures counted."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from jou_lib.studies.clustered import cluster_robust_mean, clustered_anees, clustered_mean_test, holm
from jou_lib.studies.validation import anees_bounds


def _clustered(rng, G, m, rho, mu=0.0, sigma=1.0):
    """G clusters of m values: x = µ + u_g + e_gi with Var u = ρσ², Var e = (1 − ρ)σ² (ICC ρ)."""
    u = rng.normal(0.0, math.sqrt(rho) * sigma, G)
    e = rng.normal(0.0, math.sqrt(1 - rho) * sigma, (G, m))
    return (mu + u[:, None] + e).ravel(), np.repeat(np.arange(G), m)


def test_equal_cluster_sizes_give_the_t_test_of_the_cluster_means():
    rng = np.random.default_rng(1)
    x, g = _clustered(rng, 6, 7, 0.4, mu=3.2)
    means = x.reshape(6, 7).mean(axis=1)
    res = clustered_mean_test(x, [f"trial_{k}" for k in g], null=3.0)
    assert res["se"] == pytest.approx(means.std(ddof=1) / math.sqrt(6), rel=1e-12)
    ref = stats.ttest_1samp(means, 3.0)
    assert res["t"] == pytest.approx(ref.statistic, rel=1e-12) and res["p"] == pytest.approx(ref.pvalue, rel=1e-10)
    ci = stats.t.interval(0.95, 5, loc=means.mean(), scale=res["se"])
    assert (res["lo"], res["hi"]) == pytest.approx(ci, rel=1e-12)
    assert res["clusters"] == 6 and res["n"] == 42
    assert res["dof"] == pytest.approx(5, rel=1e-12)  # G − 1 in closed form; Bell–McCaffrey's eigenvalues round (BLAS kernels differ)
    assert res["se_naive"] == pytest.approx(x.std(ddof=1) / math.sqrt(42))


def test_the_cluster_robust_se_matches_the_monte_carlo_spread_and_the_naive_one_does_not():
    rng = np.random.default_rng(7)
    G, m, rho = 40, 8, 0.3
    est = [cluster_robust_mean(*_clustered(rng, G, m, rho)) for _ in range(2000)]
    sd_mc = np.std([r["mean"] for r in est], ddof=1)
    true_sd = math.sqrt((1 + (m - 1) * rho) / (G * m))  # closed form of the mean's SD
    assert sd_mc == pytest.approx(true_sd, rel=0.05)  # the simulation itself
    se_cr = math.sqrt(np.mean([r["se"] ** 2 for r in est]))
    se_naive = math.sqrt(np.mean([r["se_naive"] ** 2 for r in est]))
    assert se_cr == pytest.approx(sd_mc, rel=0.06)
    deff = 1 + (m - 1) * rho
    assert se_naive == pytest.approx(sd_mc / math.sqrt(deff), rel=0.05)  # too small by √(design effect)
    assert se_naive < 0.65 * sd_mc
    assert np.mean([r["design_effect"] for r in est]) == pytest.approx(deff, rel=0.1)


def test_the_clustered_test_keeps_its_size_where_the_naive_bounds_do_not():
    """Five trials of nine legs with ICC 0.3, the null true: the t(4) test rejects ≈ 5 %; the naive
    interval x̄ ± 1.96 s/√N about a third of the time."""
    rng = np.random.default_rng(3)
    rej, naive = 0, 0
    for _ in range(2000):
        x, g = _clustered(rng, 5, 9, 0.3, mu=3.0)
        r = clustered_mean_test(x, g, 3.0)
        rej += r["p"] < 0.05
        naive += abs(r["mean"] - 3.0) > 1.96 * r["se_naive"]
    assert rej / 2000 == pytest.approx(0.05, abs=0.015)
    assert naive / 2000 > 0.25


def test_one_cluster_has_no_standard_error():
    r = clustered_mean_test([1.0, 2.0, 3.0], ["a"] * 3, 2.0)
    assert r["clusters"] == 1 and math.isnan(r["se"]) and math.isnan(r["p"]) and r["mean"] == 2.0
    with pytest.raises(ValueError, match="finite"):
        cluster_robust_mean([1.0, math.inf], ["a", "b"])
    with pytest.raises(ValueError):
        cluster_robust_mean([1.0, 2.0], ["a"])


def test_holm_on_a_hand_computed_family():
    # sorted 0.005, 0.01, 0.03, 0.04 -> 4·0.005, 3·0.01, 2·0.03, max(1·0.04, 0.06)
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(holm([0.5, np.nan, 0.01]), [0.5, np.nan, 0.02])  # a test not made is not counted
    np.testing.assert_allclose(holm([0.0, 0.9, 0.6]), [0.0, 1.0, 1.0])
    assert holm([]).size == 0
    with pytest.raises(ValueError):
        holm([1.5])


def test_clustered_anees_counts_a_failure_and_never_drops_it():
    nees = [2.0, 4.0, 3.0, 3.5, np.inf, 2.5]
    trials = ["a", "a", "b", "b", "c", "c"]
    r = clustered_anees(nees, trials)
    assert r["n"] == 6 and r["trials"] == 3 and r["failed"] == 1 and r["failed_trials"] == 1
    assert r["verdict"] == "fails" and r["naive_inside"] is False
    assert r["anees"] == pytest.approx(np.mean([2.0, 4.0, 3.0, 3.5, 2.5]))  # for reading only
    assert (r["anees_lo"], r["anees_hi"]) == anees_bounds(6)  # the bounds of all six legs
    assert r["trials_tested"] == 3
    ok = clustered_anees([2.9, 3.1, 3.0, 3.2, 2.8, 3.0], trials)
    assert ok["verdict"] == "not rejected" and ok["failed"] == 0 and ok["naive_inside"] is True
    far = clustered_anees([30.0, 31.0, 29.0, 33.0, 30.0, 28.0], trials)
    assert far["verdict"] == "rejected" and far["p"] < 0.05
    none = clustered_anees([np.inf, np.inf], ["a", "b"])
    assert none["verdict"] == "fails" and math.isnan(none["anees"]) and none["trials_tested"] == 0
