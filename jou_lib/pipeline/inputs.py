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

__all__ = ["BAG_SUFFIXES", "is_bag", "is_bag_path", "is_folder", "folder_bags", "read_inputs", "inputs_by_item", "unique_baglists", "unique_bags", "session_names", "left_out"]

#: Suffixes of a file given to :func:`jou_lib.pipeline.extract.extract_legs` that is a bag, not a baglist
#: (a folder is a ROS2 bag).
BAG_SUFFIXES = (".bag", ".db3", ".mcap")


def is_bag(path: Path) -> bool:
    return path.is_dir() or path.suffix in BAG_SUFFIXES


def folder_bags(folder: Path) -> list[Path]:
    """The bags in a folder, sorted by name: ``*.bag``, ``*.db3`` and ``*.mcap`` files and ROS2 bag
    folders (a sub-folder with a ``metadata.yaml``); not recursive."""
    return sorted((p for p in folder.iterdir() if is_bag_path(p)), key=lambda p: p.name)


def is_bag_path(path: Path) -> bool:
    """A bag as it lies on disk: a ``*.bag``, ``*.db3`` or ``*.mcap`` file, or a ROS2 bag folder (a
    folder with a ``metadata.yaml``)."""
    return (path.is_file() and path.suffix in BAG_SUFFIXES) or (path.is_dir() and (path / "metadata.yaml").is_file())


def read_inputs(items: Iterable[Baglist | str | os.PathLike]) -> list[Baglist]:
    """Baglists, bags given directly (each a trajectory of its own: its file stem) and folders of
    bags (every bag in it, :func:`folder_bags`; a folder with a ``metadata.yaml`` is one ROS2 bag)."""
    return [bl for _, lists in inputs_by_item(items) for bl in lists]


def inputs_by_item(items: Iterable[Baglist | str | os.PathLike]) -> list[tuple[Baglist | str | os.PathLike, list[Baglist]]]:
    """Each input with its baglists (:func:`read_inputs`, which flattens them; :func:`session_names`
    groups by them)."""
    return [(item, _baglists(item)) for item in items]


def _baglists(item: Baglist | str | os.PathLike) -> list[Baglist]:
    if isinstance(item, Baglist):
        return [item]
    path = Path(item)
    if is_folder(path):
        bags = folder_bags(path)
        if not bags:
            raise JouError(str(path), f"a folder with no bag in it (looked for {', '.join('*' + s for s in BAG_SUFFIXES)} "
                                      "and ROS2 bag folders)")  # fmt: skip
        return [Baglist(path=b, side=None, title=b.stem, entries=(BaglistEntry(b, 0, 0),)) for b in bags]
    if is_bag(path):
        if not path.exists():
            raise JouError(str(path), "no such bag")
        return [Baglist(path=path, side=None, title=path.stem, entries=(BaglistEntry(path, 0, 0),))]
    return [parse_baglist(path)]


def file_key(path: Path) -> tuple[int, int] | Path:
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
        key = file_key(bl.path)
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
            key = file_key(entry.bag)
            if key in seen:
                first_bl, first = seen[key]
                here = f"{bl.path.name}:{entry.line}: {entry.bag.name}" if entry.line else str(entry.bag)
                there = f"{first_bl.path.name}:{first.line}" if first.line else "given directly"
                notes.append(f"{here} is the same bag as {first.bag.name} ({there}): counted once")
                continue
            seen[key] = (bl, entry)
            jobs.append((bl, entry))
    return jobs



def session_names(by_item: list[tuple[Baglist | str | os.PathLike, list[Baglist]]], rule, name: str = "all") -> dict:
    """The session of every bag of the inputs (:func:`inputs_by_item`; :class:`jou_lib.io.setup.SessionRule`): file key (see
    :func:`unique_bags`) → session name. ``by: input``: a folder or a baglist given is one session (the
    folder's name, the baglist's title), a bag given alone its own (its stem); ``by: bag``: every bag its
    own; ``by: pattern``: bags whose file names give the same first group of the pattern (else the whole
    match) share a session; a bag it does not match is its own; ``by: all``: every bag one session,
    ``name``. Two sessions of one name (two folders
    called ``monday``) are told apart by ``-2``, ``-3`` … appended."""
    import re

    groups: list[tuple[str, list[Path]]] = []  # (name, bags) per session, in input order
    if rule.by == "all":
        groups.append((name, [e.bag for _, lists in by_item for bl in lists for e in bl.entries]))
        by_item = []
    for item, lists in by_item:
        bags = [e.bag for bl in lists for e in bl.entries]
        one_bag = not isinstance(item, Baglist) and is_bag(Path(item)) and not is_folder(Path(item))
        if rule.by == "pattern":
            for b in bags:
                m = re.search(rule.pattern, b.name)
                groups.append(((m.group(1) if m.groups() else m.group(0)) if m else f"{b.stem} (no match)", [b]))
        elif rule.by == "input" and not one_bag:
            groups.append((item.title if isinstance(item, Baglist) else Path(item).name if is_folder(Path(item)) else lists[0].title, bags))
        else:
            groups += [(b.stem, [b]) for b in bags]
    out: dict = {}
    used: dict[str, int] = {}
    for name, bags in groups:
        if rule.by != "pattern":  # each group a session of its own
            used[name] = used.get(name, 0) + 1
            name = name if used[name] == 1 else f"{name}-{used[name]}"
        for b in bags:
            out.setdefault(file_key(b), name)
    return out


def is_folder(path: Path) -> bool:
    """A folder of bags (not a ROS2 bag folder)."""
    return path.is_dir() and not (path / "metadata.yaml").is_file()


def left_out(work: list, rule, notes: list[str]) -> list:
    """The (baglist, entry) pairs of :func:`unique_bags` less the bags the setup's ``session.leave_out``
    names (noted; a name that matches no bag given is noted too)."""
    names = set(rule.leave_out)
    if not names:
        return work
    kept = [w for w in work if w[1].bag.name not in names]
    for w in work:
        if w[1].bag.name in names:
            notes.append(f"{w[1].bag}: left out (session.leave_out)")
    for n in sorted(names - {w[1].bag.name for w in work}):
        notes.append(f"session.leave_out: {n} is none of the bags given")
    return kept
