"""ROS bags in and out: stamped tables per topic, and ROS1 bags written from such tables.

This is the only module of jou_lib that imports :mod:`rosbags`. Reading goes through rosbags'
``AnyReader`` and therefore accepts ROS1 bags (``*.bag``, any chunk compression) and ROS2 bags
(a directory with ``metadata.yaml``, or a single ``*.db3`` / ``*.mcap`` file). Writing produces
ROS1 bags only.

Every table is a :class:`pandas.DataFrame` with the schema of ``docs/CONTRACTS.md``:

``stamp_ns``
    int64, the message's **header stamp** (``header.stamp``) in ns; for types without a
    header (``geometry_msgs/msg/Twist``) it equals the bag receive time.
``time_ns``
    int64, the bag receive (record) time in ns. Rows are in bag order, i.e. sorted by
    ``time_ns``; ``stamp_ns`` need not be monotonic (real bags have stamps that go back).
then per message type (see :func:`columns`):

=================================  ==============================================================
``nav_msgs/msg/Odometry``          ``x y z qx qy qz qw vx vy vz wx wy wz`` (twist in child frame)
``sensor_msgs/msg/Imu``            ``qx qy qz qw wx wy wz ax ay az``
``geometry_msgs/msg/Twist``        ``vx vy vz wx wy wz``
``geometry_msgs/msg/TwistStamped`` ``vx vy vz wx wy wz``
``geometry_msgs/msg/PoseStamped``  ``x y z qx qy qz qw``
``geometry_msgs/msg/PoseArray``    ``x1 y1 z1 … xk yk zk`` (NaN-padded when the count varies)
``sensor_msgs/msg/NavSatFix``      ``latitude longitude altitude status`` (status int8, as in ROS)
=================================  ==============================================================

Values are float64 in the message's units (m, rad, m/s, rad/s, m/s², deg for latitude and
longitude). ``df.attrs`` holds ``bag`` (the file name only), ``topic``, ``msgtype``,
``frame_id`` and ``child_frame_id`` (those of the first message; ``''`` when the type has no
such field or the topic is empty), and for PoseArray ``n_poses`` (the largest pose count k).

The decoding of each message type is one small function (``_decode_*``) and its encoding one
more (``_encode_*``), so that a vectorised fast path can replace them type by type.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import struct
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag1 import WriterError as Ros1WriterError
from rosbags.rosbag2 import ReaderError as Ros2ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_typestore

from .errors import JouError

__all__ = [
    "SUPPORTED_MSGTYPES",
    "columns",
    "list_topics",
    "read_topics",
    "read_topic",
    "write_bag",
]

#: A bag larger than this (bytes) gets a progress bar when ``progress=None`` and stderr is a tty.
PROGRESS_MIN_BYTES = 50 * 1024 * 1024

#: Everything that rosbags (and the libraries under it) raise on a file that is not a bag, is
#: truncated or is corrupt. Only ever caught around rosbags' own calls, never around jou code.
#: OSError: bz2 "Invalid data stream", unreadable file; RuntimeError: lz4 frame errors;
#: AssertionError: rosbags' internal consistency asserts on a damaged ROS1 index.
_READ_ERRORS: tuple[type[BaseException], ...] = (
    AnyReaderError,
    Ros1ReaderError,
    Ros2ReaderError,
    SerdeError,
    TypesysError,
    sqlite3.Error,
    struct.error,
    EOFError,
    OSError,
    RuntimeError,
    AssertionError,
)

_NS = 1_000_000_000
_ROS1_TIME_MAX_NS = 2**32 * _NS  # ROS1 time is (uint32 sec, uint32 nsec)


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


def _decode_pose_array(m: Any) -> tuple[float, ...]:
    out: list[float] = []
    for pose in m.poses:
        p = pose.position
        out += (p.x, p.y, p.z)
    return tuple(out)


def _decode_navsatfix(m: Any) -> tuple[float, ...]:
    return (m.latitude, m.longitude, m.altitude, m.status.status)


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


def _encode_navsatfix(m: Any, r: list[float]) -> None:
    m.latitude, m.longitude, m.altitude = r[0:3]
    m.status.status = int(r[3])


# PoseArray is encoded by _pose_array_encoder (it needs the typestore to create poses).


class _Codec(NamedTuple):
    """How one message type maps to table columns."""

    columns: tuple[str, ...]  # value columns after stamp_ns, time_ns (empty for PoseArray)
    stamped: bool  # has a std_msgs/Header
    decode: Callable[[Any], tuple[float, ...]]
    encode: Callable[[Any, list[float]], None] | None


_Q = ("qx", "qy", "qz", "qw")
_TWIST = ("vx", "vy", "vz", "wx", "wy", "wz")

_CODECS: dict[str, _Codec] = {
    "nav_msgs/msg/Odometry": _Codec(("x", "y", "z", *_Q, *_TWIST), True, _decode_odometry, _encode_odometry),
    "sensor_msgs/msg/Imu": _Codec((*_Q, "wx", "wy", "wz", "ax", "ay", "az"), True, _decode_imu, _encode_imu),
    "geometry_msgs/msg/Twist": _Codec(_TWIST, False, _decode_twist, _encode_twist),
    "geometry_msgs/msg/TwistStamped": _Codec(_TWIST, True, _decode_twist_stamped, _encode_twist_stamped),
    "geometry_msgs/msg/PoseStamped": _Codec(("x", "y", "z", *_Q), True, _decode_pose_stamped, _encode_pose_stamped),
    "geometry_msgs/msg/PoseArray": _Codec((), True, _decode_pose_array, None),
    "sensor_msgs/msg/NavSatFix": _Codec(
        ("latitude", "longitude", "altitude", "status"), True, _decode_navsatfix, _encode_navsatfix
    ),
}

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
    if codec.encode is None:  # PoseArray
        cols = [f"{c}{i}" for i in range(1, n_poses + 1) for c in ("x", "y", "z")]
    return ["stamp_ns", "time_ns", *cols]


def _supported_text() -> str:
    return "supported types: " + ", ".join(SUPPORTED_MSGTYPES)


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def _where_topic(path: str | os.PathLike, topic: str) -> str:
    """``'<bag name>: <topic>'``, the place of a topic-level error."""
    return f"{Path(path).name}: {topic}"


def _unreadable(where: str, err: BaseException) -> JouError:
    reason = str(err) or type(err).__name__
    return JouError(where, f"cannot read as a ROS bag (not a bag, truncated or corrupt): {reason}")


def _bag_size(p: Path) -> int:
    if p.is_dir():
        return sum(f.stat().st_size for f in p.iterdir() if f.is_file())
    return p.stat().st_size


class _Bag:
    """An open :class:`AnyReader` whose rosbags errors become :class:`JouError`."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.given = os.fspath(path)
        self.path = Path(path)
        if not self.path.exists():
            raise JouError(self.given, "no such file or directory")
        if self.path.is_file() and self.path.suffix != ".bag" and self._has_ros1_magic():
            raise JouError(self.given, "this is a ROS1 bag, but ROS1 bags must be named *.bag to be read")
        ros2 = self.path.suffix != ".bag"  # AnyReader's own rule
        default = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
        try:
            self.reader = AnyReader([self.path], default_typestore=default)
            self.reader.open()
        except _READ_ERRORS as err:
            raise _unreadable(self.given, err) from err

    def _has_ros1_magic(self) -> bool:
        try:
            with self.path.open("rb") as fh:
                return fh.read(13) == b"#ROSBAG V2.0\n"
        except OSError:
            return False  # let the reader report why it cannot be read

    def __enter__(self) -> _Bag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.reader.close()

    def topics(self) -> dict[str, str]:
        """Topic → msgtype; several types on one topic are joined with ``' | '``."""
        try:
            topics = self.reader.topics
        except _READ_ERRORS as err:
            raise _unreadable(self.given, err) from err
        out: dict[str, str] = {}
        for name, info in topics.items():
            out[name] = info.msgtype or " | ".join(sorted({c.msgtype for c in info.connections}))
        return out

    def messages(self, connections: list[Any]) -> Iterator[tuple[Any, int, Any]]:
        """Yield ``(connection, receive time ns, deserialized message)`` in bag time order.

        Only rosbags' reading and deserialisation run inside the ``try``: an exception raised
        by the consumer of this generator does not pass through it.
        """
        typestore = self.reader.typestore
        deser = typestore.deserialize_cdr if self.reader.is2 else typestore.deserialize_ros1
        try:
            for conn, time_ns, raw in self.reader.messages(connections=connections):
                yield conn, time_ns, deser(raw, conn.msgtype)
        except _READ_ERRORS as err:
            raise _unreadable(self.given, err) from err


def list_topics(path: str | os.PathLike) -> dict[str, str]:
    """The topics of a bag and their message types.

    Parameters
    ----------
    path : str or path-like
        A ROS1 ``*.bag``, or a ROS2 bag (directory, ``*.db3`` or ``*.mcap``).

    Returns
    -------
    dict
        Topic name → message type in ROS2 style (``'nav_msgs/msg/Odometry'``), sorted by topic,
        for every topic, supported or not. A topic recorded with several types maps to the
        types joined with ``' | '``.

    Raises
    ------
    JouError
        If the file is missing or is not a readable bag.
    """
    with _Bag(path) as bag:
        return bag.topics()


@dataclass
class _Table:
    """Rows of one topic, accumulated as plain Python lists during the pass over the bag."""

    topic: str
    msgtype: str
    codec: _Codec
    stamps: list[int]
    times: list[int]
    rows: list[tuple[float, ...]]
    frame_id: str = ""
    child_frame_id: str = ""

    def first(self, msg: Any) -> None:
        """Take the frame ids of the first message."""
        if self.codec.stamped:
            self.frame_id = str(msg.header.frame_id)
        self.child_frame_id = str(getattr(msg, "child_frame_id", "") or "")

    def frame(self, bag_name: str) -> pd.DataFrame:
        """The finished table (one DataFrame built from the lists)."""
        n = len(self.rows)
        data: dict[str, Any] = {
            "stamp_ns": np.array(self.stamps, dtype=np.int64),
            "time_ns": np.array(self.times, dtype=np.int64),
        }
        attrs: dict[str, Any] = {
            "bag": bag_name,
            "topic": self.topic,
            "msgtype": self.msgtype,
            "frame_id": self.frame_id,
            "child_frame_id": self.child_frame_id,
        }
        if self.codec.encode is None:  # PoseArray: k varies, pad with NaN
            k = max((len(r) for r in self.rows), default=0) // 3
            values = np.full((n, 3 * k), np.nan)
            for i, r in enumerate(self.rows):
                values[i, : len(r)] = r
            names = columns(self.msgtype, k)[2:]
            attrs["n_poses"] = k
        else:
            names = list(self.codec.columns)
            values = np.array(self.rows, dtype=np.float64).reshape(n, len(names))
        for j, name in enumerate(names):
            data[name] = values[:, j]
        if "status" in data:
            data["status"] = data["status"].astype(np.int8)
        df = pd.DataFrame(data)
        df.attrs.update(attrs)
        return df


def _want_progress(progress: bool | None, path: Path) -> bool:
    if progress is not None:
        return bool(progress)
    return _bag_size(path) > PROGRESS_MIN_BYTES and sys.stderr.isatty()


def read_topics(
    path: str | os.PathLike, topics: Iterable[str], progress: bool | None = None
) -> dict[str, pd.DataFrame]:
    """Read several topics of a bag into stamped tables, in one pass over the bag.

    ``stamp_ns`` is the **header stamp** of each message (``header.stamp``); for unstamped
    ``geometry_msgs/msg/Twist`` it is the bag receive time. ``time_ns`` is always the bag
    receive time, and rows are in bag order (by ``time_ns``). Columns and ``df.attrs`` are
    described in the module docstring and ``docs/CONTRACTS.md``.

    Parameters
    ----------
    path : str or path-like
        A ROS1 ``*.bag`` (any compression), or a ROS2 bag (directory, ``*.db3`` or ``*.mcap``).
    topics : iterable of str
        Topic names, exactly as in :func:`list_topics`. A single string means one topic.
    progress : bool or None
        Show a tqdm bar on stderr. ``None`` (default): only when the bag is larger than 50 MB
        and stderr is a terminal.

    Returns
    -------
    dict
        Topic → DataFrame, in the order asked for. A topic without messages gives an empty
        table with the right columns.

    Raises
    ------
    JouError
        If the file is missing or not a readable bag (``where`` is the path as given), or a
        topic is absent or of an unsupported type (``where`` is ``'<bag name>: <topic>'``).
    """
    wanted = [topics] if isinstance(topics, str) else list(dict.fromkeys(topics))
    with _Bag(path) as bag:
        present = bag.topics()
        tables: dict[str, _Table] = {}
        for topic in wanted:
            if topic not in present:
                listing = ", ".join(present) if present else "none"
                raise JouError(_where_topic(path, topic), f"topic not in the bag; topics present: {listing}")
            msgtype = present[topic]
            if " | " in msgtype:
                raise JouError(_where_topic(path, topic), f"the topic is recorded with several types: {msgtype}")
            if msgtype not in _CODECS:
                raise JouError(
                    _where_topic(path, topic), f"message type {msgtype} is not supported; {_supported_text()}"
                )
            tables[topic] = _Table(topic, msgtype, _CODECS[msgtype], [], [], [])
        if not tables:
            return {}
        conns = [c for c in bag.reader.connections if c.topic in tables]
        total = sum(c.msgcount for c in conns)
        bar = None
        count = 0
        if _want_progress(progress, bag.path):
            from tqdm import tqdm

            bar = tqdm(total=total, unit="msg", unit_scale=True, desc=bag.path.name, file=sys.stderr)
        try:
            for count, (conn, time_ns, msg) in enumerate(bag.messages(conns), 1):
                tab = tables[conn.topic]
                if not tab.times:
                    tab.first(msg)
                tab.times.append(time_ns)
                if tab.codec.stamped:
                    st = msg.header.stamp
                    tab.stamps.append(st.sec * _NS + st.nanosec)
                else:
                    tab.stamps.append(time_ns)
                tab.rows.append(tab.codec.decode(msg))
                if bar is not None and not count & 0xFFF:
                    bar.update(count - bar.n)
        finally:
            if bar is not None:
                bar.update(count - bar.n)
                bar.close()
    name = Path(path).name
    return {topic: tab.frame(name) for topic, tab in tables.items()}


def read_topic(path: str | os.PathLike, topic: str, progress: bool | None = None) -> pd.DataFrame:
    """Read one topic of a bag; see :func:`read_topics` (``stamp_ns`` is the header stamp).

    Parameters
    ----------
    path : str or path-like
    topic : str
    progress : bool or None

    Returns
    -------
    pandas.DataFrame

    Raises
    ------
    JouError
        As :func:`read_topics`.
    """
    return read_topics(path, [topic], progress=progress)[topic]


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


@cache
def _ros1_typestore() -> Any:
    return get_typestore(Stores.ROS1_NOETIC)


def _template(ts: Any, msgtype: str, frame_id: str, child_frame_id: str) -> Any:
    """A message of ``msgtype`` with zero values, zero covariances and identity orientations."""
    T = ts.types

    def vec() -> Any:
        return T["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0)

    def pose() -> Any:
        return T["geometry_msgs/msg/Pose"](
            T["geometry_msgs/msg/Point"](0.0, 0.0, 0.0), T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)
        )

    def twist() -> Any:
        return T["geometry_msgs/msg/Twist"](vec(), vec())

    header = T["std_msgs/msg/Header"](0, T["builtin_interfaces/msg/Time"](0, 0), frame_id)
    if msgtype == "nav_msgs/msg/Odometry":
        return T[msgtype](
            header,
            child_frame_id,
            T["geometry_msgs/msg/PoseWithCovariance"](pose(), np.zeros(36)),
            T["geometry_msgs/msg/TwistWithCovariance"](twist(), np.zeros(36)),
        )
    if msgtype == "sensor_msgs/msg/Imu":
        q = T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)
        return T[msgtype](header, q, np.zeros(9), vec(), np.zeros(9), vec(), np.zeros(9))
    if msgtype == "geometry_msgs/msg/Twist":
        return twist()
    if msgtype == "geometry_msgs/msg/TwistStamped":
        return T[msgtype](header, twist())
    if msgtype == "geometry_msgs/msg/PoseStamped":
        return T[msgtype](header, pose())
    if msgtype == "geometry_msgs/msg/PoseArray":
        return T[msgtype](header, [])
    if msgtype == "sensor_msgs/msg/NavSatFix":
        status = T["sensor_msgs/msg/NavSatStatus"](0, 1)  # STATUS_FIX, SERVICE_GPS
        return T[msgtype](header, status, 0.0, 0.0, 0.0, np.zeros(9), 0)  # covariance unknown
    raise KeyError(msgtype)  # pragma: no cover - guarded by _CODECS


def _pose_array_encoder(ts: Any) -> Callable[[Any, list[float]], None]:
    Pose, Point, Quat = (ts.types[f"geometry_msgs/msg/{n}"] for n in ("Pose", "Point", "Quaternion"))

    def encode(m: Any, r: list[float]) -> None:
        # Drop the trailing NaN padding (whole NaN triplets at the end); orientations identity.
        k = len(r) // 3
        while k and all(v != v for v in r[3 * k - 3 : 3 * k]):
            k -= 1
        m.poses = [Pose(Point(*r[3 * i : 3 * i + 3]), Quat(0.0, 0.0, 0.0, 1.0)) for i in range(k)]

    return encode


def _int_ns(df: pd.DataFrame, col: str, where: str) -> NDArray[np.int64]:
    a = df[col].to_numpy()
    if a.dtype.kind not in "iu":
        raise JouError(where, f"column {col} must hold integer nanoseconds, not {a.dtype}")
    a = a.astype(np.int64)
    if len(a) and (a.min() < 0 or a.max() >= _ROS1_TIME_MAX_NS):
        raise JouError(where, f"column {col} is outside the ROS1 time range [0, 2**32 s)")
    return a


class _Plan(NamedTuple):
    """One topic ready to be written."""

    connection: Any
    msgtype: str
    message: Any  # the template, mutated per row
    encode: Callable[[Any, list[float]], None]
    stamped: bool
    stamps: NDArray[np.int64]
    times: NDArray[np.int64]
    values: NDArray[np.float64]


def _prepare(
    bag_name: str, topic: str, msgtype: str, df: pd.DataFrame
) -> tuple[str, _Codec, NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Validate one table; return (normalized msgtype, codec, stamps, record times, values)."""
    where = f"{bag_name}: {topic}"
    mt = _normalize_msgtype(msgtype)
    if mt not in _CODECS:
        raise JouError(where, f"cannot write message type {msgtype}; {_supported_text()}")
    codec = _CODECS[mt]
    if "stamp_ns" not in df.columns and (codec.stamped or "time_ns" not in df.columns):
        raise JouError(where, "missing column stamp_ns")
    stamps = _int_ns(df, "stamp_ns" if "stamp_ns" in df.columns else "time_ns", where)
    times = _int_ns(df, "time_ns", where) if "time_ns" in df.columns else stamps
    if not codec.stamped:  # unstamped Twist: its stamp *is* the record time
        stamps = times
    if codec.encode is None:  # PoseArray: x1 y1 z1 … as long as they go
        k = 0
        while all(f"{c}{k + 1}" in df.columns for c in "xyz"):
            k += 1
        names = columns(mt, k)[2:]
    else:
        names = list(codec.columns)
    n = len(df)
    values = np.empty((n, len(names)))
    missing = []
    for j, name in enumerate(names):
        if name in df.columns:
            values[:, j] = df[name].to_numpy(dtype=np.float64)
        elif name in _Q:
            values[:, j] = 1.0 if name == "qw" else 0.0
        else:
            missing.append(name)
    if missing:
        raise JouError(where, f"missing column(s) {' '.join(missing)} for {mt}")
    if "status" in names:
        status = values[:, names.index("status")]
        if not np.all(np.isfinite(status) & (status == np.round(status)) & (np.abs(status) < 128)):
            raise JouError(where, "column status must hold int8 values (NavSatStatus)")
    return mt, codec, stamps, times, values


def write_bag(
    path: str | os.PathLike,
    topics: dict[str, tuple[str, pd.DataFrame]],
    compression: str | None = None,
) -> None:
    """Write tables back into a ROS1 bag, atomically.

    The tables have the schema that :func:`read_topics` returns. Missing quaternion columns
    default to the identity; ``time_ns`` (the record time) defaults to ``stamp_ns`` (written as
    the header stamp); for unstamped Twist the record time is ``time_ns`` if present, else
    ``stamp_ns``. Frame ids come from ``df.attrs['frame_id']`` / ``['child_frame_id']``
    (default ``''``); ``header.seq`` is the row number. Covariances are zero, PoseArray
    orientations identity (trailing all-NaN poses are padding and are not written), NavSatFix
    service GPS and covariance type unknown. Messages are interleaved in record-time order
    across topics (ties: topic order, then row order); one connection per topic is created
    up front, in the order of ``topics``.

    Parameters
    ----------
    path : str or path-like
        The bag to write; must end in ``.bag``. Written to a temporary name in the same folder
        and renamed into place, so a failure leaves no partial file; an existing file is
        replaced.
    topics : dict
        Topic → ``(msgtype, DataFrame)``; msgtype as in :data:`SUPPORTED_MSGTYPES` (the ROS1
        spelling ``'nav_msgs/Odometry'`` is accepted).
    compression : {None, 'bz2', 'lz4'}
        Chunk compression.

    Raises
    ------
    JouError
        On an unsupported type or compression, a missing column, non-integer or out-of-range
        times, or a failure of the writer.
    """
    given = os.fspath(path)
    path = Path(path)
    if path.suffix != ".bag":
        raise JouError(given, "a ROS1 bag must be named *.bag")
    if compression not in (None, "bz2", "lz4"):
        raise JouError(given, f"compression must be None, 'bz2' or 'lz4', not {compression!r}")
    ts = _ros1_typestore()
    prepared = [(topic, *_prepare(path.name, topic, mt, df), df.attrs) for topic, (mt, df) in topics.items()]

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmpdir = tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        raise JouError(given, f"cannot write the bag: {err}") from err
    tmp = Path(tmpdir) / path.name  # rosbags' Writer wants a path that does not exist yet
    try:
        writer = Ros1Writer(tmp)
        if compression is not None:
            writer.set_compression(Ros1Writer.CompressionFormat[compression.upper()])
        with writer:
            plans: list[_Plan] = []
            for topic, mt, codec, stamps, times, values, attrs in prepared:
                frame_id = str(attrs.get("frame_id") or "")
                child = str(attrs.get("child_frame_id") or "")
                conn = writer.add_connection(topic, mt, typestore=ts)
                encode = codec.encode if codec.encode is not None else _pose_array_encoder(ts)
                msg = _template(ts, mt, frame_id, child)
                plans.append(_Plan(conn, mt, msg, encode, codec.stamped, stamps, times, values))
            _write_interleaved(writer, ts, plans)
        os.replace(tmp, path)
    except (Ros1WriterError, OSError) as err:
        raise JouError(given, f"cannot write the bag: {err}") from err
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def _write_interleaved(writer: Any, ts: Any, plans: list[_Plan]) -> None:
    """Write all rows of all topics in record-time order (stable: topic, then row order)."""
    if not plans:
        return
    times = np.concatenate([p.times for p in plans])
    which = np.concatenate([np.full(len(p.times), k, dtype=np.int64) for k, p in enumerate(plans)])
    row = np.concatenate([np.arange(len(p.times), dtype=np.int64) for p in plans])
    order = np.argsort(times, kind="stable")
    serialize = ts.serialize_ros1
    write = writer.write
    stamps = [p.stamps.tolist() for p in plans]
    for k, i, t in zip(which[order].tolist(), row[order].tolist(), times[order].tolist(), strict=True):
        plan = plans[k]
        msg = plan.message
        if plan.stamped:
            h = msg.header
            h.seq = i
            s = stamps[k][i]
            h.stamp.sec, h.stamp.nanosec = divmod(s, _NS)
        plan.encode(msg, plan.values[i].tolist())
        write(plan.connection, t, serialize(msg, plan.msgtype))
