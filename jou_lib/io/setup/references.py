"""The ``reference`` section read into its kind: triplets, a pose trajectory or a position, with the
clock's bounds.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...core.geometry import triplet_problem
from ...errors import JouError
from .fields import _auto, _check_keys, _mapping, _number, _numbers, _string
from .records import FIX_CHOICES, PoseReference, PositionReference, SIDES, TripletReference


def _triplet_reference(doc: Mapping, where: str) -> TripletReference:

    _check_keys(doc, ("kind", "topic", "reflectors", "layout_tolerance"), f"{where}reference.")
    for key in ("topic", "reflectors"):
        if key not in doc:
            raise JouError(f"{where}reference.{key}", "missing (kind: triplets needs a topic and the reflectors)")
    topic = _string(doc["topic"], f"{where}reference.topic")
    refl = _mapping(doc["reflectors"], where, "reference.reflectors")
    if not refl:
        raise JouError(f"{where}reference.reflectors", "needs at least one side (LEFT or RIGHT)")
    out: dict[str, NDArray[np.float64]] = {}
    for side, rows in refl.items():
        w = f"{where}reference.reflectors.{side}"
        if str(side).upper() not in SIDES or str(side) != str(side).upper():
            raise JouError(w, f"unknown side; sides are {' and '.join(SIDES)}")
        if not isinstance(rows, (list, tuple)) or len(rows) != 3:
            raise JouError(w, "expected three reflectors [x, y, z] (front, rear, position)")
        r = np.array([_numbers(row, 3, f"{w}[{i}]") for i, row in enumerate(rows)])
        problem = triplet_problem(r)
        if problem:
            raise JouError(w, f"not a usable triplet: {problem}")
        out[str(side)] = r
    tol = _number(doc.get("layout_tolerance", 0.005), f"{where}reference.layout_tolerance", positive=True)
    return TripletReference(topic=topic, reflectors=out, layout_tolerance=tol)


#: A clock rate further than this from 1 is refused (as :data:`jou_lib.pipeline.clock.MAX_RATE_ERROR`).
MAX_CLOCK_RATE_ERROR = 0.2
#: A stated clock offset beyond this (s) moves every stamp out of int64 nanoseconds (±9.22e9 s).
MAX_CLOCK_OFFSET_S = 9.2e9


def _pose_reference(doc: Mapping, where: str) -> PoseReference:
    _check_keys(doc, ("kind", "topic", "file", "body_in_base", "clock_offset", "clock_search", "clock_rate"), f"{where}reference.")
    has_topic, has_file = doc.get("topic") is not None, doc.get("file") is not None
    if has_topic == has_file:
        raise JouError(f"{where}reference", "kind: pose needs either a topic or a file (a TUM trajectory), not both")
    topic = _string(doc["topic"], f"{where}reference.topic") if has_topic else None
    file = _string(doc["file"], f"{where}reference.file") if has_file else None
    b = doc.get("body_in_base", [0.0, 0.0, 0.0])
    if _auto(b):
        body = None
    elif isinstance(b, str):
        raise JouError(f"{where}reference.body_in_base", f"expected [x, y, yaw] (m, m, rad) or 'auto', got {b!r}")
    else:
        body = _numbers(b, 3, f"{where}reference.body_in_base")
    off = doc.get("clock_offset", 0.0)
    if _auto(off):
        offset = None
    else:
        if isinstance(off, str):
            raise JouError(f"{where}reference.clock_offset", f"expected a number of seconds or 'auto', got {off!r}")
        offset = _number(off, f"{where}reference.clock_offset")
        if abs(offset) > MAX_CLOCK_OFFSET_S:
            raise JouError(f"{where}reference.clock_offset", f"must lie within ±{MAX_CLOCK_OFFSET_S:.3g} s (stamps are int64 "
                                                             f"nanoseconds: ±292 years), got {off!r}")  # fmt: skip
    search = 5.0
    if "clock_search" in doc:
        if offset is not None:
            raise JouError(f"{where}reference.clock_search", "applies to clock_offset: auto only")
        search = _number(doc["clock_search"], f"{where}reference.clock_search", positive=True)
    r = doc.get("clock_rate", 1.0)
    if _auto(r):
        if offset is not None:
            raise JouError(f"{where}reference.clock_rate", "auto needs clock_offset: auto (the offset and the rate are fitted together)")
        rate = None
    else:
        if isinstance(r, str):
            raise JouError(f"{where}reference.clock_rate", f"expected a rate (reference seconds per odometry second) or 'auto', got {r!r}")
        rate = _number(r, f"{where}reference.clock_rate", positive=True)
        if abs(rate - 1.0) > MAX_CLOCK_RATE_ERROR:
            raise JouError(f"{where}reference.clock_rate", f"must lie within 1 ± {MAX_CLOCK_RATE_ERROR:g}, got {r!r}")
    return PoseReference(topic=topic, file=file, body_in_base=body, clock_offset=offset, clock_search=search, clock_rate=rate)


def _position_reference(doc: Mapping, where: str) -> PositionReference:
    w = f"{where}reference."
    _check_keys(doc, ("kind", "topic", "file", "point_in_base", "clock_offset", "clock_search", "clock_rate", "fix",
                      "max_sigma", "origin", "heading_window"), w)  # fmt: skip
    pose = {k: v for k, v in doc.items() if k in ("kind", "topic", "file", "clock_offset", "clock_search", "clock_rate")}
    try:
        base = _pose_reference(pose, where)
    except JouError as err:
        raise JouError(err.where, err.what.replace("kind: pose", "kind: position")) from None
    pt = doc.get("point_in_base", [0.0, 0.0])
    if _auto(pt):
        body = None
    elif isinstance(pt, str):
        raise JouError(f"{w}point_in_base", f"expected [x, y] (m) or 'auto', got {pt!r}")
    else:
        x, y = _numbers(pt, 2, f"{w}point_in_base")
        body = (x, y, 0.0)
    fix = _string(doc.get("fix", "rtk_fixed"), f"{w}fix")
    if fix not in FIX_CHOICES:
        raise JouError(f"{w}fix", f"one of {', '.join(FIX_CHOICES)}, got {fix!r}")
    sigma = _number(doc["max_sigma"], f"{w}max_sigma", positive=True) if "max_sigma" in doc else None
    origin = None
    if "origin" in doc:
        lat, lon, h = _numbers(doc["origin"], 3, f"{w}origin")
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise JouError(f"{w}origin", f"latitude {lat:g} must lie in [-90, 90] deg and longitude {lon:g} in [-180, 180] deg")
        origin = (lat, lon, h)
    window = _number(doc["heading_window"], f"{w}heading_window", positive=True) if "heading_window" in doc else None
    return PositionReference(topic=base.topic, file=base.file, body_in_base=body, clock_offset=base.clock_offset,
                             clock_search=base.clock_search, clock_rate=base.clock_rate, fix=fix, max_sigma=sigma,
                             origin=origin, heading_window=window)  # fmt: skip


def _reference(doc: Any, where: str) -> TripletReference | PoseReference:
    doc = _mapping(doc, where, "reference")
    kind = doc.get("kind")
    if kind == "triplets":
        return _triplet_reference(doc, where)
    if kind == "pose":
        return _pose_reference(doc, where)
    if kind == "position":
        return _position_reference(doc, where)
    raise JouError(f"{where}reference.kind", f"expected 'triplets', 'pose' or 'position', got {kind!r}")
