"""File I/O shared by every reader and writer of jou's files (the modules of :mod:`jou_lib.formats`).

Outputs are atomic: written to a temporary file beside the target, then renamed, so a failed
run never leaves a half-written file behind. Inputs are read with errors that name the file.
"""

from __future__ import annotations

import contextlib
import csv
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import yaml

from ..errors import JouError

__all__ = ["atomic_write", "read_text", "read_csv_rows", "read_yaml", "parse_bool"]


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator:
    """Open a temporary file next to ``path``; on success rename it onto ``path``.

    On any exception inside the ``with`` block the temporary file is removed and ``path``
    is left untouched (absent if it did not exist).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def read_text(path: str | os.PathLike) -> str:
    """The text of a file; a missing or unreadable file is a :class:`JouError` naming it."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise JouError(str(path), "no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise JouError(str(path), f"cannot read: {err}") from err


def read_csv_rows(path: str | os.PathLike, required: Sequence[str], kind: str) -> csv.DictReader:
    """A CSV file's rows (``#`` lines are comments) after checking the header has ``required``.

    ``kind`` names the expected file in the errors (``'STATS.csv'``, ``'LEGS.csv'``).
    """
    lines = [ln for ln in read_text(path).splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise JouError(str(path), f"empty file, expected a {kind} header")
    reader = csv.DictReader(lines)
    missing = [c for c in required if c not in (reader.fieldnames or [])]
    if missing:
        raise JouError(f"{path}: header", f"missing column(s) {', '.join(missing)}")
    return reader


def read_yaml(path: str | os.PathLike):
    """A YAML document (safe loader); a missing file or bad YAML is a :class:`JouError` naming it."""
    try:
        return yaml.safe_load(read_text(path))
    except yaml.YAMLError as err:
        msg = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise JouError(str(path), f"cannot read YAML: {msg}") from None


def parse_bool(text: str) -> bool:
    """``true``/``false`` (also 1/0, yes/no, any case) of a table's ``imu_ok`` field."""
    t = text.strip().lower()
    if t in ("true", "1", "yes"):
        return True
    if t in ("false", "0", "no"):
        return False
    raise ValueError(f"imu_ok must be true or false, got {text!r}")
