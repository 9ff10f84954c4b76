"""Simulator of experiment 3, the odometry uncertainty (thesis §6.4, method §4.6.1).

The robot drives 3 m forward at ``(vx, vθ) = (+0.5, vθ)`` and 3 m back at ``(−0.5, −vθ)``
(it retraces its arc), loop after loop, for the five trajectories vθ ∈ {0, +0.1, −0.1, +0.2,
−0.2} rad/s. Before the first start and after each stop the Leica measures the triplet of
retroreflectors on the side facing it. The simulator draws, per leg, the error ``e`` of the
EKF odometry *as the thesis measures it* (eqs. 4.47–4.54) from a known ground truth and builds
the bags so that the thesis's extraction recovers exactly that ``e`` up to the Leica's noise:

1. the true robot motion of a leg is a circular arc with an acceleration-limited trapezoidal
   speed profile and a small left steering bias (:data:`STEERING_BIAS_RAD_S`); the true pose
   is not reset between legs (the Leica sees the drifting "sawtooth" path);
2. the reference poses ``T_LO``, ``T_LF`` come from the noise-free triplets through
   :func:`~jou_lib.core.geometry.pose_from_triplet` (4.47–4.50), ``T_L = T_LO⁻¹ T_LF`` (4.51);
3. the filtered odometry's end pose (reset at the leg start) is ``T_O = T_L · se2(e)``, so that
   ``p(T_L⁻¹ T_O) = e`` (4.54); its path bends smoothly from the true relative motion ``A(s)``
   to that end pose, ``F(s) = A(s) · se2(w(s) c)`` with ``c = p(A(1)⁻¹ T_O)`` and
   ``w(s) = 3s² − 2s³`` over the driven fraction s;
4. the raw encoder odometry is ``F(s) · se2([s δx, s² δy, s δθ])`` with its own encoder error
   δ when the IMU works, and exactly the filtered odometry when the IMU is not initialised;
5. the measured triplets add the Leica's noise, σ = (14 µm + 6 µm/m · range) / 2 per
   coordinate (§3.2.2, the ± read as 2σ).

The triplet frame is reflector 3's position with the robot's heading; it is not the centre of
rotation, so ``T_O`` differs from the true base motion by the lever-arm effect the thesis's
method contains. That is deliberate: the ground truth is the error as the thesis measures it.

**Physics mode** (``physics=PhysicsParams(...)``, :mod:`jou_lib.models.physical`): instead of drawing e,
the filtered odometry is *generated* from physical parameters — a distance scale error, a heading
drift per metre, white noise per metre compounded step by step (300 steps per leg) along the path —
and the robot turns ``turn_bias`` rad/m left of the command; the facing triplet is shifted rigidly
so that reflector 3 sits at the parameters' lever arm. The error e of truth_legs.csv is then what
the thesis's method measures of that odometry (noise-free triplets). The Leica also measures the
facing triplet while the robot drives, at the odometry samples where the leg's driven distance
first reaches each of ``checkpoints`` (default 1 m and 2 m), on the separate topic
:data:`TOPIC_LEICA_INTERMEDIATE` (same type as ``/leica/reflectors``; an idealised tracker that
measures the three reflectors at one instant), so the leg extraction is unchanged; their errors are
in ``truth_checkpoints.csv``. The IMU is always initialised in physics mode.

**IMU outage within a bag** (``imu_outage=ImuOutage(kind, at_leg)``): in every bag driven with
the IMU initialised, the IMU is out for part of the bag — from the bag start until it starts late
(``'late_start'``) or from a failure until the bag end (``'failure'``); the change happens
``at_leg`` legs into the bag (leg k, 0-based, after the fraction f of its distance: ``at_leg = k +
f``). While it is out, robot_pose_ekf passes the encoder odometry through: the filtered
odometry's *increments* are the raw odometry's, so a leg wholly inside the outage has filtered =
raw (reset at the leg start) to float noise, the signature of the §7 rule; no ``/imu/data``
message is written then. A leg that straddles the change is partly fused, partly raw.
``truth_legs.csv`` then records the error e the thesis's method measures of the filtered odometry
actually written, and an extra column ``imu_fraction`` (the fraction of the leg's distance driven
with the IMU working); its ``imu_ok`` is true only for a leg with the IMU working all the way.
"""

from __future__ import annotations

import csv
import math
import os
import re
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..errors import JouError
from ..io.setup import SIDES, Setup, TripletReference, as_setup, triplet_indices
from .rates import RATES_HZ
from ..core.detlinalg import eigh as _det_eigh
from ..core.detlinalg import matmul
from ..core.geometry import (
    compose,
    estimate_reflectors,
    guidance_calibration,
    p,
    pose_from_triplet,
    quaternion_from_yaw,
    se2,
    se2_inv,
    se3_inv,
)
from ..models.quadratic import QuadraticModel
from ..io.formats import read_model
from ..models.physical import PhysicsParams, odometry_paths
from ..io.formats import write_physical_model
from ..core.statistics import GroupStats
from ..io.formats import read_stats
from ..io.common import (
    check_output, deferred_interrupts, make_temporary_folder, missing_folders, publish_folder, refuse_inputs,
    relocated, remove_empty_folders, require_regular_file,
)  # fmt: skip

__all__ = [
    "SimulationResult",
    "simulate_uncertainty",
    "PUBLISHED_STATISTICS",
    "TRUTH_LEGS_COLUMNS",
    "ACCEL_M_S2",
    "STANDSTILL_S",
    "LEICA_DELAY_S",
    "STEERING_BIAS_RAD_S",
    "LEICA_DISTANCE_M",
    "LEICA_HEIGHT_M",
    "GUIDANCE_HZ",
    "OUTLIER_SIGMAS",
    "MODEL_LOOPS",
    "MODEL_TRAJECTORIES",
    "MAX_LOOPS_PER_BAG",
    "MAX_LOOPS",
    "MAX_RECORDING_H",
    "MAX_LEG_S",
    "MAX_TRUTH_POSITION_ERROR_PER_M",
    "MAX_TRUTH_HEADING_ERROR_RAD",
    "T_L_V",
    "leica_sigma",
    "TOPIC_LEICA_INTERMEDIATE",
    "CHECKPOINTS_M",
    "PHYSICS_STEPS",
    "TRUTH_CHECKPOINT_COLUMNS",
    "IMU_OUTAGE_KINDS",
    "ImuOutage",
]

#: Physics mode: the Leica's measurements of the facing triplet while the robot drives
#: (geometry_msgs/PoseArray in frame 'leica', like /leica/reflectors), kept off the main topic.
TOPIC_LEICA_INTERMEDIATE = "/leica/reflectors_intermediate"
#: Physics mode: the driven distances (m) of a leg at which the Leica also measures.
CHECKPOINTS_M = (1.0, 2.0)
#: Physics mode: steps per leg over which the odometry's noise is compounded.
PHYSICS_STEPS = 300
#: Columns of ``truth_checkpoints.csv`` (physics mode): the error at each intermediate measurement.
TRUTH_CHECKPOINT_COLUMNS = (
    "trajectory", "bag", "loop", "direction", "vx", "vtheta", "checkpoint", "distance", "stamp_ns",
    "e_x", "e_y", "e_theta",
)  # fmt: skip

#: The thesis's published statistics, the default ground truth.
PUBLISHED_STATISTICS = Path(__file__).resolve().parents[2] / "data" / "thesis" / "published_statistics.csv"

#: Columns of ``truth_legs.csv``, one row per leg.
TRUTH_LEGS_COLUMNS = (
    "trajectory", "bag", "loop", "direction", "vx", "vtheta", "imu_ok", "is_outlier",
    "e_x", "e_y", "e_theta", "d", "leica_start_ns", "leica_end_ns",
)  # fmt: skip

ACCEL_M_S2 = 0.5  # trapezoid acceleration and deceleration (§6.4.1: smooth start and stop)
STANDSTILL_S = 2.0  # standstill before the first start, between legs and after the last stop
LEICA_DELAY_S = 1.0  # the Leica message is stamped this long after the stop (robot at rest)
#: The robot steers more left than commanded (§6.4.3). 0.002 rad/s while driving at full speed
#: turns the heading by 0.024 rad per loop, ≈ 0.7 rad after 30 loops: the reason for the
#: thesis's breaks (the Leica loses the reflectors at larger angles).
STEERING_BIAS_RAD_S = 0.002
LEICA_DISTANCE_M = 3.0  # the Leica stands this far to the side of the middle of the forward leg
LEICA_HEIGHT_M = 1.0  # the Leica frame L has its origin this high above the floor, z up
HEADING_IN_L_RAD = 0.3  # the robot's start heading in L (L is not aligned with the baseline)
GUIDANCE_HZ = 5.0
#: The Vive tracker's mount used to draw the Vive of a setup that records none (the Jackal's).
_T_R_TRACKER_DEFAULT = np.array([[1.0, 0, 0, 0.0], [0, 1.0, 0, 0.0], [0, 0, 1.0, 0.45], [0, 0, 0, 1.0]])
OUTLIER_SIGMAS = 10.0  # injected outliers lie this many σ of e_y off
MODEL_LOOPS = 40  # loops per trajectory with a MODEL.yaml truth
MAX_LOOPS_PER_BAG = 20  # a segment of loops without the thesis's breaks is split into such bags
#: The most loops of one trajectory and IMU state (``loops``, or n + n_outliers of a STATS truth):
#: the thesis drove at most 40 per trajectory.
MAX_LOOPS = 1000
#: The longest recording (hours of simulated time, all bags) a simulation may write: about
#: 0.55 GB of bags per hour (the default simulation is ≈ 1 h, 530 MB).
MAX_RECORDING_H = 100.0
#: The longest leg (s) a simulation may drive: the thesis's 3 m at 0.5 m/s take about 7 s, and a leg
#: of an hour is a velocity typed wrong (a truth at vx = 1e-4 m/s: 8.3 h per 3 m leg), not an experiment.
MAX_LEG_S = 3600.0
#: A truth's error per leg of d metres, refused beyond: a mean or standard deviation of the position
#: error larger than the leg itself (|e_x|, |e_y|, √c_xx, √c_yy > d), or of the heading error beyond
#: half a turn (π rad), is no odometry's error (the thesis's are a few cm and 0.1 rad over 3 m), but
#: a value typed wrong (1e300 m).
MAX_TRUTH_POSITION_ERROR_PER_M = 1.0
MAX_TRUTH_HEADING_ERROR_RAD = math.pi
#: The five trajectories with a MODEL.yaml truth: (name, forward vθ in rad/s).
MODEL_TRAJECTORIES = (
    ("straight", 0.0), ("vtheta_+0.1", 0.1), ("vtheta_-0.1", -0.1), ("vtheta_+0.2", 0.2), ("vtheta_-0.2", -0.2),
)  # fmt: skip

#: The thesis's runs (§6.4.3), by forward vθ: (IMU properly initialised, loops per bag), with
#: the bags split at the thesis's breaks and the IMU state changing only at a reboot.
_THESIS_PLAN: dict[float, tuple[tuple[bool, tuple[int, ...]], ...]] = {
    0.0: ((True, (13, 19)), (False, (21,))),
    0.1: ((True, (20, 18, 19)),),
    -0.1: ((False, (8, 9, 26, 30)),),
    0.2: ((True, (6, 16, 14, 7, 3)),),
    -0.2: ((False, (17,)), (True, (16,))),
}

_EPOCH_NS = int(datetime(2019, 4, 1, 9, 0, tzinfo=timezone.utc).timestamp()) * 1_000_000_000
_BREAK_S = 600  # between bags of one IMU state
_REBOOT_S = 3 * 3600  # between bags where the robot was rebooted (IMU state changes)

# Encoder (raw odometry) error per leg: distance over-counted by ~1.5 % (skid), heading off by
# −30 % of the true turn plus noise (skid-steer); the thesis sees raw θ of opposite sign.
_ENC_SCALE, _ENC_SCALE_SD = 0.015, 0.003
_ENC_Y_SD_PER_M = 0.003
_ENC_TURN, _ENC_THETA_SD = -0.3, 0.01

_GYRO_SD, _GYRO_BIAS_SD, _ACC_SD = 0.002, 0.0005, 0.02
_ACC_BIAS = (0.0693, 0.0565)  # the thesis's mean IMU accelerations at rest (§6.2)
_G = 9.80665

#: Pose of the Vive frame V in L: V is y-up (the HTC convention), rotated about the vertical.
T_L_V = np.array(
    [
        [math.cos(2.2), 0.0, math.sin(2.2), -1.8],
        [math.sin(2.2), 0.0, -math.cos(2.2), 4.6],
        [0.0, 1.0, 0.0, 1.3],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
# Vive error: a smooth linear distortion about the calibration pose (≈ 1.5 % of the distance
# from it) plus white noise; the yaw error grows with the distance too.
_VIVE_DISTORTION = np.array([[0.012, -0.008, 0.004], [0.006, 0.004, -0.010], [-0.009, 0.011, 0.014]])
_VIVE_POS_SD, _VIVE_YAW_PER_M, _VIVE_YAW_SD = 0.0015, 0.004, 0.001

# Phase offsets of the topics' sample grids (ns) within a bag.
_PHASE_NS = {"odom": 0, "imu": 1_000_000, "cmd": 0, "vive": 7_000_000, "guidance": 9_000_000}

_MSG_ODOM = "nav_msgs/msg/Odometry"
_MSG_IMU = "sensor_msgs/msg/Imu"
_MSG_TWIST = "geometry_msgs/msg/Twist"
_MSG_POSE = "geometry_msgs/msg/PoseStamped"
_MSG_POSES = "geometry_msgs/msg/PoseArray"


def leica_sigma(range_m):
    """Leica AT403 noise per coordinate (m) at a range (m): (14 µm + 6 µm/m · range) / 2 (§3.2.2)."""
    return (14e-6 + 6e-6 * np.asarray(range_m, dtype=float)) / 2.0


@dataclass(frozen=True)
class SimulationResult:
    """What :func:`simulate_uncertainty` wrote (all paths inside ``out_dir``)."""

    out_dir: Path
    bags: tuple[Path, ...]
    baglists: tuple[Path, ...]
    truth: Path  # truth.csv (a STATS.csv) or truth.yaml (a MODEL.yaml)
    truth_legs: Path  # truth_legs.csv, one row per leg
    seed: int
    n_legs: int
    truth_checkpoints: Path | None = None  # physics mode: truth_checkpoints.csv


#: The kinds of :class:`ImuOutage`: the IMU out from the bag start, or from a failure to the end.
IMU_OUTAGE_KINDS = ("late_start", "failure")


@dataclass(frozen=True)
class ImuOutage:
    """An IMU that starts late or fails within every bag driven with the IMU initialised.

    Attributes
    ----------
    kind : str
        ``'late_start'``: out from the bag start until the change, fused after it;
        ``'failure'``: fused until the change, out after it (:data:`IMU_OUTAGE_KINDS`).
    at_leg : float
        Where the change happens, in legs from the bag start: ``k + f`` is leg k (0-based) after
        the fraction f ∈ [0, 1) of its distance. A bag with k or fewer legs has no change (the
        IMU never starts, or never fails, in it).
    """

    kind: str
    at_leg: float

    def __post_init__(self):
        if self.kind not in IMU_OUTAGE_KINDS:
            raise JouError("imu_outage", f"kind must be one of {', '.join(IMU_OUTAGE_KINDS)}, got {self.kind!r}")
        a = self.at_leg
        if isinstance(a, bool) or not isinstance(a, (int, float, np.integer, np.floating)) or not (math.isfinite(a) and a >= 0):
            raise JouError("imu_outage", f"at_leg must be a finite number >= 0 (legs into the bag), got {a!r}")


# --- the plan: trajectories, IMU-state segments, bags and error distributions ----------------


@dataclass(frozen=True)
class _Direction:
    """The legs of one direction in one segment: commanded velocities and error distribution."""

    vx: float
    vtheta: float
    d: float  # m, leg length
    mean: NDArray[np.float64]  # (3,)
    cov: NDArray[np.float64]  # (3, 3)
    n_outliers: int


@dataclass(frozen=True)
class _Segment:
    """Consecutive loops of one trajectory with one IMU state, split into bags."""

    imu_ok: bool
    bag_loops: tuple[int, ...]
    forward: _Direction
    backward: _Direction
    encoder_in_error: bool = False  # MODEL truth, IMU fault: e = model error ∘ encoder error

    @property
    def loops(self) -> int:
        return sum(self.bag_loops)


@dataclass(frozen=True)
class _Trajectory:
    name: str
    stem: str  # file-name safe
    side: str  # LEFT or RIGHT: the triplet facing the Leica
    vtheta: float  # forward commanded vθ
    segments: tuple[_Segment, ...]


def _stem(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.+-]+", "_", name).strip("._")
    return s or "trajectory"


def _side(vtheta: float) -> str:
    """The Leica stands on the side the robot turns to (straight: left)."""
    return "LEFT" if vtheta >= 0 else "RIGHT"


def _split(n: int) -> tuple[int, ...]:
    """Split n loops into as few bags of at most :data:`MAX_LOOPS_PER_BAG` as equal as possible."""
    nb = max(1, math.ceil(n / MAX_LOOPS_PER_BAG))
    return tuple(n // nb + (1 if i < n % nb else 0) for i in range(nb))


def _thesis_key(vtheta: float) -> float | None:
    for k in _THESIS_PLAN:
        if abs(vtheta - k) < 1e-6:
            return k
    return None


def _direction_from_group(g: GroupStats, outliers: bool) -> _Direction:
    return _Direction(
        vx=g.vx, vtheta=g.vtheta, d=g.d0, mean=g.mean, cov=g.cov, n_outliers=g.n_outliers if outliers else 0
    )


def _plan_from_stats(
    groups: list[GroupStats], where: str, loops: int | None, outliers: bool, thesis: bool
) -> list[_Trajectory]:
    """Trajectories from STATS.csv groups; ``thesis`` forces the thesis's loop counts and bags."""
    names: list[str] = []
    for g in groups:
        if g.trajectory not in names:
            names.append(g.trajectory)
    stems: set[str] = set()
    out = []
    for name in names:
        rows = [g for g in groups if g.trajectory == name]
        fwd_vt = sorted({g.vtheta for g in rows if g.vx >= 0})
        if len(fwd_vt) != 1:
            raise JouError(
                where, f"trajectory {name!r}: expected one forward (vx >= 0) vtheta, found {fwd_vt or 'none'}"
            )
        vt = fwd_vt[0]
        states = sorted({g.imu_ok for g in rows}, reverse=True)  # IMU ok first
        key = _thesis_key(vt)
        plan = dict(_THESIS_PLAN[key]) if key is not None else {}
        if thesis:
            if key is None:
                raise JouError(where, f"trajectory {name!r}: vtheta {vt:g} is not one of the thesis's")
            missing = [s for s in plan if s not in states]
            if missing:
                raise JouError(
                    where, f"trajectory {name!r}: no groups with imu_ok = {str(missing[0]).lower()}"
                )
            states = [s for s, _ in _THESIS_PLAN[key]]
        elif key is not None and set(plan) == set(states):
            states = [s for s, _ in _THESIS_PLAN[key]]  # the thesis's order of IMU states
        segments = []
        for state in states:
            f = [g for g in rows if g.imu_ok == state and g.vx >= 0]
            b = [g for g in rows if g.imu_ok == state and g.vx < 0]
            if len(f) != 1 or len(b) != 1:
                raise JouError(
                    where,
                    f"trajectory {name!r}, imu_ok = {str(state).lower()}: expected one forward (vx >= 0) "
                    f"and one backward (vx < 0) group, found {len(f)} and {len(b)}",
                )
            f, b = f[0], b[0]
            if f.vx == 0 or b.vx == 0:
                raise JouError(where, f"trajectory {name!r}: vx must not be 0")
            for g in (f, b):
                place = f"{where}: trajectory {name!r} (vx {g.vx:g}, vtheta {g.vtheta:g}, imu_ok {str(g.imu_ok).lower()})"
                _check_truth_cov(g.cov, place)
                _check_truth_size(g.mean, g.cov, g.d0, place)
            n = max(f.n + f.n_outliers, b.n + b.n_outliers)
            if loops is None and not (thesis and state in plan) and n > MAX_LOOPS:
                raise JouError(where, f"trajectory {name!r}, imu_ok = {str(state).lower()}: n = {n} loops; "
                                      f"the simulator drives at most {MAX_LOOPS} (MAX_LOOPS); give --loops")  # fmt: skip
            if thesis and loops is None:
                bags = plan[state]
            elif loops is not None:
                bags = _split(loops)
            elif n < 1:
                raise JouError(where, f"trajectory {name!r}, imu_ok = {str(state).lower()}: n is 0, no loops")
            elif state in plan and sum(plan[state]) == n:
                bags = plan[state]
            else:
                bags = _split(n)
            segments.append(
                _Segment(state, tuple(bags), _direction_from_group(f, outliers), _direction_from_group(b, outliers))
            )
        stem = _stem(name)
        if stem in stems:
            raise JouError(where, f"trajectory names {name!r} and another give the same file name {stem!r}")
        stems.add(stem)
        out.append(_Trajectory(name, stem, _side(vt), vt, tuple(segments)))
    return out


def _model_direction(model: QuadraticModel, vx: float, vtheta: float, d: float) -> _Direction:
    mu, cov = model.side(vx).mean_cov(model.argument(vx, vtheta))  # per d0, eqs. (6.31)–(6.34); κ for a curvature model
    scale = d / model.d0  # (4.68)
    return _Direction(vx, vtheta, d, np.asarray(mu) * scale, np.asarray(cov) * scale, 0)


def _plan_from_model(
    model: QuadraticModel, loops: int | None, imu_faults: int | Mapping[str, int] | None, d: float, where: str = "truth"
) -> list[_Trajectory]:
    n = MODEL_LOOPS if loops is None else loops
    names = [name for name, _ in MODEL_TRAJECTORIES]
    if len(getattr(model, "sides", ("forward", "backward"))) < 2:  # the thesis's trajectories drive both ways
        raise JouError(where, f"the model has the {model.sides[0]} side only; the simulator drives the thesis's "
                              f"trajectories forward and backward, so its truth needs both")  # fmt: skip
    if isinstance(imu_faults, Mapping):
        unknown = [k for k in imu_faults if k not in names]
        if unknown:
            raise JouError("imu_faults", f"unknown trajectory {unknown[0]!r}; expected one of {', '.join(names)}")
        faults = {k: imu_faults.get(k, 0) for k in names}
    else:
        faults = {k: (imu_faults or 0) for k in names}
    out = []
    for name, vt in MODEL_TRAJECTORIES:
        k = faults[name]
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k <= n:
            raise JouError("imu_faults", f"{name}: expected an integer number of loops in 0 … {n}, got {k!r}")
        fwd = _model_direction(model, 0.5, vt, d)
        bwd = _model_direction(model, -0.5, -vt, d)
        for dr in (fwd, bwd):
            _check_truth_cov(dr.cov, f"{where}: trajectory {name!r} (vx {dr.vx:g}, vtheta {dr.vtheta:g})")
            _check_truth_size(dr.mean, dr.cov, dr.d, f"{where}: trajectory {name!r} (vx {dr.vx:g}, vtheta {dr.vtheta:g})")
        segments = []
        if n - k > 0:
            segments.append(_Segment(True, _split(n - k), fwd, bwd))
        if k > 0:
            segments.append(_Segment(False, _split(int(k)), fwd, bwd, encoder_in_error=True))
        out.append(_Trajectory(name, _stem(name), _side(vt), vt, tuple(segments)))
    return out


# --- drawing the errors ----------------------------------------------------------------------


def _check_truth_size(mean: NDArray[np.float64], cov: NDArray[np.float64], d: float, where: str) -> None:
    """A truth's mean error and standard deviations per leg of ``d`` m within the bounds
    :data:`MAX_TRUTH_POSITION_ERROR_PER_M` (× d) and :data:`MAX_TRUTH_HEADING_ERROR_RAD`; the
    covariance is checked first (:func:`_check_truth_cov`: finite, variances >= 0)."""
    limit_m = MAX_TRUTH_POSITION_ERROR_PER_M * abs(d)
    sd = np.sqrt(np.diag(np.asarray(cov, dtype=float)))
    checks = (("e_x", mean[0], limit_m, "m", "MAX_TRUTH_POSITION_ERROR_PER_M"), ("e_y", mean[1], limit_m, "m", "MAX_TRUTH_POSITION_ERROR_PER_M"),
              ("e_theta", mean[2], MAX_TRUTH_HEADING_ERROR_RAD, "rad", "MAX_TRUTH_HEADING_ERROR_RAD"),
              ("c_xx", sd[0], limit_m, "m", "MAX_TRUTH_POSITION_ERROR_PER_M"), ("c_yy", sd[1], limit_m, "m", "MAX_TRUTH_POSITION_ERROR_PER_M"),
              ("c_thetatheta", sd[2], MAX_TRUTH_HEADING_ERROR_RAD, "rad", "MAX_TRUTH_HEADING_ERROR_RAD"))  # fmt: skip
    for name, value, limit, unit, bound in checks:
        if not (math.isfinite(value) and abs(value) <= limit):
            what = (f"the mean error {name} = {value:g} {unit} per leg" if name.startswith("e_")
                    else f"the standard deviation of {name} = {value**2:g} is {value:g} {unit} per leg")  # fmt: skip
            raise JouError(where, f"{what}, beyond {limit:g} {unit} ({bound}{', the leg length' if unit == 'm' else ''}): "
                                  "no odometry's error; a value typed wrong?")  # fmt: skip


def _check_truth_cov(cov: NDArray[np.float64], where: str) -> None:
    """A truth's covariance must be one: finite, symmetric, variances >= 0 and positive
    semi-definite (eigenvalues >= -1e-9 of the largest, the rounding of a STATS.csv)."""
    cov = np.asarray(cov, dtype=float)
    if not np.all(np.isfinite(cov)):
        raise JouError(where, "the covariance is not finite")
    names = ("c_xx", "c_yy", "c_thetatheta")
    for i, k in enumerate(names):
        if cov[i, i] < 0:
            raise JouError(where, f"a negative variance {k} = {cov[i, i]:g}: not a covariance")
    lam = np.linalg.eigvalsh((cov + cov.T) / 2)
    if lam[0] < -1e-9 * max(abs(lam[-1]), np.finfo(float).tiny):
        raise JouError(where, f"the covariance is not positive semi-definite (eigenvalues {', '.join(f'{x:.3g}' for x in lam)}): not a covariance")


def _plan_duration_s(plan: list[_Trajectory]) -> tuple[float, float, str]:
    """Simulated recording time (s) of a plan: legs of the acceleration-limited profile and the
    standstills, as :func:`_duration_s`, without drawing anything; also its longest leg (s) and
    what that leg is (for the error naming it)."""
    total, longest, which = 0.0, 0.0, ""
    for traj in plan:
        for seg in traj.segments:
            per_loop = 0.0
            for dr in (seg.forward, seg.backward):
                vmax, d = abs(dr.vx), abs(dr.d)
                t_acc = vmax / ACCEL_M_S2
                t_move = 2 * math.sqrt(d / ACCEL_M_S2) if d < vmax * t_acc else 2 * t_acc + (d - vmax * t_acc) / vmax
                per_loop += t_move + STANDSTILL_S
                if t_move > longest:
                    longest, which = t_move, f"a leg of {traj.name} ({d:g} m at {dr.vx:g} m/s)"
            total += STANDSTILL_S * len(seg.bag_loops) + seg.loops * per_loop
    return total, longest, which


def _cov_sqrt(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """A square root L (L Lᵀ = Σ) of the nearest positive semi-definite matrix (eigenvalues ≥ 0).

    ``L = V √Λ`` from :func:`jou_lib.core.detlinalg.eigh` (the same bits on every machine); each
    eigenvector's sign, a discrete choice, is LAPACK's (``numpy.linalg.eigh``, the same on every
    machine), so a seed draws the errors it drew before the decomposition was made machine-independent.
    """
    S = (np.asarray(cov, dtype=float) + np.asarray(cov, dtype=float).T) / 2
    lam, V = _det_eigh(S)
    V = V * np.where(np.sum(V * np.linalg.eigh(S)[1], axis=0) < 0, -1.0, 1.0)
    return V * np.sqrt(np.clip(lam, 0.0, None))


@dataclass
class _Legs:
    """Per-leg arrays of one segment or bag (K legs, alternating forward and backward)."""

    vx: NDArray[np.float64]
    vtheta: NDArray[np.float64]
    d: NDArray[np.float64]
    e: NDArray[np.float64]  # (K, 3) the drawn error of the filtered odometry
    delta: NDArray[np.float64]  # (K, 3) the encoder's own error (raw = filtered ∘ se2(delta))
    is_outlier: NDArray[np.bool_]
    loop: NDArray[np.int64]  # 1-based loop number within the trajectory
    imu_ok: bool

    def take(self, sl: slice) -> _Legs:
        return _Legs(
            self.vx[sl], self.vtheta[sl], self.d[sl], self.e[sl], self.delta[sl],
            self.is_outlier[sl], self.loop[sl], self.imu_ok,
        )  # fmt: skip


def _draw_direction(rng: np.random.Generator, dist: _Direction, n: int):
    e = dist.mean + matmul(rng.standard_normal((n, 3)), _cov_sqrt(dist.cov).T)
    out = np.zeros(n, dtype=bool)
    k = min(dist.n_outliers, n)
    if k:
        idx = rng.choice(n, size=k, replace=False)
        sign = rng.choice(np.array([-1.0, 1.0]), size=k)
        sd = math.sqrt(max(dist.cov[1, 1], 0.0)) or 1e-3
        e[idx, 1] += sign * OUTLIER_SIGMAS * sd
        out[idx] = True
    turn = (dist.vtheta + STEERING_BIAS_RAD_S) * dist.d / abs(dist.vx)  # true heading change
    z = rng.standard_normal((n, 3))
    delta = np.column_stack(
        [
            math.copysign(1.0, dist.vx) * dist.d * (_ENC_SCALE + _ENC_SCALE_SD * z[:, 0]),
            _ENC_Y_SD_PER_M * dist.d * z[:, 1],
            _ENC_TURN * turn + _ENC_THETA_SD * z[:, 2],
        ]
    )
    return e, delta, out


def _draw_segment(rng: np.random.Generator, seg: _Segment, first_loop: int) -> _Legs:
    n = seg.loops
    ef, df, of = _draw_direction(rng, seg.forward, n)
    eb, db, ob = _draw_direction(rng, seg.backward, n)
    K = 2 * n

    def inter(a, b):
        out = np.empty((K,) + a.shape[1:], dtype=a.dtype)
        out[0::2], out[1::2] = a, b
        return out

    e, delta = inter(ef, eb), inter(df, db)
    if seg.encoder_in_error:  # IMU not initialised: the filtered odometry is the raw one
        e = p(compose(se2(e[:, 0], e[:, 1], e[:, 2]), se2(delta[:, 0], delta[:, 1], delta[:, 2])))
    return _Legs(
        vx=inter(np.full(n, seg.forward.vx), np.full(n, seg.backward.vx)),
        vtheta=inter(np.full(n, seg.forward.vtheta), np.full(n, seg.backward.vtheta)),
        d=inter(np.full(n, seg.forward.d), np.full(n, seg.backward.d)),
        e=e,
        delta=delta,
        is_outlier=inter(of, ob),
        loop=np.repeat(np.arange(first_loop, first_loop + n, dtype=np.int64), 2),
        imu_ok=seg.imu_ok,
    )


# --- kinematics ------------------------------------------------------------------------------


def _arc(kappa, sigma) -> NDArray[np.float64]:
    """Relative pose after a signed arc length σ (m) on a circle of curvature κ (1/m)."""
    th = kappa * sigma
    x = sigma * np.sinc(th / np.pi)  # sin θ / κ
    y = sigma * (th / 2) * np.sinc(th / (2 * np.pi)) ** 2  # (1 − cos θ) / κ
    return se2(x, y, th)


class _Bag:
    """The timeline and poses of one bag, evaluated at arbitrary times (s since the bag start)."""

    def __init__(
        self,
        legs: _Legs,
        T_L_R0: NDArray[np.float64],
        side: str,
        reflectors: Mapping[str, NDArray[np.float64]],
        physics: PhysicsParams | None = None,
        rng_physics: np.random.Generator | None = None,
        checkpoints: tuple[float, ...] = (),
        outage: ImuOutage | None = None,
    ):
        self.legs = legs
        self.physics = physics
        self.rng_physics = rng_physics
        self.checkpoints = tuple(checkpoints) if physics is not None else ()
        self.checkpoint_rows: list[tuple] = []
        K = len(legs.vx)
        vmax = np.abs(legs.vx)
        t_acc = vmax / ACCEL_M_S2
        short = legs.d < vmax * t_acc
        t_acc = np.where(short, np.sqrt(legs.d / ACCEL_M_S2), t_acc)
        self.vpeak = ACCEL_M_S2 * t_acc
        self.t_acc = t_acc
        self.t_cruise = np.where(short, 0.0, (legs.d - self.vpeak * t_acc) / self.vpeak)
        self.t_move = 2 * t_acc + self.t_cruise
        self.t_start = STANDSTILL_S + np.concatenate([[0.0], np.cumsum(self.t_move + STANDSTILL_S)[:-1]])
        self.t_stop = self.t_start + self.t_move
        # the Leica measures 1 s into each standstill: before the first start, after each stop
        self.t_leica = np.concatenate([[LEICA_DELAY_S], self.t_stop + LEICA_DELAY_S])
        self.t_end = self.t_stop[-1] + STANDSTILL_S
        self.sgn = np.sign(legs.vx)
        if physics is None:
            self.kappa = (legs.vtheta + STEERING_BIAS_RAD_S) / legs.vx  # ω = (vθ + bias)·|v|/vmax
        else:  # heading change (vθ/|vx| + b)·d, as jou_lib.models.physical
            self.kappa = (legs.vtheta / np.abs(legs.vx) + physics.turn_bias) * self.sgn
        A_end = _arc(self.kappa, self.sgn * legs.d)
        # true robot poses at the standstills (before leg k: index k; after the last: K)
        T_true = np.empty((K + 1, 3, 3))
        T_true[0] = T_L_R0
        for k in range(K):
            T_true[k + 1] = compose(T_true[k], A_end[k])
        self.T_true_stand = T_true
        # the facing triplet at the standstills, noise-free, in L (x, y, z)
        idx = list(triplet_indices(side))
        self.side = side
        self.reflectors_R = np.vstack([reflectors[s] for s in SIDES])  # reflectors 1–6 (setup.triplet_indices)
        if physics is not None:  # the facing triplet shifted rigidly: reflector 3 at the lever arm
            self.reflectors_R[idx, :2] += np.asarray(physics.lever(side)) - self.reflectors_R[idx[2], :2]
        self.triplet_R = self.reflectors_R[idx]
        self.triplets_true = _reflectors_in_L(T_true, self.triplet_R)
        poses = pose_from_triplet(self.triplets_true)  # (4.47)–(4.50)
        T_L_ref = compose(se2_inv(poses[:-1]), poses[1:])  # (4.51)
        self.odo_path = None
        if physics is None:
            e = legs.e
            T_O = compose(T_L_ref, se2(e[:, 0], e[:, 1], e[:, 2]))  # so that p(T_L⁻¹ T_O) = e, (4.54)
            self.c = p(compose(se2_inv(A_end), T_O))
        else:  # the odometry generated from the physics; e is what the method measures of it
            _, self.odo_path = odometry_paths(physics, legs.vx, legs.vtheta, legs.d, rng_physics, PHYSICS_STEPS)
            T_O = self.odo_path[:, -1]
            legs.e = p(compose(se2_inv(T_L_ref), T_O))
            self.c = None
        P_F = np.empty((K + 1, 3, 3))
        P_F[0] = np.eye(3)
        for k in range(K):
            P_F[k + 1] = compose(P_F[k], T_O[k])
        self.P_F = P_F
        if legs.imu_ok:
            dl = legs.delta
            T_R = compose(T_O, se2(dl[:, 0], dl[:, 1], dl[:, 2]))
            P_R = np.empty((K + 1, 3, 3))
            P_R[0] = np.eye(3)
            for k in range(K):
                P_R[k + 1] = compose(P_R[k], T_R[k])
            self.P_R = P_R
        self.outage = None  # (kind, t_change in s, fused and raw poses at t_change)
        self.imu_fraction = np.full(K, 1.0 if legs.imu_ok else 0.0)
        if outage is not None and legs.imu_ok:
            self._set_outage(outage, T_L_ref)

    def _set_outage(self, outage: ImuOutage, T_L_ref: NDArray[np.float64]) -> None:
        """The IMU outage of this bag: the change time, each leg's fraction with the IMU working,
        and each leg's error e as the method measures the filtered odometry written (4.54)."""
        K = len(self.legs.vx)
        k = int(math.floor(outage.at_leg))
        late = outage.kind == "late_start"
        if k >= K:  # no change in this bag
            self.outage = (outage.kind, math.inf, None, None)
            if not late:  # the IMU never fails: the bag is the one without an outage
                return
            frac = np.zeros(K)
        else:
            f = outage.at_leg - k
            t_c = self.time_at_distance(k, f * float(self.legs.d[k])) if f > 0 else float(self.t_start[k])
            (F_c, _, _), (R_c, _, _) = self._fused(np.array([t_c]))
            self.outage = (outage.kind, t_c, F_c[0], R_c[0])
            on = np.arange(K) > k if late else np.arange(K) < k
            frac = on.astype(float)
            frac[k] = 1.0 - f if late else f
        self.imu_fraction = frac
        (F0, _, _), _ = self.odometry(self.t_start)
        (F1, _, _), _ = self.odometry(self.t_stop)
        self.legs.e = p(se2_inv(T_L_ref) @ se2_inv(F0) @ F1)

    def imu_working(self, t: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether the IMU works at times t (s since the bag start)."""
        t = np.asarray(t, dtype=float)
        if self.outage is None:
            return np.full(t.shape, bool(self.legs.imu_ok))
        kind, t_c = self.outage[:2]
        return t > t_c if kind == "late_start" else t <= t_c

    def state(self, t: NDArray[np.float64]):
        """Leg index, signed speed v (m/s), signed acceleration (m/s²), distance D (m) at times t."""
        i = np.clip(np.searchsorted(self.t_start, t, side="right") - 1, 0, len(self.t_start) - 1)
        tau = np.clip(t - self.t_start[i], 0.0, self.t_move[i])
        ta, tc, vp, tm, d = self.t_acc[i], self.t_cruise[i], self.vpeak[i], self.t_move[i], self.legs.d[i]
        r = tm - tau
        ph1, ph2 = tau < ta, tau < ta + tc
        D = np.where(ph1, 0.5 * ACCEL_M_S2 * tau**2, np.where(ph2, vp * (tau - ta / 2), d - 0.5 * ACCEL_M_S2 * r**2))
        sp = np.where(ph1, ACCEL_M_S2 * tau, np.where(ph2, vp, ACCEL_M_S2 * r))
        acc = np.where(ph1, ACCEL_M_S2, np.where(ph2, 0.0, -ACCEL_M_S2))
        moving = (t > self.t_start[i]) & (t < self.t_stop[i])
        acc = np.where(moving, acc, 0.0)
        sp = np.where(moving, sp, 0.0)
        D = np.where(t <= self.t_start[i], 0.0, np.where(t >= self.t_stop[i], d, D))
        s = self.sgn[i]
        return i, s * sp, s * acc, D

    def true_pose(self, t):
        i, v, acc, D = self.state(t)
        A = _arc(self.kappa[i], self.sgn[i] * D)
        return compose(self.T_true_stand[i], A), i, v, acc

    def odometry(self, t):
        """Filtered and raw odometry (absolute 3 × 3 poses, body vx, wz) at times t.

        During an IMU outage the filtered odometry moves by the raw odometry's increments from
        the pose it had at the change (late start: the raw pose itself before the change, then
        the fused increments from there)."""
        fused, raw = self._fused(t)
        if self.outage is None or not math.isfinite(self.outage[1]):
            if self.outage is not None and self.outage[0] == "late_start":
                return raw, raw  # the IMU never starts in this bag
            return fused, raw
        kind, t_c, F_c, R_c = self.outage
        after = np.asarray(t, dtype=float) > t_c
        (P_F, vx_F, wz_F), (P_R, vx_R, wz_R) = fused, raw
        if kind == "late_start":  # raw until t_c, then the fused increments from R_c
            P = np.where(after[:, None, None], (R_c @ se2_inv(F_c)) @ P_F, P_R)
            return (P, np.where(after, vx_F, vx_R), np.where(after, wz_F, wz_R)), raw
        P = np.where(after[:, None, None], (F_c @ se2_inv(R_c)) @ P_R, P_F)  # failure
        return (P, np.where(after, vx_R, vx_F), np.where(after, wz_R, wz_F)), raw

    def _fused(self, t):
        """Filtered (IMU fused, or the raw one when the bag's IMU is not initialised) and raw
        odometry at times t, without an outage."""
        i, v, _, D = self.state(t)
        d = self.legs.d[i]
        s = D / d
        sdot = np.abs(v) / d
        if self.odo_path is None:
            w, dw = 3 * s**2 - 2 * s**3, 6 * s - 6 * s**2
            A = _arc(self.kappa[i], self.sgn[i] * D)
            c = self.c[i]
            F = compose(A, se2(w * c[:, 0], w * c[:, 1], w * c[:, 2]))
            vx_F = v + dw * sdot * c[:, 0]
            wz_F = self.kappa[i] * v + dw * sdot * c[:, 2]
        else:
            F = self._odo_at(i, s)
            vx_F = (1.0 + self.physics.scale) * v
            wz_F = self.kappa[i] * v + self.physics.drift * np.abs(v)
        P_F = compose(self.P_F[i], F)
        if not self.legs.imu_ok:
            return (P_F, vx_F, wz_F), (P_F, vx_F, wz_F)
        dl = self.legs.delta[i]
        R = compose(F, se2(s * dl[:, 0], s**2 * dl[:, 1], s * dl[:, 2]))
        P_R = compose(self.P_R[i], R)
        return (P_F, vx_F, wz_F), (P_R, vx_F + sdot * dl[:, 0], wz_F + sdot * dl[:, 2])


    def _odo_at(self, i, s):
        """Physics mode: the odometry (reset at the leg start) at driven fractions s, interpolated
        linearly in x, y, θ between the compounded steps."""
        n = PHYSICS_STEPS
        f = np.clip(s, 0.0, 1.0) * n
        j = np.minimum(np.floor(f).astype(int), n - 1)
        u = f - j
        P0, P1 = p(self.odo_path[i, j]), p(self.odo_path[i, j + 1])
        dth = np.arctan2(np.sin(P1[:, 2] - P0[:, 2]), np.cos(P1[:, 2] - P0[:, 2]))
        P = P0 + u[:, None] * np.column_stack([P1[:, :2] - P0[:, :2], dth])
        return se2(P[:, 0], P[:, 1], P[:, 2])

    def time_at_distance(self, k: int, dist: float) -> float:
        """Time (s since the bag start) at which leg k has driven ``dist`` m (0 ≤ dist ≤ d)."""
        a, ta, tc, vp, d = ACCEL_M_S2, self.t_acc[k], self.t_cruise[k], self.vpeak[k], self.legs.d[k]
        d_acc = 0.5 * a * ta**2
        if dist <= d_acc:
            tau = math.sqrt(2 * dist / a)
        elif dist <= d_acc + vp * tc:
            tau = ta + (dist - d_acc) / vp
        else:
            tau = self.t_move[k] - math.sqrt(max(2 * (d - dist) / a, 0.0))
        return float(self.t_start[k] + tau)


def _reflectors_in_L(T_L_R: NDArray[np.float64], reflectors_R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Reflector positions (…, n, 3) in L of a robot at planar poses T_L_R (…, 3, 3) on the floor."""
    xy = matmul(reflectors_R[:, :2], np.swapaxes(T_L_R[..., :2, :2], -1, -2)) + T_L_R[..., None, :2, 2]
    z = np.broadcast_to(reflectors_R[:, 2] - LEICA_HEIGHT_M, xy.shape[:-1])
    return np.concatenate([xy, z[..., None]], axis=-1)


def _se3_from_planar(T: NDArray[np.float64], z: float) -> NDArray[np.float64]:
    out = np.zeros(T.shape[:-2] + (4, 4))
    out[..., :2, :2] = T[..., :2, :2]
    out[..., :2, 3] = T[..., :2, 2]
    out[..., 2, 2] = 1.0
    out[..., 2, 3] = z
    out[..., 3, 3] = 1.0
    return out


def _quat_from_matrix(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit quaternions [qx, qy, qz, qw] (qw ≥ 0) of rotation matrices (…, 3, 3)."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    q = np.where(q[:, 3:4] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def _grid(t_end: float, rate: float, phase_ns: int) -> NDArray[np.int64]:
    """Sample times (ns since the bag start) of a topic at ``rate`` Hz within [0, t_end)."""
    n = int(math.floor((t_end - phase_ns * 1e-9) * rate))
    return phase_ns + np.round(np.arange(n) * (1e9 / rate)).astype(np.int64)


def _yaw(P):
    return np.arctan2(P[:, 1, 0], P[:, 0, 0])


def _odom_table(t0_ns, rel_ns, pose, vx, wz, child: str) -> pd.DataFrame:
    P = pose
    q = quaternion_from_yaw(_yaw(P))
    z = np.zeros(len(rel_ns))
    df = pd.DataFrame(
        {
            "stamp_ns": t0_ns + rel_ns, "time_ns": t0_ns + rel_ns,
            "x": P[:, 0, 2], "y": P[:, 1, 2], "z": z,
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
            "vx": vx, "vy": z, "vz": z, "wx": z, "wy": z, "wz": wz,
        }
    )  # fmt: skip
    df.attrs.update(frame_id="odom", child_frame_id=child)
    return df


def _bag_tables(bag: _Bag, t0_ns: int, rng: np.random.Generator, setup: Setup) -> tuple[dict, NDArray[np.int64]]:
    """All topics of one bag as tables for :func:`jou_lib.io.bags.write_bag` (the setup's topics; a role
    the setup does not record is drawn but not written, so the random streams do not depend on it);
    the Leica stamps."""
    topics = setup.topics
    t_end = bag.t_end
    tables: dict[str, tuple[str, pd.DataFrame]] = {}

    # odometries, 50 Hz, on one grid: the EKF publishes each encoder update fused, so the two
    # share their stamps (and are equal when the IMU is not initialised)
    rel = _grid(t_end, RATES_HZ["odom_filtered"], _PHASE_NS["odom"])
    filt, raw = bag.odometry(rel * 1e-9)
    tables[topics.odom_raw] = (_MSG_ODOM, _odom_table(t0_ns, rel, *raw, "base_link"))
    tables[topics.odom_filtered] = (_MSG_ODOM, _odom_table(t0_ns, rel, *filt, "base_link"))

    # IMU, 76 Hz: gyro z = true yaw rate + bias + noise; accelerations biased as in §6.2
    rel = _grid(t_end, RATES_HZ["imu"], _PHASE_NS["imu"])
    _, i, v, acc = bag.true_pose(rel * 1e-9)
    omega = bag.kappa[i] * v
    n = len(rel)
    noise = rng.standard_normal((n, 6))
    gz = omega + rng.normal(0.0, _GYRO_BIAS_SD) + _GYRO_SD * noise[:, 0]
    yaw = np.concatenate([[0.0], np.cumsum(gz[1:] * np.diff(rel) * 1e-9)])
    q = quaternion_from_yaw(yaw)
    imu = pd.DataFrame(
        {
            "stamp_ns": t0_ns + rel, "time_ns": t0_ns + rel,
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
            "wx": _GYRO_SD * noise[:, 1], "wy": _GYRO_SD * noise[:, 2], "wz": gz,
            "ax": acc + _ACC_BIAS[0] + _ACC_SD * noise[:, 3],
            "ay": v * omega + _ACC_BIAS[1] + _ACC_SD * noise[:, 4],
            "az": _G + _ACC_SD * noise[:, 5],
        }
    )  # fmt: skip
    imu.attrs.update(frame_id="imu_link")
    if bag.outage is not None:  # no IMU messages while the IMU is out
        imu = imu[bag.imu_working(rel * 1e-9)].reset_index(drop=True)
        imu.attrs.update(frame_id="imu_link")
    if len(imu):
        tables[topics.imu] = (_MSG_IMU, imu)

    # cmd_vel, 20 Hz: the measurement script's acceleration-limited command; 0 at standstill
    rel = _grid(t_end, RATES_HZ["cmd_vel"], _PHASE_NS["cmd"])
    i, v, _, _ = bag.state(rel * 1e-9)
    z = np.zeros(len(rel))
    cmd = pd.DataFrame(
        {
            "stamp_ns": t0_ns + rel, "time_ns": t0_ns + rel,
            "vx": v, "vy": z, "vz": z, "wx": z, "wy": z,
            "wz": bag.legs.vtheta[i] * np.abs(v) / np.abs(bag.legs.vx[i]),
        }
    )  # fmt: skip
    tables[topics.cmd_vel] = (_MSG_TWIST, cmd)

    # Leica: the measured facing triplet at each standstill
    tri = bag.triplets_true
    rng_m = np.linalg.norm(tri, axis=-1)
    measured = tri + leica_sigma(rng_m)[..., None] * rng.standard_normal(tri.shape)
    leica_ns = t0_ns + np.round(bag.t_leica * 1e9).astype(np.int64)
    leica = pd.DataFrame({"stamp_ns": leica_ns, "time_ns": leica_ns})
    for j in range(3):
        for a, ax in enumerate("xyz"):
            leica[f"{ax}{j + 1}"] = measured[:, j, a]
    leica.attrs.update(frame_id="leica")
    tables[setup.reference.topic] = (_MSG_POSES, leica)
    if bag.checkpoints:
        tables[TOPIC_LEICA_INTERMEDIATE] = (_MSG_POSES, _intermediate_table(bag, t0_ns))

    # Vive, 50 Hz: the tracker pose in V, distorted about the calibration pose
    T_R_tracker = setup.tracker_in_base if setup.tracker_in_base is not None else _T_R_TRACKER_DEFAULT
    rel = _grid(t_end, RATES_HZ["vive"], _PHASE_NS["vive"])
    T_true, _, _, _ = bag.true_pose(rel * 1e-9)
    T_V_T = compose(se3_inv(T_L_V), _se3_from_planar(T_true, -LEICA_HEIGHT_M), T_R_tracker)
    pos = T_V_T[:, :3, 3]
    k_cal = max(int(np.searchsorted(rel, bag.t_leica[0] * 1e9)) - 1, 0)  # right before the 1st measurement
    off = pos - pos[k_cal]
    dist = np.linalg.norm(off, axis=1)
    noise = rng.standard_normal((len(rel), 4))
    pos_m = pos + matmul(off, _VIVE_DISTORTION.T) + _VIVE_POS_SD * noise[:, :3]
    dyaw = _VIVE_YAW_PER_M * dist + _VIVE_YAW_SD * noise[:, 3]
    c, s = np.cos(dyaw), np.sin(dyaw)
    Ry = np.zeros((len(rel), 3, 3))  # about V's vertical (y) axis
    Ry[:, 0, 0], Ry[:, 0, 2], Ry[:, 1, 1], Ry[:, 2, 0], Ry[:, 2, 2] = c, s, 1.0, -s, c
    T_V_T_m = T_V_T.copy()
    T_V_T_m[:, :3, :3] = matmul(Ry, T_V_T[:, :3, :3])
    T_V_T_m[:, :3, 3] = pos_m
    q = _quat_from_matrix(T_V_T_m[:, :3, :3])
    vive = pd.DataFrame(
        {
            "stamp_ns": t0_ns + rel, "time_ns": t0_ns + rel,
            "x": pos_m[:, 0], "y": pos_m[:, 1], "z": pos_m[:, 2],
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
        }
    )  # fmt: skip
    vive.attrs.update(frame_id="vive", child_frame_id="tracker")
    tables[topics.vive] = (_MSG_POSE, vive)

    # guidance, 5 Hz: the guidance tool calibrated on the first Leica triplet, eqs. (4.37)–(4.44)
    R_T = se3_inv(T_R_tracker)
    refl_T = matmul(bag.reflectors_R, R_T[:3, :3].T) + R_T[:3, 3]
    T_L_V_hat = guidance_calibration(refl_T[list(triplet_indices(bag.side))], measured[0], T_V_T_m[k_cal])
    step = int(round(RATES_HZ["vive"] / GUIDANCE_HZ))
    sel = np.arange(0, len(rel), step)
    est = estimate_reflectors(T_L_V_hat, T_V_T_m[sel], refl_T)  # (n, 6, 3)
    g_ns = t0_ns + rel[sel] + (_PHASE_NS["guidance"] - _PHASE_NS["vive"])
    guid = pd.DataFrame({"stamp_ns": g_ns, "time_ns": g_ns})
    for j in range(est.shape[1]):
        for a, ax in enumerate("xyz"):
            guid[f"{ax}{j + 1}"] = est[:, j, a]
    guid.attrs.update(frame_id="leica")
    tables[topics.guidance] = (_MSG_POSES, guid)
    tables.pop(None, None)  # roles the setup does not record
    return tables, leica_ns


def _intermediate_table(bag: _Bag, t0_ns: int) -> pd.DataFrame:
    """Physics mode: the Leica's measurements of the facing triplet at the checkpoints of each leg.

    Each is stamped at the first odometry sample at which the leg has driven the checkpoint's
    distance, so the odometry's last message at or before it is that sample. The true errors there
    (noise-free triplets) go to ``bag.checkpoint_rows``.
    """
    odo_ns = _grid(bag.t_end, RATES_HZ["odom_filtered"], _PHASE_NS["odom"])
    stamps, which, dists = [], [], []
    for k in range(len(bag.legs.vx)):
        for c in bag.checkpoints:
            if not 0.0 < c < bag.legs.d[k]:
                continue
            j = int(np.searchsorted(odo_ns, bag.time_at_distance(k, c) * 1e9, side="left"))
            stamps.append(int(odo_ns[j]))
            which.append(k)
            dists.append(c)
    rel = np.array(stamps, dtype=np.int64)
    k_of = np.array(which, dtype=np.int64)
    T_true, _, _, _ = bag.true_pose(rel * 1e-9)
    tri = _reflectors_in_L(T_true, bag.triplet_R)
    measured = tri + leica_sigma(np.linalg.norm(tri, axis=-1))[..., None] * bag.rng_physics.standard_normal(tri.shape)
    (P_F, _, _), _ = bag.odometry(rel * 1e-9)
    F = compose(se2_inv(bag.P_F[k_of]), P_F)  # the filtered odometry reset at the leg start
    _, _, _, D = bag.state(rel * 1e-9)
    T_ref = compose(se2_inv(pose_from_triplet(bag.triplets_true[k_of])), pose_from_triplet(tri))
    e = p(compose(se2_inv(T_ref), F))
    bag.checkpoint_rows = [(int(k), float(c), float(dd), int(t0_ns + t), *map(float, ee))
                           for k, c, dd, t, ee in zip(k_of, dists, D, rel, e)]  # fmt: skip
    ns = t0_ns + rel
    df = pd.DataFrame({"stamp_ns": ns, "time_ns": ns})
    for j in range(3):
        for a, ax in enumerate("xyz"):
            df[f"{ax}{j + 1}"] = measured[:, j, a]
    df.attrs.update(frame_id="leica")
    return df


def _plan_from_physics(loops: int | None, d: float) -> list[_Trajectory]:
    """The five trajectories of :data:`MODEL_TRAJECTORIES`, IMU ok; errors come from the physics."""
    n = MODEL_LOOPS if loops is None else loops
    zero = np.zeros(3), np.zeros((3, 3))
    out = []
    for name, vt in MODEL_TRAJECTORIES:
        fwd = _Direction(0.5, vt, d, *zero, 0)
        bwd = _Direction(-0.5, -vt, d, *zero, 0)
        out.append(_Trajectory(name, _stem(name), _side(vt), vt, (_Segment(True, _split(n), fwd, bwd),)))
    return out


def _check_physics(physics) -> None:
    if not isinstance(physics, PhysicsParams):
        raise JouError("physics", f"expected jou_lib.models.physical.PhysicsParams, got {type(physics).__name__}")
    vals = [v for f in physics.__dataclass_fields__ for v in np.ravel(getattr(physics, f))]
    if not all(math.isfinite(float(v)) for v in vals):
        raise JouError("physics", "every parameter must be finite")
    for k in ("q_long", "q_lat", "q_theta", "r_x", "r_y", "r_theta"):
        if getattr(physics, k) < 0:
            raise JouError(f"physics: {k}", "a variance must be >= 0")
    if physics.r_x or physics.r_y or physics.r_theta:
        raise JouError("physics: r_x, r_y, r_theta", "the simulator has no readout noise; set them to 0")
    if not -0.5 < physics.scale < 0.5:
        raise JouError("physics: scale", f"must lie in (-0.5, 0.5), got {physics.scale}")


# --- the entry point -------------------------------------------------------------------------


def _load_truth(truth):
    """(kind, path, content): kind 'default', 'stats' or 'model'."""
    if truth is None:
        path = PUBLISHED_STATISTICS
        if not path.is_file():
            raise JouError(str(path), "the thesis's published statistics are missing; pass a truth file")
        return "default", path, read_stats(path)
    path = require_regular_file(truth)  # a device (/dev/zero) is refused, not read forever
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return "stats", path, read_stats(path)
    if suffix in (".yaml", ".yml"):
        return "model", path, read_model(path)
    raise JouError(str(path), "a truth must be a STATS.csv (.csv) or a MODEL.yaml (.yaml, .yml)")


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return str(v)


def simulate_uncertainty(
    out_dir: str | os.PathLike,
    seed: int = 0,
    truth: str | os.PathLike | None = None,
    loops: int | None = None,
    imu_faults: int | Mapping[str, int] | None = None,
    outliers: bool = True,
    compression: str | None = None,
    progress: bool = False,
    physics: PhysicsParams | None = None,
    checkpoints: tuple[float, ...] = CHECKPOINTS_M,
    imu_outage: ImuOutage | None = None,
    setup: Setup | str | os.PathLike | None = None,
) -> SimulationResult:
    """Simulate experiment 3 (§6.4): bags, baglists and the ground truth into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Output folder; created, or files in it replaced one by one if it exists.
    seed : int
        Seed of the numpy Generator: the same seed gives byte-identical output.
    truth : path or None
        The error distribution per group. None: the thesis's published statistics
        (:data:`PUBLISHED_STATISTICS`) with the thesis's loop counts, IMU states and bag breaks
        (§6.4.3). A ``STATS.csv``: one normal distribution per group, loops per
        (trajectory, IMU state) = max over the directions of ``n + n_outliers``, the IMU states
        of one trajectory driven consecutively (IMU ok first, unless the trajectory is one of
        the thesis's with both states, then in the thesis's order). A ``MODEL.yaml``: mean and
        covariance quadratic in vθ per d0, scaled by d / d0 (4.68), for the five trajectories
        of :data:`MODEL_TRAJECTORIES` with :data:`MODEL_LOOPS` loops each, IMU always ok unless
        ``imu_faults``.
    loops : int, optional
        Loops of every (trajectory, IMU state) segment, overriding the counts above.
    imu_faults : int or mapping, optional
        MODEL.yaml truth only: the number of loops at the end of every trajectory (or of the
        named ones, ``{name: loops}``) driven after a reboot with the IMU not initialised. Their
        error is the model's composed with the encoder error, ``e = p(se2(e_model) se2(δ))``,
        for both odometries (then equal).
    outliers : bool
        Inject each group's ``n_outliers`` removed outliers (STATS truths) as gross errors,
        :data:`OUTLIER_SIGMAS` σ off in e_y, flagged in ``truth_legs.csv``.
    compression : str, optional
        Bag compression, passed to :func:`jou_lib.io.bags.write_bag`.
    progress : bool
        Show a progress bar (tqdm) over the bags.
    physics : PhysicsParams, optional
        Physics mode (module docstring): the odometry is generated from these parameters for the
        five trajectories of :data:`MODEL_TRAJECTORIES` (``loops`` each, default
        :data:`MODEL_LOOPS`), IMU always ok; ``truth`` must be None and ``truth.yaml`` holds the
        parameters (:func:`jou_lib.io.formats.write_physical_model`).
    checkpoints : tuple of float
        Physics mode: driven distances (m) at which the Leica also measures during each leg
        (:data:`TOPIC_LEICA_INTERMEDIATE`); ``()`` for none.
    imu_outage : ImuOutage, optional
        An IMU that starts late or fails within every bag driven with the IMU initialised
        (module docstring); not with ``physics``. ``truth_legs.csv`` then has the extra last
        column ``imu_fraction``. (``imu_faults`` instead adds whole loops with the IMU not
        initialised after a reboot.)
    setup : Setup or path, optional
        The recording setup the bags are written for (default: the thesis's Jackal): its topics
        (a role it does not record is not written), its reflector layout (both sides: the Leica
        stands on the side the robot turns to) and its leg length (the driven distance of a leg
        with a MODEL.yaml truth or in physics mode; a STATS.csv truth must have the same d0). It
        must have a ``triplets`` reference: the truth is per stop-to-stop leg, which ``distance``
        legs over a continuous ``pose`` reference would cut elsewhere.

    Returns
    -------
    SimulationResult

    Raises
    ------
    JouError
        A missing or invalid truth file (a covariance that is not one: a negative variance, not
        positive semi-definite; an error per leg beyond :data:`MAX_TRUTH_POSITION_ERROR_PER_M` × d or
        :data:`MAX_TRUTH_HEADING_ERROR_RAD`), ``loops`` outside 1 … :data:`MAX_LOOPS`, a simulation longer
        than :data:`MAX_RECORDING_H`, invalid ``imu_faults``, an unusable ``out_dir`` or one
        where the truth file would be overwritten.
    """
    from ..io.bags import write_bag  # only the bag module imports rosbags

    setup = as_setup(setup)
    if not isinstance(setup.reference, TripletReference):
        raise JouError(setup.where("reference.kind"), "the simulator of experiment 3 writes Leica triplets measured at the stops, its truth per "
                       "stop-to-stop leg: it needs a 'triplets' reference (pose references are read, not simulated)")
    missing = [s for s in SIDES if s not in setup.reference.reflectors]
    if missing:
        raise JouError(setup.where(f"reference.reflectors.{missing[0]}"), "the simulator needs both triplets (the Leica stands on the side the robot turns to)")
    d_leg = setup.d0
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise JouError("seed", f"must be an integer >= 0, got {seed!r}")
    if loops is not None and (isinstance(loops, bool) or not isinstance(loops, (int, np.integer)) or loops < 1):
        raise JouError("loops", f"must be an integer >= 1, got {loops!r}")
    if loops is not None and loops > MAX_LOOPS:
        raise JouError("loops", f"at most {MAX_LOOPS} loops per trajectory and IMU state (MAX_LOOPS), got {loops}")
    out = check_output(out_dir, folder=True)
    if physics is not None:
        if truth is not None:
            raise JouError("physics", "give either a truth file or physics parameters, not both")
        if imu_faults is not None:
            raise JouError("imu_faults", "not with physics parameters (the IMU is always initialised there)")
        if imu_outage is not None:
            raise JouError("imu_outage", "not with physics parameters (the IMU is always initialised there)")
        _check_physics(physics)
        checkpoints = tuple(float(c) for c in checkpoints)
        if any(not (math.isfinite(c) and c > 0) for c in checkpoints):
            raise JouError("checkpoints", f"distances must be > 0 m, got {checkpoints}")
        kind, truth_path, content = "physics", None, physics
        plan = _plan_from_physics(loops, d_leg)
    else:
        kind, truth_path, content = _load_truth(truth)
    if imu_outage is not None and not isinstance(imu_outage, ImuOutage):
        raise JouError("imu_outage", f"expected jou_lib.simulate.uncertainty.ImuOutage, got {type(imu_outage).__name__}")
    if imu_faults is not None and kind != "model":
        raise JouError("imu_faults", "only with a MODEL.yaml truth; a STATS truth gives the IMU state per group")
    if kind == "model":
        plan = _plan_from_model(content, loops, imu_faults, d_leg, str(truth_path))
    elif kind != "physics":
        plan = _plan_from_stats(content, str(truth_path), loops, outliers, thesis=kind == "default")
        other = sorted({g.d0 for g in content if g.d0 != d_leg})
        if other:
            raise JouError(str(truth_path), f"the truth's d0 ({', '.join(f'{v:g}' for v in other)} m) is not the setup's leg length ({d_leg:g} m)")

    total_s, longest_s, which = _plan_duration_s(plan)
    hours = total_s / 3600
    if not hours <= MAX_RECORDING_H:
        raise JouError(str(truth_path) if truth_path is not None else "loops",
                       f"the simulation would record {hours:.3g} h of bags (about {hours * 0.55:.3g} GB); the limit is "
                       f"{MAX_RECORDING_H:g} h (MAX_RECORDING_H): fewer loops, or legs that are not so slow or long")  # fmt: skip
    if not longest_s <= MAX_LEG_S:
        raise JouError(str(truth_path) if truth_path is not None else "legs.length",
                       f"{which} would last {longest_s / 3600:.3g} h; the limit is {MAX_LEG_S / 3600:g} h per leg (MAX_LEG_S)")  # fmt: skip
    tmp, made = None, missing_folders(out.parent)
    try:
        with deferred_interrupts():  # the folder is known to the handler below before a signal is taken
            tmp = make_temporary_folder(out)
        truth_name = "truth.yaml" if kind in ("model", "physics") else "truth.csv"
        if kind == "physics":
            write_physical_model(physics, tmp / truth_name, d0=d_leg,
                                 comment="simulated experiment 3, physics mode: the parameters the odometry was generated from")  # fmt: skip
        else:
            shutil.copyfile(truth_path, tmp / truth_name)
        jobs = []  # (trajectory index, trajectory, bag number, legs, t0_ns)
        for ti, traj in enumerate(plan):
            rng_plan = np.random.default_rng(np.random.SeedSequence([int(seed), ti, 0]))
            t0 = _EPOCH_NS + ti * 86_400 * 1_000_000_000
            first_loop, bag_no, prev_state = 1, 0, None
            for seg in traj.segments:
                legs = _draw_segment(rng_plan, seg, first_loop)
                first_loop += seg.loops
                at = 0
                for nl in seg.bag_loops:
                    if prev_state is not None:
                        t0 += (_REBOOT_S if prev_state != seg.imu_ok else _BREAK_S) * 1_000_000_000
                    prev_state = seg.imu_ok
                    bag_no += 1
                    bl = legs.take(slice(2 * at, 2 * (at + nl)))
                    at += nl
                    jobs.append((ti, traj, bag_no, bl, t0))
                    # bag duration, rounded up to whole seconds (the next bag starts after a break)
                    t0 += int(math.ceil(_duration_s(bl))) * 1_000_000_000
        planned = [f"{traj.stem}_{bag_no}.bag" for _, traj, bag_no, _, _ in jobs] + [f"{t.stem}.baglist" for t in plan]
        refuse_inputs([out / n for n in [truth_name, "truth_legs.csv", "truth_checkpoints.csv", *planned]], [truth_path])
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(jobs), unit="bag", desc="simulate uncertainty")
        rows, bag_paths, baglist_paths, cp_rows = [], [], [], []
        listing: dict[int, list[tuple[str, int, str]]] = {}
        for ti, traj, bag_no, bl, t0 in jobs:
            rng = np.random.default_rng(np.random.SeedSequence([int(seed), ti, bag_no]))
            T_L_R0 = _placement(rng, traj.side, d_leg)
            if kind == "physics":
                rng_phys = np.random.default_rng(np.random.SeedSequence([int(seed), ti, bag_no, 1]))
                bag = _Bag(bl, T_L_R0, traj.side, setup.reference.reflectors, physics, rng_phys, checkpoints)
            else:
                bag = _Bag(bl, T_L_R0, traj.side, setup.reference.reflectors, outage=imu_outage)
            tables, leica_ns = _bag_tables(bag, t0, rng, setup)
            name = f"{traj.stem}_{bag_no}.bag"
            write_bag(tmp / name, tables, compression=compression)
            bag_paths.append(name)
            state = "initialised" if bl.imu_ok else "NOT initialised"
            if bag.outage is not None:
                when = f"{imu_outage.at_leg:g} legs into the bag" if math.isfinite(bag.outage[1]) else "never in this bag"
                state = f"starts late: out until {when}" if imu_outage.kind == "late_start" else f"initialised, fails {when}"
            listing.setdefault(ti, []).append((name, len(bl.vx) // 2, state))
            for k in range(len(bl.vx)):
                frac = float(bag.imu_fraction[k])
                rows.append(
                    (
                        traj.name, name, int(bl.loop[k]), "forward" if bl.vx[k] >= 0 else "backward",
                        float(bl.vx[k]), float(bl.vtheta[k]), bl.imu_ok and frac == 1.0, bool(bl.is_outlier[k]),
                        *(float(x) for x in bl.e[k]), float(bl.d[k]), int(leica_ns[k]), int(leica_ns[k + 1]),
                    )
                    + ((frac,) if imu_outage is not None else ())
                )  # fmt: skip
            for k, c, dist, stamp, *e in bag.checkpoint_rows:
                cp_rows.append((traj.name, name, int(bl.loop[k]), "forward" if bl.vx[k] >= 0 else "backward",
                                float(bl.vx[k]), float(bl.vtheta[k]), c, dist, stamp, *e))  # fmt: skip
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        for ti, traj in enumerate(plan):
            name = f"{traj.stem}.baglist"
            lines = [
                f"# simulated experiment 3 (jou_lib.simulate.uncertainty), seed {int(seed)}, "
                f"truth {truth_name}, legs in truth_legs.csv",
                f"# forward (vx, vtheta) = ({traj.segments[0].forward.vx:+g}, {traj.vtheta:+g}), "
                f"backward ({traj.segments[0].backward.vx:+g}, {traj.segments[0].backward.vtheta:+g})",
                f'{traj.side} "{traj.name}"',
            ]
            for bag_name, nl, state in listing[ti]:
                lines.append(f"# {bag_name}: IMU {state}")
                lines.append(f"{bag_name} {nl}")
            (tmp / name).write_text("\n".join(lines) + "\n", encoding="utf-8")
            baglist_paths.append(name)
        with open(tmp / "truth_legs.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(TRUTH_LEGS_COLUMNS + (("imu_fraction",) if imu_outage is not None else ()))
            for r in rows:
                w.writerow([_fmt(v) for v in r])
        names = [truth_name, "truth_legs.csv", *baglist_paths, *bag_paths]
        if kind == "physics":
            with open(tmp / "truth_checkpoints.csv", "w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh, lineterminator="\n")
                w.writerow(TRUTH_CHECKPOINT_COLUMNS)
                for r in cp_rows:
                    w.writerow([_fmt(v) for v in r])
            names.append("truth_checkpoints.csv")
        publish_folder(tmp, out, names)
    except BaseException as err:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        remove_empty_folders(made)
        if isinstance(err, JouError) and tmp is not None:
            raise relocated(err, tmp, out) from err
        raise
    return SimulationResult(
        out_dir=out,
        bags=tuple(out / n for n in bag_paths),
        baglists=tuple(out / n for n in baglist_paths),
        truth=out / truth_name,
        truth_legs=out / "truth_legs.csv",
        seed=int(seed),
        n_legs=len(rows),
        truth_checkpoints=out / "truth_checkpoints.csv" if kind == "physics" else None,
    )


def _duration_s(legs: _Legs) -> float:
    vmax = np.abs(legs.vx)
    t_acc = vmax / ACCEL_M_S2
    short = legs.d < vmax * t_acc
    t_move = np.where(short, 2 * np.sqrt(legs.d / ACCEL_M_S2), 2 * t_acc + (legs.d - vmax * t_acc) / vmax)
    return float(STANDSTILL_S + np.sum(t_move + STANDSTILL_S))


def _placement(rng: np.random.Generator, side: str, d: float) -> NDArray[np.float64]:
    """Start pose of the robot in L for a bag: the Leica (L's origin) on the facing side, 3 m away
    from the middle of the forward leg (of length ``d``)."""
    sg = 1.0 if side == "LEFT" else -1.0
    psi = HEADING_IN_L_RAD + rng.normal(0.0, 0.01)
    c, s = math.cos(psi), math.sin(psi)
    off = np.array([d / 2, sg * LEICA_DISTANCE_M])  # the Leica in the start frame
    xy = -np.array([c * off[0] - s * off[1], s * off[0] + c * off[1]]) + rng.normal(0.0, 0.02, 2)
    return se2(xy[0], xy[1], psi)
