"""A motion-capture track as the readers of :mod:`.motive`, :mod:`.vicon` and :mod:`.tum` give it, and
its conversion to jou's frame: Z up, the robot's heading the yaw about the up axis.

Motion-capture systems differ in which axis points up: OptiTrack Motive exports Y up by default
(a right-handed world whose floor is the X–Z plane), Vicon Z up. jou works in a right-handed
Z-up world (ROS REP 103): a Y-up world is turned by +90° about its X axis, so that
``(x, y, z) = (X, −Z, Y)``, and each body's orientation ``R`` becomes ``M R Mᵀ`` — the body's own
axes turned the same way, so that a body level with the floor has a pure-yaw quaternion and its
yaw is the heading of its x axis on the floor (counter-clockwise seen from above).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..core.geometry import MAX_POSITION_M
from ..errors import JouError

__all__ = ["MocapTrack", "UP_AXES", "QUATERNION_NORM_TOLERANCE", "to_z_up", "planar", "pose_table", "unit_quaternions"]

#: The up axes an export may have.
UP_AXES = ("y", "z")

#: A quaternion whose norm is this far from 1 is refused, not normalised (a scaled or zero
#: quaternion is a broken export; 6 printed digits leave ≈ 1e-6).
QUATERNION_NORM_TOLERANCE = 0.01


@dataclass(frozen=True)
class MocapTrack:
    """One tracked body of an export, on the export's own clock and axes.

    Attributes
    ----------
    path : str
    object : str
        The rigid body (object, subject) name.
    t_ns : int64 array (n,)
        Stamps on the export's clock (ns), strictly increasing.
    position_m : array (n, 3)
        In the export's world axes (m).
    rotation : scipy Rotation, n rotations
        The body's orientation in the export's world axes.
    up : {'y', 'z'}
        The export's up axis.
    own_zero : bool
        The clock starts at the export's own zero (a take's frame 0), not at a time shared with
        the robot.
    missing : int
        Frames without the body (empty cells, frame numbers absent from the file).
    notes : list of str
    lines : int64 array (n,), the file line of each frame
    """

    path: str
    object: str
    t_ns: NDArray[np.int64]
    position_m: NDArray[np.float64]
    rotation: Rotation
    up: str
    own_zero: bool
    missing: int
    notes: list[str] = field(default_factory=list)
    lines: NDArray[np.int64] | None = None

    def __post_init__(self) -> None:
        """A position that is not finite or lies beyond :data:`~jou_lib.core.geometry.MAX_POSITION_M` is
        no measurement: refused, naming the line (the pipeline would drop it; an import refuses)."""
        pos = np.asarray(self.position_m, dtype=float)
        with np.errstate(invalid="ignore"):
            bad = np.flatnonzero(~np.all(np.abs(pos) <= MAX_POSITION_M, axis=1)) if pos.ndim == 2 and len(pos) else []
        if len(bad):
            i = int(bad[0])
            where = f"{self.path}:{int(self.lines[i])}" if self.lines is not None and len(self.lines) > i else self.path
            raise JouError(where, f"{self.object}: position {pos[i].tolist()} m: {'not finite' if not np.all(np.isfinite(pos[i])) else f'beyond {MAX_POSITION_M:g} m (MAX_POSITION_M)'}: "
                                  f"not a measurement ({len(bad)} such frame(s))")  # fmt: skip


#: The Y-up world turned into a Z-up one: +90° about X (Y → Z, Z → −Y).
_Y_UP_TO_Z_UP = Rotation.from_euler("x", math.pi / 2)


def to_z_up(position_m: NDArray[np.float64], rotation: Rotation, up: str) -> tuple[NDArray[np.float64], Rotation]:
    """Positions and orientations in a right-handed Z-up world (module docstring)."""
    if up == "z":
        return np.asarray(position_m, dtype=float), rotation
    if up != "y":
        raise ValueError(f"up must be one of {UP_AXES}, not {up!r}")
    M = _Y_UP_TO_Z_UP
    return M.apply(np.asarray(position_m, dtype=float)), M * rotation * M.inv()


def planar(position_m: NDArray[np.float64], rotation: Rotation) -> NDArray[np.float64]:
    """``[x, y, yaw]`` (n, 3) in a Z-up world: the yaw is the heading of the body's x axis on the floor."""
    R = rotation.as_matrix().reshape(-1, 3, 3)
    p = np.asarray(position_m, dtype=float)
    return np.stack([p[:, 0], p[:, 1], np.arctan2(R[:, 1, 0], R[:, 0, 0])], axis=-1)


def unit_quaternions(q: NDArray[np.float64], where_rows, what: str) -> NDArray[np.float64]:
    """Quaternions normalised; one whose norm is more than 1 % from 1 is an error naming its row."""
    q = np.asarray(q, dtype=float)
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(~(np.abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE))
    if len(bad):
        i = int(bad[0])
        raise JouError(where_rows[i], f"{what}: the quaternion {q[i].tolist()} has norm {norm[i]:.6g}, not 1 (a rotation's quaternion is a unit vector)")
    return q / norm[:, None]


def pose_table(t_ns: NDArray[np.int64], position_m: NDArray[np.float64], rotation: Rotation, frame_id: str):
    """A ``geometry_msgs/PoseStamped`` table (the bag writer's schema)."""
    import pandas as pd  # slow to import; only the tables need it

    t = np.asarray(t_ns, dtype=np.int64)
    p = np.asarray(position_m, dtype=float)
    q = rotation.as_quat().reshape(-1, 4)  # x, y, z, w
    q = np.where(q[:, 3:4] < 0, -q, q)  # the same rotation, w >= 0: one spelling for every message
    df = pd.DataFrame(
        {
            "stamp_ns": t, "time_ns": t.copy(), "x": p[:, 0], "y": p[:, 1], "z": p[:, 2],
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
        }
    )  # fmt: skip
    df.attrs.update({"msgtype": "geometry_msgs/msg/PoseStamped", "frame_id": frame_id})
    return df
