"""The filter's inputs: encoder increments, standstill, the gyro's bias (with its uncertainty) and
heading.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from ...errors import JouError
from .frames import _cumtrapz, _require, _sorted_by_stamp, imu_in_base, unwrap_yaw

__all__ = [
    "odometry_increments",
    "standstill_mask",
    "standstill_at",
    "estimate_gyro_bias",
    "GyroBias",
    "gyro_bias_uncertainty",
    "gyro_heading",
]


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
    from ..timeseries import autocorrelation, contiguous_segments, mean_standard_error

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
