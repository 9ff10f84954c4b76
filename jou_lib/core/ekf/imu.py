"""IMU integration (thesis §6.2, Figs. 6.4–6.13).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from ..geometry import wrap_angle
from .frames import _cumtrapz, imu_in_base

__all__ = ["integrate_imu"]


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
