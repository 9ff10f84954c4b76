"""Recordings cut into legs (§4.6.1, §6.4.2): one row per leg, its odometry and reference motion
and the errors (4.47)–(4.54). The baglist format is :mod:`jou_lib.baglist`, the ``LEGS.csv`` file
:mod:`jou_lib.formats.legs`, the statistics of groups of legs :mod:`jou_lib.groups`.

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

import os
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from . import robot
from .accumulator import imu_initialised
from .baglist import Baglist, BaglistEntry, parse_baglist
from .errors import JouError
from .formats.common import os_reason
from .formats.legs import _INT_COLUMNS, LEG_COLUMNS
from .geometry import p, pose_from_triplet, relative_error, se2, se2_inv, se3_inv, yaw_from_quaternion

__all__ = [
    "triplet_problem",
    "extract_legs",
    "extract_bag_legs",
    "LegTrack",
    "leg_track",
    "pair_loops",
]

# Triplet sanity limits (m). The thesis's reflectors are 0.1–0.4 m apart and the third one lies
# ≈ 6 cm off the line through the first two (robot.REFLECTORS_R).
_MIN_SEPARATION_M = 1e-3
_MIN_OFF_LINE_M = 1e-3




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
        try:  # cleaned up at exit even if a signal comes between here and the with
            tmpdir = tempfile.TemporaryDirectory(prefix="jou-salvage-")
        except OSError as err:
            raise JouError(str(bag), f"salvage: cannot create a temporary folder in {tempfile.gettempdir()}: {os_reason(err)}") from err
        with tmpdir as tmp:
            try:
                report = salvage_bag(bag, Path(tmp) / bag.name)
            except JouError as err:
                if not err.where.startswith(tmp):
                    raise
                raise JouError(str(bag), f"salvage: cannot write the salvaged bag in {tempfile.gettempdir()}: {err.what}") from err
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


def _file_key(path: Path) -> tuple[int, int] | Path:
    """One file, however it is named (a symbolic or hard link): its device and inode."""
    try:
        st = os.stat(path)
        return (st.st_dev, st.st_ino)
    except OSError:
        return path.resolve()


def _unique_baglists(lists: list[Baglist], notes: list[str]) -> list[Baglist]:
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


def _unique_bags(lists: list[Baglist], notes: list[str]) -> list[tuple[Baglist, BaglistEntry]]:
    """(baglist, entry) per bag, each bag file once: one bag in two baglists, or under two names
    (a hard or symbolic link), is reported and counted once (where it is first listed)."""
    seen: dict = {}
    jobs = []
    for bl in lists:
        for entry in bl.entries:
            key = _file_key(entry.bag)
            if key in seen:
                first_bl, first = seen[key]
                notes.append(
                    f"{bl.path.name}:{entry.line}: {entry.bag.name} is the same bag as {first.bag.name} "
                    f"({first_bl.path.name}:{first.line}): counted once"
                )
                continue
            seen[key] = (bl, entry)
            jobs.append((bl, entry))
    return jobs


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
    A baglist given twice is read once, and a bag listed twice (in two baglists, or under two
    names: a symbolic or hard link) is counted once, where it is first listed; both are noted.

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
    notes: list[str] = []
    lists = _unique_baglists(lists, notes)
    jobs = _unique_bags(lists, notes)
    if progress:
        from tqdm import tqdm

        jobs = tqdm(jobs, desc="bags", unit="bag")
    rows: list[dict] = []
    skipped: list[dict] = []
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


