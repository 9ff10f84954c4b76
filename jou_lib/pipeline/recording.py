"""The second stage: a recording's streams, read and cleaned — a :class:`Recording`.

:func:`read_recording` reads one bag's tables (the setup's topics, :func:`read_tables`; a bag cut short
salvaged on request) and notes what its header stamps do (:func:`stamp_notes`). For a ``pose`` reference
it also cleans the streams the alignment needs (:func:`pose_streams`): the reference as recorded (a
topic or a TUM file), a quaternion that is not a rotation refused naming the sample, non-finite and
absurd samples dropped, repeated stamps counted once, a clock that steps back cutting it into parts on
one clock each; each odometry likewise, with its gaps while the robot moves and its non-finite samples
as *breaks* no leg may cross, and the span both odometries cover. Every drop and cut is a note.

The odometries as pose tracks (:class:`Track`: receive times, header stamps, SE(2) poses; the Vive's
:class:`ViveTrack`) are built from the tables by the stages that use them. The next stage is the
alignment (:mod:`jou_lib.pipeline.alignment`).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..core.geometry import MAX_POSITION_M, compose, p, se2, se2_inv, se3_inv, yaw_from_quaternion
from ..errors import JouError
from ..io.common import os_reason
from ..io.setup import POSITION_MSGTYPES, PoseReference, PositionReference, Setup, TripletReference, as_setup

__all__ = ["Recording", "PoseStreams", "read_recording", "recording_of", "pose_streams", "read_tables", "required_topics", "stamp_notes",
           "Track", "ViveTrack", "median_period_ns", "gaps_while_moving"]


class PoseStreams(NamedTuple):
    """A pose reference's streams, cleaned (:func:`pose_streams`): what the alignment works on.

    ``where``: the reference's place in messages (``BAG: TOPIC`` or the TUM file), ``source``: its
    topic or ``'file'``; ``parts``: the reference's stamps (ns, its own clock) and the tracked body's
    [x, y, yaw] (the world frame of the reference), one part per stretch on one clock; ``odometry``: per
    odometry, ``'filtered'`` and ``'raw'`` (when the setup has one), its stamps (header, sorted),
    [x, y, continuous θ] and breaks; ``breaks``: (t0, t1, why) on the odometry's clock that no leg may
    cross; ``cover``: the odometries' common span; ``notes``: what the cleaning did.
    """

    where: str
    source: str
    parts: list[tuple[NDArray[np.int64], NDArray[np.float64]]]
    odometry: dict[str, tuple[NDArray[np.int64], NDArray[np.float64], list]]
    breaks: tuple[tuple[int, int, str], ...]
    cover: tuple[int, int]
    notes: list[str]


class Recording(NamedTuple):
    """One bag as read for the setup, its streams by role: the later stages read no topic name.

    ``tables``: the bag's tables by topic; ``notes``: what reading it found (a salvage, header
    stamps); ``filtered`` and ``raw`` (None without ``topics.odom_raw``): the odometries as pose tracks;
    ``vive``: the Vive tracker through its mount (``vive.tracker_in_base``; None unless both);
    ``command``: with ``groups.by: command`` the commands' receive times, vx and wz (None otherwise: the
    legs are then grouped by measured velocity); ``triplets``: a triplet reference's table of
    reflectors (None for a pose reference); ``streams``: a pose reference's cleaned streams
    (:class:`PoseStreams`; None for triplets).
    """

    bag: Path
    tables: dict[str, pd.DataFrame]
    notes: list[str]
    filtered: Track
    raw: Track | None
    vive: ViveTrack | None
    command: tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]] | None
    triplets: pd.DataFrame | None
    streams: PoseStreams | None


def read_recording(bag: str | os.PathLike, setup: Setup | str | os.PathLike | None = None, *, salvage: bool = False,
                   tables: dict[str, pd.DataFrame] | None = None) -> Recording:  # fmt: skip
    """A bag's :class:`Recording` for the setup: its tables (read unless given), the notes of reading it,
    the cleaned streams of a pose reference.

    Raises
    ------
    JouError
        A missing topic or field, an unreadable bag, a reference without usable samples, an odometry
        with fewer than two finite samples.
    """
    setup = as_setup(setup)
    bag = Path(bag)
    notes: list[str] = []
    if tables is None:
        tables = read_tables(bag, salvage, notes, setup=setup)
    notes.extend(stamp_notes(bag.name, tables, setup))
    streams = pose_streams(bag, setup, tables) if isinstance(setup.reference, PoseReference) else None
    return recording_of(bag, tables, setup, notes, streams)


def recording_of(bag: Path, tables: dict[str, pd.DataFrame], setup: Setup, notes: list[str] | None = None,
                 streams: PoseStreams | None = None) -> Recording:  # fmt: skip
    """The :class:`Recording` of tables already read (and a pose reference's streams, when cleaned)."""
    t, ref = setup.topics, setup.reference
    vive = None
    if setup.tracker_in_base is not None and t.vive in tables:
        vive = ViveTrack(tables[t.vive], setup.tracker_in_base)
    raw = Track(tables[t.odom_raw], t.odom_raw) if t.odom_raw else None
    command = None
    if setup.groups.by == "command":
        df = tables[t.cmd_vel]
        command = (df["time_ns"].to_numpy(np.int64), df["vx"].to_numpy(float), df["wz"].to_numpy(float))
    triplets = tables[ref.topic] if isinstance(ref, TripletReference) else None
    return Recording(bag, tables, list(notes or []), Track(tables[t.odom_filtered], t.odom_filtered), raw, vive, command,
                     triplets, streams)  # fmt: skip


def pose_streams(bag: Path, setup: Setup, tables: dict[str, pd.DataFrame]) -> PoseStreams:
    """The cleaned streams of a pose reference (:class:`PoseStreams`, module docstring)."""
    ref = setup.reference
    notes: list[str] = []
    read = _position_reference_table if isinstance(ref, PositionReference) else _pose_reference_table
    t_in, body_in, where = read(bag, ref, tables, notes)
    if len(t_in) == 0:
        raise JouError(where, "the reference has no samples")
    parts = _clean_stream(t_in, body_in, where, "reference", notes)
    if not parts:
        raise JouError(where, "the reference has no finite samples")
    # the odometries: the filtered one is the clock's partner; both give the span legs may cover
    t = setup.topics
    o_topics = {"filtered": t.odom_filtered} | ({"raw": t.odom_raw} if t.odom_raw else {})
    breaks: list[tuple[int, int, str]] = []
    streams = {}
    for role, topic in o_topics.items():
        streams[role] = _odometry_stream(tables[topic], topic, bag.name, notes)
        breaks += streams[role][2]
    if len(streams["filtered"][0]) < 2:
        raise JouError(f"{bag.name}: {t.odom_filtered}", "fewer than 2 finite odometry samples")
    cover = (max(int(streams[k][0][0]) for k in o_topics if len(streams[k][0])),
             min(int(streams[k][0][-1]) for k in o_topics if len(streams[k][0])))  # fmt: skip
    return PoseStreams(where, ref.topic or "file", parts, streams, tuple(breaks), cover, notes)


#: Stamps that go back by more than this (s; or 3 sample periods) are a clock step, not a
#: reordering: the record is cut there into parts, each on its own clock.
STEP_BACK_S = 0.05
#: Consecutive samples further apart than this (s; or 5 sample periods) while the robot moves are a
#: gap: no leg is taken across it. The robot moves across a gap when the stream's own pose changes
#: by more than :data:`GAP_MOVE_M` (or the reference's chord spacing) or :data:`GAP_MOVE_RAD`.
GAP_S = 0.5
GAP_MOVE_M = 0.005
GAP_MOVE_RAD = 0.01


def _pose_reference_table(bag: Path, ref: PoseReference, tables: dict[str, pd.DataFrame], notes: list[str]
                          ) -> tuple[NDArray, NDArray, str]:  # fmt: skip
    """Stamps (ns, the reference's clock) and [x, y, yaw] of the tracked body in the order recorded
    (a TUM file's lines sorted by stamp, noted), and the place name; a quaternion that is not a
    rotation is an error naming the sample."""
    from ..core.geometry import QUATERNION_TOLERANCE, unit_quaternions
    from ..io.formats.tum import read_tum

    if ref.file is not None:
        path = ref.file_for(bag)
        t, pose = read_tum(path, notes=notes)  # sorted by stamp, normalised, or refused naming the line
        return t, pose, str(path)
    df = tables[ref.topic]
    where = f"{bag.name}: {ref.topic}"
    q, bad = unit_quaternions(df[["qx", "qy", "qz", "qw"]].to_numpy(float)) if len(df) else (np.zeros((0, 4)), [])
    if len(bad):
        k = int(bad[0])
        raw = df[["qx", "qy", "qz", "qw"]].to_numpy(float)[k]
        raise JouError(where, f"message {k + 1} (stamp {int(df['stamp_ns'].iloc[k])} ns): the quaternion's norm is "
                              f"{np.linalg.norm(raw):.6g}, not 1 within {QUATERNION_TOLERANCE:g}: not a rotation "
                              f"({len(bad)} such message(s))")  # fmt: skip
    yaw = yaw_from_quaternion(q[:, 0], q[:, 1], q[:, 2], q[:, 3])
    return df["stamp_ns"].to_numpy(np.int64), np.column_stack([df["x"].to_numpy(float), df["y"].to_numpy(float), yaw]), where


def _position_reference_table(bag: Path, ref: PositionReference, tables: dict[str, pd.DataFrame], notes: list[str]
                              ) -> tuple[NDArray, NDArray, str]:  # fmt: skip
    """Stamps (ns, the reference's clock) and [x, y, 0] of a position reference's point (module
    docstring of :mod:`jou_lib.io.setup`, ``kind: position``): GNSS fixes filtered by quality and
    covariance and put on the east-north plane at the setup's origin or the first fix, a jumping fix
    dropped; every drop counted in the notes. The third column is a placeholder: no orientation."""
    from ..core.geodesy import Origin, geodetic_to_enu
    from ..io.formats.navsat import navsat_positions
    from ..io.formats.nmea import gga_positions
    from ..io.formats.tum import read_tum

    if ref.file is not None:
        path = ref.file_for(bag)
        t, pose = read_tum(path, notes=notes)
        return t, np.column_stack([pose[:, :2], np.zeros(len(t))]), str(path)
    df = tables[ref.topic]
    where = f"{bag.name}: {ref.topic}"
    msgtype = df.attrs.get("msgtype", "")
    if msgtype == "geometry_msgs/msg/PointStamped":
        t = df["stamp_ns"].to_numpy(np.int64)
        return t, np.column_stack([df["x"].to_numpy(float), df["y"].to_numpy(float), np.zeros(len(t))]), where
    if msgtype == "sensor_msgs/msg/NavSatFix":
        fixes = navsat_positions(df, ref.max_sigma, where)
    elif msgtype == "nmea_msgs/msg/Sentence":
        fixes = gga_positions(df, accept_float=ref.fix == "float", where=where)
    else:
        raise JouError(where, f"type {msgtype or '?'}: kind: position reads {', '.join(POSITION_MSGTYPES)}; {_INSPECT.format(bag=bag.name)}")
    table = fixes.table
    notes.append(f"{where}: {fixes.summary()}" + ("; the jumps dropped" if len(table) and table["jump"].any() else ""))
    table = table[~table["jump"].to_numpy(bool)]
    if not len(table):
        what = ", ".join(f"{k} {r}" for r, k in fixes.dropped.items()) or "no messages"
        accept = " (fix: float accepts RTK float)" if ref.fix == "rtk_fixed" and msgtype == "nmea_msgs/msg/Sentence" else ""
        raise JouError(where, f"no usable fix: {what}{accept}")
    e, n, _, origin = geodetic_to_enu(table["latitude"], table["longitude"], table["altitude"],
                                      None if ref.origin is None else Origin(*ref.origin), where=where)  # fmt: skip
    notes.append(f"{where}: east-north plane at ({origin.lat_deg:.7f}, {origin.lon_deg:.7f}, {origin.h_m:.2f} m)"
                 + (" (the setup's origin)" if ref.origin is not None else " (the first fix)"))  # fmt: skip
    t = table["stamp_ns"].to_numpy(np.int64)
    return t, np.column_stack([e, n, np.zeros(len(t))]), where


def median_period_ns(t: NDArray[np.int64]) -> float:
    d = np.diff(t)
    d = d[d > 0]
    return float(np.median(d)) if len(d) else 0.0


def _clean_stream(t: NDArray[np.int64], pose: NDArray[np.float64], where: str, what: str, notes: list[str]
                  ) -> list[tuple[NDArray[np.int64], NDArray[np.float64]]]:  # fmt: skip
    """A stream in recorded order cut into parts on one clock each, sorted, with repeats and
    non-finite samples dropped; every drop and cut is noted."""
    finite = np.all(np.isfinite(pose), axis=1)
    if not finite.all():
        first = int(np.flatnonzero(~finite)[0])
        notes.append(f"{where}: {int((~finite).sum())} non-finite {what} sample(s) dropped (the first: sample {first + 1}, "
                     f"stamp {int(t[first])} ns); the legs around them are kept")  # fmt: skip
    far = finite & ~_plausible(pose)
    if far.any():
        first = int(np.flatnonzero(far)[0])
        notes.append(f"{where}: {int(far.sum())} {what} sample(s) beyond {MAX_POSITION_M:g} m (MAX_POSITION_M: no "
                     f"measurement) dropped (the first: sample {first + 1}, stamp {int(t[first])} ns, position "
                     f"{float(np.max(np.abs(pose[first, :2]))):.3g} m); the legs around them are kept")  # fmt: skip
    finite &= ~far
    t, pose = t[finite], pose[finite]
    if len(t) == 0:
        return []
    period = median_period_ns(np.sort(t))
    tol = max(STEP_BACK_S * 1e9, 3 * period)
    d = np.diff(t)
    cuts = np.flatnonzero(d < -tol) + 1
    for c in cuts:  # the clock's jump: where the sample would have been, less where it is stamped
        notes.append(f"{where}: the {what} stamps step back {(t[c - 1] + period - t[c]) * 1e-9:.3f} s at sample {c + 1} "
                     f"(a clock step): the record is cut there")  # fmt: skip
    parts, repeats = [], 0
    for a, b in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [len(t)]])):
        tt, pp = t[a:b], pose[a:b]
        order = np.argsort(tt, kind="stable")  # small reorderings: sorted, as header stamps jitter
        tt, pp = tt[order], pp[order]
        keep = np.concatenate([[True], np.diff(tt) > 0])
        repeats += int((~keep).sum())
        parts.append((tt[keep], pp[keep]))
    if repeats:
        notes.append(f"{where}: {repeats} repeated {what} stamp(s) counted once (the first sample kept)")
    return parts


def _plausible(pose: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Samples whose position lies within :data:`MAX_POSITION_M` (NaN compares False)."""
    with np.errstate(invalid="ignore"):
        return np.all(np.abs(pose[:, :2]) <= MAX_POSITION_M, axis=1)


def gaps_while_moving(t: NDArray[np.int64], pose: NDArray[np.float64], move_m: float, what: str) -> list[tuple[int, int, str]]:
    """The gaps of one sorted stream while the robot moves: (t0, t1, why)."""
    if len(t) < 2:
        return []
    limit = max(GAP_S * 1e9, 5 * median_period_ns(t))
    out = []
    for k in np.flatnonzero(np.diff(t) > limit):
        dxy = float(np.hypot(*(pose[k + 1, :2] - pose[k, :2])))
        dth = abs(float(np.angle(np.exp(1j * (pose[k + 1, 2] - pose[k, 2])))))
        if dxy > move_m or dth > GAP_MOVE_RAD:
            out.append((int(t[k]), int(t[k + 1]), f"a gap of {(t[k + 1] - t[k]) * 1e-9:.2f} s in {what} while the robot "
                                                  f"moves ({dxy * 1e3:.0f} mm, {dth:.2f} rad across it)"))  # fmt: skip
    return out


def _odometry_stream(df: pd.DataFrame, topic: str, bag: str, notes: list[str]) -> tuple[NDArray[np.int64], NDArray[np.float64], list]:
    """An odometry by header stamp for a pose reference: its longest part on one clock (a clock step
    drops the rest, noted), non-finite samples dropped (noted; the legs touching them are broken
    there) and its gaps while moving."""
    t = df["stamp_ns"].to_numpy(np.int64)
    pose = p(_planar(df)) if len(df) else np.zeros((0, 3))
    where = f"{bag}: {topic}"
    finite = np.all(np.isfinite(pose), axis=1)
    far = finite & ~_plausible(pose)
    breaks = [(int(x), int(x), f"a non-finite odometry sample ({topic}) at {int(x)} ns") for x in t[~finite]]
    breaks += [(int(x), int(x), f"an odometry sample ({topic}) beyond {MAX_POSITION_M:g} m at {int(x)} ns") for x in t[far]]
    parts = _clean_stream(t, pose, where, "odometry", notes)
    if not parts:
        return np.zeros(0, np.int64), np.zeros((0, 3)), breaks
    k = int(np.argmax([pt[0][-1] - pt[0][0] for pt in parts]))
    if len(parts) > 1:
        lost = sum(len(pt[0]) for i, pt in enumerate(parts) if i != k)
        notes.append(f"{where}: only the longest part on one clock is used ({lost} samples of the others dropped)")
    tt, pp = parts[k]
    if len(pp):
        pp = pp.copy()
        pp[:, 2] = np.unwrap(pp[:, 2])
    return tt, pp, breaks + gaps_while_moving(tt, pp, GAP_MOVE_M, topic)



def _planar(df: pd.DataFrame) -> NDArray[np.float64]:
    """SE(2) stack of a pose table (x, y and the yaw of qx qy qz qw)."""
    yaw = yaw_from_quaternion(df["qx"].to_numpy(), df["qy"].to_numpy(), df["qz"].to_numpy(), df["qw"].to_numpy())
    return se2(df["x"].to_numpy(float), df["y"].to_numpy(float), yaw)


class Track:
    """An odometry-like pose track: receive times, header stamps and SE(2) poses."""

    def __init__(self, df: pd.DataFrame, topic: str = "") -> None:
        self.topic = topic
        self.time_ns = df["time_ns"].to_numpy(np.int64)
        self.stamp_ns = df["stamp_ns"].to_numpy(np.int64)
        self.T = _planar(df) if len(df) else np.zeros((0, 3, 3))
        self.xy = self.T[:, :2, 2]
        self._by_stamp = None
        self._stamp_axis: tuple[NDArray[np.float64], ...] | None = None  # interp()'s: (ns after the first stamp, x, y, θ)

    def at(self, t_ns: int) -> int:
        """Index of the last message received at or before ``t_ns`` (−1 if none)."""
        return int(np.searchsorted(self.time_ns, t_ns, side="right")) - 1

    def relative(self, i0: int, i1: int) -> NDArray[np.float64]:
        """``T_start⁻¹ T_end``: the final pose with the odometry reset at the leg start."""
        return compose(se2_inv(self.T[i0]), self.T[i1])

    def reset_xy(self, i0: int, i1: int) -> NDArray[np.float64]:
        """Positions of samples i0 … i1 in the frame of sample i0."""
        return compose(se2_inv(self.T[i0]), self.T[i0 : i1 + 1])[:, :2, 2]

    def inner_slices(self, t_ns: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
        """Per row (t0, t1) of ``t_ns``, the slice [i, j) of the samples with t0 < stamp < t1, when the
        header stamps are sorted (None when they are not: a mask must then select them)."""
        s = self.stamp_ns
        if len(s) and not np.all(s[1:] >= s[:-1]):
            return None
        i = np.searchsorted(s, t_ns[:, 0], side="right")
        return i, np.maximum(np.searchsorted(s, t_ns[:, 1], side="left"), i)

    def by_stamp(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Header stamps (sorted, stable; repeats dropped) and [x, y, continuous θ] at them."""
        if self._by_stamp is None:
            order = np.argsort(self.stamp_ns, kind="stable")
            t = self.stamp_ns[order]
            keep = np.concatenate([[True], np.diff(t) > 0]) if len(t) else np.zeros(0, bool)
            pose = p(self.T[order][keep]) if keep.any() else np.zeros((0, 3))
            if len(pose):
                pose[:, 2] = np.unwrap(pose[:, 2])
            self._by_stamp = (t[keep], pose)
        return self._by_stamp

    def interp(self, t_ns: NDArray[np.int64] | int) -> NDArray[np.float64]:
        """SE(2) poses at header-stamp times ``t_ns`` (linear in x, y and the continuous θ); NaN
        outside the stamps' span."""
        t, pose = self.by_stamp()
        q = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
        out = np.full((len(q), 3), np.nan)
        if len(t) >= 2:
            inside = (q >= t[0]) & (q <= t[-1])
            x = (q[inside] - t[0]).astype(float)  # relative ns keep the interpolation exact enough
            if self._stamp_axis is None:  # made once, contiguous (np.interp copies a column view each call): a bag's legs interpolate here a few times each
                self._stamp_axis = ((t - t[0]).astype(float), *(np.ascontiguousarray(pose[:, c]) for c in range(3)))
            tt, *cols = self._stamp_axis
            for c in range(3):
                out[inside, c] = np.interp(x, tt, cols[c])
        return se2(out[:, 0], out[:, 1], out[:, 2])


class ViveTrack:
    """The Vive poses T_V_T (SE(3)) of a bag, projected to the robot's planar motion.

    The Vive frame V need not have z up (SteamVR's is y-up), so its poses are not projected
    directly: the relative motion of the tracker, ``T_V_T(t0)⁻¹ T_V_T(t1)``, is expressed in
    the robot frame through the tracker's mount (``T_R_T · … · T_R_T⁻¹``, the setup's
    ``vive.tracker_in_base``), whose z axis is vertical, and projected to SE(2) there: x, y of
    the translation and the yaw ``arctan2(R21, R11)`` of the rotation.
    """

    def __init__(self, df: pd.DataFrame, T_R_tracker: NDArray[np.float64]) -> None:
        from scipy.spatial.transform import Rotation

        self.time_ns = df["time_ns"].to_numpy(np.int64)
        self.T_R_tracker = np.asarray(T_R_tracker, dtype=float)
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
        M = compose(self.T_R_tracker, se3_inv(self.T[i0]), self.T[i1], se3_inv(self.T_R_tracker))
        return np.array([M[0, 3], M[1, 3], np.arctan2(M[1, 0], M[0, 0])])


# --- reading a bag ---------------------------------------------------------------------------------


_POSE_COLUMNS = ("x", "y", "qx", "qy", "qz", "qw")
#: The next step of an error that puts the setup's topics in doubt.
_INSPECT = "jou inspect {bag} shows each topic's type and the roles it could play"


def required_topics(setup: Setup) -> list[str]:
    """The topics extraction needs, in the order a missing one is reported."""
    t, ref = setup.topics, setup.reference
    need = [t.odom_raw, t.odom_filtered] if t.odom_raw else [t.odom_filtered]
    if setup.groups.by == "command":
        need.append(t.cmd_vel)
    if ref.topic is not None:
        need.append(ref.topic)
    return list(dict.fromkeys(need))


def recorded_name(topic: str, present: Iterable[str]) -> str:
    """The bag's name of the setup's ``topic``: itself if recorded so, else the same name with or
    without the leading slash when the bag has that (ROS 1 allows ``odometry/filtered``), else
    ``topic`` unchanged (absent)."""
    names = set(present)
    if topic in names:
        return topic
    other = topic[1:] if topic.startswith("/") else f"/{topic}"
    return other if other in names else topic


def read_named(bag: Path, topics: list[str]) -> dict[str, pd.DataFrame]:
    """The tables of ``topics`` keyed by these names, each read under the bag's own name of it
    (:func:`recorded_name`); a topic the bag lacks is the one-line error naming it and the topics present."""
    from ..io.bags import list_topics, read_topics  # only the bag package imports rosbags

    present = list_topics(bag)
    names = {t: recorded_name(t, present) for t in dict.fromkeys(topics)}
    for topic, name in names.items():
        if name not in present:
            have = ", ".join(sorted(present)) or "none"
            raise JouError(f"{bag.name}: {topic}", f"topic missing from the bag (topics present: {have}); {_INSPECT.format(bag=bag.name)}")
    tables = read_topics(bag, list(dict.fromkeys(names.values())))
    return {t: tables[name] for t, name in names.items()}


def read_tables(bag: Path, salvage: bool = False, notes: list[str] | None = None, *, setup: Setup | None = None) -> dict[str, pd.DataFrame]:
    """The tables of one bag: the setup's required topics (JouError naming the missing one) and
    the Vive where recorded.

    ``salvage``: a bag that cannot be opened (cut short, its index lost) is read up to its last
    complete chunk (:func:`jou_lib.io.bags.salvage_bag`), and what was lost is added to ``notes``.
    """
    from ..io.bags import list_topics, read_topics, salvage_bag  # only the bag package imports rosbags

    setup = as_setup(setup)
    bag = Path(bag)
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
            return read_tables(Path(tmp) / bag.name, setup=setup)
    required = required_topics(setup)
    for topic in required:
        if recorded_name(topic, present) not in present:
            have = ", ".join(sorted(present)) or "none"
            raise JouError(f"{bag.name}: {topic}", f"topic missing from the bag (topics present: {have}); {_INSPECT.format(bag=bag.name)}")
    vive = setup.topics.vive if setup.tracker_in_base is not None else None
    wanted = list(required) + ([vive] if vive and recorded_name(vive, present) in present and vive not in required else [])
    recorded = read_topics(bag, [recorded_name(t, present) for t in wanted])
    tables = {t: recorded[recorded_name(t, present)] for t in wanted}  # keyed by the setup's names
    t, ref = setup.topics, setup.reference
    checks = [(t.odom_raw, _POSE_COLUMNS), (t.odom_filtered, _POSE_COLUMNS)]
    if setup.groups.by == "command":
        checks.append((t.cmd_vel, ("vx", "wz")))
    checks.append((vive, _POSE_COLUMNS))
    if isinstance(ref, PoseReference) and not isinstance(ref, PositionReference) and ref.topic is not None:
        checks.append((ref.topic, _POSE_COLUMNS))
    for topic, cols in checks:
        if topic is None or topic not in tables:
            continue
        missing = [c for c in cols if c not in tables[topic].columns]
        if missing:
            msgtype = tables[topic].attrs.get("msgtype", "?")
            raise JouError(f"{bag.name}: {topic}", f"type {msgtype} lacks the field(s) {', '.join(missing)}; {_INSPECT.format(bag=bag.name)}")
    if isinstance(ref, TripletReference) and "x1" not in tables[ref.topic].columns and len(tables[ref.topic]):
        msgtype = tables[ref.topic].attrs.get("msgtype", "?")
        raise JouError(f"{bag.name}: {ref.topic}", f"type {msgtype} is not a PoseArray of reflectors; {_INSPECT.format(bag=bag.name)}")
    return tables


# --- one leg ---------------------------------------------------------------------------------------


def stamp_notes(bag: str, tables: dict[str, pd.DataFrame], setup: Setup) -> list[str]:
    """Report header stamps that go backwards or repeat in the odometry topics.

    The stated rule: with triplets, poses are matched to the Leica measurements by *receive* time
    (bag order, always sorted); the header stamps are used only to interpolate the filtered
    odometry to the raw odometry's stamps for the IMU-state test, after a stable sort (repeats
    keep bag order). With a pose reference the odometries are interpolated by header stamp, after
    the same sort (repeats: the first).
    """
    out = []
    rule = ("matched by receive time, stamps sorted for interpolation" if isinstance(setup.reference, TripletReference)
            else "stamps sorted for interpolation, repeats dropped")  # fmt: skip
    for topic in (setup.topics.odom_raw, setup.topics.odom_filtered):
        if topic is None:
            continue
        d = np.diff(tables[topic]["stamp_ns"].to_numpy(np.int64))
        back, same = int(np.sum(d < 0)), int(np.sum(d == 0))
        if back or same:
            out.append(f"{bag}: {topic}: header stamps go backwards {back} times and repeat {same} times; {rule}")
    return out


# --- many bags -----------------------------------------------------------------------------------
