"""Frames and small helpers: ROS roll/pitch/yaw rotations, the IMU's readings in base_link, the
continuous yaw of a pose table, the IMU's mean accelerations (thesis eq. 6.1).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from ..detlinalg import matmul
from ...errors import JouError
from ..geometry import yaw_from_quaternion

__all__ = ["rotation_from_rpy", "T_BASE_IMU_HUSKY_TEST1", "imu_in_base", "unwrap_yaw", "imu_acceleration_means"]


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
