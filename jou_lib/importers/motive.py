"""OptiTrack Motive CSV exports (rigid bodies) → a motion-capture track.

Motive's CSV export (OptiTrack's documentation, "Data Export: CSV") starts with a header of
metadata and column descriptions, then one row per frame::

    Format Version,1.23,Take Name,run1,Capture Frame Rate,120.000000,Export Frame Rate,120.000000,
        Capture Start Time,2024-05-02 03.14.15.926 PM,Total Exported Frames,3600,
        Rotation Type,Quaternion,Length Units,Meters,Coordinate Space,Global
    (blank)
    ,Type,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body, …
    ,Name,robot,robot,robot,robot,robot,robot,robot,robot, …
    ,ID,1,1,1,1,1,1,1,1, …
    ,,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Mean Marker Error, …
    Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,, …
    0,0.000000,0.0012,0.7071,-0.0008,0.7071,1.2345,0.0821,-0.4567,0.0003, …

(the ``Type``/``Name``/``ID`` labels stand in the first or the second column depending on the
version; a ``Parent`` row may follow ``ID``). What is read:

* the rigid body's ``Rotation`` and ``Position`` columns; other columns (markers, rigid-body
  markers, mean marker error, other bodies) are ignored;
* ``Rotation Type``: ``Quaternion`` (columns X Y Z W, scalar last) or an Euler order (``XYZ``,
  ``ZYX``, …; columns X Y Z hold the angles about those axes, in degrees). The documentation
  names the order only; the angles are taken as rotations about the rotating (intrinsic) axes
  unless ``euler='extrinsic'`` — for a body level with the floor the yaw about the up axis is
  the same either way;
* ``Length Units``: Meters, Centimeters or Millimeters (an export without it needs
  ``length_unit``);
* ``Time (Seconds)``: seconds from the take's own zero (frame 0), on the mocap PC's clock — not
  the robot's. ``Capture Start Time`` is a local wall-clock time without a time zone, so it is
  reported, not used;
* the up axis: Y by default (Motive's own convention), ``up='z'`` for an export made with a Z-up
  axis convention.

A frame where the body is not tracked has empty cells; such frames are skipped and counted, as
are frame numbers missing from the file.
"""

from __future__ import annotations

import csv
import os
import re
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import JouError
from ..io.common import read_text
from ._mocap import MocapTrack, unit_quaternions
from ._time import decimal_ns, parse_decimal

__all__ = ["LENGTH_UNITS", "read_motive_csv"]

#: Motive's ``Length Units`` → m per unit.
LENGTH_UNITS = {"meters": 1.0, "centimeters": 1e-2, "millimeters": 1e-3, "m": 1.0, "cm": 1e-2, "mm": 1e-3}

_LABELS = ("Type", "Name", "ID", "Parent")


def _header_pairs(row: list[str]) -> dict[str, str]:
    cells = [c.strip() for c in row]
    return {cells[k]: cells[k + 1] if k + 1 < len(cells) else "" for k in range(0, len(cells), 2) if cells[k]}


def read_motive_csv(
    path: str | os.PathLike,
    object_name: str | None = None,
    *,
    up: str = "y",
    euler: str = "intrinsic",
    length_unit: str | None = None,
) -> MocapTrack:
    """One rigid body's frames of a Motive CSV export.

    Parameters
    ----------
    path : path
    object_name : str, optional
        The rigid body's name; default: the export's only rigid body.
    up : {'y', 'z'}
        The export's up axis (module docstring).
    euler : {'intrinsic', 'extrinsic'}
        How an Euler rotation type is read.
    length_unit : {'m', 'cm', 'mm'}, optional
        Only for an export whose header has no ``Length Units``.

    Returns
    -------
    MocapTrack
        On the export's own clock (``own_zero``), in its axes.

    Raises
    ------
    JouError
        ``FILE:LINE``: not a Motive export, a missing header row or column, an unknown rotation
        type or unit, a cell that is not a number, a time that does not increase, a quaternion
        that is not a unit vector; ``FILE``: the body absent (naming those present), or tracked
        in fewer than 2 frames.
    """
    where = os.fspath(path)
    name = Path(where).name
    rows = list(csv.reader(read_text(Path(path)).splitlines()))
    if not rows or not rows[0] or rows[0][0].strip() != "Format Version":
        raise JouError(f"{where}:1", "not an OptiTrack Motive CSV export (the first line must start with 'Format Version')")
    meta = _header_pairs(rows[0])
    # the column-description rows and the 'Frame' row
    frame_at = next((k for k, r in enumerate(rows) if r and r[0].strip() == "Frame"), None)
    if frame_at is None:
        raise JouError(where, "Motive CSV: no 'Frame,Time (Seconds),…' row: export with the header information on")
    labels: dict[str, list[str]] = {}
    for k in range(1, frame_at):
        r = [c.strip() for c in rows[k]]
        for j in (0, 1):
            if len(r) > j and r[j] in _LABELS:
                labels[r[j]] = r
    comp = [c.strip() for c in rows[frame_at - 1]]
    axes = [c.strip() for c in rows[frame_at]]
    for lab in ("Type", "Name"):
        if lab not in labels:
            raise JouError(f"{where}:{frame_at}", f"Motive CSV: no '{lab}' row above the 'Frame' row")
    if len(axes) < 2 or axes[1] != "Time (Seconds)":
        raise JouError(f"{where}:{frame_at + 1}", f"Motive CSV: the second column must be 'Time (Seconds)', got {axes[1] if len(axes) > 1 else ''!r}")
    types, names = labels["Type"], labels["Name"]
    width = len(axes)
    cell = lambda r, j: r[j] if j < len(r) else ""  # noqa: E731 - rows may be cut short
    bodies = sorted({cell(names, j) for j in range(2, width) if cell(types, j) == "Rigid Body" and cell(names, j)})
    if object_name is None:
        if len(bodies) != 1:
            raise JouError(where, f"{len(bodies)} rigid bodies in the export ({', '.join(bodies) or 'none'}): give --object NAME")
        object_name = bodies[0]
    if object_name not in bodies:
        raise JouError(where, f"rigid body {object_name!r} not in the export (rigid bodies: {', '.join(bodies) or 'none'})")
    cols: dict[tuple[str, str], int] = {}
    for j in range(2, width):
        if cell(types, j) == "Rigid Body" and cell(names, j) == object_name and cell(comp, j) in ("Rotation", "Position"):
            cols.setdefault((cell(comp, j), axes[j]), j)

    rot_type = meta.get("Rotation Type", "")
    if rot_type == "Quaternion":
        rot_axes = ("X", "Y", "Z", "W")
        order = None
    else:
        m = re.fullmatch(r"(?:Euler\s*)?([XYZ]{3})(?:\s*Euler)?", rot_type)
        if m is None or len(set(m.group(1))) != 3:
            raise JouError(f"{where}:1", f"Motive CSV: Rotation Type {rot_type!r}: expected Quaternion or an Euler order (XYZ, XZY, YXZ, YZX, ZXY, ZYX)")
        order = m.group(1)
        rot_axes = ("X", "Y", "Z")
    need = [("Rotation", a) for a in rot_axes] + [("Position", a) for a in ("X", "Y", "Z")]
    absent = [f"{c} {a}" for c, a in need if (c, a) not in cols]
    if absent:
        raise JouError(f"{where}:{frame_at + 1}", f"Motive CSV: rigid body {object_name!r} has no column(s) {', '.join(absent)}")
    idx = [cols[k] for k in need]

    unit_text = meta.get("Length Units")
    if unit_text is None:
        if length_unit is None:
            raise JouError(f"{where}:1", "Motive CSV: the header has no Length Units: give --length-unit m|mm")
        unit_text = length_unit
    elif length_unit is not None and LENGTH_UNITS.get(length_unit.lower()) != LENGTH_UNITS.get(unit_text.lower()):
        raise JouError("--length-unit", f"{length_unit} contradicts the export's Length Units {unit_text}")
    if unit_text.lower() not in LENGTH_UNITS:
        raise JouError(f"{where}:1", f"Motive CSV: Length Units {unit_text!r}: expected Meters, Centimeters or Millimeters")
    k_len = LENGTH_UNITS[unit_text.lower()]

    frames, stamps, vals, lines = [], [], [], []
    missing = 0
    for k in range(frame_at + 1, len(rows)):
        r = rows[k]
        lineno = k + 1
        if not r or not any(c.strip() for c in r):
            continue
        w = f"{where}:{lineno}"
        try:
            frame = int(parse_decimal(r[0]))
            t = parse_decimal(cell(r, 1))
        except ValueError:
            raise JouError(w, f"Frame and Time (Seconds) must be numbers, got {cell(r, 0)!r}, {cell(r, 1)!r}") from None
        if stamps and t <= stamps[-1][0]:
            raise JouError(w, f"Time (Seconds) {t} is not after the previous frame's {stamps[-1][0]}")
        if frames and frame <= frames[-1]:
            raise JouError(w, f"frame {frame} is not after the previous frame {frames[-1]}")
        cells = [cell(r, j).strip() for j in idx]
        if any(c == "" for c in cells):
            missing += 1
            frames.append(frame)
            stamps.append((t, None))
            continue
        v = []
        for (c, ax), x in zip(need, cells, strict=True):
            try:
                v.append(float(parse_decimal(x)))
            except ValueError:
                raise JouError(w, f"rigid body {object_name!r}: {c} {ax} is not a number ({x!r})") from None
        frames.append(frame)
        stamps.append((t, len(vals)))
        vals.append(v)
        lines.append(lineno)
    gaps = int(np.sum(np.diff(frames) - 1)) if len(frames) > 1 else 0
    if len(vals) < 2:
        raise JouError(where, f"rigid body {object_name!r} is tracked in {len(vals)} frame(s) ({missing} without it)")
    a = np.asarray(vals, dtype=float)
    t_list = [decimal_ns(t, 1_000_000_000) for t, i in stamps if i is not None]
    far = [k for k, t in enumerate(t_list) if not -(2**63) <= t < 2**63]
    if far:
        raise JouError(f"{where}:{lines[far[0]]}", f"Time {float(stamps[far[0]][0]):.6g} s is outside int64 nanoseconds (±292 years): not a take's time")
    t_ns = np.asarray(t_list, dtype=np.int64)
    rows_where = [f"{where}:{ln}" for ln in lines]
    if order is None:
        q = unit_quaternions(a[:, :4], rows_where, f"rigid body {object_name!r}")
        rot = Rotation.from_quat(q)
        pos = a[:, 4:7] * k_len
    else:
        ang = a[:, :3]  # about X, Y, Z; Euler order `order`
        ordered = np.stack([ang[:, "XYZ".index(c)] for c in order], axis=-1)
        seq = order if euler == "intrinsic" else order.lower()
        rot = Rotation.from_euler(seq, ordered, degrees=True)
        pos = a[:, 3:6] * k_len
    notes = [
        f"{name}: rigid body {object_name!r}: {len(a)} frames, {missing + gaps} without it skipped "
        f"({missing} with empty cells, {gaps} frame numbers absent)",
        f"{name}: rotation {rot_type}" + ("" if order is None else f" in degrees, {euler} axes")
        + f", lengths in {unit_text}, {up.upper()} up" + (" (Motive's default)" if up == "y" else ""),
        f"{name}: time: Time (Seconds), seconds from the take's own zero on the mocap PC's clock"
        + (f" (Capture Start Time {meta['Capture Start Time']}: local time without a zone, not used)" if meta.get("Capture Start Time") else ""),
    ]
    return MocapTrack(
        path=where, object=object_name, t_ns=t_ns, position_m=pos, rotation=rot, up=up, own_zero=True,
        missing=missing + gaps, notes=notes, lines=np.asarray(lines, dtype=np.int64),
    )  # fmt: skip

