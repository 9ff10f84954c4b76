"""The robot and its recording setup: topic names, rates and the retroreflector layout.

The thesis gives the robot's topics (SPEC §2) but not the topics and types of the Vive pose,
the guidance tool's estimates and the Leica measurements; the choices made here are
documented in ``data/README.md``. Positions are in m, in the robot frame R (base_link: x
forward, y left, z up, origin at the centre of rotation on the floor).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "TOPIC_ODOM_RAW",
    "TOPIC_ODOM_FILTERED",
    "TOPIC_IMU",
    "TOPIC_CMD_VEL",
    "TOPIC_SET_POSE",
    "TOPIC_VIVE",
    "TOPIC_GUIDANCE",
    "TOPIC_LEICA",
    "RATES_HZ",
    "REFLECTORS_R",
    "T_R_TRACKER",
    "triplet_indices",
    "LEG_LENGTH_M",
]

TOPIC_ODOM_RAW = "/jackal_velocity_controller/odom"  # nav_msgs/Odometry, ≈ 50 Hz
TOPIC_ODOM_FILTERED = "/odometry/filtered"  # nav_msgs/Odometry, ≈ 50 Hz (robot_pose_ekf)
TOPIC_IMU = "/imu/data"  # sensor_msgs/Imu, ≈ 76 Hz
TOPIC_CMD_VEL = "/cmd_vel"  # geometry_msgs/Twist (unstamped), as commanded
TOPIC_SET_POSE = "/set_pose"  # once, at the start of a measurement
TOPIC_VIVE = "/vive/pose"  # geometry_msgs/PoseStamped: T_V_T, the tracker's pose in the Vive frame
TOPIC_GUIDANCE = "/guidance/reflectors"  # geometry_msgs/PoseArray: r̂_1L … r̂_6L (4.44), frame 'leica'
TOPIC_LEICA = "/leica/reflectors"  # geometry_msgs/PoseArray: the measured triplet r_iL, frame 'leica'

RATES_HZ = {TOPIC_ODOM_RAW: 50.0, TOPIC_ODOM_FILTERED: 50.0, TOPIC_IMU: 76.0, TOPIC_CMD_VEL: 20.0, TOPIC_VIVE: 50.0}

#: The six retroreflectors in the robot frame R (m): 1–3 on the left side, 4–6 on the right.
#: In each triplet the first two lie along the robot's x axis (front, rear), so the vector from
#: the second to the first is the robot's heading (4.49); the third gives the position (4.47):
#: it is *not* at the centre of rotation, which is the lever arm the validation studies.
REFLECTORS_R = np.array(
    [
        [0.20, 0.22, 0.30],  # 1 left front
        [-0.20, 0.22, 0.30],  # 2 left rear
        [-0.10, 0.22, 0.36],  # 3 left top
        [0.20, -0.22, 0.30],  # 4 right front
        [-0.20, -0.22, 0.30],  # 5 right rear
        [-0.10, -0.22, 0.36],  # 6 right top
    ]
)

#: Pose of the Vive tracker frame T in the robot frame R (on a mast above the centre).
T_R_TRACKER = np.array([[1.0, 0, 0, 0.0], [0, 1.0, 0, 0.0], [0, 0, 1.0, 0.45], [0, 0, 0, 1.0]])

#: Length of the legs of experiment 3 (m): d0 of the model.
LEG_LENGTH_M = 3.0


def triplet_indices(side: str) -> tuple[int, int, int]:
    """Zero-based indices into :data:`REFLECTORS_R` of the triplet on ``'LEFT'`` or ``'RIGHT'``."""
    s = side.upper()
    if s == "LEFT":
        return (0, 1, 2)
    if s == "RIGHT":
        return (3, 4, 5)
    raise ValueError(f"side must be LEFT or RIGHT, got {side!r}")
