"""The topics of one bag as tables for the bag writer: odometries, IMU, cmd_vel, the Leica's triplets
(and, in physics mode, its measurements during the legs), the Vive and the guidance tool.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ...io.setup import Setup, triplet_indices
from ..rates import RATES_HZ
from ...core.detlinalg import matmul
from ...core.geometry import (
    compose,
    estimate_reflectors,
    guidance_calibration,
    p,
    pose_from_triplet,
    quaternion_from_yaw,
    se2_inv,
    se3_inv,
)
from .motion import _Bag, _reflectors_in_L
from .parameters import (
    GUIDANCE_HZ, LEICA_HEIGHT_M, TOPIC_LEICA_INTERMEDIATE, T_L_V, _ACC_BIAS, _ACC_SD, _G, _GYRO_BIAS_SD, _GYRO_SD,
    _MSG_IMU, _MSG_ODOM, _MSG_POSE, _MSG_POSES, _MSG_TWIST, _PHASE_NS, _T_R_TRACKER_DEFAULT, _VIVE_DISTORTION,
    _VIVE_POS_SD, _VIVE_YAW_PER_M, _VIVE_YAW_SD, leica_sigma,
)  # fmt: skip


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
