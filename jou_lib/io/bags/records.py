"""ROS1 bag records (format 2.0): the magic line, the op codes and the parser of a record's header
fields, shared by the fast reader (:mod:`.fast`) and :mod:`.salvage`.

A record is ``u32 header_len, header (u32 len, "name=value")…, u32 data_len, data``. Anything
unexpected raises :class:`Surprise`, on which the readers fall back to rosbags (or stop salvaging).
"""

from __future__ import annotations

import struct

import numpy as np
from numpy.typing import NDArray

_ROS1_MAGIC = b"#ROSBAG V2.0\n"
_OP_MSGDATA, _OP_BAGHEADER, _OP_INDEXDATA, _OP_CHUNK, _OP_CHUNKINFO, _OP_CONNECTION = 2, 3, 4, 5, 6, 7


class _Surprise(Exception):
    """Something the fast path does not handle; the caller falls back to rosbags."""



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

