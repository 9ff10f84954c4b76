"""The fast ROS1 reader's decoding: the messages of one connection in a group of chunks at once.

Each supported message type is a :class:`_FastCodec`, its serialized layout; a record's *layout*
(:class:`_Layout`) is taken from one record and checked on all others, so that the values sit at
fixed offsets and are gathered with numpy (:func:`_decode_batch`). Used by :mod:`.fast`, which reads
the bag's index and streams its chunks.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .codecs import _Q, _TWIST, NAVSAT_COV
from .common import _NS
from .records import _OP_MSGDATA, _need, _need_all, _Surprise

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
    # child_frame_id, then Transform: translation 24 + rotation 32
    "geometry_msgs/msg/TransformStamped": _FastCodec(True, 2, 56, (_run(0, ("x", "y", "z", *_Q)),)),
    "geometry_msgs/msg/PoseArray": _FastCodec(True, 1, -1, ()),  # u32 count, count × Pose (56 bytes)
    # NavSatStatus (i8 status, u16 service), latitude, longitude, altitude, covariance 72, u8 type
    "sensor_msgs/msg/NavSatFix": _FastCodec(True, 1, 100, (
        _run(3, ("latitude", "longitude", "altitude", *NAVSAT_COV)), _run(0, ("status",), "i1"),
        _run(1, ("service",), "<u2"), _run(99, ("covariance_type",), "u1"),
    )),  # fmt: skip
    "geometry_msgs/msg/PointStamped": _FastCodec(True, 1, 24, (_run(0, ("x", "y", "z")),)),
    # nmea_msgs/Sentence (a string of its own length per message) is read by rosbags
}

def _block(fields: Iterable[tuple[str, int, str]], itemsize: int) -> np.dtype:
    """A structured dtype of ``(name, offset, format)`` fields and ``itemsize`` bytes."""
    names, offsets, formats = zip(*fields, strict=True)
    return np.dtype({"names": list(names), "formats": list(formats), "offsets": list(offsets), "itemsize": itemsize})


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
