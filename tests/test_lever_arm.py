"""jou_lib.models.lever_arm: the mean model against the physics module and SE(2) compositions, the fits against
noise-free and noisy synthetic means, Paule–Mandel against its defining equation and a known between-group
variance, the batched bootstrap fits against the scalar scipy ones, and the nested tests on truths whose
answer is known."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from jou_lib.models import lever_arm as LA
from jou_lib.core.geometry import p, se2, se2_inv
from jou_lib.models.physical import PhysicsParams, arc, predict_mean, side_of_group
from jou_lib.studies.published import PUBLISHED_STATISTICS
from jou_lib.core.statistics import GroupStats, cov_to_vec
from jou_lib.io.formats import read_stats

VX = np.array([0.5] * 5 + [-0.5] * 5)
VT = np.array([0.0, 0.1, -0.1, 0.2, -0.2, 0.0, -0.1, 0.1, -0.2, 0.2])
SIDE = np.array([side_of_group(a, b) for a, b in zip(VX, VT)])


@pytest.fixture(scope="module")
def published():
    return read_stats(PUBLISHED_STATISTICS)


def _groups(estimate, n=40, cov=np.diag([10e-6, 20e-6, 25e-6]), rng=None, tau=(0.0, 0.0, 0.0)):
    """Groups of the five trajectories whose means are the model's (plus sampling noise Σ/n and a group
    effect N(0, diag τ²) when ``rng`` is given)."""
    mu = LA.predict_means(estimate, VX, VT, 3.0, SIDE)
    if rng is not None:
        mu = mu + rng.standard_normal(mu.shape) @ np.linalg.cholesky(cov / n).T + rng.standard_normal(mu.shape) * np.sqrt(tau)
    names = {0.0: "straight", 0.1: "p1", -0.1: "m1", 0.2: "p2", -0.2: "m2"}
    return [GroupStats(names[vt if vx > 0 else -vt], vx, vt, True, n, 0, 3.0, *m, *cov_to_vec(cov))
            for vx, vt, m in zip(VX, VT, mu)]  # fmt: skip


TRUTH = {"lever_x": 0.16, "lever_y": 0.03, "scale": 0.014, "drift": -0.004, "turn_bias": 0.01}
SPLIT = {"lever_x_forward": 0.12, "lever_y_forward": 0.03, "lever_x_backward": 0.20, "lever_y_backward": 0.03,
         "scale": 0.014, "drift": -0.004, "turn_bias": 0.01}  # fmt: skip


def test_parameter_names():
    assert LA.parameter_names() == ("lever_x", "lever_y", "scale", "drift", "turn_bias")
    assert LA.parameter_names("split", turn_bias=False)[:4] == ("lever_x_forward", "lever_y_forward", "lever_x_backward", "lever_y_backward")
    assert len(LA.parameter_names("split", "split", heading_scale=True)) == 12
    assert LA.parameter_names("none") == ("scale", "drift", "turn_bias")
    with pytest.raises(ValueError):
        LA.parameter_names("rigid")


def test_mean_model_is_the_physics_mean_per_direction():
    """predict_means (closed form) = physics.predict_mean (SE(2) products) of each direction's parameters."""
    got = LA.predict_means(SPLIT, VX, VT, 3.0, SIDE)
    for direction, sel in (("forward", VX > 0), ("backward", VX < 0)):
        v = LA.direction_values(SPLIT, direction)
        pm = PhysicsParams(lever_left=(v["lever_x"], v["lever_y"]), lever_right=(v["lever_x"], -v["lever_y"]),
                           scale=v["scale"], drift=v["drift"], turn_bias=v["turn_bias"])  # fmt: skip
        np.testing.assert_allclose(got[sel], predict_mean(pm, VX[sel], VT[sel], 3.0, SIDE[sel]), atol=1e-14)


def test_heading_scale_by_composition():
    """Odometry turning (1 + k)φ + ηd over (1 + ε)d, reference G⁻¹AG: e = p((G⁻¹AG)⁻¹ T_O) by matrices."""
    est = dict(TRUTH, heading_scale=0.03)
    got = LA.predict_means(est, VX, VT, 3.0, SIDE)
    for k in range(len(VX)):
        sg = np.sign(VX[k])
        phi = (VT[k] / 0.5 + est["turn_bias"]) * 3.0
        A = arc(phi / (sg * 3.0), sg * 3.0)
        th_o = phi * 1.03 + est["drift"] * 3.0
        s_o = sg * 3.0 * (1 + est["scale"])
        T_O = arc(th_o / s_o, s_o)
        G = se2(est["lever_x"], est["lever_y"] if SIDE[k] == "LEFT" else -est["lever_y"], 0.0)
        np.testing.assert_allclose(got[k], p(se2_inv(se2_inv(G) @ A @ G) @ T_O), atol=1e-14)


def test_fits_recover_noise_free_truths():
    f = LA.fit_means(_groups(TRUTH))
    assert f.chi2 < 1e-12 and f.dof == 30 - 5
    for k, v in TRUTH.items():
        assert f.estimate[k] == pytest.approx(v, abs=1e-8)
    fs = LA.fit_means(_groups(SPLIT), lever="split")
    for k, v in SPLIT.items():
        assert fs.estimate[k] == pytest.approx(v, abs=1e-8)
    assert LA.fit_means(_groups(SPLIT)).chi2 > 1e3  # a common lever arm cannot fit a split truth
    d = LA.lever_difference(fs)
    np.testing.assert_allclose(d["diff"], [0.08, 0.0], atol=1e-8)


def test_chi2_of_noisy_means_follows_its_distribution():
    """Means with Gaussian sampling noise of the stated covariance: χ² ~ χ²(dof), standard errors right."""
    rng = np.random.default_rng(0)
    chi2, z = [], []
    for _ in range(60):
        f = LA.fit_means(_groups(TRUTH, rng=rng))
        chi2.append(f.chi2)
        z.append((f.estimate["lever_x"] - TRUTH["lever_x"]) / f.stderr["lever_x"])
    assert stats.kstest(chi2, stats.chi2(25).cdf).pvalue > 0.01
    assert 0.7 < np.std(z) < 1.3 and abs(np.mean(z)) < 0.4


def test_paule_mandel_solves_its_equation_and_finds_a_known_tau():
    rng = np.random.default_rng(1)
    tau_true = np.array([(0.01) ** 2, (0.02) ** 2, (0.005) ** 2])
    est = []
    for _ in range(40):
        gs = _groups(TRUTH, rng=rng, tau=tau_true)
        tau, f = LA.between_group_variance(gs, rtol=1e-9, iterations=500)
        V = np.array([g.cov / g.n for g in gs])
        target = len(gs) - len(f.names) / 3
        for c in range(3):
            if tau[c] > 0:
                assert np.sum(f.residuals[:, c] ** 2 / (V[:, c, c] + tau[c])) == pytest.approx(target, rel=1e-6)
        est.append(np.sqrt(tau))
    np.testing.assert_allclose(np.mean(est, axis=0), np.sqrt(tau_true), rtol=0.25)
    tau0, _ = LA.between_group_variance(_groups(TRUTH, rng=rng))  # no group effect: τ small against the sampling sd
    assert np.all(np.sqrt(tau0) < 3 * np.sqrt(np.array([10e-6, 20e-6, 25e-6]) / 40))


def test_batched_fits_equal_the_scalar_ones(published):
    """The bootstrap's vectorised Levenberg–Marquardt + Paule–Mandel against scipy's least_squares + brentq."""
    used = [g for g in published if g.imu_ok]
    V = np.array([g.cov / g.n for g in used])
    tau0, f0 = LA.between_group_variance(used)
    rng = np.random.default_rng(2)
    mu = f0.predicted[None] + np.einsum("gij,bgj->bgi", np.linalg.cholesky(V + np.diag(tau0)), rng.standard_normal((6, len(used), 3)))
    f1 = LA.fit_means(used, lever="split")
    D = LA._Design(used, f1.names)
    X, tau, c2 = LA._batch_random_effects(D, mu, V, f1.x, tau0)
    for b in range(len(mu)):
        gb = [replace(g, e_x=m[0], e_y=m[1], e_theta=m[2]) for g, m in zip(used, mu[b])]
        t, f = LA.between_group_variance(gb, x0=f1.x, tau0=tau0, lever="split", rtol=1e-9, iterations=500)
        np.testing.assert_allclose(np.sqrt(tau[b]), np.sqrt(t), atol=1e-4)
        assert c2[b] == pytest.approx(f.chi2, abs=1e-3)
        np.testing.assert_allclose(X[b], f.x, atol=2e-4)


def test_nested_test_knows_a_rigid_from_a_split_lever_arm():
    """Truths with known answers: a rigid lever arm with group effects is not rejected by the
    bootstrap; lever arms 8 cm apart with small group effects are; the stated-error p-value is χ²."""
    rng = np.random.default_rng(3)
    tau = np.array([0.004, 0.004, 0.003]) ** 2
    rigid = LA.nested_test(_groups(TRUTH, rng=rng, tau=tau), {"lever": "common"}, {"lever": "split"}, n_boot=100, seed=1)
    assert rigid.p_boot > 0.05 and rigid.df == 2
    assert rigid.p_stated == pytest.approx(stats.chi2.sf(rigid.lr_stated, 2))
    assert rigid.p_chi2 == pytest.approx(stats.chi2.sf(rigid.lr, 2))
    split = LA.nested_test(_groups(SPLIT, rng=rng, tau=tau), {"lever": "common"}, {"lever": "split"}, n_boot=100, seed=1)
    assert split.p_boot < 0.02 and split.lr > 50
    d = LA.lever_difference(split.fits["alt"])
    assert abs(d["diff"][0] - 0.08) < 3 * d["se"][0]
    assert split.boot_lr.shape == (100,) and np.all(split.boot_lr > -1e-6)
    with pytest.raises(ValueError):
        LA.nested_test(_groups(TRUTH), {"lever": "split"}, {"lever": "common"}, n_boot=5)


def test_variant_table(published):
    tab = LA.variant_table(published, {"common": {"lever": "common"}, "split": {"lever": "split"}, "none": {"lever": "none"}})
    assert list(tab.index) == ["common", "split", "none"]
    assert tab.loc["split", "chi2"] < tab.loc["common", "chi2"] < tab.loc["none", "chi2"]  # nested: χ² can only fall
    assert tab.loc["common", "lever_x_forward"] == tab.loc["common", "lever_x_backward"]
    assert np.isnan(tab.loc["none", "lever_x_forward"])
