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

Everything here is pure (numpy/pandas, no I/O). Tables follow docs/CONTRACTS.md: Odometry tables
have ``stamp_ns, x, y, z, qx, qy, qz, qw, vx, vy, vz, wx, wy, wz``; IMU tables
``stamp_ns, qx, qy, qz, qw, wx, wy, wz, ax, ay, az``. Times are taken from ``stamp_ns``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from .errors import JouError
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
    "gyro_heading",
    "integrate_imu",
    "ekf_fuse",
    "fuse_closed_form",
    "fuse_odometry",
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
    return Rz @ Ry @ Rx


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
