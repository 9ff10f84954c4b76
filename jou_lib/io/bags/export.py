"""Export: one columnar file (Parquet or CSV) per topic of a bag (:func:`export_bag`)."""

from __future__ import annotations

import contextlib
import functools
import json
import os
import sys
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import NDArray

from ...errors import JouError
from ..common import (
    _tmp_prefix, check_output, deferred_interrupts, ensure_folder, missing_folders, os_reason, raise_swallowed_interrupt, refuse_inputs,
    remove_empty_folders, user_umask,
)  # fmt: skip
from . import reader
from .codecs import SUPPORTED_MSGTYPES
from .common import Columns, _want_progress
from .fast import _FAST_CODECS, _R1Chunk, _R1Index, _read_fast_columns, _read_ros1_index, _index_topics
from .reader import _check_topics, list_topics, read_columns
from .records import _Surprise

# --------------------------------------------------------------------------------------------
# Export: one columnar file per topic
# --------------------------------------------------------------------------------------------

#: The file formats of :func:`export_bag` and their suffixes.
EXPORT_FORMATS = {"parquet": ".parquet", "csv": ".csv"}


def export_name(topic: str) -> str:
    """The file stem of a topic's export: its name parts joined by ``_``.

    ``'/jackal_velocity_controller/odom'`` → ``'jackal_velocity_controller_odom'``.
    """
    return "_".join(part for part in topic.split("/") if part)


#: ``jou export`` holds at most about this many bytes of tables at a time: a bag whose tables are
#: larger is read and written in consecutive ranges of its chunks, one row group per range (a
#: 1-hour bag of five topics: 108 MB of tables, four ranges), so memory does not grow with the bag.
EXPORT_RANGE_BYTES = 32 * 1024 * 1024


def export_bag(
    path: str | os.PathLike,
    out_dir: str | os.PathLike,
    topics: Iterable[str] | None = None,
    fmt: str = "parquet",
    progress: bool | None = None,
) -> list[Path]:
    """Write topics of a bag to one columnar file per topic (what bagpy's CSV export does).

    Each file holds the table of :func:`read_topics` (``stamp_ns``, ``time_ns`` as int64
    nanoseconds, then the type's columns). Parquet files (pyarrow) keep the dtypes and
    ``df.attrs`` (``pyarrow.parquet.read_table(f).to_pandas()`` gives the table back, attrs
    included); CSV files have a header line, floats in their shortest round-trip form and NaN as
    an empty field. Files are named after the topic (:func:`export_name`, e.g.
    ``jackal_velocity_controller_odom.parquet``). All files are written to temporary names
    first and renamed into place at the end, so a failure leaves none behind; existing files
    are replaced.

    The tables go to pyarrow without pandas and without a copy. Parquet columns are written plain
    (no dictionary encoding: 4–5 times faster to write, and smaller, on every bag measured) and
    snappy-compressed. A ROS1 bag whose tables exceed :data:`EXPORT_RANGE_BYTES` is read and
    written range of chunks by range (a Parquet row group each; the CSV bytes are the same), when
    the fast reader reads all its topics and their times do not go back across the ranges;
    otherwise the whole tables are read first.

    Parameters
    ----------
    path : str or path-like
        The bag (as :func:`read_topics`).
    out_dir : str or path-like
        The folder to write into (created if needed).
    topics : iterable of str, optional
        The topics to export; default: every topic of a supported type (:data:`SUPPORTED_MSGTYPES`).
    fmt : {'parquet', 'csv'}
    progress : bool or None
        As :func:`read_topics`.

    Returns
    -------
    list of Path
        The files written, in the order of the topics.

    Raises
    ------
    JouError
        As :func:`read_topics`; for an unknown format, two topics with the same file name, or
        a file that cannot be written (``where`` is the file).
    """
    if fmt not in EXPORT_FORMATS:
        raise JouError(os.fspath(out_dir), f"format must be one of {', '.join(EXPORT_FORMATS)}, not {fmt!r}")
    try:
        import pyarrow as pa
    except ImportError as err:  # pragma: no cover - pyarrow is in environment.txt
        raise JouError(os.fspath(out_dir), f"exporting needs pyarrow ({err})") from err
    if topics is None:
        wanted = [t for t, mt in list_topics(path).items() if mt in SUPPORTED_MSGTYPES]
    else:
        wanted = [topics] if isinstance(topics, str) else list(dict.fromkeys(topics))
    out = check_output(out_dir, folder=True)
    targets: dict[str, Path] = {}
    for topic in wanted:
        stem = export_name(topic)
        target = out / f"{stem or 'root'}{EXPORT_FORMATS[fmt]}"
        clash = next((t for t, p in targets.items() if p == target), None)
        if clash is not None:
            raise JouError(str(target), f"topics {clash} and {topic} would both be written here")
        targets[topic] = target
    for target in targets.values():
        check_output(target)
    refuse_inputs(targets.values(), [path])
    ranges = _ranges(path, wanted)
    tables = read_columns(path, wanted, progress=progress) if ranges is None else None
    temps: dict[str, Path] = {}
    writing = [str(out)]  # the file being written, for the error message
    made, done = missing_folders(out), False
    try:
        ensure_folder(out)
        with deferred_interrupts():  # a signal is taken once the names are in temps: they are removed
            for topic, target in targets.items():
                fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(target.name), suffix=".tmp", dir=out)
                os.close(fd)
                temps[topic] = Path(tmp)
        if ranges is not None and not _write_ranges(path, *ranges, fmt, temps, targets, writing, progress):
            tables = read_columns(path, wanted, progress=progress)  # the ranges could not be read so
        if tables is not None:
            for topic, target in targets.items():
                writing[0] = str(target)
                _write_table(arrow_table(tables.pop(topic)), temps[topic], fmt)  # the arrays: freed once written
        for tmp in temps.values():
            os.chmod(tmp, 0o666 & ~user_umask())
        raise_swallowed_interrupt()
        with deferred_interrupts():  # all files or none: an interrupt waits for the renames
            for topic, target in targets.items():
                os.replace(temps[topic], target)
        done = True
    except (OSError, pa.ArrowException) as err:
        reason = os_reason(err) if isinstance(err, OSError) else str(err)
        raise JouError(writing[0], f"cannot write the export: {reason}") from err
    finally:
        for tmp in temps.values():
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
        if not done:
            remove_empty_folders(made)  # a failed export leaves no folder it made
    return list(targets.values())


def _write_table(table: Any, where: Path, fmt: str) -> None:
    import pyarrow.csv as pa_csv
    import pyarrow.parquet as pq

    if fmt == "parquet":
        pq.write_table(table, where, use_dictionary=False)
    else:
        pa_csv.write_csv(table, where)


def _ranges(path: str | os.PathLike, wanted: list[str]) -> tuple[_R1Index, dict[str, str], list[list[_R1Chunk]]] | None:
    """The bag's index, the topics' types and the ranges of chunks of a streamed export, or None:
    export the whole tables (not a ROS1 bag the fast reader reads, a PoseArray topic — its columns
    are the largest pose count of the whole topic —, or tables within one range)."""
    if not reader.FAST_READER:
        return None
    try:
        index = _read_ros1_index(Path(path))
    except _Surprise:
        return None
    specs = _check_topics(path, _index_topics(index), wanted)
    if any(mt not in _FAST_CODECS or _FAST_CODECS[mt].block < 0 for mt in specs.values()):
        return None
    row = {c.id: 8 * (2 + sum(len(names) for _, names, _ in _FAST_CODECS[specs[c.topic]].runs))
           for c in index.connections if c.topic in specs}  # fmt: skip
    ranges: list[list[_R1Chunk]] = []
    size = 0
    for chunk in index.chunks:
        need = sum(row.get(conn, 0) * count for conn, count in chunk.counts.items())
        if not need:
            continue
        if not ranges or size + need > EXPORT_RANGE_BYTES:
            ranges.append([])
            size = 0
        ranges[-1].append(chunk)
        size += need
    return (index, specs, ranges) if len(ranges) > 1 else None


def _write_ranges(
    path: str | os.PathLike,
    index: _R1Index,
    specs: dict[str, str],
    ranges: list[list[_R1Chunk]],
    fmt: str,
    temps: dict[str, Path],
    targets: dict[str, Path],
    writing: list[str],
    progress: bool | None,
) -> bool:
    """Write every topic's file range by range (a Parquet row group each); False when a range
    is not for the fast reader (a surprise) or a topic's times go back across two ranges (rosbags'
    order would interleave them): then the files must be written anew from the whole tables."""
    import pyarrow.csv as pa_csv
    import pyarrow.parquet as pq

    several = {t for t in specs if sum(c.topic == t for c in index.connections) > 1}
    writers: dict[str, Any] = {}
    last: dict[str, int] = {}
    empty: dict[str, Columns] = {}
    bar = None
    if _want_progress(progress, Path(path)):
        from tqdm import tqdm

        ids = {c.id for c in index.connections if c.topic in specs}
        total = sum(k for ch in index.chunks for cid, k in ch.counts.items() if cid in ids)
        bar = tqdm(total=total, unit="msg", unit_scale=True, desc=Path(path).name, file=sys.stderr)
    try:
        for chunks in ranges:
            try:
                cols, _ = _read_fast_columns(path, _R1Index(index.connections, chunks), specs, False, strict=True)
            except _Surprise:
                return False
            for topic, c in cols.items():
                times = c.data["time_ns"]
                if not len(times):
                    empty.setdefault(topic, c)
                    continue
                if topic in last and (times[0] < last[topic] or (topic in several and times[0] == last[topic])):
                    return False
                last[topic] = int(times[-1])
                writing[0] = str(targets[topic])
                table = arrow_table(c)
                if topic not in writers:  # the schema's metadata: the attrs of the topic's first message
                    open_ = pq.ParquetWriter if fmt == "parquet" else pa_csv.CSVWriter
                    options = {"use_dictionary": False} if fmt == "parquet" else {}
                    writers[topic] = open_(temps[topic], table.schema, **options)
                writers[topic].write_table(table)
                if bar is not None:
                    bar.update(len(times))
            cols = c = table = None  # this range's arrays go before the next range is read
        for topic in specs:
            if topic not in writers:  # no message in any range
                writing[0] = str(targets[topic])
                _write_table(arrow_table(empty[topic]), temps[topic], fmt)
    finally:
        for topic, writer in writers.items():
            writing[0] = str(targets[topic])
            writer.close()
        if bar is not None:
            bar.close()
    return True


def arrow_table(cols: Columns) -> Any:
    """A topic's :class:`~.common.Columns` as a ``pyarrow.Table``, the arrays taken without a copy,
    with the schema metadata ``pyarrow.Table.from_pandas(frame_of(cols), preserve_index=False)``
    writes (``pandas``: the columns' dtypes and the ``attrs``, so ``to_pandas()`` gives the
    DataFrame back) and the ``attrs`` once more under ``jou``. NaN becomes null, as there."""
    import pyarrow as pa

    arrays = [_arrow_array(pa, v) for v in cols.data.values()]
    meta = {
        "index_columns": [],
        "column_indexes": [],
        "columns": [{"name": name, "field_name": name, "pandas_type": str(v.dtype), "numpy_type": str(v.dtype),
                     "metadata": None} for name, v in cols.data.items()],  # fmt: skip
        "attributes": cols.attrs,
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": _pandas_version(),
    }
    metadata = {b"pandas": json.dumps(meta).encode(), b"jou": json.dumps(cols.attrs).encode()}
    return pa.Table.from_arrays(arrays, names=list(cols.data), metadata=metadata)


def _arrow_array(pa: Any, values: NDArray[Any]) -> Any:
    """A 1-D numeric array as a ``pyarrow.Array`` over the same memory (``pa.array`` would import
    pandas); NaN is null, as ``pa.array(values, from_pandas=True)`` makes it."""
    if values.dtype == object:  # nmea_msgs/Sentence's text: a list of str (copied)
        return pa.array(values.tolist(), pa.string())
    values = np.ascontiguousarray(values)
    valid = None
    nulls = 0
    if values.dtype.kind == "f":
        isnan = np.isnan(values)
        nulls = int(isnan.sum())
        if nulls:
            valid = pa.py_buffer(np.packbits(~isnan, bitorder="little"))
    return pa.Array.from_buffers(pa.from_numpy_dtype(values.dtype), len(values), [valid, pa.py_buffer(values)], nulls)


@functools.cache
def _pandas_version() -> str:
    """The installed pandas's version, without importing it (``to_pandas()`` reads it back)."""
    from importlib.metadata import version

    return version("pandas")
