"""The experiment's parameters: topics, columns, the motion and the Leica's placement, the limits of
a simulation, the thesis's runs, the sensors' simulated errors, the Leica's noise and the IMU outage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ...errors import JouError

__all__ = [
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
PUBLISHED_STATISTICS = Path(__file__).resolve().parents[3] / "data" / "thesis" / "published_statistics.csv"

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
