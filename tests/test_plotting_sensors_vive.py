"""Tests of the notebook-01/02 library: the §6.2 tracks and their errors (jou_lib.core.ekf), the GNSS
reference (navsat_to_enu, compare_with_gnss), the §6.3 triplets and trend (jou_lib.pipeline.vive), and the
plot functions of jou_lib.plotting.sensors / .vive.

Oracles: closed-form motions (straight line, circle), a closed-form WGS 84 geodetic → ECEF → ENU
conversion written here (independent of pyproj), ``rotation_from_rpy`` for the tilt, numpy's
least squares (``polyfit`` with its covariance) and Student's t for the trend, and the noise-free
experiment 2 of the simulator (known reflector layout).
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")  # this test process only: no display here

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from scipy import stats  # noqa: E402

from jou_lib.core import ekf  # noqa: E402
from jou_lib import plotting
from jou_lib.pipeline import vive
from jou_lib.core.geometry import quaternion_from_yaw  # noqa: E402
from jou_lib.simulate import vive_leica as vl  # noqa: E402
from jou_lib.io.setup import SIDES, default_setup

JACKAL = default_setup()  # the thesis's Jackal, data/setups/jackal_thesis.yaml
REFLECTORS_R = np.vstack([JACKAL.reference.triplet(s) for s in SIDES])  # reflectors 1-6


T0 = 1_600_000_000 * 10**9


def _odom(t, x, y, yaw, vx, wz) -> pd.DataFrame:
    q = quaternion_from_yaw(np.asarray(yaw, dtype=float))
    n = len(t)
    z = np.zeros(n)
    return pd.DataFrame(
        {"stamp_ns": T0 + np.round(np.asarray(t) * 1e9).astype(np.int64), "x": x, "y": y, "z": z,
         "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
         "vx": vx, "vy": z, "vz": z, "wx": z, "wy": z, "wz": wz}
    )  # fmt: skip


def _imu(t, w_base, a_base, R_base_imu=None) -> pd.DataFrame:
    w, a = np.asarray(w_base, float), np.asarray(a_base, float)
    if R_base_imu is not None:
        w, a = w @ R_base_imu, a @ R_base_imu  # R^T v, row-wise
    n = len(t)
    return pd.DataFrame(
        {"stamp_ns": T0 + np.round(np.asarray(t) * 1e9).astype(np.int64),
         "qx": np.zeros(n), "qy": np.zeros(n), "qz": np.zeros(n), "qw": np.ones(n),
         "wx": w[:, 0], "wy": w[:, 1], "wz": w[:, 2], "ax": a[:, 0], "ay": a[:, 1], "az": a[:, 2]}
    )  # fmt: skip


def _circle(v=0.5, w=0.2, T=20.0, still=2.0, tilt=(0.0, 0.0)):
    """Standstill, then a circle at (v, ω) for T s, exact encoders; IMU with a tilt, at 76 Hz."""
    t_o = np.arange(0.0, still + T + 1e-9, 0.02)
    tau = np.clip(t_o - still, 0.0, None)
    R = v / w
    yaw = w * tau
    moving = t_o > still
    odom = _odom(t_o, R * np.sin(yaw), R * (1 - np.cos(yaw)), yaw, np.where(moving, v, 0.0), np.where(moving, w, 0.0))
    t_i = np.arange(0.0, still + T + 1e-9, 1 / 76)
    mv = t_i > still
    wz = np.where(mv, w, 0.0)
    a = np.stack([np.zeros_like(t_i), np.where(mv, v * w, 0.0), np.full_like(t_i, ekf.STANDARD_GRAVITY)], axis=-1)
    R_tilt = ekf.rotation_from_rpy(tilt[0], tilt[1], 0.0)
    imu = _imu(t_i, np.stack([np.zeros_like(wz), np.zeros_like(wz), wz], axis=-1), a, R_tilt)
    truth = pd.DataFrame({"stamp_ns": odom["stamp_ns"], "x": odom["x"], "y": odom["y"], "theta": yaw})
    return odom, imu, truth


# ---------------------------------------------------------------------------------------------
# tracks (thesis §6.2)
# ---------------------------------------------------------------------------------------------


def test_odometry_track_relative_frame_and_accelerations():
    t = np.arange(0.0, 10.0 + 1e-9, 0.02)
    a = 0.1
    s = 0.5 * a * t**2
    th0 = math.pi / 2  # driving north from (1, 2): relative, the robot drives along +x
    odom = _odom(t, 1.0 + 0 * s, 2.0 + s, np.full_like(t, th0), a * t, np.zeros_like(t))
    tr = ekf.odometry_track(odom)
    assert list(tr.columns) == ekf.TRACK_COLUMNS
    assert tr["x"].to_numpy() == pytest.approx(s, abs=1e-12)
    assert tr["y"].to_numpy() == pytest.approx(0.0, abs=1e-12)
    assert tr["theta"].to_numpy() == pytest.approx(0.0, abs=1e-12)
    assert tr["a_fwd"].to_numpy() == pytest.approx(a, abs=1e-9)  # d(a t)/dt
    assert tr["t"].iloc[0] == 0.0 and tr["t"].iloc[-1] == pytest.approx(10.0)
    # repeated stamps are dropped, not divided by zero
    dup = pd.concat([odom.iloc[:5], odom.iloc[4:]], ignore_index=True)
    assert len(ekf.odometry_track(dup)) == len(odom)


def test_centripetal_acceleration_on_a_circle():
    odom, _, _ = _circle(v=0.5, w=0.2)
    tr = ekf.odometry_track(odom)
    moving = tr["v_fwd"] > 0
    assert tr.loc[moving, "a_lat"].to_numpy() == pytest.approx(0.5**2 / (0.5 / 0.2))  # v²/R = v ω


def test_sensor_tracks_and_errors_on_a_circle():
    odom, imu, truth = _circle()
    tracks = ekf.sensor_tracks(odom, imu)
    assert tuple(tracks) == ekf.SOURCES
    for tr in tracks.values():
        assert list(tr.columns) == ekf.TRACK_COLUMNS
        assert tr["t"].iloc[0] == pytest.approx(0.0, abs=1e-9)  # one time axis from the first encoder stamp
    err = ekf.track_errors(tracks, truth)
    # exact encoders and gyro: the encoders and the EKF follow the truth
    assert err.loc["encoders", "end_position_error"] < 1e-9
    assert abs(err.loc["encoders", "end_heading_error"]) < 1e-9
    assert err.loc["ekf", "length_ratio"] == pytest.approx(1.0, abs=1e-6)
    # the EKF's heading is the gyro's, which sees the rate step at 76 Hz, not 50 Hz: ≈ ω·Δt/2
    assert abs(err.loc["ekf", "end_heading_error"]) < 2e-3
    assert err.loc["ekf", "end_position_error"] < 1e-2
    # the IMU heading is the gyro's: exact up to the trapezoid of a rate step
    assert abs(err.loc["imu", "end_heading_error"]) < 2e-3
    # tracks shifted and rotated by a known amount: the errors are the closed form
    sh = {"k": tracks["encoders"].assign(x=tracks["encoders"]["x"] + 0.3, theta=tracks["encoders"]["theta"] + 0.05)}
    e = ekf.track_errors(sh, truth).loc["k"]
    assert e["end_position_error"] == pytest.approx(0.3, abs=1e-3)
    assert e["end_heading_error"] == pytest.approx(0.05, abs=1e-4)
    assert e["max_heading_error"] == pytest.approx(0.05, abs=1e-4)
    assert e["rms_position_error"] == pytest.approx(0.3, abs=1e-3)


def test_sensor_tracks_take_a_recorded_ekf():
    odom, imu, _ = _circle()
    fused = ekf.fuse_odometry(odom, imu, initial_pose="zero")
    fused.attrs["topic"] = JACKAL.topics.odom_filtered
    tr = ekf.sensor_tracks(odom, imu, fused, gyro_bias=0.0)
    assert tr["ekf"].attrs["origin"] == JACKAL.topics.odom_filtered
    assert tr["ekf"]["x"].to_numpy() == pytest.approx(ekf.odometry_track(fused)["x"].to_numpy())
    with pytest.raises(ValueError):
        ekf.sensor_tracks(odom, imu, gyro_bias="median")


@pytest.mark.parametrize("roll, pitch", [(0.0, 0.0), (0.0015, -0.007), (-0.02, 0.01)])
def test_tilt_from_acceleration_bias_inverts_the_tilt(roll, pitch):
    g = ekf.STANDARD_GRAVITY
    f = np.array([0.0, 0.0, g]) @ ekf.rotation_from_rpy(roll, pitch, 0.0)  # R_tiltᵀ (0, 0, g)
    assert ekf.tilt_from_acceleration_bias(f[0], f[1], g) == pytest.approx((roll, pitch), abs=1e-12)


def test_acceleration_bias_recovers_the_tilt_beside_the_motion():
    """A smooth start and stop on a circle of radius R; the IMU feels dv/dt, v²/R and tilted gravity."""
    Rc, vmax, T = 2.5, 0.5, 30.0
    tilt = (0.004, -0.006)

    def state(t):  # speed: smoothstep up over 0–3 s, down over T−3–T
        u = np.clip(t / 3.0, 0, 1)
        d = np.clip((T - t) / 3.0, 0, 1)
        v = vmax * (3 * u**2 - 2 * u**3) * (3 * d**2 - 2 * d**3)
        dv = vmax * (6 * u - 6 * u**2) / 3.0 * (3 * d**2 - 2 * d**3) - vmax * (3 * u**2 - 2 * u**3) * (6 * d - 6 * d**2) / 3.0
        return v, dv

    t_o = np.arange(0.0, T + 1e-9, 0.02)
    v, _ = state(t_o)
    s = np.r_[0.0, np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t_o))]
    yaw = s / Rc
    odom = _odom(t_o, Rc * np.sin(yaw), Rc * (1 - np.cos(yaw)), yaw, v, v / Rc)
    t_i = np.arange(0.0, T + 1e-9, 1 / 76)
    vi, dvi = state(t_i)
    a = np.stack([dvi, vi**2 / Rc, np.full_like(t_i, ekf.STANDARD_GRAVITY)], axis=-1)
    w = np.stack([0 * t_i, 0 * t_i, vi / Rc], axis=-1)
    imu = _imu(t_i, w, a, ekf.rotation_from_rpy(tilt[0], tilt[1], 0.0))
    r = ekf.acceleration_bias(imu, odom)
    assert r["imu_ax"] == pytest.approx(imu["ax"].mean())  # eq. (6.1) (IMU nominally aligned with base_link)
    assert r["motion_ay"] == pytest.approx(np.mean(vi**2 / Rc), rel=1e-3)  # the centripetal v ω
    assert abs(r["motion_ax"]) < 1e-3  # from rest to rest
    assert (r["roll"], r["pitch"]) == pytest.approx(tilt, abs=1e-4)


# ---------------------------------------------------------------------------------------------
# the GNSS reference
# ---------------------------------------------------------------------------------------------


def _ecef(lat, lon, h):
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    la, lo = np.radians(lat), np.radians(lon)
    N = a / np.sqrt(1 - e2 * np.sin(la) ** 2)
    return np.stack([(N + h) * np.cos(la) * np.cos(lo), (N + h) * np.cos(la) * np.sin(lo),
                     (N * (1 - e2) + h) * np.sin(la)], axis=-1)  # fmt: skip


def _enu_closed_form(lat, lon, h, lat0, lon0, h0):
    d = _ecef(lat, lon, h) - _ecef(lat0, lon0, h0)
    la, lo = math.radians(lat0), math.radians(lon0)
    R = np.array([
        [-math.sin(lo), math.cos(lo), 0.0],
        [-math.sin(la) * math.cos(lo), -math.sin(la) * math.sin(lo), math.cos(la)],
        [math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la)],
    ])  # fmt: skip
    return d @ R.T


def test_navsat_to_enu_matches_the_closed_form():
    rng = np.random.default_rng(0)
    n = 50
    lat = 42.3758 + rng.uniform(-0.002, 0.002, n)
    lon = -71.1474 + rng.uniform(-0.002, 0.002, n)
    h = 7.3 + rng.uniform(-30, 30, n)
    status = np.ones(n, dtype=int)
    status[7] = -1  # no fix: dropped
    fix = pd.DataFrame({"stamp_ns": T0 + np.arange(n) * 400_000_000, "latitude": lat, "longitude": lon,
                        "altitude": h, "status": status})  # fmt: skip
    enu = ekf.navsat_to_enu(fix)
    assert len(enu) == n - 1 and 7 * 400_000_000 + T0 not in set(enu["stamp_ns"])
    keep = status >= 0
    expect = _enu_closed_form(lat[keep], lon[keep], h[keep], lat[0], lon[0], h[0])
    assert enu[["east", "north", "up"]].to_numpy() == pytest.approx(expect, abs=1e-6)
    assert enu.iloc[0][["east", "north", "up"]].to_numpy(dtype=float) == pytest.approx(0.0, abs=1e-9)
    assert enu.attrs["origin"] == (lat[0], lon[0], h[0])
    bad = fix.assign(status=-1)
    with pytest.raises(ekf.JouError):
        ekf.navsat_to_enu(bad)


def _l_path(t):
    """An L-shaped drive: 60 s east at 1 m/s, a quarter turn in 10 s, 60 s north (exact)."""
    x = np.where(t < 60, t, 60 + np.where(t < 70, 0, t - 70))
    y = np.where(t < 60, 0, np.where(t < 70, 0, 0))
    # smooth quarter turn on a radius 20/pi (10 s at 1 m/s)
    r = 10 / (math.pi / 2)
    phi = np.clip((t - 60) / 10, 0, 1) * math.pi / 2
    x = np.where(t < 60, t, np.where(t < 70, 60 + r * np.sin(phi), 60 + r))
    y = np.where(t < 60, 0.0, np.where(t < 70, r * (1 - np.cos(phi)), r + (t - 70)))
    th = np.where(t < 60, 0.0, phi)
    return x, y, th


def test_gnss_windows_of_a_straight_line():
    t = np.arange(0.0, 100.0 + 1e-9, 0.4)
    enu = pd.DataFrame({"stamp_ns": T0 + np.round(t * 1e9).astype(np.int64), "east": t, "north": 0 * t, "up": 0 * t})
    w = ekf.gnss_windows(enu, window_s=20.0, min_chord_m=5.0)
    assert len(w) == 5
    assert w["chord"].to_numpy() == pytest.approx(20.0)
    assert w["course"].to_numpy() == pytest.approx(0.0)
    enu.loc[enu.index[:60], "east"] = 0.0  # standing for 24 s: windows without a direction are dropped
    assert len(ekf.gnss_windows(enu, 20.0, 5.0)) < 5


def test_compare_with_gnss_separates_distance_heading_and_shape():
    t = np.arange(0.0, 130.0 + 1e-9, 0.02)
    x, y, th = _l_path(t)
    a0 = math.radians(30.0)  # the robot's start heading in ENU (unknown to the sources)
    tf = np.arange(0.0, 130.0 + 1e-9, 0.4)
    xf, yf, _ = _l_path(tf)
    enu = pd.DataFrame({"stamp_ns": T0 + np.round(tf * 1e9).astype(np.int64),
                        "east": 5 + math.cos(a0) * xf - math.sin(a0) * yf,
                        "north": -3 + math.sin(a0) * xf + math.cos(a0) * yf, "up": 0 * tf})  # fmt: skip
    stamp = T0 + np.round(t * 1e9).astype(np.int64)

    def track(x, y, th):
        return pd.DataFrame({"stamp_ns": stamp, "t": t, "x": x, "y": y, "theta": th})

    drift = 0.002 * t  # rad: 15° after 130 s
    # a path with that heading drift: integrate the distance increments along the drifting heading
    ds = np.r_[0.0, np.hypot(np.diff(x), np.diff(y))]
    hd = th + drift
    tracks = {
        "exact": track(x, y, th),
        "long": track(1.05 * x, 1.05 * y, th),
        "drift": track(np.cumsum(ds * np.cos(hd)), np.cumsum(ds * np.sin(hd)), hd),
    }
    c = ekf.compare_with_gnss(tracks, enu, window_s=10.0, min_chord_m=2.0)
    s = c.summary
    assert s.loc["exact", "distance_ratio"] == pytest.approx(1.0, abs=1e-6)
    assert s.loc["exact", "heading_offset"] == pytest.approx(a0, abs=1e-6)
    assert s.loc["exact", "heading_rms"] < 1e-6 and s.loc["exact", "aligned_rms"] < 1e-6
    assert s.loc["long", "distance_ratio"] == pytest.approx(1.05, abs=1e-6)
    assert s.loc["long", "heading_rms"] < 1e-6  # a scale error is no heading error
    assert s.loc["drift", "distance_ratio"] == pytest.approx(1.0, abs=0.01)  # ... and a drift no distance error
    # a linear drift about its mean: RMS = half-range / √3 over a uniform sampling
    assert s.loc["drift", "heading_rms"] == pytest.approx(0.002 * 120 / 2 / math.sqrt(3), rel=0.15)
    assert s.loc["drift", "aligned_rms"] > 1.0
    a = c.aligned["exact"]
    assert a["east"].iloc[0] == pytest.approx(5.0, abs=1e-6) and a["north"].iloc[0] == pytest.approx(-3.0, abs=1e-6)
    assert {"course_exact", "deviation_drift"} <= set(c.windows.columns)


# ---------------------------------------------------------------------------------------------
# experiment 2 (thesis §6.3)
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def noise_free():
    sim = vl.simulate_stops(0, noise=False)
    tables = {JACKAL.topics.vive: sim["vive"], JACKAL.reference.topic: sim["leica"]}
    return sim, vive.vive_errors(tables, sim["reflectors_T"]), vive.vive_triplets(tables, sim["reflectors_T"])


def test_triplets_agree_with_the_errors(noise_free):
    _, err, tri = noise_free
    assert len(tri) == 3 * len(err)
    assert sorted(tri["reflector"].unique()) == [4, 5, 6]
    g = tri.groupby("stop")
    assert g[["x_hat", "y_hat", "z_hat"]].mean().to_numpy() == pytest.approx(err[["chat_x", "chat_y", "chat_z"]].to_numpy(), abs=1e-12)
    assert g[["x", "y", "z"]].mean().to_numpy() == pytest.approx(err[["c_x", "c_y", "c_z"]].to_numpy(), abs=1e-12)
    assert g["error"].max().to_numpy() == pytest.approx(err["max_reflector_error"].to_numpy(), abs=1e-12)


def test_triplet_frame_is_the_robot_side_view(noise_free):
    _, _, tri = noise_free
    r = REFLECTORS_R[3:6]  # the right triplet in the robot frame
    expect_along = r[:, 0] - r[:, 0].mean()
    expect_up = r[:, 2] - r[:, 2].mean()
    for _, g in tri.groupby("stop"):
        g = g.sort_values("reflector")
        # the simulated robot stands level: along = x_R, cross = 0, up = z_R (from the centroid)
        assert g["along"].to_numpy() == pytest.approx(expect_along, abs=1e-9)
        assert g["cross"].to_numpy() == pytest.approx(0.0, abs=1e-9)
        assert g["up"].to_numpy() == pytest.approx(expect_up, abs=1e-9)
    # the estimate's offset in that frame is the reflector error
    d = tri[["along_hat", "cross_hat", "up_hat"]].to_numpy() - tri[["along", "cross", "up"]].to_numpy()
    assert np.linalg.norm(d, axis=1) == pytest.approx(tri["error"].to_numpy(), abs=1e-12)


def test_transform_difference_closed_form():
    a = 0.3
    Ra = ekf.rotation_from_rpy(0.0, 0.0, 0.0)
    Rb = ekf.rotation_from_rpy(0.0, 0.0, a)
    Ta = np.eye(4)
    Ta[:3, :3] = Ra
    Tb = np.eye(4)
    Tb[:3, :3] = Rb
    Tb[:3, 3] = [0.1, -0.2, 0.2]
    ang, d = vive.transform_difference(Ta, Tb)
    assert ang == pytest.approx(a) and d == pytest.approx(0.3)
    # at a point p: ‖p − (Rb p + t)‖; the origin moves by ‖t‖, a point at radius 1 on the z axis too
    p = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    _, dp = vive.transform_difference(Ta, Tb, p)
    expect = max(np.linalg.norm(q - (Rb @ q + Tb[:3, 3])) for q in p)
    assert dp == pytest.approx(expect)


def test_error_trend_against_least_squares_and_t():
    rng = np.random.default_rng(3)
    d = np.r_[0.0, rng.uniform(0.3, 4.0, 23)]
    e = np.r_[0.0, 0.02 * d[1:] + 0.003 + rng.normal(0, 0.004, 23)]
    errors = pd.DataFrame({"stop": np.arange(24), "distance": d, "error": e})
    errors.attrs["calibration_stop"] = 0
    tr = vive.error_trend(errors)
    x, y = d[1:], e[1:]  # the calibration stop left out
    (b, a), cov = np.polyfit(x, y, 1, cov=True)  # numpy scales the covariance by the residuals / (n − 2)
    assert tr.n == 23
    assert (tr.slope, tr.intercept) == pytest.approx((b, a), rel=1e-10)
    assert tr.slope_stderr == pytest.approx(math.sqrt(cov[0, 0]), rel=1e-8)
    q = stats.t.ppf(0.975, 21)
    assert tr.slope_ci == pytest.approx((b - q * math.sqrt(cov[0, 0]), b + q * math.sqrt(cov[0, 0])), rel=1e-8)
    assert tr.intercept_ci[0] < a < tr.intercept_ci[1]
    # the band of the fitted mean at x̄ is ± q s / √n, and it is widest away from x̄
    lo, hi = tr.band([x.mean(), 0.0])
    assert (hi[0] - lo[0]) / 2 == pytest.approx(q * tr.residual_sd / math.sqrt(23), rel=1e-10)
    assert hi[1] - lo[1] > hi[0] - lo[0]
    assert tr.spearman == pytest.approx(stats.spearmanr(x, y).statistic)
    assert vive.error_trend(errors, exclude_calibration=False).n == 24
    with pytest.raises(ValueError):
        vive.error_trend(errors.iloc[:3])


# ---------------------------------------------------------------------------------------------
# the plot functions
# ---------------------------------------------------------------------------------------------


def test_moving_average():
    t = np.arange(0.0, 10.0, 0.1)
    assert plotting.moving_average(t, np.full_like(t, 2.5), 1.0) == pytest.approx(2.5)
    m = plotting.moving_average(t, t, 1.0)
    assert m[20:-20] == pytest.approx(t[20:-20], abs=0.06)  # a centred mean keeps a line (up to the odd/even window)
    assert plotting.moving_average(t, t, 0.0) == pytest.approx(t)


def _labels_have_units(ax):
    for lab in (ax.get_xlabel(), ax.get_ylabel()):
        assert "(" in lab and ")" in lab, lab


def test_sensor_plots_return_axes_and_figures(tmp_path):
    odom, imu, truth = _circle()
    tracks = ekf.sensor_tracks(odom, imu)
    with plotting.style():
        fig, ax = plt.subplots()
        assert plotting.plot_paths(tracks, truth, ax=ax) is ax
        _labels_have_units(ax)
        assert plotting.plot_paths(tracks, limits=(-1, 1, -1, 1)).get_xlim() == (-1, 1)
        f = plotting.plot_sensor_paths(tracks, truth, title="t")
        assert len(f.axes) == 3
        f = plotting.plot_sensor_timeseries(tracks, truth, title="t")
        assert len(f.axes) == 6
        for a in f.axes:
            assert a.get_ylabel().endswith(")")
        f2 = plotting.plot_sensor_timeseries(tracks)  # without a truth: errors against the EKF
        assert "EKF" in f2.axes[1].get_ylabel()
        pdf, png = plotting.save_figure(ax.figure, "01_test", tmp_path)
        assert pdf.stat().st_size > 0 and png.stat().st_size > 0
    plt.close("all")


def test_gnss_plots(tmp_path):
    t = np.arange(0.0, 130.0 + 1e-9, 0.02)
    x, y, th = _l_path(t)
    tf = np.arange(0.0, 130.0 + 1e-9, 0.4)
    xf, yf, _ = _l_path(tf)
    enu = pd.DataFrame({"stamp_ns": T0 + np.round(tf * 1e9).astype(np.int64), "east": xf, "north": yf, "up": 0 * tf})
    stamp = T0 + np.round(t * 1e9).astype(np.int64)
    tr = pd.DataFrame({"stamp_ns": stamp, "t": t, "x": x, "y": y, "theta": th})
    tracks = {"encoders": tr, "imu": tr, "ekf": tr}
    c = ekf.compare_with_gnss(tracks, enu, 10.0, 2.0)
    with plotting.style():
        ax = plotting.plot_gnss_paths(c, enu)
        _labels_have_units(ax)
        f = plotting.plot_gnss_headings(tracks, c, title="t")
        assert len(f.axes) == 2
    plt.close("all")


def test_vive_plots(noise_free):
    sim, err, tri = noise_free
    trend = vive.error_trend(err)
    with plotting.style():
        fig, ax = plt.subplots()
        assert plotting.plot_vive_error_field(err, ax=ax) is ax
        _labels_have_units(ax)
        ax = plotting.plot_error_vs_distance(err, trend)
        _labels_have_units(ax)
        truth = sim["truth"]
        layout = {int(s): (2 - int(r), int(c)) for s, c, r in zip(truth["stop"], truth["marker_col"], truth["marker_row"])}
        f = plotting.plot_vive_triplets(tri, layout, err, title="t")
        assert sum(a.get_visible() for a in f.axes) == 24
        f = plotting.plot_vive_triplets(tri)  # default layout: 8 per row
        assert sum(a.get_visible() for a in f.axes) == 24
    plt.close("all")


def test_keeps_distance_and_heading_verdicts():
    e = pd.DataFrame(
        {"length_ratio": [1.003, 2.1, 1.003, 1.5], "max_heading_error": [0.45, 0.004, 0.005, 0.5]},
        index=["encoders", "imu", "ekf", "other"],
    )
    v = ekf.keeps_distance_and_heading(e, 0.02, math.radians(2.0))
    assert v["keeps_distance"].tolist() == [True, False, True, False]
    assert v["keeps_heading"].tolist() == [False, True, True, False]
    assert v["agrees_with_thesis"].tolist() == [True, True, True, None]
    # a wrong verdict is flagged
    assert not ekf.keeps_distance_and_heading(e.assign(max_heading_error=0.0)).loc["encoders", "agrees_with_thesis"]
