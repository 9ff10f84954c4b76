"""A setup from a mapping or a file: the sections read, what goes together checked
(:func:`_check_combination`), the default setup read once.
"""

from __future__ import annotations

import os
from functools import cache
from pathlib import Path
from typing import Any

from ...errors import JouError
from .fields import _check_keys, _mapping, _string
from .records import DEFAULT_SETUP, GroupRule, LegRule, PoseReference, SessionRule, Setup, TripletReference
from .references import _reference
from .sections import _groups, _kinematics, _legs, _session, _topics, _tracker, _wheels

__all__ = ["load_setup", "setup_from_dict", "default_setup", "as_setup"]


def _check_combination(reference, has_legs: bool, legs: LegRule, groups: GroupRule, where: str) -> None:
    """The reference kinds, leg splits and groupings that go together (the module docstring):
    triplets are measured at the stops only, so their legs run from one measurement to the next and
    their groups are the commands; a pose reference streams samples, so its legs are cut by distance."""
    if isinstance(reference, TripletReference):
        if legs.split == "distance":
            raise JouError(f"{where}legs.split", "distance cuts legs along the reference's path, and triplets are measured "
                                                 "only at the stops (the path between two is unknown): use split: events")  # fmt: skip
        if groups.by == "measured":
            raise JouError(f"{where}groups.by", "measured bins the reference's mean velocity over a leg, and triplets are "
                                                "measured only at the stops: the time between two measurements includes the "
                                                "standstills (and the chord is not the path), so it is not the robot's "
                                                "velocity; record topics.cmd_vel and group by command")  # fmt: skip
        return
    if not has_legs:
        raise JouError(f"{where}legs", "missing: a pose reference needs legs: {split: distance, length: D0} (m)")
    if legs.split == "events":
        raise JouError(f"{where}legs.split", "events cuts a leg between consecutive reference messages, and a pose "
                                             "reference streams samples (every leg would last one sample period): use "
                                             "split: distance")  # fmt: skip


def setup_from_dict(doc: Any, source: str = "setup") -> Setup:
    """A :class:`Setup` from the mapping of a setup file; errors name ``source`` and the key."""
    where = f"{source}: "
    doc = _mapping(doc, source, "")
    _check_keys(doc, ("name", "topics", "reference", "legs", "groups", "vive", "wheels", "kinematics", "session"), where)
    for key in ("topics", "reference"):
        if key not in doc:
            raise JouError(f"{where}{key}", "missing")
    name = _string(doc.get("name", Path(source).stem), f"{where}name")
    topics = _topics(doc["topics"], where)
    reference = _reference(doc["reference"], where)
    legs = _legs(doc["legs"], where) if "legs" in doc else LegRule()
    groups = _groups(doc["groups"], where) if "groups" in doc else GroupRule()
    tracker = _tracker(doc["vive"], where) if "vive" in doc else None
    wheels = _wheels(doc["wheels"], where) if "wheels" in doc else None
    session = _session(doc["session"], where) if "session" in doc else SessionRule()
    kinematics = _kinematics(doc["kinematics"], where) if "kinematics" in doc else None
    if groups.by == "command" and topics.cmd_vel is None:
        raise JouError(f"{where}groups.by", "command grouping needs topics.cmd_vel (or use by: measured)")
    _check_combination(reference, "legs" in doc, legs, groups, where)
    if session.one_clock and not (isinstance(reference, PoseReference) and reference.clock_offset is None
                                  and reference.clock_rate == 1.0):  # fmt: skip
        raise JouError(f"{where}session.one_clock", "one clock stamps both recordings: it needs a pose reference with "
                                                   "clock_offset: auto (one latency estimated for the session) and "
                                                   "clock_rate 1 (one clock has no rate of its own)")  # fmt: skip
    return Setup(name=name, topics=topics, reference=reference, legs=legs, groups=groups,
                 tracker_in_base=tracker, source=source, wheels=wheels, session=session, kinematics=kinematics)  # fmt: skip


def load_setup(path: str | os.PathLike | None = None) -> Setup:
    """Read a setup file (``None``: the default, :data:`DEFAULT_SETUP`).

    Raises
    ------
    JouError
        A missing file, bad YAML, an unknown key, a wrong type or an impossible value, naming the
        file and the key.
    """
    from ..common import read_yaml  # here: formats imports this module

    if path is None:
        return default_setup()
    path = Path(path)
    return setup_from_dict(read_yaml(path), source=str(path))


@cache
def default_setup() -> Setup:
    """The thesis's Jackal (``data/setups/jackal_thesis.yaml``), read once."""
    from ..common import read_yaml

    return setup_from_dict(read_yaml(DEFAULT_SETUP), source=DEFAULT_SETUP.name)


def as_setup(setup: Setup | str | os.PathLike | None) -> Setup:
    """A :class:`Setup` from a setup, a setup file's path, or ``None`` (the default)."""
    return setup if isinstance(setup, Setup) else load_setup(setup)
