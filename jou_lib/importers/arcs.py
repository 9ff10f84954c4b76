"""Dead reckoning from per-step distance and heading increments, exact for arcs of constant curvature.

Shared by the importers whose logs give increments (wheel ticks, a lawn mower's ``DR`` table);
:func:`odometry_table` makes their ``nav_msgs/Odometry`` table.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["integrate_arcs", "odometry_table"]


def integrate_arcs(
    ds: ArrayLike, dtheta: ArrayLike, initial_pose: ArrayLike = (0.0, 0.0, 0.0)
) -> NDArray[np.float64]:
    """Poses from per-interval arcs of constant curvature (the SE(2) exponential of each step).

    Within an interval the wheels turn at constant rates, so the base drives an arc: in the frame
    of the interval's start the step is ``(Δs · sin Δθ / Δθ, Δs · (1 − cos Δθ) / Δθ, Δθ)``, computed
    with :func:`numpy.sinc` so that a straight step (Δθ = 0) needs no special case. Exact for a
    motion whose curvature is constant within each interval.

    Parameters
    ----------
    ds, dtheta : arrays, shape (m,)
        Distance (m) and heading change (rad) per interval.
    initial_pose : (3,)
        ``[x, y, θ]`` of the first sample.

    Returns
    -------
    pose : ndarray, shape (m + 1, 3)
        ``[x, y, θ]``, θ continuous (not wrapped).
    """
    ds = np.asarray(ds, dtype=float)
    dth = np.asarray(dtheta, dtype=float)
    x0, y0, th0 = (float(v) for v in np.asarray(initial_pose, dtype=float))
    th = th0 + np.concatenate([[0.0], np.cumsum(dth)])
    fx = ds * np.sinc(dth / math.pi)  # Δs sin(Δθ)/Δθ
    fy = ds * 0.5 * dth * np.sinc(dth / (2.0 * math.pi)) ** 2  # Δs (1 − cos Δθ)/Δθ
    c, s = np.cos(th[:-1]), np.sin(th[:-1])
    x = x0 + np.concatenate([[0.0], np.cumsum(c * fx - s * fy)])
    y = y0 + np.concatenate([[0.0], np.cumsum(s * fx + c * fy)])
    return np.stack([x, y, th], axis=-1)


def odometry_table(
    stamp_ns: ArrayLike,
    ds: ArrayLike,
    dtheta: ArrayLike,
    frame_id: str = "odom",
    child_frame_id: str = "base_link",
):
    """A ``nav_msgs/Odometry`` table (the bag writer's schema) of dead reckoning from the null pose.

    Poses by :func:`integrate_arcs`; twist ``vx``, ``wz`` the mean velocities over the interval
    that ends at each sample (0 at the first), ``vy`` 0 (a differential drive does not slip).

    Parameters
    ----------
    stamp_ns : int array, shape (n,)
        Strictly increasing stamps (ns), written as header stamp and record time.
    ds, dtheta : arrays, shape (n − 1,)
        Distance (m) and heading change (rad) of each interval.
    frame_id, child_frame_id : str

    Returns
    -------
    DataFrame
        ``stamp_ns, time_ns, x, y, z, qx, qy, qz, qw, vx, vy, vz, wx, wy, wz``; ``attrs`` with
        ``msgtype``, ``frame_id``, ``child_frame_id``.
    """
    import pandas as pd  # pandas is slow to import; only the tables need it

    from ..core.geometry import quaternion_from_yaw

    t = np.asarray(stamp_ns, dtype=np.int64)
    ds = np.asarray(ds, dtype=float)
    dth = np.asarray(dtheta, dtype=float)
    if len(t) < 2 or ds.shape != (len(t) - 1,) or dth.shape != ds.shape:
        raise ValueError("stamp_ns needs n >= 2 stamps and ds, dtheta n - 1 values each")
    pose = integrate_arcs(ds, dth)
    dt = np.diff(t) * 1e-9
    q = quaternion_from_yaw(pose[:, 2])
    zero = np.zeros(len(t))
    df = pd.DataFrame(
        {
            "stamp_ns": t, "time_ns": t.copy(), "x": pose[:, 0], "y": pose[:, 1], "z": zero,
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
            "vx": np.concatenate([[0.0], ds / dt]), "vy": zero, "vz": zero, "wx": zero, "wy": zero,
            "wz": np.concatenate([[0.0], dth / dt]),
        }
    )  # fmt: skip
    df.attrs.update({"msgtype": "nav_msgs/msg/Odometry", "frame_id": frame_id, "child_frame_id": child_frame_id})
    return df
