"""The fast ROS1 reader: whole connections of a group of chunks decoded at once with numpy.

Used by :func:`jou_lib.io.bags.read_topics` for ROS1 bags of the supported types; anything it does
not handle raises :class:`~.records.Surprise` and is read by rosbags instead (:mod:`.reader`).
"""

from __future__ import annotations

import itertools
import mmap
import os
import struct
import sys
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    import queue
    import threading

    import pandas as pd

from ...errors import JouError
from ._decode import _FAST_CODECS, _MAX_LAYOUTS, _Batch, _block, _decode_batch, _Layout, _Rows
from ._index import (  # noqa: F401 - _index_topics, _read_ros1_index: the other modules import them from here
    _index_data, _index_topics, _lead, _R1Chunk, _R1Conn, _R1Index, _read_ros1_index,
)
from .codecs import columns
from .common import Columns, _unreadable, _want_progress, frame_of
from .records import _OP_CHUNK, _field_int, _field_str, _fields, _need, _Surprise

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


#: Threads of the fast reader, which read, decompress and decode groups of chunks (at most the
#: CPUs available).
FAST_THREADS = 2

#: The fast reader decodes the chunks in groups of about this many (decompressed) bytes; at most
#: FAST_THREADS + 1 groups are held at a time. Larger groups: fewer numpy calls per message (and
#: fewer hand-overs of the GIL between the threads), more memory.
FAST_GROUP_BYTES = 8 * 1024 * 1024

#: Map uncompressed chunks from the file instead of reading them (no copy).
FAST_MMAP = True


def _bz2_decompress(data: Any) -> bytes:
    import bz2  # here: a bag of uncompressed chunks needs neither module

    return bz2.decompress(data)


def _lz4_decompress(data: Any) -> bytes:
    import lz4.frame

    return lz4.frame.decompress(data)


_DECOMPRESS: dict[str, Callable[[Any], bytes]] = {"bz2": _bz2_decompress, "lz4": _lz4_decompress}


#: The md5sums of the standard (noetic) definitions of the supported types; checked against
#: rosbags' typestore by the tests (building that typestore takes 0.1 s, longer than many a bag).
_STANDARD_MD5 = {
    "nav_msgs/msg/Odometry": "cd5e73d190d741a2f92e81eda573aca7",
    "sensor_msgs/msg/Imu": "6a62c6daae103f4ff57a132d6f95cec2",
    "geometry_msgs/msg/Twist": "9f195f881246fdfa2798d1d3eebca84a",
    "geometry_msgs/msg/TwistStamped": "98d34b0043a2093cf9d9345ab6eef12e",
    "geometry_msgs/msg/PoseStamped": "d3812c3cbc69362b77dc0b19b345f8f5",
    "geometry_msgs/msg/TransformStamped": "b5764a33bfeb3588febc2682852579b0",
    "geometry_msgs/msg/PoseArray": "916c28c5764443f268b296bb671b9d97",
    "sensor_msgs/msg/NavSatFix": "2d3a8cd499b9b4a0249fb98fd05cfa48",
    "geometry_msgs/msg/PointStamped": "c63aecb41bfdfd6b7e1fac37c7cbe7bf",
}


def _standard_md5(msgtype: str) -> str:
    return _STANDARD_MD5.get(msgtype, "")


_INDEX_ENTRY = _block([("rtime", 0, "<u8"), ("offset", 8, "<u4")], 12)  # time: u32 sec, u32 nsec


class _FastTable:
    """The arrays of one topic, allocated up front from the chunk infos' message counts.

    The values of each run of fields (say Odometry's pose) are one (k, n) array, each column one
    of its rows: contiguous, so a DataFrame or an Arrow table takes it without a copy.
    """

    def __init__(self, topic: str, msgtype: str, conns: list[_R1Conn], n: int) -> None:
        self.topic, self.msgtype, self.n = topic, msgtype, n
        self.codec = _FAST_CODECS[msgtype]
        self.rank = {c.id: c.rank for c in conns}
        self.layouts: dict[int, list[_Layout]] = {c.id: [] for c in conns}
        self.times = np.empty(n, np.int64)
        self.stamps = np.empty(n, np.int64)
        self.runs = [np.empty((len(names), n), dtype) for _, names, dtype in self.codec.runs]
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

    def rows(self, lo: int, m: int) -> _Rows:
        """The arrays' rows ``lo…lo + m``, where a batch is decoded (a worker thread; batches have
        disjoint rows)."""
        hi = lo + m
        return _Rows(self.times[lo:hi], self.stamps[lo:hi], [run[:, lo:hi] for run in self.runs])

    def store(self, conn_id: int, lo: int, m: int, b: _Batch) -> tuple[tuple[int, int, int], tuple[str, ...]]:
        """Take a batch decoded into rows ``lo…lo + m`` (a worker thread). Returns the (time, rank,
        row) key and the frame ids of the batch's first message in rosbags' order."""
        hi = lo + m
        self.poses.extend([(rows + lo, xyz) for rows, xyz in b.poses])  # list.extend: atomic under the GIL
        rank = self.rank[conn_id]
        if self.ranks is not None:
            self.ranks[lo:hi] = rank
        i = int(np.argmin(self.times[lo:hi]))
        return (int(self.times[lo + i]), rank, lo + i), b.text(i)

    def note(self, conn_id: int, key: tuple[int, int, int], text: tuple[str, ...], layouts: list[_Layout]) -> None:
        """Take a stored batch's first message and layouts into account (main thread)."""
        if self.first is None or key < self.first:
            self.first = key
            self.frame_id = text[0] if text else ""
            self.child_frame_id = text[1] if len(text) > 1 else ""
        known = self.layouts[conn_id]
        used = {id(lay) for lay in layouts}
        known[:] = (layouts + [lay for lay in known if id(lay) not in used])[:_MAX_LAYOUTS]

    def columns(self, bag_name: str) -> Columns:
        """The table's columns; rows in rosbags' order (by time; equal times by connection, then
        bag order). The arrays are handed over, not copied (the table keeps none)."""
        _need(self.fill == self.n)  # the index data agree with the chunk infos
        order = None
        if self.ranks is not None:
            order = np.lexsort((self.ranks, self.times))  # stable: bag order within a connection
            if np.array_equal(order, np.arange(self.n)):
                order = None
        elif np.any(self.times[1:] < self.times[:-1]):
            order = np.argsort(self.times, kind="stable")
        runs = self.runs if order is None else [run[:, order] for run in self.runs]
        data: dict[str, Any] = {"stamp_ns": self.stamps, "time_ns": self.times}
        for (_, names, _), run in zip(self.codec.runs, runs, strict=True):
            data.update(zip(names, run, strict=True))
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
        return Columns(data, attrs)


class _Task:
    """A call submitted to a :class:`_Pool`: :meth:`result` waits for it and returns its value
    (or raises its exception)."""

    def __init__(self, fn: Callable[..., Any], args: tuple[Any, ...], done: threading.Event) -> None:
        self._call: tuple[Callable[..., Any], tuple[Any, ...]] | None = (fn, args)
        self._done = done
        self._value: Any = None
        self._error: BaseException | None = None

    def run(self, cancelled: bool) -> None:
        fn, args = self._call or (None, ())
        self._call = None
        try:
            if fn is not None and not cancelled:
                self._value = fn(*args)
        except BaseException as err:  # noqa: BLE001 - handed to the caller of result()
            self._error = err
        finally:
            self._done.set()

    def result(self) -> Any:
        self._done.wait()
        if self._error is not None:
            raise self._error
        return self._value


class _Pool:
    """``workers`` threads that run the submitted calls in order of submission.

    Written here rather than taken from :mod:`concurrent.futures`, whose import (it imports
    :mod:`logging`) took about 10 ms of a fresh process that reads a bag in a few tenths of a second;
    this needs only :mod:`threading` and :mod:`queue` (1–2 ms), and does no more than the reader uses.
    """

    def __init__(self, workers: int) -> None:
        import queue  # here, as threading: importing the reader starts no threads
        import threading

        self._event = threading.Event
        self._tasks: queue.SimpleQueue[_Task | None] = queue.SimpleQueue()
        self._cancelled = False
        self._threads = [threading.Thread(target=self._work, name=f"jou-bag_{i}", daemon=True) for i in range(workers)]
        for thread in self._threads:
            thread.start()

    def _work(self) -> None:
        while (task := self._tasks.get()) is not None:
            task.run(self._cancelled)

    def submit(self, fn: Callable[..., Any], *args: Any) -> _Task:
        task = _Task(fn, args, self._event())
        self._tasks.put(task)
        return task

    def close(self) -> None:
        """Cancel the calls not yet started and wait for the running ones and the threads to end."""
        self._cancelled = True
        for _ in self._threads:
            self._tasks.put(None)
        for thread in self._threads:
            thread.join()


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


#: Chunk record headers as rosbag and rosbags write them (op, compression, size): up to the size.
_CHUNK_HEADS = {
    c: struct.pack("<I", 37 + len(c)) + _lead("op", 1) + bytes([_OP_CHUNK]) + _lead("compression", len(c))
    + c.encode() + _lead("size", 4)
    for c in ("none", "lz4", "bz2")
}  # fmt: skip


def _chunk_header(head: bytes) -> tuple[str, int, int, int]:
    """The chunk record's (compression, header length, size, data length), from its first bytes
    (which must hold its header and data length; else, the header length alone is right)."""
    for compression, const in _CHUNK_HEADS.items():
        if head.startswith(const) and len(head) >= len(const) + 8:
            size, dlen = struct.unpack_from("<II", head, len(const))
            return compression, len(const), size, dlen
    _need(len(head) >= 4)
    (hlen,) = struct.unpack_from("<I", head, 0)
    if 8 + hlen > len(head):
        return "", hlen, 0, 0
    fields = _fields(head, 4, 4 + hlen)
    _need(_field_int(fields, "op", "<B") == _OP_CHUNK)
    (dlen,) = struct.unpack_from("<I", head, 4 + hlen)
    return _field_str(fields, "compression"), hlen, _field_int(fields, "size", "<I"), dlen


def _chunk_layout(fd: int, chunk: _R1Chunk, wanted: Any) -> _ChunkLayout:
    """Read the chunk record header at ``chunk.pos`` and the index data records after its data."""
    head = os.pread(fd, min(4096, chunk.end - chunk.pos), chunk.pos)
    compression, hlen, size, dlen = _chunk_header(head)
    if 8 + hlen > len(head):
        head = os.pread(fd, 8 + hlen, chunk.pos)
        compression, hlen, size, dlen = _chunk_header(head)
    _need(compression == "none" or compression in _DECOMPRESS)
    data = chunk.pos + 8 + hlen
    _need(data + dlen <= chunk.end and (compression != "none" or dlen == size))
    tail = os.pread(fd, chunk.end - data - dlen, data + dlen)
    _need(len(tail) == chunk.end - data - dlen)
    pos, entries = 0, []
    for _ in range(len(chunk.counts)):
        conn, count, a, b = _index_data(tail, pos)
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


def _spare_buffer(spare: list[NDArray[np.uint8]], size: int) -> NDArray[np.uint8]:
    """``size`` bytes of a buffer handed back by an earlier group (:func:`_group_job`), or of a new
    one. Reused because a new buffer's pages are faulted in and zeroed by the kernel when first
    written: for a 1-h bag of uncompressed chunks, 450 MB of them, more CPU time than the copy."""
    while True:
        try:
            buf = spare.pop()  # list.pop and append: atomic under the GIL
        except IndexError:
            return np.empty(max(size, FAST_GROUP_BYTES + 8), np.uint8)[:size]
        if buf.size >= size:
            return buf[:size]


def _group_buffer(
    fd: int, given: str, members: list[tuple[int, _ChunkLayout]], span: tuple[int, int] | None,
    spare: list[NDArray[np.uint8]],
) -> NDArray[np.uint8]:
    """The group's chunks side by side: mapped from the file (``span``: uncompressed chunks at
    their places in that span; no copy, the mapping goes away with the array) or read and
    decompressed into a buffer (``spare``'s or a new one), one after the other."""
    if span is not None:
        start, end = span
        base = start - start % mmap.ALLOCATIONGRANULARITY
        try:
            mapped = mmap.mmap(fd, end - base, offset=base, access=mmap.ACCESS_READ)
            return np.frombuffer(mapped, np.uint8)[start - base :]
        except (OSError, ValueError):  # a file that cannot be mapped: read it into the same places
            buf = _spare_buffer(spare, end - start)
            places = [layout.data - start for _, layout in members]
    else:
        buf = _spare_buffer(spare, sum(layout.size for _, layout in members) + 8)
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
    fd: int, given: str, members: list[tuple[int, _ChunkLayout]], span: tuple[int, int] | None, jobs: list[_Job],
    spare: list[NDArray[np.uint8]],
) -> list[_Note]:
    """Job of the pool: the group's chunks side by side in one buffer (:func:`_group_buffer`),
    then every wanted connection in it decoded straight into its table's rows; the buffer is
    then handed back to ``spare`` (nothing decoded refers to it)."""
    buf = _group_buffer(fd, given, members, span, spare)
    try:
        return _decode_group(buf, jobs)
    finally:
        if buf.flags.writeable:  # read into a buffer, not mapped (read-only)
            spare.append(buf.base)


def _decode_group(buf: NDArray[np.uint8], jobs: list[_Job]) -> list[_Note]:
    """Decode every wanted connection of a group's buffer into its table's rows."""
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
            rows = tab.rows(job.lo, len(off))
            batch = _decode_batch(buf, off, rtime, limit, job.conn, tab.codec, list(tab.layouts[job.conn]), rows)
            notes.append((job, (*tab.store(job.conn, job.lo, len(off), batch), batch.layouts)))
        except _Surprise as err:
            notes.append((job, err))
    return notes


def _groups(
    fd: int, chunks: list[_R1Chunk], tables: dict[int, _FastTable], given: str, pool: _Pool
) -> Iterator[list[_Note]]:
    """Read, decompress and decode the chunks in groups of about :data:`FAST_GROUP_BYTES`
    (decompressed), in the pool's threads (the decompressors and numpy release the GIL); yield
    each group's notes, in order. At most ``workers + 1`` groups are in flight."""
    pending: deque[Any] = deque()
    spare: list[NDArray[np.uint8]] = []  # buffers of groups decoded, to read the next ones into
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
        pending.append(pool.submit(_group_job, fd, given, list(members), span, jobs, spare))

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
    """:func:`_read_fast_columns` as DataFrames."""
    cols, slow = _read_fast_columns(path, index, specs, progress, strict)
    return {topic: frame_of(c) for topic, c in cols.items()}, slow


def _read_fast_columns(
    path: str | os.PathLike, index: _R1Index, specs: dict[str, str], progress: bool | None, strict: bool = False
) -> tuple[dict[str, Columns], list[str]]:
    """Read the topics ``specs`` (topic → msgtype) with the fast path.

    Returns the tables read (as :class:`Columns`: no pandas) and the topics left for rosbags (non-standard md5sum, or a message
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
        with p.open("rb") as fh:
            pool = _Pool(_worker_count())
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
                pool.close()
    except OSError as err:
        raise _unreadable(given, err) from err
    finally:
        if bar is not None:
            bar.close()
    out: dict[str, Columns] = {}
    for topic, tab in tables.items():
        try:
            if tab.failed:
                raise _Surprise
            out[topic] = tab.columns(p.name)
        except _Surprise:
            if strict:
                raise
            slow.append(topic)
    return out, slow


