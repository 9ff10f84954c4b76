"""Synthetic recordings of a differential-drive robot against a motion-capture reference, written as
real ROS1 bags (:func:`jou_lib.io.bags.write_bag`), with every answer known.

A :class:`Drive` is a plan of constant-velocity segments ``(v m/s, ω rad/s, duration s)`` joined by
linear ramps; :func:`record` integrates it into the true pose of base_link, and makes

* the **odometry** (``nav_msgs/Odometry``) with a known error: distance scaled by ``1 + scale``,
  yaw rate ``(1 + gain) ω + drift |v|`` (rad per metre driven), integrated the same way and sampled on
  the robot's clock (the bag's clock, stamps = true time + ``T0``); or, with ``wheels``, a
  differential drive's odometry from the wheels' side: each wheel really travels ``c`` times what its
  encoder counts with the nominal radius, the wheels are ``c_b`` times the nominal track width apart,
  and the odometry integrates the counts with the nominal radii and track width (plus white noise on
  each wheel's counted speed, ``slip_sd``);
* the **reference** (``geometry_msgs/PoseStamped``): the tracked body ``W · T_base · B`` (``B`` =
  ``body``, the body's pose in base_link; ``W`` the mocap's world frame), with Gaussian jitter, sampled
  on its own clock: ``stamp = ref_epoch + rate · t`` (ns), so that the reference's clock runs
  ``rate`` reference seconds per odometry second and starts near ``ref_epoch``.

The truth the tests compare with is computed here from the plan, not by jou: the clock model
(:attr:`Recording.offset_at_anchor_ns`, :attr:`Recording.rate`), the body pose, and for any leg
``[t0, t1]`` on the odometry's clock its error (4.54), path length and mean velocities
(:meth:`Recording.leg_truth`). The true motion is integrated on a 1 ms grid (trapezoid in θ, exact for
the piecewise-linear yaw rate; midpoint in x, y: errors below 1e-7 m over a minute).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from jou_lib.core.geometry import p, quaternion_from_yaw, se2, se2_inv
from jou_lib.io.bags import write_bag

NS = 1_000_000_000
T0 = 1_700_000_000 * NS  # the robot's clock: Unix time
DT = 1e-3  # s, the integration grid of the truth

ODOM_TOPIC = "/odom"
MOCAP_TOPIC = "/mocap/robot/pose"


@dataclass(frozen=True)
class Drive:
    """Constant-velocity segments ``(v, ω, duration)`` (m/s, rad/s, s), each reached by a linear ramp
    of ``ramp_s`` from the previous one (included in its duration)."""

    segments: tuple[tuple[float, float, float], ...]
    ramp_s: float = 0.5

    @property
    def duration(self) -> float:
        return float(sum(d for *_, d in self.segments))

    def velocities(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """v(t), ω(t) (piecewise linear)."""
        knots_t, knots_v, knots_w = [0.0], [0.0], [0.0]
        start = 0.0
        for v, w, d in self.segments:
            r = min(self.ramp_s, d)
            knots_t += [start + r, start + d]
            knots_v += [v, v]
            knots_w += [w, w]
            start += d
        return np.interp(t, knots_t, knots_v), np.interp(t, knots_t, knots_w)


def integrate(t: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Planar pose (n, 3) from velocities on a uniform grid (trapezoid in θ, midpoint heading in x, y)."""
    dt = np.diff(t)
    th = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * dt)])
    th_mid = 0.5 * (th[1:] + th[:-1])
    ds = 0.5 * (v[1:] + v[:-1]) * dt
    x = np.concatenate([[0.0], np.cumsum(ds * np.cos(th_mid))])
    y = np.concatenate([[0.0], np.cumsum(ds * np.sin(th_mid))])
    return np.column_stack([x, y, th])


def straight_run(v: float = 0.1, length: float = 2.0, still_s: float = 3.0, back: bool = True) -> Drive:
    """Standstill, ``length`` m forward (and back, driving backward), standstill."""
    d = length / abs(v)
    segs = [(0.0, 0.0, still_s), (v, 0.0, d)]
    if back:
        segs += [(0.0, 0.0, 2.0), (-v, 0.0, d)]
    return Drive(tuple(segs + [(0.0, 0.0, still_s)]))


def calibration_run(v: float = 0.1, radius: float = 0.4, turns: float = 1.0, still_s: float = 3.0) -> Drive:
    """A calibration run: standstill, a straight metre, a circle to the left, a circle to the right,
    a straight metre, standstill (the robot stops between the parts)."""
    w = v / radius
    circle = 2 * np.pi * turns / w
    return Drive((
        (0.0, 0.0, still_s), (v, 0.0, 1.0 / v), (0.0, 0.0, 1.5), (v, w, circle), (0.0, 0.0, 1.5),
        (v, -w, circle), (0.0, 0.0, 1.5), (v, 0.0, 1.0 / v), (0.0, 0.0, still_s),
    ))  # fmt: skip


@dataclass
class Recording:
    """One synthetic recording and its truth (see the module docstring)."""

    drive: Drive
    t: np.ndarray  # s, the 1 ms truth grid
    base: np.ndarray  # (n, 3) true base_link pose
    odo: np.ndarray  # (n, 3) the odometry's pose (its own error), same grid
    odom: pd.DataFrame  # the odometry table (write_bag schema)
    mocap: pd.DataFrame  # the reference table
    rate: float  # reference seconds per odometry second
    ref_epoch_ns: int
    body: tuple[float, float, float]
    world: tuple[float, float, float]
    params: dict = field(default_factory=dict)

    @property
    def anchor_ns(self) -> int:
        """The reference's first stamp (the anchor of the clock model)."""
        return int(self.mocap["stamp_ns"].min())

    def to_odometry_clock(self, ref_stamp_ns: np.ndarray | int) -> np.ndarray:
        """The odometry-clock time (ns, float) of a reference stamp."""
        return T0 + (np.asarray(ref_stamp_ns, dtype=float) - self.ref_epoch_ns) / self.rate

    @property
    def offset_at_anchor_ns(self) -> float:
        """Add to the anchor's stamp to get its odometry-clock time (SPEC §5 ``clock_offset``)."""
        return float(self.to_odometry_clock(self.anchor_ns) - self.anchor_ns)

    @property
    def ppm(self) -> float:
        return (self.rate - 1.0) * 1e6

    def _at(self, track: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        out = np.column_stack([np.interp(t_s, self.t, track[:, k]) for k in range(3)])
        return out

    def leg_truth(self, t0_ns: int, t1_ns: int) -> dict:
        """The truth of a leg from ``t0_ns`` to ``t1_ns`` (odometry clock): its error (4.54) ``e``, the
        true path length ``path`` (m), signed mean ``vx`` (m/s), mean ``vtheta`` (rad/s), heading change."""
        a, b = (t0_ns - T0) / NS, (t1_ns - T0) / NS
        A, O = self._at(self.base, np.array([a, b])), self._at(self.odo, np.array([a, b]))
        T_L = se2_inv(se2(*A[0])) @ se2(*A[1])
        T_O = se2_inv(se2(*O[0])) @ se2(*O[1])
        e = p(se2_inv(T_L) @ T_O)
        sel = (self.t >= a) & (self.t <= b)
        tt = np.concatenate([[a], self.t[sel], [b]])
        v, w = self.drive.velocities(tt)
        signed = float(np.trapezoid(v, tt))
        path = float(np.trapezoid(np.abs(v), tt))
        turn = float(np.trapezoid(w, tt))
        return {"e": e, "path": path, "vx": signed / (b - a), "vtheta": turn / (b - a), "turn": turn}

    def write(self, path: str | Path, mocap: pd.DataFrame | None = None, odom: pd.DataFrame | None = None) -> Path:
        """The recording as a ROS1 bag (the tables may be replaced, e.g. with a fault injected)."""
        path = Path(path)
        write_bag(path, {ODOM_TOPIC: ("nav_msgs/msg/Odometry", self.odom if odom is None else odom),
                         MOCAP_TOPIC: ("geometry_msgs/msg/PoseStamped", self.mocap if mocap is None else mocap)})  # fmt: skip
        return path


def _odometry_table(t_s: np.ndarray, pose: np.ndarray) -> pd.DataFrame:
    q = quaternion_from_yaw(pose[:, 2])
    ns = T0 + np.round(t_s * NS).astype(np.int64)
    z = np.zeros(len(t_s))
    df = pd.DataFrame({"stamp_ns": ns, "time_ns": ns, "x": pose[:, 0], "y": pose[:, 1], "z": z, "qx": q[:, 0],
                       "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3], "vx": z, "vy": z, "vz": z, "wx": z, "wy": z,
                       "wz": z})  # fmt: skip
    df.attrs.update(frame_id="odom", child_frame_id="base_link")
    return df


def record(
    drive: Drive,
    *,
    scale: float = 0.01,
    gain: float = 0.02,
    drift: float = 0.0,
    odom_hz: float = 50.0,
    mocap_hz: float = 100.0,
    jitter_m: float = 0.0,
    jitter_rad: float = 0.0,
    body: tuple[float, float, float] = (0.0, 0.0, 0.0),
    world: tuple[float, float, float] = (0.7, -1.2, 2.0),
    rate: float = 1.0,
    ref_epoch_ns: int = T0,
    odom_span: tuple[float, float] | None = None,
    mocap_span: tuple[float, float] | None = None,
    seed: int = 0,
    wheels: tuple[float, float, float, float] | None = None,
    slip_sd: float = 0.0,
) -> Recording:
    """Integrate ``drive`` and sample its odometry and its reference (module docstring).

    Parameters
    ----------
    scale, gain, drift : float
        The odometry's errors: distance ×(1 + scale), yaw rate ×(1 + gain) + drift·|v| (rad/m).
    odom_hz, mocap_hz : float
        Sample rates (on each stream's own clock).
    jitter_m, jitter_rad : float
        1σ Gaussian noise of the reference's position (each axis) and yaw.
    body : (x, y, yaw)
        The tracked body's pose in base_link (m, m, rad).
    world : (x, y, yaw)
        The mocap's world frame in the odometry's start frame.
    rate, ref_epoch_ns : float, int
        The reference's clock: ``stamp = ref_epoch_ns + rate · t`` (t in ns of true time from the plan's start).
    odom_span, mocap_span : (start, end) s of true time, optional
        What each stream covers (default: the whole plan).
    seed : int
        Of the jitter (and the wheels' noise).
    wheels : (c_L, c_R, c_b, b), optional
        Instead of ``scale``, ``gain``, ``drift``: the left and right wheels travel ``c_L``, ``c_R``
        times what the odometry counts, the wheels are ``c_b · b`` apart, the odometry divides by the
        nominal ``b`` (m) — diff_drive_controller's multipliers are (c_L, c_R, c_b).
    slip_sd : float
        With ``wheels``: white noise (m/s, on the 1 ms grid) on each wheel's counted speed.
    """
    T = drive.duration
    t = np.arange(0.0, T + DT / 2, DT)
    v, w = drive.velocities(t)
    base = integrate(t, v, w)
    rng = np.random.default_rng(seed)
    if wheels is not None:
        cl, cr, cb, b = wheels
        v_r, v_l = v + w * cb * b / 2, v - w * cb * b / 2  # the wheels' true ground speeds
        n_r, n_l = (rng.normal(0.0, slip_sd, (2, len(t))) if slip_sd else (0.0, 0.0))
        c_r, c_l = (v_r + n_r) / cr, (v_l + n_l) / cl  # what the encoders count with the nominal radii
        odo = integrate(t, (c_r + c_l) / 2, (c_r - c_l) / b)
    else:
        odo = integrate(t, (1 + scale) * v, (1 + gain) * w + drift * np.abs(v))
    o0, o1 = odom_span or (0.0, T)
    to = np.arange(o0, o1 + 1e-9, 1 / odom_hz)
    odom = _odometry_table(to, np.column_stack([np.interp(to, t, odo[:, k]) for k in range(3)]))
    m0, m1 = mocap_span or (0.0, T)
    tm = np.arange(m0, m1 + 1e-9, 1 / mocap_hz / rate)  # true times of the samples: mocap_hz on its own clock
    P = np.column_stack([np.interp(tm, t, base[:, k]) for k in range(3)])
    B = p(se2(*world) @ se2(P[:, 0], P[:, 1], P[:, 2]) @ se2(*body))
    B[:, :2] += rng.normal(0.0, jitter_m, (len(B), 2)) if jitter_m else 0.0
    B[:, 2] += rng.normal(0.0, jitter_rad, len(B)) if jitter_rad else 0.0
    q = quaternion_from_yaw(B[:, 2])
    stamps = ref_epoch_ns + np.round(rate * tm * NS).astype(np.int64)
    mocap = pd.DataFrame({"stamp_ns": stamps, "time_ns": T0 + np.round(tm * NS).astype(np.int64), "x": B[:, 0],
                          "y": B[:, 1], "z": 0.3, "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3]})  # fmt: skip
    mocap.attrs.update(frame_id="world")
    params = dict(scale=scale, gain=gain, drift=drift, odom_hz=odom_hz, mocap_hz=mocap_hz, jitter_m=jitter_m,
                  jitter_rad=jitter_rad, seed=seed, wheels=wheels, slip_sd=slip_sd)  # fmt: skip
    return Recording(drive, t, base, odo, odom, mocap, float(rate), int(ref_epoch_ns), tuple(body), tuple(world), params)


def navsat_table(rec: Recording, origin: tuple[float, float, float] = (47.3, 8.5, 400.0), drop: slice = slice(0, 0),
                 sigma_m: float = 0.015) -> pd.DataFrame:
    """The reference's tracked point as GNSS fixes (``sensor_msgs/NavSatFix``): its x (east) and y
    (north) taken to latitude and longitude on the tangent plane at ``origin`` (lat, lon deg, h m);
    the fixes in ``drop`` without a fix (status -1); a stated covariance of ``sigma_m``."""
    from jou_lib.core.geodesy import Origin, enu_to_geodetic

    m = rec.mocap
    lat, lon, h = enu_to_geodetic(m["x"], m["y"], np.full(len(m), 0.5), Origin(*origin))
    n = len(m)
    status = np.zeros(n, np.int8)
    status[drop] = -1
    return pd.DataFrame({"stamp_ns": m["stamp_ns"], "time_ns": m["time_ns"], "latitude": lat, "longitude": lon,
                         "altitude": h, "status": status, "service": np.ones(n, np.uint16),
                         "covariance_type": np.full(n, 2, np.uint8),
                         **{f"cov_{a}{b}": (sigma_m**2 if a == b else 0.0) for a in "enu" for b in "enu"}})  # fmt: skip


def _gga(t_s: float, lat: float, lon: float, h: float, quality: int) -> str:
    """A GGA sentence, written independently of jou's parser (format, then the XOR checksum)."""
    from functools import reduce

    hh, rem = divmod(t_s % 86_400, 3600)
    mm, ss = divmod(rem, 60)
    la, lo = abs(lat), abs(lon)
    body = (f"GNGGA,{int(hh):02d}{int(mm):02d}{ss:05.2f},{int(la):02d}{(la % 1) * 60:012.9f},{'NS'[int(lat < 0)]},"
            f"{int(lo):03d}{(lo % 1) * 60:012.9f},{'EW'[int(lon < 0)]},{quality},14,0.7,{h - 47.5:.4f},M,47.5,M,1.0,0001")
    return f"${body}*{reduce(lambda x, c: x ^ ord(c), body, 0):02X}"


def nmea_table(rec: Recording, origin: tuple[float, float, float] = (47.3, 8.5, 400.0), latency_ns: int = 0,
               float_from: int | None = None) -> pd.DataFrame:
    """The reference's tracked point as NMEA GGA sentences (``nmea_msgs/Sentence``, one per message,
    9 decimals of minutes: 0.02 mm), RTK fixed (quality 4), RTK float (5) from fix ``float_from`` on;
    the sentence's UTC time is the stamp less ``latency_ns``."""
    fix = navsat_table(rec, origin)
    q = np.full(len(fix), 4)
    if float_from is not None:
        q[float_from:] = 5
    utc = (fix["stamp_ns"].to_numpy() - latency_ns) * 1e-9
    text = [_gga(u, a, o, h, int(k)) for u, a, o, h, k in zip(utc, fix["latitude"], fix["longitude"], fix["altitude"], q)]
    return pd.DataFrame({"stamp_ns": fix["stamp_ns"], "time_ns": fix["time_ns"], "sentence": text})


def pose_setup(**reference) -> dict:
    """A setup (as a dict) for these recordings: /odom only (no IMU, no raw odometry), the mocap topic,
    0.5 m distance legs, measured groups; ``reference`` keys override the defaults (all ``auto``)."""
    ref = {"kind": "pose", "topic": MOCAP_TOPIC, "body_in_base": "auto", "clock_offset": "auto", "clock_rate": "auto"}
    ref.update(reference)
    return {
        "name": "newcomer",
        "topics": {"odom_filtered": ODOM_TOPIC},
        "reference": ref,
        "legs": {"split": "distance", "length": 0.5},
        "groups": {"by": "measured", "vx_edges": [-0.5, -0.05, 0.05, 0.5],
                   "vtheta_edges": [-1.0, -0.1, -0.02, 0.02, 0.1, 1.0]},
    }  # fmt: skip
