"""The command line as the fault tests call it: ``jou ARGV`` in this process, and the check that a
refusal is one line naming its place (shared by the fault, matrix, importer and rosparam tests)."""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path

import pytest

from jou_lib.cli import main


def run(argv, capsys=None) -> tuple[int, str, str]:
    """``jou ARGV``: exit status, stdout, stderr (through ``capsys`` when given, else redirected)."""
    argv = [str(a) for a in argv]
    if capsys is not None:
        code = main(argv)
        out, err = capsys.readouterr()
        return code, out, err
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def one_error(code: int, err: str, *expect: str) -> str:
    """Exit 1 and exactly one line ``jou: error: <where>: <what>`` holding every ``expect``: no
    traceback, no raw warning."""
    assert code == 1, err
    assert "Traceback" not in err and "Warning" not in err, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("jou: error: ") and ": " in lines[0][12:], err
    for e in expect:
        assert e in lines[0], lines[0]
    return lines[0]


def unwritable_folder() -> Path:
    """A folder that refuses new files even to root (/sys); skip where there is none."""
    d = Path("/sys")
    try:
        fd = os.open(d / "jou-probe", os.O_CREAT | os.O_WRONLY, 0o600)
    except OSError:
        return d
    os.close(fd)
    os.unlink(d / "jou-probe")
    pytest.skip("no folder that refuses writes to this user")
