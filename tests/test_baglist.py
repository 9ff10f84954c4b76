"""Tests of jou_lib.io.baglist: the thesis's baglist format (§5.4.3) and its errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from jou_lib.io.baglist import Baglist, parse_baglist
from jou_lib.errors import JouError

NS = 1_000_000_000

# --- baglists --------------------------------------------------------------------------------


def _touch(folder: Path, *names: str) -> None:
    for n in names:
        (folder / n).write_bytes(b"")


def test_parse_baglist_format(tmp_path):
    _touch(tmp_path, "a.bag", "b c.bag")
    sub = tmp_path / "lists"
    sub.mkdir()
    (sub / "x.bag").write_bytes(b"")
    f = tmp_path / "straight.baglist"
    f.write_text(
        "# a comment\n\n"
        '   LEFT "straight # 1"   # trailing comment\n'
        "a.bag 13\n"
        "# b.bag 5\n"
        '"b c.bag" 2 # spaces in the name\n'
        "lists/x.bag\t7\n"
    )
    bl = parse_baglist(f)
    assert isinstance(bl, Baglist)
    assert bl.side == "LEFT" and bl.title == "straight # 1"
    assert [(e.bag, e.loops, e.line) for e in bl.entries] == [
        (tmp_path / "a.bag", 13, 4),
        (tmp_path / "b c.bag", 2, 6),
        (tmp_path / "lists" / "x.bag", 7, 7),
    ]
    bag, loops, line = bl.entries[0]  # entries unpack as (bag, loops, line)
    assert loops == 13 and line == 4
    with pytest.raises(AttributeError):
        bl.side = "RIGHT"  # frozen


def test_parse_baglist_unquoted_title_and_right(tmp_path):
    _touch(tmp_path, "a.bag")
    f = tmp_path / "t.txt"
    f.write_text("right vtheta 0.1 forward\na.bag 1\n")
    bl = parse_baglist(f)
    assert bl.side == "RIGHT" and bl.title == "vtheta 0.1 forward"
    f.write_text("LEFT\na.bag 1\n")
    assert parse_baglist(f).title == "t"  # no title: the file's stem


@pytest.mark.parametrize(
    "text, line, what",
    [
        ('MIDDLE "x"\na.bag 1\n', 1, "LEFT or RIGHT"),
        ('a.bag 3\n', 1, "LEFT or RIGHT"),
        ('# c\nLEFT "x" extra\na.bag 1\n', 2, "extra fields"),
        ('LEFT "x"\na.bag\n', 2, "missing the count"),
        ('LEFT "x"\n\na.bag 0\n', 3, "positive integer"),
        ('LEFT "x"\na.bag -2\n', 2, "positive integer"),
        ('LEFT "x"\na.bag 2.5\n', 2, "positive integer"),
        ('LEFT "x"\na.bag three\n', 2, "positive integer"),
        ('LEFT "x"\na.bag 1\nmissing.bag 4\n', 3, "bag file missing"),
        ('LEFT "x"\na.bag 1 2\n', 2, "extra fields"),
        ('LEFT "x"\na.bag 1\na.bag 2\n', 3, "listed twice"),
        ("# only comments\n\n", 2, "empty baglist"),
        ("", 1, "empty baglist"),
        ('# c\nLEFT "x"\n# a.bag 1\n', 2, "no bags"),
        ('LEFT "x\na.bag 1\n', 1, "cannot parse"),
    ],
)
def test_parse_baglist_errors(tmp_path, text, line, what):
    _touch(tmp_path, "a.bag")
    f = tmp_path / "bad.baglist"
    f.write_text(text)
    with pytest.raises(JouError) as info:
        parse_baglist(f)
    assert info.value.where == f"{f}:{line}"
    assert what in info.value.what
    assert str(info.value).startswith(f"{f}:{line}: ")


def test_parse_baglist_missing_file(tmp_path):
    with pytest.raises(JouError, match="no such baglist"):
        parse_baglist(tmp_path / "nope.baglist")


