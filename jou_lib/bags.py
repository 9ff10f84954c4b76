"""ROS bags in and out: stamped tables per topic, and ROS1 bags written from such tables.

This is the only module of jou_lib that imports :mod:`rosbags`. Reading accepts ROS1 bags
(``*.bag``, chunks uncompressed, bz2 or lz4) and ROS2 bags (a directory with ``metadata.yaml``,
or a single ``*.db3`` / ``*.mcap`` file). ROS1 bags of the supported types are read by a fast
reader of this module: it streams the chunks (decompressed by a pool of threads) and decodes
all messages of one connection in a group of chunks at once with numpy, reading every string
length prefix and checking every record. Anything it does not handle — ROS2 bags, unindexed
or damaged bags, a connection whose message definition is not the standard one, a record that
does not repeat the layout of its connection — is read by rosbags' ``AnyReader``, message by
message; the two give identical tables (``tests/test_bags_fast.py``). Writing produces ROS1
bags only; :func:`export_bag` writes the tables of a bag to Parquet or CSV files.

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

On the rosbags path the decoding of each message type is one small function (``_decode_*``)
and its encoding one more (``_encode_*``); on the fast path each type is a ``_FastCodec``, its
serialized layout (``_FAST_CODECS``).
"""

from __future__ import annotations

import bz2
import contextlib
import itertools
import json
import mmap
import os
import shutil
import sqlite3
import struct
import sys
import tempfile
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import lz4.frame
import numpy as np
import pandas as pd
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag1 import WriterError as Ros1WriterError
from rosbags.rosbag2 import ReaderError as Ros2ReaderError
from rosbags.serde import SerdeError
from rosbags.rosbag1.reader import normalize as _normalize_topic
from rosbags.typesys import Stores, TypesysError, get_typestore
from rosbags.typesys.msg import normalize_msgtype as _normalize_ros1_msgtype

from ._io import atomic_write
from .errors import JouError

__all__ = [
    "SUPPORTED_MSGTYPES",
    "EXPORT_FORMATS",
    "columns",
    "export_bag",
    "export_name",
    "list_topics",
    "read_topics",
    "read_topic",
    "write_bag",
    "salvage_bag",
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
    # a corrupt file can make rosbags' parser fail anywhere: undecodable text, impossible lengths
    ValueError,
    KeyError,
    IndexError,
    TypeError,
    OverflowError,
    MemoryError,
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
    if FAST_READER:
        try:
            return _index_topics(_read_ros1_index(Path(path)))
        except _Surprise:
            pass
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


def _check_topics(path: str | os.PathLike, present: dict[str, str], wanted: list[str]) -> dict[str, str]:
    """Topic → msgtype of the topics asked for; :class:`JouError` if one is absent or unsupported."""
    specs: dict[str, str] = {}
    for topic in wanted:
        if topic not in present:
            listing = ", ".join(present) if present else "none"
            raise JouError(_where_topic(path, topic), f"topic not in the bag; topics present: {listing}")
        msgtype = present[topic]
        if " | " in msgtype:
            raise JouError(_where_topic(path, topic), f"the topic is recorded with several types: {msgtype}")
        if msgtype not in _CODECS:
            raise JouError(_where_topic(path, topic), f"message type {msgtype} is not supported; {_supported_text()}")
        specs[topic] = msgtype
    return specs


#: Use the fast ROS1 reader (``False``: every bag is read by rosbags, message by message).
FAST_READER = True

#: Threads of the fast reader, which read, decompress and decode groups of chunks (at most the
#: CPUs available).
FAST_THREADS = 2

#: The fast reader decodes the chunks in groups of about this many (decompressed) bytes; at most
#: FAST_THREADS + 1 groups are held at a time. Larger groups: fewer numpy calls per message (and
#: fewer hand-overs of the GIL between the threads), more memory.
FAST_GROUP_BYTES = 8 * 1024 * 1024

#: Map uncompressed chunks from the file instead of reading them (no copy).
FAST_MMAP = True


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
    try:
        if not FAST_READER:
            raise _Surprise
        index = _read_ros1_index(Path(path))
    except _Surprise:
        return _read_rosbags(path, wanted, progress)
    specs = _check_topics(path, _index_topics(index), wanted)
    if not specs:
        return {}
    try:
        tables, slow = _read_fast(path, index, specs, progress)
    except _Surprise:
        return _read_rosbags(path, wanted, progress)
    if slow:
        tables.update(_read_rosbags(path, slow, progress))
    return {topic: tables[topic] for topic in specs}


def _read_rosbags(path: str | os.PathLike, wanted: list[str], progress: bool | None) -> dict[str, pd.DataFrame]:
    """:func:`read_topics` through rosbags' ``AnyReader``, deserialising message by message."""
    with _Bag(path) as bag:
        specs = _check_topics(path, bag.topics(), wanted)
        tables = {topic: _Table(topic, mt, _CODECS[mt], [], [], []) for topic, mt in specs.items()}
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
# The ROS1 fast path: whole connections of a chunk decoded at once with numpy
# --------------------------------------------------------------------------------------------
#
# A ROS1 bag (format 2.0) is: the magic line, a bag header record (op 0x03: index_pos,
# conn_count, chunk_count), chunk records (op 0x05: compression none/bz2/lz4, the message data
# records op 0x02 inside), each chunk followed by one index data record per connection in it
# (op 0x04: count × (time sec, time nsec, offset of the record in the decompressed chunk)), and
# at index_pos the connection records (op 0x07) and chunk info records (op 0x06: the message
# count per connection of each chunk). Every record is ``u32 header_len, header (u32 len,
# "name=value")…, u32 data_len, data``.
#
# The fast path reads that index and streams the chunks in groups of about FAST_GROUP_BYTES:
# a pool of FAST_THREADS threads maps (uncompressed) or reads and decompresses (bz2, lz4: both
# release the GIL) the chunks of a group side by side into one buffer and decodes it, while the
# main thread reads the next chunk headers and index data records. For each connection in a
# group, the records at the offsets of its index data records are gathered with numpy, layout by
# layout: a layout is taken from one record (parsed in Python as rosbags would: header fields,
# op = 0x02, the connection, the data length, every string length prefix, PoseArray's count) and
# every other record must repeat its bytes up to the fixed-size block of the message, except the
# record time (which must be the index's), the header's seq and stamp; then the values are read
# at fixed offsets. Layouts are kept from group to group (frame ids rarely change). The rows of a
# topic are allocated up front from the chunk infos' counts, and each group writes its own rows,
# so memory is the output arrays plus a few groups.
#
# Anything the fast path does not handle raises _Surprise: a damaged or unusual bag index or
# chunk (→ the whole request is read by rosbags, which also produces its error message), a
# connection whose md5sum is not the standard one of its type, a record that fails a check or
# more than _MAX_LAYOUTS layouts in a group (→ that topic is read by rosbags). Results are
# identical to rosbags' (tests/test_bags_fast.py). A bz2 / lz4 error is a JouError naming the
# chunk's byte offset.

_ROS1_MAGIC = b"#ROSBAG V2.0\n"
_OP_MSGDATA, _OP_BAGHEADER, _OP_INDEXDATA, _OP_CHUNK, _OP_CHUNKINFO, _OP_CONNECTION = 2, 3, 4, 5, 6, 7

_DECOMPRESS: dict[str, Callable[[Any], bytes]] = {"bz2": bz2.decompress, "lz4": lz4.frame.decompress}


class _Surprise(Exception):
    """Something the fast path does not handle; the caller falls back to rosbags."""


class _R1Conn(NamedTuple):
    """A connection record of the bag index."""

    id: int
    rank: int  # position among the index's connection records: rosbags' order on equal times
    topic: str
    msgtype: str
    md5sum: str


class _R1Chunk(NamedTuple):
    """A chunk info record, with the end of the chunk's byte span in the file."""

    pos: int  # the chunk record; its index data records follow it
    end: int  # where the next chunk (or the index) begins
    counts: dict[int, int]  # connection id → message count


class _R1Index(NamedTuple):
    """What rosbags' ``Reader.open`` reads of a bag: its connections and chunk infos, in order."""

    connections: list[_R1Conn]
    chunks: list[_R1Chunk]


def _need(ok: bool) -> None:
    """Raise :class:`_Surprise` unless ``ok``."""
    if not ok:
        raise _Surprise


def _need_all(ok: NDArray[np.bool_]) -> None:
    """Raise :class:`_Surprise` unless ``ok`` holds for every message."""
    if not ok.all():
        raise _Surprise


def _fields(raw: bytes | memoryview, pos: int, end: int) -> dict[str, bytes]:
    """The ``u32 len, name=value`` fields of a record header in ``raw[pos:end]`` (as rosbags)."""
    out: dict[str, bytes] = {}
    while pos < end:
        _need(pos + 4 <= end)
        (size,) = struct.unpack_from("<I", raw, pos)
        pos += 4
        _need(pos + size <= end)
        name, sep, value = bytes(raw[pos : pos + size]).partition(b"=")
        _need(bool(sep))
        try:
            out[name.decode()] = value
        except UnicodeDecodeError:
            raise _Surprise from None
        pos += size
    return out


def _record(raw: bytes | memoryview, pos: int, op: int | None) -> tuple[dict[str, bytes], int, int]:
    """Parse the record at ``pos``: (header fields, data start, data end); check its op."""
    _need(pos + 4 <= len(raw))
    (hlen,) = struct.unpack_from("<I", raw, pos)
    hend = pos + 4 + hlen
    _need(hend + 4 <= len(raw))
    fields = _fields(raw, pos + 4, hend)
    (dlen,) = struct.unpack_from("<I", raw, hend)
    _need(hend + 4 + dlen <= len(raw))
    if op is not None:
        _need(_field_int(fields, "op", "<B") == op)
    return fields, hend + 4, hend + 4 + dlen


def _field_int(fields: dict[str, bytes], name: str, fmt: str) -> int:
    value = fields.get(name)
    _need(value is not None and len(value) == struct.calcsize(fmt))
    return int(struct.unpack(fmt, value)[0])  # type: ignore[arg-type]


def _field_str(fields: dict[str, bytes], name: str) -> str:
    value = fields.get(name)
    _need(value is not None)
    try:
        return value.decode()  # type: ignore[union-attr]
    except UnicodeDecodeError:
        raise _Surprise from None


def _read_ros1_index(path: Path) -> _R1Index:
    """The connections and chunk infos of a ROS1 bag, as rosbags' ``Reader.open`` reads them.

    Raises :class:`_Surprise` for anything else than a readable, indexed, unencrypted ROS1 bag
    (including a missing or truncated index): rosbags then reads it, or says why it cannot.
    """
    if path.suffix != ".bag" or not path.is_file():
        raise _Surprise
    try:
        with path.open("rb") as fh:
            head = fh.read(13 + 8192)
            _need(head[:13] == _ROS1_MAGIC)
            fields, _, _ = _record(head, 13, _OP_BAGHEADER)
            index_pos = _field_int(fields, "index_pos", "<Q")
            conn_count = _field_int(fields, "conn_count", "<I")
            chunk_count = _field_int(fields, "chunk_count", "<I")
            _need(not fields.get("encryptor"))
            _need(index_pos > 0)  # not indexed: rosbags says "reindex"
            if chunk_count == 0:
                return _R1Index([], [])  # rosbags: no chunks, no connections
            fh.seek(index_pos)
            raw = fh.read()
    except OSError:
        raise _Surprise from None
    pos = 0
    conns: list[_R1Conn] = []
    for rank in range(conn_count):
        fields, start, end = _record(raw, pos, _OP_CONNECTION)
        conn = _field_int(fields, "conn", "<I")
        topic = _normalize_topic(_field_str(fields, "topic"))
        data = _fields(raw, start, end)
        msgtype = _normalize_ros1_msgtype(_field_str(data, "type"))
        md5 = _field_str(data, "md5sum")
        _field_str(data, "message_definition")
        conns.append(_R1Conn(conn, rank, topic, msgtype, md5))
        pos = end
    infos: list[tuple[int, dict[int, int]]] = []
    for _ in range(chunk_count):
        fields, start, end = _record(raw, pos, _OP_CHUNKINFO)
        _need(_field_int(fields, "ver", "<I") == 1)
        chunk_pos = _field_int(fields, "chunk_pos", "<Q")
        count = _field_int(fields, "count", "<I")
        _need(end - start == 8 * count)
        pairs = struct.unpack_from(f"<{2 * count}I", raw, start)
        infos.append((chunk_pos, dict(zip(pairs[0::2], pairs[1::2], strict=True))))
        pos = end
    _need(len({c.id for c in conns}) == len(conns))
    starts = sorted({p for p, _ in infos})
    _need(len(starts) == len(infos) and starts[0] > 13 and starts[-1] < index_pos)
    ends = dict(zip(starts, [*starts[1:], index_pos], strict=True))
    return _R1Index(conns, [_R1Chunk(p, ends[p], counts) for p, counts in infos])


def _index_topics(index: _R1Index) -> dict[str, str]:
    """Topic → msgtype as :meth:`_Bag.topics` gives it (sorted; several types joined)."""
    types: dict[str, set[str]] = {}
    for c in index.connections:
        types.setdefault(c.topic, set()).add(c.msgtype)
    return {t: " | ".join(sorted(types[t])) for t in sorted(types)}


#: The md5sums of the standard (noetic) definitions of the supported types; checked against
#: rosbags' typestore by the tests (building that typestore takes 0.1 s, longer than many a bag).
_STANDARD_MD5 = {
    "nav_msgs/msg/Odometry": "cd5e73d190d741a2f92e81eda573aca7",
    "sensor_msgs/msg/Imu": "6a62c6daae103f4ff57a132d6f95cec2",
    "geometry_msgs/msg/Twist": "9f195f881246fdfa2798d1d3eebca84a",
    "geometry_msgs/msg/TwistStamped": "98d34b0043a2093cf9d9345ab6eef12e",
    "geometry_msgs/msg/PoseStamped": "d3812c3cbc69362b77dc0b19b345f8f5",
    "geometry_msgs/msg/PoseArray": "916c28c5764443f268b296bb671b9d97",
    "sensor_msgs/msg/NavSatFix": "2d3a8cd499b9b4a0249fb98fd05cfa48",
}


def _standard_md5(msgtype: str) -> str:
    return _STANDARD_MD5.get(msgtype, "")


class _FastCodec(NamedTuple):
    """The serialized layout of one message type, after its length-prefixed strings."""

    stamped: bool  # starts with std_msgs/Header: u32 seq, i32 sec, u32 nsec, string frame_id
    strings: int  # length-prefixed strings before the fixed block (frame_id, child_frame_id)
    block: int  # exact size of the fixed-size block after the strings (-1: PoseArray)
    runs: tuple[tuple[int, tuple[str, ...], str], ...]  # (offset in the block, columns, dtype)


def _run(offset: int, names: Iterable[str], dtype: str = "<f8") -> tuple[int, tuple[str, ...], str]:
    return (offset, tuple(names), dtype)


_FAST_CODECS: dict[str, _FastCodec] = {
    # PoseWithCovariance (pose 56 + covariance 288) then TwistWithCovariance (twist 48 + 288)
    "nav_msgs/msg/Odometry": _FastCodec(True, 2, 680, (_run(0, ("x", "y", "z", *_Q)), _run(344, _TWIST))),
    # orientation 32 + covariance 72, angular_velocity 24 + 72, linear_acceleration 24 + 72
    "sensor_msgs/msg/Imu": _FastCodec(
        True, 1, 296, (_run(0, _Q), _run(104, ("wx", "wy", "wz")), _run(200, ("ax", "ay", "az")))
    ),
    "geometry_msgs/msg/Twist": _FastCodec(False, 0, 48, (_run(0, _TWIST),)),
    "geometry_msgs/msg/TwistStamped": _FastCodec(True, 1, 48, (_run(0, _TWIST),)),
    "geometry_msgs/msg/PoseStamped": _FastCodec(True, 1, 56, (_run(0, ("x", "y", "z", *_Q)),)),
    "geometry_msgs/msg/PoseArray": _FastCodec(True, 1, -1, ()),  # u32 count, count × Pose (56 bytes)
    # NavSatStatus (i8 status, u16 service), latitude, longitude, altitude, covariance 72, u8 type
    "sensor_msgs/msg/NavSatFix": _FastCodec(
        True, 1, 100, (_run(3, ("latitude", "longitude", "altitude")), _run(0, ("status",), "i1"))
    ),
}

def _block(fields: Iterable[tuple[str, int, str]], itemsize: int) -> np.dtype:
    """A structured dtype of ``(name, offset, format)`` fields and ``itemsize`` bytes."""
    names, offsets, formats = zip(*fields, strict=True)
    return np.dtype({"names": list(names), "formats": list(formats), "offsets": list(offsets), "itemsize": itemsize})


_INDEX_ENTRY = _block([("rtime", 0, "<u8"), ("offset", 8, "<u4")], 12)  # time: u32 sec, u32 nsec


def _gather(buf: NDArray[np.uint8], pos: NDArray[np.int64], dtype: np.dtype) -> NDArray[Any]:
    """``dtype`` items read at the byte positions ``pos`` of ``buf`` (bounds checked by the caller).

    The items are copied as opaque ``V<itemsize>`` (a memcpy each, several times faster than a
    structured gather) and then viewed as ``dtype``.
    """
    size = dtype.itemsize
    if not len(pos):
        return np.empty(0, dtype)
    windows = np.ndarray((buf.size - size + 1,), np.dtype(f"V{size}"), buffer=buf, strides=(1,))
    return windows[pos].view(dtype)


class _Layout(NamedTuple):
    """The layout of a message record, taken from one record and checked on the others.

    The *prefix* of a record runs from its header to the message's fixed block (record header,
    data length, message header, strings, pose count). Records of one layout have the same
    prefix but for the record time and the header's seq and stamp: the same header fields, the
    same data length, the same frame ids, so the same field offsets.
    """

    words: int  # the prefix length in 8-byte words (rounded up)
    template: NDArray[np.uint64]  # the prefix's words with the varying bytes zeroed
    fields: np.dtype  # the varying fields: rtime (record time), seq, stamp = sec, nsec; tail
    tail: int  # mask of the last word (the bytes after the prefix are not compared)
    block: int  # offset of the fixed block (PoseArray: of the first pose) in the record
    size: int  # the record's length
    poses: int  # PoseArray: the pose count
    text: tuple[str, ...]  # frame_id (and child_frame_id)


def _layout(buf: NDArray[np.uint8], o: int, limit: int, conn_id: int, codec: _FastCodec) -> _Layout:
    """Parse the message record at ``o`` (which must end by ``limit``) as rosbags would."""
    mv = memoryview(buf)

    def u32(at: int) -> int:
        _need(at + 4 <= limit)
        return int(struct.unpack_from("<I", mv, at)[0])

    hlen = u32(o)
    names: dict[bytes, tuple[int, bytes]] = {}
    pos = o + 4
    while pos < o + 4 + hlen:
        size = u32(pos)
        _need(pos + 4 + size <= o + 4 + hlen)
        name, sep, value = bytes(mv[pos + 4 : pos + 4 + size]).partition(b"=")
        _need(bool(sep) and name not in names)
        names[name] = (pos + 4 + len(name) + 1 - o, value)
        pos += 4 + size
    _need(names.get(b"op", (0, b""))[1] == bytes([_OP_MSGDATA]))
    _need(names.get(b"conn", (0, b""))[1] == struct.pack("<I", conn_id))
    rtime, value = names.get(b"time", (0, b""))
    _need(len(value) == 8)
    start = o + 8 + hlen
    end = start + u32(o + 4 + hlen)
    _need(end <= limit)
    varying = [("rtime", rtime, "<u8")]
    text: list[str] = []
    pos = start
    if codec.stamped:
        varying += [("seq", start - o, "<u4"), ("stamp", start - o + 4, "<u8")]
        varying += [("sec", start - o + 4, "<i4"), ("nsec", start - o + 8, "<u4")]  # the stamp, read
        pos = start + 12
        for _ in range(codec.strings):
            length = u32(pos)
            _need(pos + 4 + length <= end)
            try:
                text.append(bytes(mv[pos + 4 : pos + 4 + length]).decode())  # as rosbags: UTF-8
            except UnicodeDecodeError:
                raise _Surprise from None
            pos += 4 + length
    poses = 0
    if codec.block < 0:  # PoseArray
        poses = u32(pos)
        pos += 4
        _need(end - pos == 56 * poses)
    else:
        _need(end - pos == codec.block)
    width = pos - o
    words = -(-width // 8)
    _need(o + 8 * words <= buf.size)
    template = np.frombuffer(buf[o : o + 8 * words].tobytes(), "<u8").copy()
    fields = _block(varying, 8 * words)
    var = template.view(fields)
    for name in ("rtime", "seq", "stamp"):
        if name in fields.names:
            var[name] = 0
    tail = (1 << 8 * (width - 8 * (words - 1))) - 1 if width % 8 else 0
    template[-1] &= np.uint64(tail or 2**64 - 1)
    return _Layout(words, template, fields, tail, width, end - o, poses, tuple(text))


#: At most this many different layouts per connection and group (say, frame ids that change).
_MAX_LAYOUTS = 16


class _Batch(NamedTuple):
    """The messages of one connection in one group of chunks, decoded, in index order."""

    times: NDArray[np.int64]
    stamps: NDArray[np.int64] | None  # None: unstamped (the stamp is the record time)
    runs: list[NDArray[Any]]  # per run of the codec: (m, k) values
    poses: list[tuple[NDArray[np.int64], NDArray[np.float64]]]  # PoseArray: (rows, (m, k, 3))
    text: Callable[[int], tuple[str, ...]]  # the frame ids of message i
    layouts: list[_Layout]


def _matching(
    buf: NDArray[np.uint8], o: NDArray[np.int64], rtime: NDArray[np.uint64], lay: _Layout
) -> tuple[NDArray[np.bool_] | None, NDArray[np.int64] | None]:
    """Which records at ``o`` have the layout ``lay`` (None: all), and their header stamps.

    Also checks that the record times are those of the index (rosbags asserts it).
    """
    _need(int(o.max()) + 8 * lay.words <= buf.size)
    prefix = _gather(buf, o, np.dtype(f"V{8 * lay.words}"))
    var = prefix.view(lay.fields)
    in_time = var["rtime"] == rtime
    var["rtime"] = 0
    stamps = None
    if "sec" in lay.fields.names:
        stamps = var["sec"].astype(np.int64) * _NS + var["nsec"]
        var["seq"] = 0
        var["stamp"] = 0
    words = prefix.view("<u8").reshape(len(o), lay.words)
    if lay.tail:
        words[:, -1] &= np.uint64(lay.tail)
    same = words == lay.template
    if same.all():
        _need_all(in_time)
        return None, stamps
    match = same.all(axis=1)
    _need_all(in_time[match])
    return match, stamps


def _decode_batch(
    buf: NDArray[np.uint8],
    off: NDArray[np.int64],
    rtime: NDArray[np.uint64],
    limit: NDArray[np.int64] | int,
    conn_id: int,
    codec: _FastCodec,
    known: list[_Layout],
) -> _Batch:
    """Decode the messages of one connection in a group of chunks.

    ``off`` are the positions of their records in ``buf``, ``rtime`` their index times
    (``sec | nsec << 32``), ``limit`` the end of each one's chunk, ``known`` the layouts of the
    connection seen so far. The messages are taken layout by layout: the first message that
    matches none gives the next layout.
    """
    n = len(off)
    _need(int(off.max()) + 8 <= buf.size)
    parts = []  # (rows or None for all, layout, record positions, chunk ends, stamps)
    rows: NDArray[np.int64] | None = None  # the messages not yet decoded (None: all)
    candidates = list(known)
    for _ in range(_MAX_LAYOUTS):
        o = off if rows is None else off[rows]
        r = rtime if rows is None else rtime[rows]
        lim = limit if rows is None or isinstance(limit, int) else limit[rows]
        if candidates:
            lay = candidates.pop(0)
        else:
            lay = _layout(buf, int(o[0]), int(lim if isinstance(lim, int) else lim[0]), conn_id, codec)
        match, stamps = _matching(buf, o, r, lay)
        if match is None:
            parts.append((rows, lay, o, lim, stamps))
            break
        if match.any():
            idx = np.flatnonzero(match)
            parts.append((idx if rows is None else rows[idx], lay, o[idx],
                          lim if isinstance(lim, int) else lim[idx],
                          None if stamps is None else stamps[idx]))  # fmt: skip
        elif all(lay is not k for k in known):
            raise _Surprise  # pragma: no cover - a layout matches the record it was taken from
        rest = np.flatnonzero(~match)
        rows = rest if rows is None else rows[rest]
    else:
        raise _Surprise  # the layout does not repeat: rosbags decodes this topic

    times = _rtime_ns(rtime)
    layouts = [lay for _, lay, _, _, _ in parts]
    poses = []
    if len(parts) == 1:  # the usual case: one layout
        _, lay, _, _, stamps = parts[0]
        _need_all(off + lay.size <= limit)
        runs = _values(buf, off + lay.block, codec)
        if lay.poses:
            poses.append((np.arange(n), _positions(buf, off + lay.block, lay.poses)))
        return _Batch(times, stamps, runs, poses, lambda i: lay.text, layouts)
    stamps = np.empty(n, np.int64) if codec.stamped else None
    runs = [np.empty((n, len(names)), dtype) for _, names, dtype in codec.runs]
    which = np.empty(n, np.int64)
    for k, (sel, lay, o, lim, stamp) in enumerate(parts):
        _need_all(o + lay.size <= lim)
        which[sel] = k
        if stamps is not None:
            stamps[sel] = stamp
        for run, values in zip(runs, _values(buf, o + lay.block, codec), strict=True):
            run[sel] = values
        if lay.poses:
            poses.append((sel, _positions(buf, o + lay.block, lay.poses)))
    return _Batch(times, stamps, runs, poses, lambda i: parts[int(which[i])][1].text, layouts)


def _rtime_ns(rtime: NDArray[np.uint64]) -> NDArray[np.int64]:
    """ROS1 times (``u32 sec | u32 nsec << 32``) → int64 ns."""
    return (rtime & 0xFFFFFFFF).astype(np.int64) * _NS + (rtime >> 32).astype(np.int64)


def _values(buf: NDArray[np.uint8], pos: NDArray[np.int64], codec: _FastCodec) -> list[NDArray[Any]]:
    """The table's values from the fixed blocks at ``pos``: one (m, k) gather per run of fields."""
    out = []
    for offset, names, dtype in codec.runs:
        size = np.dtype(dtype).itemsize * len(names)
        out.append(_gather(buf, pos + offset, np.dtype(f"V{size}")).view(dtype).reshape(len(pos), len(names)))
    return out


def _positions(buf: NDArray[np.uint8], pos: NDArray[np.int64], k: int) -> NDArray[np.float64]:
    """The positions (m, k, 3) of the k poses (geometry_msgs/Pose, 56 bytes each) at ``pos``."""
    block = _gather(buf, pos, np.dtype(f"V{56 * k}"))
    return block.view("<f8").reshape(len(pos), k, 7)[:, :, :3].copy()


class _FastTable:
    """The arrays of one topic, allocated up front from the chunk infos' message counts.

    The values of each run of fields (say Odometry's pose) are one (n, k) array; the table's
    columns are views of them.
    """

    def __init__(self, topic: str, msgtype: str, conns: list[_R1Conn], n: int) -> None:
        self.topic, self.msgtype, self.n = topic, msgtype, n
        self.codec = _FAST_CODECS[msgtype]
        self.rank = {c.id: c.rank for c in conns}
        self.layouts: dict[int, list[_Layout]] = {c.id: [] for c in conns}
        self.times = np.empty(n, np.int64)
        self.stamps = np.empty(n, np.int64)
        self.runs = [np.empty((n, len(names)), dtype) for _, names, dtype in self.codec.runs]
        self.ranks = np.empty(n, np.int32) if len(conns) > 1 else None
        self.poses: list[tuple[NDArray[np.int64], NDArray[np.float64]]] = []
        self.fill = 0
        self.first: tuple[int, int, int] | None = None  # (time, rank, row) of the first message
        self.frame_id = self.child_frame_id = ""
        self.failed = False

    def reserve(self, m: int) -> int:
        """Rows for ``m`` more messages (main thread): the first row; raises :class:`_Surprise`
        if the index data hold more messages than the chunk infos said."""
        lo = self.fill
        self.fill += m
        _need(self.fill <= self.n)
        return lo

    def store(self, conn_id: int, lo: int, b: _Batch) -> tuple[tuple[int, int, int], tuple[str, ...]]:
        """Write a batch into its rows (a worker thread; batches have disjoint rows). Returns the
        (time, rank, row) key and the frame ids of the batch's first message in rosbags' order."""
        hi = lo + len(b.times)
        self.times[lo:hi] = b.times
        self.stamps[lo:hi] = b.times if b.stamps is None else b.stamps
        for run, values in zip(self.runs, b.runs, strict=True):
            run[lo:hi] = values
        self.poses.extend([(rows + lo, xyz) for rows, xyz in b.poses])  # list.extend: atomic under the GIL
        rank = self.rank[conn_id]
        if self.ranks is not None:
            self.ranks[lo:hi] = rank
        i = int(np.argmin(b.times))
        return (int(b.times[i]), rank, lo + i), b.text(i)

    def note(self, conn_id: int, key: tuple[int, int, int], text: tuple[str, ...], layouts: list[_Layout]) -> None:
        """Take a stored batch's first message and layouts into account (main thread)."""
        if self.first is None or key < self.first:
            self.first = key
            self.frame_id = text[0] if text else ""
            self.child_frame_id = text[1] if len(text) > 1 else ""
        known = self.layouts[conn_id]
        used = {id(lay) for lay in layouts}
        known[:] = (layouts + [lay for lay in known if id(lay) not in used])[:_MAX_LAYOUTS]

    def frame(self, bag_name: str) -> pd.DataFrame:
        """The table; rows in rosbags' order (by time; equal times by connection, then bag order)."""
        _need(self.fill == self.n)  # the index data agree with the chunk infos
        order = None
        if self.ranks is not None:
            order = np.lexsort((self.ranks, self.times))  # stable: bag order within a connection
            if np.array_equal(order, np.arange(self.n)):
                order = None
        elif np.any(self.times[1:] < self.times[:-1]):
            order = np.argsort(self.times, kind="stable")
        runs = self.runs if order is None else [run[order] for run in self.runs]
        data: dict[str, Any] = {"stamp_ns": self.stamps, "time_ns": self.times}
        for (_, names, _), run in zip(self.codec.runs, runs, strict=True):
            data.update(zip(names, run.T, strict=True))
        attrs: dict[str, Any] = {"bag": bag_name, "topic": self.topic, "msgtype": self.msgtype,
                                 "frame_id": self.frame_id, "child_frame_id": self.child_frame_id}  # fmt: skip
        if self.codec.block < 0:  # PoseArray: NaN-padded to the largest pose count
            k = max((xyz.shape[1] for _, xyz in self.poses), default=0)
            block = np.full((3 * k, self.n), np.nan)
            for rows, xyz in self.poses:
                block[: 3 * xyz.shape[1], rows] = xyz.reshape(len(rows), -1).T
            data.update(zip(columns(self.msgtype, k)[2:], block if order is None else block[:, order], strict=True))
            attrs["n_poses"] = k
        if order is not None:
            data["stamp_ns"], data["time_ns"] = self.stamps[order], self.times[order]
        self.times = self.stamps = self.runs = self.poses = None  # type: ignore[assignment]
        df = pd.DataFrame(data, copy=False)
        df.attrs.update(attrs)
        return df


def _worker_count() -> int:
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    return max(1, min(FAST_THREADS, cpus))


class _ChunkLayout(NamedTuple):
    compression: str
    data: int  # file position of the chunk's (compressed) data
    dlen: int  # its length in the file
    size: int  # its decompressed length
    entries: list[tuple[int, NDArray[Any]]]  # the wanted connections' index entries


def _read_into(fd: int, view: memoryview, pos: int) -> None:
    """Fill ``view`` with the file's bytes at ``pos`` (``os.preadv``: thread-safe, no GIL)."""
    while len(view):
        got = os.preadv(fd, [view], pos)
        _need(got > 0)
        view, pos = view[got:], pos + got


def _fill(fd: int, dst: memoryview, compression: str, pos: int, size: int) -> None:
    """Read a chunk's data (``size`` bytes at ``pos``) and decompress it into ``dst``."""
    if compression == "none":
        _read_into(fd, dst, pos)
        return
    data = os.pread(fd, size, pos)
    _need(len(data) == size)
    out = _DECOMPRESS[compression](data)
    _need(len(out) == len(dst))  # the chunk header's uncompressed size
    dst[:] = out


def _chunk_layout(fd: int, chunk: _R1Chunk, wanted: Any) -> _ChunkLayout:
    """Read the chunk record header at ``chunk.pos`` and the index data records after its data."""
    head = os.pread(fd, min(4096, chunk.end - chunk.pos), chunk.pos)
    _need(len(head) >= 4)
    (hlen,) = struct.unpack_from("<I", head, 0)
    if 8 + hlen > len(head):
        head = os.pread(fd, 8 + hlen, chunk.pos)
    _need(len(head) >= 8 + hlen)
    fields = _fields(head, 4, 4 + hlen)
    _need(_field_int(fields, "op", "<B") == _OP_CHUNK)
    compression = _field_str(fields, "compression")
    _need(compression == "none" or compression in _DECOMPRESS)
    size = _field_int(fields, "size", "<I")
    (dlen,) = struct.unpack_from("<I", head, 4 + hlen)
    data = chunk.pos + 8 + hlen
    _need(data + dlen <= chunk.end and (compression != "none" or dlen == size))
    tail = os.pread(fd, chunk.end - data - dlen, data + dlen)
    _need(len(tail) == chunk.end - data - dlen)
    pos, entries = 0, []
    for _ in range(len(chunk.counts)):
        f, a, b = _record(tail, pos, _OP_INDEXDATA)
        _need(_field_int(f, "ver", "<I") == 1)
        conn, count = _field_int(f, "conn", "<I"), _field_int(f, "count", "<I")
        _need(b - a == 12 * count)
        if conn in wanted and count:
            entries.append((conn, np.frombuffer(tail, _INDEX_ENTRY, count, a)))
        pos = b
    return _ChunkLayout(compression, data, dlen, size, entries)


class _Job(NamedTuple):
    """One connection's messages in a group: their table and first row there, their chunks."""

    conn: int
    table: _FastTable
    lo: int
    pieces: list[tuple[int, int, NDArray[Any]]]  # (chunk start, chunk end in the group buffer, entries)


_Note = tuple[_Job, "tuple[tuple[int, int, int], tuple[str, ...], list[_Layout]] | _Surprise"]


def _mapped_span(members: list[tuple[int, _ChunkLayout]], size: int) -> tuple[int, int] | None:
    """The file span to map for a group of uncompressed chunks (None: read them instead)."""
    if any(layout.compression != "none" for _, layout in members):
        return None
    start, end = members[0][1].data, members[-1][1].data + members[-1][1].size + 8  # + 8: whole words
    ordered = all(a[1].data + a[1].size <= b[1].data for a, b in itertools.pairwise(members))
    if not ordered or end > size or end - start > 2 * FAST_GROUP_BYTES:
        return None
    return start, end


def _group_buffer(
    fd: int, given: str, members: list[tuple[int, _ChunkLayout]], span: tuple[int, int] | None
) -> NDArray[np.uint8]:
    """The group's chunks side by side: mapped from the file (``span``: uncompressed chunks at
    their places in that span; no copy, the mapping goes away with the array) or read and
    decompressed into a new buffer, one after the other."""
    if span is not None:
        start, end = span
        base = start - start % mmap.ALLOCATIONGRANULARITY
        try:
            mapped = mmap.mmap(fd, end - base, offset=base, access=mmap.ACCESS_READ)
            return np.frombuffer(mapped, np.uint8)[start - base :]
        except (OSError, ValueError):  # a file that cannot be mapped: read it into the same places
            buf = np.empty(end - start, np.uint8)
            places = [layout.data - start for _, layout in members]
    else:
        buf = np.empty(sum(layout.size for _, layout in members) + 8, np.uint8)
        places = list(itertools.accumulate((layout.size for _, layout in members[:-1]), initial=0))
    buf[-8:] = 0  # the records' prefixes are read in whole 8-byte words
    view = memoryview(buf)
    for (pos, layout), at in zip(members, places, strict=True):
        try:
            _fill(fd, view[at : at + layout.size], layout.compression, layout.data, layout.dlen)
        except _Surprise:
            raise
        except Exception as err:  # noqa: BLE001 - whatever bz2 / lz4 / the read raise on bad data
            reason = str(err) or type(err).__name__
            raise JouError(given, "cannot read as a ROS bag (not a bag, truncated or corrupt): "
                                  f"chunk at byte {pos}: {reason}") from err  # fmt: skip
    return buf


def _group_job(
    fd: int, given: str, members: list[tuple[int, _ChunkLayout]], span: tuple[int, int] | None, jobs: list[_Job]
) -> list[_Note]:
    """Job of the pool: the group's chunks side by side in one buffer (:func:`_group_buffer`),
    then every wanted connection in it decoded straight into its table's rows."""
    buf = _group_buffer(fd, given, members, span)
    notes: list[_Note] = []
    for job in jobs:
        tab, parts = job.table, job.pieces
        if tab.failed:
            continue
        limit: NDArray[np.int64] | int
        if len(parts) == 1:
            at, end, entries = parts[0]
            off, rtime, limit = entries["offset"] + np.int64(at), entries["rtime"], end
        else:
            off = np.concatenate([e["offset"] + np.int64(at) for at, _, e in parts])
            rtime = np.concatenate([e["rtime"] for _, _, e in parts])
            limit = np.repeat([end for _, end, _ in parts], [len(e) for _, _, e in parts])
        try:
            batch = _decode_batch(buf, off, rtime, limit, job.conn, tab.codec, list(tab.layouts[job.conn]))
            notes.append((job, (*tab.store(job.conn, job.lo, batch), batch.layouts)))
        except _Surprise as err:
            notes.append((job, err))
    return notes


def _groups(
    fd: int, chunks: list[_R1Chunk], tables: dict[int, _FastTable], given: str, pool: Any
) -> Iterator[list[_Note]]:
    """Read, decompress and decode the chunks in groups of about :data:`FAST_GROUP_BYTES`
    (decompressed), in the pool's threads (the decompressors and numpy release the GIL); yield
    each group's notes, in order. At most ``workers + 1`` groups are in flight."""
    pending: deque[Any] = deque()
    members: list[tuple[int, _ChunkLayout]] = []
    total = 0
    size = os.fstat(fd).st_size

    def submit() -> None:
        pieces: dict[int, list[tuple[int, int, NDArray[Any]]]] = {}
        span = _mapped_span(members, size) if FAST_MMAP else None
        at = 0
        for _, layout in members:
            if span is not None:
                at = layout.data - span[0]
            for conn, entries in layout.entries:
                pieces.setdefault(conn, []).append((at, at + layout.size, entries))
            at += layout.size
        jobs = []
        for conn, parts in pieces.items():
            tab = tables[conn]
            if tab.failed:
                continue
            try:
                lo = tab.reserve(sum(len(e) for _, _, e in parts))
            except _Surprise:
                tab.failed = True
                continue
            jobs.append(_Job(conn, tab, lo, parts))
        pending.append(pool.submit(_group_job, fd, given, list(members), span, jobs))

    for chunk in chunks:
        layout = _chunk_layout(fd, chunk, tables)
        if members and total + layout.size > FAST_GROUP_BYTES:
            submit()
            members, total = [], 0
            while len(pending) > _worker_count():
                yield pending.popleft().result()
        members.append((chunk.pos, layout))
        total += layout.size
    if members:
        submit()
    while pending:
        yield pending.popleft().result()


def _read_fast(
    path: str | os.PathLike, index: _R1Index, specs: dict[str, str], progress: bool | None, strict: bool = False
) -> tuple[dict[str, pd.DataFrame], list[str]]:
    """Read the topics ``specs`` (topic → msgtype) with the fast path.

    Returns the tables read and the topics left for rosbags (non-standard md5sum, or a message
    that failed a check; with ``strict``, :class:`_Surprise` is raised instead). Raises
    :class:`_Surprise` when the bag's chunks are not as expected.
    """
    given, p = os.fspath(path), Path(path)
    try:
        size = p.stat().st_size
    except OSError:
        raise _Surprise from None
    tables: dict[str, _FastTable] = {}
    by_conn: dict[int, _FastTable] = {}
    slow: list[str] = []
    for topic, msgtype in specs.items():
        conns = [c for c in index.connections if c.topic == topic]
        if msgtype not in _FAST_CODECS or any(c.md5sum != _standard_md5(msgtype) for c in conns):
            if strict:
                raise _Surprise
            slow.append(topic)
            continue
        ids = {c.id for c in conns}
        n = sum(k for ch in index.chunks for cid, k in ch.counts.items() if cid in ids)
        _need(n <= size // 46)  # a message takes at least 46 bytes of record header: a damaged count
        tables[topic] = _FastTable(topic, msgtype, conns, n)
        by_conn.update(dict.fromkeys(ids, tables[topic]))
    needed = [ch for ch in index.chunks if any(cid in by_conn for cid in ch.counts)]
    _need(hasattr(os, "preadv"))
    bar = None
    if _want_progress(progress, p):
        from tqdm import tqdm

        bar = tqdm(total=sum(t.n for t in tables.values()), unit="msg", unit_scale=True, desc=p.name, file=sys.stderr)
    try:
        with p.open("rb") as fh, ThreadPoolExecutor(_worker_count(), thread_name_prefix="jou-bag") as pool:
            try:
                for notes in _groups(fh.fileno(), needed, by_conn, given, pool):
                    done = 0
                    for job, note in notes:
                        tab = job.table
                        if tab.failed:
                            continue
                        if isinstance(note, _Surprise):
                            if strict:
                                raise note
                            tab.failed = True
                            continue
                        tab.note(job.conn, *note)
                        done += sum(len(e) for _, _, e in job.pieces)
                    if bar is not None:
                        bar.update(done)
                if strict and any(t.failed for t in tables.values()):
                    raise _Surprise
            finally:
                pool.shutdown(cancel_futures=True)
    except OSError as err:
        raise _unreadable(given, err) from err
    finally:
        if bar is not None:
            bar.close()
    out: dict[str, pd.DataFrame] = {}
    for topic, tab in tables.items():
        try:
            if tab.failed:
                raise _Surprise
            out[topic] = tab.frame(p.name)
        except _Surprise:
            if strict:
                raise
            slow.append(topic)
    return out, slow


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


# --------------------------------------------------------------------------------------------
# Export: one columnar file per topic
# --------------------------------------------------------------------------------------------

#: The file formats of :func:`export_bag` and their suffixes.
EXPORT_FORMATS = {"parquet": ".parquet", "csv": ".csv"}


def export_name(topic: str) -> str:
    """The file stem of a topic's export: its name parts joined by ``_``.

    ``'/jackal_velocity_controller/odom'`` → ``'jackal_velocity_controller_odom'``.
    """
    return "_".join(part for part in topic.split("/") if part)


def export_bag(
    path: str | os.PathLike,
    out_dir: str | os.PathLike,
    topics: Iterable[str] | None = None,
    fmt: str = "parquet",
    progress: bool | None = None,
) -> list[Path]:
    """Write topics of a bag to one columnar file per topic (what bagpy's CSV export does).

    Each file holds the table of :func:`read_topics` (``stamp_ns``, ``time_ns`` as int64
    nanoseconds, then the type's columns). Parquet files (pyarrow) keep the dtypes and
    ``df.attrs`` (``pyarrow.parquet.read_table(f).to_pandas()`` gives the table back, attrs
    included); CSV files have a header line, floats in their shortest round-trip form and NaN as
    an empty field. Files are named after the topic (:func:`export_name`, e.g.
    ``jackal_velocity_controller_odom.parquet``). All files are written to temporary names
    first and renamed into place at the end, so a failure leaves none behind; existing files
    are replaced.

    Parameters
    ----------
    path : str or path-like
        The bag (as :func:`read_topics`).
    out_dir : str or path-like
        The folder to write into (created if needed).
    topics : iterable of str, optional
        The topics to export; default: every topic of a supported type (:data:`SUPPORTED_MSGTYPES`).
    fmt : {'parquet', 'csv'}
    progress : bool or None
        As :func:`read_topics`.

    Returns
    -------
    list of Path
        The files written, in the order of the topics.

    Raises
    ------
    JouError
        As :func:`read_topics`; for an unknown format, two topics with the same file name, or
        a file that cannot be written (``where`` is the file).
    """
    if fmt not in EXPORT_FORMATS:
        raise JouError(os.fspath(out_dir), f"format must be one of {', '.join(EXPORT_FORMATS)}, not {fmt!r}")
    try:
        import pyarrow as pa
        import pyarrow.csv as pa_csv
        import pyarrow.parquet as pq
    except ImportError as err:  # pragma: no cover - pyarrow is in environment.txt
        raise JouError(os.fspath(out_dir), f"exporting needs pyarrow ({err})") from err
    if topics is None:
        wanted = [t for t, mt in list_topics(path).items() if mt in SUPPORTED_MSGTYPES]
    else:
        wanted = [topics] if isinstance(topics, str) else list(dict.fromkeys(topics))
    out = Path(out_dir)
    targets: dict[str, Path] = {}
    for topic in wanted:
        stem = export_name(topic)
        target = out / f"{stem or 'root'}{EXPORT_FORMATS[fmt]}"
        clash = next((t for t, p in targets.items() if p == target), None)
        if clash is not None:
            raise JouError(str(target), f"topics {clash} and {topic} would both be written here")
        targets[topic] = target
    tables = read_topics(path, wanted, progress=progress)
    temps: list[tuple[Path, Path]] = []
    try:
        out.mkdir(parents=True, exist_ok=True)
        for topic, target in targets.items():
            df = tables.pop(topic)  # free each table once written
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=out)
            os.close(fd)
            temps.append((Path(tmp), target))
            table = pa.Table.from_pandas(df, preserve_index=False)
            meta = {**(table.schema.metadata or {}), b"jou": json.dumps(df.attrs).encode()}
            table = table.replace_schema_metadata(meta)
            del df
            if fmt == "parquet":
                pq.write_table(table, tmp)
            else:
                pa_csv.write_csv(table, tmp)
        for tmp, target in temps:
            os.replace(tmp, target)
    except (OSError, pa.ArrowException) as err:
        where = next((str(t) for tmp, t in temps[-1:]), str(out))
        raise JouError(where, f"cannot write the export: {err}") from err
    finally:
        for tmp, _ in temps:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
    return list(targets.values())


# --------------------------------------------------------------------------------------------
# Salvage: a ROS1 bag cut short (the robot's battery died) has no index at its end, so no reader
# opens it. Its complete chunks are still intact: the chunk records (op 0x05) and the index data
# records (op 0x04) after each of them, with the connection records (op 0x07) inside the chunks.
# salvage_bag scans them from the start, stops at the first incomplete or undecodable record,
# and writes a new bag of the complete chunks with a rebuilt index (connection and chunk info
# records), which every reader then opens as usual. Written by hand: rosbags has no salvage.


def _rec(fields: list[tuple[str, bytes]], data: bytes) -> bytes:
    """A ROS1 record: ``u32 header_len, (u32 len, name=value)…, u32 data_len, data``."""
    header = b"".join(struct.pack("<I", len(k) + 1 + len(v)) + k.encode() + b"=" + v for k, v in fields)
    return struct.pack("<I", len(header)) + header + struct.pack("<I", len(data)) + data


@dataclass(frozen=True)
class SalvageReport:
    """What :func:`salvage_bag` kept and lost."""

    bag: str
    size: int  # bytes of the damaged file
    kept_bytes: int  # bytes up to the end of the last complete chunk and its index records
    chunks: int
    messages: int
    last_time_ns: int | None
    reason: str  # why the scan stopped

    def __str__(self) -> str:
        last = f", the last message at t = {self.last_time_ns / 1e9:.3f} s" if self.last_time_ns else ""
        return (
            f"{self.bag}: salvaged {self.messages} messages in {self.chunks} complete chunks{last}; "
            f"lost the last {self.size - self.kept_bytes} of {self.size} bytes ({self.reason})"
        )


def salvage_bag(path: str | os.PathLike, out_path: str | os.PathLike) -> SalvageReport:
    """Write the complete chunks of a truncated or damaged ROS1 bag to a new, indexed bag.

    Raises
    ------
    JouError
        If the file is not a ROS1 bag or holds no complete chunk.
    """
    path, out_path = Path(path), Path(out_path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise JouError(str(path), "no such file") from None
    except OSError as err:
        raise JouError(str(path), f"cannot read: {err}") from err
    if raw[:13] != _ROS1_MAGIC:
        raise JouError(str(path), "not a ROS1 bag (no '#ROSBAG V2.0' line): nothing to salvage")
    try:
        _, _, pos = _record(raw, 13, _OP_BAGHEADER)
    except _Surprise:
        raise JouError(str(path), "the bag header record is damaged: nothing to salvage") from None
    conns: dict[int, bytes] = {}  # connection id → its record (as in the index)
    chunks: list[tuple[bytes, list[bytes], dict[int, list[int]]]] = []  # record, index records, times
    n_msgs, kept, last, reason = 0, pos, None, "end of file"
    while pos < len(raw):
        try:
            fields, d0, d1 = _record(raw, pos, None)
            op = _field_int(fields, "op", "<B")
            if op != _OP_CHUNK:
                reason = "reached the index" if op in (_OP_CONNECTION, _OP_CHUNKINFO) else f"unexpected record op {op}"
                break
            comp = _field_str(fields, "compression")
            data = bytes(raw[d0:d1]) if comp == "none" else _DECOMPRESS[comp](raw[d0:d1])
            counts: dict[int, int] = {}
            inner = 0
            while inner < len(data):  # the chunk's messages and the connection records inside it
                f3, _, i1 = _record(data, inner, None)
                op3, conn3 = _field_int(f3, "op", "<B"), _field_int(f3, "conn", "<I")
                if op3 == _OP_CONNECTION:
                    conns.setdefault(conn3, bytes(data[inner:i1]))
                elif op3 == _OP_MSGDATA:
                    counts[conn3] = counts.get(conn3, 0) + 1
                inner = i1
            chunk_end = d1
            idx_records, times = [], {}
            while set(times) != set(counts):  # then one index data record per connection
                f2, e0, e1 = _record(raw, chunk_end, _OP_INDEXDATA)
                conn = _field_int(f2, "conn", "<I")
                entries = np.frombuffer(raw, dtype="<u4", count=(e1 - e0) // 4, offset=e0).reshape(-1, 3)
                _need(len(entries) == counts.get(conn, -1))
                times[conn] = (entries[:, 0].astype(np.int64) * _NS + entries[:, 1]).tolist()
                idx_records.append(bytes(raw[chunk_end:e1]))
                chunk_end = e1
        except (_Surprise, KeyError, ValueError, OSError, EOFError, RuntimeError) as err:
            # bz2/lz4 raise OSError/RuntimeError/ValueError on a cut or corrupt stream
            reason = f"incomplete or damaged record at byte {pos}" + (f": {err}" if str(err) else "")
            break
        if not times or any(c not in conns for c in times):
            reason = f"chunk at byte {pos} lacks its connection records"
            break
        chunks.append((bytes(raw[pos:d1]), idx_records, times))
        n_msgs += sum(len(t) for t in times.values())
        last = max([last or 0] + [max(t) for t in times.values()])
        pos = kept = chunk_end
    if not chunks:
        raise JouError(str(path), f"no complete chunk to salvage ({reason})")
    # the new bag: magic, header (padded to 4096 bytes as rosbag does), chunks, index
    body, infos, offset = [], [], 13 + 4096
    for rec, idx, times in chunks:
        t_all = [t for ts in times.values() for t in ts]
        t0, t1 = min(t_all), max(t_all)
        info_fields = [
            ("op", bytes([_OP_CHUNKINFO])), ("ver", struct.pack("<I", 1)), ("chunk_pos", struct.pack("<Q", offset)),
            ("start_time", struct.pack("<II", t0 // _NS, t0 % _NS)), ("end_time", struct.pack("<II", t1 // _NS, t1 % _NS)),
            ("count", struct.pack("<I", len(times))),
        ]  # fmt: skip
        infos.append(_rec(info_fields, b"".join(struct.pack("<II", c, len(ts)) for c, ts in sorted(times.items()))))
        body.append(rec + b"".join(idx))
        offset += len(body[-1])
    header_fields = [("op", bytes([_OP_BAGHEADER])), ("index_pos", struct.pack("<Q", offset)),
                     ("conn_count", struct.pack("<I", len(conns))), ("chunk_count", struct.pack("<I", len(chunks)))]  # fmt: skip
    head = _rec(header_fields, b"")
    head = _rec(header_fields, b" " * (4096 - len(head)))
    with atomic_write(out_path, "wb") as fh:
        fh.write(_ROS1_MAGIC + head + b"".join(body) + b"".join(conns[c] for c in sorted(conns)) + b"".join(infos))
    return SalvageReport(path.name, len(raw), kept, len(chunks), n_msgs, last, reason)
