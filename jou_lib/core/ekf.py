"""A planar EKF fusing encoder odometry with the IMU gyro, as robot_pose_ekf does on the Jackal,
and the IMU integrations of thesis §6.2.

The thesis (§5.1.1, §6.2) observes that the EKF-fused odometry ``/odometry/filtered`` takes its
driven *distance* from the encoder odometry and its *heading* from the IMU gyroscope. This
module reproduces that filter for bags that lack ``/odometry/filtered``:

* state ``[x, y, θ]`` in the odometry frame; covariance ``P`` (3 × 3);
* **prediction** per encoder-odometry interval from the driven distance increment ``Δd`` and the
  encoder heading increment ``Δθ_enc`` (midpoint integration, as diff_drive_controller does);
* **update** with the gyro as a *relative* heading measurement, the way robot_pose_ekf fuses its
  sensors: ``z = θ⁺_{k−1} + Δθ_gyro`` (the gyro's heading change over the interval added to the
  previous estimate), so the innovation is ``Δθ_gyro − Δθ_enc``. The correlation of ``z`` with the
  state is ignored, as robot_pose_ekf ignores it. With the default noise (encoder heading on a
  skid-steer robot far worse than the gyro) the gain on θ is ≈ 1 and the fused pose equals the
  closed form :func:`fuse_closed_form` — distance from the encoders, heading from the gyro —
  to well under a millimetre / a hundredth of a degree per 100 m.

The gyro's yaw rate is taken about base_link's z axis: the IMU's angular velocity is rotated by
the mounting rotation ``T_base_imu`` (3 × 3 or 4 × 4, the pose of imu_link in base_link) first.
Its bias can be estimated from the samples at which the encoders report standstill.

For the comparison of §6.2 (Figs. 6.4–6.13), :func:`sensor_tracks` puts the encoder odometry,
the integrated IMU (with and without its lateral velocity) and the EKF on one time axis, each from
the null pose; :func:`track_errors` measures them against a true path, :func:`acceleration_bias`
splits the means (6.1) into motion and tilt, and :func:`navsat_to_enu` / :func:`compare_with_gnss`
use a GPS track (sensor_msgs/NavSatFix, via pyproj) as a coarse reference on real bags.

Everything here is pure (numpy/pandas, no I/O). Tables follow docs/CONTRACTS.md: Odometry tables
have ``stamp_ns, x, y, z, qx, qy, qz, qw, vx, vy, vz, wx, wy, wz``; IMU tables
``stamp_ns, qx, qy, qz, qw, wx, wy, wz, ax, ay, az``. Times are taken from ``stamp_ns``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from .detlinalg import matmul
from ..errors import JouError
from .geometry import quaternion_from_yaw, wrap_angle, yaw_from_quaternion

__all__ = [
    "EkfNoise",
    "rotation_from_rpy",
    "T_BASE_IMU_HUSKY_TEST1",
    "imu_in_base",
    "unwrap_yaw",
    "imu_acceleration_means",
    "odometry_increments",
    "standstill_mask",
    "standstill_at",
    "estimate_gyro_bias",
    "GyroBias",
    "gyro_bias_uncertainty",
    "gyro_heading",
    "integrate_imu",
    "ekf_fuse",
    "fuse_closed_form",
    "fuse_odometry",
    "STANDARD_GRAVITY",
    "TRACK_COLUMNS",
    "SOURCES",
    "odometry_track",
    "imu_track",
    "sensor_tracks",
    "path_length",
    "track_errors",
    "THESIS_FINDINGS",
    "KEEP_TOLERANCE",
    "keeps_distance_and_heading",
    "keeps_distance",
    "tolerance_range",
    "tilt_from_acceleration_bias",
    "acceleration_bias",
    "navsat_to_enu",
    "gnss_windows",
    "GnssComparison",
    "compare_with_gnss",
]

ODOM_COLUMNS = ["x", "y", "z", "qx", "qy", "qz", "qw", "vx", "vy", "vz", "wx", "wy", "wz"]


# ---------------------------------------------------------------------------------------------
# frames and small helpers
# ---------------------------------------------------------------------------------------------


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """Rotation matrix of ROS roll/pitch/yaw (rad): ``R = Rz(yaw) · Ry(pitch) · Rx(roll)``.

    This is the convention of tf and of ``static_transform_publisher x y z yaw pitch roll``.
    """
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    Rx = np.array([[1.0, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
    return matmul(matmul(Rz, Ry), Rx)  # not BLAS: the simulators write what follows from it


#: Mounting rotation base_link → imu_link of the Husky bag ``husky_robot_localization_test1.bag``
#: (robot_localization's test launch file: roll +π/2, pitch 0, yaw −π/2; the lever arm
#: (0, −0.3, 0.52) m does not affect angular velocities and is ignored for accelerations).
T_BASE_IMU_HUSKY_TEST1 = rotation_from_rpy(math.pi / 2, 0.0, -math.pi / 2)


def _rotation(T_base_imu: ArrayLike | None) -> NDArray[np.float64] | None:
    if T_base_imu is None:
        return None
    T = np.asarray(T_base_imu, dtype=float)
    if T.shape == (4, 4):
        T = T[:3, :3]
    if T.shape != (3, 3):
        raise ValueError(f"T_base_imu must be a 3 x 3 rotation or a 4 x 4 transform, got shape {T.shape}")
    if not np.allclose(T @ T.T, np.eye(3), atol=1e-6) or np.linalg.det(T) < 0:
        raise ValueError("T_base_imu's rotation part is not a proper rotation matrix")
    return T


def _require(df: pd.DataFrame, columns: list[str], what: str) -> None:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        where = df.attrs.get("topic") or what
        if df.attrs.get("bag"):
            where = f"{df.attrs['bag']}: {where}"
        raise JouError(where, f"table lacks column(s) {', '.join(missing)}")


def _sorted_by_stamp(df: pd.DataFrame) -> pd.DataFrame:
    s = df["stamp_ns"].to_numpy()
    if len(s) > 1 and np.any(np.diff(s) < 0):
        df = df.iloc[np.argsort(s, kind="stable")]
    return df


def imu_in_base(imu_df: pd.DataFrame, T_base_imu: ArrayLike | None = None) -> pd.DataFrame:
    """The IMU's angular velocity and acceleration rotated into base_link.

    Returns a table ``stamp_ns, wx, wy, wz, ax, ay, az`` (sorted by stamp) with
    ``v_base = R_base_imu · v_imu``; orientation columns are not carried over.
    """
    _require(imu_df, ["stamp_ns", "wx", "wy", "wz", "ax", "ay", "az"], "IMU table")
    imu_df = _sorted_by_stamp(imu_df)
    w = imu_df[["wx", "wy", "wz"]].to_numpy(dtype=float)
    a = imu_df[["ax", "ay", "az"]].to_numpy(dtype=float)
    R = _rotation(T_base_imu)
    if R is not None:
        w = w @ R.T
        a = a @ R.T
    out = pd.DataFrame(
        {
            "stamp_ns": imu_df["stamp_ns"].to_numpy(dtype=np.int64),
            "wx": w[:, 0], "wy": w[:, 1], "wz": w[:, 2],
            "ax": a[:, 0], "ay": a[:, 1], "az": a[:, 2],
        }
    )
    return out


def unwrap_yaw(df: pd.DataFrame) -> NDArray[np.float64]:
    """Continuous yaw (rad) of a table with quaternion columns: ``np.unwrap`` of the tf yaw.

    Use this for every odometry heading that is compared or plotted, so that angles of different
    sources are never wrapped to ±π differently (the artefact the thesis notes in Fig. 6.6).
    """
    _require(df, ["qx", "qy", "qz", "qw"], "pose table")
    yaw = yaw_from_quaternion(df["qx"].to_numpy(), df["qy"].to_numpy(), df["qz"].to_numpy(), df["qw"].to_numpy())
    return np.unwrap(yaw)


def imu_acceleration_means(imu_df: pd.DataFrame, T_base_imu: ArrayLike | None = None) -> tuple[float, float]:
    """Mean x and y acceleration (m/s²) over all IMU samples in base_link, thesis eq. (6.1).

    The thesis reports ``ax = 0.0693``, ``ay = 0.0565 m/s²`` for its 1-loop run: a bias, most likely
    gravity leaking through a slight tilt of the IMU.
    """
    b = imu_in_base(imu_df, T_base_imu)
    if len(b) == 0:
        raise JouError(imu_df.attrs.get("topic") or "IMU table", "no IMU samples")
    return float(b["ax"].mean()), float(b["ay"].mean())


def _cumtrapz(y: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cumulative trapezoidal integral, starting at 0, along axis 0."""
    out = np.zeros_like(y, dtype=float)
    if len(t) > 1:
        dt = np.diff(t).reshape((-1,) + (1,) * (y.ndim - 1))
        out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * dt, axis=0)
    return out


# ---------------------------------------------------------------------------------------------
# encoder increments, standstill, gyro bias and heading
# ---------------------------------------------------------------------------------------------


def odometry_increments(
    odom_df: pd.DataFrame, source: str = "pose"
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Driven-distance and heading increments of an encoder odometry, per interval.

    Parameters
    ----------
    odom_df : nav_msgs/Odometry table
    source : ``'pose'`` or ``'twist'``
        ``'pose'``: ``Δθ`` from the unwrapped yaw, ``(Δd, Δl)`` the pose's displacement in the
        frame of the midpoint heading (``Δd`` signed: negative when driving backward; ``Δl`` ≈ 0
        for a differential drive, exactly 0 for midpoint-integrated odometry). ``'twist'``:
        trapezoidal integration of ``vx``, ``vy`` (if present) and ``wz``.

    Returns
    -------
    stamp_ns : int64 array, shape (n,)
    dd, dlat, dtheta : float arrays, shape (n − 1,)
    """
    _require(odom_df, ["stamp_ns"], "odometry table")
    odom_df = _sorted_by_stamp(odom_df)
    stamp = odom_df["stamp_ns"].to_numpy(dtype=np.int64)
    if source == "pose":
        _require(odom_df, ["x", "y", "qx", "qy", "qz", "qw"], "odometry table")
        yaw = unwrap_yaw(odom_df)
        dth = np.diff(yaw)
        mid = yaw[:-1] + 0.5 * dth
        dx = np.diff(odom_df["x"].to_numpy(dtype=float))
        dy = np.diff(odom_df["y"].to_numpy(dtype=float))
        dd = dx * np.cos(mid) + dy * np.sin(mid)
        dl = -dx * np.sin(mid) + dy * np.cos(mid)
    elif source == "twist":
        _require(odom_df, ["vx", "wz"], "odometry table")
        dt = np.diff(stamp) * 1e-9
        vx = odom_df["vx"].to_numpy(dtype=float)
        wz = odom_df["wz"].to_numpy(dtype=float)
        dd = 0.5 * (vx[1:] + vx[:-1]) * dt
        dth = 0.5 * (wz[1:] + wz[:-1]) * dt
        vy = odom_df["vy"].to_numpy(dtype=float) if "vy" in odom_df.columns else np.zeros(len(vx))
        dl = 0.5 * (vy[1:] + vy[:-1]) * dt
    else:
        raise ValueError(f"source must be 'pose' or 'twist', got {source!r}")
    return stamp, dd, dl, dth


def standstill_mask(odom_df: pd.DataFrame, v_eps: float = 1e-3, w_eps: float = 1e-3) -> NDArray[np.bool_]:
    """Per odometry *interval* (n − 1 values): True when the encoders report standstill.

    Both the pose increments (``|Δd|/Δt < v_eps`` m/s, ``|Δθ|/Δt < w_eps`` rad/s) and, if present,
    the twists at both ends (``|vx| < v_eps``, ``|wz| < w_eps``) must be still.
    """
    odom_df = _sorted_by_stamp(odom_df)
    stamp, dd, dl, dth = odometry_increments(odom_df, "pose")
    dt = np.diff(stamp) * 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        still = (np.hypot(dd, dl) < v_eps * dt) & (np.abs(dth) < w_eps * dt) & (dt > 0)
    if "vx" in odom_df.columns and "wz" in odom_df.columns:
        vs = (np.abs(odom_df["vx"].to_numpy(dtype=float)) < v_eps) & (np.abs(odom_df["wz"].to_numpy(dtype=float)) < w_eps)
        still &= vs[1:] & vs[:-1]
    return still


def estimate_gyro_bias(
    imu_df: pd.DataFrame,
    odom_df: pd.DataFrame,
    T_base_imu: ArrayLike | None = None,
    min_still_s: float = 1.0,
    v_eps: float = 1e-3,
    w_eps: float = 1e-3,
) -> tuple[float, float]:
    """Gyro z bias (rad/s, in base_link) as the mean yaw rate while the encoders report standstill.

    Returns ``(bias, still_seconds)``; ``bias`` is 0.0 when the encoders stand still for less than
    ``min_still_s`` seconds in total (then nothing can be estimated).
    """
    b = imu_in_base(imu_df, T_base_imu)
    odom_df = _sorted_by_stamp(odom_df)
    stamp = odom_df["stamp_ns"].to_numpy(dtype=np.int64)
    still = standstill_mask(odom_df, v_eps, w_eps)
    if len(still) == 0 or len(b) == 0:
        return 0.0, 0.0
    sel = standstill_at(b["stamp_ns"].to_numpy(dtype=np.int64), odom_df, v_eps, w_eps)
    still_s = float(np.sum(np.diff(stamp)[still]) * 1e-9)
    if still_s < min_still_s or sel.sum() == 0:
        return 0.0, still_s
    return float(b["wz"].to_numpy()[sel].mean()), still_s


class GyroBias(NamedTuple):
    """The gyro z bias estimated at standstill and its uncertainty (:func:`gyro_bias_uncertainty`)."""

    bias: float  # rad/s, the mean yaw rate at standstill (= estimate_gyro_bias)
    se: float  # rad/s, its standard error, the samples' autocorrelation accounted for
    se_white: float  # rad/s, s/√n: as if the samples were independent
    n: int  # IMU samples at standstill
    n_eff: float  # effective number of independent samples, n/τ
    tau: float  # integrated autocorrelation time (samples)
    rho1: float  # lag-1 autocorrelation of the samples
    segments: int  # separate standstills
    still_s: float  # s of encoder standstill


def gyro_bias_uncertainty(
    imu_df: pd.DataFrame,
    odom_df: pd.DataFrame,
    T_base_imu: ArrayLike | None = None,
    v_eps: float = 1e-3,
    w_eps: float = 1e-3,
) -> GyroBias:
    """The standstill gyro bias of :func:`estimate_gyro_bias` with its standard error.

    The samples are those :func:`standstill_at` selects (the IMU's yaw rate in base_link); each
    run of consecutive selected samples is one standstill. Their mean is the bias; its standard
    error is :func:`jou_lib.core.timeseries.mean_standard_error`, ``s √(τ/n)`` with the integrated
    autocorrelation time τ (Geyer's initial monotone sequence, pooled within the standstills): a
    prefiltered gyro's consecutive samples are correlated, and ``s/√n`` (``se_white``) would
    understate it. A bias error δb turns the integrated heading by δb·t after t seconds, so
    ``se · T`` is the standard deviation of the heading drift it leaves over a run of T s. The
    standard error covers the noise of the estimate only, not a bias that wanders over the run.

    Raises
    ------
    JouError
        Fewer than 3 IMU samples at standstill.
    """
    from .timeseries import autocorrelation, contiguous_segments, mean_standard_error

    b = imu_in_base(imu_df, T_base_imu)
    odom_df = _sorted_by_stamp(odom_df)
    sel = standstill_at(b["stamp_ns"].to_numpy(dtype=np.int64), odom_df, v_eps, w_eps)
    if sel.sum() < 3:
        raise JouError(imu_df.attrs.get("topic") or "IMU table", f"{int(sel.sum())} IMU samples at standstill: no gyro bias")
    stamp = odom_df["stamp_ns"].to_numpy(dtype=np.int64)
    still_s = float(np.sum(np.diff(stamp)[standstill_mask(odom_df, v_eps, w_eps)]) * 1e-9)
    w, seg = b["wz"].to_numpy(dtype=float)[sel], contiguous_segments(sel)
    r = mean_standard_error(w, seg)
    rho1 = float(autocorrelation(w, seg, max_lag=1)[1]) if r.n > r.segments else float("nan")
    return GyroBias(r.mean, r.se, r.se_white, r.n, r.n_eff, r.tau, rho1, r.segments, still_s)


def standstill_at(
    stamps_ns: ArrayLike, odom_df: pd.DataFrame, v_eps: float = 1e-3, w_eps: float = 1e-3
) -> NDArray[np.bool_]:
    """True for each stamp that falls inside an odometry interval of standstill (:func:`standstill_mask`).

    Stamps before the first or after the last odometry message are False. Use it to select the
    IMU samples recorded while the robot stands still (gyro bias, gravity at rest).
    """
    odom_df = _sorted_by_stamp(odom_df)
    stamp = odom_df["stamp_ns"].to_numpy(dtype=np.int64)
    still = standstill_mask(odom_df, v_eps, w_eps)
    ti = np.asarray(stamps_ns, dtype=np.int64)
    k = np.searchsorted(stamp, ti, side="right") - 1  # interval index of each stamp
    inside = (k >= 0) & (k < len(still))
    sel = np.zeros(len(ti), dtype=bool)
    sel[inside] = still[k[inside]]
    return sel


def gyro_heading(imu_base: pd.DataFrame, gyro_bias: float = 0.0) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Integrated gyro heading (rad, unwrapped, 0 at the first sample) of a base-frame IMU table."""
    t_ns = imu_base["stamp_ns"].to_numpy(dtype=np.int64)
    t = (t_ns - (t_ns[0] if len(t_ns) else 0)) * 1e-9
    return t_ns, _cumtrapz(imu_base["wz"].to_numpy(dtype=float) - gyro_bias, t)


# ---------------------------------------------------------------------------------------------
# IMU integration (thesis §6.2, Figs. 6.4–6.13)
# ---------------------------------------------------------------------------------------------


def integrate_imu(
    imu_df: pd.DataFrame,
    T_base_imu: ArrayLike | None = None,
    remove_lateral_velocity: bool = False,
    gyro_bias: float = 0.0,
    accel_bias: tuple[float, float] | None = None,
    initial_yaw: float = 0.0,
) -> pd.DataFrame:
    """Single- and double-integrated IMU data in the start frame, heading from the gyro.

    ``θ = θ0 + ∫(ω_z − b_ω) dt`` (unwrapped); the body accelerations ``(a_x, a_y)`` (base_link,
    optionally minus ``accel_bias``) are rotated by θ into the start frame and integrated twice
    (trapezoids) to the start-frame velocity ``(vx, vy)`` and position ``(x, y)``. No gravity is
    removed: a tilt makes ``(a_x, a_y)`` biased and the position run away, as in the thesis.

    With ``remove_lateral_velocity`` the body's lateral velocity is eliminated at every step (the
    non-holonomic constraint that the encoder and the fused odometry assume, thesis Fig. 6.9):
    the forward speed is ``∫ a_x dt`` and the velocity points along θ.

    Returns
    -------
    DataFrame with ``stamp_ns, t`` (s from the first sample) ``, theta`` (unwrapped)
    ``, theta_wrapped, wz, ax, ay, vx, vy`` (start frame) ``, v_fwd, v_lat`` (body) ``, x, y``.
    """
    b = imu_in_base(imu_df, T_base_imu)
    t_ns = b["stamp_ns"].to_numpy(dtype=np.int64)
    t = (t_ns - (t_ns[0] if len(t_ns) else 0)) * 1e-9
    wz = b["wz"].to_numpy() - gyro_bias
    theta = initial_yaw + _cumtrapz(wz, t)
    ax = b["ax"].to_numpy().copy()
    ay = b["ay"].to_numpy().copy()
    if accel_bias is not None:
        ax -= accel_bias[0]
        ay -= accel_bias[1]
    c, s = np.cos(theta), np.sin(theta)
    if remove_lateral_velocity:
        v_fwd = _cumtrapz(ax, t)
        v_lat = np.zeros_like(v_fwd)
        vX, vY = v_fwd * c, v_fwd * s
    else:
        aX = c * ax - s * ay
        aY = s * ax + c * ay
        vX = _cumtrapz(aX, t)
        vY = _cumtrapz(aY, t)
        v_fwd = c * vX + s * vY
        v_lat = -s * vX + c * vY
    x = _cumtrapz(vX, t)
    y = _cumtrapz(vY, t)
    return pd.DataFrame(
        {
            "stamp_ns": t_ns, "t": t, "theta": theta, "theta_wrapped": wrap_angle(theta), "wz": wz,
            "ax": ax, "ay": ay, "vx": vX, "vy": vY, "v_fwd": v_fwd, "v_lat": v_lat, "x": x, "y": y,
        }
    )


# ---------------------------------------------------------------------------------------------
# the filter
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EkfNoise:
    """Noise of the planar EKF (standard deviations; per step unless stated).

    Attributes
    ----------
    dist_frac : σ of the encoder distance increment as a fraction of ``|Δd|``.
    dist_floor_per_s : σ² rate (m²/s) of the encoder distance added at every step (standstill too).
    yaw_enc_frac : σ of the encoder heading increment as a fraction of ``|Δθ_enc|`` (skid-steer).
    yaw_enc_per_m : σ of the encoder heading increment per metre driven (rad/m).
    yaw_enc_floor_per_s : σ² rate (rad²/s) of the encoder heading added at every step.
    gyro_per_s : σ² rate (rad²/s) of the gyro's heading increment (angle random walk).
    """

    dist_frac: float = 0.01
    dist_floor_per_s: float = 1e-8
    yaw_enc_frac: float = 0.2
    yaw_enc_per_m: float = 0.05
    yaw_enc_floor_per_s: float = 5e-3
    gyro_per_s: float = 1e-6


def ekf_fuse(
    dd: ArrayLike,
    dtheta_enc: ArrayLike,
    dtheta_gyro: ArrayLike,
    dt: ArrayLike,
    has_gyro: ArrayLike | None = None,
    initial_pose: ArrayLike = (0.0, 0.0, 0.0),
    P0: ArrayLike | None = None,
    noise: EkfNoise | None = None,
    dlat: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Run the planar EKF over ``n`` intervals; returns the ``n + 1`` poses and covariances.

    Prediction per interval (midpoint rule): ``θm = θ + Δθ_enc/2``,
    ``x += Δd cos θm − Δl sin θm``, ``y += Δd sin θm + Δl cos θm``, ``θ += Δθ_enc`` (``Δl``, the
    encoder odometry's lateral increment, is 0 for a differential drive up to its integration
    scheme; carrying it makes the filter reproduce the encoder odometry exactly when no gyro
    update is made); ``P ← F P Fᵀ + G Q Gᵀ`` with the input noise ``Q = diag(σ²_d, σ²_θenc)`` of
    :class:`EkfNoise`. Update (where ``has_gyro``): relative heading measurement with innovation
    ``Δθ_gyro − Δθ_enc`` and variance ``gyro_per_s · Δt``.

    A tight scalar loop: 200 000 steps take ≈ 0.7 s.

    Returns
    -------
    pose : (n + 1, 3) ``[x, y, θ]`` with θ continuous (not wrapped)
    P : (n + 1, 3, 3)
    """
    nz = noise or EkfNoise()
    dd = np.asarray(dd, dtype=float)
    de = np.asarray(dtheta_enc, dtype=float)
    dg = np.asarray(dtheta_gyro, dtype=float)
    dt = np.asarray(dt, dtype=float)
    n = len(dd)
    dl = np.zeros(n) if dlat is None else np.asarray(dlat, dtype=float)
    if not (len(de) == len(dg) == len(dt) == len(dl) == n):
        raise ValueError("dd, dtheta_enc, dtheta_gyro, dt (and dlat) must have equal lengths")
    hg = np.ones(n, dtype=bool) if has_gyro is None else np.asarray(has_gyro, dtype=bool)
    # per-step variances, vectorised; no update <=> infinite measurement variance, zero innovation
    dtp = np.maximum(dt, 0.0)
    vd = (nz.dist_frac * dd) ** 2 + nz.dist_floor_per_s * dtp
    ve = (nz.yaw_enc_frac * de) ** 2 + (nz.yaw_enc_per_m * dd) ** 2 + nz.yaw_enc_floor_per_s * dtp
    vg = np.where(hg, nz.gyro_per_s * dtp + 1e-18, 1e300)
    dg = np.where(hg, dg, de)
    x, y, th = (float(v) for v in np.asarray(initial_pose, dtype=float))
    P = np.zeros((3, 3)) if P0 is None else np.asarray(P0, dtype=float)
    pxx, pxy, pxt, pyy, pyt, ptt = (float(P[i, j]) for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)))
    rows = [(x, y, th, pxx, pxy, pxt, pyy, pyt, ptt)]
    app = rows.append
    cos, sin = math.cos, math.sin
    for d, lat, e, g, qd, qe, r in zip(
        dd.tolist(), dl.tolist(), de.tolist(), dg.tolist(), vd.tolist(), ve.tolist(), vg.tolist()
    ):
        m = th + 0.5 * e
        c = cos(m)
        s = sin(m)
        a = -d * s - lat * c  # dx/dθ, F = [[1, 0, a], [0, 1, b], [0, 0, 1]]
        b = d * c - lat * s  # dy/dθ
        x += b
        y -= a
        # P <- F P F^T + G Q G^T, G = [[c, a/2], [s, b/2], [0, 1]] (old pxt, pyt, ptt on the right)
        pxx += a * (2.0 * pxt + a * ptt) + c * c * qd + 0.25 * a * a * qe
        pxy += a * pyt + b * pxt + a * b * ptt + c * s * qd + 0.25 * a * b * qe
        pyy += b * (2.0 * pyt + b * ptt) + s * s * qd + 0.25 * b * b * qe
        pxt += a * ptt + 0.5 * a * qe
        pyt += b * ptt + 0.5 * b * qe
        ptt += qe
        # update with H = [0, 0, 1]: K = P[:, 2] / S, innovation nu = dθ_gyro − dθ_enc
        S = ptt + r
        kx = pxt / S
        ky = pyt / S
        kt = ptt / S
        nu = g - e
        x += kx * nu
        y += ky * nu
        th += e + kt * nu
        pxx -= kx * pxt
        pxy -= kx * pyt
        pyy -= ky * pyt
        pxt -= kt * pxt
        pyt -= kt * pyt
        ptt -= kt * ptt
        app((x, y, th, pxx, pxy, pxt, pyy, pyt, ptt))
    out = np.array(rows, dtype=float)
    pose = out[:, :3].copy()
    C = np.empty((n + 1, 3, 3))
    C[:, 0, 0], C[:, 0, 1], C[:, 0, 2] = out[:, 3], out[:, 4], out[:, 5]
    C[:, 1, 0], C[:, 1, 1], C[:, 1, 2] = out[:, 4], out[:, 6], out[:, 7]
    C[:, 2, 0], C[:, 2, 1], C[:, 2, 2] = out[:, 5], out[:, 7], out[:, 8]
    return pose, C


def fuse_closed_form(
    dd: ArrayLike, heading: ArrayLike, initial_xy: ArrayLike = (0.0, 0.0), dlat: ArrayLike | None = None
) -> NDArray[np.float64]:
    """The fused pose in closed form: distance increments from the encoders, heading from the gyro.

    ``x_k = x_0 + Σ (Δd_j cos θm_j − Δl_j sin θm_j)``, ``y_k = y_0 + Σ (Δd_j sin θm_j + Δl_j cos θm_j)``,
    ``θm_j = (θ_{j−1} + θ_j)/2``.

    Parameters
    ----------
    dd : (n,) distance increments
    heading : (n + 1,) heading at the n + 1 samples (continuous)
    dlat : (n,) lateral increments (default 0)

    Returns
    -------
    pose : (n + 1, 3)
    """
    dd = np.asarray(dd, dtype=float)
    th = np.asarray(heading, dtype=float)
    if len(th) != len(dd) + 1:
        raise ValueError("heading must have one more sample than dd")
    dl = np.zeros_like(dd) if dlat is None else np.asarray(dlat, dtype=float)
    mid = 0.5 * (th[1:] + th[:-1])
    c, s = np.cos(mid), np.sin(mid)
    x = initial_xy[0] + np.concatenate([[0.0], np.cumsum(dd * c - dl * s)])
    y = initial_xy[1] + np.concatenate([[0.0], np.cumsum(dd * s + dl * c)])
    return np.stack([x, y, th], axis=-1)


def fuse_odometry(
    odom_df: pd.DataFrame,
    imu_df: pd.DataFrame | None,
    T_base_imu: ArrayLike | None = None,
    *,
    gyro_bias: float | str | None = "standstill",
    method: str = "ekf",
    distance_source: str = "pose",
    initial_pose: str | ArrayLike = "odom",
    noise: EkfNoise | None = None,
    max_imu_gap_s: float = 0.5,
    with_covariance: bool = False,
) -> pd.DataFrame:
    """EKF-fused odometry (``/odometry/filtered``-like) from encoder odometry and the IMU gyro.

    Parameters
    ----------
    odom_df : nav_msgs/Odometry table of the raw encoder odometry.
    imu_df : sensor_msgs/Imu table, or None (then no gyro update is made and the result equals
        the encoder odometry to floating-point noise: the thesis's "IMU not initialised" case).
    T_base_imu : mounting rotation of the IMU (pose of imu_link in base_link), 3 × 3 or 4 × 4;
        None for an IMU aligned with base_link.
    gyro_bias : float (rad/s, subtracted), ``'standstill'`` (mean yaw rate while the encoders stand
        still, 0 if they never stand still ≥ 1 s; see :func:`estimate_gyro_bias`) or None (= 0).
    method : ``'ekf'`` (:func:`ekf_fuse`) or ``'closed_form'`` (:func:`fuse_closed_form`).
    distance_source : ``'pose'`` or ``'twist'`` (see :func:`odometry_increments`).
    initial_pose : ``'odom'`` (start at the encoder odometry's first pose), ``'zero'`` (the null
        pose, as after ``/set_pose``) or ``(x, y, θ)``.
    noise : :class:`EkfNoise`.
    max_imu_gap_s : odometry intervals not covered by IMU samples closer than this get no update.
    with_covariance : add columns ``cov_xx, cov_xy, cov_xtheta, cov_yy, cov_ytheta, cov_thetatheta``.

    Returns
    -------
    DataFrame in the Odometry schema (``stamp_ns, time_ns, x … wz``) at the odometry's stamps;
    ``vx`` from the encoder distance, ``wz`` the fused heading rate. ``attrs``: ``topic``
    ``/odometry/filtered``, ``msgtype``, ``frame_id``, ``child_frame_id``, ``gyro_bias`` (rad/s,
    the one subtracted), ``gyro_bias_still_s`` (s of standstill it was estimated from),
    ``method``, ``imu_used``. The heading is continuous inside the filter; the quaternions carry
    it wrapped — use :func:`unwrap_yaw` to compare headings.
    """
    if method not in ("ekf", "closed_form"):
        raise ValueError(f"method must be 'ekf' or 'closed_form', got {method!r}")
    odom_df = _sorted_by_stamp(odom_df)
    if len(odom_df) < 2:
        raise JouError(odom_df.attrs.get("topic") or "odometry table", "fewer than 2 odometry messages")
    stamp, dd, dl, de = odometry_increments(odom_df, distance_source)
    t_rel = (stamp - stamp[0]) * 1e-9
    dt = np.diff(t_rel)

    if isinstance(initial_pose, str):
        if initial_pose == "odom":
            yaw0 = float(unwrap_yaw(odom_df.iloc[:1])[0]) if {"qx", "qy", "qz", "qw"} <= set(odom_df.columns) else 0.0
            x0 = float(odom_df["x"].iloc[0]) if "x" in odom_df.columns else 0.0
            y0 = float(odom_df["y"].iloc[0]) if "y" in odom_df.columns else 0.0
            pose0 = (x0, y0, yaw0)
        elif initial_pose == "zero":
            pose0 = (0.0, 0.0, 0.0)
        else:
            raise ValueError(f"initial_pose must be 'odom', 'zero' or (x, y, theta), got {initial_pose!r}")
    else:
        pose0 = tuple(float(v) for v in np.asarray(initial_pose, dtype=float))

    bias, still_s = 0.0, 0.0
    if imu_df is not None and len(imu_df) >= 2:
        if isinstance(gyro_bias, str):
            if gyro_bias != "standstill":
                raise ValueError(f"gyro_bias must be a float, 'standstill' or None, got {gyro_bias!r}")
            bias, still_s = estimate_gyro_bias(imu_df, odom_df, T_base_imu)
        elif gyro_bias is not None:
            bias = float(gyro_bias)
        base = imu_in_base(imu_df, T_base_imu)
        ti_ns, G = gyro_heading(base, bias)
        ti = (ti_ns - stamp[0]) * 1e-9
        Go = np.interp(t_rel, ti, G)
        dg = np.diff(Go)
        # an odometry stamp is covered when the IMU samples bracketing it are at most
        # max_imu_gap_s apart; an interval is covered when both its ends are
        inside = (t_rel >= ti[0]) & (t_rel <= ti[-1])
        j = np.clip(np.searchsorted(ti, t_rel, side="right"), 1, len(ti) - 1)
        ok = inside & ((ti[j] - ti[j - 1]) <= max_imu_gap_s)
        has = ok[1:] & ok[:-1]
        dg = np.where(has, dg, de)
    else:
        dg = de.copy()
        has = np.zeros(len(dd), dtype=bool)

    if method == "ekf":
        pose, P = ekf_fuse(dd, de, dg, dt, has, initial_pose=pose0, noise=noise, dlat=dl)
    else:
        heading = pose0[2] + np.concatenate([[0.0], np.cumsum(np.where(has, dg, de))])
        pose = fuse_closed_form(dd, heading, pose0[:2], dlat=dl)
        P = None

    q = quaternion_from_yaw(pose[:, 2])
    n = len(pose)
    with np.errstate(divide="ignore", invalid="ignore"):
        vx = np.zeros(n)
        wz = np.zeros(n)
        pos = dt > 0
        vel = np.where(pos, dd / np.where(pos, dt, 1.0), 0.0)
        rate = np.where(pos, np.diff(pose[:, 2]) / np.where(pos, dt, 1.0), 0.0)
    # velocities at the samples: average of the adjacent intervals (first/last: the one interval)
    vx[1:] += vel
    vx[:-1] += vel
    wz[1:] += rate
    wz[:-1] += rate
    if n > 2:
        vx[1:-1] *= 0.5
        wz[1:-1] *= 0.5
    z = odom_df["z"].to_numpy(dtype=float) if "z" in odom_df.columns else np.zeros(n)
    time_ns = odom_df["time_ns"].to_numpy(dtype=np.int64) if "time_ns" in odom_df.columns else stamp.copy()
    out = pd.DataFrame(
        {
            "stamp_ns": stamp, "time_ns": time_ns,
            "x": pose[:, 0], "y": pose[:, 1], "z": z,
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
            "vx": vx, "vy": np.zeros(n), "vz": np.zeros(n),
            "wx": np.zeros(n), "wy": np.zeros(n), "wz": wz,
        }
    )
    if with_covariance and P is not None:
        out["cov_xx"], out["cov_xy"], out["cov_xtheta"] = P[:, 0, 0], P[:, 0, 1], P[:, 0, 2]
        out["cov_yy"], out["cov_ytheta"], out["cov_thetatheta"] = P[:, 1, 1], P[:, 1, 2], P[:, 2, 2]
    out.attrs.update(
        {
            "topic": "/odometry/filtered",
            "msgtype": "nav_msgs/msg/Odometry",
            "frame_id": odom_df.attrs.get("frame_id") or "odom",
            "child_frame_id": odom_df.attrs.get("child_frame_id") or "base_link",
            "gyro_bias": bias,
            "gyro_bias_still_s": still_s,
            "method": method,
            "imu_used": bool(np.any(has)),
        }
    )
    return out


# ---------------------------------------------------------------------------------------------
# the sources of thesis §6.2 side by side (Figs. 6.4–6.13), and their errors against a reference
# ---------------------------------------------------------------------------------------------

#: Standard gravity (m/s²).
STANDARD_GRAVITY = 9.80665

#: Columns of a track (:func:`odometry_track`, :func:`imu_track`): time, planar pose in the frame of
#: the source's first pose, body-frame velocities and accelerations.
TRACK_COLUMNS = ["stamp_ns", "t", "x", "y", "theta", "v_fwd", "v_lat", "w", "a_fwd", "a_lat"]

#: The sources of :func:`sensor_tracks`, in the thesis's order (§6.2).
SOURCES = ("encoders", "imu", "imu_no_lateral", "ekf")


def odometry_track(odom_df: pd.DataFrame, t0_ns: int | None = None, relative: bool = True) -> pd.DataFrame:
    """An Odometry table as a track (:data:`TRACK_COLUMNS`).

    ``(x, y, θ)`` is the pose in the frame of the first pose when ``relative`` (every source
    reset to the null pose at the start, as ``/set_pose`` does), θ unwrapped; ``v_fwd, v_lat, w``
    the twist (``vx``, ``vy``, ``wz``); ``a_fwd = d v_fwd/dt`` (``numpy.gradient``) and
    ``a_lat = v_fwd · w``, the accelerations a robot that does not slip feels — what an ideal
    IMU would measure. ``t`` in s from ``t0_ns`` (default: the first stamp). Rows with a repeated
    stamp are dropped (the first is kept).
    """
    _require(odom_df, ["stamp_ns", "x", "y", "qx", "qy", "qz", "qw", "vx", "wz"], "odometry table")
    df = _sorted_by_stamp(odom_df)
    stamp = df["stamp_ns"].to_numpy(dtype=np.int64)
    keep = np.concatenate([[True], np.diff(stamp) > 0])
    df, stamp = df[keep], stamp[keep]
    t0 = int(stamp[0]) if t0_ns is None else int(t0_ns)
    t = (stamp - t0) * 1e-9
    x, y, th = df["x"].to_numpy(dtype=float), df["y"].to_numpy(dtype=float), unwrap_yaw(df)
    if relative:
        c, s = math.cos(th[0]), math.sin(th[0])
        dx, dy = x - x[0], y - y[0]
        x, y, th = c * dx + s * dy, -s * dx + c * dy, th - th[0]
    v = df["vx"].to_numpy(dtype=float)
    w = df["wz"].to_numpy(dtype=float)
    vl = df["vy"].to_numpy(dtype=float) if "vy" in df.columns else np.zeros(len(df))
    a_fwd = np.gradient(v, t) if len(t) > 1 else np.zeros(len(t))
    return pd.DataFrame(
        {"stamp_ns": stamp, "t": t, "x": x, "y": y, "theta": th, "v_fwd": v, "v_lat": vl, "w": w,
         "a_fwd": a_fwd, "a_lat": v * w}
    )  # fmt: skip


def imu_track(
    imu_df: pd.DataFrame,
    T_base_imu: ArrayLike | None = None,
    *,
    gyro_bias: float = 0.0,
    remove_lateral_velocity: bool = False,
    t0_ns: int | None = None,
) -> pd.DataFrame:
    """The integrated IMU (:func:`integrate_imu`) as a track (:data:`TRACK_COLUMNS`).

    Heading from the gyro (minus ``gyro_bias``), position from the doubly integrated accelerations
    (or, with ``remove_lateral_velocity``, from the forward speed only, thesis Figs. 6.9, 6.13);
    ``w`` the yaw rate, ``a_fwd, a_lat`` the measured body accelerations (base_link).
    """
    r = integrate_imu(imu_df, T_base_imu, remove_lateral_velocity=remove_lateral_velocity, gyro_bias=gyro_bias)
    stamp = r["stamp_ns"].to_numpy(dtype=np.int64)
    t0 = (int(stamp[0]) if len(stamp) else 0) if t0_ns is None else int(t0_ns)
    return pd.DataFrame(
        {"stamp_ns": stamp, "t": (stamp - t0) * 1e-9, "x": r["x"], "y": r["y"], "theta": r["theta"],
         "v_fwd": r["v_fwd"], "v_lat": r["v_lat"], "w": r["wz"], "a_fwd": r["ax"], "a_lat": r["ay"]}
    )  # fmt: skip


def sensor_tracks(
    odom_df: pd.DataFrame,
    imu_df: pd.DataFrame,
    filtered_df: pd.DataFrame | None = None,
    T_base_imu: ArrayLike | None = None,
    *,
    gyro_bias: float | str = "standstill",
) -> dict[str, pd.DataFrame]:
    """The four sources of thesis §6.2 as tracks on one time axis, each starting at the null pose.

    ``encoders``: the raw encoder odometry; ``imu``: gyro heading and doubly integrated
    accelerations; ``imu_no_lateral``: the same with the lateral velocity removed (Figs. 6.9,
    6.13); ``ekf``: ``filtered_df`` (a recorded ``/odometry/filtered``) or, when None,
    :func:`fuse_odometry` of the encoders and the gyro. ``gyro_bias``: rad/s, or ``'standstill'``
    (:func:`estimate_gyro_bias`); it is subtracted from the gyro of both IMU tracks and of the
    EKF computed here. ``t`` is in s from the first encoder stamp. Each table's ``attrs`` holds
    ``gyro_bias`` and ``origin`` (what it was computed from).
    """
    odom_df = _sorted_by_stamp(odom_df)
    t0 = int(odom_df["stamp_ns"].iloc[0])
    if isinstance(gyro_bias, str):
        if gyro_bias != "standstill":
            raise ValueError(f"gyro_bias must be a float or 'standstill', got {gyro_bias!r}")
        bias = estimate_gyro_bias(imu_df, odom_df, T_base_imu)[0]
    else:
        bias = float(gyro_bias)
    if filtered_df is None:
        filtered_df = fuse_odometry(odom_df, imu_df, T_base_imu, gyro_bias=bias, initial_pose="zero")
        ekf_origin = "jou_lib.core.ekf.fuse_odometry"
    else:
        ekf_origin = filtered_df.attrs.get("topic") or "filtered odometry"
    tracks = {
        "encoders": odometry_track(odom_df, t0),
        "imu": imu_track(imu_df, T_base_imu, gyro_bias=bias, t0_ns=t0),
        "imu_no_lateral": imu_track(imu_df, T_base_imu, gyro_bias=bias, remove_lateral_velocity=True, t0_ns=t0),
        "ekf": odometry_track(filtered_df, t0),
    }
    origins = {"encoders": odom_df.attrs.get("topic") or "encoder odometry", "imu": "jou_lib.core.ekf.integrate_imu",
               "imu_no_lateral": "jou_lib.core.ekf.integrate_imu(remove_lateral_velocity=True)", "ekf": ekf_origin}  # fmt: skip
    for name, tr in tracks.items():
        tr.attrs.update({"gyro_bias": bias, "origin": origins[name]})
    return tracks


def path_length(track: pd.DataFrame) -> float:
    """Length (m) of a track's polyline ``(x, y)``."""
    return float(np.sum(np.hypot(np.diff(track["x"].to_numpy()), np.diff(track["y"].to_numpy()))))


def track_errors(tracks: dict[str, pd.DataFrame], truth: pd.DataFrame) -> pd.DataFrame:
    """Each track against a true path; one row per source.

    ``truth`` has ``stamp_ns, x, y, theta`` (θ continuous) in the frame of the start pose; it is
    interpolated linearly at each track's stamps (held at its ends).

    Returns
    -------
    DataFrame indexed by source: ``path_length`` (m), ``length_ratio`` (over the true path's
    length), ``end_position_error`` (m, at the track's last sample), ``end_heading_error`` (rad,
    signed, source − truth), ``max_heading_error`` (rad, largest ``|θ − θ_true|``),
    ``rms_position_error`` (m, over the samples).
    """
    _require(truth, ["stamp_ns", "x", "y", "theta"], "true path")
    ts = truth["stamp_ns"].to_numpy(dtype=np.int64)
    L_true = path_length(truth)
    rows = {}
    for name, tr in tracks.items():
        s = tr["stamp_ns"].to_numpy(dtype=np.int64)
        # interpolate in float64 seconds relative to the truth's start: exact enough for ns stamps
        tq, tt = (s - ts[0]) * 1e-9, (ts - ts[0]) * 1e-9
        xt, yt, tht = (np.interp(tq, tt, truth[c].to_numpy(dtype=float)) for c in ("x", "y", "theta"))
        dp = np.hypot(tr["x"].to_numpy() - xt, tr["y"].to_numpy() - yt)
        dth = tr["theta"].to_numpy() - tht
        L = path_length(tr)
        rows[name] = {
            "path_length": L, "length_ratio": L / L_true if L_true > 0 else float("nan"),
            "end_position_error": float(dp[-1]), "end_heading_error": float(dth[-1]),
            "max_heading_error": float(np.max(np.abs(dth))), "rms_position_error": float(np.sqrt(np.mean(dp**2))),
        }  # fmt: skip
    out = pd.DataFrame.from_dict(rows, orient="index")
    out.index.name = "source"
    return out


#: What the thesis concludes in §6.2 and §8: (keeps distance, keeps heading) per source.
THESIS_FINDINGS = {"encoders": (True, False), "imu": (False, True), "ekf": (True, True)}


#: The tolerance of "keeps distance" and "keeps heading" (§6.2), one number for both and for every
#: bag, simulated or real: a source keeps distance when its path length is within 5 % of the
#: reference's, and keeps heading when its heading stays within 0.05 rad (2.9°) of the reference's
#: — the heading error that moves the path sideways by 5 % of the distance driven, as a 5 %
#: distance error moves it along. Why 5 %: a wheel odometry that nobody calibrated on the robot
#: has a scale error of this order (the effective tyre radius changes by per cents with pressure,
#: load and wear, and a skid-steer robot slips when it turns; on systematic odometry errors see
#: J. Borenstein & L. Feng 1996, *IEEE Trans. Robotics and Automation* 12(6), 869–880), and it
#: should still count as keeping distance, while the thesis contrasts such sources with ones off
#: by a factor. The rule is not fitted to the bags: :func:`tolerance_range` reports, for each set of
#: verdicts, the tolerances over which it holds, so a reader sees where a verdict would flip.
KEEP_TOLERANCE = 0.05


def keeps_distance(distance_ratio: float, tol: float = KEEP_TOLERANCE) -> bool:
    """The rule for distance: a length ``distance_ratio`` times the reference's is kept when
    ``|distance_ratio − 1| ≤ tol`` (:data:`KEEP_TOLERANCE`)."""
    return bool(abs(float(distance_ratio) - 1.0) <= tol)


def tolerance_range(abs_errors, tol: float = KEEP_TOLERANCE) -> tuple[float, float]:
    """The tolerances that give the same verdicts as ``tol`` on these errors.

    A source with ``|error| ≤ tol`` keeps the quantity; the verdicts stay the same for every
    tolerance in ``[lo, hi)``: lo the largest error that is kept (0 if none), hi the smallest that
    is not (inf if none). ``abs_errors``: a mapping or array of ``|length_ratio − 1|`` or of
    ``max_heading_error`` (rad).
    """
    e = np.abs(np.asarray(list(abs_errors.values()) if isinstance(abs_errors, Mapping) else abs_errors, dtype=float))
    kept, lost = e[e <= tol], e[e > tol]
    return (float(kept.max()) if len(kept) else 0.0, float(lost.min()) if len(lost) else math.inf)


def keeps_distance_and_heading(
    errors: pd.DataFrame, distance_tol: float = KEEP_TOLERANCE, heading_tol: float = KEEP_TOLERANCE
) -> pd.DataFrame:
    """Which source keeps distance and which keeps heading, from a :func:`track_errors` table.

    ``keeps_distance``: the path length within ``distance_tol`` (relative) of the true one;
    ``keeps_heading``: the heading within ``heading_tol`` (rad) of the true one over the whole run
    (``max_heading_error``); both by default :data:`KEEP_TOLERANCE`. ``agrees_with_thesis``: both
    as :data:`THESIS_FINDINGS` says, for the sources it names (None for the others).
    """
    out = pd.DataFrame(
        {
            "keeps_distance": (errors["length_ratio"] - 1.0).abs() <= distance_tol,
            "keeps_heading": errors["max_heading_error"] <= heading_tol,
        }
    )
    out["agrees_with_thesis"] = [
        (bool(r.keeps_distance), bool(r.keeps_heading)) == THESIS_FINDINGS[k] if k in THESIS_FINDINGS else None
        for k, r in out.iterrows()
    ]
    return out


def tilt_from_acceleration_bias(bx: float, by: float, g: float = STANDARD_GRAVITY) -> tuple[float, float]:
    """Roll and pitch (rad) of an IMU whose gravity reading leaks ``(bx, by)`` m/s² into x and y.

    At rest the accelerometer reads ``R_tiltᵀ (0, 0, g) = g (−sin p, cos p sin r, cos p cos r)``
    with ``R_tilt = Rz(0) Ry(p) Rx(r)`` (:func:`rotation_from_rpy`), so ``p = −asin(bx/g)``,
    ``r = asin(by / (g cos p))``.
    """
    pitch = -math.asin(bx / g)
    roll = math.asin(by / (g * math.cos(pitch)))
    return roll, pitch


def acceleration_bias(
    imu_df: pd.DataFrame, odom_df: pd.DataFrame, T_base_imu: ArrayLike | None = None, g: float = STANDARD_GRAVITY
) -> dict[str, float]:
    """Eq. (6.1) split into the robot's own motion and a bias, and the tilt that explains the bias.

    ``imu_ax, imu_ay``: the means (6.1) of the IMU's accelerations (base_link); ``motion_ax,
    motion_ay``: the means, over the same IMU samples, of what the encoders say the robot felt
    (``dv/dt`` and the centripetal ``v·ω`` of :func:`odometry_track`, interpolated at the IMU
    stamps); ``bias_ax, bias_ay``: the difference; ``roll, pitch`` (rad):
    :func:`tilt_from_acceleration_bias` of the bias.
    """
    b = imu_in_base(imu_df, T_base_imu)
    tr = odometry_track(odom_df)
    ti = (b["stamp_ns"].to_numpy(dtype=np.int64) - int(tr["stamp_ns"].iloc[0])) * 1e-9
    mx = float(np.interp(ti, tr["t"], tr["a_fwd"]).mean())
    my = float(np.interp(ti, tr["t"], tr["a_lat"]).mean())
    ax, ay = float(b["ax"].mean()), float(b["ay"].mean())
    roll, pitch = tilt_from_acceleration_bias(ax - mx, ay - my, g)
    return {"imu_ax": ax, "imu_ay": ay, "motion_ax": mx, "motion_ay": my, "bias_ax": ax - mx, "bias_ay": ay - my,
            "roll": roll, "pitch": pitch}  # fmt: skip


# ---------------------------------------------------------------------------------------------
# a GNSS track as a coarse reference (real bags with sensor_msgs/NavSatFix)
# ---------------------------------------------------------------------------------------------


def navsat_to_enu(fix_df: pd.DataFrame, origin: tuple[float, float, float] | None = None) -> pd.DataFrame:
    """NavSatFix positions in a local east-north-up frame (m) about the first fix.

    WGS 84 geodetic (latitude, longitude in deg, ellipsoidal height in m) → geocentric → the
    topocentric frame at ``origin = (lat, lon, h)`` (default: the first valid fix), by pyproj
    (PROJ's ``cart`` and ``topocentric`` operations: exact, no map projection). Fixes with a
    negative ``status`` (no fix) or non-finite coordinates are dropped.

    Returns
    -------
    DataFrame ``stamp_ns, east, north, up`` sorted by stamp; ``attrs['origin']`` = (lat, lon, h).
    """
    from pyproj import Transformer

    _require(fix_df, ["stamp_ns", "latitude", "longitude", "altitude"], "NavSatFix table")
    df = _sorted_by_stamp(fix_df)
    lat, lon, h = (df[c].to_numpy(dtype=float) for c in ("latitude", "longitude", "altitude"))
    ok = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)
    if "status" in df.columns:
        ok &= df["status"].to_numpy() >= 0
    if not ok.any():
        raise JouError(fix_df.attrs.get("topic") or "NavSatFix table", "no valid fix")
    lat, lon, h, stamp = lat[ok], lon[ok], h[ok], df["stamp_ns"].to_numpy(dtype=np.int64)[ok]
    lat0, lon0, h0 = (float(lat[0]), float(lon[0]), float(h[0])) if origin is None else tuple(map(float, origin))
    tr = Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0!r} +lon_0={lon0!r} +h_0={h0!r}"
    )
    e, n, u = tr.transform(lon, lat, h)
    out = pd.DataFrame({"stamp_ns": stamp, "east": np.asarray(e), "north": np.asarray(n), "up": np.asarray(u)})
    out.attrs["origin"] = (lat0, lon0, h0)
    return out


def gnss_windows(enu: pd.DataFrame, window_s: float = 20.0, min_chord_m: float = 5.0) -> pd.DataFrame:
    """Consecutive windows of a GNSS track and the chord of each: its length and direction.

    Window edges are the fixes nearest to ``t0 + k·window_s``; a window's chord is the straight
    line between its edge fixes. Windows whose chord is shorter than ``min_chord_m`` (the robot
    stood or turned on the spot: no direction) are dropped.

    Returns
    -------
    DataFrame ``start_ns, end_ns, chord`` (m) ``, course`` (rad, the chord's direction from east,
    counter-clockwise).
    """
    s = enu["stamp_ns"].to_numpy(dtype=np.int64)
    E, N = enu["east"].to_numpy(dtype=float), enu["north"].to_numpy(dtype=float)
    W = int(round(window_s * 1e9))
    edges = s[0] + W * np.arange(int((s[-1] - s[0]) // W) + 1)
    j = np.clip(np.searchsorted(s, edges), 1, len(s) - 1)
    j = np.where(np.abs(s[j - 1] - edges) <= np.abs(s[j] - edges), j - 1, j)
    j = np.unique(j)
    i0, i1 = j[:-1], j[1:]
    dE, dN = E[i1] - E[i0], N[i1] - N[i0]
    chord = np.hypot(dE, dN)
    keep = chord >= min_chord_m
    return pd.DataFrame(
        {"start_ns": s[i0][keep], "end_ns": s[i1][keep], "chord": chord[keep], "course": np.arctan2(dN, dE)[keep]}
    )


def _circmean(a: NDArray[np.float64]) -> float:
    return float(np.angle(np.mean(np.exp(1j * np.asarray(a, dtype=float)))))


@dataclass
class GnssComparison:
    """Result of :func:`compare_with_gnss`.

    Attributes
    ----------
    summary : DataFrame indexed by source: ``distance_ratio`` (Σ source chords / Σ GNSS chords),
        ``heading_offset`` (rad, the constant GNSS course − source heading), ``heading_rms`` and
        ``heading_max`` (rad, of the deviation from that offset), ``aligned_rms`` (m, position
        RMS after the least-squares rigid alignment of the source to the GNSS track), ``n_windows``.
    windows : the :func:`gnss_windows` table with, per source, ``course_<source>`` (rad, the
        direction of the source's chord over the window) and ``deviation_<source>`` (rad).
    aligned : per source, ``stamp_ns, t, east, north`` — the track rigidly aligned to the GNSS.
    """

    summary: pd.DataFrame
    windows: pd.DataFrame
    aligned: dict[str, pd.DataFrame]


def compare_with_gnss(
    tracks: dict[str, pd.DataFrame], enu: pd.DataFrame, window_s: float = 20.0, min_chord_m: float = 5.0
) -> GnssComparison:
    """Which source keeps distance and which keeps heading, against a GNSS track (coarse, ≈ 1 m).

    Each track's positions are taken at the edge stamps of the windows of :func:`gnss_windows`,
    so that its chords and the GNSS chords span the same stretches of driving (and cut the same
    corners). *Distance*: the sum of the source's chord lengths over the sum of the GNSS's — a
    chord's length does not depend on the heading. *Heading*: the direction of each of the
    source's chords against the GNSS chord's; a source that keeps heading differs from the GNSS
    by a constant (``heading_offset``: its unknown start heading in ENU), so the deviation from
    that constant measures its heading drift (plus the GNSS's own noise, the same for every
    source). *Shape*: the source's positions at the fix stamps aligned to the GNSS by the
    least-squares rigid transform of :func:`jou_lib.core.geometry.align_points` (eqs. 4.23–4.36), and
    the RMS distance left.
    """
    from .geometry import align_points

    win = gnss_windows(enu, window_s, min_chord_m)
    fs = enu["stamp_ns"].to_numpy(dtype=np.int64)
    G = enu[["east", "north"]].to_numpy(dtype=float)
    course = win["course"].to_numpy()
    rows, aligned = {}, {}
    for name, tr in tracks.items():
        s = tr["stamp_ns"].to_numpy(dtype=np.int64)
        t = (s - s[0]) * 1e-9
        x, y = tr["x"].to_numpy(dtype=float), tr["y"].to_numpy(dtype=float)
        a = (win["start_ns"].to_numpy() - s[0]) * 1e-9
        b = (win["end_ns"].to_numpy() - s[0]) * 1e-9
        ok = (a >= t[0]) & (b <= t[-1])
        dx = np.interp(b, t, x) - np.interp(a, t, x)
        dy = np.interp(b, t, y) - np.interp(a, t, y)
        src = np.where(ok, np.arctan2(dy, dx), np.nan)
        raw = np.angle(np.exp(1j * (course[ok] - src[ok])))
        off = _circmean(raw) if ok.any() else float("nan")
        dev = np.full(len(win), np.nan)
        dev[ok] = np.angle(np.exp(1j * (raw - off)))
        win[f"course_{name}"] = src
        win[f"deviation_{name}"] = dev
        chord = np.hypot(dx, dy)
        ratio = float(chord[ok].sum() / win["chord"].to_numpy()[ok].sum()) if ok.any() else float("nan")
        tf = (fs - s[0]) * 1e-9
        fin = (tf >= t[0]) & (tf <= t[-1])
        P = np.stack([np.interp(tf[fin], t, x), np.interp(tf[fin], t, y)], axis=-1)
        R, tv = align_points(P, G[fin])
        rms = float(np.sqrt(np.mean(np.sum((P @ R.T + tv - G[fin]) ** 2, axis=1))))
        A = np.stack([x, y], axis=-1) @ R.T + tv
        aligned[name] = pd.DataFrame({"stamp_ns": s, "t": tr["t"].to_numpy(), "east": A[:, 0], "north": A[:, 1]})
        rows[name] = {
            "distance_ratio": ratio, "heading_offset": off,
            "heading_rms": float(np.sqrt(np.mean(dev[ok] ** 2))) if ok.any() else float("nan"),
            "heading_max": float(np.max(np.abs(dev[ok]))) if ok.any() else float("nan"),
            "aligned_rms": rms, "n_windows": int(ok.sum()),
        }  # fmt: skip
    summary = pd.DataFrame.from_dict(rows, orient="index")
    summary.index.name = "source"
    return GnssComparison(summary, win, aligned)
