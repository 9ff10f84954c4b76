"""``jou annotate``: a copy of a bag in which the odometry under test carries the model's uncertainty
in its standard covariance fields, where a ROS localisation node looks for it.

For every ``nav_msgs/Odometry`` message of the setup's ``topics.odom_filtered``:

* ``pose.covariance`` — the §7 accumulation (eqs. 7.1–7.3, :class:`~jou_lib.models.accumulator.UncertaintyAccumulator`,
  as ``jou apply``): the covariance of the pose relative to the last update, reset (Σ := 0) every
  ``update_distance`` m driven (the thesis's SLAM: 0.15 m), or growing from the start of the bag
  (``update_distance = inf``). With ``include_mean`` it is the second moment ``Σ + ē ēᵀ`` about the
  message's own pose, ē the model's mean error accumulated since the update (the message's pose is
  **not** corrected — the messages differ from the source only in their covariance fields — so the
  spread Σ alone ignores the odometry's systematic error; see docs/commands.md). Rotated from the robot
  frame into ``header.frame_id`` by the message's yaw (:func:`jou_lib.models.ros_covariance.robot_to_parent`).
* ``twist.covariance`` — the per-distance model at the message's velocity, converted to a
  covariance of the velocity averaged over the message period: ``Σ_twist = Q(vx, vθ) · |v| / Δt``
  (Q the compounded per-metre noise, |v| the message's speed, Δt the median period of the
  messages' header stamps; :mod:`jou_lib.models.ros_covariance` derives it).
* Both in ROS order (x, y, z, roll, pitch, yaw), row-major 36 doubles, the planar block in rows and
  columns 0, 1, 5, z/roll/pitch at the small variance 1e-6 robot_localization's documentation
  recommends for planar robots (:data:`jou_lib.models.ros_covariance.UNUSED_VARIANCE`). Symmetric PSD.

**The velocity** of a message is ``jou apply``'s (:func:`jou_lib.pipeline.apply.model_velocities`): for a
setup that groups by command, the command in force (the last ``topics.cmd_vel`` message received at or
before it); for one that groups by measured velocity, the odometry's own
(:func:`jou_lib.pipeline.apply.measured_velocities`), as its groups were made. Either is mapped to the
model's calibration speed keeping the curvature, ``vθ' = wz·v_ref/|vx|``.

**Validity** (the §7 gate). A message keeps its original bytes, covariances included, when the model
is not valid for it: the IMU not initialised or undecided (the thesis's rule on ``topics.odom_raw``
against the odometry under test, :func:`imu_state`; a setup without ``odom_raw`` cannot apply it and
every message counts as initialised, which the report says), its side of vx missing from the model (a
model of a robot that never reverses), or its vθ' (κ for a curvature model) outside the range the model
was fitted on (a quadratic model's ``vtheta`` per side; a physical model stores none and is not
checked). The accumulation carries on through an excursion with the variable clipped to the fitted
range, so the distance driven during it still counts; on a missing side the odometry's increments
pass through and Σ does not grow. The counts are in :attr:`Annotation.counts`.

Every other message of the bag is copied byte for byte with its connection (:func:`jou_lib.io.bags.rewrite.rewrite_bag`):
ROS1 in, ROS1 out; ROS2 in (sqlite3 or MCAP), ROS2 out in the same storage.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..models.accumulator import SCALINGS, UncertaintyAccumulator
# the §7 gate and the model's velocities are jou apply's (one rule for both)
from .apply import UPDATE_DISTANCE_M, check_poses, imu_state, measured_velocities, model_velocities, set_points  # noqa: F401 (re-exported)
from ..errors import JouError
from ..io.formats.model import read_any_model
from ..core.geometry import yaw_from_quaternion
from ..models.quadratic import SIDES
from ..models.ros_covariance import (UNUSED_VARIANCE, fitted_range, floor_variances, has_side, model_argument, model_variable,
                                     per_metre_twist_noise, planar_to_ros, pose_floor, reference_speeds, robot_to_parent,
                                     twist_covariance, twist_floor_speed)  # fmt: skip
from ..io.setup import Setup, as_setup

__all__ = [
    "REASONS",
    "Annotation",
    "AnnotationOptions",
    "AnnotateResult",
    "message_period",
    "annotation_covariances",
    "annotate_bag",
]

#: Why a message was, or was not, annotated (the keys of :attr:`Annotation.counts`).
REASONS = ("annotated", "imu_not_initialised", "imu_undecided", "missing_side", "outside_range")
_NS = 1_000_000_000


def message_period(stamp_ns: NDArray[np.int64], time_ns: NDArray[np.int64] | None = None) -> float:
    """Δt (s): the median positive interval of the header stamps (else of the receive times)."""
    for t in (stamp_ns, time_ns):
        if t is None or len(t) < 2:
            continue
        d = np.diff(np.asarray(t, dtype=np.int64))
        d = d[d > 0]
        if len(d):
            return float(np.median(d)) / _NS
    raise JouError("odometry", "needs at least two messages with increasing stamps to know its period")


@dataclass(frozen=True)
class Annotation:
    """The covariances :func:`annotation_covariances` computed, one row per odometry message.

    ``pose``, ``twist``: (n, 6, 6), ROS order, the pose in the header frame, the twist in the child
    frame; ``pose_robot``: (n, 3, 3) the planar pose covariance in the robot frame (before the
    rotation); ``mean_error``: (n, 3) ē since the last update (robot frame); ``valid``: (n,) whether
    the message is annotated; ``update``: (n,) an update (Σ := 0 after it) at this message;
    ``counts``: message counts per reason of :data:`REASONS`; ``imu_ok``: the §7 verdict (None:
    undecided; True also when the rule cannot be applied, ``imu_rule`` False); ``velocity_source``:
    ``'cmd_vel'`` or ``'odometry'``; ``period_s``: Δt; ``vtheta_range``: side → the fitted range of the
    model's variable (vθ, or κ for a curvature model) or None (not recorded, or a side the model lacks).
    """

    pose: NDArray[np.float64]
    twist: NDArray[np.float64]
    pose_robot: NDArray[np.float64]
    mean_error: NDArray[np.float64]
    valid: NDArray[np.bool_]
    update: NDArray[np.bool_]
    counts: dict
    imu_ok: bool | None
    imu_rule: bool
    velocity_source: str
    period_s: float
    n_updates: int
    n_projected: int
    vtheta_range: dict
    scaling: str
    update_distance: float
    include_mean: bool


def _between(a, b):
    """a⁻¹ ⊕ b: pose b seen from pose a."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return (c * dx + s * dy, -s * dx + c * dy, math.atan2(math.sin(b[2] - a[2]), math.cos(b[2] - a[2])))


@dataclass(frozen=True)
class AnnotationOptions:
    """How the covariances of :func:`annotation_covariances` are made (each checked, one line).

    ``scaling``: {'linear', 'compounded'}, how the pose covariance grows with distance
    (:mod:`jou_lib.models.accumulator`); ``update_distance``: m driven between updates (Σ := 0), ``inf``:
    never, Σ grows from the first message; ``reference_speed``: m/s, the model's calibration speed
    (None: the model's, :func:`jou_lib.models.ros_covariance.reference_speeds`); ``include_mean``: write
    ``Σ + ē ēᵀ`` (the second moment about the uncorrected pose) instead of Σ; ``unused_variance``: the
    variance of z, roll, pitch and their rates.
    """

    scaling: str = "linear"
    update_distance: float = UPDATE_DISTANCE_M
    reference_speed: float | None = None
    include_mean: bool = False
    unused_variance: float = UNUSED_VARIANCE

    def __post_init__(self) -> None:
        if self.scaling not in SCALINGS:
            raise JouError("scaling", f"must be one of {', '.join(SCALINGS)}, got {self.scaling!r}")
        if not (self.update_distance > 0):  # inf allowed, nan not
            raise JouError("update distance", f"must be > 0 m (or inf: never reset), got {self.update_distance}")
        rs = self.reference_speed
        if rs is not None and not (math.isfinite(rs) and rs > 0):
            raise JouError("reference speed", f"must be > 0 m/s, got {rs}")


def annotation_covariances(
    model,
    filt: pd.DataFrame,
    raw: pd.DataFrame | None = None,
    cmd: pd.DataFrame | None = None,
    *,
    options: AnnotationOptions | None = None,
    bins: tuple | None = None,
    where: str = "odometry",
) -> Annotation:
    """The pose and twist covariances of each odometry message (module docstring), from tables.

    Parameters
    ----------
    model : QuadraticModel or PhysicalModel
    filt : DataFrame
        The odometry under test (:func:`jou_lib.io.bags.read_topics` schema: ``stamp_ns``, ``time_ns``,
        ``x y qx qy qz qw vx vy wz`` …), in bag order.
    raw : DataFrame, optional
        The raw encoder odometry for the IMU rule; None: the rule is not applied.
    cmd : DataFrame, optional
        The commands (``time_ns``, ``vx``, ``wz``); None: the odometry's own velocities
        (:func:`jou_lib.pipeline.apply.measured_velocities`), for a model grouped by measured velocity.
    options : AnnotationOptions, optional
        Scaling, update distance, reference speed, the mean's inclusion, the unused variance
        (default: :class:`AnnotationOptions`).
    bins : (vx_edges, vtheta_edges), optional
        The bins of a setup that groups by measured velocity (:attr:`jou_lib.io.setup.Setup.bins`): the
        fitted range is then the bins' edges around the model's groups
        (:func:`jou_lib.models.ros_covariance.fitted_range`), not their centres.
    where : str
        The odometry's name in errors (a pose that is not finite, or beyond 1e8 m, is refused).

    Returns
    -------
    Annotation
    """
    o = options or AnnotationOptions()
    scaling, update_distance, reference_speed, include_mean = o.scaling, o.update_distance, o.reference_speed, o.include_mean
    n = len(filt)
    if n == 0:
        raise JouError(filt.attrs.get("topic", "odometry"), "no messages")
    t = filt["time_ns"].to_numpy(np.int64)
    yaw = yaw_from_quaternion(*(filt[c].to_numpy(float) for c in ("qx", "qy", "qz", "qw")))
    poses = np.column_stack([filt["x"].to_numpy(float), filt["y"].to_numpy(float), yaw])
    check_poses(poses, filt["stamp_ns"].to_numpy(np.int64), where)
    period = message_period(filt["stamp_ns"].to_numpy(np.int64), t)

    imu_rule = raw is not None
    imu_ok = imu_state(raw, filt) if imu_rule else True
    gate = bool(imu_ok)
    # the command in force (groups by command) or the odometry's own velocity (by measured velocity),
    # mapped to the model's speed: jou apply's rule
    vx_m, vt_m, _ = model_velocities(model, t, filt["stamp_ns"].to_numpy(np.int64), poses, cmd, reference_speed)
    on_side = has_side(model, vx_m)
    ranges = {side: fitted_range(model, v, bins) if bool(has_side(model, v)) else None for side, v in zip(SIDES, (1.0, -1.0))}
    fw, bw = ranges["forward"] or (-np.inf, np.inf), ranges["backward"] or (-np.inf, np.inf)
    lo = np.where(vx_m >= 0, fw[0], bw[0])
    hi = np.where(vx_m >= 0, fw[1], bw[1])
    arg = model_argument(model, vx_m, vt_m)  # vθ', or κ for a curvature model
    in_range = (arg >= lo - 1e-9) & (arg <= hi + 1e-9)
    arg_use = np.clip(arg, lo, hi)
    if model_variable(model) == "curvature":  # back to vθ' = κ·vx where κ was clipped
        vt_use = np.where(in_range, vt_m, arg_use * vx_m)
    else:
        vt_use = arg_use
    valid = in_range & gate & on_side
    counts = dict.fromkeys(REASONS, 0)
    counts["annotated"] = int(valid.sum())
    if not gate:
        counts["imu_undecided" if imu_ok is None else "imu_not_initialised"] = n
    else:
        counts["missing_side"] = int((~on_side).sum())
        counts["outside_range"] = int((on_side & ~in_range).sum())

    acc = UncertaintyAccumulator(model, poses[0], scaling=scaling, project_psd=True)
    S_robot = np.zeros((n, 3, 3))
    mean = np.zeros((n, 3))
    update = np.zeros(n, dtype=bool)
    since, n_updates = 0.0, 0
    ekf_anchor = corr_anchor = tuple(float(v) for v in poses[0])
    for i in range(n):
        pose = tuple(float(v) for v in poses[i])
        st = acc.step(pose, float(vx_m[i]), float(vt_use[i]), gate and bool(on_side[i]))
        since += st.distance
        S_robot[i] = st.cov
        # ē = p(C⁻¹ E): the EKF's motion E since the update seen from the corrected motion C
        mean[i] = _between(_between(corr_anchor, tuple(st.pose)), _between(ekf_anchor, pose))
        if since >= update_distance:
            update[i] = True
            n_updates += 1
            acc.reset(st.pose)
            acc.step(pose, float(vx_m[i]), float(vt_use[i]), gate and bool(on_side[i]))  # re-anchor at this EKF pose
            ekf_anchor, corr_anchor = pose, tuple(float(v) for v in st.pose)
            since = 0.0
    cache: dict = {}
    Q = np.zeros((n, 3, 3))
    for i in range(n):
        if not on_side[i]:  # the model has no side there (the message keeps its own covariance)
            continue
        key = (bool(vx_m[i] >= 0), float(vt_use[i]))
        if key not in cache:
            cache[key] = per_metre_twist_noise(model, float(vx_m[i]), float(vt_use[i]))
        Q[i] = cache[key]
    S_out = S_robot + np.einsum("ni,nj->nij", mean, mean) if include_mean else S_robot
    # the floors (jou_lib.models.ros_covariance, "Floors"): no variance of exactly 0 where nothing was driven
    v_ref = np.where(vx_m >= 0, *(reference_speeds(model) if reference_speed is None else (reference_speed,) * 2))
    S_out = floor_variances(S_out, pose_floor(Q, v_ref, period))
    pose6 = planar_to_ros(robot_to_parent(S_out, poses[:, 2]), o.unused_variance)
    speed = np.hypot(filt["vx"].to_numpy(float), filt["vy"].to_numpy(float))
    twist6 = planar_to_ros(twist_covariance(Q, twist_floor_speed(speed), period), o.unused_variance)
    return Annotation(pose6, twist6, S_out, mean, valid, update, counts, imu_ok, imu_rule,
                      "cmd_vel" if cmd is not None else "odometry", period, n_updates, acc.n_projected, ranges,
                      scaling, float(update_distance), bool(include_mean))  # fmt: skip


@dataclass(frozen=True)
class AnnotateResult:
    """What :func:`annotate_bag` did: the covariances, and the copy written."""

    annotation: Annotation
    out: Path
    storage: str
    compression: str
    n_messages: int
    n_edited: int
    topic: str
    notes: list = field(default_factory=list)


def _check_topic(bag: Path, present: dict, topic: str, role: str, msgtypes: tuple[str, ...]) -> None:
    if topic not in present:
        listing = ", ".join(sorted(present)) or "none"
        raise JouError(f"{bag.name}: {topic}", f"topic missing from the bag ({role} of the setup; topics present: {listing})")
    if present[topic] not in msgtypes:
        raise JouError(f"{bag.name}: {topic}", f"{role} must be {' or '.join(msgtypes)}, got {present[topic]}")


def annotate_bag(
    model,
    bag: str | os.PathLike,
    out: str | os.PathLike,
    setup: Setup | str | os.PathLike | None = None,
    *,
    options: AnnotationOptions | None = None,
) -> AnnotateResult:
    """Write a copy of ``bag`` whose odometry under test carries the model's covariances.

    Parameters
    ----------
    model : model or path
        A quadratic or physical model, or the path of its YAML.
    bag : path
        A ROS1 ``*.bag`` or a ROS2 bag (folder, ``*.db3``, ``*.mcap``).
    out : path
        The copy (``*.bag`` for ROS1; a folder for ROS2, same storage). Written atomically.
    setup : Setup or path, optional
        The topics (default: the thesis's Jackal, :data:`jou_lib.io.setup.DEFAULT_SETUP`).
    options : AnnotationOptions, optional
        As :func:`annotation_covariances`.

    Returns
    -------
    AnnotateResult

    Raises
    ------
    JouError
        A missing or unreadable model, bag or setup, a topic of the setup missing from the bag or of
        the wrong type, a bad argument, a failure to write.
    """
    from ..io.bags import list_topics, read_topics  # only the bag module imports rosbags
    from ..io.bags.rewrite import rewrite_bag
    from .recording import recorded_name

    if isinstance(model, (str, os.PathLike)):
        model = read_any_model(model)
    setup = as_setup(setup)
    bag = Path(bag)
    if not bag.exists():
        raise JouError(str(bag), "no such file or directory")
    present = list_topics(bag)
    # the setup's topics as the bag records them (with or without the leading slash): read and rewritten so
    tp = replace(setup.topics, **{f.name: recorded_name(v, present) for f in fields(setup.topics)
                                  if isinstance(v := getattr(setup.topics, f.name), str)})  # fmt: skip
    _check_topic(bag, present, tp.odom_filtered, "topics.odom_filtered", ("nav_msgs/msg/Odometry",))
    need = [tp.odom_filtered]
    notes = []
    if tp.odom_raw is not None:
        _check_topic(bag, present, tp.odom_raw, "topics.odom_raw", ("nav_msgs/msg/Odometry",))
        need.append(tp.odom_raw)
    else:
        notes.append("the setup has no topics.odom_raw: the IMU rule (§7) cannot be applied, every message counts as IMU-initialised")
    command = setup.groups.by == "command"  # the velocity rule of jou apply: as the groups were made
    if command:
        _check_topic(bag, present, tp.cmd_vel, "topics.cmd_vel", ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"))
        need.append(tp.cmd_vel)
    else:
        notes.append("the setup groups by measured velocity: the model's velocity is the odometry's own, as its groups")
    tables = read_topics(bag, need)
    filt = tables[tp.odom_filtered]
    if command and len(tables[tp.cmd_vel]) == 0:  # without commands every message would get the forward, straight model
        raise JouError(f"{bag.name}: {tp.cmd_vel}", "no messages: the commanded velocities choose the model's side and vtheta")
    ann = annotation_covariances(
        model, filt, tables.get(tp.odom_raw) if tp.odom_raw else None, tables[tp.cmd_vel] if command else None,
        options=options, bins=setup.bins, where=f"{bag.name}: {tp.odom_filtered}",
    )  # fmt: skip
    if ann.counts["missing_side"]:
        side = "backward (vx < 0)" if "backward" not in getattr(model, "sides", SIDES) else "forward (vx >= 0)"
        notes.append(f"{ann.counts['missing_side']} of {len(filt)} messages are {side}, a side the model does not have: "
                     f"they keep their own covariance")  # fmt: skip
    times = filt["time_ns"].to_numpy(np.int64)
    stamps = filt["stamp_ns"].to_numpy(np.int64)
    pose36 = ann.pose.reshape(-1, 36)
    twist36 = ann.twist.reshape(-1, 36)
    where = f"{bag.name}: {tp.odom_filtered}"

    def edit(k: int, time_ns: int, msg) -> bool:
        if k >= len(times) or time_ns != times[k] or msg.header.stamp.sec * _NS + msg.header.stamp.nanosec != stamps[k]:
            raise JouError(where, f"message {k} is not the one read before (receive time {time_ns}); the bag changed while being read?")
        if not ann.valid[k]:
            return False
        msg.pose.covariance = pose36[k].copy()
        msg.twist.covariance = twist36[k].copy()
        return True

    rep = rewrite_bag(bag, out, {tp.odom_filtered: edit})
    return AnnotateResult(ann, rep.path, rep.storage, rep.compression, rep.n_messages,
                          rep.n_edited.get(tp.odom_filtered, 0), tp.odom_filtered, notes)  # fmt: skip
