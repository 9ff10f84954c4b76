"""Legs of experiment 3: baglists (thesis §5.4.3), per-leg extraction from the bags (§4.6.1,
§6.4.2), the ``LEGS.csv`` file, and the group statistics with a stated outlier rule (4.55–4.56).

A *leg* runs from one Leica measurement of the facing triplet (``/leica/reflectors``) to the
next: the robot stands still at both ends, drives ≈ 3 m forward or backward in between. Every
odometry is reset to the null pose at the leg start (``T_start⁻¹ T``, the thesis's reset "when
a message containing a triplet of positions of the retroreflectors is received", §6.4.1), and
its final pose is compared with the reference motion of the triplets (4.51)–(4.54).

The *pose-at-a-measurement rule* (the thesis's script, §5.4.3: "at the time of receiving them,
the script saves the poses obtained from the data of the studied odometries"): the pose of an
odometry at a Leica measurement is its **last message received at or before the Leica message**
(both by bag receive time ``time_ns``, one clock). The robot stands still then, so the rule
does not depend on the odometries' rates. The end sample of one leg is the start sample of the
next, so consecutive legs chain exactly.

Per leg (:func:`extract_bag_legs`):

* commanded (vx, vθ): the median of the ``/cmd_vel`` messages of the leg whose vx or wz is
  non-zero (the ramps of the smooth start and stop are a minority), rounded to 1e-3; an interval
  without any is a re-measurement at a standstill, not a leg;
* IMU state: the §7 rule (:func:`jou_lib.accumulator.imu_initialised`: after 5 cm, raw and
  filtered positions differ by ≥ 0.1 mm iff the IMU works) on the raw positions and the
  filtered positions linearly interpolated to the raw header stamps, both reset at the leg
  start. The interpolation error, ≤ a·Δt²/8 (2.5e-5 m at a = 0.5 m/s², 50 Hz), must stay
  below 0.1 mm: it does for accelerations below 2 m/s²;
* Vive: the tracker's relative motion ``T_V_T(start)⁻¹ T_V_T(end)`` taken into the robot frame
  through the mount ``robot.T_R_TRACKER`` and projected to SE(2) there (the Vive frame itself
  is y-up in SteamVR, so its poses are not projected directly);
* reference: ``p(T_LO⁻¹ T_LF)`` from the two triplets (4.47)–(4.51); errors of the filtered and
  the raw odometry ``e = p(T_L⁻¹ T_O)`` (4.54); distance: the raw odometry's path length.

A loop is a forward leg followed by the next, backward leg; :func:`extract_legs` keeps at most
a baglist line's wanted count of complete loops per bag.
"""

from __future__ import annotations

import csv
import math
import os
import shlex
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy import stats as _sps

from . import robot
from ._io import atomic_write, parse_bool, read_csv_rows
from .accumulator import imu_initialised
from .errors import JouError
from .geometry import p, pose_from_triplet, relative_error, se2, se2_inv, se3_inv, yaw_from_quaternion
from .statistics import GroupStats, mean_and_covariance

__all__ = [
    "SIDES",
    "LEG_COLUMNS",
    "REMOVAL_COLUMNS",
    "GROUP_KEYS",
    "MIN_LEGS_FOR_COVARIANCE",
    "BaglistEntry",
    "Baglist",
    "parse_baglist",
    "triplet_problem",
    "extract_legs",
    "extract_bag_legs",
    "LegTrack",
    "leg_track",
    "pair_loops",
    "write_legs",
    "read_legs",
    "leave_one_out_outlier_test",
    "group_d0",
    "group_statistics",
    "outlier_mask",
]

#: Sides of the robot a baglist can name (the side whose triplet faces the laser tracker).
SIDES = ("LEFT", "RIGHT")

#: Column order of ``LEGS.csv``. Units: m, rad, m/s, rad/s, int ns; ``vive_*`` NaN without Vive.
LEG_COLUMNS = (
    "trajectory", "side", "baglist", "bag", "leg", "loop", "direction",
    "t_start_ns", "t_end_ns", "vx", "vtheta", "imu_ok", "distance",
    "filt_x", "filt_y", "filt_theta",
    "raw_x", "raw_y", "raw_theta",
    "vive_x", "vive_y", "vive_theta",
    "ref_x", "ref_y", "ref_theta",
    "e_x", "e_y", "e_theta",
    "raw_e_x", "raw_e_y", "raw_e_theta",
)  # fmt: skip
_STR_COLUMNS = ("trajectory", "side", "baglist", "bag", "direction")
_INT_COLUMNS = ("leg", "loop", "t_start_ns", "t_end_ns")
_NAN_OK = ("vive_x", "vive_y", "vive_theta")
_FLOAT_COLUMNS = tuple(c for c in LEG_COLUMNS if c not in _STR_COLUMNS + _INT_COLUMNS + ("imu_ok",))

#: One group of legs: the keys of a ``STATS.csv`` row.
GROUP_KEYS = ("trajectory", "vx", "vtheta", "imu_ok")
#: Columns of the record of removed legs and skipped groups returned by :func:`group_statistics`.
REMOVAL_COLUMNS = (
    "trajectory", "vx", "vtheta", "imu_ok", "reason", "bag", "leg", "loop", "direction",
    "n_group", "d2", "T2", "F", "p_value", "threshold",
)  # fmt: skip
#: A group needs more legs than this for a (non-singular 3 × 3) covariance.
MIN_LEGS_FOR_COVARIANCE = 4
#: The three error components tested and summarised.
_E = ("e_x", "e_y", "e_theta")

# Triplet sanity limits (m). The thesis's reflectors are 0.1–0.4 m apart and the third one lies
# ≈ 6 cm off the line through the first two (robot.REFLECTORS_R).
_MIN_SEPARATION_M = 1e-3
_MIN_OFF_LINE_M = 1e-3


# --- baglists (thesis §5.4.3) ------------------------------------------------------------------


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
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise JouError(str(path), "no such baglist") from None
    except (OSError, UnicodeDecodeError) as err:
        raise JouError(str(path), f"cannot read the baglist: {err}") from err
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


def triplet_problem(r: NDArray[np.float64]) -> str | None:
    """Why a measured triplet (3 × 3, rows reflectors 1–3, m) cannot give a pose, or None if it can.

    Degenerate: a non-finite coordinate; two reflectors closer than 1 mm (in 3-D), or reflectors
    1 and 2 closer than 1 mm in xy (no heading, 4.49); the three on one line (the third within
    1 mm of the line through the other two, in 3-D: all three share one y in the robot frame,
    so they are collinear in xy by design and only the 3-D test is meaningful).
    """
    r = np.asarray(r, dtype=float)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        return "a reflector coordinate is missing or not finite"
    for i, j in ((0, 1), (0, 2), (1, 2)):
        if np.linalg.norm(r[i] - r[j]) < _MIN_SEPARATION_M:
            return f"reflectors {i + 1} and {j + 1} coincide"
    if np.hypot(*(r[0, :2] - r[1, :2])) < _MIN_SEPARATION_M:
        return "reflectors 1 and 2 coincide in xy (no heading)"
    sides = [np.linalg.norm(r[1] - r[0]), np.linalg.norm(r[2] - r[0]), np.linalg.norm(r[2] - r[1])]
    area2 = np.linalg.norm(np.cross(r[1] - r[0], r[2] - r[0]))  # twice the triangle's area
    if area2 / max(sides) < _MIN_OFF_LINE_M:  # the height over the longest side
        return "the three reflectors are collinear"
    return None


def _planar(df: pd.DataFrame) -> NDArray[np.float64]:
    """SE(2) stack of a pose table (x, y and the yaw of qx qy qz qw)."""
    yaw = yaw_from_quaternion(df["qx"].to_numpy(), df["qy"].to_numpy(), df["qz"].to_numpy(), df["qw"].to_numpy())
    return se2(df["x"].to_numpy(float), df["y"].to_numpy(float), yaw)


class _Track:
    """An odometry-like pose track: receive times, header stamps and SE(2) poses."""

    def __init__(self, df: pd.DataFrame) -> None:
        self.time_ns = df["time_ns"].to_numpy(np.int64)
        self.stamp_ns = df["stamp_ns"].to_numpy(np.int64)
        self.T = _planar(df) if len(df) else np.zeros((0, 3, 3))
        self.xy = self.T[:, :2, 2]

    def at(self, t_ns: int) -> int:
        """Index of the last message received at or before ``t_ns`` (−1 if none)."""
        return int(np.searchsorted(self.time_ns, t_ns, side="right")) - 1

    def relative(self, i0: int, i1: int) -> NDArray[np.float64]:
        """``T_start⁻¹ T_end``: the final pose with the odometry reset at the leg start."""
        return se2_inv(self.T[i0]) @ self.T[i1]

    def reset_xy(self, i0: int, i1: int) -> NDArray[np.float64]:
        """Positions of samples i0 … i1 in the frame of sample i0."""
        return (se2_inv(self.T[i0]) @ self.T[i0 : i1 + 1])[:, :2, 2]


class _ViveTrack:
    """The Vive poses T_V_T (SE(3)) of a bag, projected to the robot's planar motion.

    The Vive frame V need not have z up (SteamVR's is y-up), so its poses are not projected
    directly: the relative motion of the tracker, ``T_V_T(t0)⁻¹ T_V_T(t1)``, is expressed in
    the robot frame through the tracker's mount (``T_R_T · … · T_R_T⁻¹``, robot.T_R_TRACKER),
    whose z axis is vertical, and projected to SE(2) there: x, y of the translation and the
    yaw ``arctan2(R21, R11)`` of the rotation.
    """

    def __init__(self, df: pd.DataFrame) -> None:
        from scipy.spatial.transform import Rotation

        self.time_ns = df["time_ns"].to_numpy(np.int64)
        n = len(df)
        q = df[["qx", "qy", "qz", "qw"]].to_numpy(float)
        norm = np.linalg.norm(q, axis=1)
        ok = np.isfinite(norm) & (norm > 1e-9)
        self.T = np.full((n, 4, 4), np.nan)
        if ok.any():
            self.T[ok, :3, :3] = Rotation.from_quat(q[ok] / norm[ok, None]).as_matrix()
        self.T[:, :3, 3] = df[["x", "y", "z"]].to_numpy(float)
        self.T[:, 3, :] = (0.0, 0.0, 0.0, 1.0)

    def at(self, t_ns: int) -> int:
        return int(np.searchsorted(self.time_ns, t_ns, side="right")) - 1

    def relative(self, i0: int, i1: int) -> NDArray[np.float64]:
        """Planar pose [x, y, θ] of the robot's motion between samples i0 and i1."""
        M = robot.T_R_TRACKER @ se3_inv(self.T[i0]) @ self.T[i1] @ se3_inv(robot.T_R_TRACKER)
        return np.array([M[0, 3], M[1, 3], np.arctan2(M[1, 0], M[0, 0])])


def _read_bag(bag: Path, salvage: bool = False, notes: list[str] | None = None) -> dict[str, pd.DataFrame]:
    """The tables of one bag: the required topics (JouError naming the missing one) and the Vive.

    ``salvage``: a bag that cannot be opened (cut short, its index lost) is read up to its last
    complete chunk (:func:`jou_lib.bags.salvage_bag`), and what was lost is added to ``notes``.
    """
    from .bags import list_topics, read_topics, salvage_bag  # only the bag module imports rosbags

    try:
        present = list_topics(bag)  # the bag's index only
    except JouError:
        if not salvage or bag.suffix != ".bag":
            raise
        with tempfile.TemporaryDirectory() as tmp:
            report = salvage_bag(bag, Path(tmp) / bag.name)
            if notes is not None:
                notes.append(f"salvage: {report}")
            return _read_bag(Path(tmp) / bag.name)
    required = (robot.TOPIC_ODOM_RAW, robot.TOPIC_ODOM_FILTERED, robot.TOPIC_CMD_VEL, robot.TOPIC_LEICA)
    for topic in required:
        if topic not in present:
            have = ", ".join(sorted(present)) or "none"
            raise JouError(f"{bag.name}: {topic}", f"topic missing from the bag (topics present: {have})")
    wanted = list(required) + ([robot.TOPIC_VIVE] if robot.TOPIC_VIVE in present else [])
    tables = read_topics(bag, wanted)
    for topic, cols in (
        (robot.TOPIC_ODOM_RAW, ("x", "y", "qx", "qy", "qz", "qw")),
        (robot.TOPIC_ODOM_FILTERED, ("x", "y", "qx", "qy", "qz", "qw")),
        (robot.TOPIC_CMD_VEL, ("vx", "wz")),
        (robot.TOPIC_VIVE, ("x", "y", "qx", "qy", "qz", "qw")),
    ):
        if topic not in tables:
            continue
        missing = [c for c in cols if c not in tables[topic].columns]
        if missing:
            msgtype = tables[topic].attrs.get("msgtype", "?")
            raise JouError(f"{bag.name}: {topic}", f"type {msgtype} lacks the field(s) {', '.join(missing)}")
    if "x1" not in tables[robot.TOPIC_LEICA].columns and len(tables[robot.TOPIC_LEICA]):
        msgtype = tables[robot.TOPIC_LEICA].attrs.get("msgtype", "?")
        raise JouError(f"{bag.name}: {robot.TOPIC_LEICA}", f"type {msgtype} is not a PoseArray of reflectors")
    return tables


def _triplets(df: pd.DataFrame) -> tuple[NDArray[np.float64], list[str | None]]:
    """(k, 3, 3) triplets of the Leica table and, per message, why it is unusable (or None)."""
    n = len(df)
    if n == 0:
        return np.zeros((0, 3, 3)), []

    def col(name: str) -> NDArray[np.float64]:  # fewer than 3 poses: NaN, a degenerate triplet
        return df[name].to_numpy(float) if name in df.columns else np.full(n, np.nan)

    r = np.stack([np.column_stack([col(f"{c}{i}") for c in "xyz"]) for i in (1, 2, 3)], axis=1)
    extra = [c for c in df.columns if c[:1] in "xyz" and c[1:].isdigit() and int(c[1:]) > 3]
    extra_set = df[extra].notna().any(axis=1).to_numpy() if extra else np.zeros(n, bool)
    problems = []
    for k in range(n):
        if extra_set[k]:
            problems.append("the message has more than the 3 reflectors of a triplet")
        else:
            problems.append(triplet_problem(r[k]))
    return r, problems


_NO_MOTION = "no motion command (/cmd_vel) between the two Leica measurements"


def _leg(
    raw: _Track,
    filt: _Track,
    vive: _ViveTrack | None,
    cmd_vx: NDArray[np.float64],
    cmd_wz: NDArray[np.float64],
    r_start: NDArray[np.float64],
    r_end: NDArray[np.float64],
    t0: int,
    t1: int,
    cmd_decimals: int,
) -> dict | str:
    """The columns of one leg, or why it cannot be used (see :func:`extract_bag_legs`)."""
    moving = ((cmd_vx != 0) | (cmd_wz != 0)) & np.isfinite(cmd_vx) & np.isfinite(cmd_wz)
    if not moving.any():
        return _NO_MOTION
    vx = round(float(np.median(cmd_vx[moving])), cmd_decimals) + 0.0  # + 0.0: no -0.0
    vth = round(float(np.median(cmd_wz[moving])), cmd_decimals) + 0.0
    if vx == 0:
        return f"the median commanded vx is 0 (vtheta {vth:g}): neither forward nor backward"
    i0, i1 = raw.at(t0), raw.at(t1)
    j0, j1 = filt.at(t0), filt.at(t1)
    if i0 < 0 or j0 < 0:
        return "no odometry message before the leg start"
    if i1 <= i0 or j1 <= j0:
        return "no odometry message during the leg"
    # IMU state (§7): the filtered positions at the raw stamps, both reset at the leg start.
    raw_xy = raw.reset_xy(i0, i1)
    f_xy = filt.reset_xy(j0, j1)
    ts, fs = raw.stamp_ns[i0 : i1 + 1], filt.stamp_ns[j0 : j1 + 1]
    inside = (ts >= fs.min()) & (ts <= fs.max())
    order = np.argsort(fs, kind="stable")  # stamps need not be monotonic in real bags
    f_at = np.column_stack([np.interp(ts[inside], fs[order], f_xy[order, c]) for c in (0, 1)])
    imu_ok = imu_initialised(raw_xy[inside], f_at) if inside.any() else None
    if imu_ok is None:
        return "IMU state undecided: the raw odometry drove less than 5 cm during the leg"
    T_raw = raw.relative(i0, i1)  # the odometries reset to the null pose at the leg start
    T_filt = filt.relative(j0, j1)
    T_L_O = pose_from_triplet(r_start)  # (4.47), (4.49)
    T_L_F = pose_from_triplet(r_end)  # (4.48), (4.50)
    ref = p(se2_inv(T_L_O) @ T_L_F)  # p(T_L), (4.51)–(4.52)
    e = relative_error(T_L_O, T_L_F, T_filt)  # (4.54)
    e_raw = relative_error(T_L_O, T_L_F, T_raw)
    vive_pose = np.full(3, np.nan)
    if vive is not None and len(vive.time_ns):
        v0, v1 = vive.at(t0), vive.at(t1)
        if 0 <= v0 < v1:
            vive_pose = vive.relative(v0, v1)
    f, rw = p(T_filt), p(T_raw)
    return {
        "direction": "forward" if vx > 0 else "backward",
        "vx": vx,
        "vtheta": vth,
        "imu_ok": bool(imu_ok),
        "distance": float(np.sum(np.hypot(*np.diff(raw.xy[i0 : i1 + 1], axis=0).T))),
        "filt_x": f[0], "filt_y": f[1], "filt_theta": f[2],
        "raw_x": rw[0], "raw_y": rw[1], "raw_theta": rw[2],
        "vive_x": vive_pose[0], "vive_y": vive_pose[1], "vive_theta": vive_pose[2],
        "ref_x": ref[0], "ref_y": ref[1], "ref_theta": ref[2],
        "e_x": e[0], "e_y": e[1], "e_theta": e[2],
        "raw_e_x": e_raw[0], "raw_e_y": e_raw[1], "raw_e_theta": e_raw[2],
    }  # fmt: skip


#: Leg values that must be finite for a leg to be used.
_MUST_BE_FINITE = ("filt_x", "filt_y", "filt_theta", "raw_x", "raw_y", "raw_theta", "e_x", "e_y", "e_theta", "distance")


def extract_bag_legs(
    bag: str | os.PathLike, cmd_decimals: int = 3, tables: dict[str, pd.DataFrame] | None = None
) -> tuple[list[dict], list[dict]]:
    """All legs of one bag, before the loop selection of :func:`extract_legs`.

    Leg ``k`` (1-based) runs from the k-th to the (k+1)-th Leica message. Each odometry's pose at
    a Leica message is its last message received at or before it (module docstring); the final
    pose of a leg is ``T_start⁻¹ T_end`` (the reset at the leg start). The commanded (vx, vθ)
    is the median over the ``/cmd_vel`` messages received during the leg whose vx or wz is
    non-zero, rounded to ``cmd_decimals`` decimals (commands are set points; the rounding makes
    the group keys exact). The IMU state is the §7 rule
    (:func:`jou_lib.accumulator.imu_initialised`) on the leg's raw positions and the filtered
    positions interpolated (linearly, by header stamp) to the raw stamps, both reset at the
    leg start. The distance is the path length of the raw odometry over the leg.

    Returns
    -------
    legs : list of dict
        One per usable leg, with the per-bag columns of :data:`LEG_COLUMNS` (no trajectory,
        side, baglist, loop) and ``seq``, its index among the intervals with motion commands.
    skipped : list of dict
        ``{bag, leg, t_start_ns, t_end_ns, reason}`` per skipped leg.
    """
    bag = Path(bag)
    if tables is None:
        tables = _read_bag(bag)
    raw = _Track(tables[robot.TOPIC_ODOM_RAW])
    filt = _Track(tables[robot.TOPIC_ODOM_FILTERED])
    vive = _ViveTrack(tables[robot.TOPIC_VIVE]) if robot.TOPIC_VIVE in tables else None
    cmd = tables[robot.TOPIC_CMD_VEL]
    cmd_t = cmd["time_ns"].to_numpy(np.int64)
    cmd_vx = cmd["vx"].to_numpy(float)
    cmd_wz = cmd["wz"].to_numpy(float)
    leica = tables[robot.TOPIC_LEICA]
    r, problems = _triplets(leica)
    t_leica = leica["time_ns"].to_numpy(np.int64)

    legs: list[dict] = []
    skipped: list[dict] = []
    seq = 0  # index among the intervals with motion commands (a re-measurement at a standstill is none)
    for k in range(1, len(t_leica)):
        t0, t1 = int(t_leica[k - 1]), int(t_leica[k])
        base = {"bag": bag.name, "leg": k, "t_start_ns": t0, "t_end_ns": t1}
        sel = (cmd_t > t0) & (cmd_t <= t1)
        if np.any(sel & ((cmd_vx != 0) | (cmd_wz != 0))):
            seq += 1
        else:
            skipped.append({**base, "reason": _NO_MOTION})
            continue
        if problems[k - 1] or problems[k]:
            which = "start" if problems[k - 1] else "end"
            reason = f"degenerate Leica triplet at the leg {which}: {problems[k - 1] or problems[k]}"
            skipped.append({**base, "reason": reason})
            continue
        res = _leg(raw, filt, vive, cmd_vx[sel], cmd_wz[sel], r[k - 1], r[k], t0, t1, cmd_decimals)
        if isinstance(res, str):
            skipped.append({**base, "reason": res})
        elif bad := [c for c in _MUST_BE_FINITE if not np.isfinite(res[c])]:
            # a NaN/inf pose in the bag must not turn into a number (or a NaN) in the statistics
            skipped.append({**base, "reason": f"non-finite odometry during the leg ({', '.join(bad)})"})
        else:
            legs.append({**base, **res, "seq": seq})
    return legs, skipped


class LegTrack(NamedTuple):
    """The raw and the filtered odometry during one leg, each reset to the null pose at its start.

    The samples run from each odometry's pose at the leg's start Leica message to its pose at
    the end one (the pose-at-a-measurement rule of the module docstring), so the first pose is
    exactly [0, 0, 0] and the last one is the leg's ``raw_*`` / ``filt_*`` columns. Times are bag
    receive times (int ns); θ is continuous (unwrapped) over the leg.
    """

    bag: str
    leg: int
    t_start_ns: int
    raw_time_ns: NDArray[np.int64]  # (k,)
    raw: NDArray[np.float64]  # (k, 3): x, y (m), θ (rad) in the leg's start frame
    filt_time_ns: NDArray[np.int64]  # (m,)
    filt: NDArray[np.float64]  # (m, 3)


def _reset_series(track: _Track, i0: int, i1: int) -> NDArray[np.float64]:
    pose = p(se2_inv(track.T[i0]) @ track.T[i0 : i1 + 1])
    pose[:, 2] = np.unwrap(pose[:, 2])
    return pose


def leg_track(
    tables: dict[str, pd.DataFrame], t_start_ns: int, t_end_ns: int, *, bag: str = "", leg: int = 0
) -> LegTrack:
    """The odometries of one leg (for the report's path and θ(t) plots), reset at the leg start.

    Parameters
    ----------
    tables : dict
        The bag's tables by topic (at least the raw and the filtered odometry), as read by
        :func:`jou_lib.bags.read_topics`.
    t_start_ns, t_end_ns : int
        Receive times of the leg's start and end Leica messages (``LEGS.csv`` ``t_start_ns``,
        ``t_end_ns``).
    bag, leg : optional
        Labels carried into the result.

    Returns
    -------
    LegTrack
        Each odometry from its last message at or before ``t_start_ns`` to its last one at or
        before ``t_end_ns``, as ``T_start⁻¹ T`` (the reset of §6.4.1).
    """
    return _leg_track(_Track(tables[robot.TOPIC_ODOM_RAW]), _Track(tables[robot.TOPIC_ODOM_FILTERED]),
                      t_start_ns, t_end_ns, bag, leg)  # fmt: skip


def _leg_track(raw: _Track, filt: _Track, t_start_ns: int, t_end_ns: int, bag: str, leg: int) -> LegTrack:
    out = {}
    for name, track, topic in (("raw", raw, robot.TOPIC_ODOM_RAW), ("filt", filt, robot.TOPIC_ODOM_FILTERED)):
        i0, i1 = track.at(t_start_ns), track.at(t_end_ns)
        if i0 < 0 or i1 < i0:
            raise JouError(f"{bag or 'bag'}: {topic}", f"no odometry message at the start of leg {leg}")
        out[name] = (track.time_ns[i0 : i1 + 1].copy(), _reset_series(track, i0, i1))
    return LegTrack(bag, int(leg), int(t_start_ns), out["raw"][0], out["raw"][1], out["filt"][0], out["filt"][1])


def pair_loops(legs: Sequence[dict]) -> tuple[list[tuple[dict, dict]], list[dict]]:
    """Complete loops of one bag: a forward leg immediately followed by a backward leg.

    "Immediately" counts the intervals between Leica measurements that had motion commands
    (``seq``; an interval without one is a re-measurement at a standstill, not a leg), or the
    leg index when ``seq`` is absent. Returns the loops in order and the legs in none.
    """
    loops, orphans = [], []
    i = 0
    while i < len(legs):
        a = legs[i]
        b = legs[i + 1] if i + 1 < len(legs) else None
        key = "seq" if "seq" in a else "leg"
        if a["direction"] == "forward" and b is not None and b["direction"] == "backward" and b[key] == a[key] + 1:
            loops.append((a, b))
            i += 2
        else:
            orphans.append(a)
            i += 1
    return loops, orphans


def _stamp_notes(bag: str, tables: dict[str, pd.DataFrame]) -> list[str]:
    """Report header stamps that go backwards or repeat in the odometry topics.

    The stated rule: poses are matched to the Leica measurements by *receive* time (bag order,
    always sorted); the header stamps are used only to interpolate the filtered odometry to the
    raw odometry's stamps for the IMU-state test, after a stable sort (repeats keep bag order).
    """
    out = []
    for topic in (robot.TOPIC_ODOM_RAW, robot.TOPIC_ODOM_FILTERED):
        d = np.diff(tables[topic]["stamp_ns"].to_numpy(np.int64))
        back, same = int(np.sum(d < 0)), int(np.sum(d == 0))
        if back or same:
            out.append(
                f"{bag}: {topic}: header stamps go backwards {back} times and repeat {same} times; "
                "matched by receive time, stamps sorted for interpolation"
            )
    return out


def extract_legs(
    baglists: Iterable[Baglist | str | os.PathLike],
    progress: bool = False,
    cmd_decimals: int = 3,
    *,
    return_tracks: bool = False,
    salvage: bool = False,
) -> pd.DataFrame | tuple[pd.DataFrame, list[LegTrack]]:
    """One row per leg of the baglists' bags (§5.4.3, §6.4.2), columns :data:`LEG_COLUMNS`.

    Each bag is read once. From each bag at most the baglist's wanted count of complete loops
    is taken, in order (a loop = a forward leg followed by the next, backward leg); ``loop``
    counts them from 1 across the bags of a trajectory (a baglist title) in order. Legs that
    cannot be used (a degenerate Leica triplet at either end, no motion command, no odometry,
    an undecided IMU state) are skipped; a leg whose partner was skipped belongs to no complete
    loop and is left out too. Nothing of this is an error: it is reported in
    ``df.attrs['skipped']`` (dicts: baglist, bag, leg, t_start_ns, t_end_ns, reason) and as
    lines of text in ``df.attrs['notes']`` (a bag with fewer loops than wanted, legs left out).

    Parameters
    ----------
    baglists : Baglist or path, several
    progress : bool
        Show a progress bar over the bags (stderr).
    cmd_decimals : int
        Decimals the median commanded velocities are rounded to.
    return_tracks : bool
        Also return the odometry time series of every leg (:func:`leg_track`), read from the
        same pass over the bags: ``(df, tracks)`` with ``tracks[i]`` the leg of row ``i``.

    Raises
    ------
    JouError
        A missing bag topic (``BAG: TOPIC``, naming the topics present), an unreadable bag, a
        malformed baglist, or no leg at all.
    """
    if isinstance(baglists, (str, os.PathLike, Baglist)):
        baglists = [baglists]
    lists = [b if isinstance(b, Baglist) else parse_baglist(b) for b in baglists]
    if not lists:
        raise JouError("extract", "no baglist given")
    jobs = [(bl, entry) for bl in lists for entry in bl.entries]
    if progress:
        from tqdm import tqdm

        jobs = tqdm(jobs, desc="bags", unit="bag")
    rows: list[dict] = []
    skipped: list[dict] = []
    notes: list[str] = []
    loop_no: dict[str, int] = {}
    tracks: list[LegTrack] = []
    for bl, entry in jobs:
        tables = _read_bag(entry.bag, salvage, notes)
        notes.extend(_stamp_notes(entry.bag.name, tables))
        legs, skip = extract_bag_legs(entry.bag, cmd_decimals=cmd_decimals, tables=tables)
        if return_tracks:
            odo = (_Track(tables[robot.TOPIC_ODOM_RAW]), _Track(tables[robot.TOPIC_ODOM_FILTERED]))
        for s in skip:
            skipped.append({"baglist": bl.path.name, **s})
            notes.append(f"{entry.bag.name}: leg {s['leg']} skipped: {s['reason']}")
        loops, orphans = pair_loops(legs)
        for o in orphans:
            skipped.append(
                {"baglist": bl.path.name, **{k: o[k] for k in ("bag", "leg", "t_start_ns", "t_end_ns")},
                 "reason": f"{o['direction']} leg in no complete loop"}
            )  # fmt: skip
            notes.append(f"{entry.bag.name}: leg {o['leg']} ({o['direction']}) left out: in no complete loop")
        if len(loops) < entry.loops:
            notes.append(
                f"{bl.path.name}:{entry.line}: {entry.bag.name} has {len(loops)} complete loops, "
                f"{entry.loops} wanted; all {len(loops)} taken"
            )
        elif len(loops) > entry.loops:
            notes.append(
                f"{bl.path.name}:{entry.line}: {entry.bag.name} has {len(loops)} complete loops, "
                f"the first {entry.loops} taken"
            )
        for fwd, bwd in loops[: entry.loops]:
            loop_no[bl.title] = loop_no.get(bl.title, 0) + 1
            for leg in (fwd, bwd):
                rows.append(
                    {"trajectory": bl.title, "side": bl.side, "baglist": bl.path.name, "loop": loop_no[bl.title], **leg}
                )
                if return_tracks:
                    tracks.append(_leg_track(*odo, leg["t_start_ns"], leg["t_end_ns"], entry.bag.name, leg["leg"]))
    if not rows:
        why = "; ".join(sorted({s["reason"] for s in skipped})) or "no Leica measurements"
        raise JouError(", ".join(str(b.path) for b in lists), f"no complete loop of legs found ({why})")
    df = pd.DataFrame(rows, columns=list(LEG_COLUMNS))
    df = df.astype({c: "int64" for c in _INT_COLUMNS} | {"imu_ok": bool})
    df.attrs["skipped"] = skipped
    df.attrs["notes"] = notes
    df.attrs["source_files"] = [b.path.name for b in lists]
    return (df, tracks) if return_tracks else df


# --- LEGS.csv ----------------------------------------------------------------------------------


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return "" if math.isnan(v) else repr(float(v))
    return str(v)


def write_legs(df: pd.DataFrame, path: str | os.PathLike) -> None:
    """Write legs as ``LEGS.csv`` atomically: columns :data:`LEG_COLUMNS`, floats in full
    precision (round-trip exact), ``imu_ok`` true/false, NaN as an empty field."""
    missing = [c for c in LEG_COLUMNS if c not in df.columns]
    if missing:
        raise JouError(str(path), f"legs lack the column(s) {', '.join(missing)}")
    with atomic_write(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(LEG_COLUMNS)
        for rec in df[list(LEG_COLUMNS)].itertuples(index=False):
            w.writerow([_fmt(v) for v in rec])


def read_legs(path: str | os.PathLike) -> pd.DataFrame:
    """Read a ``LEGS.csv`` written by :func:`write_legs`. Errors name the file and the row.

    Lines starting with ``#`` are comments; the header must hold every column of
    :data:`LEG_COLUMNS` (extra columns are kept). Numbers must be finite except ``vive_*``
    (empty or NaN without a Vive). ``df.attrs['source_files']`` holds the file name.
    """
    path = Path(path)
    reader = read_csv_rows(path, LEG_COLUMNS, "LEGS.csv")
    names = reader.fieldnames or []
    rows = []
    for k, rec in enumerate(reader, start=1):
        where = f"{path}: row {k}"
        if None in rec or any(v is None for v in rec.values()):
            raise JouError(where, f"expected {len(names)} fields")
        out = dict(rec)
        try:
            for c in _INT_COLUMNS:
                out[c] = int(rec[c])
            for c in _FLOAT_COLUMNS:
                s = rec[c].strip()
                v = float("nan") if (s == "" and c in _NAN_OK) else float(s)
                if not math.isfinite(v) and not (c in _NAN_OK and math.isnan(v)):
                    raise ValueError(f"{c} is not finite ({rec[c]!r})")
                out[c] = v
            out["imu_ok"] = parse_bool(rec["imu_ok"])
        except ValueError as err:
            raise JouError(where, str(err)) from None
        if out["side"] not in SIDES:
            raise JouError(where, f"side must be LEFT or RIGHT, got {out['side']!r}")
        if out["direction"] not in ("forward", "backward"):
            raise JouError(where, f"direction must be forward or backward, got {out['direction']!r}")
        rows.append(out)
    if not rows:
        raise JouError(str(path), "no data rows")
    df = pd.DataFrame(rows, columns=list(names))
    df = df.astype({c: "int64" for c in _INT_COLUMNS} | {c: float for c in _FLOAT_COLUMNS} | {"imu_ok": bool})
    df.attrs["source_files"] = [path.name]
    return df


# --- group statistics with an outlier rule (4.55–4.56) -----------------------------------------


def leave_one_out_outlier_test(errors: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Leave-one-out Hotelling statistics of each row of ``errors`` (n, p) against the others.

    For a leg x and the other m = n − 1 legs with mean x̄ and unbiased covariance S, the squared
    Mahalanobis distance is ``d² = (x − x̄)ᵀ S⁻¹ (x − x̄)``. If all legs are i.i.d. N_p(µ, Σ),
    x − x̄ ~ N(0, (1 + 1/m) Σ) independently of (m − 1) S ~ W_p(Σ, m − 1), so
    ``T² = m/(m + 1) · d²`` is Hotelling's T²(p, m − 1) and
    ``F = T² (m − p) / (p (m − 1)) ~ F(p, m − p)`` exactly, by ``T²(p, ν) = νp/(ν − p + 1) ·
    F(p, ν − p + 1)`` with ν = m − 1 (Hotelling's T² of a new observation: Mardia, Kent & Bibby
    1979, *Multivariate Analysis*, §3.5; its use as the critical value of a test for one
    multivariate outlier: K. I. Penny 1996, *Appl. Statist.* 45(1), 73–81). Needs m > p
    (n ≥ p + 2). The in-sample distance (x in its own mean and S) would instead follow a scaled
    Beta, (n − 1)²/n · Beta(p/2, (n − p − 1)/2), and masks the outlier it contains.

    Returns
    -------
    d2, T2, F, p_value : ndarray, shape (n,)
        ``p_value`` is the upper tail of F(p, m − p) (NaN if S is singular).
    """
    X = np.asarray(errors, dtype=float)
    n, dim = X.shape
    m = n - 1
    if m <= dim:
        raise ValueError(f"the leave-one-out test needs n ≥ {dim + 2} rows, got {n}")
    d2 = np.full(n, np.nan)
    for i in range(n):
        others = np.delete(X, i, axis=0)
        mu = others.mean(axis=0)
        S = np.cov(others, rowvar=False, ddof=1)
        w = np.linalg.eigvalsh(S)
        if not (w[0] > 1e-12 * max(w[-1], np.finfo(float).tiny)):
            continue  # singular covariance: no distance
        diff = X[i] - mu
        d2[i] = float(diff @ np.linalg.solve(S, diff))
    T2 = m / (m + 1) * d2
    F = T2 * (m - dim) / (dim * (m - 1))
    pv = _sps.f.sf(F, dim, m - dim)
    return d2, T2, F, pv


#: How far the median driven distance of a group may be from the given d0 (fraction).
D0_TOLERANCE = 0.15


def group_d0(distances: Sequence[float], d0: float | None = robot.LEG_LENGTH_M, where: str = "legs") -> float:
    """Leg length d0 of a group (m), the distance the model's statistics refer to (4.68).

    The thesis's d0 is a constant of the experiment (3 m legs, driven until the EKF odometry
    reports 3 m, §6.4.1), so a given ``d0`` is used as it is, after a sanity check: the median
    driven distance must lie within :data:`D0_TOLERANCE` of it (the reference frame of (4.47)
    is off the centre of rotation, so its path on an arc is shorter or longer than the robot's).
    ``d0=None`` takes the median driven distance, rounded to 1 mm.
    """
    med = float(np.median(np.asarray(distances, dtype=float)))
    if d0 is None:
        return round(med, 3)
    if abs(med - d0) > D0_TOLERANCE * d0:
        raise JouError(where, f"the legs' median driven distance {med:.3f} m is not near d0 = {d0:g} m; give the leg length (--d0)")
    return float(d0)


def _as_legs(legs) -> tuple[pd.DataFrame, list[str]]:
    if isinstance(legs, pd.DataFrame):
        return legs, list(legs.attrs.get("source_files", []))
    if isinstance(legs, (str, os.PathLike)):
        df = read_legs(legs)
        return df, [Path(legs).name]
    frames, names = [], []
    for item in legs:
        df, nm = _as_legs(item)
        frames.append(df)
        names += nm
    if not frames:
        raise JouError("stats", "no legs given")
    return pd.concat(frames, ignore_index=True), names


def group_statistics(
    legs,
    outlier_alpha: float | None = 0.01,
    ddof: int = 1,
    *,
    d0: float | None = robot.LEG_LENGTH_M,
    source: str | None = None,
) -> tuple[list[GroupStats], pd.DataFrame]:
    """Statistics per group (trajectory, vx, vθ, imu_ok), eqs. (4.55)–(4.56), with outliers removed.

    **Outlier rule** (replacing the thesis's manual removal of a few legs, §6.4.3): within a
    group of n legs, compute every leg's leave-one-out statistic F_i (see
    :func:`leave_one_out_outlier_test`: exactly F(3, n − 4) for Gaussian legs) on the error
    vector ``[e_x, e_y, e_θ]``; if the smallest p-value is below ``outlier_alpha / n``
    (Bonferroni over the n legs of the group, so a Gaussian group loses a leg with probability
    ≤ outlier_alpha), remove that leg and repeat with n − 1 legs, while n ≥ 5. The test
    always uses the unbiased covariance; ``ddof`` is the normalisation of the reported Σe.
    ``outlier_alpha`` None or 0 turns the removal off.

    A group with n ≤ 3 legs gets no covariance: it is reported (``reason`` 'too few legs'),
    not returned; a group of 4 is fitted without the test (``reason`` 'no outlier test').

    Parameters
    ----------
    legs : DataFrame, LEGS.csv path, or a sequence of them
    outlier_alpha : float or None
    ddof : int
        1: Σe = 1/(n − 1) Σ (e − µ)(e − µ)ᵀ (as numpy.cov); 0: the 1/n of (4.56).
    d0 : float or None
        The leg length the statistics refer to (m), see :func:`group_d0`; default 3 m.
    source : str, optional
        The ``source`` field; default ``"jou stats from <legs file names>"``.

    Returns
    -------
    groups : list of GroupStats
        In the order the groups first appear in the legs.
    removals : DataFrame
        Columns :data:`REMOVAL_COLUMNS`: one row per removed leg (``reason`` 'outlier', with
        the leave-one-out d², T², F, p-value and the threshold alpha/n) and per reported group.

    Raises
    ------
    JouError
        Missing columns, or no group with more than 3 legs.
    """
    df, names = _as_legs(legs)
    where = ", ".join(names) or "legs"
    need = list(GROUP_KEYS) + list(_E) + ["distance"]
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise JouError(where, f"legs lack the column(s) {', '.join(missing)}")
    if df.empty:
        raise JouError(where, "no legs")
    if source is None:
        source = "jou stats from " + (" ".join(names) if names else "legs")
    alpha = float(outlier_alpha or 0.0)
    out: list[GroupStats] = []
    records: list[dict] = []
    sizes: list[str] = []
    for key, grp in df.groupby(list(GROUP_KEYS), sort=False):
        traj, vx, vth, imu = key
        head = {"trajectory": traj, "vx": float(vx), "vtheta": float(vth), "imu_ok": bool(imu)}
        n0 = len(grp)
        sizes.append(f"{traj} ({vx:g}, {vth:g}, imu_ok={bool(imu)}): {n0}")
        if n0 < MIN_LEGS_FOR_COVARIANCE:
            records.append({**head, "reason": "too few legs", "n_group": n0})
            continue
        kept = grp
        while alpha > 0 and len(kept) >= len(_E) + 2:
            n = len(kept)
            d2, T2, F, pv = leave_one_out_outlier_test(kept[list(_E)].to_numpy(float))
            if np.all(np.isnan(pv)):
                records.append({**head, "reason": "no outlier test: singular covariance", "n_group": n})
                break
            i = int(np.nanargmin(pv))
            if not pv[i] < alpha / n:
                break
            leg = kept.iloc[i]
            records.append(
                {
                    **head, "reason": "outlier", "n_group": n, "d2": d2[i], "T2": T2[i], "F": F[i],
                    "p_value": pv[i], "threshold": alpha / n,
                    **{c: leg[c] for c in ("bag", "leg", "loop", "direction") if c in kept.columns},
                }  # fmt: skip
            )
            kept = kept.drop(index=kept.index[i])
        if alpha > 0 and n0 < len(_E) + 2:
            records.append({**head, "reason": "no outlier test", "n_group": n0})
        mu, sigma = mean_and_covariance(kept[list(_E)].to_numpy(float), ddof=ddof)  # (4.55), (4.56)
        out.append(
            GroupStats(
                trajectory=str(traj), vx=float(vx), vtheta=float(vth), imu_ok=bool(imu),
                n=len(kept), n_outliers=n0 - len(kept), d0=group_d0(kept["distance"], d0, f"{where}: {traj} (vx {vx:g}, vtheta {vth:g})"),
                e_x=float(mu[0]), e_y=float(mu[1]), e_theta=float(mu[2]),
                c_xx=float(sigma[0, 0]), c_xy=float(sigma[0, 1]), c_xtheta=float(sigma[0, 2]),
                c_yy=float(sigma[1, 1]), c_ytheta=float(sigma[1, 2]), c_thetatheta=float(sigma[2, 2]),
                source=source,
            )  # fmt: skip
        )
    if not out:
        raise JouError(where, f"no group has {MIN_LEGS_FOR_COVARIANCE} or more legs ({'; '.join(sizes)})")
    removals = pd.DataFrame(records, columns=list(REMOVAL_COLUMNS))
    return out, removals


def outlier_mask(legs: pd.DataFrame, removals: pd.DataFrame | None) -> NDArray[np.bool_]:
    """Which rows of ``legs`` :func:`group_statistics` removed as outliers (its ``removals``
    rows with ``reason`` 'outlier', matched by bag and leg). Shape (len(legs),)."""
    if removals is None or removals.empty:
        return np.zeros(len(legs), dtype=bool)
    out = removals[removals["reason"] == "outlier"]
    keys = set(zip(out["bag"], out["leg"].astype(int)))
    return np.array([(b, int(k)) in keys for b, k in zip(legs["bag"], legs["leg"])], dtype=bool)
