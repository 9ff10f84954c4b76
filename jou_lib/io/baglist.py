"""Baglists, the thesis's format for the recordings of one trajectory (§5.4.3).

A baglist names the side of the robot whose reflector triplet faces the laser tracker, a title
(the trajectory), and the bags with the count of complete loops wanted from each.
"""

from __future__ import annotations

import os
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from ..errors import JouError

__all__ = ["SIDES", "BaglistEntry", "Baglist", "parse_baglist"]

#: Sides of the robot a baglist can name (the side whose triplet faces the laser tracker).
SIDES = ("LEFT", "RIGHT")


class BaglistEntry(NamedTuple):
    """One bag line of a baglist: the bag (resolved), the wanted count of loops, the line number."""

    bag: Path
    loops: int
    line: int


@dataclass(frozen=True)
class Baglist:
    """A parsed baglist: the side facing the Leica, the title (the trajectory), the bags."""

    path: Path
    side: str  # 'LEFT' or 'RIGHT'
    title: str
    entries: tuple[BaglistEntry, ...]


def _tokens(text: str, where: str) -> list[str]:
    try:
        return shlex.split(text, comments=True, posix=True)
    except ValueError as err:  # unclosed quotation
        raise JouError(where, f"cannot parse the line ({err})") from None


def parse_baglist(path: str | os.PathLike) -> Baglist:
    """Read a baglist, the thesis's format (§5.4.3).

    The first non-comment line holds the side of the robot whose triplet faces the Leica and a
    title: ``LEFT "title"`` or ``RIGHT "title"`` (quotes optional; an unquoted title may have
    several words). Each following line holds a bag file name (relative to the baglist's folder,
    quoted if it has spaces) and the count of wanted complete loops (a positive integer). ``#``
    starts a comment (a whole line, or the rest of a line); blank lines are ignored.

    Returns
    -------
    Baglist

    Raises
    ------
    JouError
        ``where`` is ``FILE:LINE``: a bad side, a missing or non-positive count, a missing bag
        file, extra fields, a bag listed twice, an empty baglist or one without bags.
    """
    from .common import read_text  # a regular file, UTF-8 with or without a byte-order mark

    path = Path(path)
    text = read_text(path, what="baglist")
    lines = text.splitlines()
    side = title = None
    header_line = 0
    entries: list[BaglistEntry] = []
    seen: dict[Path, int] = {}
    for num, raw in enumerate(lines, start=1):
        where = f"{path}:{num}"
        tok = _tokens(raw, where)
        if not tok:
            continue
        if side is None:
            s = tok[0].upper()
            if s not in SIDES:
                raise JouError(
                    where,
                    f"the first line must be LEFT or RIGHT and a title (e.g. LEFT \"straight\"), got {tok[0]!r}",
                )
            after_side = raw.lstrip()[len(tok[0]) :].lstrip()
            if len(tok) > 2 and after_side[:1] in ("'", '"'):
                raise JouError(where, f"extra fields after the title {tok[1]!r}: {' '.join(tok[2:])!r}")
            side, title, header_line = s, " ".join(tok[1:]) or path.stem, num
            continue
        if len(tok) == 1:
            raise JouError(where, f"missing the count of wanted loops after the bag {tok[0]!r}")
        if len(tok) > 2:
            raise JouError(where, f"extra fields after 'bag loops': {' '.join(tok[2:])!r}")
        name, count = tok
        try:
            loops = int(count)
        except ValueError:
            raise JouError(where, f"the count of loops must be a positive integer, got {count!r}") from None
        if loops < 1:
            raise JouError(where, f"the count of loops must be a positive integer, got {count!r}")
        bag = Path(name)
        if not bag.is_absolute():
            bag = path.parent / bag
        if not bag.exists():  # a file (ROS1, .db3, .mcap) or a ROS2 bag folder
            raise JouError(where, f"bag file missing: {bag}")
        key = bag.resolve()
        if key in seen:
            raise JouError(where, f"bag {name!r} listed twice (also on line {seen[key]})")
        seen[key] = num
        entries.append(BaglistEntry(bag, loops, num))
    if side is None:
        where = f"{path}:{max(len(lines), 1)}"
        raise JouError(where, 'empty baglist: expected a line LEFT|RIGHT "title" and bag lines')
    if not entries:
        where = f"{path}:{header_line}"
        raise JouError(where, "no bags in the baglist: expected lines 'bagname loops' after the title")
    return Baglist(path=path, side=side, title=title, entries=tuple(entries))


# --- extraction (§4.6.1, §5.4.3, §6.4.2) -------------------------------------------------------
