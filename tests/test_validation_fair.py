"""The fairer validation of notebook 05 (issue 12): intervals clustered by replicate, fitted-value intervals
and their coverage on a truth that is not a parabola, leave-one-velocity-out split into interpolation and
extrapolation, the PSD check at measured points, a quadratic truth along the leg, and the consistency
runs. Oracles: closed forms, scipy, and synthetic truths with a known answer. No bags here."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from jou_lib.studies import validation as V
from jou_lib.models.quadratic import design_matrix, fit_model
from jou_lib.io.formats import read_model
from jou_lib.models.physical import PhysicalModel, PhysicsParams, fit_physical_model
from jou_lib.studies.published import PUBLISHED_MODEL, PUBLISHED_STATISTICS
from jou_lib.core.statistics import GroupStats, cov_to_vec, mean_and_covariance
from jou_lib.io.formats import read_stats


@pytest.fixture(scope="module")
def published():
    return read_stats(PUBLISHED_STATISTICS)


def _correlated_hits(rng, R, m, p, rho):
    """Hits of R replicates × m trials with rate p and intra-replicate correlation rho (beta-binomial)."""
    if rho == 0:
        return rng.random((R, m)) < p
    s = 1 / rho - 1  # α + β
    pr = rng.beta(p * s, (1 - p) * s, size=R)
    return rng.random((R, m)) < pr[:, None]


# --- clustered rates -------------------------------------------------------------------------


def test_clustered_rate_recovers_a_known_design_effect():
    """Beta-binomial hits with ICC ρ: design effect 1 + (m − 1)ρ (Kish), and the rate's variance."""
    rng = np.random.default_rng(0)
    R, m, p, rho = 4000, 20, 0.9, 0.15
    c = V.clustered_rate(_correlated_hits(rng, R, m, p, rho))
    assert c["design_effect"] == pytest.approx(1 + (m - 1) * rho, rel=0.1)
    assert c["se"] == pytest.approx(math.sqrt(p * (1 - p) * (1 + (m - 1) * rho) / (R * m)), rel=0.1)
    assert c["n_eff"] == pytest.approx(R * m / c["design_effect"])
    # independent trials: design effect ≈ 1 (floored at 1) and the interval is Wilson's over all trials
    c0 = V.clustered_rate(_correlated_hits(rng, R, m, p, 0.0))
    assert 1.0 <= c0["design_effect"] < 1.1
    assert c0["lo"] == pytest.approx(c0["lo_independent"], abs=2e-3) and c0["hi"] == pytest.approx(c0["hi_independent"], abs=2e-3)


def test_clustered_interval_covers_where_the_independent_one_does_not():
    rng = np.random.default_rng(1)
    R, m, p, rho = 100, 54, 0.95, 0.1
    hit_cl, hit_ind = [], []
    for _ in range(400):
        c = V.clustered_rate(_correlated_hits(rng, R, m, p, rho))
        hit_cl.append(c["lo"] <= p <= c["hi"])
        hit_ind.append(c["lo_independent"] <= p <= c["hi_independent"])
    assert np.mean(hit_cl) > 0.9  # nominal 0.95 (400 sets: ±0.02)
    assert np.mean(hit_ind) < 0.7  # design effect ≈ 6.3: the independent interval is far too narrow


def test_clustered_rate_edge_cases():
    c = V.clustered_rate(np.ones((10, 5), bool))
    assert c["rate"] == 1.0 and c["n_eff"] == 10 and c["hi"] == pytest.approx(1.0)
    lo, _ = V._wilson(10, 10)
    assert c["lo"] == pytest.approx(lo)  # all-or-nothing replicates: 10 effective trials
    with pytest.raises(ValueError):
        V.clustered_rate(np.ones((1, 5), bool))


# --- fitted values and their coverage -----------------------------------------------------------


def test_fitted_value_intervals_propagate_the_coefficient_covariance(published):
    """ŷ(v) = a(v)ᵀX: its sampling variance is a(v)ᵀ Cov(X) a(v) with Cov(X_i) = A⁺ diag(V_i) A⁺ᵀ."""
    v_eval = np.array([-0.15, 0.0, 0.05, 0.2])
    fv = V.fitted_value_intervals(published, "sampling", vtheta=v_eval)
    ols = V.fitted_value_intervals(published, "ols", vtheta=v_eval)
    model = fit_model(published)
    for side in ("forward", "backward"):
        used = [g for g in published if g.imu_ok and (g.vx >= 0) == (side == "forward")]
        A = design_matrix([g.vtheta for g in used])
        P = np.linalg.pinv(A)
        Vs = np.array([V.sampling_variances(g) for g in used])
        fit = getattr(model, side)
        for i, comp in enumerate(("e_x", "c_yy")):
            k = ("e_x", "e_y", "e_theta", "c_xx", "c_xy", "c_xtheta", "c_yy", "c_ytheta", "c_thetatheta").index(comp)
            cov = P @ np.diag(Vs[:, k]) @ P.T
            a = design_matrix(v_eval)
            want_se = np.sqrt(np.einsum("ki,ij,kj->k", a, cov, a))
            sub = fv[(fv.side == side) & (fv.component == comp)]
            np.testing.assert_allclose(sub["se"], want_se, rtol=1e-12)
            np.testing.assert_allclose(sub["estimate"], fit.evaluate(v_eval)[:, k], rtol=1e-12)
            s2 = fit.residuals[k] / (len(used) - 3)
            want_ols = np.sqrt(s2 * np.einsum("ki,ij,kj->k", a, np.linalg.inv(A.T @ A), a))
            sub = ols[(ols.side == side) & (ols.component == comp)]
            np.testing.assert_allclose(sub["se"], want_ols, rtol=1e-12)
            assert (sub["upper"] - sub["estimate"]).to_numpy() == pytest.approx(stats.t.ppf(0.975, len(used) - 3) * want_ols)


def test_value_coverage_of_a_non_parabola_matches_its_closed_form(published):
    """Truth: the physical model fitted to the published statistics, on the published design. The
    parabola's fitted mean at each measured vθ is biased by b = (H µ − µ) (H the hat matrix); an interval
    ŷ ± 1.96 sd then covers with probability Φ(1.96 − b/sd) − Φ(−1.96 − b/sd). The simulated coverage of
    the sampling intervals of the mean components must agree with that average."""
    truth = fit_physical_model(published, readout=False).params
    tg = V.model_groups(truth, 10, design=published)
    expect = []
    for side in ("forward", "backward"):
        used = [g for g in tg if (g.vx >= 0) == (side == "forward")]
        A = design_matrix([g.vtheta for g in used])
        H = A @ np.linalg.pinv(A)
        mu = np.array([g.mean for g in used])
        var = np.array([np.diag(g.cov) / g.n for g in used])
        b = H @ mu - mu
        sd = np.sqrt(H**2 @ var)
        expect.append(stats.norm.cdf(1.96 - b / sd) - stats.norm.cdf(-1.96 - b / sd))
    expected = float(np.mean(expect))
    assert expected < 0.8  # the truth is far from a parabola at these vθ: a test with power
    cov, hits = V.coverage_study(truth, reps=30, seed=4, design=published, target="values", methods=("sampling",), return_hits=True)
    r = cov.iloc[0]
    H = hits["sampling"]
    assert H.shape == (30, 2 * 9 * 4)
    assert r.rate_mean_components == pytest.approx(expected, abs=0.06)
    # a parabola truth on the same design: nominal
    q = V.coverage_study(fit_model(published), reps=30, seed=4, design=published, target="values", methods=("sampling",))
    assert abs(q.iloc[0].rate_mean_components - 0.95) < 0.04


def test_draw_groups_with_a_design_uses_its_groups_and_legs(published):
    rng = np.random.default_rng(2)
    groups, legs = V.draw_groups(fit_model(published), 99, rng, design=published)
    used = [g for g in published if g.imu_ok]
    assert [(g.vx, g.vtheta, g.n) for g in groups] == [(g.vx, g.vtheta, g.n) for g in used]
    assert len(legs) == sum(g.n for g in used)
    X = V.true_coefficients(fit_model(published), design=published)
    np.testing.assert_allclose(X["forward"], fit_model(published).forward.coefficients, atol=1e-12)


def test_physical_coverage_returns_hits(published):
    pc, H = V.physical_coverage(PhysicsParams(), n_legs=30, reps=4, seed=5, return_hits=True)
    assert H.shape == (4, len(pc)) and H.dtype == bool
    np.testing.assert_allclose(H.mean(axis=0), pc["rate"])


# --- leave-one-velocity-out, split ----------------------------------------------------------------


def _parabola_groups(n=40):
    """Groups whose means and covariances lie exactly on parabolas in vθ (the published design's vθ)."""
    out = []
    for vx, vts in ((0.5, (0.0, 0.1, 0.2, -0.2)), (-0.5, (0.0, -0.1, -0.2, 0.2))):
        for vt in vts:
            mu = np.array([0.05 - 1.5 * vt**2, -0.8 * vt, -0.01 + 0.02 * vt])
            S = np.diag([10e-6 + 100e-6 * vt**2, 20e-6, 25e-6 + 50e-6 * vt]) + 1e-6
            traj = f"t{vt if vx > 0 else -vt:+.1f}"
            out.append(GroupStats(traj, vx, vt, True, n, 0, 3.0, *mu, *cov_to_vec(S)))
    return out


def test_lovo_regions_and_exact_parabolas():
    groups = _parabola_groups()
    cv = V.lovo_cv(groups)
    reg = V.lovo_regions(cv, groups)
    lab = dict(zip(zip(cv["vx"], cv["vtheta"]), reg))
    assert lab[(0.5, 0.0)] == lab[(0.5, 0.1)] == lab[(-0.5, -0.1)] == lab[(-0.5, 0.0)] == "interpolation"
    assert lab[(0.5, 0.2)] == lab[(0.5, -0.2)] == lab[(-0.5, 0.2)] == lab[(-0.5, -0.2)] == "extrapolation"
    br = V.lovo_breakdown(cv, groups, exclude=[(-0.5, 0.2)]).set_index(["subset", "model", "region"])
    q = br.xs("quadratic", level="model")
    assert (q[["rms_e_x", "rms_e_y", "rms_e_theta"]].to_numpy() < 1e-9).all()  # 3 points fix a parabola exactly
    assert q.loc[("all groups", "interpolation"), "groups"] == 4 and q.loc[("without (-0.5, +0.2)", "extrapolation"), "groups"] == 3


def test_lovo_breakdown_by_hand():
    cv = pd.DataFrame({"trajectory": list("abcd"), "vx": [0.5, 0.5, 0.5, -0.5], "vtheta": [0.0, 0.2, -0.2, 0.2],
                       "model": "m", "err_e_x": [0.0, 0.003, 0.004, 0.0], "err_e_y": [0.001, 0.0, 0.0, 0.010],
                       "err_e_theta": [0.0, 0.0, 0.0, 0.002]})  # fmt: skip
    design = ((0.5, -0.2), (0.5, 0.0), (0.5, 0.2), (-0.5, -0.2), (-0.5, 0.0), (-0.5, 0.2))
    n_legs = dict(zip(design, (11, 13, 17, 19, 23, 29)))
    groups = [GroupStats("g", vx, vt, True, n_legs[vx, vt], 0, 3.0, 0, 0, 0, 1, 0, 0, 1, 0, 1) for vx, vt in design]
    br = V.lovo_breakdown(cv, groups, exclude=[(-0.5, 0.2)]).set_index(["subset", "model", "region"])
    r = br.loc[("all groups", "m", "extrapolation")]
    assert r.legs == 17 + 11 + 29 and br.loc[("all groups", "m", "interpolation")].legs == 13  # the held-out groups' n
    assert br.loc[("without (-0.5, +0.2)", "m", "all")].legs == 13 + 17 + 11
    assert r.groups == 3 and r.rms_e_x == pytest.approx(math.sqrt((9 + 16) / 3)) and r.rms_e_y == pytest.approx(math.sqrt(100 / 3))
    assert r.top_share_e_y == pytest.approx(1.0) and r.top_e_y == "(-0.5, +0.2)"
    w = br.loc[("without (-0.5, +0.2)", "m", "all")]
    assert w.groups == 3 and w.rms_e_y == pytest.approx(math.sqrt(1 / 3)) and w.top_share_e_x == pytest.approx(16 / 25)


# --- PSD at the measured points -------------------------------------------------------------------


def test_psd_at_points_finds_a_negative_variance_at_a_measured_vtheta(published):
    pub = read_model(PUBLISHED_MODEL)
    pts = V.psd_at_points(pub, published).set_index(["side", "vtheta"])
    a, b, c = pub.forward.coefficients[:, 8]  # c_thetatheta, the printed coefficients evaluated by hand
    for v in (-0.2, 0.2):
        assert pts.loc[("forward", v), "c_thetatheta"] == pytest.approx(a * v * v + b * v + c)
        assert pts.loc[("forward", v), "c_thetatheta"] < 0 and not pts.loc[("forward", v), "psd"]
    assert pts.loc[("forward", 0.0), "psd"] and pts.xs("backward")["psd"].all()
    assert V.psd_at_points(fit_model(published), published)["psd"].all()


def test_consistency_of_a_non_pd_covariance_is_infinite():
    r = np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
    S = np.array([np.eye(3), np.diag([1.0, -1.0, 1.0])])
    c = V.consistency(r, S)
    assert c["not_pd"] == 1 and c["anees"] == math.inf and not c["anees_ok"] and c["coverage"] == 0.5


# --- a quadratic truth along the leg ------------------------------------------------------------


def test_quadratic_tracks_scale_mean_and_covariance_linearly(published):
    """e(s) ~ N(µ s/d0, Σ s/d0) at every checkpoint, with independent increments; distance = s."""
    model = fit_model(published)
    rng = np.random.default_rng(7)
    tracks = V.quadratic_tracks(model, 1500, rng, checkpoints=(1.0, 2.0), n_steps=30)
    sel = [t for t in tracks if t.vx < 0 and np.isclose(t.vtheta, -0.2)]
    assert len(sel) == 1500 and all(np.allclose(t.distance, [1.0, 2.0, 3.0]) for t in sel)
    E = np.array([t.errors for t in sel])  # (K, 3 checkpoints, 3)
    mu, S = model.backward.mean_cov(-0.2)
    for c, s in enumerate((1.0, 2.0, 3.0)):
        m, C = mean_and_covariance(E[:, c])
        se = np.sqrt(np.diag(S) * s / 3.0 / len(sel))
        assert np.all(np.abs(m - np.asarray(mu) * s / 3.0) < 4.5 * se)
        np.testing.assert_allclose(np.diag(C), np.diag(S) * s / 3.0, rtol=0.12)
    inc = E[:, 2] - E[:, 0]
    corr = np.corrcoef(E[:, 0, 1], inc[:, 1])[0, 1]
    assert abs(corr) < 4 / math.sqrt(len(sel))  # independent increments
    # the truth with linear scaling is consistent on its own tracks (accumulator, §7)
    tab = V.consistency_table({"truth": model}, V.quadratic_tracks(model, 10, rng, n_steps=30), ("linear",))
    lo, hi = V.anees_bounds(100)
    assert ((tab["anees"] > 0.8 * lo) & (tab["anees"] < 1.2 * hi)).all(), tab


def test_fair_consistency_both_truths(published):
    truth_p = fit_physical_model(published, readout=False).params
    rp = V.fair_consistency(truth_p, seed=3, loops=12, train_loops=8, n_steps=30)
    t = rp["table"]
    assert set(t["model"]) == {"quadratic", "physical"} and set(t["scaling"]) == {"linear", "compounded"}
    assert (t["seed"] == 3).all() and (t["n"] == 40).all() and len(rp["train"]) == 80
    phys = t[(t.model == "physical") & (t.scaling == "compounded")]
    assert (phys["anees"] < 6).all()  # its own truth
    quad = t[(t.model == "quadratic") & (t.scaling == "linear") & (t.checkpoint == 1)]
    assert (quad["anees"] > 10).all()  # the lever arm's error does not grow linearly along the leg
    rq = V.fair_consistency(fit_model(published), seed=3, loops=12, train_loops=8, n_steps=30)
    t = rq["table"]
    assert (t[t.model == "physical"]["anees"] > 10).all()  # a parabola without geometry
    with pytest.raises(Exception, match="empty"):
        V.fair_consistency(truth_p, seed=3, loops=4, train_loops=4, n_steps=10)


def test_mean_residuals_of_both_model_kinds(published):
    model = fit_model(published)
    res, se = V.mean_residuals(published, model)
    used = [g for g in published if g.imu_ok]
    assert res.shape == se.shape == (len(used), 3)
    g = used[0]
    np.testing.assert_allclose(res[0], g.mean - model.side(g.vx).mean_cov(g.vtheta)[0])
    pm = PhysicsParams()
    exact = V.model_groups(pm, 50)
    r2, _ = V.mean_residuals(exact, PhysicalModel(pm))
    assert np.abs(r2).max() < 1e-12
