"""Writing ROS1 bags from stamped tables (:func:`write_bag`), atomically."""

from __future__ import annotations

import bz2
import io
import os
import struct
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import lz4.frame
import numpy as np
from numpy.typing import NDArray
from rosbags.interfaces import Connection, ConnectionExtRosbag1, MessageDefinition, MessageDefinitionFormat
from rosbags.typesys import Stores, get_typestore

if TYPE_CHECKING:
    import pandas as pd

from ...errors import JouError
from ..common import check_output, os_reason, raise_swallowed_interrupt, temporary_folder, user_umask
from .codecs import _CODECS, _Q, ACKERMANN_MSGS, NAVSAT_DEFAULTS, NMEA_SENTENCE_MSG, _Codec, _normalize_msgtype, _supported_text, columns
from .common import _NS
from .fast import _FAST_CODECS

_ROS1_TIME_MAX_NS = 2**32 * _NS  # ROS1 time is (uint32 sec, uint32 nsec)

# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


@cache
def _ros1_typestore() -> Any:
    from rosbags.typesys import get_types_from_msg

    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg(NMEA_SENTENCE_MSG, "nmea_msgs/msg/Sentence"))
    for name, text in ACKERMANN_MSGS.items():
        ts.register(get_types_from_msg(text, name))
    return ts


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
    if msgtype == "geometry_msgs/msg/TransformStamped":
        tf = T["geometry_msgs/msg/Transform"](vec(), T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0))
        return T[msgtype](header, child_frame_id, tf)
    if msgtype == "geometry_msgs/msg/PoseStamped":
        return T[msgtype](header, pose())
    if msgtype == "geometry_msgs/msg/PoseArray":
        return T[msgtype](header, [])
    if msgtype == "geometry_msgs/msg/PointStamped":
        return T[msgtype](header, T["geometry_msgs/msg/Point"](0.0, 0.0, 0.0))
    if msgtype == "nmea_msgs/msg/Sentence":
        return T[msgtype](header, "")
    if msgtype == "ackermann_msgs/msg/AckermannDriveStamped":
        return T[msgtype](header, T["ackermann_msgs/msg/AckermannDrive"](0.0, 0.0, 0.0, 0.0, 0.0))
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


def _no_encode(m: Any, r: list[float]) -> None:
    """nmea_msgs/Sentence has no float values (its text is written by :func:`_text_records`)."""


def _texts(where: str, df: pd.DataFrame) -> list[str]:
    """The ``sentence`` column of an nmea_msgs/Sentence table, as strings."""
    if "sentence" not in df.columns:
        raise JouError(where, "missing column(s) sentence for nmea_msgs/msg/Sentence")
    texts = df["sentence"].tolist()
    if not all(isinstance(t, str) for t in texts):
        raise JouError(where, "column sentence must hold strings")
    return texts


#: NavSatFix's integer columns: their ranges and types, checked before writing.
_INT_RANGES = {"status": (-128, 127, "int8"), "service": (0, 65535, "uint16"), "covariance_type": (0, 255, "uint8")}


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
    message: Any  # the template, mutated per row (PoseArray) or serialized once (the others)
    encode: Callable[[Any, list[float]], None]
    stamped: bool
    stamps: NDArray[np.int64]
    times: NDArray[np.int64]
    values: NDArray[np.float64]
    texts: list[str] | None = None  # nmea_msgs/Sentence: the sentences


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
    if codec.text:  # nmea_msgs/Sentence: the text column, checked by _texts
        names = []
    elif codec.encode is None:  # PoseArray: x1 y1 z1 … as long as they go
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
        elif mt == "sensor_msgs/msg/NavSatFix" and name in NAVSAT_DEFAULTS:
            values[:, j] = NAVSAT_DEFAULTS[name]
        else:
            missing.append(name)
    if missing:
        raise JouError(where, f"missing column(s) {' '.join(missing)} for {mt}")
    for name, (lo, hi, what) in _INT_RANGES.items():
        if name in names:
            v = values[:, names.index(name)]
            if not np.all(np.isfinite(v) & (v == np.round(v)) & (v >= lo) & (v <= hi)):
                raise JouError(where, f"column {name} must hold {what} values (NavSatFix)")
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

    check_output(given)
    with temporary_folder(path, given) as tmpdir:  # removed on any failure or interrupt
        tmp = tmpdir / path.name
        try:
            plans: list[_Plan] = []
            for k, (topic, mt, codec, stamps, times, values, attrs) in enumerate(prepared):
                frame_id = str(attrs.get("frame_id") or "")
                child = str(attrs.get("child_frame_id") or "")
                msgdef, md5sum = ts.generate_msgdef(mt)
                conn = Connection(k, topic, mt, MessageDefinition(MessageDefinitionFormat.MSG, msgdef), md5sum, -1,
                                  ConnectionExtRosbag1(None, None), None)  # fmt: skip
                encode = codec.encode or (_pose_array_encoder(ts) if not codec.text else _no_encode)
                msg = _template(ts, mt, frame_id, child)
                if codec.stamped and len(stamps) and stamps.max() >= 2**31 * _NS:
                    raise JouError(f"{path.name}: {topic}", "column stamp_ns is beyond the header stamp's range (2**31 s)")
                texts = _texts(f"{path.name}: {topic}", topics[topic][1]) if codec.text else None
                plans.append(_Plan(conn, mt, msg, encode, codec.stamped, stamps, times, values, texts))
            with tmp.open("xb") as fh:
                _write_ros1(fh, ts, plans, compression)
            raise_swallowed_interrupt()
            os.chmod(tmp, 0o666 & ~user_umask())
            os.replace(tmp, path)
        except OSError as err:
            raise JouError(given, f"cannot write the bag: {os_reason(err)}") from err


# --------------------------------------------------------------------------------------------
# The ROS1 file: the bytes rosbags' Writer writes, the messages serialized with numpy
# --------------------------------------------------------------------------------------------
#
# rosbags' ``Writer`` takes one message at a time (``serialize_ros1`` and ``Writer.write``: 90 % of
# what ``jou simulate`` spends). Here every message of a topic is one row of a fixed-size record
# array — the record header (op, conn, time), the data length, then the message: its template
# serialized once by rosbags, seq, stamp and the values written at their fixed offsets (the fast
# reader's layout, :data:`.fast._FAST_CODECS`) — and the records are placed into the chunks in
# record-time order with numpy. PoseArray, whose messages differ in length, is serialized message
# by message as before. Chunks close where rosbags closes them (after the record that takes the
# chunk past ``CHUNK_THRESHOLD``), the first chunk starting with the connection records; the small
# records (bag header, chunk headers, index data, connections, chunk infos) are rosbags' own
# ``Header``. ``tests/test_bags.py`` compares the bytes with rosbags' Writer fed message by message.

#: rosbags' ``Writer.chunk_threshold``.
CHUNK_THRESHOLD = 1 << 20

_RECORD_HEAD = 46  # u32 38, (u32 4, "op=" 0x02), (u32 9, "conn=" u32), (u32 13, "time=" u32 u32), u32 length


def _record_prefix(conn_id: int, length: int) -> bytes:
    """A message data record's header (time zero) and data length, as rosbags writes them."""
    head = struct.pack("<I", 4) + b"op=\x02" + struct.pack("<I", 9) + b"conn=" + struct.pack("<I", conn_id)
    head += struct.pack("<I", 13) + b"time=" + bytes(8)
    return struct.pack("<I", len(head)) + head + struct.pack("<I", length)


def _records(ts: Any, plan: _Plan) -> list[tuple[NDArray[np.int64], NDArray[np.uint8]]]:
    """Every message record of a topic, as (rows, (m, size) array of their records) parts: one
    part, or (PoseArray) one per pose count."""
    n = len(plan.times)
    if plan.msgtype == "geometry_msgs/msg/PoseArray":  # x1 y1 z1 …: trailing all-NaN triplets are padding
        nan = np.isnan(plan.values.reshape(n, plan.values.shape[1] // 3, 3)).all(axis=2)
        k = nan.shape[1] - np.argmin(nan[:, ::-1], axis=1) if nan.shape[1] else np.zeros(n, np.int64)
        k[nan.all(axis=1)] = 0
        parts = []
        for count in np.unique(k):
            rows = np.flatnonzero(k == count)
            plan.encode(plan.message, [0.0] * (3 * int(count)))  # the template of `count` identity poses
            offsets = [(56 * i, (f"x{i + 1}", f"y{i + 1}", f"z{i + 1}"), "<f8") for i in range(int(count))]
            parts.append((rows, _fixed_records(ts, plan, rows, 56 * int(count), offsets, columns(plan.msgtype, int(count))[2:])))
        return parts
    if plan.texts is not None:
        return _text_records(ts, plan)
    block, runs = _WRITE_ONLY_LAYOUTS.get(plan.msgtype) or (_FAST_CODECS[plan.msgtype].block, _FAST_CODECS[plan.msgtype].runs)
    return [(np.arange(n), _fixed_records(ts, plan, None, block, runs, list(_CODECS[plan.msgtype].columns)))]


#: The serialized layout of the types the fast reader does not read (the bag's own definitions are read
#: by rosbags): after the header, AckermannDrive's five float32.
_WRITE_ONLY_LAYOUTS = {"ackermann_msgs/msg/AckermannDriveStamped": (20, ((0, ("steering_angle", "steering_angle_velocity", "speed",
                                                                                "acceleration", "jerk"), "<f4"),))}  # fmt: skip


def _text_records(ts: Any, plan: _Plan) -> list[tuple[NDArray[np.int64], NDArray[np.uint8]]]:
    """The records of a topic of strings (nmea_msgs/Sentence), serialized message by message by
    rosbags and grouped by record length (one part per length)."""
    by_size: dict[int, tuple[list[int], list[bytes]]] = {}
    msg = plan.message
    for i, text in enumerate(plan.texts or []):
        msg.header.seq = i
        msg.header.stamp.sec, msg.header.stamp.nanosec = (int(v) for v in divmod(int(plan.stamps[i]), _NS))
        msg.sentence = text
        data = bytes(ts.serialize_ros1(msg, plan.msgtype))
        sec, nsec = divmod(int(plan.times[i]), _NS)
        prefix = bytearray(_record_prefix(plan.connection.id, len(data)))
        prefix[34:42] = struct.pack("<II", sec, nsec)
        rows, recs = by_size.setdefault(len(prefix) + len(data), ([], []))
        rows.append(i)
        recs.append(bytes(prefix) + data)
    return [(np.array(rows, np.int64), np.frombuffer(b"".join(recs), np.uint8).reshape(len(rows), size))
            for size, (rows, recs) in sorted(by_size.items())]  # fmt: skip


def _fixed_records(
    ts: Any, plan: _Plan, rows: NDArray[np.int64] | None, block: int, runs: Any, names: list[str]
) -> NDArray[np.uint8]:
    """The records of the messages ``rows`` (None: all) of one length: the template serialized
    once, then the record times, seq, stamp and the values of ``runs`` (offset in the final
    ``block`` bytes of the message, columns, dtype) written at their places."""
    template = bytes(ts.serialize_ros1(plan.message, plan.msgtype))
    size = _RECORD_HEAD + len(template)
    seq = np.arange(len(plan.times)) if rows is None else rows
    times = plan.times if rows is None else plan.times[rows]
    rec = np.empty((len(seq), size), np.uint8)
    rec[:] = np.frombuffer(_record_prefix(plan.connection.id, len(template)) + template, np.uint8)
    at = size - block  # the fixed block ends the message
    fields = [("sec", 34, "<u4"), ("nsec", 38, "<u4")]
    if plan.stamped:
        fields += [("seq", _RECORD_HEAD, "<u4"), ("ssec", _RECORD_HEAD + 4, "<i4"), ("snsec", _RECORD_HEAD + 8, "<u4")]
    fields += [(f"run{j}", at + off, (dtype, (len(cols),))) for j, (off, cols, dtype) in enumerate(runs)]
    view = rec.view(np.dtype({"names": [f[0] for f in fields], "formats": [f[2] for f in fields],
                              "offsets": [f[1] for f in fields], "itemsize": size}))[:, 0]  # fmt: skip
    view["sec"], view["nsec"] = np.divmod(times, _NS)
    if plan.stamped:
        view["seq"] = seq
        view["ssec"], view["snsec"] = np.divmod(plan.stamps if rows is None else plan.stamps[rows], _NS)
    values_all = plan.values if rows is None else plan.values[rows]
    for j, (_, cols, dtype) in enumerate(runs):
        values = values_all[:, [names.index(c) for c in cols]]
        view[f"run{j}"] = values if dtype in ("<f8", "<f4") else values.astype(np.int64).astype(dtype)  # status: int()
    return rec


def _write_ros1(fh: Any, ts: Any, plans: list[_Plan], compression: str | None) -> None:
    """The bag file of rosbags' ``Writer`` (one connection per plan, added before any message)."""
    from rosbags.rosbag1.reader import RecordType
    from rosbags.rosbag1.writer import Header, Writer

    compressor: Callable[[bytes], bytes] = {None: bytes, "bz2": lambda x: bz2.compress(x, 9),
                                            "lz4": lambda x: lz4.frame.compress(x, 0)}[compression]  # fmt: skip
    fh.write(b"#ROSBAG V2.0\n")
    _bag_header(fh, Header, RecordType, 0, 0, 0)
    first = io.BytesIO()
    for plan in plans:
        Writer.write_connection(plan.connection, first)
    chunks = _write_interleaved(fh, ts, plans, first.getvalue(), compressor, compression or "none", Header, RecordType)
    index_pos = fh.tell()
    for plan in plans:
        Writer.write_connection(plan.connection, fh)
    for pos, start, end, counts in chunks:
        header = Header()
        header.set_uint32("ver", 1)
        header.set_uint64("chunk_pos", pos)
        header.set_time("start_time", start)
        header.set_time("end_time", end)
        header.set_uint32("count", len(counts))
        header.write(fh, RecordType.CHUNK_INFO)
        fh.write(struct.pack("<I", 8 * len(counts)) + b"".join(struct.pack("<II", c, k) for c, k in counts))
    fh.seek(13)
    _bag_header(fh, Header, RecordType, index_pos, len(plans), len(chunks))


def _bag_header(fh: Any, Header: Any, RecordType: Any, index_pos: int, conns: int, chunks: int) -> None:
    header = Header()
    header.set_uint64("index_pos", index_pos)
    header.set_uint32("conn_count", conns)
    header.set_uint32("chunk_count", chunks)
    size = header.write(fh, RecordType.BAGHEADER)
    fh.write(struct.pack("<I", 4096 - 4 - size) + b" " * (4096 - 4 - size))


def _write_interleaved(
    fh: Any, ts: Any, plans: list[_Plan], first: bytes, compressor: Callable[[bytes], bytes], compression: str,
    Header: Any, RecordType: Any,
) -> list[tuple[int, int, int, list[tuple[int, int]]]]:
    """Write all rows of all topics in record-time order (stable: topic, then row order), in
    chunks; return each chunk's (position, first and last time, (connection, count) pairs)."""
    records = [_records(ts, p) for p in plans]
    times = np.concatenate([p.times for p in plans]) if plans else np.empty(0, np.int64)
    which = np.concatenate([np.full(len(p.times), k, dtype=np.int64) for k, p in enumerate(plans)]) if plans else times
    row = np.concatenate([np.arange(len(p.times), dtype=np.int64) for p in plans]) if plans else times
    order = np.argsort(times, kind="stable")
    times, which, row = times[order], which[order], row[order]
    size_of = [np.empty(len(p.times), np.int64) for p in plans]  # per topic and row: its record's size
    part_of = [np.empty(len(p.times), np.int64) for p in plans]  # and the part holding it
    place = [np.empty(len(p.times), np.int64) for p in plans]  # and its place in the part
    for k, parts in enumerate(records):
        for j, (rows, rec) in enumerate(parts):
            size_of[k][rows], part_of[k][rows], place[k][rows] = rec.shape[1], j, np.arange(len(rows))
    sizes = np.empty(len(order), np.int64)
    for k in range(len(plans)):
        mine = which == k
        sizes[mine] = size_of[k][row[mine]]
    ends = np.cumsum(sizes)  # where each record ends in the stream of records
    chunks = []
    a, base, done = 0, len(first), 0
    while a < len(order) or (a == 0 and base):
        # rosbags closes a chunk after the record that takes it past the threshold
        b = min(max(int(np.searchsorted(ends, CHUNK_THRESHOLD - base + done, side="right")), a) + 1, len(order))
        buf = np.empty(base + int(ends[b - 1] - done if b else 0), np.uint8)
        buf[:base] = np.frombuffer(first[:base], np.uint8)
        at = base + ends[a:b] - sizes[a:b] - done  # each record's offset in the chunk
        w, r = which[a:b], row[a:b]
        for k, parts in enumerate(records):
            mine = np.flatnonzero(w == k)
            for j, (_, rec) in enumerate(parts):
                these = mine[part_of[k][r[mine]] == j] if len(parts) > 1 else mine
                if not len(these):
                    continue
                size = rec.shape[1]
                windows = np.ndarray((buf.size - size + 1,), np.dtype(f"V{size}"), buffer=buf, strides=(1,))
                windows[at[these]] = rec.view(f"V{size}")[place[k][r[these]], 0]
        pos = fh.tell()
        header = Header()
        header.set_string("compression", compression)
        header.set_uint32("size", buf.size)
        header.write(fh, RecordType.CHUNK)
        data = compressor(buf.data)
        fh.write(struct.pack("<I", len(data)))
        fh.write(data)
        conns = [int(c) for c in w[np.sort(np.unique(w, return_index=True)[1])]]  # in order of first record
        counts = []
        for c in conns:
            mine = w == c
            header = Header()
            header.set_uint32("ver", 1)
            header.set_uint32("conn", c)
            header.set_uint32("count", int(mine.sum()))
            header.write(fh, RecordType.IDXDATA)
            entries = np.empty(int(mine.sum()), np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("offset", "<u4")]))
            entries["sec"], entries["nsec"] = np.divmod(times[a:b][mine], _NS)
            entries["offset"] = at[mine]
            fh.write(struct.pack("<I", 12 * len(entries)) + entries.tobytes())
            counts.append((c, len(entries)))
        t = times[a:b]
        chunks.append((pos, int(t.min()) if len(t) else 0, int(t.max()) if len(t) else 0, counts))
        done = int(ends[b - 1]) if b else 0
        a, base = b, 0
    return chunks
