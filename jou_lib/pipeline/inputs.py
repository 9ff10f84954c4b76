"""The first stage: what the user gave, as baglists of bags, each bag file once.

A baglist (:mod:`jou_lib.io.baglist`) names a trajectory's bags; a bag given directly is a trajectory of
its own (its file stem); a folder gives every bag in it. :func:`read_inputs` turns any mix of them into
baglists; :func:`unique_baglists` and :func:`unique_bags` read each file once however it is named, and
say so. The next stage reads each bag (:mod:`jou_lib.pipeline.recording`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from ..errors import JouError
from ..io.baglist import Baglist, BaglistEntry, parse_baglist

__all__ = ["BAG_SUFFIXES", "is_bag", "folder_bags", "read_inputs", "unique_baglists", "unique_bags"]

#: Suffixes of a file given to :func:`jou_lib.pipeline.extract.extract_legs` that is a bag, not a baglist
#: (a folder is a ROS2 bag).
BAG_SUFFIXES = (".bag", ".db3", ".mcap")


def is_bag(path: Path) -> bool:
    return path.is_dir() or path.suffix in BAG_SUFFIXES


def folder_bags(folder: Path) -> list[Path]:
    """The bags in a folder, sorted by name: ``*.bag``, ``*.db3`` and ``*.mcap`` files and ROS2 bag
    folders (a sub-folder with a ``metadata.yaml``); not recursive."""
    found = [p for p in folder.iterdir()
             if (p.is_file() and p.suffix in BAG_SUFFIXES) or (p.is_dir() and (p / "metadata.yaml").is_file())]  # fmt: skip
    return sorted(found, key=lambda p: p.name)


def read_inputs(items: Iterable[Baglist | str | os.PathLike]) -> list[Baglist]:
    """Baglists, bags given directly (each a trajectory of its own: its file stem) and folders of
    bags (every bag in it, :func:`folder_bags`; a folder with a ``metadata.yaml`` is one ROS2 bag)."""
    out = []
    for item in items:
        if isinstance(item, Baglist):
            out.append(item)
            continue
        path = Path(item)
        if path.is_dir() and not (path / "metadata.yaml").is_file():
            bags = folder_bags(path)
            if not bags:
                raise JouError(str(path), f"a folder with no bag in it (looked for {', '.join('*' + s for s in BAG_SUFFIXES)} "
                                          "and ROS2 bag folders)")  # fmt: skip
            out.extend(Baglist(path=b, side=None, title=b.stem, entries=(BaglistEntry(b, 0, 0),)) for b in bags)
        elif is_bag(path):
            if not path.exists():
                raise JouError(str(path), "no such bag")
            out.append(Baglist(path=path, side=None, title=path.stem, entries=(BaglistEntry(path, 0, 0),)))
        else:
            out.append(parse_baglist(path))
    return out


def _file_key(path: Path) -> tuple[int, int] | Path:
    """One file, however it is named (a symbolic or hard link): its device and inode."""
    try:
        st = os.stat(path)
        return (st.st_dev, st.st_ino)
    except OSError:
        return path.resolve()


def unique_baglists(lists: list[Baglist], notes: list[str]) -> list[Baglist]:
    """The baglists, each file once (one given twice is reported and read once)."""
    seen: dict = {}
    out = []
    for bl in lists:
        key = _file_key(bl.path)
        if key in seen:
            notes.append(f"{bl.path} is given twice (also as {seen[key].path}): read once")
            continue
        seen[key] = bl
        out.append(bl)
    return out


def unique_bags(lists: list[Baglist], notes: list[str]) -> list[tuple[Baglist, BaglistEntry]]:
    """(baglist, entry) per bag, each bag file once: one bag in two baglists, or under two names
    (a hard or symbolic link), is reported and counted once (where it is first listed)."""
    seen: dict = {}
    jobs = []
    for bl in lists:
        for entry in bl.entries:
            key = _file_key(entry.bag)
            if key in seen:
                first_bl, first = seen[key]
                here = f"{bl.path.name}:{entry.line}: {entry.bag.name}" if entry.line else str(entry.bag)
                there = f"{first_bl.path.name}:{first.line}" if first.line else "given directly"
                notes.append(f"{here} is the same bag as {first.bag.name} ({there}): counted once")
                continue
            seen[key] = (bl, entry)
            jobs.append((bl, entry))
    return jobs

