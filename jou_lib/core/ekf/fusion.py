"""The filter: robot_pose_ekf-like fusion of the encoder distance and the gyro heading, its closed
form, and the fused odometry as a table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from ...errors import JouError
from ..geometry import quaternion_from_yaw
from .frames import _sorted_by_stamp, imu_in_base, unwrap_yaw
from .inputs import estimate_gyro_bias, gyro_heading, odometry_increments

__all__ = ["EkfNoise", "ekf_fuse", "fuse_closed_form", "fuse_odometry"]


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
