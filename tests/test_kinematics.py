"""jou_lib.models.kinematics: effective wheel radii and track width of a differential drive, with
cluster-robust standard errors. The oracle is a simulated robot with known wheel errors, written
from the wheels' side: each wheel travels ``r_true φ``, the odometry counts ``r_nominal φ`` and
divides by the nominal track width — an independent statement of (K1)–(K2)."""

from __future__ import annotations

import numpy as np
import pytest

from jou_lib.core.geometry import se2
from jou_lib.errors import JouError
from jou_lib.models.kinematics import (
    PARAMETERS, WheelCorrection, corrected_track, fit_wheel_correction, integrate_increments, odometry_increments,
)  # fmt: skip

B = 0.30  # m, nominal track width
TRUE = {"left_wheel_radius_multiplier": 0.995, "right_wheel_radius_multiplier": 1.007, "wheel_separation_multiplier": 1.04}


def _robot(rng, n_bags=12, legs_per_bag=10, samples=60, bag_sd=0.0, slip_sd=2e-4, mult=TRUE):
    """Legs of arcs at several curvatures: the true pose from the wheels' true travel, the
    odometry from the counts with nominal radii and track width. ``bag_sd``: a per-bag error of
    the left wheel's radius (a floor, a tyre pressure) shared by the bag's legs; ``slip_sd``:
    independent slip per sample (m)."""
    cL0, cR0, cb = mult["left_wheel_radius_multiplier"], mult["right_wheel_radius_multiplier"], mult["wheel_separation_multiplier"]
    T_odo, T_ref, bags = [], [], []
    for b in range(n_bags):
        cL = cL0 * (1 + bag_sd * rng.standard_normal())
        for _ in range(legs_per_bag):
            v, w = rng.choice([0.3, -0.3, 0.6]), rng.choice([0.0, 0.4, -0.4, 0.8])
            dt = 0.05
            # wheel travels the odometry counts (nominal radii) for the commanded motion, plus slip
            dR_hat = (v + w * B / 2) * dt + slip_sd * rng.standard_normal(samples)
            dL_hat = (v - w * B / 2) * dt + slip_sd * rng.standard_normal(samples)
            ds_hat, dth_hat = (dR_hat + dL_hat) / 2, (dR_hat - dL_hat) / B
            dR, dL = cR0 * dR_hat, cL * dL_hat  # what the wheels really travelled
            ds, dth = (dR + dL) / 2, (dR - dL) / (cb * B)
            T_odo.append(integrate_increments(ds_hat, dth_hat))
            T_ref.append(integrate_increments(ds, dth)[-1])
            bags.append(f"bag{b}")
    return T_odo, T_ref, bags


def test_increments_and_integration_are_inverse():
    rng = np.random.default_rng(0)
    ds, dth = rng.normal(0.02, 0.01, 50), rng.normal(0.0, 0.02, 50)
    T = integrate_increments(ds, dth)
    a, b = odometry_increments(T)
    assert np.allclose(a, ds, atol=1e-12) and np.allclose(b, dth, atol=1e-12)
    # a straight run backwards: negative travel
    a, _ = odometry_increments(integrate_increments(-np.full(5, 0.01), np.zeros(5)))
    assert np.allclose(a, -0.01)


def test_the_correction_of_known_wheels_is_exact():
    """Without slip, the odometry re-integrated with the true multipliers is the true motion."""
    T_odo, T_ref, _ = _robot(np.random.default_rng(1), n_bags=1, legs_per_bag=5, slip_sd=0.0)
    s = (TRUE["left_wheel_radius_multiplier"] + TRUE["right_wheel_radius_multiplier"]) / 2
    c_b = TRUE["wheel_separation_multiplier"]
    kappa = (TRUE["right_wheel_radius_multiplier"] - TRUE["left_wheel_radius_multiplier"]) / (c_b * B)
    corr = WheelCorrection(s, kappa, s / c_b, track_width=B)
    for T, R in zip(T_odo, T_ref):
        assert np.allclose(corrected_track(T, corr)[-1], R, atol=1e-12)
    assert corr.multipliers(B) == pytest.approx(TRUE, abs=1e-12)


def test_known_wheel_errors_are_recovered_within_their_standard_errors():
    rng = np.random.default_rng(2)
    cal = fit_wheel_correction(*_robot(rng, bag_sd=0.002), track_width=B)
    assert cal.n_legs == 120 and cal.n_clusters == 12 and all(cal.free) and not cal.notes
    got = cal.correction.multipliers(B)
    s = (TRUE["left_wheel_radius_multiplier"] + TRUE["right_wheel_radius_multiplier"]) / 2
    truth = np.array([s, (TRUE["right_wheel_radius_multiplier"] - TRUE["left_wheel_radius_multiplier"]) / (TRUE["wheel_separation_multiplier"] * B),
                      s / TRUE["wheel_separation_multiplier"]])  # fmt: skip
    est = np.array([getattr(cal.correction, k) for k in PARAMETERS])
    assert np.all(np.abs(est - truth) < 4 * cal.se), (est, truth, cal.se)
    for k, v in TRUE.items():
        assert abs(got[k] - v) < 0.01, (k, got[k], v)
    assert np.all(cal.rms_after < cal.rms_before)  # the systematic error is the larger part here
    lo, hi = cal.interval("heading_scale")
    assert lo < truth[2] < hi


def test_clustered_standard_errors_match_the_spread_over_repeated_experiments():
    """Monte Carlo over 40 simulated experiments with a per-bag effect: the cluster-robust SE of
    the heading drift is the spread of the estimates (within the Monte Carlo error), while the legs
    treated as independent (one cluster per leg) claim a precision about twice too good."""
    rng = np.random.default_rng(3)
    est, se_c, se_i = [], [], []
    for _ in range(40):
        T_odo, T_ref, bags = _robot(rng, n_bags=10, legs_per_bag=8, samples=40, bag_sd=0.004)
        c = fit_wheel_correction(T_odo, T_ref, bags, track_width=B)
        i = fit_wheel_correction(T_odo, T_ref, [f"{b}-{k}" for k, b in enumerate(bags)], track_width=B)
        est.append(c.correction.heading_per_m)
        se_c.append(c.se[1])
        se_i.append(i.se[1])
    sd = np.std(est, ddof=1)
    assert 0.6 < np.mean(se_c) / sd < 1.5, (np.mean(se_c), sd)
    assert np.mean(se_i) / sd < 0.7, (np.mean(se_i), sd)


def test_what_the_motion_cannot_determine_is_said_not_guessed():
    rng = np.random.default_rng(4)
    T_odo, T_ref = [], []
    for _ in range(20):  # straight runs only: a wrong track width is invisible
        ds = np.full(40, 0.01)
        T_odo.append(integrate_increments(ds, np.zeros(40)))
        T_ref.append(integrate_increments(1.01 * ds, np.full(40, 0.001) + 1e-4 * rng.standard_normal(40))[-1])
    cal = fit_wheel_correction(T_odo, T_ref, ["a"] * 10 + ["b"] * 10)
    assert cal.free == (True, True, False) and cal.correction.heading_scale == 1.0
    assert any("heading scale not determined" in n for n in cal.notes)
    assert cal.correction.scale == pytest.approx(1.01, abs=2e-3) and cal.correction.heading_per_m == pytest.approx(0.1, abs=0.01)
    one = fit_wheel_correction(T_odo, T_ref, ["a"] * 20)
    assert one.n_clusters == 1 and np.all(np.isnan(one.se[:2])) and any("one cluster" in n for n in one.notes)


def test_bad_input():
    with pytest.raises(JouError, match="as many"):
        fit_wheel_correction([np.stack([np.eye(3)] * 3)], [], ["a"])
    with pytest.raises(JouError, match="track_width"):
        WheelCorrection().multipliers(0.0)
    with pytest.raises(ValueError):
        odometry_increments(np.eye(3)[None])


def test_a_reference_pose_of_another_frame_is_not_absorbed():
    """The fit takes the reference as given in base_link: a leg's motion, not its absolute pose."""
    T_odo, T_ref, bags = _robot(np.random.default_rng(5), n_bags=3, legs_per_bag=6, slip_sd=0.0)
    shifted = [se2(5.0, -3.0, 1.0) @ R for R in T_ref]  # an absolute offset is not a leg's motion
    a = fit_wheel_correction(T_odo, T_ref, bags, track_width=B)
    b = fit_wheel_correction(T_odo, shifted, bags, track_width=B)
    assert np.max(a.rms_after) < 1e-9 and np.max(b.rms_after) > 0.1


def test_the_analytic_jacobian_is_the_derivative_of_the_reintegration():
    """The exact derivatives of the re-integrated legs' errors against central differences of
    :meth:`WheelLegs.errors` (with the (K1) coupling term), away from the nominal point."""
    from jou_lib.models.kinematics import WheelLegs

    T_odo, T_ref, _ = _robot(np.random.default_rng(7), n_bags=2, legs_per_bag=4, samples=30)
    legs = WheelLegs(T_odo, T_ref)
    theta = np.array([1.01, 0.03, 0.96])
    _, J = legs.errors_jacobian(theta, B)
    for k, h in enumerate((1e-6, 1e-7, 1e-6)):
        dp, dm = theta.copy(), theta.copy()
        dp[k] += h
        dm[k] -= h
        num = (legs.errors(dp, B) - legs.errors(dm, B)) / (2 * h)
        assert np.allclose(J[:, :, k], num, rtol=1e-6, atol=1e-8), (k, np.abs(J[:, :, k] - num).max())
