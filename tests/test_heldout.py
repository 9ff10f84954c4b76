"""jou_lib.studies.heldout: leave-one-trial-out on synthetic trials from a known physics (the compounded
physical model is consistent, linear scaling is not; nothing of the held-out trial leaks into its
fold), pooling and velocities with hand-computed oracles, and the NEES tables on hand-made rows."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from jou_lib.studies import heldout as H
from jou_lib.core.geometry import se2
from jou_lib.models.quadratic import fit_model
from jou_lib.models.physical import PhysicsParams, odometry_paths
from jou_lib.core.statistics import GroupStats
from jou_lib.pipeline.pose_tracks import CheckpointTrack
from jou_lib.studies.clustered import clustered_anees
from jou_lib.studies.validation import anees_bounds, tracks_legs

TRUTH = PhysicsParams(lever_left=(0.0, 0.0), lever_right=(0.0, 0.0), scale=0.01, drift=0.004, turn_bias=0.0,
                      q_long=2e-5, q_lat=1e-6, q_theta=4e-4)  # fmt: skip
VTHETA = (-0.4, 0.0, 0.3, 0.6)
VX = 0.3


def _tracks(params, trial, n, d, checkpoints, rng, vthetas=VTHETA, vx=VX, first_leg=1, steps=60):
    """n legs per vθ of one trial from the physics (noise compounded in ``steps`` steps), the reference
    the true motion (no lever arm), checkpoints at the given distances (the last = d)."""
    out, leg = [], first_leg
    idx = np.array([int(round(c / d * steps)) for c in checkpoints])
    for vt in vthetas:
        A, T = odometry_paths(params, np.full(n, vx), np.full(n, vt), d, rng, steps)
        for k in range(n):
            path = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(T[k, :, :2, 2], axis=0).T))])
            out.append(CheckpointTrack(trial, "LEFT", vx, vt, True, T[k], idx, A[k, idx], path[idx], f"{trial}.bag", leg, 0))
            leg += 1
    return out


def _fit_legs(tracks, d0):
    legs = tracks_legs(tracks, d0)
    legs["bag"] = [t.bag for t in tracks]
    legs["leg"] = [t.leg for t in tracks]
    return legs


@pytest.fixture(scope="module")
def known_physics():
    rng = np.random.default_rng(11)
    trials = [f"t{i}" for i in range(5)]
    fit = [t for tr in trials for t in _tracks(TRUTH, tr, 40, 0.5, [0.5], rng)]
    test = [t for tr in trials for t in _tracks(TRUTH, tr, 10, 1.5, [0.5, 1.0, 1.5], rng, first_leg=1000)]
    legs = _fit_legs(fit, 0.5)
    return legs, test, H.leave_one_trial_out(legs, test, velocity="bin", outlier_alpha=None)


def test_compounded_physics_is_consistent_and_linear_scaling_is_not(known_physics):
    _, test, ho = known_physics
    assert (ho.folds["legs_tested"] == 40).all() and (ho.folds["extrapolated"] == 0).all()
    cons = H.heldout_consistency(ho.residuals).sort_values(["model", "scaling", "checkpoint"]).set_index(["model", "scaling", "checkpoint"])
    n = len(test)
    comp = cons.loc[("physical", "compounded")]
    assert (comp["n"] == n).all() and (comp["left_out"] == 0).all()
    # consistent within 15 % at 0.5, 1.0 and 1.5 m (the fitted noise rates carry their own sampling error)
    assert ((comp["anees"] > 0.85 * 3) & (comp["anees"] < 1.15 * 3)).all(), comp["anees"]
    # linear in distance, calibrated at d0 = 0.5 m: the lateral variance that grows as q_θ s³/3 is too small at 1.5 m
    lin = cons.loc[("physical", "linear")]
    assert lin.loc[3, "nees_y"] > 2 * comp.loc[3, "nees_y"]
    assert lin.loc[3, "nees_y"] > anees_bounds(n, 1)[1]


def test_the_held_out_trial_never_enters_its_fold():
    """One trial's odometry over-counts distance by 6 %, the others by 0 %: its fold's model has no
    scale error, so its held-out legs keep the whole 6 % as residual; the other folds see 6/4 %."""
    rng = np.random.default_rng(3)
    plain = replace(TRUTH, scale=0.0, q_theta=1e-6)
    odd = replace(plain, scale=0.06)
    fit, test = [], []
    for tr in ("a", "b", "c", "d", "odd"):
        pr = odd if tr == "odd" else plain
        fit += _tracks(pr, tr, 30, 0.5, [0.5], rng)
        test += _tracks(pr, tr, 10, 1.0, [0.5, 1.0], rng, vthetas=(0.0,), first_leg=500)
    ho = H.leave_one_trial_out(_fit_legs(fit, 0.5), test, velocity="bin", outlier_alpha=None)
    assert ho.models["odd"]["physical"].estimate["scale"] == pytest.approx(0.0, abs=0.004)
    assert ho.models["a"]["physical"].estimate["scale"] == pytest.approx(0.06 / 4, abs=0.004)
    r = ho.residuals[(ho.residuals.model == "physical") & (ho.residuals.scaling == "compounded") & (ho.residuals.checkpoint == 2)]
    assert r[r.fold == "odd"]["r_x"].mean() == pytest.approx(0.06 * 1.0, rel=0.1)  # straight legs: ε·d
    # the odometry's own error of every held-out leg is kept beside the residual
    assert r[r.fold == "odd"]["e_x"].mean() == pytest.approx(0.06, rel=0.1)


def test_folds_report_extrapolation_and_sides():
    rng = np.random.default_rng(5)
    fit = _tracks(TRUTH, "a", 10, 0.5, [0.5], rng) + _tracks(TRUTH, "b", 10, 0.5, [0.5], rng)
    fit += _tracks(TRUTH, "wide", 10, 0.5, [0.5], rng, vthetas=(-0.4, 0.0, 0.3, 0.6, 0.9))
    test = _tracks(TRUTH, "wide", 3, 1.0, [1.0], rng, vthetas=(0.9,), first_leg=900)
    test += _tracks(TRUTH, "a", 3, 1.0, [1.0], rng, vthetas=(0.0,), vx=-VX, first_leg=900)  # backward only
    ho = H.leave_one_trial_out(_fit_legs(fit, 0.5), test, velocity="bin", outlier_alpha=None)
    f = ho.folds.set_index("fold")
    assert f.loc["wide", "legs_tested"] == 3 and f.loc["wide", "extrapolated"] == 3  # 0.9 outside [-0.4, 0.6]
    assert f.loc["a", "legs_tested"] == 0 and "no held-out leg" in f.loc["a", "reason"]
    assert f.loc["wide", "vtheta_max"] == pytest.approx(0.6)
    assert set(ho.residuals["fold"]) == {"wide"}


def test_pooled_groups_use_the_kept_legs_velocities():
    rows = []
    for k, (tr, e) in enumerate([("a", 0.0), ("a", 0.001), ("b", -0.001), ("b", 0.002), ("a", 0.0005), ("b", 0.5)]):
        rows.append({"trajectory": tr, "bag": f"{tr}.bag", "leg": k, "vx": 0.3, "vtheta": 0.0, "imu_ok": True,
                     "e_x": e, "e_y": 0.001 * (k % 3), "e_theta": 0.0001 * (k % 2), "distance": 0.5, "d0": 0.5,
                     "raw_e_x": 2 * e, "raw_e_y": 0.0, "raw_e_theta": 0.01 * k,
                     "vx_odometry": 0.2 + 0.01 * k, "vtheta_odometry": 0.001 * k, "direction": "forward"})  # fmt: skip
    legs = pd.DataFrame(rows)
    groups, rem = H.pooled_groups(legs, outlier_alpha=None)
    assert len(groups) == 1 and groups[0].trajectory == H.POOLED and groups[0].n == 6
    assert groups[0].vx == pytest.approx(0.2 + 0.01 * 2.5) and groups[0].vtheta == pytest.approx(0.0025)
    assert groups[0].e_x == pytest.approx(np.mean([0.0, 0.001, -0.001, 0.002, 0.0005, 0.5]))
    # the bins themselves
    g_bin, _ = H.pooled_groups(legs, velocity="bin", outlier_alpha=None)
    assert (g_bin[0].vx, g_bin[0].vtheta) == (0.3, 0.0)
    # the raw odometry's errors
    g_raw, _ = H.pooled_groups(legs, errors="raw", outlier_alpha=None)
    assert g_raw[0].e_x == pytest.approx(2 * groups[0].e_x) and g_raw[0].e_theta == pytest.approx(0.025)
    with pytest.raises(ValueError):
        H.pooled_groups(legs, velocity="command")


def test_pooled_groups_outlier_leaves_the_velocity_mean():
    rng = np.random.default_rng(1)
    n = 20
    e = rng.normal(0, 0.001, (n, 3))
    e[7] = [0.5, -0.5, 0.5]  # a gross outlier
    legs = pd.DataFrame({"trajectory": "a", "bag": "a.bag", "leg": np.arange(n), "vx": 0.3, "vtheta": 0.0, "imu_ok": True,
                         "e_x": e[:, 0], "e_y": e[:, 1], "e_theta": e[:, 2], "distance": 0.5, "d0": 0.5,
                         "vx_odometry": np.where(np.arange(n) == 7, 9.0, 0.25), "vtheta_odometry": 0.0})  # fmt: skip
    groups, rem = H.pooled_groups(legs)
    assert groups[0].n == n - 1 and groups[0].vx == pytest.approx(0.25)  # the outlier's 9 m/s is gone with it


def test_odometry_velocities():
    T = np.stack([se2(x, 0.0, th) for x, th in ((0.0, 0.0), (0.3, 2.0), (0.6, -2.5))])  # heading wraps once
    tr = CheckpointTrack("a", "LEFT", 0.3, 0.0, True, T, np.array([2]), T[[2]], np.array([0.6]), "a.bag", 1, 0)
    legs = pd.DataFrame({"t_start_ns": [0], "t_end_ns": [2_000_000_000], "direction": ["backward"]})
    out = H.odometry_velocities(legs, [tr])
    assert out["vx_odometry"].iloc[0] == pytest.approx(-0.3)  # backward: −0.6 m / 2 s
    assert out["vtheta_odometry"].iloc[0] == pytest.approx((2.0 + (2 * np.pi - 4.5)) / 2)  # continuous: 2 + 1.78 rad
    with pytest.raises(ValueError):
        H.odometry_velocities(legs, [tr, tr])


def _g(vt, mean, sd=(0.01, 0.01, 0.001), n=10):
    c = np.array(sd) ** 2
    return GroupStats("p", 0.3, vt, True, n, 0, 0.5, *mean, c[0], 0.0, 0.0, c[1], 0.0, c[2])


def test_mean_chi2_closed_form():
    X = np.array([[0.01, 0.02, 0.001], [0.003, -0.01, 0.0005], [0.002, 0.001, 0.0]])  # rows a, b, c
    groups = [_g(v, X.T @ [v * v, v, 1.0]) for v in (-0.5, 0.0, 0.3, 0.7)]
    quad = fit_model(groups, sides=("forward",))
    chi2, terms = H.mean_chi2(groups, quad)
    assert terms == 12 and chi2 == pytest.approx(0.0, abs=1e-12)
    # move one group's e_y by 2 standard errors: that term alone is 4 — against the model of the others
    quad3 = fit_model(groups[:3], sides=("forward",))
    moved = groups[3].mean + [0.0, 2 * 0.01 / np.sqrt(10), 0.0]
    g4 = replace(groups[3], e_x=moved[0], e_y=moved[1], e_theta=moved[2])
    assert H.mean_chi2([g4], quad3)[0] == pytest.approx(4.0, rel=1e-9)


def _residual_rows():
    """Two models × one scaling × two legs at one checkpoint; model B's Σ for leg 2 is singular."""
    rows = []
    for model in ("A", "B"):
        for leg, r in ((1, (0.1, 0.0, 0.0)), (2, (0.0, 0.2, 0.0))):
            s = {"s_xx": 0.01, "s_xy": 0.0, "s_xtheta": 0.0, "s_yy": 0.01, "s_ytheta": 0.0, "s_thetatheta": 0.01}
            if model == "B" and leg == 2:
                s["s_thetatheta"] = 0.0
            rows.append({"fold": "f", "model": model, "scaling": "linear", "bag": "f.bag", "leg": leg, "checkpoint": 1,
                         "distance": 0.5, "r_x": r[0], "r_y": r[1], "r_theta": r[2], **s,
                         "e_x": 0.0, "e_y": 0.3 * leg, "e_theta": 0.0})  # fmt: skip
    return pd.DataFrame(rows)


def test_consistency_on_the_same_legs():
    res = _residual_rows()
    same = H.heldout_consistency(res).set_index("model")
    assert (same["n"] == 1).all() and (same["left_out"] == 1).all()
    assert same.loc["A", "anees"] == pytest.approx(0.1**2 / 0.01)  # leg 1 only: r_x²/σ² = 1
    assert same.loc["B", "not_pd"] == 1 and same.loc["A", "not_pd"] == 0
    own = H.heldout_consistency(res, same_legs=False).set_index("model")
    assert own.loc["A", "n"] == 2 and own.loc["A", "anees"] == pytest.approx((1.0 + 4.0) / 2)
    assert own.loc["B", "n"] == 1


def test_prediction_rms():
    res = _residual_rows()
    pred = H.heldout_prediction(res).set_index("model")
    assert pred.loc["A", "rms_e_x"] == pytest.approx(np.sqrt(0.1**2 / 2))
    assert pred.loc["A", "rms_e_y"] == pytest.approx(np.sqrt(0.2**2 / 2))
    assert pred.loc["none", "rms_e_y"] == pytest.approx(np.sqrt((0.3**2 + 0.6**2) / 2))  # the odometry's own


def test_rank_consistency():
    tab = pd.DataFrame({"model": ["q", "q", "p", "p", "z", "z"], "scaling": ["l", "l", "c", "c", "c", "c"],
                        "checkpoint": [1, 2] * 3, "anees": [3.0, 9.0, 2.5, 3.6, 3.1, 2.9],
                        "anees_lo": 2.0, "anees_hi": 4.0, "nees_x": 1.0, "nees_y": [1.0, 1.0, 1.0, 1.0, 3.0, 1.0],
                        "nees_theta": 1.0, "nees1_lo": 0.5, "nees1_hi": 1.6})  # fmt: skip
    r = H.rank_consistency(tab)
    assert list(r["model"]) == ["z", "p", "q"]  # z and p inside at both, z closer to 3; q inside at one
    assert list(r["inside"]) == [2, 2, 1] and list(r["inside_all"]) == [1, 2, 1]
    assert r.loc[r.model == "q", "mean_abs_log"].iloc[0] == pytest.approx(np.log(3.0) / 2)


def test_groups_frame_units():
    g = _g(0.25, (0.004, -0.002, 0.0003), sd=(0.01, 0.02, 0.003), n=7)
    f = H.groups_frame([g]).iloc[0]
    assert f["mean e_x (mm)"] == pytest.approx(4.0) and f["mean e_theta (mrad)"] == pytest.approx(0.3)
    assert f["sd e_y (mm)"] == pytest.approx(20.0) and f["sd e_theta (mrad)"] == pytest.approx(3.0)
    assert f["direction"] == "forward" and f["n"] == 7


def test_verdicts_use_every_leg_and_count_a_missing_covariance_as_that_models_failure():
    rows = []
    for fold, legs in (("f", ((0.1, 0.0), (0.0, 0.2))), ("g", ((0.05, 0.0), (0.0, 0.1))), ("h", ((0.1, 0.0), (0.0, 0.1)))):
        for model in ("A", "B"):
            for leg, (rx, ry) in enumerate(legs, 1):
                s = {"s_xx": 0.01, "s_xy": 0.0, "s_xtheta": 0.0, "s_yy": 0.01, "s_ytheta": 0.0,
                     "s_thetatheta": 0.0 if (model, fold, leg) == ("B", "f", 2) else 0.01}  # fmt: skip
                rows.append({"fold": fold, "model": model, "scaling": "linear", "bag": f"{fold}.bag", "leg": leg,
                             "checkpoint": 1, "distance": 0.5, "r_x": rx, "r_y": ry, "r_theta": 0.0, **s})  # fmt: skip
    res = pd.DataFrame(rows)
    np.testing.assert_allclose(H.leg_nees(res[res.model == "A"]), [1.0, 4.0, 0.25, 1.0, 1.0, 1.0])  # |r|²/0.01
    assert np.isinf(H.leg_nees(res[res.model == "B"])[1])
    v = H.heldout_verdicts(res).set_index("model")
    assert (v["n"] == 6).all() and (v["trials"] == 3).all()  # no leg removed from A because B failed there
    assert v.loc["A", "failed"] == 0 and v.loc["B", "failed"] == 1 and v.loc["B", "failed_trials"] == 1
    assert v.loc["B", "verdict"] == "fails" and v.loc["B", "p_holm"] == 0.0
    want = clustered_anees([1.0, 4.0, 0.25, 1.0, 1.0, 1.0], ["f", "f", "g", "g", "h", "h"])
    for k in ("anees", "se", "p", "lo", "hi", "design_effect", "anees_lo", "anees_hi", "detectable"):
        assert v.loc["A", k] == pytest.approx(want[k])
    assert v.loc["A", "anees"] == pytest.approx(8.25 / 6) and v.loc["B", "anees"] == pytest.approx(4.25 / 5)
    assert v.loc["A", "p_holm"] == pytest.approx(want["p"])  # Holm over two: B (p 0) first, x2; then A, x1
    assert v.loc["A", "nees_x"] == pytest.approx((1.0 + 0.25 + 1.0) / 6)
    # two trials give no standard error: the verdict says the design cannot test, not "not rejected"
    two = H.heldout_verdicts(res[res.fold != "h"]).set_index("model")
    assert two.loc["A", "verdict"] == "untestable here" and np.isnan(two.loc["A", "se"]) and np.isnan(two.loc["A", "lo"])


def test_frames_reexpress_every_leg_of_a_fold_fitted_and_held_out():
    """Every trial's reference seen through a base frame turned by 30 mrad (a wrong stated body yaw):
    with the frame that undoes it given for fold t0, that fold's residuals are those of the clean
    data; the other folds keep the turned ones."""
    from jou_lib.pipeline.pose_tracks import reframe_tracks

    rng = np.random.default_rng(5)
    trials = ("t0", "t1", "t2", "t3")
    fit = [t for tr in trials for t in _tracks(TRUTH, tr, 12, 0.5, [0.5], rng)]
    test = [t for tr in trials for t in _tracks(TRUTH, tr, 3, 1.0, [0.5, 1.0], rng, first_leg=500)]
    turn = se2(0.0, 0.0, 0.03)
    fit_t, test_t = reframe_tracks(fit, turn), reframe_tracks(test, turn)
    clean = H.leave_one_trial_out(_fit_legs(fit, 0.5), test, velocity="bin", outlier_alpha=None)
    turned = H.leave_one_trial_out(_fit_legs(fit_t, 0.5), test_t, velocity="bin", outlier_alpha=None)
    undone = H.leave_one_trial_out(_fit_legs(fit_t, 0.5), test_t, velocity="bin", outlier_alpha=None,
                                   frames={"t0": np.linalg.inv(turn)}, fit_tracks=fit_t)  # fmt: skip
    cols = ["r_x", "r_y", "r_theta"]
    for fold, ref in (("t0", clean), ("t1", turned), ("t3", turned)):
        a = undone.residuals[undone.residuals.fold == fold][cols].to_numpy()
        b = ref.residuals[ref.residuals.fold == fold][cols].to_numpy()
        # the fold's model is refitted by an iterative solver on inputs equal to round-off: the residuals
        # agree to its tolerance (1e-11 m here, 3e-7 relative), far below the turn's 1e-3 m checked below
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    a = turned.residuals[turned.residuals.fold == "t0"]["r_y"].to_numpy()
    assert np.abs(a - clean.residuals[clean.residuals.fold == "t0"]["r_y"].to_numpy()).max() > 1e-3  # the turn shows
    with pytest.raises(ValueError, match="fit_tracks"):
        H.leave_one_trial_out(_fit_legs(fit_t, 0.5), test_t, velocity="bin", frames={"t0": turn})
