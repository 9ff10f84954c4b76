"""The sources of thesis §6.2 side by side (Figs. 6.4–6.13), their errors against a reference, the
one tolerance rule of "keeps distance / heading" and the tilt behind an acceleration bias.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from .frames import _require, _sorted_by_stamp, imu_in_base, unwrap_yaw
from .fusion import fuse_odometry
from .imu import integrate_imu
from .inputs import estimate_gyro_bias

__all__ = [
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
]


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
