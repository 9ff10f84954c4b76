"""The fast ROS1 reader's index: the bag header, the connection and chunk info records at
``index_pos`` (what rosbags' ``Reader.open`` reads), and the record headers of the index (chunk
headers and index data records are read by :mod:`.fast` as it streams the chunks).
"""

from __future__ import annotations

import struct
from pathlib import Path, PurePosixPath
from typing import NamedTuple

from .records import (
    _OP_BAGHEADER, _OP_CHUNKINFO, _OP_CONNECTION, _OP_INDEXDATA, _ROS1_MAGIC,
    _field_int, _field_str, _fields, _need, _record, _Surprise,
)  # fmt: skip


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


def _normalize_topic(name: str) -> str:
    """A topic name as rosbags gives it (``rosbags.rosbag1.reader.normalize``, copied: importing
    rosbags' ROS1 reader and type system takes 40 ms, more than a small bag; tests compare)."""
    return f'{"/" * (name[0] == "/")}{"/".join(x for x in name.split("/") if x)}'


def _normalize_ros1_msgtype(name: str) -> str:
    """A message type in ROS2 style as rosbags gives it (``rosbags.typesys.msg.normalize_msgtype``,
    copied likewise)."""
    path = PurePosixPath(name)
    if path.parent.name not in ("msg", "action"):
        path = path.parent / "msg" / path.name
    return str(path)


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
        chunk_pos, count, start, end = _chunk_info(raw, pos)
        _need(end - start == 8 * count)
        pairs = struct.unpack_from(f"<{2 * count}I", raw, start)
        infos.append((chunk_pos, dict(zip(pairs[0::2], pairs[1::2], strict=True))))
        pos = end
    _need(len({c.id for c in conns}) == len(conns))
    starts = sorted({p for p, _ in infos})
    _need(len(starts) == len(infos) and starts[0] > 13 and starts[-1] < index_pos)
    ends = dict(zip(starts, [*starts[1:], index_pos], strict=True))
    return _R1Index(conns, [_R1Chunk(p, ends[p], counts) for p, counts in infos])


def _lead(name: str, size: int) -> bytes:
    """A record header field's length prefix and ``name=``, for a value of ``size`` bytes."""
    return struct.pack("<I", len(name) + 1 + size) + name.encode() + b"="


# The headers of the index's records as rosbag (C++) and rosbags write them, the fields in this
# order: each read by one struct (its constant bytes compared, its values unpacked). Parsed field
# by field in Python, the 417 chunk infos and 2085 index data records of a 1-h bag took 60 ms, on
# the main thread while it holds the GIL from the decoding threads; by the struct, a tenth of it.
# A header whose bytes differ (another field order, more fields) is parsed field by field, to the
# same values.
_INDEX_DATA_CONST = (
    struct.pack("<I", 47) + _lead("op", 1) + bytes([_OP_INDEXDATA]) + _lead("ver", 4) + struct.pack("<I", 1)
    + _lead("conn", 4), _lead("count", 4),
)  # fmt: skip
_INDEX_DATA = struct.Struct("<{}sI{}sII".format(*map(len, _INDEX_DATA_CONST)))  # …, conn, …, count, data length
_CHUNK_INFO_CONST = (
    struct.pack("<I", 100) + _lead("op", 1) + bytes([_OP_CHUNKINFO]) + _lead("ver", 4) + struct.pack("<I", 1)
    + _lead("chunk_pos", 8), _lead("start_time", 8), _lead("end_time", 8), _lead("count", 4),
)  # fmt: skip
_CHUNK_INFO = struct.Struct("<{}sQ{}s8x{}s8x{}sII".format(*map(len, _CHUNK_INFO_CONST)))  # chunk_pos, count, data length


def _index_data(raw: bytes, pos: int) -> tuple[int, int, int, int]:
    """The index data record at ``pos``: (conn, count, data start, data end)."""
    if pos + _INDEX_DATA.size <= len(raw):
        lead, conn, mid, count, dlen = _INDEX_DATA.unpack_from(raw, pos)
        if (lead, mid) == _INDEX_DATA_CONST:
            start = pos + _INDEX_DATA.size
            _need(start + dlen <= len(raw))
            return conn, count, start, start + dlen
    fields, start, end = _record(raw, pos, _OP_INDEXDATA)
    _need(_field_int(fields, "ver", "<I") == 1)
    return _field_int(fields, "conn", "<I"), _field_int(fields, "count", "<I"), start, end


def _chunk_info(raw: bytes, pos: int) -> tuple[int, int, int, int]:
    """The chunk info record at ``pos``: (chunk_pos, count, data start, data end)."""
    if pos + _CHUNK_INFO.size <= len(raw):
        c0, chunk_pos, c1, c2, c3, count, dlen = _CHUNK_INFO.unpack_from(raw, pos)
        if (c0, c1, c2, c3) == _CHUNK_INFO_CONST:
            start = pos + _CHUNK_INFO.size
            _need(start + dlen <= len(raw))
            return chunk_pos, count, start, start + dlen
    fields, start, end = _record(raw, pos, _OP_CHUNKINFO)
    _need(_field_int(fields, "ver", "<I") == 1)
    return _field_int(fields, "chunk_pos", "<Q"), _field_int(fields, "count", "<I"), start, end


def _index_topics(index: _R1Index) -> dict[str, str]:
    """Topic → msgtype as :meth:`_Bag.topics` gives it (sorted; several types joined)."""
    types: dict[str, set[str]] = {}
    for c in index.connections:
        types.setdefault(c.topic, set()).add(c.msgtype)
    return {t: " | ".join(sorted(types[t])) for t in sorted(types)}
