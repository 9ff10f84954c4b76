"""The fifth stage: a recording cut into legs along its aligned reference, each with its errors
(§4.6.1, §6.4.2, (4.47)–(4.54)) — one row per leg (the ``LEGS.csv`` of :mod:`jou_lib.io.formats.legs`).

The stages before: :mod:`jou_lib.pipeline.recording` (a bag's streams, read and cleaned),
:mod:`jou_lib.pipeline.alignment` (the clock and the body in base_link),
:mod:`jou_lib.pipeline.track` (the reference on the odometry's clock). The stage after: the statistics
of groups of legs (:mod:`jou_lib.pipeline.groups`); many bags at once: :mod:`jou_lib.pipeline.extract`.

**The legs.** ``split: events`` — a leg runs from one reference sample to the next (the thesis: the
Leica measures at the stops, the robot drives ≈ 3 m between them). ``split: distance`` —
consecutive, non-overlapping legs: a leg starts at a reference sample and ends at the first sample
where the reference's path length since the start reaches ``length`` (accumulated over steps of at
least ``min_step``, :func:`jou_lib.pipeline.track.reference_path`); the next starts there, and legs are
cut only where the odometries cover the reference. Every odometry is reset to the null pose at the
leg start (``T_start⁻¹ T``, the thesis's reset, §6.4.1) and its final pose is compared with the
reference motion ``T_L = T_ref(start)⁻¹ T_ref(end)`` (4.51): ``e = p(T_L⁻¹ T_O)`` (4.54). No leg is
taken across a break (a gap while moving, the join of two clock parts, a non-finite odometry sample).

**The odometry at a reference sample.** Triplets — the *pose-at-a-measurement rule* of the
thesis's script (§5.4.3: "at the time of receiving them, the script saves the poses obtained from
the data of the studied odometries"): an odometry's **last message received at or before the
reference message** (both by bag receive time ``time_ns``, one clock); the robot stands still then,
so the rule does not depend on the rates. Pose references are sampled while the robot moves: the
odometry is interpolated by header stamp to the reference's stamp on the odometry's clock
(positions linearly, the heading along its shorter arc).

**Per leg** (:func:`extract_bag_legs`):

* velocities and group: ``groups.by: command`` — the median of the cmd_vel messages of the leg
  whose vx or wz is non-zero (the ramps of a smooth start and stop are a minority), rounded to
  1e-3; an interval without any is a re-measurement at a standstill, not a leg. ``by: measured`` —
  the reference's mean vx (signed path length / duration) and vθ (heading change / duration),
  binned with the setup's edges; the leg's vx, vtheta are the bin centres;
* IMU state: the §7 rule (:func:`jou_lib.models.accumulator.imu_initialised`: after 5 cm, raw and
  filtered positions differ by ≥ 0.1 mm iff the IMU works) on the raw positions and the filtered
  positions linearly interpolated to the raw header stamps, both reset at the leg start (the
  interpolation error, ≤ a·Δt²/8 = 2.5e-5 m at a = 0.5 m/s² and 50 Hz, stays below 0.1 mm for
  accelerations below 2 m/s²). A setup without ``odom_raw`` cannot apply the rule: every leg is
  ``imu_ok`` and the notes say so;
* Vive (``topics.vive``): the tracker's relative motion ``T_V_T(start)⁻¹ T_V_T(end)`` taken into the
  robot frame through the tracker's mount (the setup's ``vive.tracker_in_base``) and projected to
  SE(2) there (the Vive frame itself is y-up in SteamVR, so its poses are not projected directly);
* distance: the path length of the raw odometry over the leg (the filtered one without a raw);
  ``d0``: the setup's leg length.

With triplets and events, a loop is a forward leg followed by the next, backward leg
(:func:`pair_loops`, applied by :func:`jou_lib.pipeline.extract.extract_legs`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..core.geometry import HeadingChanges, compose, p, se2_inv
from ..errors import JouError
from ..io.setup import Setup, as_setup
from ..models.accumulator import imu_initialised
from .alignment import BODY_MAX_SD_FRACTION, BODY_MAX_TURN, align
from .recording import Recording, Track, ViveTrack, read_recording, read_tables, recording_of
from .track import CHORD_NOISE_FACTOR, ReferenceTrack, aligned_track, reference_path

__all__ = ["extract_bag_legs", "bag_legs", "bin_of", "LegTrack", "leg_track", "takes_loops", "pair_loops", "MAX_LEGS_PER_BAG"]


#: At most this many legs per bag (a 1-hour run at 1 m/s in 0.5 m legs is 7200): a leg length far
#: below the reference's own resolution would otherwise cut a leg at every sample.
MAX_LEGS_PER_BAG = 100_000


_NO_MOTION = "no motion command (/cmd_vel) between the two Leica measurements"


def _command(cmd_vx: NDArray[np.float64], cmd_wz: NDArray[np.float64], cmd_decimals: int) -> tuple[float, float] | str:
    """The leg's commanded (vx, vθ): the median over the messages with motion, rounded."""
    moving = ((cmd_vx != 0) | (cmd_wz != 0)) & np.isfinite(cmd_vx) & np.isfinite(cmd_wz)
    if not moving.any():
        return _NO_MOTION
    vx = round(float(np.median(cmd_vx[moving])), cmd_decimals) + 0.0  # + 0.0: no -0.0
    vth = round(float(np.median(cmd_wz[moving])), cmd_decimals) + 0.0
    if vx == 0:
        return f"the median commanded vx is 0 (vtheta {vth:g}): neither forward nor backward"
    return vx, vth


def bin_of(value: float, edges: Sequence[float]) -> tuple[float, float] | None:
    """The bin [lo, hi) of ``value`` (the last bin closed), or None outside the edges."""
    i = int(np.searchsorted(edges, value, side="right")) - 1
    if value == edges[-1]:
        i = len(edges) - 2
    if not 0 <= i < len(edges) - 1:
        return None
    return float(edges[i]), float(edges[i + 1])



def _measured(T_ref: NDArray[np.float64], t_ns: NDArray[np.int64], setup: Setup, signed: float | None = None,
              heading: float | None = None) -> tuple[float, float] | str:  # fmt: skip
    """The leg's measured (vx, vθ), binned: bin centres, or why the leg has no bin. vx is the signed
    path per second: sample by sample over the leg's samples, or ``signed`` (m, the leg's part of
    :func:`reference_path`) with ``heading`` its heading change (rad)."""
    duration = (t_ns[-1] - t_ns[0]) * 1e-9
    if duration <= 0:
        return "the leg has no duration"
    if signed is not None:
        vx, vth = signed / duration, float(heading) / duration
    else:
        xy = T_ref[:, :2, 2]
        th = np.unwrap(np.arctan2(T_ref[:, 1, 0], T_ref[:, 0, 0]))
        dxy = np.diff(xy, axis=0)
        hd = np.column_stack([np.cos(th[:-1]), np.sin(th[:-1])])
        sign = np.sign(np.sum(dxy * hd, axis=1))  # forward or backward step
        vx = float(np.sum(sign * np.hypot(*dxy.T))) / duration
        vth = float(th[-1] - th[0]) / duration
    g = setup.groups
    bx, bt = bin_of(vx, g.vx_edges), bin_of(vth, g.vtheta_edges)
    if bx is None or bt is None:
        return f"measured (vx, vtheta) = ({vx:.3f} m/s, {vth:.3f} rad/s) lies outside the setup's bins"
    if bx[0] < 0 < bx[1]:
        return f"measured vx {vx:.3f} m/s falls in the bin [{bx[0]:g}, {bx[1]:g}) m/s around 0: neither forward nor backward"
    return (bx[0] + bx[1]) / 2 + 0.0, (bt[0] + bt[1]) / 2 + 0.0


def _imu_state(raw_xy: NDArray, raw_ts: NDArray, filt_xy: NDArray, filt_ts: NDArray) -> bool | None:
    """The §7 rule on raw positions and the filtered ones interpolated to the raw stamps."""
    inside = (raw_ts >= filt_ts.min()) & (raw_ts <= filt_ts.max())
    order = np.argsort(filt_ts, kind="stable")  # stamps need not be monotonic in real bags
    f_at = np.column_stack([np.interp(raw_ts[inside], filt_ts[order], filt_xy[order, c]) for c in (0, 1)])
    return imu_initialised(raw_xy[inside], f_at) if inside.any() else None


def _poses(T_L: NDArray[np.float64], T_filt: NDArray[np.float64], T_raw: NDArray[np.float64] | None) -> tuple:
    """The leg's poses [x, y, θ] (or stacks of legs'): the reference's motion ``p(T_L)`` (4.51)–(4.52),
    the filtered odometry's error ``p(T_L⁻¹ T_filt)`` (4.54), the raw one's, the filtered and the raw
    final poses (NaN without a raw odometry)."""
    no_raw = np.full(np.shape(T_L)[:-2] + (3,), np.nan)
    inv = se2_inv(T_L)
    e_raw = p(compose(inv, T_raw)) if T_raw is not None else no_raw
    return p(T_L), p(compose(inv, T_filt)), e_raw, p(T_filt), p(T_raw) if T_raw is not None else no_raw.copy()


def _columns(vel: tuple[float, float], imu_ok: bool, distance: float, d0: float, poses: tuple) -> dict:
    """The per-leg columns of :data:`LEG_COLUMNS` from the leg's (vx, vθ) and poses: those of
    :func:`_poses` and the Vive's [x, y, θ]."""
    vx, vth = vel
    ref, e, e_raw, f, rw, vive_pose = poses
    return {
        "direction": "forward" if vx > 0 else "backward",
        "vx": vx,
        "vtheta": vth,
        "imu_ok": bool(imu_ok),
        "distance": distance,
        "d0": d0,
        "filt_x": f[0], "filt_y": f[1], "filt_theta": f[2],
        "raw_x": rw[0], "raw_y": rw[1], "raw_theta": rw[2],
        "vive_x": vive_pose[0], "vive_y": vive_pose[1], "vive_theta": vive_pose[2],
        "ref_x": ref[0], "ref_y": ref[1], "ref_theta": ref[2],
        "e_x": e[0], "e_y": e[1], "e_theta": e[2],
        "raw_e_x": e_raw[0], "raw_e_y": e_raw[1], "raw_e_theta": e_raw[2],
    }  # fmt: skip


class _Odometries(NamedTuple):
    """A recording's odometries as pose tracks: the raw one (None without ``odom_raw``), the filtered
    one, the Vive (None unless recorded and mounted)."""

    raw: Track | None
    filt: Track
    vive: ViveTrack | None


def _vive_pose(vive: ViveTrack | None, t0: int, t1: int) -> NDArray[np.float64]:
    if vive is not None and len(vive.time_ns):
        v0, v1 = vive.at(t0), vive.at(t1)
        if 0 <= v0 < v1:
            return vive.relative(v0, v1)
    return np.full(3, np.nan)


def _triplet_leg(odo: _Odometries, vel: tuple[float, float], T_L: NDArray[np.float64], t0: int, t1: int, d0: float) -> dict | str:
    """One leg between two triplet measurements: the pose-at-a-measurement rule (module docstring)."""
    raw, filt = odo.raw, odo.filt
    track = raw if raw is not None else filt
    i0, i1 = track.at(t0), track.at(t1)
    j0, j1 = filt.at(t0), filt.at(t1)
    if i0 < 0 or j0 < 0:
        return "no odometry message before the leg start"
    if i1 <= i0 or j1 <= j0:
        return "no odometry message during the leg"
    if raw is not None:  # IMU state (§7): the filtered positions at the raw stamps, both reset at the leg start
        imu_ok = _imu_state(raw.reset_xy(i0, i1), raw.stamp_ns[i0 : i1 + 1], filt.reset_xy(j0, j1), filt.stamp_ns[j0 : j1 + 1])
        if imu_ok is None:
            return "IMU state undecided: the raw odometry drove less than 5 cm during the leg"
    else:
        imu_ok = True
    T_raw = raw.relative(i0, i1) if raw is not None else None  # the odometries reset at the leg start
    T_filt = filt.relative(j0, j1)
    distance = float(np.sum(np.hypot(*np.diff(track.xy[i0 : i1 + 1], axis=0).T)))
    return _columns(vel, imu_ok, distance, d0, (*_poses(T_L, T_filt, T_raw), _vive_pose(odo.vive, t0, t1)))


class _PoseLegs:
    """The legs of a pose reference, computed for all intervals at once where a leg's numbers do not
    depend on the others' (the same operations, elementwise, as leg by leg: the same bits,
    ``tests/test_legs_batch.py``): the odometries interpolated by header stamp to the leg ends, their
    motions reset at the start and the poses of :func:`_poses`. The samples strictly inside a leg are
    a slice of a track whose stamps are sorted (``inner``: per role, each leg's [i, j), or None: the
    stamps are not sorted, and each leg selects them by a mask)."""

    def __init__(self, odo: _Odometries, reference: ReferenceTrack, intervals: list[tuple[int, int]]) -> None:
        ab = np.array(intervals, dtype=np.int64).reshape(-1, 2)
        n = len(ab)
        self.odo, self.t = odo, reference.t_ns[ab]  # (legs, 2): t0, t1
        ends = self.t.T.reshape(-1)  # every leg's t0, then every t1
        self.tracks = tracks = {"filt": odo.filt} | ({"raw": odo.raw} if odo.raw is not None else {})
        self.along = "raw" if odo.raw is not None else "filt"  # the distance's track: the raw one, else the filtered
        self.track = tracks[self.along]
        self.start, self.motion, self.covered = {}, {}, {}
        for role, track in tracks.items():
            P = track.interp(ends)
            self.start[role], self.motion[role] = P[:n], compose(se2_inv(P[:n]), P[n:])
            self.covered[role] = np.isfinite(P).all(axis=(1, 2)).reshape(2, n).all(axis=0)
            if role == self.along:
                self.ends_xy = P[:, :2, 2]
        T_L = compose(se2_inv(reference.T[ab[:, 0]]), reference.T[ab[:, 1]])  # (4.51)
        self.poses = _poses(T_L, self.motion["filt"], self.motion.get("raw"))
        self.inner = {role: track.inner_slices(self.t) for role, track in tracks.items()}
        self.steps = self._steps()

    def _steps(self) -> tuple | None:
        """The distance's steps (hypot) of every leg at once: from its start to its first inner sample,
        between consecutive samples (the whole track's), from its last inner sample to its end, and
        from start to end (a leg without an inner sample); None when the legs select their samples."""
        inner = self.inner[self.along]
        xy, e, n = self.track.xy, self.ends_xy, len(self.t)
        if inner is None or not len(xy):
            return None
        first, last = np.minimum(inner[0], len(xy) - 1), np.maximum(inner[1] - 1, 0)
        return (np.hypot(xy[first, 0] - e[:n, 0], xy[first, 1] - e[:n, 1]),
                np.hypot(xy[1:, 0] - xy[:-1, 0], xy[1:, 1] - xy[:-1, 1]),
                np.hypot(e[n:, 0] - xy[last, 0], e[n:, 1] - xy[last, 1]),
                np.hypot(e[n:, 0] - e[:n, 0], e[n:, 1] - e[:n, 1]))  # fmt: skip

    def _sel(self, role: str, k: int) -> slice | NDArray[np.bool_]:
        """The samples of the ``role`` odometry whose stamps lie strictly inside leg k."""
        inner = self.inner[role]
        if inner is None:
            ts = self.tracks[role].stamp_ns
            return (ts > self.t[k, 0]) & (ts < self.t[k, 1])
        return slice(int(inner[0][k]), int(inner[1][k]))

    def _distance(self, k: int) -> float:
        """The path length of the distance's track over leg k: its ends interpolated, the samples
        inside, summed as one array (numpy's pairwise sum) as leg by leg."""
        if self.steps is None:
            xy = np.vstack([self.ends_xy[k : k + 1], self.track.xy[self._sel(self.along, k)],
                            self.ends_xy[len(self.t) + k :][:1]])  # fmt: skip
            return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
        first, between, last, direct = self.steps
        inner = self.inner[self.along]
        i, j = int(inner[0][k]), int(inner[1][k])
        if j <= i:
            return float(np.sum(direct[k : k + 1]))
        return float(np.sum(np.concatenate([first[k : k + 1], between[i : j - 1], last[k : k + 1]])))

    def _reset(self, role: str, k: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """The positions of the ``role`` odometry over leg k reset at its start (the interpolated ends,
        the samples inside) and their stamps: the IMU rule's input."""
        sel = self._sel(role, k)
        xy = np.vstack([[0.0, 0.0], compose(se2_inv(self.start[role][k]), self.tracks[role].T[sel])[:, :2, 2], self.motion[role][k, :2, 2]])
        return xy, np.concatenate([self.t[k, :1], self.tracks[role].stamp_ns[sel], self.t[k, 1:]])

    def leg(self, k: int, vel: tuple[float, float], d0: float) -> dict | str:
        """Leg k (the k-th interval): its columns (:func:`_columns`), or why it cannot be used."""
        if not self.covered["filt"][k]:
            return "the filtered odometry does not cover the leg (its stamps end before or start after it)"
        imu_ok = True
        if self.odo.raw is not None:
            if not self.covered["raw"][k]:
                return "the raw odometry does not cover the leg (its stamps end before or start after it)"
            imu_ok = _imu_state(*self._reset("raw", k), *self._reset("filt", k))  # the IMU state (§7)
            if imu_ok is None:
                return "IMU state undecided: the raw odometry drove less than 5 cm during the leg"
        poses = tuple(q[k] for q in self.poses)
        t0, t1 = (int(t) for t in self.t[k])
        return _columns(vel, imu_ok, self._distance(k), d0, (*poses, _vive_pose(self.odo.vive, t0, t1)))


#: Leg values that must be finite for a leg to be used.
_MUST_BE_FINITE = ("filt_x", "filt_y", "filt_theta", "e_x", "e_y", "e_theta", "distance")
_MUST_BE_FINITE_RAW = ("raw_x", "raw_y", "raw_theta")


def _intervals(ref: ReferenceTrack, setup: Setup) -> list[tuple[int, int]]:
    """Sample index pairs (start, end) of the legs (module docstring)."""
    n = len(ref.t_ns)
    if setup.legs.split == "events":
        return [(k - 1, k) for k in range(1, n)]
    if setup.legs.length <= ref.step_m:
        raise JouError(setup.where("legs.length"), f"{setup.legs.length:g} m is not longer than the chords the reference's "
                                                   f"path is measured over ({ref.step_m * 1e3:.3g} mm: {CHORD_NOISE_FACTOR:g} × "
                                                   f"its noise, or legs.min_step): a leg's length would not be measured")  # fmt: skip
    idx, s, _ = reference_path(ref, setup)
    if len(idx) < 2:
        return []
    out, a = [], 0
    while True:
        target = s[a] + setup.legs.length
        # the first sample reaching the length (1e-12 m of round-off), and always a later one
        b = max(a + 1, int(np.searchsorted(s, target - 1e-12, side="left")))
        if b >= len(idx):
            break
        if len(out) >= MAX_LEGS_PER_BAG:
            raise JouError(setup.where("legs.length"), f"{setup.legs.length:g} m cuts this bag's {s[-1] - s[0]:.4g} m of "
                                                       f"reference path into more than {MAX_LEGS_PER_BAG} legs "
                                                       f"(MAX_LEGS_PER_BAG): refused")  # fmt: skip
        out.append((int(idx[a]), int(idx[b])))
        a = b
    return out


def extract_bag_legs(
    bag: str | os.PathLike,
    cmd_decimals: int = 3,
    tables: dict[str, pd.DataFrame] | None = None,
    *,
    setup: Setup | str | os.PathLike | None = None,
    side: str | None = None,
    reference: ReferenceTrack | None = None,
) -> tuple[list[dict], list[dict]]:
    """All legs of one bag, before the loop selection of :func:`jou_lib.pipeline.extract.extract_legs`.

    Leg ``k`` (1-based) runs between two reference samples (``legs.split``, module docstring).
    The odometries are taken at its ends by the pose-at-a-measurement rule (triplets) or by
    interpolation (pose references), reset at the start: the final pose is ``T_start⁻¹ T_end``.
    The velocities are the median command (rounded to ``cmd_decimals``: commands are set points,
    the rounding makes the group keys exact) or the measured ones binned (``groups.by``). The IMU
    state is the §7 rule (:func:`jou_lib.models.accumulator.imu_initialised`).

    Parameters
    ----------
    bag : path
    cmd_decimals : int
    tables : dict, optional
        The bag's tables by topic (:func:`jou_lib.io.bags.read_topics`), when already read.
    setup : Setup or path, optional
        Default: the thesis's Jackal.
    side : {'LEFT', 'RIGHT'}, optional
        Triplets: the side facing the tracker (a baglist's first line); None: the side whose
        layout the measured triplets match.
    reference : ReferenceTrack, optional
        The reference samples when already computed (:func:`jou_lib.pipeline.track.reference_track`).

    Returns
    -------
    legs : list of dict
        One per usable leg, with the per-bag columns of :data:`LEG_COLUMNS` (no trajectory,
        side, baglist, loop) and ``seq``, its index among the intervals with motion.
    skipped : list of dict
        ``{bag, leg, t_start_ns, t_end_ns, reason}`` per skipped leg.
    """
    setup = as_setup(setup)
    bag = Path(bag)
    if reference is None:  # the stages before, for this bag
        recording = read_recording(bag, setup, tables=tables)
        alignment = align(recording.streams, setup) if recording.streams is not None else None
        reference = aligned_track(recording, alignment, setup, side=side)
    else:
        recording = recording_of(bag, tables if tables is not None else read_tables(bag, setup=setup), setup)
    return bag_legs(recording, reference, setup, cmd_decimals)


def bag_legs(recording: Recording, reference: ReferenceTrack, setup: Setup, cmd_decimals: int = 3) -> tuple[list[dict], list[dict]]:
    """The legs of one recording along its aligned reference (the stage of :func:`extract_bag_legs`,
    which documents the result)."""
    bag, raw, cmd = recording.bag, recording.raw, recording.command
    odo = _Odometries(raw, recording.filtered, recording.vive)
    what = "Leica triplet" if reference.by_receive_time else "reference pose"
    legs: list[dict] = []
    skipped: list[dict] = []
    seq = 0  # index among the intervals with motion (a re-measurement at a standstill is none)
    path = reference_path(reference, setup) if reference.step_m > 0 and setup.legs.split == "distance" else None
    intervals = _intervals(reference, setup)
    pose = _PoseLegs(odo, reference, intervals) if intervals and not reference.by_receive_time else None
    turns = HeadingChanges(reference.T)
    for k, (a, b) in enumerate(intervals, start=1):
        t0, t1 = int(reference.t_ns[a]), int(reference.t_ns[b])
        base = {"bag": bag.name, "leg": k, "t_start_ns": t0, "t_end_ns": t1}
        if cmd is not None:
            sel = (cmd[0] > t0) & (cmd[0] <= t1)
            if not np.any(sel & ((cmd[1] != 0) | (cmd[2] != 0))):
                skipped.append({**base, "reason": _NO_MOTION})
                continue
            seq += 1
        reason = _unusable(reference, a, b, t0, t1, what, turns)
        if reason is None:
            if cmd is not None:
                vel = _command(cmd[1][sel], cmd[2][sel], cmd_decimals)
            else:
                vel = _measured_velocity(reference, a, b, setup, path, turns)
                seq += not isinstance(vel, str)
            reason = vel if isinstance(vel, str) else None
        if reason is None and reference.heading_sd is not None:
            reason = _start_heading(reference, a, setup.d0)
        if reason is None:
            if pose is not None:
                res = pose.leg(k - 1, vel, setup.d0)
            else:
                T_L = compose(se2_inv(reference.T[a]), reference.T[b])  # (4.51)
                res = _triplet_leg(odo, vel, T_L, t0, t1, setup.d0)
            if reference.heading_sd is not None and not isinstance(res, str):
                _heading_observed(res, reference, a, b)
            reason = res if isinstance(res, str) else _not_finite(res, raw is not None)
        if reason is not None:
            skipped.append({**base, "reason": reason})
        else:
            legs.append({**base, **res, "seq": seq})
    return legs, skipped


#: A position reference: a leg's heading error (from the reconstructed headings at its two ends,
#: :mod:`jou_lib.core.heading`) is reported only when its 1σ is at most this (rad); else ``e_theta``
#: is left empty (said in the notes) and the statistics use e_x, e_y alone for it.
E_THETA_MAX_SD_RAD = 0.005


def _start_heading(reference: ReferenceTrack, a: int, d0: float) -> str | None:
    """Why a position reference's leg cannot be used: the heading at its start, which turns the whole
    leg, reconstructed too imprecisely (its 1σ times the leg beyond 2 % of the leg, the limit of the
    body's position, :data:`jou_lib.pipeline.alignment.BODY_MAX_SD_FRACTION`)."""
    sd = float(reference.heading_sd[a])
    if sd <= BODY_MAX_SD_FRACTION:
        return None
    return (f"the heading at the leg's start is reconstructed only to ±{sd * 1e3:.1f} mrad, which moves the leg's end by "
            f"±{sd * d0 * 1e3:.1f} mm ({100 * sd:.2g} % of the leg; limit {100 * BODY_MAX_SD_FRACTION:g} %): too little path "
            "or too few fixes in the heading window (reference.heading_window)")  # fmt: skip


def _heading_observed(res: dict, reference: ReferenceTrack, a: int, b: int) -> None:
    """A position reference's leg: its heading errors emptied (NaN) when the two ends' reconstructed
    headings do not fix them to :data:`E_THETA_MAX_SD_RAD`; ``heading_sd`` holds their 1σ."""
    sd = math.hypot(float(reference.heading_sd[a]), float(reference.heading_sd[b]))
    res["heading_sd"] = sd
    if not sd <= E_THETA_MAX_SD_RAD:
        res["e_theta"] = res["raw_e_theta"] = math.nan


def _unusable(reference: ReferenceTrack, a: int, b: int, t0: int, t1: int, what: str, turns: HeadingChanges) -> str | None:
    """Why the leg between reference samples a and b cannot be used (an unusable sample at an end, a break
    across it, a turn with an undetermined body position), or None."""
    pa, pb = reference.problems[a], reference.problems[b]
    if pa or pb:
        which = "start" if pa else "end"
        kind, text = pa or pb
        if kind == "degenerate":
            return f"degenerate {what} at the leg {which}: {text}"
        return f"the {what} at the leg {which} is not the setup's: {text}"
    if reference.breaks:  # a clock step, a gap or a non-finite odometry sample: no leg across it
        cross = [why for b0, b1, why in reference.breaks if b0 <= t1 and b1 >= t0]
        if cross:
            return f"{cross[0]}: no leg across it"
    if reference.undetermined:
        turn = turns.change(a, b)
        if abs(turn) > BODY_MAX_TURN:
            return (f"the leg turns {abs(turn):.2f} rad and body_in_base's "
                    f"{' and '.join(reference.undetermined)} {'are' if len(reference.undetermined) > 1 else 'is'} undetermined by this bag's motion: "
                    "its error would depend on it (give body_in_base in the setup)")  # fmt: skip
    return None


def _measured_velocity(reference: ReferenceTrack, a: int, b: int, setup: Setup, path, turns: HeadingChanges) -> tuple[float, float] | str:
    """The leg's measured (vx, vθ) binned (:func:`_measured`): with a pose reference's path
    (:func:`reference_path`) its signed part per second, else sample by sample."""
    if path is None:
        return _measured(reference.T[a : b + 1], reference.t_ns[a : b + 1], setup)
    ia, ib = int(np.searchsorted(path[0], a)), int(np.searchsorted(path[0], b))
    return _measured(reference.T[[a, b]], reference.t_ns[[a, b]], setup, signed=float(path[2][ib] - path[2][ia]),
                     heading=turns.change(a, b))


def _not_finite(res: dict, with_raw: bool) -> str | None:
    """A leg whose values are not all finite: a NaN/inf pose in the bag must not turn into a number (or
    a NaN) in the statistics."""
    heading = "heading_sd" not in res  # a position reference's e_theta may be empty (not observed)
    bad = [c for c in _MUST_BE_FINITE + (_MUST_BE_FINITE_RAW if with_raw else ())
           if not np.isfinite(res[c]) and (heading or c not in ("e_theta", "raw_e_theta"))]  # fmt: skip
    return f"non-finite odometry during the leg ({', '.join(bad)})" if bad else None


# --- leg tracks (for the report's plots) ---------------------------------------------------------


class LegTrack(NamedTuple):
    """The raw and the filtered odometry during one leg, each reset to the null pose at its start.

    The samples run from each odometry's pose at the leg's start reference sample to its pose at
    the end one (the pose-at-a-measurement rule of the module docstring), so the first pose is
    exactly [0, 0, 0] and the last one is the leg's ``raw_*`` / ``filt_*`` columns. Times are bag
    receive times (int ns); θ is continuous (unwrapped) over the leg. Without a raw odometry in
    the setup, ``raw`` repeats the filtered one.
    """

    bag: str
    leg: int
    t_start_ns: int
    raw_time_ns: NDArray[np.int64]  # (k,)
    raw: NDArray[np.float64]  # (k, 3): x, y (m), θ (rad) in the leg's start frame
    filt_time_ns: NDArray[np.int64]  # (m,)
    filt: NDArray[np.float64]  # (m, 3)


def _reset_series(track: Track, i0: int, i1: int) -> NDArray[np.float64]:
    pose = p(compose(se2_inv(track.T[i0]), track.T[i0 : i1 + 1]))
    pose[:, 2] = np.unwrap(pose[:, 2])
    return pose


def leg_track(
    tables: dict[str, pd.DataFrame],
    t_start_ns: int,
    t_end_ns: int,
    *,
    bag: str = "",
    leg: int = 0,
    setup: Setup | str | os.PathLike | None = None,
) -> LegTrack:
    """The odometries of one leg (for the report's path and θ(t) plots), reset at the leg start.

    Parameters
    ----------
    tables : dict
        The bag's tables by topic (at least the raw and the filtered odometry), as read by
        :func:`jou_lib.io.bags.read_topics`.
    t_start_ns, t_end_ns : int
        Times of the leg's start and end reference samples (``LEGS.csv`` ``t_start_ns``,
        ``t_end_ns``).
    bag, leg : optional
        Labels carried into the result.
    setup : Setup or path, optional
        Which topics are the odometries (default: the thesis's Jackal).

    Returns
    -------
    LegTrack
        Each odometry from its last message at or before ``t_start_ns`` to its last one at or
        before ``t_end_ns``, as ``T_start⁻¹ T`` (the reset of §6.4.1).
    """
    setup = as_setup(setup)
    t = setup.topics
    filt = Track(tables[t.odom_filtered])
    raw = Track(tables[t.odom_raw]) if t.odom_raw else filt
    return _leg_track(raw, filt, t_start_ns, t_end_ns, bag, leg, (t.odom_raw or t.odom_filtered, t.odom_filtered))


def _leg_track(raw: Track, filt: Track, t_start_ns: int, t_end_ns: int, bag: str, leg: int,
               names: tuple[str, str]) -> LegTrack:  # fmt: skip
    out = {}
    for name, track, topic in (("raw", raw, names[0]), ("filt", filt, names[1])):
        i0, i1 = track.at(t_start_ns), track.at(t_end_ns)
        if i0 < 0 or i1 < i0:
            raise JouError(f"{bag or 'bag'}: {topic}", f"no odometry message at the start of leg {leg}")
        out[name] = (track.time_ns[i0 : i1 + 1].copy(), _reset_series(track, i0, i1))
    return LegTrack(bag, int(leg), int(t_start_ns), out["raw"][0], out["raw"][1], out["filt"][0], out["filt"][1])


def takes_loops(reference: ReferenceTrack, setup: Setup) -> bool:
    """Whether a bag's legs are taken as loops (:func:`pair_loops`): with triplets (measured at stops,
    matched by receive time) and events, the thesis's trajectories; every usable leg otherwise."""
    return reference.by_receive_time and setup.legs.split == "events"


def pair_loops(legs: Sequence[dict]) -> tuple[list[tuple[dict, dict]], list[dict]]:
    """Complete loops of one bag: a forward leg immediately followed by a backward leg.

    "Immediately" counts the intervals between Leica measurements that had motion commands
    (``seq``; an interval without one is a re-measurement at a standstill, not a leg), or the
    leg index when ``seq`` is absent. Returns the loops in order and the legs in none.
    """
    loops, orphans = [], []
    i = 0
    while i < len(legs):
        a = legs[i]
        b = legs[i + 1] if i + 1 < len(legs) else None
        key = "seq" if "seq" in a else "leg"
        if a["direction"] == "forward" and b is not None and b["direction"] == "backward" and b[key] == a[key] + 1:
            loops.append((a, b))
            i += 2
        else:
            orphans.append(a)
            i += 1
    return loops, orphans

