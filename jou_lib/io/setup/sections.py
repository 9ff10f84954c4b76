"""The other sections of a setup file read into their records: ``topics``, ``legs``, ``groups``,
``session``, ``vive``, ``wheels`` and ``kinematics``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...errors import JouError
from .fields import _check_keys, _edges, _mapping, _number, _numbers, _string
from .records import GroupRule, LegRule, ROLES, SessionRule, Topics


def _topics(doc: Any, where: str) -> Topics:
    doc = _mapping(doc, where, "topics")
    _check_keys(doc, ROLES, f"{where}topics.")
    if "odom_filtered" not in doc:
        raise JouError(f"{where}topics.odom_filtered", "missing (the odometry under test is required)")
    if doc["odom_filtered"] is None:  # the other roles may be null (not recorded); this one may not
        raise JouError(f"{where}topics.odom_filtered", "expected a topic name, got null (the odometry under test is required)")
    kw = {role: _string(doc[role], f"{where}topics.{role}") for role in ROLES if doc.get(role) is not None}
    return Topics(**kw)


def _legs(doc: Any, where: str) -> LegRule:
    doc = _mapping(doc, where, "legs")
    _check_keys(doc, ("split", "length", "min_step"), f"{where}legs.")
    split = doc.get("split", "events")
    if split not in ("events", "distance"):
        raise JouError(f"{where}legs.split", f"expected 'events' or 'distance', got {split!r}")
    if "length" not in doc:
        raise JouError(f"{where}legs.length", "missing: the leg length d0 (m)")
    length = _number(doc["length"], f"{where}legs.length", positive=True)
    min_step = _number(doc.get("min_step", 0.0), f"{where}legs.min_step", nonneg=True)
    if min_step >= length:
        raise JouError(f"{where}legs.min_step", f"must be smaller than legs.length ({length:g} m)")
    return LegRule(split=split, length=length, min_step=min_step)


def _groups(doc: Any, where: str) -> GroupRule:
    doc = _mapping(doc, where, "groups")
    _check_keys(doc, ("by", "vx_edges", "vtheta_edges"), f"{where}groups.")
    by = doc.get("by", "command")
    if by not in ("command", "measured"):
        raise JouError(f"{where}groups.by", f"expected 'command' or 'measured', got {by!r}")
    if by == "command":
        extra = [k for k in ("vx_edges", "vtheta_edges") if k in doc]
        if extra:
            raise JouError(f"{where}groups.{extra[0]}", "bin edges apply to 'by: measured' only")
        return GroupRule(by=by)
    for key in ("vx_edges", "vtheta_edges"):
        if key not in doc:
            raise JouError(f"{where}groups.{key}", "missing (by: measured needs vx_edges and vtheta_edges)")
    vx = _edges(doc["vx_edges"], f"{where}groups.vx_edges")
    vt = _edges(doc["vtheta_edges"], f"{where}groups.vtheta_edges")
    return GroupRule(by=by, vx_edges=vx, vtheta_edges=vt)


#: The rules of ``session.by`` (module docstring).
SESSION_BY = ("input", "bag", "pattern", "all")


def _session(doc: Any, where: str) -> SessionRule:
    import re

    doc = _mapping(doc, where, "session")
    w = f"{where}session."
    _check_keys(doc, ("by", "pattern", "alone", "leave_out", "one_clock"), w)
    by = doc.get("by", "input")
    if by not in SESSION_BY:
        raise JouError(f"{w}by", f"expected 'input', 'bag', 'pattern' or 'all', got {by!r}")
    pattern = doc.get("pattern")
    if (by == "pattern") != (pattern is not None):
        raise JouError(f"{w}pattern", "by: pattern needs a pattern" if by == "pattern" else "a pattern applies to 'by: pattern' only")
    if pattern is not None:
        pattern = _string(pattern, f"{w}pattern")
        try:
            re.compile(pattern)
        except re.error as err:
            raise JouError(f"{w}pattern", f"not a regular expression: {err}") from None

    def names(key: str) -> tuple[str, ...]:
        value = doc.get(key, [])
        if not isinstance(value, list):
            raise JouError(f"{w}{key}", f"expected a list of bag file names, got {type(value).__name__}")
        return tuple(_string(v, f"{w}{key}[{i}]") for i, v in enumerate(value))

    alone, out = names("alone"), names("leave_out")
    both = sorted(set(alone) & set(out))
    if both:
        raise JouError(f"{w}alone", f"{both[0]} is also in session.leave_out: a bag is estimated alone or left out, not both")
    one_clock = doc.get("one_clock", False)
    if not isinstance(one_clock, bool):
        raise JouError(f"{w}one_clock", f"expected true or false, got {one_clock!r}")
    return SessionRule(by=by, pattern=pattern, alone=alone, leave_out=out, one_clock=one_clock)


def _tracker(doc: Any, where: str) -> NDArray[np.float64]:
    from ...core.ekf import rotation_from_rpy

    doc = _mapping(doc, where, "vive")
    _check_keys(doc, ("tracker_in_base",), f"{where}vive.")
    v = _numbers(doc.get("tracker_in_base"), 6, f"{where}vive.tracker_in_base")
    T = np.eye(4)
    T[:3, :3] = rotation_from_rpy(*v[3:])
    T[:3, 3] = v[:3]
    return T


#: The importers whose odometry a calibration can have integrated again (``wheels.imported_by``).
IMPORTERS = ("jou import ticks", "jou import turtlebot")


def _wheels(doc: Any, where: str) -> dict[str, Any]:
    doc = _mapping(doc, where, "wheels")
    w = f"{where}wheels."
    _check_keys(doc, ("track", "radii", "ticks_per_rev", "imported_by"), w)
    if "track" not in doc:
        raise JouError(f"{w}track", "missing (the nominal track width in m)")
    out: dict[str, Any] = {"track": _number(doc["track"], f"{w}track", positive=True)}
    if "radii" in doc:
        radii = _numbers(doc["radii"], 2, f"{w}radii")
        if not all(r > 0 for r in radii):
            raise JouError(f"{w}radii", f"must be two positive radii [left, right] in m, got {list(radii)}")
        out["radii"] = radii
    if "ticks_per_rev" in doc:
        out["ticks_per_rev"] = _number(doc["ticks_per_rev"], f"{w}ticks_per_rev", positive=True)
    if "imported_by" in doc:
        by = _string(doc["imported_by"], f"{w}imported_by")
        if by not in IMPORTERS:
            raise JouError(f"{w}imported_by", f"one of {', '.join(repr(i) for i in IMPORTERS)}, got {by!r}")
        if "radii" not in out:
            raise JouError(f"{w}radii", "missing: an imported odometry's wheels need their radii to be imported again")
        out["imported_by"] = by
    return out


#: The kinds of robot ``kinematics.type`` names.
KINEMATICS = ("differential", "skid-steer", "car-like")


def _kinematics(doc: Any, where: str) -> dict[str, Any]:
    """The ``kinematics`` key (module docstring): its type, and a car's nominal bicycle parameters."""
    doc = _mapping(doc, where, "kinematics")
    w = f"{where}kinematics."
    _check_keys(doc, ("type", "wheelbase", "steering_factor", "steering_offset", "speed_scale", "wheel_radius"), w)
    car = ("wheelbase", "steering_factor", "steering_offset", "speed_scale", "wheel_radius")
    kind = _string(doc.get("type", ""), f"{w}type") if "type" in doc else None
    if kind not in KINEMATICS:
        raise JouError(f"{w}type", f"one of {', '.join(KINEMATICS)}, got {kind!r}" if kind else f"missing (one of {', '.join(KINEMATICS)})")
    if kind != "car-like":
        extra = [k for k in car if k in doc]
        if extra:
            raise JouError(f"{w}{extra[0]}", f"a parameter of a car-like robot's bicycle model; type is {kind}")
        return {"type": kind}
    if "wheelbase" not in doc:
        raise JouError(f"{w}wheelbase", "missing (a car-like robot's wheelbase in m: the front to the rear axle)")
    out: dict[str, Any] = {"type": kind, "wheelbase": _number(doc["wheelbase"], f"{w}wheelbase", positive=True),
                           "steering_factor": None, "steering_offset": 0.0, "speed_scale": 1.0, "wheel_radius": None}  # fmt: skip
    for key in ("steering_factor", "speed_scale", "wheel_radius"):
        if key in doc:
            out[key] = _number(doc[key], f"{w}{key}", positive=True)
    if "steering_offset" in doc:
        out["steering_offset"] = _number(doc["steering_offset"], f"{w}steering_offset")
        if abs(out["steering_offset"]) >= math.pi / 4:
            raise JouError(f"{w}steering_offset", f"must be a road-wheel angle in rad within ±π/4, got {doc['steering_offset']!r}")
    return out
