"""The outlier-rule study (jou_lib.studies.rule_checks): the vectorised rule against group_statistics,
its false-alarm rate against the Bonferroni bound, its power against the noncentral-F closed form,
and the study's bookkeeping. All seeded."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from jou_lib.pipeline.groups import group_statistics, outlier_mask
from jou_lib.studies.rule_checks import (
    inject_outlier,
    outlier_power_study,
    outlier_rule,
    proportion_interval,
    single_test_power,
)
from jou_lib.core.statistics import GroupStats

SIGMA = np.array([[10e-6, -2e-6, -3e-6], [-2e-6, 28e-6, 13e-6], [-3e-6, 13e-6, 20e-6]])  # m², m·rad, rad²


def _legs(X: np.ndarray) -> pd.DataFrame:
    return pd.DataFrame(X, columns=["e_x", "e_y", "e_theta"]).assign(
        trajectory="t", vx=0.5, vtheta=0.0, imu_ok=True, distance=3.0, d0=3.0, bag="b.bag", leg=np.arange(1, len(X) + 1)
    )


def test_vectorised_rule_is_group_statistics():
    """Same legs removed as jou_lib.pipeline.legs.group_statistics, on groups with 0–3 outliers of 2–8 σ."""
    rng = np.random.default_rng(21)
    L = np.linalg.cholesky(SIGMA)
    removed_any = 0
    for _ in range(120):
        n = int(rng.choice([5, 6, 9, 15, 30]))
        X = rng.standard_normal((n, 3)) @ L.T
        for j in range(int(rng.integers(0, 4))):
            X[j] += rng.uniform(2, 8) * rng.standard_normal(3) @ L.T
        _, removals = group_statistics(_legs(X), outlier_alpha=0.05)
        expected = outlier_mask(_legs(X), removals)
        assert np.array_equal(outlier_rule(X, 0.05), expected)
        removed_any += int(expected.sum() > 1)
    assert removed_any >= 10  # the repetition (more than one removal) was exercised


def test_vectorised_rule_batches_like_single_groups():
    rng = np.random.default_rng(22)
    X = rng.standard_normal((50, 12, 3))
    X[::3, 4] += 6.0
    batch = outlier_rule(X, 0.05)
    assert np.array_equal(batch, np.array([outlier_rule(x, 0.05) for x in X]))
    assert not outlier_rule(X, 0).any() and not outlier_rule(X, None).any()


def test_singular_group_is_not_tested():
    X = np.zeros((8, 3))
    X[:, 0] = np.arange(8.0)  # all legs on a line: no covariance
    X[7, 0] = 100.0
    _, removals = group_statistics(_legs(X), outlier_alpha=0.05)
    assert removals.reason.tolist() == ["no outlier test: singular covariance"]
    assert not outlier_rule(X, 0.05).any()


def test_rule_is_affine_invariant():
    """Legs → legs·B + c (B invertible): the same legs removed; so only n and the Mahalanobis size matter."""
    rng = np.random.default_rng(23)
    X = rng.standard_normal((400, 20, 3))
    X[:, 0] += 4.5 * np.array([0.0, 1.0, 0.0])
    B = np.array([[0.01, 0.002, 0.0], [-0.003, 0.02, 0.001], [0.0005, 0.004, 0.005]])
    a, b = outlier_rule(X, 0.05), outlier_rule(X @ B + np.array([0.05, -0.1, 0.02]), 0.05)
    assert a.sum() > 50 and np.array_equal(a, b)


def test_false_alarm_rate_without_outliers_is_at_most_alpha():
    """Gaussian groups: each p-value is exact, so Bonferroni bounds the family-wise rate by alpha."""
    alpha, reps = 0.05, 20000
    for n in (8, 40):
        rng = np.random.default_rng(24 + n)
        hits = int(outlier_rule(rng.standard_normal((reps, n, 3)), alpha).any(axis=1).sum())
        lo, hi = proportion_interval(hits, reps, 0.99)
        assert lo <= alpha  # not above the bound …
        assert hi >= alpha - alpha**2  # … and not far below it (Bonferroni is close to exact here)


def test_power_matches_the_noncentral_F_closed_form():
    """One leg displaced by k Mahalanobis units: the rule's power is the single test's (ncf), ± O(alpha)."""
    alpha, reps = 0.01, 6000
    for n, k in ((16, 4.0), (46, 3.0), (46, 5.0)):
        rng = np.random.default_rng(int(n * 10 + k))
        X = inject_outlier(rng.standard_normal((reps, n, 3)) @ np.linalg.cholesky(SIGMA).T, SIGMA, k, rng)
        power = outlier_rule(X, alpha)[:, 0].mean()
        closed = single_test_power(n, k, alpha)
        assert abs(power - closed) < 3.5 * np.sqrt(closed * (1 - closed) / reps) + alpha, (n, k, power, closed)


def test_single_test_power_limits():
    assert single_test_power(30, 0.0, 0.01) == pytest.approx(0.01 / 30, rel=1e-6)  # no shift: the level
    assert single_test_power(30, 12.0, 0.01) > 0.999
    assert single_test_power(60, 5.0) > single_test_power(20, 5.0) > single_test_power(20, 4.0)


def test_inject_outlier_sizes():
    rng = np.random.default_rng(25)
    X = np.zeros((500, 6, 3))
    Sinv = np.linalg.inv(SIGMA)
    Y = inject_outlier(X, SIGMA, 4.0, rng, "random")
    d = Y[:, 0]
    assert np.allclose(np.einsum("ri,ij,rj->r", d, Sinv, d), 16.0)  # exactly 4 Mahalanobis units
    assert np.all(Y[:, 1:] == 0) and np.all(X == 0)  # only leg 0, on a copy
    assert np.abs(d / np.linalg.norm(d, axis=1, keepdims=True)).std(axis=0).min() > 0.1  # directions vary
    Z = inject_outlier(X, SIGMA, 10.0, rng, "e_y")
    assert np.allclose(Z[:, 0], [0.0, 10 * np.sqrt(SIGMA[1, 1]), 0.0])
    with pytest.raises(ValueError):
        inject_outlier(X, SIGMA, 1.0, rng, "up")


def test_proportion_interval_is_clopper_pearson():
    for k, n in ((0, 50), (3, 50), (25, 50), (50, 50), (17, 2000)):
        ci = sps.binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
        assert proportion_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_outlier_power_study_table():
    g = GroupStats("t", 0.5, 0.0, True, 19, 1, 3.0, 0.0, 0.0, 0.0, *SIGMA[np.triu_indices(3)], source="test")
    study = outlier_power_study([g, (12, SIGMA)], ks=(0.0, 3.0, 10.0), n_rep=400, alpha=0.01, seed=3)
    assert study.n.tolist() == [20, 20, 20, 12, 12, 12] and study.k.tolist() == [0.0, 3.0, 10.0] * 2
    assert study.power.isna().tolist() == [True, False, False] * 2
    shifted = study[study.k > 0]
    assert (shifted.power_lo <= shifted.power).all() and (shifted.power <= shifted.power_hi).all()
    assert (study.false_alarm_lo <= study.false_alarm).all() and (study.false_alarm <= study.false_alarm_hi).all()
    big = study[study.k == 10]
    assert (big.power > 0.9).all()
    again = outlier_power_study([g, (12, SIGMA)], ks=(0.0, 3.0, 10.0), n_rep=400, alpha=0.01, seed=3)
    pd.testing.assert_frame_equal(study, again)  # seeded
    ey = outlier_power_study([g], ks=(10.0,), n_rep=50, direction="e_y")
    assert ey.k_mahalanobis.iloc[0] == pytest.approx(10 * np.sqrt(SIGMA[1, 1] * np.linalg.inv(SIGMA)[1, 1]))
