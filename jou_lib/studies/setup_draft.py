"""A draft setup (SPEC §5) from the survey of a session's bags (:mod:`jou_lib.studies.bag_survey`):
every key with a value and a comment saying why it was chosen and what else it could be.

What is chosen, and how:

* ``topics``: the best candidate of each role (:func:`~jou_lib.studies.bag_survey.candidate_roles`);
* ``reference``: a triplet topic when there is one (the laser tracker's measurements at the stops,
  thesis §4.6.1; its ``reflectors`` are a known layout's — one of the setups given — whose pairwise
  distances match the measured triplets' within ``layout_tolerance``, else left for the user to
  state: the reflectors' place on the robot cannot be read from a bag), else a pose topic with
  ``body_in_base: auto`` and ``clock_offset: auto`` (estimated per bag from the motion);
* ``legs``: triplets: ``split: events`` with ``length`` the median odometry path between two
  measurements, to two significant figures; pose: ``split: distance`` with ``length`` the 1-2-5
  value nearest the distance the fastest bag drives in :data:`LEG_SECONDS` at its 90th-percentile
  speed (a leg lasts about that long or longer, long against the sample periods and the clock
  offset's uncertainty);
* ``groups``: triplets: ``by: command`` (needs ``cmd_vel``); pose: ``by: measured`` with ``vx_edges``
  from the odometry's 95th-percentile forward and backward speeds (rounded up on the 1-2-5 series;
  a robot that reverses gets a slow band of a fifth of the smaller speed around 0, whose legs — turns
  on the spot — are skipped), and ``vtheta_edges`` symmetric: straight within a tenth of the largest
  95th-percentile yaw rate (rounded up), arcs to a third, turns beyond.

These are starting values, not estimates of a truth: the comments say so and name the other choices.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .bag_survey import Candidate, TopicSurvey, candidate_roles, nice_length

__all__ = ["LEG_SECONDS", "Draft", "draft_setup", "session_roles", "render_yaml", "nice_ceil"]

#: A pose reference's legs last about this long at the fastest bag's 90th-percentile speed (s).
LEG_SECONDS = 2.0
#: A robot reverses when a bag's 95th-percentile backward speed exceeds this (m/s).
REVERSES_MPS = 0.05


@dataclass
class Draft:
    """A draft setup: the mapping (as a setup file holds it), a comment per dotted key, and the
    problems that keep it from being usable as it is (each one line naming the key)."""

    doc: dict[str, Any] = field(default_factory=dict)
    comments: dict[str, str] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    def put(self, key: str, value: Any, comment: str) -> None:
        """Set the dotted ``key`` (sections created on the way) and its comment."""
        *parents, last = key.split(".")
        d = self.doc
        for p in parents:
            d = d.setdefault(p, {})
        d[last] = value
        self.comments[key] = comment


def nice_ceil(x: float) -> float:
    """The smallest value of the 1-2-5 series at or above ``x`` > 0."""
    if not (x > 0 and math.isfinite(x)):
        raise ValueError(f"a positive value, got {x!r}")
    e = math.floor(math.log10(x))
    for k in (e, e + 1):
        for m in (1, 2, 5):
            v = float(f"{m * 10.0**k:.6g}")
            if v >= x * (1 - 1e-9):
                return v
    return float(f"{10.0 ** (e + 2):.6g}")  # pragma: no cover


def _also(c: Candidate, others: Sequence[Candidate]) -> str:
    alt = [o.topic for o in others if o.topic != c.topic] + list(c.alternatives)
    alt = list(dict.fromkeys(a for a in alt if a != c.topic))
    return f"; could also be {', '.join(alt)}" if alt else ""


def _topics(draft: Draft, roles: Mapping[str, list[Candidate]], unsupported: Sequence[str]) -> None:
    draft.comments["topics"] = "role -> topic, chosen by message type, content and name (jou inspect)"
    for role in ("odom_filtered", "odom_raw", "imu", "cmd_vel", "vive", "guidance"):
        cands = roles.get(role, [])
        if not cands:
            continue
        c = cands[0]
        extra = ""
        if role == "odom_filtered":
            extra = "; the odometry under test (jou calibrate --odometry raw|filtered picks either)"
        elif role == "odom_raw":
            extra = "; without it every leg counts as IMU-initialised (SPEC §7 rule not applied)"
        draft.put(f"topics.{role}", c.topic, c.why + extra + _also(c, cands))
    if not roles.get("odom_raw"):
        draft.comments["topics"] += "; no odom_raw: a second moving nav_msgs/Odometry was not found"
    if unsupported:
        draft.comments["topics"] += f"; not read by jou: {', '.join(unsupported)}"


def _matching_layout(sides_m: Sequence[float], layouts: Mapping[str, Any]) -> tuple[str, Any] | None:
    """The first layout (name → TripletReference) whose every side's pairwise distances match."""
    for name, ref in layouts.items():
        tol = float(ref.layout_tolerance)
        ok = True
        for r in ref.reflectors.values():
            d = [float(np.linalg.norm(r[i] - r[j])) for i, j in ((0, 1), (0, 2), (1, 2))]
            ok &= all(abs(a - b) <= tol for a, b in zip(d, sides_m))
        if ok:
            return name, ref
    return None


def _triplet_reference(draft: Draft, c: Candidate, tri: TopicSurvey, layouts: Mapping[str, Any], pose: list[Candidate]) -> None:
    other = f"; kind: pose with topic {pose[0].topic} is the other reference" if pose else ""
    draft.comments["reference"] = "triplets: a three-point PoseArray measured at the stops (thesis §4.6.1)" + other
    draft.put("reference.kind", "triplets", "a three-point geometry_msgs/PoseArray that moves with the odometry" + other)
    draft.put("reference.topic", c.topic, c.why)
    found = _matching_layout(tri.triplets.sides_m, layouts)
    if found is None:
        draft.problems.append("reference.reflectors: the reflectors' positions in base_link (per side: front, rear, "
                              "position, m) cannot be read from a bag and match no known layout: state them")  # fmt: skip
        return
    name, ref = found
    draft.put("reference.reflectors", {s: [[float(v) for v in row] for row in r] for s, r in ref.reflectors.items()},
              f"the layout of {name}: its pairwise distances match the measured triplets' "
              f"({', '.join(f'{d:.3f}' for d in tri.triplets.sides_m)} m) within {ref.layout_tolerance:g} m; their place "
              "on the robot cannot be read from a bag: check it")  # fmt: skip
    draft.put("reference.layout_tolerance", float(ref.layout_tolerance), f"m, as {name} (the default 0.005)")


#: The shortest leg a draft gives a GNSS (position) reference (m).
POSITION_MIN_LEG_M = 4.0


def _pose_reference(draft: Draft, c: Candidate, pose: list[Candidate]) -> None:
    draft.comments["reference"] = "pose: a trajectory that moves with the odometry"
    draft.put("reference.kind", "pose", "a pose topic whose path matches the odometry's; could be a TUM file (file:)")
    draft.put("reference.topic", c.topic, c.why + _also(c, pose))
    draft.put("reference.body_in_base", "auto", "estimated per bag from the motion and reported with its precision; "
                                                "could be [x, y, yaw] (m, m, rad) measured on the robot, or [0, 0, 0] "
                                                "when the reference is the robot's own pose")  # fmt: skip
    draft.put("reference.clock_offset", "auto", "estimated from the motion (s added to the reference's stamps); could "
                                                "be a number of seconds when the clocks are known to agree")  # fmt: skip


def _fastest(odo: Sequence[TopicSurvey], attr: str) -> float:
    vals = [getattr(s.motion, attr) for s in odo if s.motion is not None and math.isfinite(getattr(s.motion, attr))]
    return max(vals) if vals else math.nan


def _pose_legs_groups(draft: Draft, odo: Sequence[TopicSurvey]) -> None:
    v90 = _fastest(odo, "speed_p90_mps")
    if not v90 > 0:
        draft.problems.append("legs.length: the odometry does not move; state the leg length (m)")
        return
    d0 = nice_length(LEG_SECONDS * v90)
    draft.put("legs.split", "distance", "a pose reference streams samples: legs are cut by its path length")
    draft.put("legs.length", d0, f"m, d0: the 1-2-5 value nearest {LEG_SECONDS:g} s at the fastest bag's 90th-percentile "
                                 f"speed ({v90:.2f} m/s); longer legs are fewer and less noisy, shorter ones more")  # fmt: skip
    draft.comments["legs"] = "consecutive, non-overlapping legs of the reference's path (SPEC §5)"
    fwd, back = _fastest(odo, "forward_p95_mps"), _fastest(odo, "backward_p95_mps")
    draft.put("groups.by", "measured", "bins of the legs' mean measured velocity (no cmd_vel needed); could be command "
                                       "with a cmd_vel topic")  # fmt: skip
    draft.comments["groups"] = "how legs are grouped for the statistics and the model"
    rev = back > REVERSES_MPS
    F = nice_ceil(fwd) if fwd > REVERSES_MPS else None
    B = nice_ceil(back) if rev else None
    if F and B:
        s = float(f"{min(F, B) / 5:.2g}")
        edges, why = [-B, -s, s, F], f"backward and forward to the 95th-percentile speeds ({back:.2f}, {fwd:.2f} m/s) " \
                                     f"rounded up; legs slower than {s:g} m/s (turns on the spot) are neither and skipped"
    elif F:
        edges, why = [0.0, F], f"forward only (no bag reverses), to the 95th-percentile speed {fwd:.2f} m/s rounded up"
    else:
        edges, why = [-B, 0.0], f"backward only, to the 95th-percentile speed {back:.2f} m/s rounded up"
    draft.put("groups.vx_edges", edges, f"m/s: {why}; more edges split by speed (fewer legs per group)")
    w = _fastest(odo, "yaw_rate_p95_radps")
    W = nice_ceil(w) if w > 0 else 1.0
    a, b = float(f"{W / 10:.2g}"), float(f"{W / 3:.2g}")
    draft.put("groups.vtheta_edges", [-W, -b, -a, a, b, W],
              f"rad/s: straight within ±{a:g}, arcs to ±{b:g}, turns to ±{W:g} (the largest 95th-percentile yaw rate "
              f"{w:.2f} rad/s rounded up); the model is quadratic in vθ, so it needs several bins")  # fmt: skip


def draft_setup(name: str, topics: Sequence[TopicSurvey], *, layouts: Mapping[str, Any] | None = None,
                leg_path_m: tuple[float, str] | None = None) -> Draft:  # fmt: skip
    """The draft setup of a session (module docstring).

    Parameters
    ----------
    name : str
        The setup's name.
    topics : sequence of TopicSurvey
        The topics of every bag of the session (the same topic once per bag).
    layouts : mapping, optional
        Name → TripletReference: the known reflector layouts a triplet reference may match.
    leg_path_m : (float, str), optional
        Triplets: the typical path between two consecutive measurements (m) and how it was found
        (:func:`~jou_lib.studies.bag_survey.reference_leg_length`).

    Returns
    -------
    Draft
        Its ``problems`` name what the bags cannot tell (an empty list: the draft is complete).
    """
    draft = Draft()
    draft.put("name", name, "a label (the folder's or the bag's name)")
    by_topic = _by_topic(topics)
    roles = session_roles(topics)
    unsupported = [v[0].topic for v in by_topic.values() if not v[0].supported]
    if not roles["odom_filtered"]:
        draft.problems.append("topics.odom_filtered: no nav_msgs/Odometry topic that moves (the odometry under test)")
        return draft
    _topics(draft, roles, unsupported)
    odo = by_topic[roles["odom_filtered"][0].topic]
    tri = roles["triplets"]
    if tri:
        _triplet_reference(draft, tri[0], by_topic[tri[0].topic][0], layouts or {}, roles["pose"])
        d0 = float(f"{leg_path_m[0]:.2g}") if leg_path_m and leg_path_m[0] > 0 else None
        draft.put("legs.split", "events", "triplets are measured at the stops: a leg runs from one measurement to the next")
        if d0 is None:
            draft.problems.append("legs.length: no odometry path between two measurements; state d0 (m)")
        else:
            draft.put("legs.length", d0, f"m, d0: the path between two measurements, {leg_path_m[1]} ({leg_path_m[0]:.3f} m), "
                                         "to two significant figures; the length the model refers to")  # fmt: skip
        draft.comments["legs"] = "legs between the stops (SPEC §5)"
        draft.comments["groups"] = "how legs are grouped for the statistics and the model"
        if roles["cmd_vel"]:
            draft.put("groups.by", "command", "the leg's median cmd_vel, rounded (the thesis); triplets give no velocity "
                                              "between the stops")  # fmt: skip
        else:
            draft.problems.append("groups.by: triplets need a cmd_vel topic to group by command, and the bags have none")
        return draft
    if not roles["pose"] and roles["position"]:
        c = roles["position"][0]
        draft.comments["reference"] = "position: a point without orientation (GNSS antenna, prism)"
        draft.put("reference.kind", "position", "a GNSS topic: positions only, the heading reconstructed from the odometry's shape")
        draft.put("reference.topic", c.topic, c.why + _also(c, roles["position"]))
        draft.put("reference.point_in_base", "auto", "the antenna in base_link, estimated per session from the turns; could be [x, y] (m)")
        draft.put("reference.clock_offset", "auto", "the receiver's latency, estimated from the speed")
        _pose_legs_groups(draft, odo)
        if draft.doc.get("legs", {}).get("length", POSITION_MIN_LEG_M) < POSITION_MIN_LEG_M:
            draft.put("legs.length", POSITION_MIN_LEG_M, f"m, d0: at least {POSITION_MIN_LEG_M:g} m for a GNSS reference: its "
                                                          "heading is rebuilt over half a leg either side, and centimetre "
                                                          "noise needs metres of path for a heading to a few mrad")  # fmt: skip
        return draft
    if not roles["pose"]:
        draft.problems.append("reference: no pose or triplet topic that moves with the odometry; give reference.file "
                              "(a TUM trajectory) or record a reference")  # fmt: skip
        return draft
    _pose_reference(draft, roles["pose"][0], roles["pose"])
    _pose_legs_groups(draft, odo)
    return draft


def _by_topic(topics: Sequence[TopicSurvey]) -> dict[str, list[TopicSurvey]]:
    out: dict[str, list[TopicSurvey]] = {}
    for s in topics:
        out.setdefault(s.topic, []).append(s)
    return out


def session_roles(topics: Sequence[TopicSurvey]) -> dict[str, list[Candidate]]:
    """The candidate roles of a session's topics (every bag's), pooled over its bags (:func:`_pooled`)."""
    return candidate_roles(_pooled(_by_topic(topics)))


def _pooled(by_topic: Mapping[str, list[TopicSurvey]]) -> list[TopicSurvey]:
    """One survey per topic for the roles: the bag where it moves most, with the paths (and a triplet
    topic's chords and counts) summed over the bags, so a reference is compared with the odometry's
    total."""
    out = []
    for surveys in by_topic.values():
        s = max(surveys, key=lambda x: x.motion.path_m if x.motion is not None else -1.0)
        if s.motion is not None:
            s = replace(s, motion=replace(s.motion, path_m=sum(x.motion.path_m for x in surveys if x.motion is not None)))
        tri = [x.triplets for x in surveys if x.triplets is not None and x.triplets.n]
        if tri:
            s = replace(s, triplets=replace(tri[0], n=sum(t.n for t in tri), chord_sum_m=sum(t.chord_sum_m for t in tri)))
        out.append(s)
    return out


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}" if abs(v) >= 1e-4 or v == 0 else repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    return str(v)


def _lines(doc: Mapping, comments: Mapping[str, str], prefix: str, indent: int, width: int) -> list[str]:
    out: list[str] = []
    pad = " " * indent
    for key, value in doc.items():
        path = f"{prefix}{key}"
        comment = comments.get(path, "")
        head = f"{pad}{key}:" if isinstance(value, Mapping) else f"{pad}{key}: {_scalar(value)}"
        if comment and len(head) + 3 + len(comment) <= width:
            out.append(f"{head}  # {comment}")
        else:
            if comment:
                out += [f"{pad}# {ln}" for ln in textwrap.wrap(comment, width - indent - 2)]
            out.append(head)
        if isinstance(value, Mapping):
            out += _lines(value, comments, path + ".", indent + 2, width)
    return out


def render_yaml(draft: Draft, header: Sequence[str] = (), width: int = 110) -> str:
    """The draft as a setup file: ``header`` lines and the problems as comments first, then every key
    with its comment (on its line when it fits, else on the lines above)."""
    lines = [f"# {h}" for h in header]
    for p in draft.problems:
        lines += ["# TO DO: " + ln if i == 0 else "#   " + ln for i, ln in enumerate(textwrap.wrap(p, width - 10))]
    lines += _lines(draft.doc, draft.comments, "", 0, width)
    return "\n".join(lines) + "\n"
