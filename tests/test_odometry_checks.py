"""jou_lib.studies.odometry_checks against independent oracles: an odometry integrated step by step with a
known heading law (the law's leg errors from SE(2) composition, not from the formula), a turned
reference frame simulated directly, hand-computed statistics and counts."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from jou_lib.core.geometry import p, se2, se2_inv
from jou_lib.pipeline.track import ReferenceTrack
from jou_lib.studies.odometry_checks import compare_odometries, fit_heading_law, frame_yaw_error, legs_containing, reference_checks, step_counts


def test_compare_odometries_by_hand():
    legs = pd.DataFrame({"direction": ["forward"] * 3 + ["backward"] * 2, "vx": [0.3] * 3 + [-0.3] * 2,
                         "vtheta": 0.0, "e_x": [1.0, -1.0, 3.0, 0.5, 0.5], "e_y": 0.0, "e_theta": [0.1, 0.1, 0.1, 0.0, 0.0],
                         "raw_e_x": [2.0, 2.0, 2.0, 0.0, 1.0], "raw_e_y": 0.0, "raw_e_theta": [1.0, 0.0, -1.0, 2.0, 2.0]})  # fmt: skip
    t = compare_odometries(legs).set_index(["direction", "odometry"])
    f = t.loc[("forward", "fused")]
    assert (f["n"], f["mean_e_x"], f["sd_e_x"]) == (3, 1.0, 2.0)
    assert f["rms_e_x"] == pytest.approx(np.sqrt(11 / 3))
    r = t.loc[("forward", "raw")]
    assert r["mean_e_theta"] == 0.0 and r["rms_e_theta"] == pytest.approx(np.sqrt(2 / 3)) and r["sd_e_x"] == 0.0
    assert t.loc[("all", "raw"), "n"] == 5 and t.loc[("all", "raw"), "mean_e_theta"] == pytest.approx(0.8)
    with pytest.raises(KeyError, match="raw_e_x"):
        compare_odometries(legs.drop(columns="raw_e_x"))


def _law_legs(g, c, n_legs=40, steps=25, seed=0):
    """A reference walked in random steps and an odometry whose heading increment per step is
    g·Δθ_ref − c, integrated step by step; legs of ``steps`` steps, errors (4.54) by SE(2) composition."""
    rng = np.random.default_rng(seed)
    n = n_legs * steps
    dth = rng.normal(0.0, 0.05, n)
    dd = rng.uniform(0.2, 0.4, n)
    T_ref, T_odo = [np.eye(3)], [np.eye(3)]
    for k in range(n):  # the odometry's step: the reference's distance, its own heading increment
        T_ref.append(T_ref[-1] @ se2(dd[k], 0.0, dth[k]))
        T_odo.append(T_odo[-1] @ se2(dd[k], 0.0, g * dth[k] - c))
    T_ref, T_odo = np.array(T_ref), np.array(T_odo)
    a = np.arange(0, n, steps)
    b = a + steps
    T_L = se2_inv(T_ref[a]) @ T_ref[b]
    e = p(se2_inv(T_L) @ (se2_inv(T_odo[a]) @ T_odo[b]))
    return e[:, 2], p(T_L)[:, 2], np.full(n_legs, steps), e


def test_heading_law_recovered_from_an_integrated_odometry():
    e_th, dth_ref, steps, _ = _law_legs(0.985, 6.967e-4)
    fit = fit_heading_law(e_th, dth_ref, steps, 0.985, 6.967e-4)
    assert fit.gain_minus_1 == pytest.approx(-0.015, abs=1e-10)
    assert fit.per_step == pytest.approx(6.967e-4, abs=1e-12)
    assert fit.max_law < 1e-12 and fit.max_fit < 1e-12 and fit.n == 40
    # a wrong stated law shows: c off by 1e-6 per step → 25e-6 per leg
    wrong = fit_heading_law(e_th, dth_ref, steps, 0.985, 6.957e-4)
    assert wrong.max_law == pytest.approx(25 * 1e-6, rel=1e-6)
    assert np.isnan(fit_heading_law(e_th, dth_ref, steps).rms_law)


def test_heading_law_noise_gives_its_standard_error():
    rng = np.random.default_rng(4)
    e_th, dth_ref, steps, _ = _law_legs(1.02, 1e-4, n_legs=60)
    noisy = e_th + rng.normal(0.0, 1e-3, len(e_th))
    fit = fit_heading_law(noisy, dth_ref, steps)
    assert abs(fit.gain_minus_1 - 0.02) < 4 * fit.se_gain_minus_1
    assert fit.rms_fit == pytest.approx(1e-3, rel=0.25)


def test_frame_yaw_error_matches_a_turned_reference():
    rng = np.random.default_rng(2)
    A = se2(rng.normal(0, 1, 20), rng.normal(0, 1, 20), rng.normal(0, 1, 20))  # true motions
    delta = rng.normal(0, 0.05, 20)
    R = se2(np.zeros(20), np.zeros(20), delta)
    T_L = se2_inv(R) @ A @ R  # the reference's base frame is the true one turned by δ
    e_direct = p(se2_inv(T_L) @ A)  # a perfect odometry (T_O = A), (4.54)
    np.testing.assert_allclose(frame_yaw_error(p(T_L), delta), e_direct, atol=1e-12)
    # a straight leg: e_y = sin δ · d forward, −sin δ · d backward; e_x = (cos δ − 1) d
    e = frame_yaw_error([[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]], 0.01)
    np.testing.assert_allclose(e, [[0.5 * (np.cos(0.01) - 1), 0.5 * np.sin(0.01), 0.0],
                                   [-0.5 * (np.cos(0.01) - 1), -0.5 * np.sin(0.01), 0.0]], atol=1e-15)  # fmt: skip


def test_counts():
    legs = pd.DataFrame({"t_start_ns": [0, 10, 20], "t_end_ns": [10, 20, 35]})
    np.testing.assert_array_equal(step_counts(legs, np.arange(0, 40, 5)), [2, 2, 3])
    np.testing.assert_array_equal(legs_containing(legs, [10, 11, 36, 0]), [1, 1, 0])  # (start, end]


def test_reference_checks_finds_the_glitch_leg_and_the_law():
    n = 300
    t = (np.arange(n) * 100_000_000).astype(np.int64)  # 10 Hz
    x = 0.3 * np.arange(n) * 1.0
    y = np.zeros(n)
    y[150:] += 0.8  # an RTK jump across the heading at sample 150
    T = se2(x, y, np.zeros(n))
    ref = ReferenceTrack(t, T, [None] * n, False, "", [])
    legs = pd.DataFrame({"bag": "m.bag", "trajectory": "m", "leg": [1, 2, 3], "vx": 3.0, "vtheta": 0.0, "imu_ok": True,
                         "t_start_ns": t[[0, 100, 200]], "t_end_ns": t[[100, 200, 299]], "e_x": [0.0, 0.01, 0.0],
                         "e_y": [0.0, 0.8, 0.0], "e_theta": [-100 * 1e-4, -100 * 1e-4, -99 * 1e-4], "ref_theta": 0.0,
                         "distance": 30.0, "d0": 30.0})  # fmt: skip
    table, out = reference_checks(legs, {"m.bag": ref}, laws={"m.bag": (1.0, 1e-4)}, outlier_alpha=None)
    row = table.iloc[0]
    assert row["glitches"] == 1 and row["glitch_legs"] == 1 and row["glitch_legs_removed"] == 0
    np.testing.assert_array_equal(out["glitches"], [0, 1, 0])
    np.testing.assert_array_equal(out["steps"], [100, 100, 99])
    assert row["max_law"] == pytest.approx(0.0, abs=1e-15) and row["per_step"] == pytest.approx(1e-4)


def test_reference_checks_counts_a_removed_glitch_leg():
    rng = np.random.default_rng(8)
    n_legs, steps = 9, 50
    t = (np.arange(n_legs * steps + 1) * 100_000_000).astype(np.int64)
    x = 0.3 * np.arange(len(t))
    y = np.where(np.arange(len(t)) >= 4 * steps + 20, 0.8, 0.0)  # a jump inside leg 5
    ref = ReferenceTrack(t, se2(x, y, np.zeros(len(t))), [None] * len(t), False, "", [])
    e = rng.normal(0, 0.01, (n_legs, 3))
    e[4] = [0.05, 0.8, 0.0]
    legs = pd.DataFrame({"bag": "m.bag", "trajectory": "m", "leg": np.arange(1, n_legs + 1), "vx": 3.0, "vtheta": 0.0,
                         "imu_ok": True, "t_start_ns": t[:-1:steps], "t_end_ns": t[steps::steps], "e_x": e[:, 0],
                         "e_y": e[:, 1], "e_theta": e[:, 2], "ref_theta": 0.0, "distance": 15.0, "d0": 15.0})  # fmt: skip
    table, out = reference_checks(legs, {"m.bag": ref})
    assert table.iloc[0]["glitch_legs"] == 1 and table.iloc[0]["glitch_legs_removed"] == 1
    assert out["outlier"].tolist() == [k == 4 for k in range(n_legs)]
