"""Import the CMU "Plaza" lawn-mower data sets (``Plaza1.mat``, ``Plaza2.mat``) as a ROS1 bag.

Each ``.mat`` file (MATLAB v5, :func:`scipy.io.loadmat`) holds

``GT`` (N × 4)
    time (s), x, y (m), heading (rad): the ground truth (RTK GPS based), already resampled onto
    the odometry's stamps;
``DR`` (N − 1 × 3)
    time (s, = ``GT`` time of the step's end), distance increment (m), heading increment (rad):
    the robot's dead reckoning (wheel encoders + gyro), i.e. an *already fused* odometry;
``init_heading_offset``
    0 for Plaza1, π for Plaza2, whose ``GT`` heading points backward (forward = heading + π).

:func:`import_plaza` writes

=======================  ==========================  ==========================================
topic                    type                        content (role)
=======================  ==========================  ==========================================
``/odometry/filtered``   nav_msgs/Odometry           ``DR`` integrated from the null pose as arcs
                                                     (:func:`.arcs.integrate_arcs`) (odom_filtered)
``/rtk/pose``            geometry_msgs/PoseStamped   ``GT``, heading + ``init_heading_offset``
                                                     (reference)
=======================  ==========================  ==========================================

There is **no raw odometry** in these files (``DR`` is encoders and gyro together), so a setup
has no ``odom_raw`` and the IMU-state rule of jou cannot be applied (SPEC §5).

What the data can tell (checked, data/README.md): in Plaza1 ``GT`` heading equals the heading
integrated from ``DR`` to 1e-13 rad (only the ground-truth *position* is independent); in Plaza2
``DR``'s distance increments equal the ``GT`` step lengths to 1e-4 m and its heading increments
are exactly ``0.985 · ΔGT − 6.97e-4`` rad per step — the odometry is derived from the ground truth,
not measured independently of it.

RTK glitches (jumps of the ``GT`` position within a step) are found by :func:`find_glitches` and
reported, not removed: the reference stays as recorded.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from ..io.bags import write_bag
from ..pipeline.clock import ClockAlignment, ClockSearch, estimate_clock_offset
from ..core.ekf import unwrap_yaw
from ..errors import JouError
from ..core.geometry import quaternion_from_yaw
from ._outputs import check_import_outputs, check_tables, write_import_outputs
from .arcs import integrate_arcs
from .setup_yaml import pose_setup, write_setup

__all__ = [
    "TOPICS",
    "REFERENCE_TOPIC",
    "LEG_LENGTH_M",
    "VX_EDGES",
    "VTHETA_EDGES",
    "GLITCH_JUMP_M",
    "PlazaData",
    "read_plaza_mat",
    "dr_odometry",
    "gt_reference",
    "Glitch",
    "find_glitches",
    "PlazaImport",
    "import_plaza",
]

#: Role → topic of the bags this importer writes (no odom_raw: there is none).
TOPICS = {"odom_filtered": "/odometry/filtered"}
REFERENCE_TOPIC = "/rtk/pose"

#: Setup defaults (justified in data/setups/plaza_mower.yaml).
LEG_LENGTH_M = 10.0
VX_EDGES = (0.0, 0.5, 1.5, 2.5, 5.0)
VTHETA_EDGES = (-0.8, -0.3, -0.1, -0.03, 0.03, 0.1, 0.4)

#: A second difference of the reference position above this (m) within one step is a jump, not
#: motion: the mower's second differences are ≈ 1 cm (median) and below 0.06–0.22 m in 99.9 % of
#: steps; the RTK jumps are 0.2–0.9 m.
GLITCH_JUMP_M = 0.2


@dataclass(frozen=True)
class PlazaData:
    """The tables of a Plaza ``.mat`` file.

    Attributes
    ----------
    path : str
    gt : ndarray, shape (n, 4)
        time (s), x, y (m), heading (rad) as stored.
    dr : ndarray, shape (n − 1, 3)
        time (s), distance increment (m), heading increment (rad).
    heading_offset : float
        ``init_heading_offset`` (rad): add to ``gt`` heading to get the forward direction.
    """

    path: str
    gt: NDArray[np.float64]
    dr: NDArray[np.float64]
    heading_offset: float


def read_plaza_mat(path: str | os.PathLike) -> PlazaData:
    """Read ``GT``, ``DR`` and ``init_heading_offset`` of a Plaza ``.mat`` file.

    Raises
    ------
    JouError
        A missing or unreadable file, a missing variable, wrong shapes, non-finite values (naming
        the variable and row), ``DR`` times that are not the ``GT`` times of the steps' ends,
        times that do not increase.
    """
    from scipy.io import loadmat  # scipy.io is slow to import; only this reader needs it

    where = os.fspath(path)
    p = Path(path)
    if not p.is_file():
        raise JouError(where, "no such file")
    try:
        m = loadmat(p)
    except Exception as err:  # noqa: BLE001 - scipy's parser fails on a damaged file in many ways
        raise JouError(where, f"cannot read as a MATLAB .mat file: {type(err).__name__}: {err}") from None
    for key in ("GT", "DR"):
        if key not in m:
            raise JouError(where, f"no variable {key} (variables: {', '.join(k for k in m if not k.startswith('__'))})")
    gt = _real_matrix(m["GT"], f"{where}: GT")
    dr = _real_matrix(m["DR"], f"{where}: DR")
    if gt.ndim != 2 or gt.shape[1] != 4 or len(gt) < 3:
        raise JouError(f"{where}: GT", f"expected an N x 4 table (time, x, y, heading), got shape {gt.shape}")
    if dr.shape != (len(gt) - 1, 3):
        raise JouError(f"{where}: DR", f"expected {len(gt) - 1} x 3 (time, distance, heading increment), got {dr.shape}")
    for key, a in (("GT", gt), ("DR", dr)):
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
        if len(bad):
            raise JouError(f"{where}: {key} row {bad[0] + 1}", f"non-finite value(s) {a[bad[0]].tolist()}")
    back = np.flatnonzero(np.diff(gt[:, 0]) <= 0)
    if len(back):
        raise JouError(f"{where}: GT row {back[0] + 2}", f"time {gt[back[0] + 1, 0]!r} s is not after the previous row's")
    off = np.flatnonzero(np.abs(dr[:, 0] - gt[1:, 0]) > 1e-6)
    if len(off):
        raise JouError(f"{where}: DR row {off[0] + 1}", f"time {dr[off[0], 0]!r} s is not GT's time of the step's end {gt[off[0] + 1, 0]!r}")
    h = m.get("init_heading_offset")
    heading_offset = 0.0
    if h is not None:
        hv = _real_matrix(h, f"{where}: init_heading_offset").ravel()
        if hv.size > 1:
            raise JouError(f"{where}: init_heading_offset", f"expected one number (rad), got {hv.size} values")
        heading_offset = float(hv[0]) if hv.size else 0.0
    if not math.isfinite(heading_offset):
        raise JouError(f"{where}: init_heading_offset", f"not finite ({heading_offset})")
    return PlazaData(where, gt, dr, heading_offset)


def _real_matrix(value, where: str) -> NDArray[np.float64]:
    """A variable of a ``.mat`` file as a float matrix, if it is one: real numbers (double, single,
    integer); complex numbers, text, logicals, cell arrays, structs and sparse matrices are errors
    naming the variable, never cast."""
    if not isinstance(value, np.ndarray):
        raise JouError(where, f"a {type(value).__name__} (a MATLAB sparse matrix?), expected a full numeric matrix")
    kind = value.dtype.kind
    what = {
        "c": "complex numbers", "U": "text", "S": "text", "b": "logical values", "V": "a struct",
        "O": "a cell array",
    }.get(kind)  # fmt: skip
    if value.dtype.names is not None:
        what = "a struct"
    if what is not None or kind not in "iuf":
        raise JouError(where, f"holds {what or value.dtype}, expected real numbers (a numeric matrix)")
    return value.astype(float)


def _stamps(t_s: ArrayLike) -> NDArray[np.int64]:
    return np.rint(np.asarray(t_s, dtype=float) * 1e9).astype(np.int64)


def dr_odometry(
    t_s: ArrayLike, dd: ArrayLike, dtheta: ArrayLike, frame_id: str = "odom", child_frame_id: str = "base_link"
) -> pd.DataFrame:
    """The dead reckoning as a ``nav_msgs/Odometry`` table, from the null pose.

    Parameters
    ----------
    t_s : array, shape (n,)
        Sample times (s): the first is the start, the others the ends of the n − 1 steps.
    dd, dtheta : arrays, shape (n − 1,)
        Distance (m) and heading (rad) increments of each step.

    Returns
    -------
    DataFrame
        Odometry schema; twist ``vx``, ``wz`` the step's mean velocities (0 at the first sample).
    """
    t = _stamps(t_s)
    dd = np.asarray(dd, dtype=float)
    dth = np.asarray(dtheta, dtype=float)
    pose = integrate_arcs(dd, dth)
    dt = np.diff(t) * 1e-9
    q = quaternion_from_yaw(pose[:, 2])
    n = len(t)
    zero = np.zeros(n)
    df = pd.DataFrame(
        {
            "stamp_ns": t, "time_ns": t.copy(), "x": pose[:, 0], "y": pose[:, 1], "z": zero,
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
            "vx": np.concatenate([[0.0], dd / dt]), "vy": zero, "vz": zero, "wx": zero, "wy": zero,
            "wz": np.concatenate([[0.0], dth / dt]),
        }
    )  # fmt: skip
    df.attrs.update({"msgtype": "nav_msgs/msg/Odometry", "frame_id": frame_id, "child_frame_id": child_frame_id})
    return df


def gt_reference(
    t_s: ArrayLike, x: ArrayLike, y: ArrayLike, heading: ArrayLike, heading_offset: float = 0.0, frame_id: str = "rtk"
) -> pd.DataFrame:
    """The ground truth as a ``geometry_msgs/PoseStamped`` table, yaw = heading + ``heading_offset``.

    Parameters
    ----------
    t_s, x, y, heading : arrays, shape (n,)
        s, m, m, rad as stored in ``GT``.
    heading_offset : float
        rad added to the heading (``init_heading_offset``: π for Plaza2, whose heading points backward).
    """
    t = _stamps(t_s)
    yaw = np.asarray(heading, dtype=float) + float(heading_offset)
    q = quaternion_from_yaw(yaw)
    df = pd.DataFrame(
        {
            "stamp_ns": t, "time_ns": t.copy(), "x": np.asarray(x, dtype=float), "y": np.asarray(y, dtype=float),
            "z": np.zeros(len(t)), "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
        }
    )  # fmt: skip
    df.attrs.update({"msgtype": "geometry_msgs/msg/PoseStamped", "frame_id": frame_id})
    return df


@dataclass(frozen=True)
class Glitch:
    """A jump of the reference position.

    Attributes
    ----------
    index : int
        The sample that jumped (0-based row of ``GT``).
    t_s : float
        Its time (s).
    jump_m : float
        The largest second difference ``|p[k+1] − 2 p[k] + p[k−1]|`` of the event (m).
    lateral_m : float
        The jump's component across the heading (m, signed, left positive).
    """

    index: int
    t_s: float
    jump_m: float
    lateral_m: float


def find_glitches(t_s: ArrayLike, xy: ArrayLike, yaw: ArrayLike, jump_m: float = GLITCH_JUMP_M) -> list[Glitch]:
    """Jumps of a position track: second differences above ``jump_m``, consecutive ones as one event.

    A jump of one sample off the track gives two large second differences (out and back); a step
    to a new offset gives one. Each event is reported at its largest second difference.

    Parameters
    ----------
    t_s : (n,) s
    xy : (n, 2) m
    yaw : (n,) rad, the forward direction (for the lateral component)
    jump_m : float

    Returns
    -------
    list of Glitch, in time order
    """
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(xy, dtype=float)
    yaw = np.asarray(yaw, dtype=float)
    if len(p) < 3:
        return []
    a = p[2:] - 2.0 * p[1:-1] + p[:-2]  # centred at samples 1 … n − 2
    mag = np.hypot(a[:, 0], a[:, 1])
    flagged = np.flatnonzero(mag > jump_m) + 1
    events: list[list[int]] = []
    for k in flagged.tolist():
        if events and k - events[-1][-1] <= 2:
            events[-1].append(k)
        else:
            events.append([k])
    out = []
    for ev in events:
        k = max(ev, key=lambda i: mag[i - 1])
        ak = a[k - 1]
        lat = -math.sin(yaw[k]) * ak[0] + math.cos(yaw[k]) * ak[1]
        out.append(Glitch(index=int(k), t_s=float(t[k]), jump_m=float(mag[k - 1]), lateral_m=float(lat)))
    return out


@dataclass(frozen=True)
class PlazaImport:
    """What :func:`import_plaza` wrote and found."""

    bag: Path
    setup: Path | None
    alignment: ClockAlignment | None
    glitches: list[Glitch]
    facts: dict[str, float]
    notes: list[str] = field(default_factory=list)


def import_plaza(
    mat_path: str | os.PathLike,
    out_bag: str | os.PathLike,
    *,
    setup_out: str | os.PathLike | None = None,
    compression: str | None = None,
) -> PlazaImport:
    """Convert a Plaza ``.mat`` file into a ROS1 bag (and optionally a setup file).

    Parameters
    ----------
    mat_path : path
    out_bag : path (``*.bag``), written atomically
    setup_out : path, optional
        A setup (SPEC §5): odom_filtered only, pose reference ``/rtk/pose``, ``body_in_base`` 0
        (the data give the ground truth of the robot itself), ``clock_offset: auto``, legs and
        groups of :data:`LEG_LENGTH_M`, :data:`VX_EDGES`, :data:`VTHETA_EDGES`.
    compression : None, 'bz2' or 'lz4'

    Returns
    -------
    PlazaImport
    """
    check_import_outputs(out_bag, setup_out, [mat_path])  # before any work
    data = read_plaza_mat(mat_path)
    name = Path(mat_path).name
    notes = [f"{name}: no raw odometry in the file (DR is encoders + gyro already): the setup has odom_filtered only"]
    gt, dr = data.gt, data.dr
    odom = dr_odometry(gt[:, 0], dr[:, 1], dr[:, 2])
    odom.attrs["topic"] = TOPICS["odom_filtered"]
    yaw = gt[:, 3] + data.heading_offset
    if data.heading_offset:
        notes.append(f"{name}: GT heading + init_heading_offset {data.heading_offset:.6f} rad taken as the forward direction")
    ref = gt_reference(gt[:, 0], gt[:, 1], gt[:, 2], gt[:, 3], data.heading_offset)
    ref.attrs["topic"] = REFERENCE_TOPIC
    glitches = find_glitches(gt[:, 0], gt[:, 1:3], yaw)
    for g in glitches:
        notes.append(
            f"{name}: GT row {g.index + 1} (t = {g.t_s:.3f} s): position jump of {g.jump_m:.3f} m "
            f"({g.lateral_m:+.3f} m across the heading) — kept, not removed"
        )
    # independence of the two (data/README.md)
    dr_heading = gt[0, 3] + np.concatenate([[0.0], np.cumsum(dr[:, 2])])
    same_heading = float(np.max(np.abs(np.unwrap(gt[:, 3]) - dr_heading)))
    steps = np.hypot(*np.diff(gt[:, 1:3], axis=0).T)
    same_dist = float(np.median(np.abs(steps - np.abs(dr[:, 1]))))
    if same_heading < 1e-9:
        notes.append(f"{name}: GT heading equals the heading integrated from DR (max difference {same_heading:.1e} rad): only GT's position is independent of the odometry")
    gt_dth = np.diff(np.unwrap(yaw))
    A = np.stack([gt_dth, np.ones_like(gt_dth)], axis=1)
    (a, b), *_ = np.linalg.lstsq(A, dr[:, 2], rcond=None)
    resid = float(np.std(dr[:, 2] - A @ np.array([a, b])))
    if same_heading >= 1e-9 and resid < 1e-9:
        notes.append(
            f"{name}: DR heading increments are {a:.6f} x the GT heading increments {b:+.4e} rad per step "
            f"(residual {resid:.1e} rad): the odometry's heading is derived from GT, its errors are this formula"
        )
    if same_dist < 1e-4:
        notes.append(f"{name}: DR distance increments equal the GT step lengths (median difference {same_dist:.1e} m): the odometry's distance is not independent of GT")
    odo_pose = np.stack([odom["x"].to_numpy(), odom["y"].to_numpy(), unwrap_yaw(odom)], axis=-1)
    ref_pose = np.stack([gt[:, 1], gt[:, 2], yaw], axis=-1)
    t_ns = odom["stamp_ns"].to_numpy()
    try:
        align = estimate_clock_offset(t_ns, ref_pose, t_ns, odo_pose, ClockSearch(max_offset_s=5.0, min_overlap_s=60.0),
                                      where=f"{name}: GT vs DR")  # fmt: skip
        notes.append(align.summary() + " [not applied: the setup says auto]")
    except JouError as err:
        align = None
        notes.append(f"{name}: GT vs DR: no clock offset found: {err.what}")
    dt = np.diff(gt[:, 0])
    facts = {
        "duration_s": float(gt[-1, 0] - gt[0, 0]),
        "median_period_s": float(np.median(dt)),
        "gt_path_m": float(np.sum(steps)),
        "dr_distance_m": float(np.sum(dr[:, 1])),
        "gt_turn_rad": float(np.unwrap(yaw)[-1] - np.unwrap(yaw)[0]),
        "dr_turn_rad": float(np.sum(dr[:, 2])),
        "median_speed_m_s": float(np.median(steps / dt)),
        "speed_p98_m_s": float(np.percentile(steps / dt, 98)),
        "dr_yaw_rate_p2_rad_s": float(np.percentile(dr[:, 2] / dt, 2)),
        "dr_yaw_rate_p98_rad_s": float(np.percentile(dr[:, 2] / dt, 98)),
        "glitches": float(len(glitches)),
    }
    tables = {TOPICS["odom_filtered"]: ("nav_msgs/msg/Odometry", odom), REFERENCE_TOPIC: ("geometry_msgs/msg/PoseStamped", ref)}
    setup_path = write_setup_of = None
    if setup_out is not None:
        setup = pose_setup(f"plaza-mower-{Path(mat_path).stem}", TOPICS, REFERENCE_TOPIC, [0.0, 0.0, 0.0], "auto", LEG_LENGTH_M, VX_EDGES, VTHETA_EDGES)
        header = (
            f"Setup of {Path(out_bag).name}, written by jou import plaza from {name}.\n"
            "No odom_raw: the file's DR is already encoders + gyro. body_in_base 0: GT is the robot's own pose.\n"
            + (f"clock_offset: auto (at import the clock module found {align.offset_s:+.4f} s, correlation {align.correlation:.3f}).\n" if align else "clock_offset: auto\n")
            + "Leg length and bins: the defaults of jou_lib.importers.plaza (see data/setups/plaza_mower.yaml)."
        )
        setup_path = Path(setup_out)
        write_setup_of = lambda p: write_setup(p, setup, header=header)  # noqa: E731
    # the bag and its setup: both new, or (on any failure) both as they were
    check_tables(tables, mat_path)
    write_import_outputs(out_bag, lambda p: write_bag(p, tables, compression=compression), setup_out, write_setup_of)
    return PlazaImport(Path(out_bag), setup_path, align, glitches, facts, notes)
