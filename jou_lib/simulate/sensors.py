"""Simulator of experiment 1, the characteristics of the proprioceptive sensors (thesis §6.2).

The robot is driven by hand around a lecture hall (≈ 10 m × 7 m) in closed loops — 1 loop and
5 loops — and brought back to its start pose. The simulator writes one ROS1 bag per run with the
robot's topics (the setup's, default the thesis's Jackal) and the true path beside it:

* ``/jackal_velocity_controller/odom`` (50 Hz): raw encoder odometry of a skid-steer robot —
  good distance (0.3 % scale error, 0.2 % noise) but the yaw rate over-estimated by 7 % with
  noise, so its heading drifts by ≈ 25° per loop;
* ``/imu/data`` (76 Hz): gyro with white noise and a small bias; accelerations with gravity
  leaking through a slight tilt of the IMU, the tilt chosen so that the 1-loop run's means of
  eq. (6.1) are the thesis's ``ax = 0.0693``, ``ay = 0.0565 m/s²`` (the same tilt in the 5-loop
  run); the orientation is the gyro integrated (no magnetometer);
* ``/odometry/filtered`` (50 Hz): the EKF of :func:`jou_lib.core.ekf.fuse_odometry` run on the
  simulated encoders and gyro (gyro bias estimated while standing still at the start and the
  end, pose reset to zero at the start as ``/set_pose`` does);
* ``/cmd_vel`` (20 Hz, unstamped Twist): the operator's commands; the robot veers slightly to the
  left of the command (:attr:`SensorSimConfig.veer_left_rad_per_m`), so the commanded yaw rate
  is a little less than the true one.

The true path is a rounded rectangle with a smooth hand-driving wobble that vanishes at the
start and the end, an acceleration-limited speed profile (slower in the corners) and standstill
before and after. The thesis's result comes out of it: the encoder odometry keeps distance, not
heading; the integrated IMU keeps heading, not position; the EKF keeps both.

Everything is deterministic per seed; files are written atomically.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..io.common import atomic_write, staged_folder
from ..io.setup import Setup, as_setup
from .rates import RATES_HZ
from ..core.detlinalg import matmul
from ..core.ekf import fuse_odometry, rotation_from_rpy, tilt_from_acceleration_bias

__all__ = [
    "SensorSimConfig",
    "Trajectory",
    "room_loop",
    "simulate_run",
    "simulate_sensors",
    "seed_study",
    "RUNS",
    "G",
    "tilt_for_means",
]

G = 9.80665  # m/s², standard gravity
T0_NS = 1_600_000_000 * 1_000_000_000  # start of the simulated recordings (2020-09-13)
RUNS = {"1loop": 1, "5loops": 5}  # file label -> number of loops
THESIS_ACCEL_MEANS = (0.0693, 0.0565)  # m/s², eq. (6.1), §6.2, 1 loop


@dataclass(frozen=True)
class SensorSimConfig:
    """Parameters of the simulated experiment 1 (SI units)."""

    # the room and the driven loop
    loop_length_x: float = 8.0  # m, extent of the driven rounded rectangle along x
    loop_length_y: float = 5.0  # m, along y (inside a ≈ 10 m × 7 m hall)
    corner_radius: float = 1.2  # m
    start_fraction: float = 0.25  # where on the first straight the start pose lies
    wobble_m: float = 0.06  # m, amplitude of each of the hand-driving wobble components
    wobble_wavelengths: tuple[float, ...] = (2.5, 4.0, 7.0)  # m
    taper_m: float = 2.0  # m of path over which the wobble fades in / out
    # speeds
    v_straight: float = 0.6  # m/s
    v_corner: float = 0.35  # m/s
    v_variation: float = 0.08  # relative, slow random speed variation of the operator
    accel: float = 0.4  # m/s², at the start and the end
    standstill_s: float = 5.0  # s at the start and at the end
    # encoder odometry (skid-steer)
    enc_dist_scale: float = 0.003  # relative distance scale error
    enc_dist_noise: float = 0.002  # relative σ per step
    enc_turn_scale: float = 0.07  # the encoders over-estimate turning by 7 %
    enc_turn_noise: float = 0.03  # relative σ per step of the heading increment
    enc_turn_noise_per_m: float = 0.003  # rad/m, σ per step
    # IMU
    gyro_bias: float = 2.0e-4  # rad/s, residual bias of the prefiltered gyro
    gyro_noise: float = 0.002  # rad/s, σ per sample (76 Hz)
    accel_noise: float = 0.03  # m/s², σ per sample (with vibration)
    accel_means: tuple[float, float] = THESIS_ACCEL_MEANS  # eq. (6.1) targets of the 1-loop run
    # commands
    veer_left_rad_per_m: float = 0.02  # the robot turns left of the command by this per metre
    # rates and timing
    odom_hz: float = RATES_HZ["odom_raw"]
    imu_hz: float = RATES_HZ["imu"]
    cmd_hz: float = RATES_HZ["cmd_vel"]
    stamp_jitter_s: float = 0.0005  # σ of the header stamps around the nominal period
    grid_m: float = 0.005  # m, resolution of the true path


@dataclass
class Trajectory:
    """The true path on a fine arclength grid and its time law.

    Arrays (same length): ``s`` (m, arclength), ``x``, ``y`` (m), ``theta`` (rad, continuous),
    ``kappa`` (1/m), ``v`` (m/s), ``accel`` (m/s², ``dv/dt = d(v²/2)/ds``) and ``t`` (s from the
    start of the motion).
    """

    s: NDArray[np.float64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    theta: NDArray[np.float64]
    kappa: NDArray[np.float64]
    v: NDArray[np.float64]
    accel: NDArray[np.float64]
    t: NDArray[np.float64]
    t_start: float = 0.0  # s, motion starts here (after the initial standstill)
    duration: float = field(default=0.0)  # s, total including both standstills

    def at(self, tau: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """True state at times ``tau`` (s from the start of the recording)."""
        tm = np.clip(np.asarray(tau, dtype=float) - self.t_start, 0.0, self.t[-1])
        s = np.interp(tm, self.t, self.s)
        v = np.interp(s, self.s, self.v)
        moving = (tau > self.t_start) & (tau < self.t_start + self.t[-1])
        v = np.where(moving, v, 0.0)
        kappa = np.interp(s, self.s, self.kappa)
        accel = np.interp(s, self.s, self.accel)
        return {
            "s": s,
            "x": np.interp(s, self.s, self.x),
            "y": np.interp(s, self.s, self.y),
            "theta": np.interp(s, self.s, self.theta),
            "v": v,
            "w": kappa * v,
            "ax": np.where(moving, accel, 0.0),
            "ay": kappa * v * v,
        }


def _nominal(u: NDArray[np.float64], cfg: SensorSimConfig) -> tuple[NDArray, ...]:
    """Rounded rectangle by arclength u (counter-clockwise), start at the origin heading +x.

    Returns x, y, θ0 (continuous over loops), κ0.
    """
    r = cfg.corner_radius
    a = cfg.loop_length_x - 2 * r
    b = cfg.loop_length_y - 2 * r
    q = 0.5 * math.pi * r
    seg = np.array([a, q, b, q, a, q, b, q])
    L = seg.sum()
    start = cfg.start_fraction * a
    uu = np.mod(u + start, L)
    n_loop = np.floor((u + start) / L)
    ends = np.cumsum(seg)
    k = np.searchsorted(ends, uu, side="right").clip(0, 7)
    off = uu - (ends[k] - seg[k])
    side = k // 2  # 0: bottom (+x), 1: right (+y), 2: top (−x), 3: left (−y)
    is_arc = (k % 2) == 1
    # corner points of the straights, counter-clockwise from the bottom-left straight start
    p0 = np.array([[r, 0.0], [a + 2 * r, r], [a + r, b + 2 * r], [0.0, b + r]])
    heading0 = side * 0.5 * math.pi
    # straights
    xs = p0[side, 0] + off * np.cos(heading0)
    ys = p0[side, 1] + off * np.sin(heading0)
    # arcs: centre to the left of the straight's end
    end_x = p0[side, 0] + np.where(side % 2 == 0, a, b) * np.cos(heading0)
    end_y = p0[side, 1] + np.where(side % 2 == 0, a, b) * np.sin(heading0)
    cx = end_x - r * np.sin(heading0)
    cy = end_y + r * np.cos(heading0)
    phi = heading0 + off / r
    xa = cx + r * np.sin(phi)
    ya = cy - r * np.cos(phi)
    x = np.where(is_arc, xa, xs)
    y = np.where(is_arc, ya, ys)
    th = heading0 + np.where(is_arc, off / r, 0.0) + 2 * math.pi * n_loop
    kappa = np.where(is_arc, 1.0 / r, 0.0)
    # shift so the start is the origin
    x0, y0 = p0[0, 0] + start, 0.0
    return x - x0, y - y0, th, kappa


def _taper(u: NDArray[np.float64], U: float, w: float) -> NDArray[np.float64]:
    f = np.clip(np.minimum(u, U - u) / w, 0.0, 1.0)
    return np.sin(0.5 * math.pi * f) ** 2


def room_loop(n_loops: int, rng: np.random.Generator, cfg: SensorSimConfig) -> Trajectory:
    """The true path of ``n_loops`` loops around the room, back to the start pose."""
    r = cfg.corner_radius
    L = 2 * (cfg.loop_length_x - 2 * r) + 2 * (cfg.loop_length_y - 2 * r) + 2 * math.pi * r
    U = n_loops * L
    n = int(round(U / cfg.grid_m)) + 1
    u = np.linspace(0.0, U, n)
    x0, y0, th0, k0 = _nominal(u, cfg)
    # hand-driving wobble along the normal, zero with zero slope at both ends
    w = np.zeros(n)
    for lam in cfg.wobble_wavelengths:
        amp = cfg.wobble_m * rng.uniform(0.5, 1.0)
        w += amp * np.sin(2 * math.pi * u / lam + rng.uniform(0, 2 * math.pi))
    w *= _taper(u, U, cfg.taper_m)
    dw = np.gradient(w, u)
    nx, ny = -np.sin(th0), np.cos(th0)
    x = x0 + w * nx
    y = y0 + w * ny
    A = 1.0 - w * k0
    theta = th0 + np.arctan2(dw, A)
    dsdu = np.hypot(A, dw)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (dsdu[1:] + dsdu[:-1]) * np.diff(u))])
    kappa = np.gradient(theta, s)
    # speed: slower in corners, smoothed over ≈ 1.5 m, slow operator variation, accel ramps
    vt = np.where(k0 > 0, cfg.v_corner, cfg.v_straight)
    half = max(1, int(0.75 / cfg.grid_m))
    kern = np.hanning(2 * half + 1)
    kern /= kern.sum()
    padded = np.pad(vt, half, mode="edge")  # np.convolve(..., "valid") tap by tap: np.convolve uses BLAS's dot
    kern = kern[::-1]
    vt = kern[0] * padded[: len(vt)]
    for j in range(1, len(kern)):
        vt = vt + kern[j] * padded[j : j + len(vt)]
    lam = 9.0
    vt *= 1.0 + cfg.v_variation * np.sin(2 * math.pi * s / lam + rng.uniform(0, 2 * math.pi))
    S = s[-1]
    v = np.minimum(vt, np.sqrt(2 * cfg.accel * np.maximum(s, 0.0)))
    v = np.minimum(v, np.sqrt(2 * cfg.accel * np.maximum(S - s, 0.0)))
    accel = np.gradient(0.5 * v * v, s)  # exact (= ±accel) on the sqrt ramps at the ends
    # time law: dt = ds / v at interval midpoints (exact for the sqrt ramps at the ends)
    smid = 0.5 * (s[1:] + s[:-1])
    vmid = np.minimum(np.interp(smid, s, vt), np.sqrt(2 * cfg.accel * smid))
    vmid = np.minimum(vmid, np.sqrt(2 * cfg.accel * (S - smid)))
    t = np.concatenate([[0.0], np.cumsum(np.diff(s) / vmid)])
    traj = Trajectory(s, x, y, theta, kappa, v, accel, t, t_start=cfg.standstill_s)
    traj.duration = cfg.standstill_s + t[-1] + cfg.standstill_s
    return traj


def _stamps(rate: float, duration: float, rng: np.random.Generator, jitter: float) -> NDArray[np.float64]:
    n = int(math.floor(duration * rate)) + 1
    t = np.arange(n) / rate + rng.normal(0.0, jitter, n)
    t[0] = 0.0
    return np.maximum.accumulate(np.clip(t, 0.0, duration))


def _ns(t: NDArray[np.float64]) -> NDArray[np.int64]:
    return T0_NS + np.round(np.asarray(t) * 1e9).astype(np.int64)


def _receive(stamp_ns: NDArray[np.int64], rng: np.random.Generator) -> NDArray[np.int64]:
    """Bag receive times: stamp + a 1–3 ms transport delay, kept monotonic."""
    t = stamp_ns + rng.integers(1_000_000, 3_000_000, len(stamp_ns))
    return np.maximum.accumulate(t)


def _quat_rpy(roll: float, pitch: float, yaw: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quaternions [qx, qy, qz, qw] of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        axis=-1,
    )


def tilt_for_means(mean_dyn_xy: tuple[float, float], cfg: SensorSimConfig) -> tuple[float, float]:
    """Roll and pitch (rad) of the IMU so that gravity adds the bias the targets need."""
    bx = cfg.accel_means[0] - mean_dyn_xy[0]
    by = cfg.accel_means[1] - mean_dyn_xy[1]
    # specific force at rest: R_tiltᵀ (0, 0, g) = g (−sin p, cos p sin r, cos p cos r)
    return tilt_from_acceleration_bias(bx, by, G)


def simulate_run(
    n_loops: int,
    seed: int = 0,
    config: SensorSimConfig | None = None,
    tilt: tuple[float, float] | None = None,
    setup: Setup | str | os.PathLike | None = None,
) -> dict:
    """Simulate one run (pure, no I/O).

    Parameters
    ----------
    n_loops : number of loops around the room
    seed : random seed; the run draws from ``numpy.random.default_rng([seed, n_loops])``
    config : :class:`SensorSimConfig`
    tilt : (roll, pitch) of the IMU in rad; None: chosen so that this run's eq. (6.1) means are
        ``config.accel_means`` (:func:`tilt_for_means`)
    setup : the topic names in the tables' attrs (default: the thesis's Jackal)

    Returns
    -------
    dict with the tables ``odom``, ``imu``, ``filtered``, ``cmd_vel`` (bag schema), ``truth``
    (``stamp_ns, t, x, y, theta, s, v, w`` at the odometry stamps) and ``params`` (a dict).
    """
    cfg = config or SensorSimConfig()
    rng = np.random.default_rng([int(seed), int(n_loops)])
    traj = room_loop(n_loops, rng, cfg)
    T = traj.duration

    # --- truth and encoder odometry at 50 Hz
    to = _stamps(cfg.odom_hz, T, rng, cfg.stamp_jitter_s)
    tr = traj.at(to)
    ds = np.diff(tr["s"])
    dth = np.diff(tr["theta"])
    n = len(ds)
    dd = ds * (1.0 + cfg.enc_dist_scale) + rng.normal(0.0, 1.0, n) * cfg.enc_dist_noise * np.abs(ds)
    sig_th = cfg.enc_turn_noise * np.abs(dth) + cfg.enc_turn_noise_per_m * np.abs(ds)
    de = dth * (1.0 + cfg.enc_turn_scale) + rng.normal(0.0, 1.0, n) * sig_th
    th_e = np.concatenate([[0.0], np.cumsum(de)])
    mid = th_e[:-1] + 0.5 * de
    xe = np.concatenate([[0.0], np.cumsum(dd * np.cos(mid))])
    ye = np.concatenate([[0.0], np.cumsum(dd * np.sin(mid))])
    dt_o = np.diff(to)
    ve = np.concatenate([[0.0], dd / dt_o])
    we = np.concatenate([[0.0], de / dt_o])
    qe = _quat_rpy(0.0, 0.0, th_e)
    o_ns = _ns(to)
    zeros = np.zeros(len(to))
    odom = pd.DataFrame(
        {
            "stamp_ns": o_ns, "time_ns": _receive(o_ns, rng),
            "x": xe, "y": ye, "z": zeros, "qx": qe[:, 0], "qy": qe[:, 1], "qz": qe[:, 2], "qw": qe[:, 3],
            "vx": ve, "vy": zeros, "vz": zeros, "wx": zeros, "wy": zeros, "wz": we,
        }
    )
    topics = as_setup(setup).topics
    odom.attrs.update({"topic": topics.odom_raw, "msgtype": "nav_msgs/msg/Odometry",
                       "frame_id": "odom", "child_frame_id": "base_link"})
    truth = pd.DataFrame(
        {"stamp_ns": o_ns, "t": to, "x": tr["x"], "y": tr["y"], "theta": tr["theta"], "s": tr["s"],
         "v": tr["v"], "w": tr["w"]}
    )

    # --- IMU at 76 Hz
    ti = _stamps(cfg.imu_hz, T, rng, cfg.stamp_jitter_s)
    ti_state = traj.at(ti)
    a_dyn = np.stack([ti_state["ax"], ti_state["ay"], np.zeros(len(ti))], axis=-1)
    if tilt is None:
        tilt = tilt_for_means((float(a_dyn[:, 0].mean()), float(a_dyn[:, 1].mean())), cfg)
    roll, pitch = tilt
    R_tilt = rotation_from_rpy(roll, pitch, 0.0)  # pose of the IMU in base_link
    f_base = a_dyn + np.array([0.0, 0.0, G])
    f_imu = matmul(f_base, R_tilt)  # R_tiltᵀ f, row-wise
    f_imu += rng.normal(0.0, cfg.accel_noise, f_imu.shape)
    w_base = np.stack([np.zeros(len(ti)), np.zeros(len(ti)), ti_state["w"]], axis=-1)
    w_imu = matmul(w_base, R_tilt)
    w_imu[:, 2] += cfg.gyro_bias
    w_imu += rng.normal(0.0, cfg.gyro_noise, w_imu.shape)
    yaw_imu = np.concatenate([[0.0], np.cumsum(0.5 * (w_imu[1:, 2] + w_imu[:-1, 2]) * np.diff(ti))])
    qi = _quat_rpy(roll, pitch, yaw_imu)
    i_ns = _ns(ti)
    imu = pd.DataFrame(
        {
            "stamp_ns": i_ns, "time_ns": _receive(i_ns, rng),
            "qx": qi[:, 0], "qy": qi[:, 1], "qz": qi[:, 2], "qw": qi[:, 3],
            "wx": w_imu[:, 0], "wy": w_imu[:, 1], "wz": w_imu[:, 2],
            "ax": f_imu[:, 0], "ay": f_imu[:, 1], "az": f_imu[:, 2],
        }
    )
    imu.attrs.update({"topic": topics.imu, "msgtype": "sensor_msgs/msg/Imu", "frame_id": "imu_link"})

    # --- EKF-fused odometry (robot_pose_ekf), reset to zero at the start
    filtered = fuse_odometry(odom, imu, None, gyro_bias="standstill", initial_pose="zero")
    filtered["time_ns"] = _receive(filtered["stamp_ns"].to_numpy(), rng)
    filtered.attrs.update({"topic": topics.odom_filtered, "frame_id": "odom", "child_frame_id": "base_footprint"})
    gyro_bias_est = float(filtered.attrs["gyro_bias"])

    # --- operator commands at 20 Hz (unstamped: stamp = receive time)
    tc = np.arange(int(math.floor(T * cfg.cmd_hz)) + 1) / cfg.cmd_hz
    tc_state = traj.at(tc)
    c_ns = _ns(tc)
    czeros = np.zeros(len(tc))
    cmd = pd.DataFrame(
        {
            "stamp_ns": c_ns, "time_ns": c_ns,
            "vx": tc_state["v"], "vy": czeros, "vz": czeros, "wx": czeros, "wy": czeros,
            "wz": tc_state["w"] - cfg.veer_left_rad_per_m * tc_state["v"],
        }
    )
    cmd.attrs.update({"topic": topics.cmd_vel, "msgtype": "geometry_msgs/msg/Twist"})

    params = {
        "n_loops": int(n_loops),
        "seed": int(seed),
        "duration_s": float(T),
        "path_length_m": float(traj.s[-1]),
        "imu_roll_rad": float(roll),
        "imu_pitch_rad": float(pitch),
        "gyro_bias_true_rad_s": float(cfg.gyro_bias),
        "gyro_bias_estimated_rad_s": gyro_bias_est,
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
    }
    return {"odom": odom, "imu": imu, "filtered": filtered, "cmd_vel": cmd, "truth": truth, "params": params}


def simulate_sensors(
    out_dir: str | os.PathLike,
    seed: int = 0,
    config: SensorSimConfig | None = None,
    setup: Setup | str | os.PathLike | None = None,
) -> dict[str, Path]:
    """Write the bags of experiment 1 (1 loop, 5 loops), their true paths and parameters.

    Files in ``out_dir``:

    ``sensors_1loop.bag``, ``sensors_5loops.bag``
        ROS1 bags with the setup's ``odom_raw``, ``odom_filtered``, ``imu`` and ``cmd_vel``
        topics (the Jackal's ``/jackal_velocity_controller/odom``, ``/odometry/filtered``,
        ``/imu/data``, ``/cmd_vel``); a role the setup does not record is not written.
    ``truth_sensors_1loop.csv``, ``truth_sensors_5loops.csv``
        The true path at the odometry stamps: ``stamp_ns, t, x, y, theta, s, v, w``
        (odom frame = start pose; θ continuous; ``s`` driven distance).
    ``sensors_params.yaml``
        The simulation parameters of both runs (tilt, gyro bias true and estimated, …).

    The files are written into a temporary folder beside ``out_dir`` and moved into it at the end
    (:func:`jou_lib.io.common.staged_folder`): a failure or an interrupt leaves ``out_dir`` as
    it was.

    Returns
    -------
    dict mapping ``'bag_1loop'``, ``'bag_5loops'``, ``'truth_1loop'``, ``'truth_5loops'``,
    ``'params'`` to the paths written.
    """
    setup = as_setup(setup)  # errors before any work
    return staged_folder(out_dir, lambda tmp: _write_sensors(tmp, seed, config, setup))


def _write_sensors(out_dir: str | os.PathLike, seed: int, config, setup: Setup) -> dict[str, Path]:
    """The files of :func:`simulate_sensors`, written into ``out_dir`` (a new temporary folder)."""
    import yaml

    from ..io.bags import write_bag

    cfg = config or SensorSimConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    params: dict[str, dict] = {}
    tilt = None
    for label, n_loops in RUNS.items():
        run = simulate_run(n_loops, seed, cfg, tilt=tilt, setup=setup)
        if tilt is None:  # the tilt of the IMU is a property of the robot: same in every run
            tilt = (run["params"]["imu_roll_rad"], run["params"]["imu_pitch_rad"])
        bag = out / f"sensors_{label}.bag"
        t = setup.topics
        tables = {
            t.odom_raw: ("nav_msgs/msg/Odometry", run["odom"]),
            t.odom_filtered: ("nav_msgs/msg/Odometry", run["filtered"]),
            t.imu: ("sensor_msgs/msg/Imu", run["imu"]),
            t.cmd_vel: ("geometry_msgs/msg/Twist", run["cmd_vel"]),
        }
        tables.pop(None, None)  # roles the setup does not record
        write_bag(bag, tables)
        truth_path = out / f"truth_sensors_{label}.csv"
        with atomic_write(truth_path, newline="") as fh:
            run["truth"].to_csv(fh, index=False, float_format="%.9g")
        paths[f"bag_{label}"] = bag
        paths[f"truth_{label}"] = truth_path
        params[label] = run["params"]
    params_path = out / "sensors_params.yaml"
    with atomic_write(params_path) as fh:
        yaml.safe_dump(params, fh, sort_keys=False, default_flow_style=None)
    paths["params"] = params_path
    return paths


def seed_study(seeds, config: SensorSimConfig | None = None) -> pd.DataFrame:
    """The comparison of §6.2 over simulated draws, without writing bags.

    For each seed the two runs of :data:`RUNS` exactly as :func:`simulate_sensors` makes them
    (the 5-loop run with the 1-loop run's tilt), the four sources of
    :func:`jou_lib.core.ekf.sensor_tracks` (the recorded EKF), their errors against the true path
    (:func:`jou_lib.core.ekf.track_errors`), the verdicts of the one tolerance rule
    (:func:`jou_lib.core.ekf.keeps_distance_and_heading`, :data:`jou_lib.core.ekf.KEEP_TOLERANCE`) and the
    standstill gyro bias against the true one (:func:`jou_lib.core.ekf.gyro_bias_uncertainty`).

    Returns
    -------
    DataFrame
        One row per (seed, run, source): ``seed, run, source``, the :func:`track_errors` columns
        (m, rad), ``keeps_distance, keeps_heading, agrees_with_thesis``, and per run
        ``gyro_bias_error`` (estimated − true, rad/s) and ``gyro_bias_se`` (rad/s).
    """
    from ..core import ekf

    frames = []
    for seed in seeds:
        tilt = None
        for label, n_loops in RUNS.items():
            run = simulate_run(n_loops, int(seed), config, tilt=tilt)
            if tilt is None:
                tilt = (run["params"]["imu_roll_rad"], run["params"]["imu_pitch_rad"])
            tracks = ekf.sensor_tracks(run["odom"], run["imu"], run["filtered"])
            errors = ekf.track_errors(tracks, run["truth"])
            gb = ekf.gyro_bias_uncertainty(run["imu"], run["odom"])
            table = errors.join(ekf.keeps_distance_and_heading(errors)).reset_index()
            table.insert(0, "run", label)
            table.insert(0, "seed", int(seed))
            table["gyro_bias_error"] = gb.bias - run["params"]["gyro_bias_true_rad_s"]
            table["gyro_bias_se"] = gb.se
            frames.append(table)
    return pd.concat(frames, ignore_index=True)
