"""Small helpers shared by the reader, the fast reader and the export: error places, progress."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

if TYPE_CHECKING:
    import pandas as pd
    from numpy.typing import NDArray

from ...errors import JouError

_NS = 1_000_000_000


class Columns(NamedTuple):
    """A topic's table as numpy arrays (what :func:`~.reader.read_columns` returns): what
    :func:`frame_of` makes a DataFrame of, and what :func:`~.export.export_bag` writes without pandas."""

    data: dict[str, NDArray[Any]]  # column name → 1-D array, in the table's column order
    attrs: dict[str, Any]  # the DataFrame's ``attrs``

    def frame(self) -> pd.DataFrame:
        """The table as :func:`~.reader.read_topics` returns it (:func:`frame_of`: imports pandas)."""
        return frame_of(self)


def frame_of(cols: Columns) -> pd.DataFrame:
    """The DataFrame of a topic's columns (the arrays are taken, not copied)."""
    import pandas as pd  # here: reading a bag needs no pandas until the tables are made

    df = pd.DataFrame(cols.data, copy=False)
    df.attrs.update(cols.attrs)
    return df

#: A bag larger than this (bytes) gets a progress bar when ``progress=None`` and stderr is a tty.
PROGRESS_MIN_BYTES = 50 * 1024 * 1024


def _where_topic(path: str | os.PathLike, topic: str) -> str:
    """``'<bag name>: <topic>'``, the place of a topic-level error."""
    return f"{Path(path).name}: {topic}"


def _unreadable(where: str, err: BaseException) -> JouError:
    reason = str(err) or type(err).__name__
    return JouError(where, f"cannot read as a ROS bag (not a bag, truncated or corrupt): {reason}")


def _bag_size(p: Path) -> int:
    if p.is_dir():
        return sum(f.stat().st_size for f in p.iterdir() if f.is_file())
    return p.stat().st_size


def _want_progress(progress: bool | None, path: Path) -> bool:
    if progress is not None:
        return bool(progress)
    return _bag_size(path) > PROGRESS_MIN_BYTES and sys.stderr.isatty()


