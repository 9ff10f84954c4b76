"""Vicon motion-capture CSV exports ("Objects" / "Segments": angles + translation) to pose tables.

The export of Vicon Nexus/Tracker for objects (rigid bodies) is a CSV file of sections; the
``Objects`` section (Tracker; Nexus writes ``Segments``, its names ``Subject:Segment``) reads::

    Objects
    100                                   <- frame rate (Hz)
    ,,Global Angle obj_a:obj_a,,,,,,Global Angle obj_b:obj_b,,,,,,
    Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ,RX,RY,RZ,TX,TY,TZ
    ,,rad,rad,rad,mm,mm,mm,rad,rad,rad,mm,mm,mm
    1,0,-0.0163,0.0053,0.0048,921.28,-1222.24,244.61,…

``RX RY RZ`` are the *helical* (axis-angle) angles of the object's orientation in the Vicon world
frame: the rotation vector ``θ · n`` (unit axis ``n``, angle ``θ``), so
:meth:`scipy.spatial.transform.Rotation.from_rotvec` reads them. Vicon keeps the vector
continuous from frame to frame instead of normalising θ to [0, π]: for a robot turning on the floor
``RZ`` runs past π up to ≈ 2π (the PHIL exports span ±6.1 rad), and near 2π (a rotation close to
the identity) the axis swings round. ``from_rotvec`` is indifferent to this (a rotation by
θ about n is one by 2π − θ about −n); a heading taken as ``RZ`` itself would not be.
:func:`vicon_helical` writes rotations the way Vicon does, for tests and synthetic exports.
``TX TY TZ`` are the object origin's position (mm). A frame where the object is not tracked has
empty cells; such frames are dropped and counted, as are frame numbers absent from the file. There
is no absolute time: only frame numbers, at the rate the section's second line states. Some
exports write the angles as Euler XYZ instead of helical: :func:`vicon_rotations` reads either
(``angles='euler-xyz'``: rotations about X, then Y, then Z, about the rotating axes unless
``euler='extrinsic'``). For a body level with the floor, ``(0, 0, θ)`` is the same rotation in every
one of these readings; they differ through the body's tilt, so a tilted marker body needs the right
one (tests/test_import_mocap.py).

:func:`read_vicon_csv` reads one object's columns, :func:`read_vicon_track` them as a
:class:`~jou_lib.importers._mocap.MocapTrack`; :func:`vicon_pose_table` (pure) turns them into
a ``geometry_msgs/PoseStamped`` table on a stated clock; :func:`planar_pose` gives ``[x, y, yaw]``
(the heading of the object's x axis projected on the floor, the ZYX yaw that
:func:`jou_lib.core.geometry.yaw_from_quaternion` also returns).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from ..io.common import read_text
from ..errors import JouError

__all__ = [
    "VICON_FIELDS",
    "vicon_objects",
    "VICON_SECTIONS",
    "ANGLE_CONVENTIONS",
    "read_vicon_csv",
    "vicon_rotations",
    "read_vicon_track",
    "vicon_helical",
    "vicon_pose_table",
    "planar_pose",
]

#: The six columns of an object in the export, in order.
VICON_FIELDS = ("RX", "RY", "RZ", "TX", "TY", "TZ")

#: The sections of an export that hold rigid bodies (Tracker: Objects; Nexus: Segments).
VICON_SECTIONS = ("Objects", "Segments")
#: How the RX RY RZ columns are read (:func:`vicon_rotations`).
ANGLE_CONVENTIONS = ("helical", "euler-xyz")

_ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
_LENGTH_UNITS = {"mm": 1e-3, "m": 1.0}


def _object_name(cell: str) -> str:
    """``'Global Angle phil_turtlebot:phil_turtlebot'`` → ``'phil_turtlebot'``."""
    name = cell.strip()
    if name.startswith("Global Angle "):
        name = name[len("Global Angle ") :]
    return name.split(":", 1)[0].strip()


def vicon_objects(header_row: Sequence[str]) -> dict[str, int]:
    """Object name → its first column, from the export's object-name row.

    A name ``Subject:Segment`` is known by its subject, unless the subject has several segments
    (a Nexus model): then by the full ``Subject:Segment``.
    """
    full = {}
    for j, c in enumerate(header_row):
        if c.strip():
            n = c.strip()
            full[n[len("Global Angle ") :] if n.startswith("Global Angle ") else n] = j
    short = [_object_name(n) for n in full]
    return {(s if short.count(s) == 1 else n): j for (n, j), s in zip(full.items(), short, strict=True)}


def read_vicon_csv(path: str | os.PathLike, object_name: str | None = None) -> pd.DataFrame:
    """One object's frames from the ``Objects`` (or ``Segments``) section of a Vicon CSV export.

    Parameters
    ----------
    path : path
    object_name : str, optional
        The object (Vicon subject) name, e.g. ``'phil_turtlebot'``; default: the only one.

    Returns
    -------
    DataFrame
        ``frame`` (int64), ``rx, ry, rz`` (helical angles in rad), ``tx, ty, tz`` (m), ``line``;
        only the frames where the object is tracked. ``attrs``: ``path``, ``object``, ``rate_hz``,
        ``occluded`` (frames dropped for empty cells), ``absent`` (frame numbers missing from the
        file), ``objects`` (all names in the export), ``section``.

    Raises
    ------
    JouError
        ``FILE``: missing file, not an ``Objects`` export, the object absent (the message lists
        the objects present), no tracked frame; ``FILE:LINE``: a bad rate, column or unit row, a
        malformed data row, frame numbers that do not increase, non-zero sub-frames.
    """
    where = os.fspath(path)
    lines = read_text(Path(path)).splitlines()
    k0 = next((k for k, ln in enumerate(lines) if ln.split(",", 1)[0].strip() in VICON_SECTIONS), None)
    if k0 is None:
        raise JouError(f"{where}:1", "not a Vicon 'Objects' or 'Segments' export (no line 'Objects' or 'Segments' starts a section)")
    section = lines[k0].split(",", 1)[0].strip()
    rows = list(csv.reader(lines[k0 : k0 + 5]))
    if len(rows) < 5:
        raise JouError(f"{where}:{k0 + 1}", f"the {section} section ends before its column and unit rows")
    try:
        rate = float(rows[1][0])
    except (ValueError, IndexError):
        raise JouError(f"{where}:{k0 + 2}", f"the frame rate (Hz) is not a number: {','.join(rows[1])!r}") from None
    if not (math.isfinite(rate) and rate > 0):
        raise JouError(f"{where}:{k0 + 2}", f"the frame rate must be positive, got {rate}")
    objects = vicon_objects(rows[2])
    if object_name is None:
        if len(objects) != 1:
            raise JouError(where, f"{len(objects)} objects in the export ({', '.join(objects) or 'none'}): give --object NAME")
        object_name = next(iter(objects))
    if object_name not in objects:
        raise JouError(where, f"object {object_name!r} not in the export (objects: {', '.join(objects) or 'none'})")
    j = objects[object_name]
    names, units = rows[3], rows[4]
    if [c.strip() for c in names[:2]] != ["Frame", "Sub Frame"] or tuple(c.strip() for c in names[j : j + 6]) != VICON_FIELDS:
        raise JouError(f"{where}:{k0 + 4}", f"expected columns Frame, Sub Frame and {' '.join(VICON_FIELDS)} for {object_name}")
    u = [c.strip() for c in units[j : j + 6]]
    if len(u) != 6 or u[0] not in _ANGLE_UNITS or len(set(u[:3])) != 1 or u[3] not in _LENGTH_UNITS or len(set(u[3:])) != 1:
        raise JouError(f"{where}:{k0 + 5}", f"unsupported units {u} for {object_name} (angles rad or deg, positions mm or m)")
    ka, kl = _ANGLE_UNITS[u[0]], _LENGTH_UNITS[u[3]]

    frames: list[int] = []
    vals: list[list[float]] = []
    line_no: list[int] = []
    occluded = 0
    last_frame: int | None = None
    first_frame: int | None = None
    n_rows = 0  # frame rows, tracked or not
    width = len(names)
    for lineno, row in enumerate(csv.reader(lines[k0 + 5 :]), start=k0 + 6):
        if not row or not any(c.strip() for c in row):
            break  # the end of the Objects section
        if len(row) < width:
            raise JouError(f"{where}:{lineno}", f"{len(row)} fields, the column row has {width}")
        try:
            frame, sub = int(row[0]), int(row[1])
        except ValueError:
            raise JouError(f"{where}:{lineno}", f"Frame and Sub Frame must be integers, got {row[0]!r}, {row[1]!r}") from None
        if sub != 0:
            raise JouError(f"{where}:{lineno}", f"sub frame {sub}: exports with sub frames are not supported")
        if last_frame is not None and frame <= last_frame:
            raise JouError(f"{where}:{lineno}", f"frame {frame} is not after the previous frame {last_frame}")
        first_frame = frame if first_frame is None else first_frame
        n_rows += 1
        cells = [c.strip() for c in row[j : j + 6]]
        if any(c == "" for c in cells):
            occluded += 1
            last_frame = frame
            continue
        try:
            v = [float(c) for c in cells]
        except ValueError:
            bad = next(f"{k} = {c!r}" for k, c in zip(VICON_FIELDS, cells, strict=True) if not _is_float(c))
            raise JouError(f"{where}:{lineno}", f"{object_name} {bad} is not a number") from None
        if not all(math.isfinite(x) for x in v):
            bad = next(f"{k} = {x}" for k, x in zip(VICON_FIELDS, v, strict=True) if not math.isfinite(x))
            raise JouError(f"{where}:{lineno}", f"{object_name} {bad} is not finite")
        frames.append(frame)
        last_frame = frame
        vals.append(v)
        line_no.append(lineno)
    if not frames:
        raise JouError(where, f"object {object_name!r} is tracked in no frame ({occluded} frames without it)")
    a = np.asarray(vals, dtype=float)
    df = pd.DataFrame(
        {
            "frame": np.asarray(frames, dtype=np.int64),
            "rx": a[:, 0] * ka, "ry": a[:, 1] * ka, "rz": a[:, 2] * ka,
            "tx": a[:, 3] * kl, "ty": a[:, 4] * kl, "tz": a[:, 5] * kl,
            "line": np.asarray(line_no, dtype=np.int64),
        }
    )  # fmt: skip
    df.attrs.update({
        "path": where, "object": object_name, "rate_hz": rate, "occluded": occluded,
        "absent": int(last_frame - first_frame + 1 - n_rows),
        "objects": list(objects), "section": section,
    })  # fmt: skip
    return df


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def vicon_helical(rotations: Rotation) -> NDArray[np.float64]:
    """Helical angles ``[RX, RY, RZ]`` (rad) of a sequence of rotations, as Vicon writes them.

    Of the two rotation vectors of each rotation — ``θ n`` with θ ∈ [0, π] and ``(θ − 2π) n`` —
    the one closer to the previous frame's is written, so the vector is continuous and its length
    runs in [0, 2π) (module docstring).

    Parameters
    ----------
    rotations : scipy.spatial.transform.Rotation, n rotations

    Returns
    -------
    ndarray, shape (n, 3)
    """
    r = np.atleast_2d(rotations.as_rotvec())
    out = np.empty_like(r)
    prev = None
    for i, v in enumerate(r):
        ang = float(np.linalg.norm(v))
        cands = [v] if ang < 1e-12 else [v, v * (1.0 - 2.0 * math.pi / ang)]
        if prev is None:
            out[i] = cands[0]
        else:
            out[i] = min(cands, key=lambda c: float(np.linalg.norm(c - prev)))
        prev = out[i]
    return out


def vicon_pose_table(
    frame: ArrayLike,
    helical: ArrayLike,
    position_m: ArrayLike,
    rate_hz: float,
    epoch_ns: int,
    first_frame: int | None = None,
    frame_id: str = "vicon",
) -> pd.DataFrame:
    """A ``geometry_msgs/PoseStamped`` table of the tracked object on a nominal clock.

    ``stamp_ns = epoch_ns + round((frame − first_frame) / rate_hz · 10⁹)``: the export has no
    absolute time, so the epoch is a stated convention (the importer uses the start of the
    odometry log) and the true offset is left to :mod:`jou_lib.pipeline.clock`.

    Parameters
    ----------
    frame : int array, shape (n,)
    helical : array, shape (n, 3)
        ``[RX, RY, RZ]`` in rad.
    position_m : array, shape (n, 3)
        ``[TX, TY, TZ]`` in m.
    rate_hz : float
    epoch_ns : int
        The stamp given to ``first_frame``.
    first_frame : int, optional
        Default: the first of ``frame``.

    Returns
    -------
    DataFrame
        ``stamp_ns, time_ns, x, y, z, qx, qy, qz, qw`` (quaternion of ``Rotation.from_rotvec``).
    """
    fr = np.asarray(frame, dtype=np.int64)
    f0 = int(fr[0]) if first_frame is None else int(first_frame)
    stamp = int(epoch_ns) + np.rint((fr - f0) * (1e9 / rate_hz)).astype(np.int64)
    # np.array copies: scipy needs a writable buffer, pandas 3 hands out read-only views
    q = Rotation.from_rotvec(np.array(helical, dtype=float)).as_quat()  # x, y, z, w
    p = np.asarray(position_m, dtype=float)
    df = pd.DataFrame(
        {
            "stamp_ns": stamp, "time_ns": stamp.copy(), "x": p[:, 0], "y": p[:, 1], "z": p[:, 2],
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
        }
    )  # fmt: skip
    df.attrs.update({"msgtype": "geometry_msgs/msg/PoseStamped", "frame_id": frame_id})
    return df


def planar_pose(helical: ArrayLike, position_m: ArrayLike) -> NDArray[np.float64]:
    """``[x, y, yaw]`` of tracked objects: position in the floor plane, heading of the object's x axis.

    ``yaw = atan2(R[1, 0], R[0, 0])`` of ``R = Rotation.from_rotvec(helical)`` — the ZYX yaw, in
    (−π, π].

    Parameters
    ----------
    helical : array, shape (n, 3), rad
    position_m : array, shape (n, 3) or (n, 2), m

    Returns
    -------
    ndarray, shape (n, 3)
    """
    R = Rotation.from_rotvec(np.array(helical, dtype=float)).as_matrix()  # a copy: scipy needs it writable
    p = np.asarray(position_m, dtype=float)
    return np.stack([p[:, 0], p[:, 1], np.arctan2(R[:, 1, 0], R[:, 0, 0])], axis=-1)


def vicon_rotations(angles_rad: ArrayLike, convention: str = "helical", euler: str = "intrinsic") -> Rotation:
    """The rotations of ``RX RY RZ`` (rad, shape (n, 3)) read in the stated convention.

    ``'helical'``: the rotation vector (:meth:`Rotation.from_rotvec`); ``'euler-xyz'``: angles
    about X, Y and Z, applied in that order, about the rotating axes (``euler='intrinsic'``,
    scipy's ``'XYZ'``) or the fixed ones (``'extrinsic'``, scipy's ``'xyz'``).
    """
    a = np.array(angles_rad, dtype=float)  # a copy: scipy needs a writable buffer
    if convention == "helical":
        return Rotation.from_rotvec(a)
    if convention == "euler-xyz":
        if euler not in ("intrinsic", "extrinsic"):
            raise JouError("--euler", f"expected intrinsic or extrinsic, got {euler!r}")
        return Rotation.from_euler("XYZ" if euler == "intrinsic" else "xyz", a)
    raise JouError("--angles", f"expected one of {', '.join(ANGLE_CONVENTIONS)}, got {convention!r}")


def read_vicon_track(
    path: str | os.PathLike,
    object_name: str | None = None,
    *,
    up: str = "z",
    angles: str = "helical",
    euler: str = "intrinsic",
):
    """One object of a Vicon export as a :class:`~jou_lib.importers._mocap.MocapTrack`.

    Stamped ``(frame − first frame) / rate`` (the section's stated rate) from the export's own
    zero; Z up by default (Vicon's world), ``up='y'`` for a Y-up export.
    """
    from ._mocap import MocapTrack

    df = read_vicon_csv(path, object_name)
    if len(df) < 2:
        raise JouError(os.fspath(path), f"object {df.attrs['object']!r} is tracked in {len(df)} frame(s); at least 2 are needed")
    rot = vicon_rotations(df[["rx", "ry", "rz"]].to_numpy(), angles, euler)
    fr = df["frame"].to_numpy()
    rate = df.attrs["rate_hz"]
    t_ns = np.rint((fr - fr[0]) * (1e9 / rate)).astype(np.int64)
    name = Path(os.fspath(path)).name
    a = df.attrs
    notes = [
        f"{name}: {a['section']} {a['object']!r}: {len(df)} frames, {a['occluded'] + a['absent']} without it skipped "
        f"({a['occluded']} with empty cells, {a['absent']} frame numbers absent)",
        f"{name}: angles {angles}" + (f" ({euler} axes)" if angles == "euler-xyz" else " (axis-angle)") + f", {up.upper()} up"
        + (" (Vicon's world)" if up == "z" else ""),
        f"{name}: time: frame numbers at the export's stated {rate:g} Hz, from its own zero (frame {int(fr[0])}); "
        "the export holds no clock shared with the robot",
    ]
    return MocapTrack(
        path=os.fspath(path), object=a["object"], t_ns=t_ns, position_m=df[["tx", "ty", "tz"]].to_numpy(copy=True),
        rotation=rot, up=up, own_zero=True, missing=int(a["occluded"] + a["absent"]), notes=notes,
        lines=df["line"].to_numpy(copy=True),
    )  # fmt: skip
