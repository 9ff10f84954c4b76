"""Reading bags into stamped tables: :func:`list_topics`, :func:`read_columns` (numpy arrays, no
pandas), :func:`read_topics` and :func:`read_topic` (DataFrames of those arrays).

ROS1 bags of the supported types go through the fast reader (:mod:`.fast`); everything else —
ROS2 bags, unindexed or damaged bags, non-standard message definitions — through rosbags'
``AnyReader``, message by message. The two give identical tables (``tests/test_bags_fast.py``).

Importing this module and reading a bag into arrays imports numpy (and lz4 for lz4 chunks), never
pandas, pyarrow or, on the fast path, rosbags: a process that only needs arrays does not pay
pandas' import (0.4–0.6 s on the machine of ``benchmarks/README.md``, about as long as reading a
1-h bag there). What only the rosbags path or an error needs (rosbags, sqlite3,
:mod:`jou_lib.io.common`) is imported there.
"""

from __future__ import annotations

import functools
import os
import struct
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

from ...errors import JouError
from .codecs import _CODECS, INT_COLUMNS, _Codec, _supported_text, columns
from .common import _NS, Columns, _unreadable, _want_progress, _where_topic, frame_of
from .fast import _index_topics, _read_fast_columns, _read_ros1_index
from .records import _Surprise

#: Everything that rosbags (and the libraries under it) raise on a file that is not a bag, is
#: truncated or is corrupt. Only ever caught around rosbags' own calls, never around jou code.
#: OSError: bz2 "Invalid data stream", unreadable file; RuntimeError: lz4 frame errors;
#: AssertionError: rosbags' internal consistency asserts on a damaged ROS1 index.


@functools.cache
def read_errors() -> tuple[type[BaseException], ...]:
    """The exception classes above (a function: the rosbags modules that define them are imported
    when a bag is read through rosbags, not when this module is; ``except read_errors()`` evaluates
    it only when an exception is raised)."""
    import sqlite3  # a ROS2 .db3 bag's errors: imported with rosbags, not by the fast path

    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Ros1ReaderError
    from rosbags.rosbag2 import ReaderError as Ros2ReaderError
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    return (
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


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


class _Bag:
    """An open :class:`AnyReader` whose rosbags errors become :class:`JouError`."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.given = os.fspath(path)
        self.path = Path(path)
        if not self.path.exists():
            raise JouError(self.given, "no such file or directory")
        from ..common import require_regular_file  # here: the fast path needs none of jou_lib.io.common

        require_regular_file(self.path, folder_ok=True, what="bag")  # /dev/zero would be read forever
        if self.path.is_file() and self.path.suffix != ".bag" and self._has_ros1_magic():
            raise JouError(self.given, "this is a ROS1 bag, but ROS1 bags must be named *.bag to be read")
        from rosbags.highlevel import AnyReader  # here: the fast ROS1 path needs none of it
        from rosbags.typesys import Stores, get_typestore

        ros2 = self.path.suffix != ".bag"  # AnyReader's own rule
        default = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
        try:
            self.reader = AnyReader([self.path], default_typestore=default)
            self.reader.open()
        except read_errors() as err:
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
        except read_errors() as err:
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
        except read_errors() as err:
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


class _Table:
    """Rows of one topic, accumulated as plain Python lists during the pass over the bag (a plain
    class: :mod:`dataclasses` would add ``inspect`` to the reader's imports)."""

    def __init__(self, topic: str, msgtype: str, codec: _Codec) -> None:
        self.topic, self.msgtype, self.codec = topic, msgtype, codec
        self.stamps: list[int] = []
        self.times: list[int] = []
        self.rows: list[tuple[float, ...]] = []
        self.frame_id = self.child_frame_id = ""

    def first(self, msg: Any) -> None:
        """Take the frame ids of the first message."""
        if self.codec.stamped:
            self.frame_id = str(msg.header.frame_id)
        self.child_frame_id = str(getattr(msg, "child_frame_id", "") or "")

    def columns(self, bag_name: str) -> Columns:
        """The finished table's columns, built from the lists (each column contiguous)."""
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
        if self.codec.text:  # nmea_msgs/Sentence: the text, as Python strings
            data["sentence"] = np.array([r[0] for r in self.rows], dtype=object)
            return Columns(data, attrs)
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
        values = np.ascontiguousarray(values.T)  # a row per column
        for j, name in enumerate(names):
            data[name] = values[j]
        for name, dtype in INT_COLUMNS.items():
            if name in data:
                data[name] = data[name].astype(dtype)
        return Columns(data, attrs)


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


def read_topics(
    path: str | os.PathLike, topics: Iterable[str], progress: bool | None = None
) -> dict[str, pd.DataFrame]:
    """Read several topics of a bag into stamped tables, in one pass over the bag.

    ``stamp_ns`` is the **header stamp** of each message (``header.stamp``); for unstamped
    ``geometry_msgs/msg/Twist`` it is the bag receive time. ``time_ns`` is always the bag
    receive time, and rows are in bag order (by ``time_ns``). Columns and ``df.attrs`` are
    described in the module docstring and ``docs/CONTRACTS.md``.

    Each DataFrame is made of :func:`read_columns`' arrays, taken without a copy; a caller that
    needs no DataFrame calls that and does not import pandas.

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
    return {topic: frame_of(cols) for topic, cols in read_columns(path, topics, progress).items()}


def read_topic_columns(path: str | os.PathLike, topic: str, progress: bool | None = None) -> Columns:
    """Read one topic of a bag into numpy arrays; see :func:`read_columns` (:func:`read_topic`
    without pandas).

    Parameters
    ----------
    path : str or path-like
    topic : str
    progress : bool or None

    Returns
    -------
    Columns

    Raises
    ------
    JouError
        As :func:`read_topics`.
    """
    return read_columns(path, [topic], progress=progress)[topic]


def read_columns(path: str | os.PathLike, topics: Iterable[str], progress: bool | None = None) -> dict[str, Columns]:
    """Read several topics of a bag into numpy arrays, without pandas: :func:`read_topics`'s tables
    before they are DataFrames.

    ``read_topics(path, topics)[t]`` is ``read_columns(path, topics)[t].frame()``: the same column
    names in the same order, dtypes, values and ``attrs`` (the DataFrame takes these arrays without
    a copy). Neither path imports pandas (the fast one no rosbags either), so a process that
    needs arrays starts and ends without pandas' import.

    Parameters
    ----------
    path : str or path-like
        As :func:`read_topics`.
    topics : iterable of str
        As :func:`read_topics`.
    progress : bool or None
        As :func:`read_topics`.

    Returns
    -------
    dict
        Topic → :class:`~.common.Columns`, in the order asked for: ``.data`` maps each column name
        (``stamp_ns``, ``time_ns``, then :func:`columns` of the type) to a 1-D C-contiguous array
        (int64 times in ns, float64 values, int8 ``status``), all of one length; ``.attrs`` is
        the table's ``attrs`` (``bag``, ``topic``, ``msgtype``, ``frame_id``, ``child_frame_id``,
        PoseArray's ``n_poses``).

    Raises
    ------
    JouError
        As :func:`read_topics`.

    Examples
    --------
    >>> cols = read_columns("run.bag", ["/odom"])["/odom"]  # doctest: +SKIP
    >>> t_s = (cols.data["time_ns"] - cols.data["time_ns"][0]) / 1e9  # doctest: +SKIP
    """
    wanted = [topics] if isinstance(topics, str) else list(dict.fromkeys(topics))
    try:
        if not FAST_READER:
            raise _Surprise
        index = _read_ros1_index(Path(path))
    except _Surprise:
        return _read_rosbags_columns(path, wanted, progress)
    specs = _check_topics(path, _index_topics(index), wanted)
    if not specs:
        return {}
    try:
        tables, slow = _read_fast_columns(path, index, specs, progress)
    except _Surprise:
        return _read_rosbags_columns(path, wanted, progress)
    if slow:
        tables.update(_read_rosbags_columns(path, slow, progress))
    return {topic: tables[topic] for topic in specs}


def _read_rosbags(path: str | os.PathLike, wanted: list[str], progress: bool | None) -> dict[str, pd.DataFrame]:
    """:func:`read_topics` through rosbags' ``AnyReader``, deserialising message by message."""
    return {topic: frame_of(cols) for topic, cols in _read_rosbags_columns(path, wanted, progress).items()}


def _read_rosbags_columns(path: str | os.PathLike, wanted: list[str], progress: bool | None) -> dict[str, Columns]:
    """:func:`_read_rosbags`'s columns."""
    with _Bag(path) as bag:
        specs = _check_topics(path, bag.topics(), wanted)
        tables = {topic: _Table(topic, mt, _CODECS[mt]) for topic, mt in specs.items()}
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
    return {topic: tab.columns(name) for topic, tab in tables.items()}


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


