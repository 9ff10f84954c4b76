"""Synthetic recordings of a car-like robot (a bicycle model) against a pose reference, written as real
ROS1 bags (:func:`jou_lib.io.bags.write_bag`), with every answer known.

A :class:`CarDrive` is a plan of segments ``(speed m/s, steering-wheel angle rad, duration s)`` joined
by linear ramps. The car's true road-wheel angle is ``δ = s/F_true − o_true`` and its true speed the
plan's; its true pose (the rear axle's centre, base_link) follows ``θ̇ = v tan δ / L`` integrated on a
1 ms grid (:func:`synth_robot.integrate`: trapezoid in θ, midpoint heading in x, y). Its odometry is
what a car's computer integrates from what it reads: the speed ``v/σ_true`` (a speed sensor that reads
low by σ) and the road-wheel angle ``s/F_nom − o_nom`` with the nominal steering factor and offset,
integrated the same way on the same grid and sampled at ``odom_hz`` (nav_msgs/Odometry).

The reference is a geometry_msgs/PoseStamped (``pose_hz``, 10 Hz by default: a dual-antenna RTK
receiver) of the body ``W · T_base · B`` with Gaussian jitter, on the odometry's clock. The CSV of
:meth:`CarRecording.write_csv` holds the readings (time, speed, steering) at ``odom_hz`` for
``jou import steering``.

The truth the tests compare with is this module's: the true steering factor ``F_true``, offset
``o_true`` and speed scale ``σ_true`` — jou should find ``σ = σ_true``, ``k = F_nom/F_true``,
``δ₀ = o_true/k − o_nom`` (:mod:`jou_lib.models.bicycle` (B2)) — and the true pose.

**Slip.** With ``slip_true`` (rad per m/s²) the car's rear axle slips: base_link's velocity points
outward of the turn by the sideslip angle ``β = slip_true · a_y`` (``a_y = v ω`` the lateral
acceleration), i.e. its lateral velocity is ``v_y = −slip_true · v · a_y = −slip_true · v² ω``; the yaw
rate stays the kinematic ``v tan δ / L`` (a neutral-steer car, equal slip angles at both axles). The
odometry, which integrates speed and steering, knows nothing of it: jou should find the slip
coefficient ``slip_true`` (:mod:`jou_lib.models.bicycle` (B3)).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from jou_lib.core.geometry import p, quaternion_from_yaw, se2
from jou_lib.io.bags import write_bag
from synth_robot import NS, T0, _odometry_table, integrate

DT = 1e-3
ODOM_TOPIC = "/odom"
POSE_TOPIC = "/gnss/pose"
ACKERMANN_TOPIC = "/vehicle/drive"


@dataclass(frozen=True)
class CarDrive:
    """Segments ``(v, s, duration)`` (m/s, steering-wheel rad, s), each reached by a linear ramp of ``ramp_s``."""

    segments: tuple[tuple[float, float, float], ...]
    ramp_s: float = 1.0

    @property
    def duration(self) -> float:
        return float(sum(d for *_, d in self.segments))

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        kt, kv, ks = [0.0], [0.0], [0.0]
        start = 0.0
        for v, s, d in self.segments:
            r = min(self.ramp_s, d)
            kt += [start + r, start + d]
            kv += [v, v]
            ks += [s, s]
            start += d
        return np.interp(t, kt, kv), np.interp(t, kt, ks)


def lap(v: float = 8.0, factor: float = 16.0, k: int = 0, spread: float = 0.0) -> CarDrive:
    """A lap with turns both ways at three steering angles, straights between (the order and the
    speed vary with ``k``); the steering-wheel angles are for a road-wheel angle of about ±0.05 … 0.15 rad.
    With ``spread`` the turns are driven at ``v (1 − spread)``, ``v`` and ``v (1 + spread)`` in turn
    (a lap whose lateral acceleration varies independently of its yaw rate: what tells a slip from a lever arm)."""
    v = v * (1 + 0.1 * (k % 3))
    turns = [0.06, -0.10, 0.15, -0.06, 0.10, -0.15]
    turns = turns[k % 3:] + turns[:k % 3]
    segs = [(0.0, 0.0, 2.0), (v, 0.0, 40.0 / v)]
    for j, d in enumerate(turns):
        vj = v * (1 + spread * (j % 3 - 1))
        segs += [(vj, d * factor, 60.0 / vj), (vj, 0.0, 30.0 / vj)]
    segs += [(0.0, 0.0, 3.0)]
    return CarDrive(tuple(segs))


@dataclass
class CarRecording:
    t: np.ndarray  # s, the 1 ms grid
    base: np.ndarray  # (n, 3) the true rear-axle pose
    odo: np.ndarray  # (n, 3) the odometry's pose
    speed_read: np.ndarray  # (n,) the speed the car reads (m/s)
    steering: np.ndarray  # (n,) the steering-wheel angle (rad)
    odom: pd.DataFrame
    pose: pd.DataFrame
    odom_hz: float

    def write(self, path: str | Path) -> Path:
        path = Path(path)
        write_bag(path, {ODOM_TOPIC: ("nav_msgs/msg/Odometry", self.odom), POSE_TOPIC: ("geometry_msgs/msg/PoseStamped", self.pose)})
        return path

    def write_pose_bag(self, path: str | Path) -> Path:
        """The reference alone (for an import that adds the odometry)."""
        path = Path(path)
        write_bag(path, {POSE_TOPIC: ("geometry_msgs/msg/PoseStamped", self.pose)})
        return path

    def write_ackermann_bag(self, path: str | Path, topic: str = ACKERMANN_TOPIC) -> Path:
        """The readings as ackermann_msgs/AckermannDriveStamped (``drive.speed``; ``drive.steering_angle``
        the steering reading as logged) and the reference, in one bag."""
        r = self.readings()
        ns = T0 + np.round((r["time"].to_numpy() - T0 / NS) * NS).astype(np.int64)
        z = np.zeros(len(r))
        drive = pd.DataFrame({"stamp_ns": ns, "steering_angle": r["steering"], "steering_angle_velocity": z, "speed": r["speed"],
                              "acceleration": z, "jerk": z})  # fmt: skip
        path = Path(path)
        write_bag(path, {topic: ("ackermann_msgs/msg/AckermannDriveStamped", drive), POSE_TOPIC: ("geometry_msgs/msg/PoseStamped", self.pose)})
        return path

    def readings(self) -> pd.DataFrame:
        """time (s, the odometry's clock), speed (m/s), steering (rad) at ``odom_hz``."""
        to = np.arange(0.0, self.t[-1] + 1e-9, 1 / self.odom_hz)
        return pd.DataFrame({"time": T0 / NS + to, "speed": np.interp(to, self.t, self.speed_read),
                             "steering": np.interp(to, self.t, self.steering)})  # fmt: skip

    def write_csv(self, path: str | Path) -> Path:
        path = Path(path)
        self.readings().to_csv(path, index=False, float_format="%.9f")
        return path

    def truth_at(self, stamp_ns: np.ndarray) -> np.ndarray:
        """The true base_link pose (n, 3) at odometry-clock stamps."""
        ts = (np.asarray(stamp_ns, float) - T0) / NS
        return np.column_stack([np.interp(ts, self.t, self.base[:, k]) for k in range(3)])


def integrate_slipping(t: np.ndarray, v: np.ndarray, w: np.ndarray, slip: float) -> np.ndarray:
    """:func:`synth_robot.integrate` with a lateral velocity ``v_y = −slip · v² ω`` of base_link
    (module docstring): each step's lateral displacement at the midpoint heading beside its travel."""
    if not slip:
        return integrate(t, v, w)
    P = integrate(t, v, w)
    vy = -slip * v**2 * w
    th_mid = 0.5 * (P[1:, 2] + P[:-1, 2])
    dl = 0.5 * (vy[1:] + vy[:-1]) * np.diff(t)
    P[:, 0] += np.concatenate([[0.0], np.cumsum(-dl * np.sin(th_mid))])
    P[:, 1] += np.concatenate([[0.0], np.cumsum(dl * np.cos(th_mid))])
    return P


def record_car(drive: CarDrive, *, wheelbase: float, factor_true: float, offset_true: float, speed_scale_true: float,
               factor_nom: float, offset_nom: float = 0.0, odom_hz: float = 50.0, pose_hz: float = 10.0,
               jitter_m: float = 0.0, jitter_rad: float = 0.0, body=(1.2, 0.0, 0.0), world=(30.0, -12.0, 0.7),
               seed: int = 0, slip_true: float = 0.0) -> CarRecording:  # fmt: skip
    """Integrate ``drive`` into the true pose and the car's own odometry (module docstring)."""
    t = np.arange(0.0, drive.duration + DT / 2, DT)
    v, s = drive.at(t)
    base = integrate_slipping(t, v, v * np.tan(s / factor_true - offset_true) / wheelbase, slip_true)
    v_read = v / speed_scale_true
    odo = integrate(t, v_read, v_read * np.tan(s / factor_nom - offset_nom) / wheelbase)
    to = np.arange(0.0, t[-1] + 1e-9, 1 / odom_hz)
    odom = _odometry_table(to, np.column_stack([np.interp(to, t, odo[:, k]) for k in range(3)]))
    rng = np.random.default_rng(seed)
    tm = np.arange(0.0, t[-1] + 1e-9, 1 / pose_hz)
    P = np.column_stack([np.interp(tm, t, base[:, k]) for k in range(3)])
    B = p(se2(*world) @ se2(P[:, 0], P[:, 1], P[:, 2]) @ se2(*body))
    if jitter_m:
        B[:, :2] += rng.normal(0.0, jitter_m, (len(B), 2))
    if jitter_rad:
        B[:, 2] += rng.normal(0.0, jitter_rad, len(B))
    q = quaternion_from_yaw(B[:, 2])
    ns = T0 + np.round(tm * NS).astype(np.int64)
    pose = pd.DataFrame({"stamp_ns": ns, "time_ns": ns, "x": B[:, 0], "y": B[:, 1], "z": 0.0, "qx": q[:, 0], "qy": q[:, 1],
                         "qz": q[:, 2], "qw": q[:, 3]})  # fmt: skip
    pose.attrs.update(frame_id="map")
    return CarRecording(t, base, odo, v_read, s, odom, pose, odom_hz)


def car_setup(wheelbase: float, factor: float, offset: float = 0.0, length: float = 10.0, body=(1.2, 0.0, 0.0), **kin) -> dict:
    """A setup (as a dict) for these recordings: /odom, the pose topic with the body and the clock
    stated, ``length`` m legs, measured groups, and the car's nominal kinematics."""
    return {
        "name": "car",
        "topics": {"odom_filtered": ODOM_TOPIC},
        "reference": {"kind": "pose", "topic": POSE_TOPIC, "body_in_base": list(body), "clock_offset": 0.0, "clock_rate": 1.0},
        "legs": {"split": "distance", "length": length},
        "groups": {"by": "measured", "vx_edges": [0.5, 20.0], "vtheta_edges": [-1.0, -0.02, 0.02, 1.0]},
        "kinematics": {"type": "car-like", "wheelbase": wheelbase, "steering_factor": factor, "steering_offset": offset, **kin},
    }
