"""Message types and their table columns: one decoder (message → floats) and one encoder (floats →
message) per supported type, used by the rosbags path of the reader and by the writer.

The table schema is described in :mod:`jou_lib.io.bags` and ``docs/CONTRACTS.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

# --------------------------------------------------------------------------------------------
# Per-type decoders (message object -> tuple of floats) and encoders (floats -> message object)
# --------------------------------------------------------------------------------------------


def _decode_odometry(m: Any) -> tuple[float, ...]:
    pose, twist = m.pose.pose, m.twist.twist
    p, q, v, w = pose.position, pose.orientation, twist.linear, twist.angular
    return (p.x, p.y, p.z, q.x, q.y, q.z, q.w, v.x, v.y, v.z, w.x, w.y, w.z)


def _decode_imu(m: Any) -> tuple[float, ...]:
    q, w, a = m.orientation, m.angular_velocity, m.linear_acceleration
    return (q.x, q.y, q.z, q.w, w.x, w.y, w.z, a.x, a.y, a.z)


def _decode_twist(m: Any) -> tuple[float, ...]:
    v, w = m.linear, m.angular
    return (v.x, v.y, v.z, w.x, w.y, w.z)


def _decode_twist_stamped(m: Any) -> tuple[float, ...]:
    return _decode_twist(m.twist)


def _decode_pose_stamped(m: Any) -> tuple[float, ...]:
    p, q = m.pose.position, m.pose.orientation
    return (p.x, p.y, p.z, q.x, q.y, q.z, q.w)


def _decode_transform_stamped(m: Any) -> tuple[float, ...]:
    t, q = m.transform.translation, m.transform.rotation
    return (t.x, t.y, t.z, q.x, q.y, q.z, q.w)


def _decode_pose_array(m: Any) -> tuple[float, ...]:
    out: list[float] = []
    for pose in m.poses:
        p = pose.position
        out += (p.x, p.y, p.z)
    return tuple(out)


def _decode_navsatfix(m: Any) -> tuple[float, ...]:
    st = m.status
    return (m.latitude, m.longitude, m.altitude, *m.position_covariance, st.status, st.service, m.position_covariance_type)


def _decode_point_stamped(m: Any) -> tuple[float, ...]:
    p = m.point
    return (p.x, p.y, p.z)


def _decode_ackermann(m: Any) -> tuple[float, ...]:
    d = m.drive
    return (d.steering_angle, d.steering_angle_velocity, d.speed, d.acceleration, d.jerk)


def _decode_sentence(m: Any) -> tuple[str, ...]:
    return (str(m.sentence),)


def _set_pose(pose: Any, x: float, y: float, z: float, qx: float, qy: float, qz: float, qw: float) -> None:
    p, q = pose.position, pose.orientation
    p.x, p.y, p.z = x, y, z
    q.x, q.y, q.z, q.w = qx, qy, qz, qw


def _set_twist(twist: Any, vx: float, vy: float, vz: float, wx: float, wy: float, wz: float) -> None:
    v, w = twist.linear, twist.angular
    v.x, v.y, v.z = vx, vy, vz
    w.x, w.y, w.z = wx, wy, wz


def _encode_odometry(m: Any, r: list[float]) -> None:
    _set_pose(m.pose.pose, *r[0:7])
    _set_twist(m.twist.twist, *r[7:13])


def _encode_imu(m: Any, r: list[float]) -> None:
    q, w, a = m.orientation, m.angular_velocity, m.linear_acceleration
    q.x, q.y, q.z, q.w = r[0:4]
    w.x, w.y, w.z = r[4:7]
    a.x, a.y, a.z = r[7:10]


def _encode_twist(m: Any, r: list[float]) -> None:
    _set_twist(m, *r)


def _encode_twist_stamped(m: Any, r: list[float]) -> None:
    _set_twist(m.twist, *r)


def _encode_pose_stamped(m: Any, r: list[float]) -> None:
    _set_pose(m.pose, *r)


def _encode_transform_stamped(m: Any, r: list[float]) -> None:
    t, q = m.transform.translation, m.transform.rotation
    t.x, t.y, t.z = r[0:3]
    q.x, q.y, q.z, q.w = r[3:7]


def _encode_navsatfix(m: Any, r: list[float]) -> None:
    m.latitude, m.longitude, m.altitude = r[0:3]
    m.position_covariance[:] = r[3:12]
    m.status.status, m.status.service, m.position_covariance_type = (int(v) for v in r[12:15])


def _encode_point_stamped(m: Any, r: list[float]) -> None:
    p = m.point
    p.x, p.y, p.z = r[0:3]


def _encode_ackermann(m: Any, r: list[float]) -> None:
    d = m.drive
    d.steering_angle, d.steering_angle_velocity, d.speed, d.acceleration, d.jerk = r[0:5]


# PoseArray is encoded by _pose_array_encoder (it needs the typestore to create poses).


class _Codec(NamedTuple):
    """How one message type maps to table columns."""

    columns: tuple[str, ...]  # value columns after stamp_ns, time_ns (empty for PoseArray)
    stamped: bool  # has a std_msgs/Header
    decode: Callable[[Any], tuple[float, ...]]
    encode: Callable[[Any, list[float]], None] | None
    text: bool = False  # the one value column is the message's text (nmea_msgs/Sentence), not floats


_Q = ("qx", "qy", "qz", "qw")
#: ackermann_msgs/AckermannDriveStamped's drive: the road-wheel angle (rad), its rate, the speed (m/s), ….
ACKERMANN_COLUMNS = ("steering_angle", "steering_angle_velocity", "speed", "acceleration", "jerk")
_TWIST = ("vx", "vy", "vz", "wx", "wy", "wz")
#: NavSatFix's position_covariance (row-major, m², in the ENU frame at the fix, as REP 145 states).
NAVSAT_COV = tuple(f"cov_{a}{b}" for a in "enu" for b in "enu")
#: NavSatFix's integer columns and the values the writer gives them when a table has none.
NAVSAT_DEFAULTS = {"service": 1.0, "covariance_type": 0.0, **dict.fromkeys(NAVSAT_COV, 0.0)}

_CODECS: dict[str, _Codec] = {
    "nav_msgs/msg/Odometry": _Codec(("x", "y", "z", *_Q, *_TWIST), True, _decode_odometry, _encode_odometry),
    "sensor_msgs/msg/Imu": _Codec((*_Q, "wx", "wy", "wz", "ax", "ay", "az"), True, _decode_imu, _encode_imu),
    "geometry_msgs/msg/Twist": _Codec(_TWIST, False, _decode_twist, _encode_twist),
    "geometry_msgs/msg/TwistStamped": _Codec(_TWIST, True, _decode_twist_stamped, _encode_twist_stamped),
    "geometry_msgs/msg/PoseStamped": _Codec(("x", "y", "z", *_Q), True, _decode_pose_stamped, _encode_pose_stamped),
    "geometry_msgs/msg/TransformStamped": _Codec(
        ("x", "y", "z", *_Q), True, _decode_transform_stamped, _encode_transform_stamped
    ),
    "geometry_msgs/msg/PoseArray": _Codec((), True, _decode_pose_array, None),
    "sensor_msgs/msg/NavSatFix": _Codec(
        ("latitude", "longitude", "altitude", *NAVSAT_COV, "status", "service", "covariance_type"),
        True, _decode_navsatfix, _encode_navsatfix,
    ),
    "geometry_msgs/msg/PointStamped": _Codec(("x", "y", "z"), True, _decode_point_stamped, _encode_point_stamped),
    "nmea_msgs/msg/Sentence": _Codec(("sentence",), True, _decode_sentence, None, text=True),
    "ackermann_msgs/msg/AckermannDriveStamped": _Codec(ACKERMANN_COLUMNS, True, _decode_ackermann, _encode_ackermann),
}

#: The integer columns and their dtypes (NavSatStatus, NavSatFix), on both read paths.
INT_COLUMNS = {"status": "i1", "service": "<u2", "covariance_type": "u1"}

#: nmea_msgs/Sentence is not in rosbags' noetic store: its definition (nmea_msgs 1.1), for the writer.
NMEA_SENTENCE_MSG = "std_msgs/Header header\nstring sentence\n"

#: ackermann_msgs (1.0) is not in rosbags' stores either: its two definitions, for the writer (a bag's own
#: definitions are what the reader uses; the fast reader does not read it).
ACKERMANN_MSGS = {"ackermann_msgs/msg/AckermannDrive": "float32 steering_angle\nfloat32 steering_angle_velocity\nfloat32 speed\n"
                                                     "float32 acceleration\nfloat32 jerk\n",
                  "ackermann_msgs/msg/AckermannDriveStamped": "std_msgs/Header header\nackermann_msgs/AckermannDrive drive\n"}  # fmt: skip

#: The message types that can be read and written (ROS2-style names, as rosbags reports them).
SUPPORTED_MSGTYPES: tuple[str, ...] = tuple(_CODECS)


def _normalize_msgtype(msgtype: str) -> str:
    """``'nav_msgs/Odometry'`` → ``'nav_msgs/msg/Odometry'`` (ROS2-style, as rosbags names it)."""
    parts = msgtype.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return msgtype


def columns(msgtype: str, n_poses: int = 0) -> list[str]:
    """Full column list of the table of a message type, ``stamp_ns`` and ``time_ns`` first.

    Parameters
    ----------
    msgtype : str
        One of :data:`SUPPORTED_MSGTYPES` (``'nav_msgs/Odometry'`` is accepted too).
    n_poses : int
        For ``geometry_msgs/msg/PoseArray`` only: the number of poses k (columns x1 … zk).

    Returns
    -------
    list of str

    Raises
    ------
    KeyError
        If the type is not supported.
    """
    codec = _CODECS[_normalize_msgtype(msgtype)]
    cols = list(codec.columns)
    if codec.encode is None and not codec.text:  # PoseArray
        cols = [f"{c}{i}" for i in range(1, n_poses + 1) for c in ("x", "y", "z")]
    return ["stamp_ns", "time_ns", *cols]


def _supported_text() -> str:
    return "supported types: " + ", ".join(SUPPORTED_MSGTYPES)

