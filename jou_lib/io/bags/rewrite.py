"""A copy of a bag in which the messages of some topics are edited, every other message copied byte
for byte (:func:`rewrite_bag`); the covariances of odometry messages (:func:`read_covariances`);
a ROS2 copy of a ROS1 bag (:func:`convert_to_ros2`).

**What is kept.** Every message is read raw (rosbags' ``messages()`` yields the serialised bytes)
and written raw with its receive time, in bag order, on a connection that repeats the source's:
topic, message type, message definition and hash (ROS1: ``message_definition``, ``md5sum``,
``callerid``, ``latching``; ROS2: the definition, the type hash ``RIHS01_…``, the serialisation
format and the offered QoS profiles). Only the messages an edit changes are deserialised (with the
typestore of the bag's own definitions), changed and reserialised (ROS2: in the source's CDR
endianness); a message the edit leaves alone keeps its bytes. ROS1 in → ROS1 out (``*.bag``); ROS2
in (a directory with ``metadata.yaml``, or a single ``*.db3`` / ``*.mcap``) → a ROS2 bag directory in
the same storage (sqlite3 or MCAP), rosbag2 format version 8 if the source is version 8, else 9.

**Compression.** ROS1: the chunk compression of the source's first chunk (none, bz2 or lz4) is used
for every chunk; chunk boundaries are rosbags' (a new chunk after 1 MiB), not the source's. ROS2: the
source's zstd compression mode (file or message) is kept; an MCAP source's zstd (or lz4) chunks are
written zstd, and its channel metadata (``topic_type_hash``) and metadata records (``ROS_DISTRO``)
are kept (:mod:`.mcap`). The source's ``custom_data`` and ``ros_distro`` are copied.

**Atomic.** The bag is written into a temporary folder beside the output and renamed into place at
the end; on any failure nothing is left behind. An existing output is replaced (a ROS2 output only
if it is a bag directory, i.e. holds a ``metadata.yaml``).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag1 import WriterError as Ros1WriterError
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.rosbag2 import WriterError as Ros2WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import Stores, get_typestore

from ...errors import JouError
from ..common import raise_swallowed_interrupt
from .common import _NS, _unreadable
from .fast import _chunk_layout, _read_ros1_index
from .mcap import faithful_mcap_writer, read_mcap_summary
from .reader import read_errors
from .records import _Surprise

__all__ = ["Edit", "RewriteReport", "rewrite_bag", "read_covariances", "convert_to_ros2", "bag_storage"]

#: An edit of one topic's messages: ``edit(index, time_ns, msg) -> changed``. ``index`` counts the
#: topic's messages from 0 in bag order, ``time_ns`` is the receive time, ``msg`` the deserialised
#: message (mutable: change it in place and return True; return False to keep the original bytes).
Edit = Callable[[int, int, Any], bool]


@dataclass(frozen=True)
class RewriteReport:
    """What :func:`rewrite_bag` wrote."""

    path: Path
    storage: str  # 'ros1', 'sqlite3' or 'mcap'
    compression: str  # 'none', 'bz2', 'lz4' (ROS1); 'none', 'zstd file', 'zstd message', 'zstd chunks' (ROS2; MCAP's own)
    n_connections: int
    n_messages: int  # messages written
    n_edited: dict  # topic -> messages changed


def bag_storage(path: str | os.PathLike) -> str:
    """``'ros1'``, ``'sqlite3'`` or ``'mcap'``: the storage of a bag (by name and metadata)."""
    p = Path(path)
    if p.is_file():
        if p.suffix == ".bag":
            return "ros1"
        if p.suffix in (".db3", ".mcap"):
            return "sqlite3" if p.suffix == ".db3" else "mcap"
        raise JouError(str(path), "not a bag: expected a ROS1 *.bag, a ROS2 bag folder, a *.db3 or a *.mcap")
    meta = p / "metadata.yaml"
    if p.is_dir() and meta.is_file():
        try:
            doc = yaml.safe_load(meta.read_text(encoding="utf-8"))
            sid = doc["rosbag2_bagfile_information"]["storage_identifier"]
        except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
            raise JouError(str(meta), f"cannot read the bag's metadata: {err}") from None
        if sid not in ("sqlite3", "mcap"):
            raise JouError(str(meta), f"storage {sid!r} is not supported (sqlite3 or mcap)")
        return str(sid)
    if not p.exists():
        raise JouError(str(path), "no such file or directory")
    raise JouError(str(path), "not a bag: a ROS2 bag folder holds a metadata.yaml")


def _ros2_info(path: Path) -> dict:
    """Version, compression and custom data of a ROS2 bag directory (defaults for a single file)."""
    info = {"version": 9, "compression_mode": "", "compression_format": "", "custom_data": None, "ros_distro": ""}
    meta = path / "metadata.yaml"
    if path.is_dir() and meta.is_file():
        doc = yaml.safe_load(meta.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        info["version"] = 8 if doc.get("version") == 8 else 9
        info["compression_mode"] = str(doc.get("compression_mode") or "").lower()
        info["compression_format"] = str(doc.get("compression_format") or "").lower()
        info["custom_data"] = doc.get("custom_data") or None
        info["ros_distro"] = str(doc.get("ros_distro") or "")
    return info


def _ros1_compression(path: Path) -> str:
    """The chunk compression (none, bz2, lz4) of a ROS1 bag's first chunk; 'none' if unknown."""
    try:
        index = _read_ros1_index(path)
        if not index.chunks:
            return "none"
        fd = os.open(path, os.O_RDONLY)
        try:
            return _chunk_layout(fd, index.chunks[0], {}).compression
        finally:
            os.close(fd)
    except (_Surprise, OSError):
        return "none"


def _check_output(src: Path, dst: Path, storage: str, given: str) -> None:
    if dst.resolve() == src.resolve():
        raise JouError(given, "the output must not be the input bag")
    if storage == "ros1":
        if dst.suffix != ".bag":
            raise JouError(given, "the input is a ROS1 bag, so the output is one: name it *.bag")
        if dst.is_dir():
            raise JouError(given, "is a directory, expected a *.bag file name")
    else:
        if dst.suffix in (".bag", ".db3", ".mcap"):
            raise JouError(given, f"the input is a ROS2 bag ({storage}); the output is a ROS2 bag folder: give a folder name without {dst.suffix}")
        if dst.exists() and not (dst / "metadata.yaml").is_file():
            raise JouError(given, "exists and is not a ROS2 bag folder; not replacing it")


def rewrite_bag(
    src: str | os.PathLike,
    dst: str | os.PathLike,
    edits: Mapping[str, Edit],
) -> RewriteReport:
    """Copy a bag, editing the messages of some topics; every other message byte for byte.

    Parameters
    ----------
    src : path
        A ROS1 ``*.bag`` or a ROS2 bag (folder, ``*.db3`` or ``*.mcap``).
    dst : path
        The copy: a ``*.bag`` for a ROS1 input, a folder for a ROS2 input (same storage).
    edits : mapping
        Topic → :data:`Edit`. The topics must be in the bag.

    Returns
    -------
    RewriteReport

    Raises
    ------
    JouError
        A missing or unreadable input, a topic of ``edits`` not in the bag, a bad output name, an
        edit's own :class:`JouError`, or a failure of the writer. Nothing is left at ``dst`` then.
    """
    given_src, given_dst = os.fspath(src), os.fspath(dst)
    src, dst = Path(src), Path(dst)
    if not src.exists():
        raise JouError(given_src, "no such file or directory")
    storage = bag_storage(src)
    _check_output(src, dst, storage, given_dst)
    try:
        dst.parent.mkdir(parents=True, exist_ok=True)
        tmpdir = Path(tempfile.mkdtemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent))
    except OSError as err:
        raise JouError(given_dst, f"cannot write the bag: {err}") from err
    tmp = tmpdir / dst.name
    try:
        report = _copy(src, tmp, storage, edits, given_src)
        raise_swallowed_interrupt()
        if dst.is_dir():  # a ROS2 bag folder being replaced: move it aside, put it back on failure
            old = tmpdir / ".replaced"
            os.replace(dst, old)
            try:
                os.replace(tmp, dst)
            except OSError:
                os.replace(old, dst)
                raise
        else:
            os.replace(tmp, dst)
        return RewriteReport(dst, report.storage, report.compression, report.n_connections, report.n_messages, report.n_edited)
    except (Ros1WriterError, Ros2WriterError, OSError) as err:
        raise JouError(given_dst, f"cannot write the bag: {err}") from err
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def _copy(src: Path, tmp: Path, storage: str, edits: Mapping[str, Edit], given: str) -> RewriteReport:
    ros2 = storage != "ros1"
    default = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    try:
        reader = AnyReader([src], default_typestore=default)
        reader.open()
    except read_errors() as err:
        raise _unreadable(given, err) from err
    try:
        topics = {c.topic for c in reader.connections}
        for topic in edits:
            if topic not in topics:
                raise JouError(f"{src.name}: {topic}", f"topic not in the bag; topics present: {', '.join(sorted(topics)) or 'none'}")
        if ros2:
            info = _ros2_info(src)
            writer: Any = Ros2Writer(tmp, version=info["version"], storage_plugin=StoragePlugin[storage.upper()])
            mode, fmt = info["compression_mode"], info["compression_format"]
            compression = f"{fmt} {mode}" if mode in ("file", "message") and fmt == "zstd" else "none"
            if compression != "none":
                writer.set_compression(CompressionMode[mode.upper()], CompressionFormat.ZSTD)
            distro = info["ros_distro"]
            if storage == "mcap":  # MCAP as ROS 2 writes it: chunk compression, channel metadata, metadata records
                summary = read_mcap_summary(src)
                distro = distro or summary.metadata.get("rosbag2", {}).get("ROS_DISTRO", "")
                writer.STORAGE_PLUGINS = {**Ros2Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: faithful_mcap_writer(summary)}
                if compression == "none" and summary.chunk_compression:
                    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)  # lz4 chunks come out zstd
                    compression = "zstd chunks"
            for k, v in (info["custom_data"] or {}).items():
                writer.set_custom_data(str(k), str(v))
        else:
            writer = Ros1Writer(tmp)
            compression = _ros1_compression(src)
            if compression != "none":
                writer.set_compression(Ros1Writer.CompressionFormat[compression.upper()])
        ts = reader.typestore
        with writer:
            out = {}
            for conn in reader.connections:
                out[conn.id] = _add_connection(writer, conn, ts, ros2)
            counts = {t: 0 for t in edits}
            edited = {t: 0 for t in edits}
            n = 0
            for conn, time_ns, raw in _raw_messages(reader, given):
                edit = edits.get(conn.topic)
                data = raw
                if edit is not None:
                    k = counts[conn.topic]
                    counts[conn.topic] = k + 1
                    data = _edited(ts, conn, raw, k, time_ns, edit, ros2, given)
                    if data is not raw:
                        edited[conn.topic] += 1
                writer.write(out[conn.id], time_ns, data)
                n += 1
        if ros2:
            _keep_ros_distro(tmp, distro)
        return RewriteReport(tmp, storage, compression, len(out), n, edited)
    finally:
        reader.close()


def _keep_ros_distro(folder: Path, distro: str) -> None:
    """The copy's metadata.yaml names the source's ROS distribution (rosbags writes 'rosbags')."""
    meta = folder / "metadata.yaml"
    if distro and meta.is_file():
        text = meta.read_text(encoding="utf-8")
        meta.write_text(text.replace("  ros_distro: rosbags\n", f"  ros_distro: {distro}\n"), encoding="utf-8")


def _raw_messages(reader: Any, given: str):
    """``reader.messages()`` with rosbags' read errors as :class:`JouError` (only around rosbags)."""
    try:
        yield from reader.messages()
    except read_errors() as err:
        raise _unreadable(given, err) from err


def _add_connection(writer: Any, conn: Any, ts: Any, ros2: bool) -> Any:
    msgdef = conn.msgdef.data or None
    if ros2:
        ext = conn.ext
        if msgdef and conn.digest:
            return writer.add_connection(conn.topic, conn.msgtype, msgdef=msgdef, rihs01=conn.digest,
                                         serialization_format=ext.serialization_format,
                                         offered_qos_profiles=ext.offered_qos_profiles)  # fmt: skip
        return writer.add_connection(conn.topic, conn.msgtype, typestore=ts, serialization_format=ext.serialization_format,
                                     offered_qos_profiles=ext.offered_qos_profiles)  # fmt: skip
    ext = conn.ext
    if msgdef and conn.digest:
        return writer.add_connection(conn.topic, conn.msgtype, msgdef=msgdef, md5sum=conn.digest,
                                     callerid=ext.callerid, latching=ext.latching)  # fmt: skip
    return writer.add_connection(conn.topic, conn.msgtype, typestore=ts, callerid=ext.callerid, latching=ext.latching)


def _edited(ts: Any, conn: Any, raw: bytes, k: int, time_ns: int, edit: Edit, ros2: bool, given: str) -> bytes:
    """The message's bytes after ``edit``: the original object if the edit changed nothing."""
    try:
        if ros2:
            msg = ts.deserialize_cdr(raw, conn.msgtype)
        else:
            msg = ts.deserialize_ros1(raw, conn.msgtype)
    except read_errors() as err:
        raise _unreadable(given, err) from err
    if not edit(k, time_ns, msg):
        return raw
    if ros2:
        return bytes(ts.serialize_cdr(msg, conn.msgtype, little_endian=raw[1] == 1))
    return bytes(ts.serialize_ros1(msg, conn.msgtype))


def read_covariances(path: str | os.PathLike, topic: str) -> dict[str, NDArray]:
    """The covariance fields of a topic's ``nav_msgs/Odometry`` messages, in bag order.

    Returns
    -------
    dict
        ``time_ns`` (n,) receive times, ``stamp_ns`` (n,) header stamps (int64 ns), ``pose`` and
        ``twist`` (n, 36) float64, row-major as in the message.

    Raises
    ------
    JouError
        A missing or unreadable bag, the topic absent or not nav_msgs/msg/Odometry.
    """
    from .reader import _Bag

    with _Bag(path) as bag:
        present = bag.topics()
        if topic not in present:
            raise JouError(f"{Path(path).name}: {topic}", f"topic not in the bag; topics present: {', '.join(present) or 'none'}")
        if present[topic] != "nav_msgs/msg/Odometry":
            raise JouError(f"{Path(path).name}: {topic}", f"expected nav_msgs/msg/Odometry, got {present[topic]}")
        conns = [c for c in bag.reader.connections if c.topic == topic]
        times, stamps, pose, twist = [], [], [], []
        for _, t, msg in bag.messages(conns):
            times.append(t)
            stamps.append(msg.header.stamp.sec * _NS + msg.header.stamp.nanosec)
            pose.append(np.asarray(msg.pose.covariance, dtype=float))
            twist.append(np.asarray(msg.twist.covariance, dtype=float))
    return {"time_ns": np.array(times, dtype=np.int64), "stamp_ns": np.array(stamps, dtype=np.int64),
            "pose": np.array(pose).reshape(-1, 36), "twist": np.array(twist).reshape(-1, 36)}  # fmt: skip


def convert_to_ros2(src: str | os.PathLike, dst: str | os.PathLike, storage: str = "sqlite3") -> Path:
    """A ROS2 copy of a ROS1 bag (rosbags' converter: ROS1 types to their ROS2 counterparts).

    ``storage`` is ``'sqlite3'`` or ``'mcap'``; ``dst`` a folder that does not exist yet.
    """
    from rosbags.convert import ConverterError, convert

    if storage not in ("sqlite3", "mcap"):
        raise JouError("storage", f"must be sqlite3 or mcap, got {storage!r}")
    src, dst = Path(src), Path(dst)
    if bag_storage(src) != "ros1":
        raise JouError(str(src), "expected a ROS1 *.bag to convert")
    if dst.exists():
        raise JouError(str(dst), "exists already")
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent))
    try:
        convert([src], tmpdir / dst.name, storage, 9, None, "file", None, None, [], [], [], [])
        os.replace(tmpdir / dst.name, dst)
    except ConverterError as err:
        raise JouError(str(src), f"cannot convert to ROS2: {err}") from err
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return dst
