"""Setup files: one recording setup — which topics play which role, what the reference is, how a
recording is cut into legs and how legs are grouped (SPEC §5).

The thesis's Jackal is one setup, ``data/setups/jackal_thesis.yaml``, and the default: every
function that reads or simulates bags takes a :class:`Setup` (or the path of a setup file) and uses
the default when given none. A setup is data passed in; nothing in jou_lib reads topic names or a
reflector layout from a module constant.

Keys (SPEC §5; the jou additions are marked):

``name``
    a label.
``topics``
    role → topic. Roles: ``odom_filtered`` (the odometry under test, required), ``odom_raw`` (the
    raw encoder odometry; without it the IMU-state rule of §7 cannot be applied and every leg
    counts as IMU-initialised), ``imu``, ``cmd_vel`` (needed for ``groups.by: command``), and the
    jou additions ``vive`` (an HTC Vive tracker's pose, geometry_msgs/PoseStamped, experiment 2)
    and ``guidance`` (the guidance tool's estimated reflectors, geometry_msgs/PoseArray).
``reference``
    ``kind: triplets`` — reflector positions measured at stops (§4.6.1): ``topic`` (a
    geometry_msgs/PoseArray of the facing triplet's three reflectors), ``reflectors`` (side →
    three ``[x, y, z]`` in base_link, m: front, rear, position reflector; the vector from the
    second to the first gives the heading, the third the position, eqs. 4.47–4.50) and the jou
    addition ``layout_tolerance`` (m, default 0.005: a measured triplet whose pairwise distances
    differ from the layout's by more than this is not the facing triplet, and its legs are
    skipped). ``kind: pose`` — a trajectory: ``topic`` (geometry_msgs/PoseStamped,
    nav_msgs/Odometry or geometry_msgs/TransformStamped) or ``file`` (a TUM file; a relative path
    is taken from the bag's folder, ``{stem}`` is replaced by the bag's file stem),
    ``body_in_base`` (``[x, y, yaw]``, m, m, rad: the tracked body's pose in base_link, default
    0; or ``auto``: estimated per bag from the motion, :mod:`jou_lib.pipeline.body_offset`, and
    reported with its precision; a component the bag's motion cannot determine is said, set to 0,
    and the legs whose error would depend on it are skipped), ``clock_offset`` (s added to the
    reference's stamps to put them on the odometry's clock, or ``auto``: estimated from the motion,
    :func:`jou_lib.pipeline.clock.estimate_clock`, and reported; default 0), ``clock_search`` (s,
    default 5: ``auto`` searches this far either side of 0, or of the coarse offset from the
    motions' onsets where the two clocks share no epoch) and ``clock_rate`` (the reference's clock
    rate relative to the odometry's, default 1, within 1 ± 0.2; or ``auto``: a linear clock, offset
    and rate, fitted and reported in ppm; needs ``clock_offset: auto``). With a stated rate the
    offset applies at the reference's first stamp: ``t_odo = t_ref + offset + (1/rate − 1)(t_ref − t_first)``;
    with ``auto`` and a given rate, a drift of the offset along the run beyond its precision is an error.
    ``kind: position`` — a point without orientation (jou addition, :class:`PositionReference`): an
    RTK-GNSS antenna or a prism. ``topic`` (sensor_msgs/NavSatFix, nmea_msgs/Sentence with GGA
    sentences, or geometry_msgs/PointStamped) or ``file`` (a TUM file; its orientations are ignored);
    ``point_in_base`` (``[x, y]``, m, the antenna or prism in base_link, default 0; or ``auto``:
    estimated per bag from the track against the odometry, a component the motion does not fix is
    said and set to 0); ``clock_offset``, ``clock_search``, ``clock_rate`` as for a pose (aligned on
    the speed alone); ``fix`` (``rtk_fixed``, the default, or ``float``: which NMEA GGA fix qualities
    are kept); ``max_sigma`` (m: fixes whose stated horizontal 1σ is larger are dropped; NavSatFix with
    a covariance); ``origin`` (``[lat, lon, h]``, deg, deg, m: the tangent plane's origin; default each
    bag's first fix); ``heading_window`` (m of path either side of a sample over which the heading
    is reconstructed, default half of ``legs.length``). Latitude and longitude go to a local
    east-north-up plane (:mod:`jou_lib.core.geodesy`). The heading of base_link is not measured:
    it is the odometry's heading rotated by the best fit of the odometry's track of the point onto
    the reference's over the window (:mod:`jou_lib.pipeline.track`), with its precision from the
    position noise; a leg's heading error is reported only where that precision is within the
    limits, else left empty and said.
``legs``
    ``split: events`` — a leg runs from one reference message to the next (triplets);
    ``split: distance`` — consecutive, non-overlapping legs, each ending at the first reference
    sample where the reference's path length since the leg start reaches ``length``. ``length``
    (m) is d0 of the model in both cases. jou addition: ``min_step`` (m, default 0): the path
    length is accumulated over displacements of at least this much, so a noisy reference
    standing still does not count its noise as distance.
``groups``
    ``by: command`` — the leg's median cmd_vel, rounded (the thesis); ``by: measured`` — bins of
    the leg's mean vx (signed path length / duration) and vθ (heading change / duration) with the
    edges ``vx_edges`` and ``vtheta_edges``; the leg's vx, vtheta in LEGS.csv are then the bin
    centres. Legs outside the bins, or in a vx bin that contains vx = 0 inside it (neither forward
    nor backward: the two directions are fitted apart), are skipped and reported.
``vive`` (jou addition)
    ``tracker_in_base: [x, y, z, roll, pitch, yaw]`` (m, rad): the Vive tracker's mount.
``session`` (what several bags share)
    A session is a set of runs that share what ``auto`` estimates of a pose reference — the tracked
    body's pose in base_link (``body_in_base: auto``: the marker body does not move on the robot
    within a session) and the reference's clock rate (``clock_rate: auto``: a crystal's rate); each
    bag keeps its own clock offset. ``by`` (default ``input``): a folder or a baglist given is one
    session, a bag given alone its own; ``bag``: every bag alone (nothing shared); ``pattern``: bags
    whose file names give the same session name by the regular expression ``pattern`` (its first
    group, else the whole match; a bag it does not match is a session of its own); ``all``: every bag
    given is one session (named after the setup; an entry of a sessions list is one, unless its setup
    says ``bag`` or ``pattern``). ``alone``: bag
    file names estimated alone (their own body and rate, said so); ``leave_out``: bag file names
    left out (said so); ``one_clock`` (default false): the reference and the odometry are stamped by
    one clock, so one latency holds for every bag of a session — each bag's offset is estimated alone,
    pooled (needs ``clock_offset: auto`` and ``clock_rate`` 1), and every bag uses the session's.
    Each bag's own estimate is tested against its session's, and a bag that
    disagrees is named with the size of the disagreement (:mod:`jou_lib.pipeline.alignment`).
``wheels`` (jou addition)
    the wheel odometry's nominal kinematics, which ``jou calibrate``'s multipliers refer to:
    ``track`` (m, the distance between the wheels' contact points), optionally ``radii`` ``[left,
    right]`` (m), ``ticks_per_rev`` and ``imported_by`` (``jou import ticks`` or ``jou import
    turtlebot``: the odometry was integrated from wheel ticks by jou, so it can be imported again with
    corrected wheels). ``jou import ticks|turtlebot --setup-out`` writes it.
``kinematics`` (jou addition)
    the robot's kinematics, which ``jou calibrate`` fits (:func:`_kinematics`): ``type``
    ``differential`` (the default when the key is absent), ``skid-steer`` (calibrated as a
    differential drive's effective kinematics) or ``car-like`` (a bicycle model,
    :mod:`jou_lib.models.bicycle`), and for a car ``wheelbase`` (m, required), ``steering_factor``
    (steering-wheel angle per road-wheel angle, > 0; absent: the steering reading is the road-wheel
    angle), ``steering_offset`` (rad of road-wheel angle, default 0: ``δ = steering/factor − offset``),
    ``speed_scale`` (> 0, default 1: the speed reading's multiplier) and ``wheel_radius`` (m, the
    traction wheel's, optional: for the ROS 2 steering controller's radius). ``jou import steering``
    integrates speed and steering with them.

What goes together (:func:`_check_combination`): triplets are measured only at the stops, so their
legs are ``split: events`` and their groups ``by: command`` (a distance split needs the path between
two stops; the mean velocity between two measurements includes the standstills); a pose reference
streams samples, so its legs are ``split: distance`` and it needs a ``legs`` section. Any other
combination is refused naming the key.

Unknown or misspelt keys, wrong types and impossible values are :class:`~jou_lib.errors.JouError`
naming the file and the key (``jackal.yaml: topics.odom_filterd``).
"""

from __future__ import annotations

import difflib
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.geometry import triplet_problem
from ..errors import JouError

__all__ = [
    "DEFAULT_SETUP",
    "ROLES",
    "SIDES",
    "POSE_MSGTYPES",
    "Topics",
    "TripletReference",
    "PoseReference",
    "PositionReference",
    "POSITION_MSGTYPES",
    "LegRule",
    "GroupRule",
    "SessionRule",
    "Setup",
    "load_setup",
    "setup_from_dict",
    "default_setup",
    "as_setup",
    "triplet_indices",
]

#: The thesis's Jackal, the default setup.
DEFAULT_SETUP = Path(__file__).resolve().parents[2] / "data" / "setups" / "jackal_thesis.yaml"
#: The topic roles, in the order a setup file lists them.
ROLES = ("odom_filtered", "odom_raw", "imu", "cmd_vel", "vive", "guidance")
#: The sides of a robot a triplet reference (and a baglist) can name.
SIDES = ("LEFT", "RIGHT")
#: Message types a pose reference topic may have.
POSE_MSGTYPES = ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry", "geometry_msgs/msg/TransformStamped")
#: Message types a position reference topic may have.
POSITION_MSGTYPES = ("sensor_msgs/msg/NavSatFix", "nmea_msgs/msg/Sentence", "geometry_msgs/msg/PointStamped")
#: A position reference's accepted fixes: ``rtk_fixed`` (NMEA quality 4), ``float`` (4 and 5).
FIX_CHOICES = ("rtk_fixed", "float")


@dataclass(frozen=True)
class Topics:
    """Role → topic (``None``: not recorded)."""

    odom_filtered: str
    odom_raw: str | None = None
    imu: str | None = None
    cmd_vel: str | None = None
    vive: str | None = None
    guidance: str | None = None

    def as_dict(self) -> dict[str, str]:
        """The roles that have a topic."""
        return {r: getattr(self, r) for r in ROLES if getattr(self, r) is not None}


@dataclass(frozen=True, eq=False)
class TripletReference:
    """Reflector triplets measured at stops (thesis §4.6.1)."""

    topic: str
    reflectors: Mapping[str, NDArray[np.float64]]  # side → (3, 3): front, rear, position; base_link, m
    layout_tolerance: float = 0.005  # m
    kind: str = field(default="triplets", init=False)

    def triplet(self, side: str) -> NDArray[np.float64]:
        """The three reflectors (3 × 3, base_link, m) of ``side``."""
        try:
            return self.reflectors[side.upper()]
        except KeyError:
            raise JouError(f"reference.reflectors.{side}", f"the setup has no {side} triplet (it has {', '.join(self.reflectors)})") from None

    def lever(self, side: str) -> tuple[float, float]:
        """xy (m) of the position reflector of ``side`` in base_link: the triplet frame's origin."""
        r = self.triplet(side)
        return (float(r[2, 0]), float(r[2, 1]))


@dataclass(frozen=True)
class PoseReference:
    """A reference trajectory: a pose topic of the bag or a TUM file."""

    topic: str | None = None
    file: str | None = None
    body_in_base: tuple[float, float, float] | None = (0.0, 0.0, 0.0)  # m, m, rad; None: estimate ("auto")
    clock_offset: float | None = 0.0  # s added to the reference stamps; None: estimate ("auto")
    clock_search: float = 5.0  # s either side (auto only)
    clock_rate: float | None = 1.0  # reference s per odometry s; None: fit ("auto")
    kind: str = field(default="pose", init=False)

    def file_for(self, bag: str | os.PathLike) -> Path:
        """The TUM file of a bag: ``{stem}`` replaced, a relative path taken from the bag's folder."""
        bag = Path(bag)
        name = Path(str(self.file).replace("{stem}", bag.stem))
        return name if name.is_absolute() else bag.parent / name


@dataclass(frozen=True)
class PositionReference(PoseReference):
    """A reference that gives positions only (module docstring: ``kind: position``): GNSS fixes
    (NavSatFix, NMEA GGA), a prism's PointStamped, or a TUM file whose orientations are ignored.

    ``body_in_base`` is the point's ``(x, y, 0)`` in base_link (None: ``point_in_base: auto``); the
    heading of base_link is not measured but reconstructed from the track (:mod:`jou_lib.pipeline.track`)."""

    fix: str = "rtk_fixed"  # rtk_fixed | float (NMEA GGA quality 4, or 4 and 5)
    max_sigma: float | None = None  # m: fixes whose stated horizontal 1σ exceeds it are dropped
    origin: tuple[float, float, float] | None = None  # lat, lon (deg), h (m); None: each bag's first fix
    heading_window: float | None = None  # m of path either side of a sample; None: half of legs.length
    kind: str = field(default="position", init=False)

    @property
    def point_in_base(self) -> tuple[float, float] | None:
        """The point's [x, y] in base_link (m), None when estimated."""
        return None if self.body_in_base is None else (self.body_in_base[0], self.body_in_base[1])


@dataclass(frozen=True)
class LegRule:
    """How a recording is cut into legs."""

    split: str = "events"  # events | distance
    length: float = 3.0  # m: d0
    min_step: float = 0.0  # m (distance: path accumulated over steps of at least this)


@dataclass(frozen=True)
class GroupRule:
    """How legs are grouped."""

    by: str = "command"  # command | measured
    vx_edges: tuple[float, ...] | None = None  # m/s
    vtheta_edges: tuple[float, ...] | None = None  # rad/s


@dataclass(frozen=True)
class SessionRule:
    """How bags group into sessions, and which bags are estimated alone or left out (module docstring)."""

    by: str = "input"  # input | bag | pattern | all
    pattern: str | None = None  # a regular expression on the bag's file name (by: pattern)
    alone: tuple[str, ...] = ()  # bag file names estimated alone
    leave_out: tuple[str, ...] = ()  # bag file names left out
    one_clock: bool = False  # the reference and the odometry carry one clock: one latency per session


@dataclass(frozen=True, eq=False)
class Setup:
    """One recording setup (module docstring)."""

    name: str
    topics: Topics
    reference: TripletReference | PoseReference
    legs: LegRule = LegRule()
    groups: GroupRule = GroupRule()
    tracker_in_base: NDArray[np.float64] | None = None  # 4 × 4 pose of the Vive tracker in base_link
    source: str = ""  # the file it was read from (its name, for messages)
    wheels: Mapping[str, Any] | None = None  # the wheel odometry's nominal kinematics (module docstring)
    session: SessionRule = SessionRule()  # how bags group into sessions (module docstring)
    kinematics: Mapping[str, Any] | None = None  # the robot's kinematics; None: a differential drive (module docstring)

    @property
    def d0(self) -> float:
        """The leg length the statistics and the model refer to (m)."""
        return float(self.legs.length)

    @property
    def bins(self) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
        """``(vx_edges, vtheta_edges)`` when the groups are bins of measured velocity, else None: a
        model fitted on them holds over its groups' bins, not only at their centres
        (:func:`jou_lib.models.ros_covariance.fitted_range`)."""
        g = self.groups
        return (g.vx_edges, g.vtheta_edges) if g.by == "measured" else None

    def where(self, key: str = "") -> str:
        """The place of an error about this setup's ``key``."""
        src = self.source or f"setup {self.name}"
        return f"{src}: {key}" if key else src


def triplet_indices(side: str) -> tuple[int, int, int]:
    """Zero-based indices of ``side``'s triplet among the six reflectors numbered 1–6 (1–3 on the
    left, 4–6 on the right: the numbering of the guidance tool's six estimates, eq. 4.44, and of an
    experiment-2 data folder's ``reflectors_T.csv``)."""
    s = side.upper()
    if s == "LEFT":
        return (0, 1, 2)
    if s == "RIGHT":
        return (3, 4, 5)
    raise ValueError(f"side must be LEFT or RIGHT, got {side!r}")


# --- reading ----------------------------------------------------------------------------------


def _check_keys(doc: Mapping, known: tuple[str, ...], where: str) -> None:
    for key in doc:
        if key not in known:
            near = difflib.get_close_matches(str(key), known, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else f" (known: {', '.join(known)})"
            raise JouError(f"{where}{key}", f"unknown key{hint}")


def _mapping(doc: Any, where: str, key: str) -> Mapping:
    if not isinstance(doc, Mapping):
        raise JouError(f"{where}{key}", f"expected a mapping, got {type(doc).__name__}")
    return doc


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise JouError(where, f"expected a non-empty string, got {value!r}")
    return value.strip()


def _number(value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise JouError(where, f"expected a number, got {value!r}")
    from .common import as_double  # here, as read_yaml below

    x = as_double(value, where)  # 10**400 is a YAML integer: refused, not an OverflowError
    if not math.isfinite(x):
        raise JouError(where, f"expected a finite number, got {value!r}")
    if positive and not x > 0:
        raise JouError(where, f"must be > 0, got {value!r}")
    if nonneg and x < 0:
        raise JouError(where, f"must be >= 0, got {value!r}")
    return x


def _numbers(value: Any, n: int | None, where: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or (n is not None and len(value) != n):
        want = f"a list of {n} numbers" if n is not None else "a list of numbers"
        raise JouError(where, f"expected {want}, got {value!r}")
    return tuple(_number(v, f"{where}[{i}]") for i, v in enumerate(value))


def _edges(value: Any, where: str) -> tuple[float, ...]:
    e = _numbers(value, None, where)
    if len(e) < 2:
        raise JouError(where, "bin edges need at least two values")
    if any(b <= a for a, b in zip(e, e[1:])):
        raise JouError(where, f"bin edges must increase strictly, got {list(e)}")
    return e


def _topics(doc: Any, where: str) -> Topics:
    doc = _mapping(doc, where, "topics")
    _check_keys(doc, ROLES, f"{where}topics.")
    if "odom_filtered" not in doc:
        raise JouError(f"{where}topics.odom_filtered", "missing (the odometry under test is required)")
    if doc["odom_filtered"] is None:  # the other roles may be null (not recorded); this one may not
        raise JouError(f"{where}topics.odom_filtered", "expected a topic name, got null (the odometry under test is required)")
    kw = {role: _string(doc[role], f"{where}topics.{role}") for role in ROLES if doc.get(role) is not None}
    return Topics(**kw)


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


def _auto(value: Any) -> bool:
    return isinstance(value, str) and value.strip().lower() == "auto"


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
    from ..core.ekf import rotation_from_rpy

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


def _check_combination(reference, has_legs: bool, legs: LegRule, groups: GroupRule, where: str) -> None:
    """The reference kinds, leg splits and groupings that go together (the module docstring):
    triplets are measured at the stops only, so their legs run from one measurement to the next and
    their groups are the commands; a pose reference streams samples, so its legs are cut by distance."""
    if isinstance(reference, TripletReference):
        if legs.split == "distance":
            raise JouError(f"{where}legs.split", "distance cuts legs along the reference's path, and triplets are measured "
                                                 "only at the stops (the path between two is unknown): use split: events")  # fmt: skip
        if groups.by == "measured":
            raise JouError(f"{where}groups.by", "measured bins the reference's mean velocity over a leg, and triplets are "
                                                "measured only at the stops: the time between two measurements includes the "
                                                "standstills (and the chord is not the path), so it is not the robot's "
                                                "velocity; record topics.cmd_vel and group by command")  # fmt: skip
        return
    if not has_legs:
        raise JouError(f"{where}legs", "missing: a pose reference needs legs: {split: distance, length: D0} (m)")
    if legs.split == "events":
        raise JouError(f"{where}legs.split", "events cuts a leg between consecutive reference messages, and a pose "
                                             "reference streams samples (every leg would last one sample period): use "
                                             "split: distance")  # fmt: skip


def setup_from_dict(doc: Any, source: str = "setup") -> Setup:
    """A :class:`Setup` from the mapping of a setup file; errors name ``source`` and the key."""
    where = f"{source}: "
    doc = _mapping(doc, source, "")
    _check_keys(doc, ("name", "topics", "reference", "legs", "groups", "vive", "wheels", "kinematics", "session"), where)
    for key in ("topics", "reference"):
        if key not in doc:
            raise JouError(f"{where}{key}", "missing")
    name = _string(doc.get("name", Path(source).stem), f"{where}name")
    topics = _topics(doc["topics"], where)
    reference = _reference(doc["reference"], where)
    legs = _legs(doc["legs"], where) if "legs" in doc else LegRule()
    groups = _groups(doc["groups"], where) if "groups" in doc else GroupRule()
    tracker = _tracker(doc["vive"], where) if "vive" in doc else None
    wheels = _wheels(doc["wheels"], where) if "wheels" in doc else None
    session = _session(doc["session"], where) if "session" in doc else SessionRule()
    kinematics = _kinematics(doc["kinematics"], where) if "kinematics" in doc else None
    if groups.by == "command" and topics.cmd_vel is None:
        raise JouError(f"{where}groups.by", "command grouping needs topics.cmd_vel (or use by: measured)")
    _check_combination(reference, "legs" in doc, legs, groups, where)
    if session.one_clock and not (isinstance(reference, PoseReference) and reference.clock_offset is None
                                  and reference.clock_rate == 1.0):  # fmt: skip
        raise JouError(f"{where}session.one_clock", "one clock stamps both recordings: it needs a pose reference with "
                                                   "clock_offset: auto (one latency estimated for the session) and "
                                                   "clock_rate 1 (one clock has no rate of its own)")  # fmt: skip
    return Setup(name=name, topics=topics, reference=reference, legs=legs, groups=groups,
                 tracker_in_base=tracker, source=source, wheels=wheels, session=session, kinematics=kinematics)  # fmt: skip


def load_setup(path: str | os.PathLike | None = None) -> Setup:
    """Read a setup file (``None``: the default, :data:`DEFAULT_SETUP`).

    Raises
    ------
    JouError
        A missing file, bad YAML, an unknown key, a wrong type or an impossible value, naming the
        file and the key.
    """
    from .common import read_yaml  # here: formats imports this module

    if path is None:
        return default_setup()
    path = Path(path)
    return setup_from_dict(read_yaml(path), source=str(path))


@cache
def default_setup() -> Setup:
    """The thesis's Jackal (``data/setups/jackal_thesis.yaml``), read once."""
    from .common import read_yaml

    return setup_from_dict(read_yaml(DEFAULT_SETUP), source=DEFAULT_SETUP.name)


def as_setup(setup: Setup | str | os.PathLike | None) -> Setup:
    """A :class:`Setup` from a setup, a setup file's path, or ``None`` (the default)."""
    return setup if isinstance(setup, Setup) else load_setup(setup)
