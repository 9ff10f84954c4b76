"""Writers of tiny synthetic logs in the formats of the generic importers (for the tests).

Each writes the file the way the tool does (header rows, units, empty cells for an untracked
frame), from values the test chose, so the test knows the answer.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation


def write_ticks(path: Path, times, left, right, header: str = "time,left,right") -> Path:
    rows = [f"{t},{a},{b}" for t, a, b in zip(times, left, right, strict=True)]
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


def arc_ticks(n: int, d_left: int, d_right: int, left0: int = 0, right0: int = 0, wrap: int | None = None):
    """Counter readings with constant increments per step (the wheels at constant rates: an arc)."""
    L = left0 + d_left * np.arange(n, dtype=np.int64)
    R = right0 + d_right * np.arange(n, dtype=np.int64)
    if wrap is not None:
        L, R = L % wrap, R % wrap
    return L, R


def y_up(position_z_up: np.ndarray, rot_z_up: Rotation) -> tuple[np.ndarray, Rotation]:
    """A Z-up pose written in a Y-up world whose floor is X–Z (x = X, y = −Z, z = Y): the inverse of
    what the importer does, spelled out axis by axis (X = x, Y = z, Z = −y), for the body's axes too."""
    p = np.asarray(position_z_up, dtype=float)
    P = np.c_[p[:, 0], p[:, 2], -p[:, 1]]
    A = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # Z-up coordinates -> Y-up coordinates
    return P, Rotation.from_matrix(A @ rot_z_up.as_matrix() @ A.T)


def write_motive(
    path: Path,
    times,
    bodies: dict,
    rotation_type: str = "Quaternion",
    length_units: str | None = "Meters",
    label_column: int = 1,
    frames=None,
) -> Path:
    """A Motive CSV export. ``bodies``: name -> (rot (n, 4|3), pos (n, 3)), a row of NaN is an
    untracked frame (empty cells)."""
    n = len(times)
    frames = list(range(n)) if frames is None else list(frames)
    meta = ["Format Version", "1.23", "Take Name", "synthetic", "Capture Frame Rate", "100.000000",
            "Export Frame Rate", "100.000000", "Capture Start Time", "2024-05-02 03.14.15.926 PM",
            "Total Exported Frames", str(n), "Rotation Type", rotation_type]  # fmt: skip
    if length_units is not None:
        meta += ["Length Units", length_units]
    meta += ["Coordinate Space", "Global"]
    rot_axes = ["X", "Y", "Z", "W"] if rotation_type == "Quaternion" else ["X", "Y", "Z"]
    types, names, ids, comps, axes = [], [], [], [], []
    for k, (name, _) in enumerate(bodies.items()):
        m = len(rot_axes) + 3 + 1
        types += ["Rigid Body"] * m
        names += [name] * m
        ids += [str(k + 1)] * m
        comps += ["Rotation"] * len(rot_axes) + ["Position"] * 3 + ["Mean Marker Error"]
        axes += rot_axes + ["X", "Y", "Z", ""]
    # a marker column too, which the reader must ignore
    types.append("Marker")
    names.append("robot:Marker1")
    ids.append("9")
    comps.append("Position")
    axes.append("X")

    def label(lab: str, cells: list[str]) -> str:
        return ",".join(([lab, ""] if label_column == 0 else ["", lab]) + cells)

    lines = [",".join(meta), "", label("Type", types), label("Name", names), label("ID", ids),
             ",," + ",".join(comps), "Frame,Time (Seconds)," + ",".join(axes)]  # fmt: skip
    for i in range(n):
        cells = [str(frames[i]), f"{times[i]:.6f}"]
        for rot, pos in bodies.values():
            vals = [*rot[i], *pos[i]]
            if any(not math.isfinite(v) for v in vals):
                cells += [""] * (len(vals) + 1)
            else:
                cells += [repr(float(v)) for v in vals] + ["0.0003"]
        cells.append("0.5")
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_vicon(
    path: Path,
    frames,
    angles,
    pos_mm,
    section: str = "Objects",
    names=("robot",),
    angle_unit: str = "rad",
    rate: float = 100.0,
    occluded=(),
    preamble: tuple[str, ...] = (),
) -> Path:
    """A Vicon export section: one object per name, all with the same motion (``angles`` (n, 3) in
    ``angle_unit``, ``pos_mm`` (n, 3)); frames in ``occluded`` have empty cells."""
    head = ",," + ",".join((f"Global Angle {n}:{n}" if section == "Objects" else n) + ",,,,," for n in names)
    cols = "Frame,Sub Frame," + ",".join(["RX,RY,RZ,TX,TY,TZ"] * len(names))
    units = ",," + ",".join([f"{angle_unit},{angle_unit},{angle_unit},mm,mm,mm"] * len(names))
    rows = []
    for i, f in enumerate(frames):
        one = ",,,,," if i in occluded else ",".join(repr(float(v)) for v in (*angles[i], *pos_mm[i]))
        rows.append(f"{f},0," + ",".join([one] * len(names)))
    path.write_text("\n".join([*preamble, section, f"{rate:g}", head, cols, units, *rows, "", "Trajectories"]) + "\n")
    return path


def write_tum(path: Path, stamps_text, pos, quat) -> Path:
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    lines += [f"{t} " + " ".join(repr(float(v)) for v in (*p, *q)) for t, p, q in zip(stamps_text, pos, quat, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


def known_trajectory(n: int = 300, dt: float = 0.01, tilt_deg: float = 0.0):
    """A planar S-curve: times, Z-up positions (n, 3), Z-up rotations (yaw, small roll/pitch), yaw."""
    t = np.arange(n) * dt
    yaw = 2.8 * np.sin(0.9 * t) + 0.4 * t  # crosses ±π
    x = 1.5 * np.cos(0.7 * t) - 0.2
    y = 0.8 * np.sin(1.1 * t) + 0.3
    z = np.full(n, 0.25)
    roll = np.radians(tilt_deg) * np.sin(2.0 * t)
    pitch = np.radians(tilt_deg) * np.cos(1.3 * t)
    rot = Rotation.from_euler("ZYX", np.c_[yaw, pitch, roll])
    return t, np.c_[x, y, z], rot, yaw
