"""Reading the numeric CSV logs of the importers, with errors that name the file and the line.

pandas' reader would be shorter, but a malformed row must become one line naming ``FILE:LINE``
and the column, which its errors do not say; the logs are small (≤ 10⁴ rows), so a plain
:mod:`csv` loop is fast enough and clearer.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..io.common import read_text
from ..errors import JouError

__all__ = ["NumericTable", "find_header", "read_numeric_csv"]


def find_header(reader, where: str, expected: str) -> tuple[list[str], int]:
    """The first line of ``reader`` (a :func:`csv.reader`) that is neither blank nor a ``#`` comment, as
    the header's stripped names, and its line number; a JouError at ``where`` for a file without one
    (``expected``: what it should have been, e.g. ``'a CSV with a header line (e.g. time,speed,steering)'``)."""
    for lineno, row in enumerate(reader, start=1):
        if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#"):
            return [c.strip() for c in row], lineno
    raise JouError(where, f"empty file, expected {expected}")


class NumericTable:
    """Columns of a numeric CSV file and the file line of every row.

    Attributes
    ----------
    path : str
        The file as given.
    columns : dict of str to ndarray, shape (n,)
        float64, or int64 for the integer columns.
    lines : ndarray of int, shape (n,)
        1-based line number of each row in the file (for error messages).
    """

    def __init__(self, path: str, columns: dict[str, NDArray], lines: NDArray[np.int64]) -> None:
        self.path = path
        self.columns = columns
        self.lines = lines

    def __len__(self) -> int:
        return len(self.lines)

    def where(self, row: int) -> str:
        """``FILE:LINE`` of data row ``row`` (0-based)."""
        return f"{self.path}:{int(self.lines[row])}"


def read_numeric_csv(
    path: str | os.PathLike,
    required: Sequence[str],
    kind: str,
    integer: Sequence[str] = (),
    int_range: dict[str, tuple[int, int]] | None = None,
) -> NumericTable:
    """The ``required`` columns of a CSV file with a header line, every value finite.

    Parameters
    ----------
    path : path
    required : column names that must be in the header (others are ignored)
    kind : what the file is, for messages (``'Kobuki log'``)
    integer : columns that must hold integers (read as int64)
    int_range : inclusive (low, high) per integer column

    Raises
    ------
    JouError
        ``FILE``: missing or empty file, missing columns; ``FILE:LINE``: a row with the wrong
        number of fields, a value that is not a number (or not an integer), NaN or inf, an integer
        out of range.
    """
    where = os.fspath(path)
    text = read_text(Path(path))
    rows = csv.reader(text.splitlines())
    header: list[str] | None = None
    header_line = 0
    for lineno, row in enumerate(rows, start=1):
        if row and any(c.strip() for c in row):
            header, header_line = [c.strip() for c in row], lineno
            break
    if header is None:
        raise JouError(where, f"empty file, expected a {kind} with a header line")
    missing = [c for c in required if c not in header]
    if missing:
        raise JouError(f"{where}:{header_line}", f"{kind}: header lacks column(s) {', '.join(missing)}")
    idx = {c: header.index(c) for c in required}
    ints = set(integer)
    ranges = int_range or {}
    values: dict[str, list] = {c: [] for c in required}
    lines: list[int] = []
    for lineno, row in enumerate(rows, start=header_line + 1):
        if not row or not any(c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise JouError(f"{where}:{lineno}", f"{kind}: {len(row)} fields, the header has {len(header)}")
        for c, j in idx.items():
            cell = row[j].strip()
            if c in ints:
                try:
                    v = int(cell)
                except ValueError:
                    raise JouError(f"{where}:{lineno}", f"{kind}: {c} is not an integer ({cell!r})") from None
                lo, hi = ranges.get(c, (-(2**63), 2**63 - 1))
                if not lo <= v <= hi:
                    raise JouError(f"{where}:{lineno}", f"{kind}: {c} = {v} is outside [{lo}, {hi}]")
            else:
                try:
                    v = float(cell)
                except ValueError:
                    raise JouError(f"{where}:{lineno}", f"{kind}: {c} is not a number ({cell!r})") from None
                if not math.isfinite(v):
                    raise JouError(f"{where}:{lineno}", f"{kind}: {c} is not finite ({cell})")
            values[c].append(v)
        lines.append(lineno)
    if not lines:
        raise JouError(where, f"{kind}: no data rows after the header")
    cols = {c: np.asarray(v, dtype=np.int64 if c in ints else np.float64) for c, v in values.items()}
    return NumericTable(where, cols, np.asarray(lines, dtype=np.int64))
