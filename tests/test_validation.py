"""The physical model (jou_lib.models.physical) and the validation (jou_lib.studies.validation) against closed forms,
Monte Carlo and the thesis's published statistics. No bags here (see test_validation_tracks.py)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from jou_lib.models.accumulator import UncertaintyAccumulator, per_metre_noise
from jou_lib.core.geometry import p, se2, se2_inv
from jou_lib.models.quadratic import QuadraticModel, SideFit, fit_model
from jou_lib.io.formats import read_model, read_physical_model
from jou_lib.models.physical import PhysicalModel, PhysicsParams, adjoint, arc, fit_physical_model, frame_offset_error, noise_design, predict, predict_cov, predict_mean, simulate_leg_errors, wishart_cov
from jou_lib.io.formats import write_physical_model
from jou_lib.studies.published import PUBLISHED_MODEL, PUBLISHED_STATISTICS
from jou_lib.core.statistics import cov_to_vec, mean_and_covariance, vec_to_cov
from jou_lib.io.formats import read_stats
from jou_lib.studies import validation as V

ZERO = PhysicsParams(lever_left=(0.0, 0.0), lever_right=(0.0, 0.0), scale=0.0, drift=0.0, turn_bias=0.0)


@pytest.fixture(scope="module")
def published():
    return read_stats(PUBLISHED_STATISTICS)


# --- the closed forms --------------------------------------------------------------------------


@pytest.mark.parametrize("phi", [0.0, 0.3, -0.6, 1.2, -1.2])
@pytest.mark.parametrize("lever", [(-0.10, 0.22), (0.15, 0.03), (0.0, -0.3)])
def test_lever_arm_closed_form(phi, lever):
    """(L): e = p(G⁻¹ A⁻¹ G A) of a perfect odometry, for any arc with heading change φ."""
    for sigma in (3.0, -3.0, 1.0):
        A = arc(phi / sigma, sigma)
        G = se2(*lever, 0.0)
        T_L = se2_inv(G) @ A @ G
        np.testing.assert_allclose(frame_offset_error(phi, lever), p(se2_inv(T_L) @ A), atol=1e-14)
    e = frame_offset_error(phi, lever)
    if abs(phi) <= 0.3:  # small φ: e_x ≈ φ ℓy − φ² ℓx / 2, e_y ≈ −φ ℓx − φ² ℓy / 2
        np.testing.assert_allclose(e[:2], [phi * lever[1] - phi**2 * lever[0] / 2, -phi * lever[0] - phi**2 * lever[1] / 2], atol=abs(phi) ** 3)


def test_predict_mean_decomposes_into_lever_and_odometry():
    pm = PhysicsParams()
    for vx, vt in ((0.5, 0.2), (-0.5, -0.1), (0.5, 0.0)):
        side = "LEFT" if (vt if vx > 0 else -vt) >= 0 else "RIGHT"
        phi = (vt / 0.5 + pm.turn_bias) * 3.0
        odo = predict_mean(replace_lever(pm, (0.0, 0.0)), vx, vt, 3.0, side)
        np.testing.assert_allclose(predict_mean(pm, vx, vt, 3.0, side), frame_offset_error(phi, pm.lever(side)) + odo, atol=1e-15)
        # the lever arm alone: the closed form; no odometry error and no lever arm: zero
        np.testing.assert_allclose(predict_mean(replace_lever(ZERO, pm.lever(side)), vx, vt, 3.0, side), frame_offset_error(vt / 0.5 * 3, pm.lever(side)), atol=1e-15)
        np.testing.assert_allclose(predict_mean(ZERO, vx, vt, 3.0, side), 0.0, atol=1e-15)


def replace_lever(pm, lev):
    from dataclasses import replace

    return replace(pm, lever_left=lev, lever_right=(lev[0], -lev[1]) if lev != (0.0, 0.0) else lev)


def test_noise_design_straight_closed_form():
    """Straight leg: Σ = [[d qxx, d qxy + d²/2 qxθ, d qxθ], [·, d qyy + d² qyθ + d³/3 qθθ, d qyθ + d²/2 qθθ], [·, ·, d qθθ]]."""
    Q = np.array([[2.0, 0.3, 0.1], [0.3, 1.0, 0.2], [0.1, 0.2, 4.0]]) * 1e-6
    d = 3.0
    S = vec_to_cov(noise_design(ZERO, 0.5, 0.0, d) @ cov_to_vec(Q))
    want = np.array([
        [d * Q[0, 0], d * Q[0, 1] + d**2 / 2 * Q[0, 2], d * Q[0, 2]],
        [0, d * Q[1, 1] + d**2 * Q[1, 2] + d**3 / 3 * Q[2, 2], d * Q[1, 2] + d**2 / 2 * Q[2, 2]],
        [0, 0, d * Q[2, 2]],
    ])  # fmt: skip
    want = np.triu(want) + np.triu(want, 1).T
    np.testing.assert_allclose(S, want, rtol=1e-12)
    # backward: the lateral–heading correlation changes sign
    Sb = vec_to_cov(noise_design(ZERO, -0.5, 0.0, d) @ cov_to_vec(np.diag([0, 0, 1.0])))
    assert Sb[1, 2] == pytest.approx(-d**2 / 2) and Sb[1, 1] == pytest.approx(d**3 / 3)


def test_predictions_match_monte_carlo_of_the_compounded_physics():
    """predict() (closed form, first order) against 6000 legs compounded step by step."""
    pm = PhysicsParams()
    rng = np.random.default_rng(3)
    for vx, vt, side in ((0.5, 0.2, "LEFT"), (-0.5, 0.2, "RIGHT")):
        e, at = simulate_leg_errors(pm, np.full(6000, vx), np.full(6000, vt), 3.0, side, rng, checkpoints=(1 / 3,))
        for E, d in ((e, 3.0), (at[:, 0], 1.0)):
            mu, S = mean_and_covariance(E)
            m, C = predict(pm, vx, vt, d, side)
            se = np.sqrt(np.diag(C) / len(E))
            assert np.all(np.abs(mu - m) < 4 * se + 2e-6), (mu, m)
            sd = np.sqrt(np.diag(wishart_cov(C, len(E))))
            assert np.all(np.abs(cov_to_vec(S) - cov_to_vec(C)) < 4 * sd + 0.02 * np.abs(cov_to_vec(C))), (S, C)
    # s³: the lateral variance of a straight leg at 3 m is ≈ 27× that at 1 m when heading noise dominates
    C1, C3 = predict_cov(pm, 0.5, 0.0, 1.0), predict_cov(pm, 0.5, 0.0, 3.0)
    assert 15 < C3[1, 1] / C1[1, 1] < 27


def test_adjoint():
    T = se2(0.3, -0.2, 0.7)
    xi = np.array([0.01, -0.02, 0.005])
    lhs = T @ se2(*xi) @ se2_inv(T)
    np.testing.assert_allclose(p(lhs), adjoint(T) @ xi, atol=1e-5)


# --- the physical fit ----------------------------------------------------------------------------


def test_fit_recovers_the_truth_and_the_null_is_rejected():
    pm = PhysicsParams()
    rng = np.random.default_rng(8)
    groups, _ = V.draw_groups(pm, 40, rng)
    fit = fit_physical_model(groups)
    truth = {"lever_x": -0.10, "lever_y": 0.22, "scale": pm.scale, "drift": pm.drift, "turn_bias": pm.turn_bias,
             "q_long": pm.q_long, "q_theta": pm.q_theta}  # fmt: skip
    for k, v in truth.items():
        assert abs(fit.estimate[k] - v) < 4 * fit.stderr[k], (k, fit.estimate[k], v, fit.stderr[k])
    assert fit.chi2_mean < stats.chi2.ppf(0.999, fit.dof_mean) and not fit.inflated_mean
    null = fit_physical_model(groups, lever="none")
    assert null.chi2_mean > 100 * fit.chi2_mean
    side = fit_physical_model(groups, lever="per_side")
    assert abs(side.estimate["lever_right_y"] + 0.22) < 4 * side.stderr["lever_right_y"]


def test_physical_model_file_round_trip(tmp_path):
    pm = PhysicsParams(scale=0.02, q_lat=3e-7)
    write_physical_model(pm, tmp_path / "m.yaml", d0=3.0)
    m = read_physical_model(tmp_path / "m.yaml")
    assert m.params == pm and m.d0 == 3.0
    (tmp_path / "bad.yaml").write_text("kind: physical\nq_theta: -1\n")
    with pytest.raises(Exception, match="q_theta"):
        read_physical_model(tmp_path / "bad.yaml")


# --- 1. intervals --------------------------------------------------------------------------------


def test_sampling_intervals_propagate_exactly(published):
    ci = V.coefficient_intervals(published, "sampling")
    assert len(ci) == 2 * 9 * 3 and (ci["lower"] < ci["estimate"]).all() and (ci["estimate"] < ci["upper"]).all()
    # by hand for forward e_y, term b: Var = Σ_g (A⁺)²_bg σ²_g / n_g
    used = [g for g in published if g.imu_ok and g.vx > 0]
    A = np.column_stack([[g.vtheta**2 for g in used], [g.vtheta for g in used], np.ones(len(used))])
    P = np.linalg.pinv(A)
    var = sum(P[1, k] ** 2 * g.c_yy / g.n for k, g in enumerate(used))
    row = ci[(ci.side == "forward") & (ci.component == "e_y") & (ci.term == "b")].iloc[0]
    assert row.se == pytest.approx(math.sqrt(var), rel=1e-12)
    model = fit_model(published)
    np.testing.assert_allclose(ci[ci.side == "forward"]["estimate"].to_numpy(), model.forward.coefficients.T.reshape(-1))


def test_ols_intervals_use_the_residuals(published):
    ci = V.coefficient_intervals(published, "ols")
    model = fit_model(published)
    row = ci[(ci.side == "backward") & (ci.component == "e_y") & (ci.term == "c")].iloc[0]
    used = [g for g in published if g.imu_ok and g.vx < 0]
    A = np.column_stack([[g.vtheta**2 for g in used], [g.vtheta for g in used], np.ones(4)])
    s2 = model.backward.residuals[1] / 1
    assert row.se == pytest.approx(math.sqrt(s2 * np.linalg.inv(A.T @ A)[2, 2]))
    assert row.upper - row.estimate == pytest.approx(stats.t.ppf(0.975, 1) * row.se)


def test_parametric_bootstrap_agrees_with_the_propagation(published):
    ci = V.coefficient_intervals(published, "sampling")
    pb = V.parametric_bootstrap_intervals(published, n_boot=1500, seed=1)
    ratio = pb["se"].to_numpy() / ci["se"].to_numpy()
    assert 0.85 < np.median(ratio) < 1.15 and np.all((ratio > 0.6) & (ratio < 1.6))


def test_bootstrap_over_legs_and_coverage_of_a_quadratic_truth(published):
    truth = fit_model(published)
    rng = np.random.default_rng(0)
    groups, legs = V.draw_groups(truth, 30, rng)
    b, draws = V.bootstrap_intervals(legs, n_boot=200, seed=4, return_draws=True)
    b2 = V.bootstrap_intervals(legs, n_boot=200, seed=4)
    pd.testing.assert_frame_equal(b, b2)
    assert draws["forward"].shape == (200, 3, 9)
    cov = V.coverage_study(truth, n_legs=30, reps=25, seed=2, n_boot=100)
    assert set(cov["method"]) == {"sampling", "ols", "bootstrap"}
    assert (cov["rate"] > 0.85).all() and (cov["rate"] <= 1.0).all()


def test_the_bootstrap_of_a_draws_groups_is_the_bootstrap_of_its_table(published):
    """A coverage study hands the bootstrap each group's legs as arrays, not as a table: the same
    intervals and draws bit for bit, a group given in two pieces joined as the table's groupby joins it.
    The point estimates agree to rounding only: a table's column is column-major, and numpy sums a
    contiguous column pairwise (a coverage study uses the intervals, not the estimates)."""
    from jou_lib.studies.validation.coverage import _draw

    truth = fit_model(published)
    groups, pieces = _draw(truth, 12, np.random.default_rng(3), 3.0, None)
    _, table = V.draw_groups(truth, 12, np.random.default_rng(3))
    (key, E), rest = pieces[0], pieces[1:]
    split = [(key, E[:5]), *rest, (key, E[5:])]  # the first group's legs in two places
    for legs in (pieces, split):
        got = V.bootstrap_intervals(legs, n_boot=50, seed=2, return_draws=True)
        want = V.bootstrap_intervals(table, n_boot=50, seed=2, return_draws=True)
        exact = ["side", "component", "term", "se", "lower", "upper", "method"]
        pd.testing.assert_frame_equal(got[0][exact], want[0][exact], check_exact=True)
        np.testing.assert_allclose(got[0]["estimate"], want[0]["estimate"], rtol=1e-13, atol=1e-300)
        assert all(got[1][s].tobytes() == want[1][s].tobytes() for s in want[1])


def test_physical_coverage_small():
    cov = V.physical_coverage(PhysicsParams(), n_legs=30, reps=12, seed=5)
    assert set(cov["parameter"]) >= {"lever_x", "lever_y", "scale", "drift", "q_theta"}
    assert (cov["rate"] >= 0.75).all()
    assert np.allclose(cov["mean"], cov["truth"], atol=4 * cov["sd"].max())


# --- 2. prediction and the lever arm on the published statistics -----------------------------


def test_lovo_on_the_published_statistics(published):
    cv = V.lovo_cv(published, readout=True)
    assert len(cv) == 16 and set(cv["model"]) == {"quadratic", "physical"}
    s = V.lovo_summary(cv)
    # the physical model (5 mean parameters) predicts held-out lateral and heading errors better
    assert s.loc["physical", "rms_e_y"] < 0.6 * s.loc["quadratic", "rms_e_y"]
    assert s.loc["physical", "rms_e_theta"] < 0.6 * s.loc["quadratic", "rms_e_theta"]
    assert s.loc["physical", "not_pd"] == 0 and s.loc["quadratic", "not_pd"] >= 1


def test_lever_arm_evidence_on_the_published_statistics(published):
    ev = V.lever_arm_evidence(published)
    f = ev["fits"]["mirrored"]
    assert 0.10 < f.estimate["lever_x"] < 0.20 and abs(f.estimate["lever_y"]) < 0.08
    assert ev["explained_by_lever"] > 0.9 and ev["f_p"] < 1e-6
    assert ev["fits"]["none"].chi2_mean > 5 * f.chi2_mean
    assert f.inflated_mean  # the published means scatter beyond their sampling error
    tab = ev["table"]
    assert len(tab) == 8 and set(tab["side"]) == {"LEFT", "RIGHT"}


# --- 3. PSD ------------------------------------------------------------------------------------


def test_psd_check_finds_the_published_misprint():
    chk = V.psd_check(read_model(PUBLISHED_MODEL))
    fwd = chk[chk.side == "forward"].iloc[0]
    assert fwd.min_eigenvalue < 0 and fwd.non_psd_fraction > 0.2 and fwd.non_psd != "none"
    X = np.zeros((3, 9))
    X[2, 3:] = cov_to_vec(np.eye(3) * 1e-6)
    ok = QuadraticModel(3.0, SideFit(X, np.zeros(9)), SideFit(X, np.zeros(9)))
    assert (V.psd_check(ok)["non_psd"] == "none").all()


def test_cholesky_model_is_psd_everywhere_and_fits(published):
    ch = V.fit_cholesky_model(published)
    v = np.linspace(-1, 1, 401)
    for side in ("forward", "backward"):
        S = vec_to_cov(getattr(ch, side).evaluate(v)[:, 3:])
        assert np.linalg.eigvalsh(S)[:, 0].min() >= -1e-20
    # exact data Σ(vθ) = L(vθ)L(vθ)ᵀ with L quadratic is reproduced
    L0, L1 = np.array([[3, 0, 0], [1, 4, 0], [0.5, 1, 2.0]]) * 1e-3, np.array([[1, 0, 0], [2, -1, 0], [0, 1, 3.0]]) * 1e-3
    groups = []
    from jou_lib.core.statistics import GroupStats

    for vt in (-0.2, 0.0, 0.1, 0.2):
        for vx in (0.5, -0.5):
            L = L0 + vt * L1
            groups.append(GroupStats("t", vx, vt, True, 50, 0, 3.0, 0.01, 0.0, 0.0, *cov_to_vec(L @ L.T)))
    ch = V.fit_cholesky_model(groups)
    for vt in (-0.2, 0.1):
        L = L0 + vt * L1
        np.testing.assert_allclose(ch.forward.mean_cov(vt)[1], L @ L.T, rtol=1e-6, atol=1e-14)


# --- 4./5. NEES and the accumulator ----------------------------------------------------------


def test_anees_bounds_and_consistency_of_true_gaussians():
    lo, hi = V.anees_bounds(100)
    assert lo == pytest.approx(stats.chi2.ppf(0.025, 300) / 100) and hi == pytest.approx(stats.chi2.ppf(0.975, 300) / 100)
    rng = np.random.default_rng(1)
    S = np.array([[4.0, 1.0, 0.0], [1.0, 2.0, 0.5], [0.0, 0.5, 1.0]])
    r = rng.multivariate_normal(np.zeros(3), S, size=2000)
    c = V.consistency(r, np.broadcast_to(S, (2000, 3, 3)))
    assert c["anees_ok"] and abs(c["coverage"] - 0.95) < 0.02
    c = V.consistency(r, np.broadcast_to(S / 3, (2000, 3, 3)))  # too confident
    assert not c["anees_ok"] and c["anees"] > 5


def test_compounded_accumulator_reproduces_the_closed_form():
    """Σ of the compounded accumulator along a straight and an arc = noise_design (the SE(2) integral)."""
    pm = PhysicsParams(lever_left=(0, 0), lever_right=(0, 0), scale=0.0, drift=0.0, turn_bias=0.0, q_long=1e-6, q_lat=2e-7, q_theta=4e-6)
    for vx, vt in ((0.5, 0.0), (0.5, 0.2), (-0.5, 0.2)):
        acc = UncertaintyAccumulator(PhysicalModel(pm), scaling="compounded")
        path = arc((vt / 0.5) * np.sign(vx), np.sign(vx) * np.linspace(0, 3.0, 1501))
        for T in path:
            r = acc.step(p(T), vx, vt)
        np.testing.assert_allclose(r.cov, predict_cov(pm, vx, vt, 3.0), rtol=2e-3, atol=1e-12)
        lin = UncertaintyAccumulator(PhysicalModel(pm), scaling="linear")
        for T in path[:501]:
            r1 = lin.step(p(T), vx, vt)
        np.testing.assert_allclose(r1.cov, predict_cov(pm, vx, vt, 3.0) / 3, rtol=2e-3, atol=1e-12)


def test_per_metre_noise_compounds_to_the_quadratic_models_covariance(published):
    model = fit_model(published)
    for vx, vt in ((0.5, 0.1), (-0.5, -0.2)):
        Q = per_metre_noise(model, vx, vt)
        _, S = model.side(vx).mean_cov(vt)
        assert np.linalg.eigvalsh(Q)[0] >= -1e-12 * np.abs(Q).max()
        acc = UncertaintyAccumulator(model, scaling="compounded")
        for T in arc((vt / 0.5) * np.sign(vx), np.sign(vx) * np.linspace(0, 3.0, 1201)):
            r = acc.step(p(T), vx, vt)
        if np.linalg.eigvalsh(vec_to_cov(np.linalg.solve(noise_design(PhysicsParams(scale=0, drift=0, turn_bias=0), vx, vt, 3.0), cov_to_vec(S)))).min() >= 0:
            np.testing.assert_allclose(r.cov, S, rtol=5e-3, atol=1e-10)


def test_quadratic_accumulator_removes_the_mean_error_of_a_leg_on_an_arc():
    """After d0 on an arc turning 1.2 rad, the corrected pose is T_O · se2(µe)⁻¹ exactly (7.2)."""
    X = np.zeros((3, 9))
    X[2, :3] = [0.2, -0.1, 0.02]
    X[2, 3:] = cov_to_vec(np.eye(3) * 1e-6)
    model = QuadraticModel(3.0, SideFit(X, np.zeros(9)), SideFit(X, np.zeros(9)))
    acc = UncertaintyAccumulator(model)
    path = arc(0.4, np.linspace(0, 3.0, 601))
    for T in path:
        r = acc.step(p(T), 0.5, 0.2)
    np.testing.assert_allclose(r.pose, p(path[-1] @ se2_inv(se2(0.2, -0.1, 0.02))), atol=1e-12)


def test_simulated_tracks_physical_compounded_is_consistent():
    pm = PhysicsParams()
    rng = np.random.default_rng(21)
    tracks = V.simulate_tracks(pm, 8, rng, n_steps=150)
    tab = V.consistency_table({"truth": PhysicalModel(pm)}, tracks, ("compounded",))
    assert len(tab) == 3 and (tab["n"] == 80).all()
    lo, hi = V.anees_bounds(80)
    assert ((tab["anees"] > 0.7 * lo) & (tab["anees"] < 1.3 * hi)).all(), tab
    legs = V.tracks_legs(tracks)
    assert len(legs) == 80 and {"e_x", "vx", "imu_ok"} <= set(legs.columns)


def test_kl_divergence():
    S = np.diag([1.0, 2.0, 3.0])
    assert V.kl_divergence(np.zeros(3), S, np.zeros(3), S) == pytest.approx(0.0, abs=1e-12)
    assert V.kl_divergence(np.zeros(3), S, np.zeros(3), -S) == math.inf
    assert V.kl_divergence(np.zeros(3), S, np.ones(3), S) == pytest.approx(0.5 * (1 + 0.5 + 1 / 3))


def test_wilson_interval_against_scipy_and_exact_at_the_ends():
    """Oracle: scipy's binomtest(...).proportion_ci(method='wilson'); at k = 0 and k = n the bounds are
    exactly 0 and 1 (the formula's round-off, 3.5e-18, would be printed otherwise)."""
    from scipy.stats import binomtest

    from jou_lib.studies.validation import _wilson

    for k, n in ((0, 100), (3, 100), (93, 100), (100, 100), (1, 7)):
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert np.allclose(_wilson(k, n), (ci.low, ci.high), rtol=1e-12, atol=1e-15)
    assert _wilson(0, 100)[0] == 0.0 and _wilson(100, 100)[1] == 1.0
