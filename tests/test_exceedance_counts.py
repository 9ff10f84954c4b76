"""jou_lib.studies.normality.exceedance_counts: the count of |z| > 2 over simulated draws of a design."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as sps

from jou_lib.studies.normality import Z_KEYS, exceedance_counts, sampling_z_scores
from jou_lib.core.statistics import GroupStats, mean_and_covariance

C6 = (10e-6, -2e-6, -3e-6, 28e-6, 13e-6, 20e-6)


def _truth(n=20):
    return GroupStats("t", 0.5, 0.0, True, n, 0, 3.0, 0.05, -0.01, -0.007, *C6, source="test")


def test_counts_are_the_z_scores_of_sampling_z_scores():
    """One replicate re-drawn with the same generator: the count equals the one from sampling_z_scores."""
    g, n = _truth(), 12
    (count,) = exceedance_counts([g], [n], threshold=1.0, n_rep=1, seed=5)
    rng = np.random.default_rng(5)
    X = rng.standard_normal((1, n, 3)) @ np.linalg.cholesky(g.cov).T + g.mean
    mu, cov = mean_and_covariance(X[0], ddof=1)
    est = GroupStats("t", 0.5, 0.0, True, n, 0, 3.0, *mu, *cov[np.triu_indices(3)], source="x")
    z = sampling_z_scores(est, g)
    assert len(z) == len(Z_KEYS) and count == sum(abs(v) > 1.0 for v in z.values())


def test_large_groups_give_the_normal_rate():
    """With n large each z is ≈ N(0, 1): the mean count per component is P(|z| > 2) = 4.55 %."""
    counts = exceedance_counts([_truth()] * 3, [800] * 3, n_rep=3000, seed=6)
    rate = counts.mean() / (3 * 9)
    assert rate == pytest.approx(2 * sps.norm.sf(2), abs=0.004)


def test_small_groups_are_not_binomial():
    """Small n: the z-scores of Σ̂ are skewed and correlated — the spread differs from the binomial's."""
    counts = exceedance_counts([_truth()] * 14, [16] * 14, n_rep=4000, seed=7)
    p = counts.mean() / 126
    assert counts.var() > 1.1 * 126 * p * (1 - p)  # over-dispersed against Binomial(126, p)
