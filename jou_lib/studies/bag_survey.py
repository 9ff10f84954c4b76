"""What a bag holds, measured: each topic's timing and motion, and the roles its topics could play
in a setup (SPEC §5). Pure functions of arrays; :mod:`jou_lib.workflows.inspect` reads the bags and
:mod:`jou_lib.studies.setup_draft` turns the roles into a draft setup.

Timing (:func:`timing`) is measured on the bag's receive times (``time_ns``) and the messages' header
stamps (``stamp_ns``): the rate is one over the median receive interval, a *gap* an interval longer
than :data:`GAP_FACTOR` median intervals, the *offset* the median of receive time − header stamp and
its *jitter* the robust spread (1.4826 × the median absolute deviation) of that difference. A bag
written by a simulator or an importer often has receive time = stamp (offset and jitter 0).

Motion (:func:`planar_motion`) is measured on the header stamps (the clock the message was made on):
the path length, the net displacement and the 90th percentile of the speed over
:data:`SPEED_WINDOW_S` windows, and for a pose with a heading the signed forward speed (the
displacement projected on the heading) and the yaw rate over the same windows.

Roles (:func:`candidate_roles`): by message type first, then by content and name:

* ``odometry``: a ``nav_msgs/Odometry`` whose position moves more than :data:`MOVES_M`; among several,
  a name with ``filtered``/``ekf``/``fused`` is the odometry under test (``odom_filtered``), the
  other the raw one, and a name with a reference word (``vicon``, ``mocap``, ``ground_truth``, ``rtk``
  …) is a pose reference, not an odometry;
* ``imu``: a ``sensor_msgs/Imu``; ``cmd_vel``: a ``geometry_msgs/Twist`` or ``TwistStamped``;
* ``pose`` reference: a ``PoseStamped``, ``TransformStamped`` (or reference-named ``Odometry``) that
  moves *with* the odometry: its path length within a factor :data:`WITH_FACTOR` of the odometry's
  (a tracker that stood still, or drove another robot, does not);
* ``triplets`` reference: a ``geometry_msgs/PoseArray`` of three points per message (the facing
  triplet of a laser tracker, thesis §4.6.1) whose chords between consecutive measurements add up
  to no more than the odometry's path; a six-point PoseArray is the guidance tool's estimate;
* ``position`` reference: a ``sensor_msgs/NavSatFix`` (SPEC §5 names the kind; this jou version
  does not read it: it is reported, never chosen);
* ``vive``: a ``PoseStamped`` named ``vive`` beside a triplet reference (experiment 2's tracker).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "GAP_FACTOR",
    "SPEED_WINDOW_S",
    "MOVES_M",
    "WITH_FACTOR",
    "Timing",
    "Motion",
    "Triplets",
    "TopicSurvey",
    "Candidate",
    "timing",
    "planar_motion",
    "triplet_survey",
    "candidate_roles",
    "nice_length",
    "paths_between",
    "reference_leg_length",
    "survey_topic",
    "yaw_of",
]

#: A receive interval longer than this many median intervals is a gap.
GAP_FACTOR = 5.0
#: Speeds and yaw rates are measured over windows of this length (s).
SPEED_WINDOW_S = 1.0
#: A topic whose path is shorter than this (m) does not move.
MOVES_M = 0.05
#: A reference moves with the odometry when its path is within this factor of the odometry's.
WITH_FACTOR = 2.0

ODOMETRY = "nav_msgs/msg/Odometry"
POSES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped")
COMMANDS = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
FILTERED_WORDS = ("filtered", "ekf", "ukf", "fused", "fusion", "combined")
REFERENCE_WORDS = ("vicon", "mocap", "optitrack", "motive", "ground_truth", "groundtruth", "truth", "gt", "rtk", "gps",
                   "reference", "leica", "tracker", "qualisys")  # fmt: skip


@dataclass(frozen=True)
class Timing:
    """One topic's timing (module docstring); seconds and hertz, NaN where a topic has < 2 messages."""

    count: int
    duration_s: float
    rate_hz: float
    gaps: int
    max_gap_s: float
    stamp_offset_s: float
    jitter_s: float
    stamps_back: int


@dataclass(frozen=True)
class Motion:
    """A planar track's motion (module docstring): m, m/s, rad/s."""

    path_m: float
    net_m: float
    speed_p90_mps: float
    reverse_fraction: float = math.nan  # of the moving windows, those driven backward (poses with a heading)
    yaw_rate_p95_radps: float = math.nan  # 95th percentile of |yaw rate| over the windows
    forward_p95_mps: float = math.nan  # 95th percentile of the signed forward speed
    backward_p95_mps: float = math.nan  # 95th percentile of minus the signed forward speed

    @property
    def moves(self) -> bool:
        """The track's path is longer than :data:`MOVES_M`."""
        return bool(self.path_m > MOVES_M)


@dataclass(frozen=True)
class Triplets:
    """A three-point PoseArray: its measurements' shape and the chords between them (m)."""

    n: int
    sides_m: tuple[float, float, float]  # median pairwise distances |p0 p1|, |p0 p2|, |p1 p2|
    chord_median_m: float  # median distance between consecutive third points (the position reflector)
    chord_sum_m: float


@dataclass(frozen=True)
class TopicSurvey:
    """One topic of a bag: its type, timing and (where the type has one) its motion."""

    topic: str
    msgtype: str
    timing: Timing | None = None
    motion: Motion | None = None
    n_points: int = 0  # PoseArray: the largest number of poses of a message
    triplets: Triplets | None = None
    frame_id: str = ""
    child_frame_id: str = ""
    supported: bool = True
    #: triplets: odometry topic → (its paths, its chords, the reference's chords) between consecutive measurements, m
    legs_m: Mapping[str, tuple[NDArray, NDArray, NDArray]] = field(default_factory=dict)


@dataclass(frozen=True)
class Candidate:
    """A topic that could play a role, and why (and what else it could be)."""

    role: str
    topic: str
    why: str
    alternatives: tuple[str, ...] = field(default=())


def timing(stamp_ns: NDArray[np.int64], time_ns: NDArray[np.int64]) -> Timing:
    """A topic's timing from its header stamps and receive times (module docstring)."""
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    time_ns = np.asarray(time_ns, dtype=np.int64)
    n = int(len(time_ns))
    if n < 2:
        off = float((time_ns - stamp_ns)[0]) * 1e-9 if n else math.nan
        return Timing(n, math.nan, math.nan, 0, math.nan, off, math.nan, 0)
    dt = np.diff(time_ns).astype(np.float64) * 1e-9
    period = float(np.median(dt))
    gaps = int(np.sum(dt > GAP_FACTOR * period)) if period > 0 else 0
    off = (time_ns - stamp_ns).astype(np.float64) * 1e-9
    med = float(np.median(off))
    jitter = 1.4826 * float(np.median(np.abs(off - med)))
    return Timing(
        count=n,
        duration_s=float(time_ns[-1] - time_ns[0]) * 1e-9,
        rate_hz=1.0 / period if period > 0 else math.inf,
        gaps=gaps,
        max_gap_s=float(dt.max()),
        stamp_offset_s=med,
        jitter_s=jitter,
        stamps_back=int(np.sum(np.diff(stamp_ns) < 0)),
    )


def _windows(t_s: NDArray[np.float64], *series: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    """``series`` interpolated at a grid of :data:`SPEED_WINDOW_S` over ``t_s`` (sorted, unique)."""
    grid = np.arange(t_s[0], t_s[-1] + 1e-9, SPEED_WINDOW_S)
    return [np.interp(grid, t_s, s) for s in series]


def planar_motion(stamp_ns: NDArray[np.int64], x_m, y_m, yaw_rad=None) -> Motion:
    """The motion of a planar track (module docstring); ``yaw_rad`` None for a track without heading."""
    t = np.asarray(stamp_ns, dtype=np.int64)
    x, y = np.asarray(x_m, float), np.asarray(y_m, float)
    ok = np.isfinite(x) & np.isfinite(y)
    if yaw_rad is not None:
        yaw = np.unwrap(np.asarray(yaw_rad, float)[ok])
    t, x, y = t[ok], x[ok], y[ok]
    order = np.argsort(t, kind="stable")
    t, x, y = t[order], x[order], y[order]
    if len(t) < 2:
        return Motion(0.0, 0.0, 0.0)
    path = float(np.sum(np.hypot(np.diff(x), np.diff(y))))
    net = float(math.hypot(x[-1] - x[0], y[-1] - y[0]))
    ts = (t - t[0]).astype(np.float64) * 1e-9
    keep = np.concatenate([[True], np.diff(ts) > 0])
    ts, x, y = ts[keep], x[keep], y[keep]
    if len(ts) < 2 or ts[-1] < 2 * SPEED_WINDOW_S:
        return Motion(path, net, path / ts[-1] if len(ts) > 1 and ts[-1] > 0 else 0.0)
    if yaw_rad is None:
        gx, gy = _windows(ts, x, y)
        speed = np.hypot(np.diff(gx), np.diff(gy)) / SPEED_WINDOW_S
        return Motion(path, net, float(np.percentile(speed, 90)))
    gx, gy, gyaw = _windows(ts, x, y, yaw[order][keep])
    dx, dy = np.diff(gx), np.diff(gy)
    speed = np.hypot(dx, dy) / SPEED_WINDOW_S
    forward = (dx * np.cos(gyaw[:-1]) + dy * np.sin(gyaw[:-1])) / SPEED_WINDOW_S
    moving = speed > 0.02
    rev = float(np.mean(forward[moving] < 0)) if moving.any() else 0.0
    yaw_rate = np.abs(np.diff(gyaw)) / SPEED_WINDOW_S
    return Motion(path, net, float(np.percentile(speed, 90)), reverse_fraction=rev,
                  yaw_rate_p95_radps=float(np.percentile(yaw_rate, 95)),
                  forward_p95_mps=float(np.percentile(np.maximum(forward, 0.0), 95)),
                  backward_p95_mps=float(np.percentile(np.maximum(-forward, 0.0), 95)))  # fmt: skip


def triplet_survey(points_m: NDArray[np.float64]) -> Triplets:
    """A three-point PoseArray's shape and chords; ``points_m`` is (n, 3, 3): message, point, xyz."""
    p = np.asarray(points_m, float)
    p = p[np.all(np.isfinite(p), axis=(1, 2))]
    if len(p) == 0:
        return Triplets(0, (math.nan,) * 3, math.nan, 0.0)
    sides = tuple(float(np.median(np.linalg.norm(p[:, i] - p[:, j], axis=1))) for i, j in ((0, 1), (0, 2), (1, 2)))
    chords = np.linalg.norm(np.diff(p[:, 2, :2], axis=0), axis=1)
    med = float(np.median(chords)) if len(chords) else math.nan
    return Triplets(len(p), sides, med, float(chords.sum()))  # type: ignore[arg-type]


def _has(topic: str, words: Sequence[str]) -> bool:
    """``topic`` holds one of ``words``: as a name part (``/a/b_c``: a, b, c), or inside it for a word
    of more than three letters (``groundtruth`` in ``/groundtruth_pose``)."""
    low = topic.lower()
    parts = re.split(r"[/_\-\s.]+", low)
    return any(w in parts or (len(w) > 3 and w in low) for w in words)


def _odometries(topics: Sequence[TopicSurvey]) -> tuple[list[TopicSurvey], list[TopicSurvey]]:
    """The moving Odometry topics: (odometry candidates, reference-named ones)."""
    odo = [s for s in topics if s.msgtype == ODOMETRY and s.motion is not None and s.motion.moves]
    ref = [s for s in odo if _has(s.topic, REFERENCE_WORDS)]
    return [s for s in odo if s not in ref], ref


def _with(ref_path: float, odo_path: float) -> bool:
    return odo_path > 0 and 1 / WITH_FACTOR <= ref_path / odo_path <= WITH_FACTOR


def candidate_roles(topics: Sequence[TopicSurvey]) -> dict[str, list[Candidate]]:
    """The candidate topics per role, best first (module docstring): keys ``odom_filtered``,
    ``odom_raw``, ``imu``, ``cmd_vel``, ``vive``, ``guidance``, ``pose``, ``triplets``, ``position``."""
    out: dict[str, list[Candidate]] = {k: [] for k in ("odom_filtered", "odom_raw", "imu", "cmd_vel", "vive", "guidance",
                                                       "pose", "triplets", "position")}  # fmt: skip
    odo, odo_refs = _odometries(topics)
    odo.sort(key=lambda s: (not _has(s.topic, FILTERED_WORDS), s.topic))
    names = [s.topic for s in odo]
    for k, s in enumerate(odo):
        m = s.motion
        moved = f"nav_msgs/Odometry that moves ({m.path_m:.1f} m of path)"
        if k == 0:
            why = moved + (", named as a filtered (fused) odometry" if _has(s.topic, FILTERED_WORDS) else
                           "" if len(odo) == 1 else ", the first by name")  # fmt: skip
            out["odom_filtered"].append(Candidate("odom_filtered", s.topic, why, tuple(n for n in names if n != s.topic)))
        else:
            out["odom_raw"].append(Candidate("odom_raw", s.topic, moved + ", not named as a filtered one",
                                             tuple(n for n in names if n != s.topic)))  # fmt: skip
    for s in topics:
        if s.msgtype == "sensor_msgs/msg/Imu":
            out["imu"].append(Candidate("imu", s.topic, "sensor_msgs/Imu"))
        elif s.msgtype in COMMANDS:
            out["cmd_vel"].append(Candidate("cmd_vel", s.topic, s.msgtype.replace("/msg/", "/")))
        elif s.msgtype in ("sensor_msgs/msg/NavSatFix", "nmea_msgs/msg/Sentence"):
            out["position"].append(Candidate("position", s.topic, s.msgtype.replace("/msg/", "/") + " (kind: position)"))
    odo_path = odo[0].motion.path_m if odo else math.nan
    _references(topics, odo_refs, odo_path, out)
    return out


def _references(topics: Sequence[TopicSurvey], odo_refs: list[TopicSurvey], odo_path: float, out: dict) -> None:
    """The pose and triplet reference candidates, the Vive and the guidance topics (into ``out``)."""
    for s in topics:
        if s.msgtype == "geometry_msgs/msg/PoseArray" and s.triplets is not None and s.n_points == 3:
            tr = s.triplets
            ok = math.isfinite(odo_path) and tr.chord_sum_m <= WITH_FACTOR * odo_path and tr.chord_sum_m > MOVES_M
            why = (f"geometry_msgs/PoseArray of three points, {tr.n} measurements {tr.chord_median_m:.2f} m apart "
                   f"(median), sides {', '.join(f'{d:.3f}' for d in tr.sides_m)} m")  # fmt: skip
            if ok:
                out["triplets"].append(Candidate("triplets", s.topic, why))
        elif s.msgtype == "geometry_msgs/msg/PoseArray" and s.n_points == 6:
            out["guidance"].append(Candidate("guidance", s.topic, "geometry_msgs/PoseArray of six points (the guidance tool's estimates)"))
    for s in [*[t for t in topics if t.msgtype in POSES], *odo_refs]:
        m = s.motion
        if m is None or not m.moves or not math.isfinite(odo_path):
            continue
        if not _with(m.path_m, odo_path):
            continue
        kind = s.msgtype.replace("/msg/", "/")
        why = f"{kind} that moves with the odometry ({m.path_m:.1f} m of path against its {odo_path:.1f} m)"
        if out["triplets"] and _has(s.topic, ("vive",)):
            out["vive"].append(Candidate("vive", s.topic, why + ", named vive"))
            continue
        out["pose"].append(Candidate("pose", s.topic, why))
    out["pose"].sort(key=lambda c: (not _has(c.topic, REFERENCE_WORDS), c.topic))


def nice_length(x: float) -> float:
    """The value of the 1-2-5 series (…, 0.5, 1, 2, 5, 10, …) nearest ``x`` > 0 on a log scale."""
    if not (x > 0 and math.isfinite(x)):
        raise ValueError(f"a positive length, got {x!r}")
    e = math.floor(math.log10(x))
    cands = [m * 10.0**k for k in (e - 1, e, e + 1) for m in (1, 2, 5)]
    best = min(cands, key=lambda c: abs(math.log(c / x)))
    return float(f"{best:.6g}")


def yaw_of(qx, qy, qz, qw) -> NDArray[np.float64]:
    """The yaw (rad, about z) of unit quaternions."""
    qx, qy, qz, qw = (np.asarray(q, float) for q in (qx, qy, qz, qw))
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def survey_topic(topic: str, msgtype: str, table: Mapping[str, NDArray] | None, attrs: Mapping | None = None) -> TopicSurvey:
    """One topic's survey from its table (columns as in ``docs/CONTRACTS.md``; None: a type jou does
    not read, surveyed by name only)."""
    if table is None:
        return TopicSurvey(topic, msgtype, supported=False)
    attrs = attrs or {}
    t = timing(table["stamp_ns"], table["time_ns"])
    motion, triplets, k = None, None, int(attrs.get("n_poses", 0) or 0)
    if msgtype == ODOMETRY or msgtype in POSES:
        motion = planar_motion(table["stamp_ns"], table["x"], table["y"], yaw_of(table["qx"], table["qy"], table["qz"], table["qw"]))
    elif msgtype == "geometry_msgs/msg/PoseArray" and k == 3:
        pts = np.stack([np.stack([table[f"{c}{i}"] for c in "xyz"], axis=1) for i in (1, 2, 3)], axis=1)
        triplets = triplet_survey(pts)
    return TopicSurvey(topic, msgtype, t, motion, k, triplets, str(attrs.get("frame_id", "")), str(attrs.get("child_frame_id", "")))


def paths_between(time_ns: NDArray[np.int64], x_m, y_m, events_ns: NDArray[np.int64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The path length and the chord (m) of a track between consecutive events (times in one clock,
    ns): one value per pair of events, NaN where an event lies outside the track's time span."""
    t = np.asarray(time_ns, dtype=np.int64)
    x, y = np.asarray(x_m, float), np.asarray(y_m, float)
    ok = np.isfinite(x) & np.isfinite(y)
    t, x, y = t[ok], x[ok], y[ok]
    ev = np.asarray(events_ns, dtype=np.int64)
    if len(t) < 2 or len(ev) < 2:
        return np.full(max(len(ev) - 1, 0), np.nan), np.full(max(len(ev) - 1, 0), np.nan)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    rel, tr = (ev - t[0]).astype(np.float64), (t - t[0]).astype(np.float64)
    inside = (ev >= t[0]) & (ev <= t[-1])
    at, ax, ay = (np.where(inside, np.interp(rel, tr, v), np.nan) for v in (cum, x, y))
    return np.diff(at), np.hypot(np.diff(ax), np.diff(ay))


#: A leg is straight when its odometry chord is at least this fraction of its odometry path.
STRAIGHT = 0.995


def reference_leg_length(odo_path_m, odo_chord_m, ref_chord_m, min_chord_m: float = 0.05) -> tuple[float, str]:
    """The typical path between two stops, and how it was found: the median of the reference's
    chords over the straight legs (odometry chord ≥ :data:`STRAIGHT` × its path: there the chord is
    the path, measured by the reference), else, with fewer than three straight legs, the median
    odometry path (which carries the odometry's scale error). Legs shorter than ``min_chord_m`` (two
    measurements at one stop) are left out. NaN when no leg is left."""
    p, co, cr = (np.asarray(v, float) for v in (odo_path_m, odo_chord_m, ref_chord_m))
    ok = np.isfinite(p) & np.isfinite(co) & np.isfinite(cr) & (p > min_chord_m) & (cr > min_chord_m)
    straight = ok & (co >= STRAIGHT * p)
    if straight.sum() >= 3:
        return float(np.median(cr[straight])), f"the reference's median chord over the {int(straight.sum())} straight legs"
    if ok.any():
        return float(np.median(p[ok])), "the odometry's median path (fewer than three straight legs)"
    return math.nan, "no leg"
