"""Tests of jou_lib.core.ekf: the planar EKF (encoder distance + gyro heading) and the IMU integrations.

Oracles: closed-form motions (straight line, circle, constant acceleration) computed here,
numpy's own trapezoids, and the numbers of the real Husky bag documented in its provenance
note (data/README.md, "Real bags": final yaw of the integrated gyro ≈ −199.4°, wheel odometry
≈ −198.4°, gyro z bias at standstill ≈ −0.0003 rad/s).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jou_lib.core import ekf
from jou_lib.core.geometry import quaternion_from_yaw, wrap_angle

HUSKY = Path(__file__).resolve().parents[1] / "data" / "real" / "husky_robot_localization_test1.bag"
T0 = 1_600_000_000 * 10**9


# ---------------------------------------------------------------------------------------------
# synthetic tables
# ---------------------------------------------------------------------------------------------


def _odom(t: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, vx=None, wz=None) -> pd.DataFrame:
    q = quaternion_from_yaw(yaw)
    n = len(t)
    z = np.zeros(n)
    return pd.DataFrame(
        {
            "stamp_ns": T0 + np.round(t * 1e9).astype(np.int64), "x": x, "y": y, "z": z,
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
            "vx": z if vx is None else vx, "vy": z, "vz": z, "wx": z, "wy": z, "wz": z if wz is None else wz,
        }
    )


def _imu(t: np.ndarray, w_base: np.ndarray, a_base: np.ndarray, R_base_imu: np.ndarray | None = None) -> pd.DataFrame:
    """IMU table of base-frame rates/accelerations, expressed in an IMU mounted with R_base_imu."""
    w, a = w_base, a_base
    if R_base_imu is not None:
        w = w_base @ R_base_imu  # R^T v, row-wise
        a = a_base @ R_base_imu
    n = len(t)
    return pd.DataFrame(
        {
            "stamp_ns": T0 + np.round(t * 1e9).astype(np.int64),
            "qx": np.zeros(n), "qy": np.zeros(n), "qz": np.zeros(n), "qw": np.ones(n),
            "wx": w[:, 0], "wy": w[:, 1], "wz": w[:, 2], "ax": a[:, 0], "ay": a[:, 1], "az": a[:, 2],
        }
    )


def _circle_case(turn_scale: float = 0.10, gyro_bias: float = 0.0, still_s: float = 0.0, R_mount=None):
    """Robot standing ``still_s`` then driving a circle (v = 0.5 m/s, ω = 0.2 rad/s) for 20 s.

    The encoders over-estimate turning by ``turn_scale`` (their pose is integrated with the
    wrong yaw); the gyro measures the true rate (+ bias). Returns odom, imu and the true end pose.
    """
    v, w, T = 0.5, 0.2, 20.0
    t_o = np.arange(0.0, still_s + T + 1e-9, 0.02)
    t_i = np.arange(0.0, still_s + T + 1e-9, 1 / 76)
    tau_o = np.clip(t_o - still_s, 0, None)
    yaw_enc = (1 + turn_scale) * w * tau_o
    # encoder pose: exact arcs of the encoder's (wrong) curvature at the true speed
    k = (1 + turn_scale) * w / v
    x_e = np.sin(yaw_enc) / k
    y_e = (1 - np.cos(yaw_enc)) / k
    moving_o = t_o > still_s
    odom = _odom(t_o, x_e, y_e, yaw_enc, vx=np.where(moving_o, v, 0.0), wz=np.where(moving_o, (1 + turn_scale) * w, 0.0))
    # IMU: the gyro rate is the true one; in a stepwise profile the rate switches at still_s
    wz = np.where(t_i >= still_s, w, 0.0) + gyro_bias
    a = np.zeros((len(t_i), 3))
    a[:, 2] = 9.81
    wb = np.stack([np.zeros_like(wz), np.zeros_like(wz), wz], axis=-1)
    imu = _imu(t_i, wb, a, R_mount)
    Rc = v / w
    truth = (Rc * math.sin(w * T), Rc * (1 - math.cos(w * T)), w * T)
    return odom, imu, truth


# ---------------------------------------------------------------------------------------------
# the filter on closed-form motions
# ---------------------------------------------------------------------------------------------


def test_straight_line_exact():
    t = np.arange(0, 10.0 + 1e-9, 0.02)
    odom = _odom(t, 0.5 * t, np.zeros_like(t), np.zeros_like(t), vx=np.full_like(t, 0.5))
    ti = np.arange(0, 10.0 + 1e-9, 1 / 76)
    a = np.zeros((len(ti), 3))
    imu = _imu(ti, np.zeros((len(ti), 3)), a)
    f = ekf.fuse_odometry(odom, imu, gyro_bias=None)
    assert len(f) == len(odom)
    assert f["x"].iloc[-1] == pytest.approx(5.0, abs=1e-9)
    assert np.abs(f["y"]).max() < 1e-12
    assert np.abs(ekf.unwrap_yaw(f)).max() < 1e-12
    assert f["vx"].to_numpy() == pytest.approx(np.full(len(t), 0.5), abs=1e-6)
    assert list(f.columns[:15]) == ["stamp_ns", "time_ns", *ekf.ODOM_COLUMNS]


@pytest.mark.parametrize("method", ["ekf", "closed_form"])
def test_circle_distance_from_encoders_heading_from_gyro(method):
    odom, imu, (xt, yt, tht) = _circle_case(turn_scale=0.10)
    f = ekf.fuse_odometry(odom, imu, gyro_bias=None, method=method, initial_pose="zero")
    yaw = ekf.unwrap_yaw(f)
    assert yaw[-1] == pytest.approx(tht, abs=1e-3)  # the gyro's heading, not the encoders' 1.1·ωT
    assert math.hypot(f["x"].iloc[-1] - xt, f["y"].iloc[-1] - yt) < 2e-3
    # the encoder odometry alone is far off
    enc = ekf.unwrap_yaw(odom)
    assert enc[-1] - tht == pytest.approx(0.1 * tht, rel=1e-6)
    assert math.hypot(odom["x"].iloc[-1] - xt, odom["y"].iloc[-1] - yt) > 0.2


def test_imu_mounting_rotation_applied():
    R = ekf.T_BASE_IMU_HUSKY_TEST1
    odom, imu_rot, (xt, yt, tht) = _circle_case(turn_scale=0.10, R_mount=R)
    f_wrong = ekf.fuse_odometry(odom, imu_rot, None, gyro_bias=None, initial_pose="zero")
    f = ekf.fuse_odometry(odom, imu_rot, R, gyro_bias=None, initial_pose="zero")
    assert ekf.unwrap_yaw(f)[-1] == pytest.approx(tht, abs=1e-3)
    assert abs(ekf.unwrap_yaw(f_wrong)[-1] - tht) > 1.0  # yaw rate read on the IMU's y axis: none
    T4 = np.eye(4)
    T4[:3, :3] = R
    T4[:3, 3] = (0.0, -0.3, 0.52)
    f4 = ekf.fuse_odometry(odom, imu_rot, T4, gyro_bias=None, initial_pose="zero")
    assert np.allclose(f4[["x", "y", "qz", "qw"]], f[["x", "y", "qz", "qw"]])


def test_rotation_from_rpy_matches_ros_convention():
    # static_transform_publisher 0 -0.3 0.52 -1.5708 0 1.5708 base_link imu_link: IMU y axis is base z
    R = ekf.T_BASE_IMU_HUSKY_TEST1
    assert R @ np.array([0.0, 1.0, 0.0]) == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)
    assert R @ np.array([1.0, 0.0, 0.0]) == pytest.approx([0.0, -1.0, 0.0], abs=1e-12)
    from scipy.spatial.transform import Rotation

    r, p_, y = 0.3, -0.2, 1.1
    assert ekf.rotation_from_rpy(r, p_, y) == pytest.approx(Rotation.from_euler("xyz", [r, p_, y]).as_matrix())


def test_gyro_bias_estimated_at_standstill():
    bias = 0.01
    odom, imu, (xt, yt, tht) = _circle_case(turn_scale=0.05, gyro_bias=bias, still_s=5.0)
    b, still = ekf.estimate_gyro_bias(imu, odom)
    assert b == pytest.approx(bias, abs=1e-9)
    assert still == pytest.approx(5.0, abs=0.05)
    f = ekf.fuse_odometry(odom, imu, initial_pose="zero")  # gyro_bias="standstill" by default
    assert f.attrs["gyro_bias"] == pytest.approx(bias, abs=1e-9)
    assert ekf.unwrap_yaw(f)[-1] == pytest.approx(tht, abs=2e-3)
    f0 = ekf.fuse_odometry(odom, imu, gyro_bias=None, initial_pose="zero")
    assert ekf.unwrap_yaw(f0)[-1] - tht == pytest.approx(bias * 25.0, abs=5e-3)  # the bias integrates


def test_without_imu_equals_encoder_odometry():
    """The thesis's "IMU not initialised" case: the fused odometry is the raw one (§7's rule)."""
    rng = np.random.default_rng(3)
    n = 3000
    t = np.cumsum(np.full(n, 0.02) + rng.uniform(-1e-3, 1e-3, n))
    yaw = np.cumsum(rng.normal(0, 0.01, n)) + 2.5
    x = np.cumsum(rng.normal(0.01, 0.002, n) * np.cos(yaw))
    y = np.cumsum(rng.normal(0.01, 0.002, n) * np.sin(yaw))
    odom = _odom(t, x, y, yaw)
    f = ekf.fuse_odometry(odom, None)
    assert np.abs(f["x"] - odom["x"]).max() < 1e-9
    assert np.abs(f["y"] - odom["y"]).max() < 1e-9
    assert np.abs(ekf.unwrap_yaw(f) - np.unwrap(yaw)).max() < 1e-9
    assert f.attrs["imu_used"] is False


def test_ekf_equals_closed_form_on_random_increments():
    rng = np.random.default_rng(7)
    n = 20000
    dd = np.abs(rng.normal(0.01, 0.003, n))
    de = rng.normal(0.0, 0.01, n)
    dg = de * 0.93 + rng.normal(0, 1e-4, n)
    dt = np.full(n, 0.02)
    pose, P = ekf.ekf_fuse(dd, de, dg, dt)
    cf = ekf.fuse_closed_form(dd, np.concatenate([[0.0], np.cumsum(dg)]))
    assert np.abs(pose[:, 2] - cf[:, 2]).max() < 2e-3  # rad, after 20 000 steps / 200 m
    assert np.hypot(*(pose[:, :2] - cf[:, :2]).T).max() < 0.05
    # a covariance: symmetric, positive semi-definite, growing position uncertainty
    assert np.allclose(P, np.swapaxes(P, 1, 2))
    assert np.all(np.linalg.eigvalsh(P[1:]) > -1e-12)
    assert P[-1, 0, 0] + P[-1, 1, 1] > P[n // 10, 0, 0] + P[n // 10, 1, 1]


def test_ekf_long_run_keeps_its_shape_and_stays_finite():
    """A long run (its speed is measured in benchmarks/bench_ekf.py, not here)."""
    n = 200_000
    rng = np.random.default_rng(0)
    args = (np.full(n, 0.01), rng.normal(0, 0.01, n), rng.normal(0, 0.01, n), np.full(n, 0.02))
    pose, _ = ekf.ekf_fuse(*args)
    assert pose.shape == (n + 1, 3)
    assert np.all(np.isfinite(pose))


# ---------------------------------------------------------------------------------------------
# IMU integration (thesis §6.2)
# ---------------------------------------------------------------------------------------------


def test_integrate_imu_constant_acceleration_and_heading():
    ti = np.arange(0, 10.0 + 1e-9, 0.01)
    n = len(ti)
    a = np.zeros((n, 3))
    a[:, 0] = 0.1
    imu = _imu(ti, np.zeros((n, 3)), a)
    out = ekf.integrate_imu(imu, initial_yaw=math.radians(30))
    d = 0.5 * 0.1 * 10.0**2  # 5 m along the heading
    assert out["x"].iloc[-1] == pytest.approx(d * math.cos(math.radians(30)), rel=1e-9)
    assert out["y"].iloc[-1] == pytest.approx(d * math.sin(math.radians(30)), rel=1e-9)
    assert out["v_fwd"].iloc[-1] == pytest.approx(1.0, rel=1e-9)
    assert np.abs(out["v_lat"]).max() < 1e-12


def test_integrate_imu_lateral_bias_and_its_removal():
    """A lateral acceleration bias makes the IMU path run sideways; removing the lateral
    velocity (thesis Fig. 6.9) keeps the path on the heading."""
    ti = np.arange(0, 20.0 + 1e-9, 1 / 76)
    n = len(ti)
    a = np.zeros((n, 3))
    a[:, 0] = 0.05
    a[:, 1] = 0.0565
    imu = _imu(ti, np.zeros((n, 3)), a)
    raw = ekf.integrate_imu(imu)
    nolat = ekf.integrate_imu(imu, remove_lateral_velocity=True)
    T = ti[-1]
    assert raw["y"].iloc[-1] == pytest.approx(0.5 * 0.0565 * T**2, rel=1e-6)
    assert np.abs(nolat["y"]).max() < 1e-12
    assert nolat["x"].iloc[-1] == pytest.approx(0.5 * 0.05 * T**2, rel=1e-6)
    corrected = ekf.integrate_imu(imu, accel_bias=(0.05, 0.0565))
    assert np.abs(corrected[["x", "y"]].to_numpy()).max() < 1e-9


def test_integrate_imu_heading_on_a_circle_unwrapped():
    w = 0.5
    ti = np.arange(0, 40.0 + 1e-9, 1 / 76)
    n = len(ti)
    wb = np.zeros((n, 3))
    wb[:, 2] = w
    imu = _imu(ti, wb, np.zeros((n, 3)))
    out = ekf.integrate_imu(imu)
    assert out["theta"].iloc[-1] == pytest.approx(w * ti[-1], rel=1e-9)  # 20 rad, not wrapped
    assert np.all(np.diff(out["theta"]) > 0)
    assert out["theta_wrapped"].to_numpy() == pytest.approx(wrap_angle(out["theta"].to_numpy()))


def test_acceleration_means_eq_6_1():
    rng = np.random.default_rng(1)
    n = 5000
    a = rng.normal(0, 0.3, (n, 3)) + np.array([0.0693, 0.0565, 9.81])
    imu = _imu(np.arange(n) / 76, np.zeros((n, 3)), a)
    ax, ay = ekf.imu_acceleration_means(imu)
    assert ax == pytest.approx(a[:, 0].mean(), abs=1e-12)
    assert ay == pytest.approx(a[:, 1].mean(), abs=1e-12)
    R = ekf.T_BASE_IMU_HUSKY_TEST1
    imu_r = _imu(np.arange(n) / 76, np.zeros((n, 3)), a, R)
    assert ekf.imu_acceleration_means(imu_r, R) == pytest.approx((ax, ay), abs=1e-12)


def test_unwrap_yaw_consistent():
    yaw = np.linspace(0, 6 * math.pi, 500)
    odom = _odom(np.arange(500) * 0.02, np.zeros(500), np.zeros(500), wrap_angle(yaw))
    assert ekf.unwrap_yaw(odom) == pytest.approx(yaw, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# the real Husky bag (robot_localization's test1.bag): IMU mounted rotated, no /odometry/filtered
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def husky():
    if not HUSKY.exists():
        pytest.skip("real Husky bag not present")
    from jou_lib.io.bags import read_topics

    d = read_topics(HUSKY, ["/husky_velocity_controller/odom", "/imu/data"])
    return d["/husky_velocity_controller/odom"], d["/imu/data"]


def test_husky_gravity_in_base_link(husky):
    _, imu = husky
    g_imu = imu[["ax", "ay", "az"]].to_numpy().mean(axis=0)
    assert g_imu[1] == pytest.approx(9.79, abs=0.02)  # gravity on the IMU's y axis as recorded
    b = ekf.imu_in_base(imu, ekf.T_BASE_IMU_HUSKY_TEST1)
    g = b[["ax", "ay", "az"]].to_numpy().mean(axis=0)
    assert g[2] == pytest.approx(9.79, abs=0.02)
    # the horizontal residue of a nearly level IMU: < 0.3 m/s² (< 1.8° of tilt). The README's
    # (0.11, 0.03) is not what the whole-run mean gives: (−0.079, 0.215) m/s².
    assert np.hypot(g[0], g[1]) < 0.3
    assert g == pytest.approx([-0.0785, 0.2153, 9.7906], abs=2e-3)


def test_husky_gyro_bias_at_standstill(husky):
    odom, imu = husky
    b, still = ekf.estimate_gyro_bias(imu, odom, ekf.T_BASE_IMU_HUSKY_TEST1)
    assert b == pytest.approx(-0.0003, abs=1e-4)
    assert still > 5.0


def test_husky_fused_yaw_follows_the_gyro(husky):
    odom, imu = husky
    R = ekf.T_BASE_IMU_HUSKY_TEST1
    f = ekf.fuse_odometry(odom, imu, R)
    yaw_f = ekf.unwrap_yaw(f)
    yaw_o = ekf.unwrap_yaw(odom.sort_values("stamp_ns"))
    d_f = math.degrees(yaw_f[-1] - yaw_f[0])
    d_o = math.degrees(yaw_o[-1] - yaw_o[0])
    assert d_o == pytest.approx(-198.4, abs=0.5)  # README: wheel odometry
    assert d_f == pytest.approx(-199.4, abs=2.0)  # README: integrated gyro
    # oracle: numpy's trapezoid of the rotated, bias-corrected gyro over the odometry's span
    w = imu.sort_values("stamp_ns")
    wz = (w[["wx", "wy", "wz"]].to_numpy() @ R.T)[:, 2] - f.attrs["gyro_bias"]
    ts = w["stamp_ns"].to_numpy() * 1e-9
    to = odom["stamp_ns"].to_numpy() * 1e-9
    sel = (ts >= to.min()) & (ts <= to.max())
    gyro = math.degrees(np.trapezoid(wz[sel], ts[sel]))
    assert d_f == pytest.approx(gyro, abs=0.2)
    # mid-run the fused heading departs from the wheel odometry's by up to ≈ 11° (README)
    yaw_o_at = np.interp(f["stamp_ns"], odom.sort_values("stamp_ns")["stamp_ns"], yaw_o)
    assert 5.0 < math.degrees(np.max(np.abs((yaw_f - yaw_f[0]) - (yaw_o_at - yaw_o[0])))) < 16.0
    # the fused distance is the encoders': same path length
    L_f = np.sum(np.hypot(np.diff(f["x"]), np.diff(f["y"])))
    L_o = np.sum(np.hypot(np.diff(odom["x"]), np.diff(odom["y"])))
    assert L_f == pytest.approx(L_o, rel=1e-6)
