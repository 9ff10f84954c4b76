"""Tests of jou_lib.pipeline.groups: group statistics and the outlier rule. Oracles: numpy.cov, scipy's F."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from jou_lib.errors import JouError
from jou_lib.io.formats.legs import LEG_COLUMNS, write_legs
from jou_lib.pipeline.groups import (
    REMOVAL_COLUMNS,
    group_d0,
    group_statistics,
    leave_one_out_outlier_test,
)

NS = 1_000_000_000

# --- group statistics and the outlier rule ---------------------------------------------------

SIGMA = np.array([[10.5, -1.8, -3.0], [-1.8, 28.2, 13.2], [-3.0, 13.2, 19.7]]) * 1e-6  # thesis-like
MU = np.array([0.048, -0.009, -0.007])


def _group(rng, n, traj="straight", vx=0.5, vtheta=0.0, imu_ok=True, dist=3.01):
    e = rng.multivariate_normal(MU, SIGMA, size=n)
    return pd.DataFrame(
        {"trajectory": traj, "vx": vx, "vtheta": vtheta, "imu_ok": imu_ok,
         "e_x": e[:, 0], "e_y": e[:, 1], "e_theta": e[:, 2], "distance": dist + rng.normal(0, 0.01, n),
         "bag": "a.bag", "leg": np.arange(1, n + 1), "loop": np.arange(1, n + 1),
         "direction": "forward" if vx > 0 else "backward", "d0": 3.0}
    )  # fmt: skip


def test_leave_one_out_statistic_is_exactly_F():
    # the p-value of one leg against the others is uniform for Gaussian legs (Hotelling)
    rng = np.random.default_rng(13)
    n = 8
    pv = np.array([leave_one_out_outlier_test(rng.multivariate_normal(MU, SIGMA, n))[3][0] for _ in range(3000)])
    assert sps.kstest(pv, "uniform").pvalue > 1e-3
    with pytest.raises(ValueError):
        leave_one_out_outlier_test(np.zeros((4, 3)))


def test_leave_one_out_matches_direct_formula():
    rng = np.random.default_rng(14)
    X = rng.multivariate_normal(MU, SIGMA, 12)
    d2, T2, F, pv = leave_one_out_outlier_test(X)
    o = np.delete(X, 5, axis=0)
    diff = X[5] - o.mean(axis=0)
    ref = diff @ np.linalg.inv(np.cov(o, rowvar=False)) @ diff
    m, dim = 11, 3
    assert d2[5] == pytest.approx(ref, rel=1e-10)
    assert T2[5] == pytest.approx(ref * m / (m + 1), rel=1e-10)
    assert F[5] == pytest.approx(T2[5] * (m - dim) / (dim * (m - 1)), rel=1e-10)
    assert pv[5] == pytest.approx(sps.f.sf(F[5], dim, m - dim), rel=1e-10)


def test_gross_outlier_removed_exactly():
    rng = np.random.default_rng(15)
    legs = _group(rng, 40)
    legs.loc[17, "e_y"] += 0.05  # ≈ 9 standard deviations
    groups, rem = group_statistics(legs)
    assert list(rem.columns) == list(REMOVAL_COLUMNS)
    out = rem[rem.reason == "outlier"]
    assert out["leg"].tolist() == [18]
    assert out["p_value"].iloc[0] < out["threshold"].iloc[0] == pytest.approx(0.01 / 40)
    (g,) = groups
    assert g.n == 39 and g.n_outliers == 1
    kept = legs.drop(index=17)[["e_x", "e_y", "e_theta"]].to_numpy()
    np.testing.assert_allclose(g.mean, kept.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(g.cov, np.cov(kept, rowvar=False), rtol=1e-12)
    # ddof = 0: the 1/n normalisation of (4.56)
    g0 = group_statistics(legs, ddof=0)[0][0]
    np.testing.assert_allclose(g0.cov, np.cov(kept, rowvar=False, ddof=0), rtol=1e-12)
    # alpha None: no removal
    gn = group_statistics(legs, outlier_alpha=None)[0][0]
    assert gn.n == 40 and gn.n_outliers == 0


def test_false_removal_rate_is_calibrated():
    rng = np.random.default_rng(16)
    frames = [_group(rng, 30, traj=f"t{k}") for k in range(200)]
    groups, rem = group_statistics(pd.concat(frames, ignore_index=True), outlier_alpha=0.01)
    assert len(groups) == 200
    rate = rem[rem.reason == "outlier"]["trajectory"].nunique() / 200
    assert 0.0 <= rate <= 0.06


def test_stats_equal_numpy_cov_and_keys():
    rng = np.random.default_rng(17)
    legs = pd.concat(
        [_group(rng, 20, vtheta=0.1), _group(rng, 15, vx=-0.5, vtheta=-0.1), _group(rng, 12, vtheta=0.1, imu_ok=False)],
        ignore_index=True,
    )
    groups, _ = group_statistics(legs, outlier_alpha=0)
    assert [(g.vx, g.vtheta, g.imu_ok, g.n) for g in groups] == [
        (0.5, 0.1, True, 20),
        (-0.5, -0.1, True, 15),
        (0.5, 0.1, False, 12),
    ]
    for g in groups:
        sel = legs[(legs.vx == g.vx) & (legs.vtheta == g.vtheta) & (legs.imu_ok == g.imu_ok)]
        e = sel[["e_x", "e_y", "e_theta"]].to_numpy()
        np.testing.assert_allclose(g.mean, e.mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(g.cov, np.cov(e, rowvar=False), rtol=1e-12)
        assert g.d0 == 3.0
        assert g.source == "jou stats from legs"


def test_small_groups_reported_not_fitted(tmp_path):
    rng = np.random.default_rng(18)
    legs = pd.concat([_group(rng, 10), _group(rng, 3, vtheta=0.2), _group(rng, 4, vtheta=-0.2)], ignore_index=True)
    f = tmp_path / "LEGS.csv"
    full = pd.DataFrame({c: legs[c] if c in legs else 0.0 for c in LEG_COLUMNS})
    full["side"], full["baglist"], full["t_start_ns"], full["t_end_ns"] = "LEFT", "x", 0, 1
    write_legs(full, f)
    groups, rem = group_statistics([f])
    assert [(g.vtheta, g.n) for g in groups] == [(0.0, 10), (-0.2, 4)]
    assert groups[0].source == "jou stats from LEGS.csv"
    small = rem[rem.reason == "too few legs"]
    assert small[["vtheta", "n_group"]].values.tolist() == [[0.2, 3]]
    assert rem[rem.reason == "no outlier test"]["vtheta"].tolist() == [-0.2]
    with pytest.raises(JouError, match="no group has 4 or more legs"):
        group_statistics(_group(rng, 3))


def test_group_d0():
    assert group_d0([2.9, 3.05, 3.1], 3.0) == 3.0
    assert group_d0([2.74, 2.75, 2.76], 3.0) == 3.0  # the triplet frame's path on an arc at vθ = 0.2
    assert group_d0([2.0004, 2.0006, 2.0], d0=2.0) == 2.0
    assert group_d0([1.2342, 1.2341, 1.2343], d0=None) == 1.234
    with pytest.raises(JouError, match="not near d0 = 3 m"):
        group_d0([2.0, 2.0], 3.0)


def test_d0_travels_with_the_legs():
    """d0 comes from the legs' own column (the setup's leg length): no --d0 needed; a group with
    two d0 values, or legs without one, is an error unless d0 is given."""
    rng = np.random.default_rng(21)
    legs = _group(rng, 12, dist=2.0)
    legs["d0"] = 2.0
    groups, _ = group_statistics(legs)
    assert groups[0].d0 == 2.0
    with pytest.raises(JouError, match="not near d0 = 3 m"):
        group_statistics(legs, d0=3.0)
    mixed = legs.copy()
    mixed.loc[0, "d0"] = 2.5
    with pytest.raises(JouError, match="different d0"):
        group_statistics(mixed)
    old = legs.drop(columns="d0")
    with pytest.raises(JouError, match="give the leg length"):
        group_statistics(old)
    assert group_statistics(old, d0=2.0)[0][0].d0 == 2.0
