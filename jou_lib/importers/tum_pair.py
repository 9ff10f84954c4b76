"""A pair of TUM trajectory files (an odometry and a reference) → a ROS1 bag and a setup.

A TUM file (the TUM RGB-D benchmark's trajectory format) has one pose a line,
``timestamp tx ty tz qx qy qz qw``: the time in seconds, the position in m, the orientation as a
unit quaternion, scalar last; ``#`` lines are comments. Stamps are read exactly as decimals
(``1.5e9`` included) to integer ns; ``time_unit`` reads a file written in another unit. A
quaternion within 1 % of unit norm is normalised, one further off is refused (a scaled or zero
quaternion turns every heading). Z is up.

:func:`import_tum` writes the odometry as ``/odom`` (nav_msgs/Odometry, the odometry under test;
its twist the mean body-frame velocities over the interval ending at each pose, 0 at the first)
and the reference as ``/reference/pose`` (geometry_msgs/PoseStamped); the clocks as
:mod:`.reference` describes.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import JouError
from ._mocap import MocapTrack, planar
from ._tumfile import read_tum_track
from .reference import ImportResult, write_import

__all__ = ["ODOM_TOPIC", "read_tum_track", "tum_odometry", "import_tum"]

ODOM_TOPIC = "/odom"


def tum_odometry(track: MocapTrack):
    """A TUM trajectory as a ``nav_msgs/Odometry`` table (odom → base_link).

    The pose as given; the twist the mean body-frame velocity over the interval that ends at each
    pose (``vx, vy`` the planar step in the previous pose's frame over Δt, ``wz`` the yaw change
    over Δt; 0 at the first pose), the other components 0.
    """
    import pandas as pd

    t = np.asarray(track.t_ns, dtype=np.int64)
    p = planar(track.position_m, track.rotation)
    dt = np.diff(t) * 1e-9
    d = np.diff(p[:, :2], axis=0)
    c, s = np.cos(p[:-1, 2]), np.sin(p[:-1, 2])
    fwd = c * d[:, 0] + s * d[:, 1]
    lat = -s * d[:, 0] + c * d[:, 1]
    dyaw = np.angle(np.exp(1j * np.diff(p[:, 2])))
    q = track.rotation.as_quat().reshape(-1, 4)
    q = np.where(q[:, 3:4] < 0, -q, q)
    zero = np.zeros(len(t))
    pos = np.asarray(track.position_m, dtype=float)
    df = pd.DataFrame(
        {
            "stamp_ns": t, "time_ns": t.copy(), "x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2],
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
            "vx": np.concatenate([[0.0], fwd / dt]), "vy": np.concatenate([[0.0], lat / dt]), "vz": zero,
            "wx": zero, "wy": zero, "wz": np.concatenate([[0.0], dyaw / dt]),
        }
    )  # fmt: skip
    df.attrs.update({"msgtype": "nav_msgs/msg/Odometry", "frame_id": "odom", "child_frame_id": "base_link", "topic": ODOM_TOPIC})
    return df


def import_tum(
    odom_tum: str | os.PathLike,
    reference_tum: str | os.PathLike,
    out_bag: str | os.PathLike,
    *,
    setup_out: str | os.PathLike | None = None,
    time_unit: str = "s",
    body_in_base: Sequence[float] | None = None,
    leg_length_m: float | None = None,
    compression: str | None = None,
) -> ImportResult:
    """Write a bag with the odometry of one TUM file and the reference of another, and a setup.

    Both outputs are checked before any work and written all-or-nothing (:mod:`._outputs`).
    """
    from ._outputs import check_import_outputs
    from .reference import read_reference, ReferenceSource

    check_import_outputs(out_bag, setup_out, [odom_tum, reference_tum])
    odo = read_tum_track(odom_tum, time_unit)
    ref = read_reference(ReferenceSource("tum", os.fspath(reference_tum), time_unit=time_unit))
    odom = tum_odometry(odo)
    notes = list(odo.notes)
    p = planar(odo.position_m, odo.rotation)
    notes.append(f"{Path(odom_tum).name}: odometry {ODOM_TOPIC}: {float(np.sum(np.hypot(*np.diff(p[:, :2], axis=0).T))):.3f} m of path")
    if not math.isfinite(float(np.max(np.abs(odom[["vx", "vy", "wz"]].to_numpy())))):
        raise JouError(os.fspath(odom_tum), "the velocities between poses are not finite")
    return write_import(
        out_bag, odom, ref, setup_out=setup_out, body_in_base=body_in_base, leg_length_m=leg_length_m,
        compression=compression, notes=notes, source=f"jou import tum from {Path(odom_tum).name}", odom_input=odom_tum,
    )  # fmt: skip
