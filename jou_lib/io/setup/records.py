"""What a setup is: the default setup's file, the topic roles, the sides and message types, and the
frozen records a setup file is read into — :class:`Topics`, the reference kinds
(:class:`TripletReference`, :class:`PoseReference`, :class:`PositionReference`), the leg, group and
session rules and :class:`Setup` — with :func:`triplet_indices`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...errors import JouError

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
    "triplet_indices",
]


#: The thesis's Jackal, the default setup.
DEFAULT_SETUP = Path(__file__).resolve().parents[3] / "data" / "setups" / "jackal_thesis.yaml"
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
