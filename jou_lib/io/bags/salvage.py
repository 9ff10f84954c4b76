"""Salvage of a ROS1 bag cut short (:func:`salvage_bag`)."""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..common import atomic_write, check_output, os_reason, refuse_inputs, require_regular_file
from ...errors import JouError
from .common import _NS
from .fast import _DECOMPRESS
from .records import (
    _OP_BAGHEADER, _OP_CHUNK, _OP_CHUNKINFO, _OP_CONNECTION, _OP_INDEXDATA, _OP_MSGDATA, _ROS1_MAGIC,
    _field_int, _field_str, _need, _record, _Surprise,
)  # fmt: skip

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
        If the file is not a ROS1 bag or holds no complete chunk, ``out_path`` is the bag itself,
        or the new bag cannot be written (``where``: ``out_path``).
    """
    path, out_path = Path(path), Path(out_path)
    require_regular_file(path, what="bag")
    check_output(out_path)
    refuse_inputs([out_path], [path])
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise JouError(str(path), f"cannot read: {os_reason(err)}") from err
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
