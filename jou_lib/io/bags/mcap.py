"""MCAP files as ROS 2 writes them: what a copy must keep that rosbags' writer does not carry over.

A bag recorded by ROS 2 Jazzy (``ros2 bag record -s mcap``) holds, besides the messages: the
chunks' compression (zstd by default), each channel's metadata (``offered_qos_profiles`` and
``topic_type_hash``, the RIHS01 hash of the message type) and the file's metadata records
(``rosbag2``: ``serialized_metadata`` and ``ROS_DISTRO``). rosbags' writer writes its own QoS only,
one ``rosbag2`` record without ``ROS_DISTRO``, and uncompressed chunks unless told otherwise, so a
copy of such a bag (``jou annotate``) lost them. :func:`read_mcap_summary` reads them from the
source's summary section; :func:`faithful_mcap_writer` is rosbags' MCAP storage writer that writes
them back.

The record layout is the MCAP specification's (https://mcap.dev/spec): a record is an opcode byte,
a uint64 length and its content; strings are a uint32 length and UTF-8 bytes; a map is a uint32
byte length and its key/value pairs. Only the summary section is read (a few kB at the end of the
file), never the chunks. Written by hand because rosbags reads channel metadata only for the QoS
and skips metadata records; the parser is the spec's few record types, checked against rosbags'
own files in ``tests/test_mcap.py``.
"""

from __future__ import annotations

import functools
import re
import struct
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

from ...errors import JouError

__all__ = ["McapSummary", "read_mcap_summary", "faithful_mcap_writer"]

_MAGIC = b"\x89MCAP0\r\n"
_FOOTER, _CHANNEL, _METADATA, _CHUNK_INDEX, _METADATA_INDEX = 0x02, 0x04, 0x0C, 0x08, 0x0D


@dataclass(frozen=True)
class McapSummary:
    """What an MCAP file says beside its messages.

    ``chunk_compression``: the first chunk's compression ('' none, 'zstd', 'lz4'); ``channels``:
    topic → the channel's metadata map; ``metadata``: record name → its map, in file order.
    """

    chunk_compression: str = ""
    channels: dict[str, dict[str, str]] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)


class _Cursor:
    def __init__(self, data: bytes, where: str) -> None:
        self.data, self.pos, self.where = data, 0, where

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise JouError(self.where, "the MCAP summary is cut short or corrupt")
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return struct.unpack("<H", self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self.take(8))[0]

    def string(self) -> str:
        try:
            return self.take(self.u32()).decode("utf-8")
        except UnicodeDecodeError:
            raise JouError(self.where, "the MCAP summary holds text that is not UTF-8") from None

    def string_map(self) -> dict[str, str]:
        sub = _Cursor(self.take(self.u32()), self.where)
        out = {}
        while sub.pos < len(sub.data):
            key = sub.string()
            out[key] = sub.string()
        return out


def _mcap_file(path: Path) -> Path:
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        if len(files) != 1:
            raise JouError(str(path), f"expected one *.mcap file in the bag folder, found {len(files)}")
        return files[0]
    return path


def read_mcap_summary(path: str | Path) -> McapSummary:
    """The chunk compression, channel metadata and metadata records of an MCAP file (or of the one
    ``*.mcap`` in a ROS 2 bag folder), from its summary section. A file without a summary (a
    recording cut short) gives an empty :class:`McapSummary`: a copy then has rosbags' defaults."""
    f = _mcap_file(Path(path))
    where = str(f)
    with f.open("rb") as fh:
        fh.seek(0, 2)
        size = fh.tell()
        if size < 2 * len(_MAGIC) + 29:
            return McapSummary()
        fh.seek(size - len(_MAGIC) - 29)
        tail = fh.read(29 + len(_MAGIC))
        if tail[29:] != _MAGIC or tail[0] != _FOOTER:
            return McapSummary()  # no footer: not closed
        summary_start = struct.unpack("<Q", tail[9:17])[0]
        if summary_start == 0:
            return McapSummary()
        fh.seek(summary_start)
        summary = _Cursor(fh.read(size - len(_MAGIC) - 29 - summary_start), where)
        channels, compression, index = {}, None, []
        while summary.pos < len(summary.data):
            op, length = summary.take(1)[0], summary.u64()
            rec = _Cursor(summary.take(length), where)
            if op == _CHANNEL:
                rec.u16(), rec.u16()  # id, schema id
                topic = rec.string()
                rec.string()  # message encoding
                channels[topic] = rec.string_map()
            elif op == _CHUNK_INDEX and compression is None:
                rec.u64(), rec.u64(), rec.u64(), rec.u64()  # times, chunk start and length
                rec.take(rec.u32())  # message index offsets
                rec.u64()  # message index length
                compression = rec.string()
            elif op == _METADATA_INDEX:
                offset, length = rec.u64(), rec.u64()
                index.append((offset, length))
        metadata = {}
        for offset, length in index:
            fh.seek(offset)
            head = fh.read(9)
            if len(head) != 9 or head[0] != _METADATA:
                raise JouError(where, f"the MCAP metadata index points at no metadata record (offset {offset})")
            rec = _Cursor(fh.read(struct.unpack("<Q", head[1:])[0]), where)
            name = rec.string()
            metadata[name] = rec.string_map()
    return McapSummary(compression or "", channels, metadata)


def _write_map(bio: BytesIO, mapping: dict[str, str]) -> None:
    from rosbags.rosbag2.storage_mcap import write_string, write_uint32

    sub = BytesIO()
    for key, value in mapping.items():
        write_string(sub, key)
        write_string(sub, value)
    write_uint32(bio, sub.tell())
    bio.write(sub.getbuffer())


@functools.cache
def _writer_class():
    """rosbags' MCAP storage writer, keeping the source's channel metadata and metadata records
    (a class made on first use: rosbags is imported by the bag package only when it writes)."""
    from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel, write_record, write_schema, write_string
    from rosbags.rosbag2.storage_mcap import write_uint16, write_uint32, write_uint64

    class FaithfulMcapWriter(McapWriter):
        def __init__(self, path, compression, summary: McapSummary) -> None:
            super().__init__(path, compression)
            self.summary = summary

        def add_connection(self, connection, offered_qos_profiles: str) -> None:
            """rosbags' ``McapWriter.add_connection`` with the source channel's metadata map
            (``topic_type_hash`` …) and the QoS rosbags writes for the copy."""
            source = self.summary.channels.get(connection.topic, {})
            meta = BytesIO()
            _write_map(meta, source | {"offered_qos_profiles": offered_qos_profiles})
            self.channels.append(Channel(connection.id, connection.msgtype, connection.topic,
                                         connection.ext.serialization_format, bytes(meta.getbuffer()[4:])))  # fmt: skip
            self.channel_stats[connection.id] = 0
            write_channel(self.chunk.bio, self.channels[-1], self.schemas)

        def close(self, version: int, metadata: str) -> None:
            """rosbags' ``McapWriter.close`` (0.11.9), with every metadata record of the source
            written back: ``rosbag2`` gets the new ``serialized_metadata`` and keeps its other keys."""
            _ = version
            if self.chunk.bio.tell():
                self.close_chunk()
            records = dict(self.summary.metadata)
            distro = records.get("rosbag2", {}).get("ROS_DISTRO")
            if distro:  # the copy says the distribution the source was recorded with, not 'rosbags'
                metadata = re.sub(r"^ros_distro: rosbags$", f"ros_distro: {distro}", metadata, flags=re.M)
            records["rosbag2"] = records.get("rosbag2", {}) | {"serialized_metadata": metadata}
            index = []
            for name, mapping in records.items():
                start = self.bio.tell()
                rec = BytesIO()
                write_string(rec, name)
                _write_map(rec, mapping)
                write_record(self.bio, 0x0C, rec)
                index.append((start, self.bio.tell() - start, name))

            rec = BytesIO()
            write_uint32(rec, 0)
            write_record(self.bio, 0x0F, rec)  # data end

            schema_start = self.bio.tell()
            for schema in self.schemas:
                write_schema(self.bio, schema)
            channel_start = self.bio.tell()
            for channel in self.channels:
                write_channel(self.bio, channel, self.schemas)
            chunk_start = self.bio.tell()
            for chunk in self.chunks:
                write_record(self.bio, 0x08, chunk)
            metadata_index_start = self.bio.tell()
            for start, length, name in index:
                rec = BytesIO()
                write_uint64(rec, start)
                write_uint64(rec, length)
                write_string(rec, name)
                write_record(self.bio, 0x0D, rec)

            statistics_offset_start = self.bio.tell()
            rec = BytesIO()  # statistics
            write_uint64(rec, sum(self.channel_stats.values()))
            write_uint16(rec, len(self.schemas))
            write_uint32(rec, len(self.channels))
            write_uint32(rec, 0)  # attachments
            write_uint32(rec, len(index))  # metadata records
            write_uint32(rec, len(self.chunks))
            write_uint64(rec, self.message_start_time)
            write_uint64(rec, self.message_end_time)
            write_uint32(rec, len(self.channel_stats) * 10)
            for cid, count in sorted(self.channel_stats.items()):
                write_uint16(rec, cid)
                write_uint64(rec, count)
            write_record(self.bio, 0x0B, rec)

            summary_offset_start = self.bio.tell()
            for op, start, end in ((0x03, schema_start, channel_start), (0x04, channel_start, chunk_start),
                                   (0x08, chunk_start, metadata_index_start), (0x0D, metadata_index_start, statistics_offset_start),
                                   (0x0B, statistics_offset_start, summary_offset_start)):  # fmt: skip
                if start != end:
                    rec = BytesIO()
                    rec.write(bytes([op]))
                    write_uint64(rec, start)
                    write_uint64(rec, end - start)
                    write_record(self.bio, 0x0E, rec)

            rec = BytesIO()  # footer
            write_uint64(rec, schema_start)
            write_uint64(rec, summary_offset_start)
            write_uint32(rec, 0)
            write_record(self.bio, 0x02, rec)
            _ = self.bio.write(_MAGIC)
            self.bio.close()

    return FaithfulMcapWriter


def faithful_mcap_writer(summary: McapSummary):
    """A storage-plugin factory for rosbags' ``rosbag2.Writer`` (``STORAGE_PLUGINS[MCAP]``) whose
    files keep ``summary``'s channel metadata and metadata records."""
    return functools.partial(_writer_class(), summary=summary)
