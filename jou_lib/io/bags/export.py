"""Export: one columnar file (Parquet or CSV) per topic of a bag (:func:`export_bag`)."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from ...errors import JouError
from ..common import (
    _tmp_prefix, check_output, deferred_interrupts, ensure_folder, missing_folders, os_reason, raise_swallowed_interrupt, refuse_inputs,
    remove_empty_folders, user_umask,
)  # fmt: skip
from .codecs import SUPPORTED_MSGTYPES
from .reader import list_topics, read_topics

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
        import pyarrow.csv as pa_csv
        import pyarrow.parquet as pq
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
    tables = read_topics(path, wanted, progress=progress)
    temps: list[tuple[Path, Path]] = []
    made, done = missing_folders(out), False
    try:
        ensure_folder(out)
        for topic, target in targets.items():
            df = tables.pop(topic)  # free each table once written
            with deferred_interrupts():  # a signal is taken once the name is in temps: it is removed
                fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(target.name), suffix=".tmp", dir=out)
                os.close(fd)
                temps.append((Path(tmp), target))
            table = pa.Table.from_pandas(df, preserve_index=False)
            meta = {**(table.schema.metadata or {}), b"jou": json.dumps(df.attrs).encode()}
            table = table.replace_schema_metadata(meta)
            del df
            if fmt == "parquet":
                pq.write_table(table, tmp)
            else:
                pa_csv.write_csv(table, tmp)
            os.chmod(tmp, 0o666 & ~user_umask())
        raise_swallowed_interrupt()
        with deferred_interrupts():  # all files or none: an interrupt waits for the renames
            for tmp, target in temps:
                os.replace(tmp, target)
        done = True
    except (OSError, pa.ArrowException) as err:
        where = next((str(t) for tmp, t in temps[-1:]), str(out))
        reason = os_reason(err) if isinstance(err, OSError) else str(err)
        raise JouError(where, f"cannot write the export: {reason}") from err
    finally:
        for tmp, _ in temps:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
        if not done:
            remove_empty_folders(made)  # a failed export leaves no folder it made
    return list(targets.values())


