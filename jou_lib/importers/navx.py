"""navX-MXP IMU logs of a RoboRIO (the PHIL TurtleBot): gyro and accelerometer to a ``sensor_msgs/Imu`` table.

The RoboRIO's log (``rio-data-*.csv``) has one row per control-loop cycle (≈ 50 Hz) with the
latest navX sample: ``raw_gyro_x/y/z`` in deg/s, ``raw_accel_x/y/z`` in g, the navX's fused
``yaw`` in degrees (compass sense: clockwise positive), ``fpga time`` (s, the RoboRIO's FPGA clock,
counting from its boot — not Unix time) and ``navx time`` (ms, the navX's own sample stamp).

Conventions of the conversion (checked on the PHIL trials, data/README.md):

* the navX is taken as mounted level with its z axis up, so ``raw_gyro_z`` (counter-clockwise
  positive: its integral over trial 0 is +6.15 rad, the Vicon's +6.17 rad) is the base's yaw rate;
  x and y are kept in the navX's own (unknown) horizontal orientation;
* the orientation written is a yaw-only quaternion of ``−yaw`` (the navX's compass yaw turned
  counter-clockwise positive); roll and pitch are not logged;
* a row that repeats the previous row's ``navx time`` is the same sample logged twice and is
  dropped, as is a row whose ``fpga time`` does not increase; both are counted in ``attrs``;
* stamps are the FPGA clock's, printed with 6 significant digits in the log (1 ms resolution below
  1000 s of uptime, 10 ms above): putting them on another clock is the caller's job
  (:mod:`jou_lib.pipeline.clock`).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pandas as pd

from ..errors import JouError
from ..core.geometry import quaternion_from_yaw
from ._csvtable import read_numeric_csv

__all__ = ["STANDARD_GRAVITY", "NAVX_COLUMNS", "MAX_CLOCK", "read_navx_csv", "navx_imu_table"]

#: m/s² per g.
STANDARD_GRAVITY = 9.80665

#: ``fpga time`` (s) and ``navx time`` (ms) lie in [0, MAX_CLOCK): 136 years of uptime, 50 days of navX
#: stamps; beyond, a value is no clock reading (``1e300``) and the row is refused, naming its line.
MAX_CLOCK = 2.0**32

#: Columns of the RoboRIO log that the conversion reads.
NAVX_COLUMNS = (
    "raw_accel_x", "raw_accel_y", "raw_accel_z", "raw_gyro_x", "raw_gyro_y", "raw_gyro_z",
    "yaw", "fpga time", "navx time",
)  # fmt: skip


def read_navx_csv(path: str | os.PathLike) -> pd.DataFrame:
    """A RoboRIO/navX log in SI units on the FPGA clock.

    Returns
    -------
    DataFrame
        ``fpga_ns`` (int64, the FPGA clock in ns), ``wx, wy, wz`` (rad/s), ``ax, ay, az`` (m/s²),
        ``yaw`` (rad, counter-clockwise positive, wrapped as logged), ``line``; ``attrs``:
        ``path``, ``repeated_samples`` (rows dropped for repeating the previous navX sample),
        ``stalled_rows`` (rows dropped for an FPGA time that does not increase).

    Raises
    ------
    JouError
        ``FILE``: missing, empty, missing columns, fewer than 2 samples; ``FILE:LINE``: a
        malformed row, a non-finite value, a time outside [0, :data:`MAX_CLOCK`).
    """
    tab = read_numeric_csv(path, NAVX_COLUMNS, "navX log")
    c = tab.columns
    for col, unit, why in (("fpga time", "s", "the RoboRIO's FPGA clock counts seconds from its boot"),
                           ("navx time", "ms", "the navX stamps its samples in ms, a 32-bit count")):  # fmt: skip
        bad = np.flatnonzero(~((c[col] >= 0) & (c[col] < MAX_CLOCK)))
        if len(bad):
            i = int(bad[0])
            raise JouError(tab.where(i), f"{col} {c[col][i]:.10g} {unit} is outside [0, 2**32) {unit}: {why} "
                                         f"({len(bad)} such row(s))")  # fmt: skip
    fpga_ns = np.rint(c["fpga time"] * 1e9).astype(np.int64)
    navx = c["navx time"]
    repeat = np.concatenate([[False], navx[1:] == navx[:-1]])
    keep = ~repeat
    # then every kept FPGA stamp must be after the last kept one
    idx = np.flatnonzero(keep)
    last = -(2**62)
    stalled = 0
    for i in idx:
        if fpga_ns[i] <= last:
            keep[i] = False
            stalled += 1
        else:
            last = fpga_ns[i]
    if keep.sum() < 2:
        raise JouError(tab.path, "navX log: fewer than 2 distinct samples")
    d2r = math.pi / 180.0
    df = pd.DataFrame(
        {
            "fpga_ns": fpga_ns[keep],
            "wx": c["raw_gyro_x"][keep] * d2r, "wy": c["raw_gyro_y"][keep] * d2r, "wz": c["raw_gyro_z"][keep] * d2r,
            "ax": c["raw_accel_x"][keep] * STANDARD_GRAVITY, "ay": c["raw_accel_y"][keep] * STANDARD_GRAVITY,
            "az": c["raw_accel_z"][keep] * STANDARD_GRAVITY,
            "yaw": -c["yaw"][keep] * d2r,
            "line": tab.lines[keep],
        }
    )  # fmt: skip
    df.attrs.update({"path": tab.path, "repeated_samples": int(repeat.sum()), "stalled_rows": stalled})
    return df


def navx_imu_table(navx: pd.DataFrame, offset_ns: int, frame_id: str = "imu_link") -> pd.DataFrame:
    """The navX samples as a ``sensor_msgs/Imu`` table on another clock.

    Parameters
    ----------
    navx : DataFrame
        As returned by :func:`read_navx_csv`.
    offset_ns : int
        Added to the FPGA stamps (e.g. the navX-to-Kobuki clock offset found by
        :func:`jou_lib.pipeline.clock.align_signals`).
    frame_id : str

    Returns
    -------
    DataFrame
        ``stamp_ns, time_ns, qx, qy, qz, qw, wx, wy, wz, ax, ay, az`` (docs/CONTRACTS.md).
    """
    stamp = navx["fpga_ns"].to_numpy(dtype=np.int64) + int(offset_ns)
    q = quaternion_from_yaw(navx["yaw"].to_numpy(dtype=float))
    df = pd.DataFrame(
        {
            "stamp_ns": stamp, "time_ns": stamp.copy(),
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
            **{k: navx[k].to_numpy(dtype=float) for k in ("wx", "wy", "wz", "ax", "ay", "az")},
        }
    )  # fmt: skip
    df.attrs.update({"msgtype": "sensor_msgs/msg/Imu", "frame_id": frame_id})
    return df
