"""The fast ROS1 reader's decoding: the messages of one connection in a group of chunks at once.

Each supported message type is a :class:`_FastCodec`, its serialized layout; a record's *layout*
(:class:`_Layout`) is taken from one record and checked on all others, so that the values sit at
fixed offsets and are gathered with numpy (:func:`_decode_batch`). Used by :mod:`.fast`, which reads
the bag's index and streams its chunks.
"""

from __future__ import annotations

import itertools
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


class _Span(NamedTuple):
    """Bytes ``start…end`` of a record, gathered at once, and the codec's runs of values in them."""

    start: int
    end: int
    runs: tuple[tuple[int, int], ...]  # (run index in the codec, its offset in the span)


#: Runs of values at most this many bytes apart (and from the prefix) are gathered as one span:
#: an extra byte or cache line copied costs less than another pass over the records.
_SPAN_GAP = 64


def _spans(words: int, block: int, codec: _FastCodec) -> tuple[_Span, ...]:
    """The spans of a record of ``words`` prefix words and its fixed block at ``block``."""
    runs = sorted((block + offset, block + offset + np.dtype(dtype).itemsize * len(names), k)
                  for k, (offset, names, dtype) in enumerate(codec.runs))  # fmt: skip
    spans = [[0, 8 * words, []]]
    for start, end, k in runs:
        if start - spans[-1][1] > _SPAN_GAP:
            spans.append([start, end, []])
        spans[-1][1] = max(spans[-1][1], end)
        spans[-1][2].append((k, start))
    return tuple(_Span(a, b, tuple((k, at - a) for k, at in found)) for a, b, found in spans)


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
    spans: tuple[_Span, ...]  # the bytes gathered of each record: the prefix's span first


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
    return _Layout(words, template, fields, tail, width, end - o, poses, tuple(text), _spans(words, width, codec))


#: At most this many different layouts per connection and group (say, frame ids that change).
_MAX_LAYOUTS = 16


class _Rows(NamedTuple):
    """Where a batch is decoded to: views of its rows in the table's arrays."""

    times: NDArray[np.int64]
    stamps: NDArray[np.int64]
    runs: list[NDArray[Any]]  # per run of the codec: (k, m), a row per column


class _Batch(NamedTuple):
    """What a decoded batch leaves beside its rows: PoseArray's positions, the frame ids, the layouts."""

    poses: list[tuple[NDArray[np.int64], NDArray[np.float64]]]  # PoseArray: (rows, (m, k, 3))
    text: Callable[[int], tuple[str, ...]]  # the frame ids of message i
    layouts: list[_Layout]


#: Records decoded per numpy call, at most: the temporary arrays of a call stay a few MB. Fewer
#: per call hand the GIL between the two reading threads more often: a 1-h bag read in-process
#: took 0.35 s with 1024 (1.3× the CPU time of one thread, for no gain) and 0.23 s with 16384
#: (one thread: 0.33 s), when the machine had both its cores free; in a fresh process, with
#: one core free, the two were alike (0.45 s of CPU time either way).
_ROWS = 16384


def _decode_rows(
    buf: NDArray[np.uint8], o: NDArray[np.int64], rtime: NDArray[np.uint64], lay: _Layout, codec: _FastCodec,
    rows: _Rows, at: slice | NDArray[np.int64],
) -> NDArray[np.bool_] | None:
    """Decode the records at ``o`` as of layout ``lay`` into ``rows[at]``; return which have that
    layout (None: all). The others' rows are written too, and must be written again with theirs.

    Each span of the layout is gathered once; the values are copied out of it before the prefix
    is compared (in place, zeroing the varying fields), and the record times checked against the
    index's ``rtime`` (rosbags asserts it).
    """
    m = len(o)
    outside = None
    gathered = []
    for span in lay.spans:
        k = span.end - span.start
        first = o + span.start
        last = buf.size - k  # a record that would end past the buffer is not of this layout
        if int(first.max()) > last:
            outside = first > last if outside is None else outside | (first > last)
            first = np.minimum(first, last)
        gathered.append(_gather(buf, first, np.dtype(f"V{k}")))
    for span, got in zip(lay.spans, gathered, strict=True):
        for run, offset in span.runs:
            _, names, dtype = codec.runs[run]
            size = np.dtype(dtype).itemsize
            rows.runs[run][:, at] = np.ndarray((len(names), m), dtype, got, offset, (size, got.itemsize))
    prefix = gathered[0]
    var = np.ndarray((m,), lay.fields, prefix, 0, (prefix.itemsize,))
    in_time = var["rtime"] == rtime
    var["rtime"] = 0
    if "sec" in lay.fields.names:
        rows.stamps[at] = var["sec"].astype(np.int64) * _NS + var["nsec"]
        var["seq"] = 0
        var["stamp"] = 0
    else:
        rows.stamps[at] = rows.times[at]
    words = np.ndarray((m, lay.words), "<u8", prefix, 0, (prefix.itemsize, 8))
    if lay.tail:
        words[:, -1] &= np.uint64(lay.tail)
    same = words == lay.template
    if outside is None and same.all():
        _need_all(in_time)
        return None
    match = same.all(axis=1)
    if outside is not None:
        match &= ~outside
    _need_all(in_time[match])
    return match


def _decode_batch(
    buf: NDArray[np.uint8],
    off: NDArray[np.int64],
    rtime: NDArray[np.uint64],
    limit: NDArray[np.int64] | int,
    conn_id: int,
    codec: _FastCodec,
    known: list[_Layout],
    rows: _Rows,
) -> _Batch:
    """Decode the messages of one connection in a group of chunks into ``rows``.

    ``off`` are the positions of their records in ``buf``, ``rtime`` their index times
    (``sec | nsec << 32``), ``limit`` the end of each one's chunk, ``known`` the layouts of the
    connection seen so far. The messages are taken :data:`_ROWS` at a time, layout by layout:
    the first message that matches no layout tried gives the next one.
    """
    n = len(off)
    _need(int(off.max()) + 8 <= buf.size)
    _rtime_ns(rtime, rows.times)
    tried = list(known)  # in the order tried; a new layout is appended
    used: set[int] = set()  # indexes in tried of the layouts matched
    which = np.zeros(n, np.int8)  # the layout of each message (an index in tried)
    poses: list[tuple[NDArray[np.int64], NDArray[np.float64]]] = []
    for lo in range(0, n, _ROWS):
        todo: slice | NDArray[np.int64] = slice(lo, min(lo + _ROWS, n))
        for t in itertools.count():
            o = off[todo]
            fresh = t == len(tried)
            if fresh:
                _need(t < _MAX_LAYOUTS)  # else the layout does not repeat: rosbags decodes this topic
                end = limit if isinstance(limit, int) else int(limit[todo][0])
                tried.append(_layout(buf, int(o[0]), end, conn_id, codec))
            lay = tried[t]
            match = _decode_rows(buf, o, rtime[todo], lay, codec, rows, todo)
            done = todo if match is None else (np.arange(todo.start, todo.stop) if isinstance(todo, slice) else todo)[match]
            if match is None or match.any():
                _need_all(off[done] + lay.size <= (limit if isinstance(limit, int) else limit[done]))
                used.add(t)
                which[done] = t
                if lay.poses:
                    idx = np.arange(todo.start, todo.stop) if isinstance(done, slice) else done
                    poses.append((idx, _positions(buf, off[idx] + lay.block, lay.poses)))
            elif fresh:
                raise _Surprise  # pragma: no cover - a layout matches the record it was taken from
            if match is None:
                break
            rest = np.flatnonzero(~match)
            if not len(rest):
                break
            todo = (np.arange(todo.start, todo.stop) if isinstance(todo, slice) else todo)[rest]
    layouts = [tried[t] for t in sorted(used)]
    if len(used) == 1:
        text = tried[next(iter(used))].text
        return _Batch(poses, lambda i: text, layouts)
    return _Batch(poses, lambda i: tried[int(which[i])].text, layouts)


def _rtime_ns(rtime: NDArray[np.uint64], out: NDArray[np.int64]) -> None:
    """ROS1 times (``u32 sec | u32 nsec << 32``) → int64 ns, into ``out``."""
    np.bitwise_and(rtime, 0xFFFFFFFF, out=out.view(np.uint64))  # sec (< 2**32: the same as int64)
    out *= _NS
    out += (rtime >> 32).view(np.int64)  # nsec


def _positions(buf: NDArray[np.uint8], pos: NDArray[np.int64], k: int) -> NDArray[np.float64]:
    """The positions (m, k, 3) of the k poses (geometry_msgs/Pose, 56 bytes each) at ``pos``."""
    block = _gather(buf, pos, np.dtype(f"V{56 * k}"))
    return block.view("<f8").reshape(len(pos), k, 7)[:, :, :3].copy()
