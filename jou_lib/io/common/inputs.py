"""Inputs read with errors that name the file: regular files only, UTF-8 text (a byte-order mark
accepted), CSV rows under a checked header, and one CSV line written as the reader reads it.
"""

from __future__ import annotations

import csv
import io
import os
import stat
from collections.abc import Iterable, Sequence
from pathlib import Path

from ...errors import JouError
from .outputs import os_reason

__all__ = ["require_regular_file", "read_text", "read_csv_rows", "csv_line"]


# --- inputs ----------------------------------------------------------------------------------


def require_regular_file(path: str | os.PathLike, *, folder_ok: bool = False, what: str = "file") -> Path:
    """``path`` if it is a regular file (or, with ``folder_ok``, a folder); a missing file, a
    folder, a device (``/dev/zero``), a FIFO or a socket is a :class:`JouError` naming it."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise JouError(str(path), f"no such {what}") from None
    except OSError as err:
        raise JouError(str(path), f"cannot read: {os_reason(err)}") from err
    if stat.S_ISDIR(st.st_mode):
        if folder_ok:
            return path
        raise JouError(str(path), f"is a folder, not a {what}")
    if not stat.S_ISREG(st.st_mode):
        raise JouError(str(path), "not a regular file (a device, FIFO or socket): refused" + ("" if what == "file" else f" as a {what}"))
    return path


def read_text(path: str | os.PathLike, what: str = "file") -> str:
    """The text of a regular file (UTF-8, a byte-order mark dropped); a missing, unreadable or
    non-regular file is a :class:`JouError` naming it."""
    path = require_regular_file(path, what=what)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise JouError(str(path), f"cannot read: {os_reason(err)}") from err
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise JouError(str(path), f"cannot read: not UTF-8 text (byte {err.start})") from None


def read_csv_rows(path: str | os.PathLike, required: Sequence[str], kind: str) -> csv.DictReader:
    """A CSV file's rows after checking the header has ``required`` and no column twice.

    ``#`` lines are comments only before the header (a data row may start with ``#``: a
    trajectory title); blank lines are skipped; quoted fields may hold commas, quotes and
    newlines (the :mod:`csv` rules). ``kind`` names the expected file in the errors
    (``'STATS.csv'``, ``'LEGS.csv'``).
    """
    text = read_text(path)
    pos = 0
    while pos < len(text):  # leading comment and blank lines
        end = text.find("\n", pos)
        end = len(text) if end < 0 else end + 1
        line = text[pos:end]
        if line.strip() and not line.lstrip().startswith("#"):
            break
        pos = end
    body = text[pos:]
    if not body.strip():
        raise JouError(str(path), f"empty file, expected a {kind} header")
    reader = csv.DictReader(io.StringIO(body, newline=""))
    try:
        names = reader.fieldnames or []
    except csv.Error as err:
        raise JouError(f"{path}: header", f"cannot read: {err}") from None
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise JouError(f"{path}: header", f"column(s) given twice: {', '.join(dup)}")
    missing = [c for c in required if c not in names]
    if missing:
        raise JouError(f"{path}: header", f"missing column(s) {', '.join(missing)}")
    return reader


def csv_line(fields: Iterable) -> str:
    """One CSV row as :class:`csv.writer` writes it (minimal quoting, ``\n`` ends the line), but a
    field with a carriage return is quoted too (the csv module leaves a lone ``\r`` bare when the
    line terminator is ``\n``, and its reader then breaks the row there)."""
    out = []
    for f in fields:
        f = str(f)
        if any(c in f for c in ',"\n\r'):
            f = '"' + f.replace('"', '""') + '"'
        out.append(f)
    return ",".join(out) + "\n"
