"""Kobuki (TurtleBot 2) wheel encoders: raw ticks to a differential-drive wheel odometry.

The Kobuki base reports each wheel's encoder as a 16-bit counter that wraps at 65536. The
kinematics are those of its driver (kobuki_core, ``kobuki_driver/src/driver/diff_drive.cpp``:
``wheel_bias = 0.23`` m, ``wheel_radius = 0.035`` m, ``tick_to_rad = 0.002436916871363930187454``
rad, i.e. 2π / 2578.33 ticks per wheel revolution; the same numbers are in the README of the PHIL
data). They are nominal: on the PHIL recordings the wheels turn the robot a few per cent more than
the Vicon sees (data/README.md), which is the kind of error jou measures.

Pure functions (:func:`unwrap_ticks`, :func:`fresh_readings`, :func:`wheel_increments`,
:func:`wheel_odometry`, with :func:`jou_lib.importers.arcs.integrate_arcs`) are separate from the file reader (:func:`read_kobuki_csv`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from ..errors import JouError
from ..core.geometry import quaternion_from_yaw
from ._csvtable import read_numeric_csv
from .arcs import integrate_arcs

__all__ = [
    "TICK_MODULUS",
    "KobukiKinematics",
    "KOBUKI",
    "MAX_STALE_S",
    "fresh_readings",
    "unwrap_ticks",
    "wheel_increments",
    "wheel_odometry",
    "KOBUKI_COLUMNS",
    "read_kobuki_csv",
]

#: The encoder counters are uint16.
TICK_MODULUS = 65536


@dataclass(frozen=True)
class KobukiKinematics:
    """Differential-drive constants.

    Attributes
    ----------
    ticks_per_rev : float
        Encoder ticks per wheel revolution.
    wheel_radius_m : float
        The wheel radius (the left wheel's when ``right_wheel_radius_m`` is given).
    track_m : float
        Distance between the two wheels' contact points (the driver's ``wheel_bias``).
    right_wheel_radius_m : float, optional
        The right wheel's radius when it differs (corrected wheels, ``jou calibrate``).
    """

    ticks_per_rev: float = 2578.33
    wheel_radius_m: float = 0.035
    track_m: float = 0.230
    right_wheel_radius_m: float | None = None

    @property
    def m_per_tick(self) -> float:
        """Wheel travel per tick (m): ``2π r / ticks_per_rev`` ≈ 8.53e-5 m (the left wheel's)."""
        return 2.0 * math.pi * self.wheel_radius_m / self.ticks_per_rev

    @property
    def m_per_tick_right(self) -> float:
        """The right wheel's travel per tick (m)."""
        r = self.wheel_radius_m if self.right_wheel_radius_m is None else self.right_wheel_radius_m
        return 2.0 * math.pi * r / self.ticks_per_rev


#: The nominal Kobuki (kobuki_core's diff_drive.cpp).
KOBUKI = KobukiKinematics()


#: A run of identical tick readings shorter than this is one reading logged several times, not a
#: stop (:func:`fresh_readings`). On the PHIL logs new readings arrive mostly 24, 48 or 72 ms apart
#: while the robot moves (the host logs every ≈ 24 ms, the encoder values change about every 50 ms),
#: occasionally 96–150 ms; of the 10 trials' 7800 gaps between new readings, 41 lie between 0.09 and
#: 0.2 s, 9 between 0.2 and 0.3 s, and the stops last longer (55 gaps above 0.3 s).
MAX_STALE_S = 0.25


def fresh_readings(
    stamp_ns: ArrayLike, left_ticks: ArrayLike, right_ticks: ArrayLike, max_stale_s: float = MAX_STALE_S
) -> NDArray[np.bool_]:
    """Rows to keep: each new encoder reading once, and every row of a genuine stop.

    A host that logs faster than the encoders update writes the same reading several times, and
    each repeat looks like an interval of standstill followed by a double step — false zero
    velocities (which spoil a gyro bias taken at standstill) and velocity spikes. A run of rows
    with the same ticks on both wheels that lasts less than ``max_stale_s`` (from its first row to
    the next new reading) is such a repeat: only its first row is kept, stamped with the time the
    reading first appeared. A longer run is the robot standing: all its rows are kept.

    Parameters
    ----------
    stamp_ns : int array, shape (n,)
    left_ticks, right_ticks : int arrays, shape (n,)
    max_stale_s : float

    Returns
    -------
    bool array, shape (n,)
    """
    t = np.asarray(stamp_ns, dtype=np.int64)
    L, R = np.asarray(left_ticks), np.asarray(right_ticks)
    n = len(t)
    new = np.ones(n, dtype=bool)
    new[1:] = (L[1:] != L[:-1]) | (R[1:] != R[:-1])
    starts = np.flatnonzero(new)  # first row of each run of one reading
    ends = np.append(starts[1:], n)  # the row of the next new reading (n: none)
    keep = new.copy()
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        if b - a > 1:
            t_next = t[b] if b < n else t[-1]
            if (t_next - t[a]) * 1e-9 >= max_stale_s or b == n:
                keep[a:b] = True  # a stop (or the log's last reading): every row
    return keep


def unwrap_ticks(ticks: ArrayLike, modulus: int = TICK_MODULUS) -> NDArray[np.int64]:
    """Continuous encoder counts from a counter that wraps at ``modulus``.

    Each step is taken as the representative of ``Δ mod modulus`` in ``[−modulus/2, modulus/2)``,
    so the counter may wrap forward (65535 → 0) or backward (0 → 65535). A true change of half
    the modulus or more between two samples (32768 ticks, 12.7 wheel revolutions, 2.8 m within one
    sample on a Kobuki whose top speed is 0.7 m/s at 50 Hz) cannot be told from a wrap.

    Parameters
    ----------
    ticks : int array, shape (n,)
        Counter readings in ``[0, modulus)``.

    Returns
    -------
    int64 array, shape (n,)
        ``ticks[0]`` plus the cumulative steps; equal to ``ticks`` modulo ``modulus``.
    """
    t = np.asarray(ticks)
    if t.dtype.kind not in "iu":
        raise ValueError(f"ticks must be integers, not {t.dtype}")
    t = t.astype(np.int64)
    if len(t) == 0:
        return t
    half = modulus // 2
    steps = (np.diff(t) + half) % modulus - half
    return t[0] + np.concatenate([[0], np.cumsum(steps)])


def wheel_increments(
    left_ticks: ArrayLike, right_ticks: ArrayLike, kin: KobukiKinematics = KOBUKI
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Driven distance and heading change of the base per sample interval.

    ``Δs = (Δs_r + Δs_l) / 2``, ``Δθ = (Δs_r − Δs_l) / track`` with ``Δs_* = Δticks · m_per_tick``
    (x forward, y left, θ counter-clockwise: the right wheel ahead turns the robot left).

    Parameters
    ----------
    left_ticks, right_ticks : int arrays, shape (n,)
        Raw (wrapping) counter readings.

    Returns
    -------
    ds : (n − 1,) m, signed (negative backward)
    dtheta : (n − 1,) rad
    """
    dl = np.diff(unwrap_ticks(left_ticks)) * kin.m_per_tick
    dr = np.diff(unwrap_ticks(right_ticks)) * kin.m_per_tick_right
    return 0.5 * (dr + dl), (dr - dl) / kin.track_m


def wheel_odometry(
    stamp_ns: ArrayLike,
    left_ticks: ArrayLike,
    right_ticks: ArrayLike,
    kin: KobukiKinematics = KOBUKI,
    frame_id: str = "odom",
    child_frame_id: str = "base_footprint",
) -> pd.DataFrame:
    """The wheel odometry of a Kobuki log as a ``nav_msgs/Odometry`` table (docs/CONTRACTS.md).

    Poses by :func:`integrate_arcs` from the null pose at the first sample; twist ``vx``, ``wz``
    the mean velocities over the interval that ends at each sample (0 at the first), ``vy`` 0.

    Parameters
    ----------
    stamp_ns : int array, shape (n,)
        Strictly increasing stamps (ns).
    left_ticks, right_ticks : int arrays, shape (n,)
    kin : KobukiKinematics
    frame_id, child_frame_id : str

    Returns
    -------
    DataFrame
        ``stamp_ns, time_ns, x, y, z, qx, qy, qz, qw, vx, vy, vz, wx, wy, wz``; ``attrs`` with
        ``msgtype``, ``frame_id``, ``child_frame_id`` and ``theta`` (the continuous heading, rad).
    """
    t = np.asarray(stamp_ns, dtype=np.int64)
    n = len(t)
    if n < 2 or len(np.asarray(left_ticks)) != n or len(np.asarray(right_ticks)) != n:
        raise ValueError("stamp_ns, left_ticks and right_ticks need equal lengths of at least 2")
    ds, dth = wheel_increments(left_ticks, right_ticks, kin)
    pose = integrate_arcs(ds, dth)
    dt = np.diff(t) * 1e-9
    vx = np.concatenate([[0.0], ds / dt])
    wz = np.concatenate([[0.0], dth / dt])
    q = quaternion_from_yaw(pose[:, 2])
    zero = np.zeros(n)
    df = pd.DataFrame(
        {
            "stamp_ns": t, "time_ns": t.copy(),
            "x": pose[:, 0], "y": pose[:, 1], "z": zero,
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
            "vx": vx, "vy": zero, "vz": zero, "wx": zero, "wy": zero, "wz": wz,
        }
    )  # fmt: skip
    df.attrs.update(
        {"msgtype": "nav_msgs/msg/Odometry", "frame_id": frame_id, "child_frame_id": child_frame_id}
    )
    return df


#: Columns of a Kobuki log of the PHIL recordings.
KOBUKI_COLUMNS = ("left_ticks", "right_ticks", "time_s", "time_ns")


def read_kobuki_csv(path: str | os.PathLike) -> pd.DataFrame:
    """A Kobuki encoder log: ``left_ticks, right_ticks, time_s, time_ns`` (Unix time split in s, ns).

    Returns
    -------
    DataFrame
        ``stamp_ns`` (int64, ``time_s · 10⁹ + time_ns``), ``left_ticks``, ``right_ticks`` (int64),
        ``line`` (the file line of each row).

    Raises
    ------
    JouError
        ``FILE``: missing, empty, a header without the columns; ``FILE:LINE``: a malformed row,
        ticks outside [0, 65535], ``time_ns`` outside [0, 10⁹), a stamp not after the previous one.
    """
    tab = read_numeric_csv(
        path, KOBUKI_COLUMNS, "Kobuki log", integer=KOBUKI_COLUMNS,
        int_range={"left_ticks": (0, TICK_MODULUS - 1), "right_ticks": (0, TICK_MODULUS - 1),
                   "time_s": (0, 2**32 - 1), "time_ns": (0, 999_999_999)},
    )  # fmt: skip
    c = tab.columns
    stamp = c["time_s"] * 1_000_000_000 + c["time_ns"]
    back = np.flatnonzero(np.diff(stamp) <= 0)
    if len(back):
        i = int(back[0]) + 1
        raise JouError(tab.where(i), f"Kobuki log: time {stamp[i] * 1e-9:.9f} s is not after the previous row's")
    if len(stamp) < 2:
        raise JouError(tab.path, "Kobuki log: fewer than 2 rows")
    return pd.DataFrame(
        {"stamp_ns": stamp, "left_ticks": c["left_ticks"], "right_ticks": c["right_ticks"], "line": tab.lines}
    )
