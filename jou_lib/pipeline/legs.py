"""Recordings cut into legs (§4.6.1, §6.4.2): one row per leg, its odometry and reference motion
and the errors (4.47)–(4.54), for any setup (:mod:`jou_lib.io.setup`). The baglist format is
:mod:`jou_lib.io.baglist`, the ``LEGS.csv`` file :mod:`jou_lib.io.formats.legs`, the statistics of
groups of legs :mod:`jou_lib.pipeline.groups`.

**The reference.** With a ``triplets`` reference (the thesis), each message of the reference topic
is a measured triplet of reflectors and gives the pose of the triplet frame, (4.47)–(4.50): the
position reflector's xy, the heading from the rear to the front reflector. A triplet that is
degenerate (NaN, coincident or collinear reflectors) or does not match the setup's layout (its
pairwise distances differ from the layout's by more than ``layout_tolerance``) is unusable. With a
``pose`` reference, each message (or TUM line) is the tracked body's pose; the base's pose is
``T_W_body · body_in_base⁻¹`` (``auto``: estimated per bag, :func:`_body_auto`), and the stamps are
put on the odometry's clock by the setup's ``clock_offset`` and ``clock_rate`` (``auto``: estimated
from the motion, :func:`jou_lib.pipeline.clock.estimate_clock`). Before that the reference is taken
as recorded and cleaned, each step reported (:func:`_pose_reference`): a quaternion off unit norm by
more than :data:`jou_lib.core.geometry.QUATERNION_TOLERANCE` is an error naming the sample, non-finite
samples are dropped, repeated stamps counted once, a clock that steps back cuts the record into parts
aligned on their own; the odometries likewise (their non-finite samples, gaps and clock steps). Gaps
while the robot moves, the joins of parts and non-finite odometry samples are *breaks*: no leg is
taken across one (it is skipped and listed). A distance split cuts legs only where the odometries
cover the reference (:attr:`ReferenceTrack.cover`), along the reference's path over chords of its
own noise level (:func:`reference_path`).

**The legs.** ``split: events`` — a leg runs from one reference sample to the next (the thesis: the
Leica measures at the stops, the robot drives ≈ 3 m between them). ``split: distance`` —
consecutive, non-overlapping legs: a leg starts at a reference sample and ends at the first sample
where the reference's path length since the start reaches ``length`` (accumulated over steps of at
least ``min_step``); the next starts there. Every odometry is reset to the null pose at the leg
start (``T_start⁻¹ T``, the thesis's reset, §6.4.1) and its final pose is compared with the
reference motion ``T_L = T_ref(start)⁻¹ T_ref(end)`` (4.51): ``e = p(T_L⁻¹ T_O)`` (4.54).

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

With triplets and events, a loop is a forward leg followed by the next, backward leg, and
:func:`extract_legs` keeps at most a baglist line's wanted count of complete loops per bag; with
other setups every usable leg is kept and ``loop`` is 0.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..models.accumulator import imu_initialised
from ..io.baglist import Baglist, BaglistEntry, parse_baglist
from ..errors import JouError
from ..io.common import os_reason
from ..io.formats.legs import _INT_COLUMNS, LEG_COLUMNS
from ..core.geometry import (
    MAX_POSITION_M, compose, layout_mismatch, p, pair_distances, pose_from_triplet, se2, se2_inv, se3_inv, triplet_problem, yaw_from_quaternion,
)  # fmt: skip
from ..io.setup import PoseReference, Setup, TripletReference, as_setup

__all__ = [
    "BAG_SUFFIXES",
    "extract_legs",
    "extract_bag_legs",
    "reference_track",
    "ReferenceTrack",
    "LegTrack",
    "leg_track",
    "pair_loops",
    "path_length",
    "reference_path",
    "default_jobs",
]

#: Suffixes of a file given to :func:`extract_legs` that is a bag, not a baglist (a folder is a ROS2 bag).
BAG_SUFFIXES = (".bag", ".db3", ".mcap")

# --- the reference ------------------------------------------------------------------------------


def _triplets(df: pd.DataFrame) -> tuple[NDArray[np.float64], list[str | None]]:
    """(k, 3, 3) triplets of the Leica table and, per message, why it is unusable (or None)."""
    n = len(df)
    if n == 0:
        return np.zeros((0, 3, 3)), []

    def col(name: str) -> NDArray[np.float64]:  # fewer than 3 poses: NaN, a degenerate triplet
        return df[name].to_numpy(float) if name in df.columns else np.full(n, np.nan)

    r = np.stack([np.column_stack([col(f"{c}{i}") for c in "xyz"]) for i in (1, 2, 3)], axis=1)
    extra = [c for c in df.columns if c[:1] in "xyz" and c[1:].isdigit() and int(c[1:]) > 3]
    extra_set = df[extra].notna().any(axis=1).to_numpy() if extra else np.zeros(n, bool)
    problems = []
    for k in range(n):
        if extra_set[k]:
            problems.append("the message has more than the 3 reflectors of a triplet")
        else:
            problems.append(triplet_problem(r[k]))
    return r, problems


class ReferenceTrack(NamedTuple):
    """A bag's reference samples: times on the odometry's clock, poses, and what is wrong with each.

    For triplets ``T`` is the triplet frame in L (4.47)–(4.50) and ``t_ns`` the receive times; for
    a pose reference ``T`` is base_link in the reference's world frame and ``t_ns`` the stamps on the
    odometry's clock (sorted, cleaned). ``problems[k]`` is None for a usable sample, else ``(kind,
    text)`` with kind ``'degenerate'`` or ``'layout'``. ``notes`` report the clock, the body, the
    noise and every fault found. The fields after ``notes`` are a pose reference's (their defaults
    for triplets): the breaks no leg may cross, the odometries' span, the chord spacing, the offset
    at the first stamp, the clock models, the body pose used and its undetermined components, the
    body estimate, the position noise and the path's smoothing.
    """

    t_ns: NDArray[np.int64]
    T: NDArray[np.float64]  # (n, 3, 3), NaN where unusable
    problems: list[tuple[str, str] | None]
    by_receive_time: bool
    side: str  # the triplet side the samples matched ('' for pose references)
    notes: list[str]
    # pose references only (defaults for triplets):
    breaks: tuple[tuple[int, int, str], ...] = ()  # (t0, t1, why) on the odometry's clock: no leg across
    cover: tuple[int, int] | None = None  # the odometries' common span (odometry clock): legs inside it
    step_m: float = 0.0  # the path is accumulated over chords of at least this (m), see path_length
    clock_offset_ns: int | None = None  # the offset applied at the reference's first stamp
    clocks: tuple = ()  # the ClockModel of each part with clock_offset: auto
    body: tuple[float, float, float] | None = None  # body_in_base used
    undetermined: tuple[str, ...] = ()  # components of body_in_base the motion did not determine
    body_fit: object = None  # body_in_base auto: the BodyOffset estimate (jou_lib.pipeline.body_offset)
    noise_m: float = 0.0  # the reference's position noise (1σ per axis, m; :func:`jou_lib.pipeline.clock.noise_sd`)
    smooth_n: int = 1  # samples of the path's smoothing (reference_path), 1: none
    path_noise_m: float = 0.0  # the noise left on the smoothed positions (m)


def _triplet_reference(df: pd.DataFrame, ref: TripletReference, side: str | None, where: str) -> ReferenceTrack:
    r, degenerate = _triplets(df)
    n = len(r)
    problems: list[tuple[str, str] | None] = [("degenerate", d) if d else None for d in degenerate]
    sides = [side] if side else list(ref.reflectors)
    chosen = side or ""
    ok = [k for k in range(n) if problems[k] is None]
    if ok:
        # the side whose layout the usable triplets match best (a baglist names it; a bag alone does not)
        mism = {s: np.array([layout_mismatch(r[k], ref.triplet(s)) for k in ok]) for s in sides}
        best = min(sides, key=lambda s: float(np.median(mism[s])))
        if side is None:
            others = [s for s in sides if s != best and np.allclose(pair_distances(ref.triplet(s)), pair_distances(ref.triplet(best)))]
            chosen = "" if others else best  # a symmetric robot: the distances cannot tell the sides
        for k, m in zip(ok, mism[best]):
            if m > ref.layout_tolerance:
                problems[k] = ("layout", f"its reflector distances differ from the setup's {best} triplet by up to "
                                         f"{m * 1e3:.1f} mm (layout_tolerance {ref.layout_tolerance * 1e3:g} mm)")  # fmt: skip
    T = np.full((n, 3, 3), np.nan)
    usable = [k for k in range(n) if problems[k] is None]
    if usable:
        T[usable] = pose_from_triplet(r[usable])  # (4.47)–(4.50)
    return ReferenceTrack(df["time_ns"].to_numpy(np.int64), T, problems, True, chosen, [])


#: Stamps that go back by more than this (s; or 3 sample periods) are a clock step, not a
#: reordering: the record is cut there into parts, each on its own clock.
STEP_BACK_S = 0.05
#: Consecutive samples further apart than this (s; or 5 sample periods) while the robot moves are a
#: gap: no leg is taken across it. The robot moves across a gap when the stream's own pose changes
#: by more than :data:`GAP_MOVE_M` (or the reference's chord spacing) or :data:`GAP_MOVE_RAD`.
GAP_S = 0.5
GAP_MOVE_M = 0.005
GAP_MOVE_RAD = 0.01
#: At most this many legs per bag (a 1-hour run at 1 m/s in 0.5 m legs is 7200): a leg length far
#: below the reference's own resolution would otherwise cut a leg at every sample.
MAX_LEGS_PER_BAG = 100_000
#: The path of a pose reference is accumulated over chords of at least this many times its
#: position noise (and at least ``legs.min_step``): each chord then adds ``σ²/c`` of noise, a
#: relative bias ``(σ/c)²`` ≤ 0.25 % (see :func:`path_length`).
CHORD_NOISE_FACTOR = 20.0
#: ``body_in_base: auto``: a position component whose standard error exceeds this (m) is not
#: determined by the bag's motion; a yaw whose standard error exceeds :data:`BODY_MAX_SD_YAW` (rad)
#: refuses the bag (it turns every leg's error). With an undetermined position the legs that turn by
#: more than :data:`BODY_MAX_TURN` (rad) are skipped: an error δ of the body's position changes a
#: leg's error by exactly ``2 sin(|Δθ|/2) |δ|`` (Δθ the leg's heading change), nothing on a straight leg.
BODY_MAX_SD_M = 0.01
BODY_MAX_SD_YAW = 0.02
BODY_MAX_TURN = 0.05
#: The Savitzky–Golay window (s) of the body's velocities for ``body_in_base: auto``: long against a
#: tracker's jitter, whose noise in the yaw rate would otherwise shrink x and y toward 0 (the
#: errors-in-variables bias of a regression on a noisy ω: −1 % at 0.1 s with 2 mrad of yaw jitter
#: at 100 Hz, below 0.1 % at 0.3 s).
BODY_SMOOTH_S = 0.3


def _pose_reference_table(bag: Path, ref: PoseReference, tables: dict[str, pd.DataFrame]) -> tuple[NDArray, NDArray, str]:
    """Stamps (ns, the reference's clock) and [x, y, yaw] of the tracked body in the order recorded,
    and the place name; a quaternion that is not a rotation is an error naming the sample."""
    from ..core.geometry import QUATERNION_TOLERANCE, unit_quaternions
    from ..io.formats.tum import read_tum

    if ref.file is not None:
        path = ref.file_for(bag)
        t, pose = read_tum(path)  # normalised, or refused naming the line
        return t, pose, str(path)
    df = tables[ref.topic]
    where = f"{bag.name}: {ref.topic}"
    q, bad = unit_quaternions(df[["qx", "qy", "qz", "qw"]].to_numpy(float)) if len(df) else (np.zeros((0, 4)), [])
    if len(bad):
        k = int(bad[0])
        raw = df[["qx", "qy", "qz", "qw"]].to_numpy(float)[k]
        raise JouError(where, f"message {k + 1} (stamp {int(df['stamp_ns'].iloc[k])} ns): the quaternion's norm is "
                              f"{np.linalg.norm(raw):.6g}, not 1 within {QUATERNION_TOLERANCE:g}: not a rotation "
                              f"({len(bad)} such message(s))")  # fmt: skip
    yaw = yaw_from_quaternion(q[:, 0], q[:, 1], q[:, 2], q[:, 3])
    return df["stamp_ns"].to_numpy(np.int64), np.column_stack([df["x"].to_numpy(float), df["y"].to_numpy(float), yaw]), where


def _median_period_ns(t: NDArray[np.int64]) -> float:
    d = np.diff(t)
    d = d[d > 0]
    return float(np.median(d)) if len(d) else 0.0


def _clean_stream(t: NDArray[np.int64], pose: NDArray[np.float64], where: str, what: str, notes: list[str]
                  ) -> list[tuple[NDArray[np.int64], NDArray[np.float64]]]:  # fmt: skip
    """A stream in recorded order cut into parts on one clock each, sorted, with repeats and
    non-finite samples dropped; every drop and cut is noted."""
    finite = np.all(np.isfinite(pose), axis=1)
    if not finite.all():
        first = int(np.flatnonzero(~finite)[0])
        notes.append(f"{where}: {int((~finite).sum())} non-finite {what} sample(s) dropped (the first: sample {first + 1}, "
                     f"stamp {int(t[first])} ns); the legs around them are kept")  # fmt: skip
    far = finite & ~_plausible(pose)
    if far.any():
        first = int(np.flatnonzero(far)[0])
        notes.append(f"{where}: {int(far.sum())} {what} sample(s) beyond {MAX_POSITION_M:g} m (MAX_POSITION_M: no "
                     f"measurement) dropped (the first: sample {first + 1}, stamp {int(t[first])} ns, position "
                     f"{float(np.max(np.abs(pose[first, :2]))):.3g} m); the legs around them are kept")  # fmt: skip
    finite &= ~far
    t, pose = t[finite], pose[finite]
    if len(t) == 0:
        return []
    period = _median_period_ns(np.sort(t))
    tol = max(STEP_BACK_S * 1e9, 3 * period)
    d = np.diff(t)
    cuts = np.flatnonzero(d < -tol) + 1
    for c in cuts:  # the clock's jump: where the sample would have been, less where it is stamped
        notes.append(f"{where}: the {what} stamps step back {(t[c - 1] + period - t[c]) * 1e-9:.3f} s at sample {c + 1} "
                     f"(a clock step): the record is cut there")  # fmt: skip
    parts, repeats = [], 0
    for a, b in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [len(t)]])):
        tt, pp = t[a:b], pose[a:b]
        order = np.argsort(tt, kind="stable")  # small reorderings: sorted, as header stamps jitter
        tt, pp = tt[order], pp[order]
        keep = np.concatenate([[True], np.diff(tt) > 0])
        repeats += int((~keep).sum())
        parts.append((tt[keep], pp[keep]))
    if repeats:
        notes.append(f"{where}: {repeats} repeated {what} stamp(s) counted once (the first sample kept)")
    return parts


def _plausible(pose: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Samples whose position lies within :data:`MAX_POSITION_M` (NaN compares False)."""
    with np.errstate(invalid="ignore"):
        return np.all(np.abs(pose[:, :2]) <= MAX_POSITION_M, axis=1)


def _gaps(t: NDArray[np.int64], pose: NDArray[np.float64], move_m: float, what: str) -> list[tuple[int, int, str]]:
    """The gaps of one sorted stream while the robot moves: (t0, t1, why)."""
    if len(t) < 2:
        return []
    limit = max(GAP_S * 1e9, 5 * _median_period_ns(t))
    out = []
    for k in np.flatnonzero(np.diff(t) > limit):
        dxy = float(np.hypot(*(pose[k + 1, :2] - pose[k, :2])))
        dth = abs(float(np.angle(np.exp(1j * (pose[k + 1, 2] - pose[k, 2])))))
        if dxy > move_m or dth > GAP_MOVE_RAD:
            out.append((int(t[k]), int(t[k + 1]), f"a gap of {(t[k + 1] - t[k]) * 1e-9:.2f} s in {what} while the robot "
                                                  f"moves ({dxy * 1e3:.0f} mm, {dth:.2f} rad across it)"))  # fmt: skip
    return out


def _odometry_stream(df: pd.DataFrame, topic: str, bag: str, notes: list[str]) -> tuple[NDArray[np.int64], NDArray[np.float64], list]:
    """An odometry by header stamp for a pose reference: its longest part on one clock (a clock step
    drops the rest, noted), non-finite samples dropped (noted; the legs touching them are broken
    there) and its gaps while moving."""
    t = df["stamp_ns"].to_numpy(np.int64)
    pose = p(_planar(df)) if len(df) else np.zeros((0, 3))
    where = f"{bag}: {topic}"
    finite = np.all(np.isfinite(pose), axis=1)
    far = finite & ~_plausible(pose)
    breaks = [(int(x), int(x), f"a non-finite odometry sample ({topic}) at {int(x)} ns") for x in t[~finite]]
    breaks += [(int(x), int(x), f"an odometry sample ({topic}) beyond {MAX_POSITION_M:g} m at {int(x)} ns") for x in t[far]]
    parts = _clean_stream(t, pose, where, "odometry", notes)
    if not parts:
        return np.zeros(0, np.int64), np.zeros((0, 3)), breaks
    k = int(np.argmax([pt[0][-1] - pt[0][0] for pt in parts]))
    if len(parts) > 1:
        lost = sum(len(pt[0]) for i, pt in enumerate(parts) if i != k)
        notes.append(f"{where}: only the longest part on one clock is used ({lost} samples of the others dropped)")
    tt, pp = parts[k]
    if len(pp):
        pp = pp.copy()
        pp[:, 2] = np.unwrap(pp[:, 2])
    return tt, pp, breaks + _gaps(tt, pp, GAP_MOVE_M, topic)


def _signed_distance(pose: NDArray[np.float64]) -> NDArray[np.float64]:
    """The signed driven distance since the first sample: increments projected on the heading."""
    step = np.diff(pose[:, :2], axis=0)
    ds = step[:, 0] * np.cos(pose[:-1, 2]) + step[:, 1] * np.sin(pose[:-1, 2])
    return np.concatenate([[0.0], np.cumsum(ds)])


def _base(body: NDArray[np.float64], body_in_base) -> NDArray[np.float64]:
    """base_link = body · body_in_base⁻¹, as [x, y, yaw] (n, 3)."""
    return p(compose(se2(body[:, 0], body[:, 1], body[:, 2]), se2_inv(se2(*body_in_base))))


def _body_auto(parts_odo: list[tuple[NDArray, NDArray]], parts_body: list[NDArray], odo_t: NDArray, odo_dist: NDArray,
               where: str, notes: list[str]) -> tuple[tuple[float, float, float], tuple[str, ...], object]:  # fmt: skip
    """``body_in_base: auto`` of one bag (the reference's parts already on the odometry's clock)."""
    from .body_offset import body_motion, solve_body_in_base

    motions = []
    for (t, _), body in zip(parts_odo, parts_body):
        if len(t) >= 5:
            motions.append(body_motion(t, body, odo_t_ns=odo_t, odo_distance=odo_dist, smooth_s=BODY_SMOOTH_S, where=where))
    if not motions:
        raise JouError(where, "body_in_base auto: no part of the reference to estimate it on; give body_in_base [x, y, yaw]")
    try:
        b = solve_body_in_base(motions, where)
    except JouError as err:
        raise JouError(where, f"body_in_base auto: {err.what}; give body_in_base [x, y, yaw] in the setup") from None
    if not b.sd_yaw <= BODY_MAX_SD_YAW:
        raise JouError(where, f"body_in_base auto: this bag's motion fixes the body's yaw only to ±{np.degrees(b.sd_yaw):.2f} deg "
                              f"(more than {np.degrees(BODY_MAX_SD_YAW):.2f}): it needs straight driving too (on a circle of one "
                              "curvature the yaw and x trade off); give body_in_base [x, y, yaw]")  # fmt: skip
    x_ok = b.x_identified and b.sd_x <= BODY_MAX_SD_M
    y_ok = b.y_identified and b.sd_y <= BODY_MAX_SD_M
    undetermined = tuple(c for c, ok in (("x", x_ok), ("y", y_ok)) if not ok)

    def comp(name: str, v: float, sd: float, ok: bool, why: str) -> str:
        if ok:
            return f"{name} {v * 1e3:+.1f} ± {sd * 1e3:.1f} mm"
        return f"{name} undetermined by this bag's motion ({why}): 0 used"

    def why(identified: bool, sd: float, needs: str) -> str:
        return "no turning" if not identified else f"±{sd * 1e3:.0f} mm; it needs {needs}"

    nx = why(b.x_identified, b.sd_x, "turns")
    ny = why(b.y_identified, b.sd_y, "turns at more than one curvature, or on the spot")
    text = (f"{where}: body_in_base auto: {comp('x', b.x, b.sd_x, x_ok, nx)}, {comp('y', b.y, b.sd_y, y_ok, ny)}, "
            f"yaw {np.degrees(b.yaw):+.2f} ± {np.degrees(b.sd_yaw):.2f} deg ({b.n_samples} moving samples, lateral residual "
            f"{b.lateral_rms * 1e3:.1f} mm/s)")  # fmt: skip
    if undetermined:
        text += (f"; an error δ in {' and '.join(undetermined)} changes a leg's error by 2 sin(|Δθ|/2)·|δ|: legs turning by more "
                 f"than {BODY_MAX_TURN:g} rad are skipped")  # fmt: skip
    notes.append(text)
    return (b.x if x_ok else 0.0, b.y if y_ok else 0.0, float(b.yaw)), undetermined, b


def _pose_reference(bag: Path, setup: Setup, tables: dict[str, pd.DataFrame]) -> ReferenceTrack:
    """A pose reference on the odometry's clock (module docstring); what was done is in the notes."""
    from .clock import DEFAULT_MIN_OVERLAP_S, apply_clock, estimate_clock, noise_sd

    ref = setup.reference
    t_in, body_in, where = _pose_reference_table(bag, ref, tables)
    if len(t_in) == 0:
        raise JouError(where, "the reference has no samples")
    notes: list[str] = []
    parts = _clean_stream(t_in, body_in, where, "reference", notes)
    if not parts:
        raise JouError(where, "the reference has no finite samples")
    # the odometries: the filtered one is the clock's partner; both give the span legs may cover
    o_topics = [setup.topics.odom_filtered] + ([setup.topics.odom_raw] if setup.topics.odom_raw else [])
    breaks: list[tuple[int, int, str]] = []
    streams = {}
    for topic in o_topics:
        streams[topic] = _odometry_stream(tables[topic], topic, bag.name, notes)
        breaks += streams[topic][2]
    o_t, o_pose, _ = streams[setup.topics.odom_filtered]
    if len(o_t) < 2:
        raise JouError(f"{bag.name}: {setup.topics.odom_filtered}", "fewer than 2 finite odometry samples")
    cover = (max(int(streams[k][0][0]) for k in o_topics if len(streams[k][0])),
             min(int(streams[k][0][-1]) for k in o_topics if len(streams[k][0])))  # fmt: skip
    auto_clock = ref.clock_offset is None
    if len(parts) > 1 and not auto_clock:
        raise JouError(where, "the reference's clock steps back (see above): a fixed clock_offset cannot hold on both sides "
                              "of the step; use clock_offset: auto (each part is aligned on its own)")  # fmt: skip
    if auto_clock:
        short = [k for k, (t, _) in enumerate(parts) if (t[-1] - t[0]) * 1e-9 < DEFAULT_MIN_OVERLAP_S]
        if short and len(short) < len(parts):
            notes.append(f"{where}: {len(short)} part(s) of the reference shorter than {DEFAULT_MIN_OVERLAP_S:g} s between clock "
                         f"steps dropped ({sum(len(parts[k][0]) for k in short)} samples): too short to align their clocks")  # fmt: skip
            parts = [pt for k, pt in enumerate(parts) if k not in short]
    label = (lambda k: where if len(parts) == 1 else f"{where} (part {k + 1} of {len(parts)})")

    def clock_of(k: int, t: NDArray[np.int64], pose: NDArray[np.float64]):
        if auto_clock:
            return estimate_clock(t, pose, o_t, o_pose, rate=ref.clock_rate, search_s=ref.clock_search, where=label(k))
        return None

    def mapped(k: int, t: NDArray[np.int64], model) -> NDArray[np.int64]:
        if model is not None:
            return model.to_odometry(t)
        off = int(round(ref.clock_offset * 1e9))
        span = (int(t[0]) + off, int(t[-1]) + off)  # Python ints: an overflow is seen, not wrapped
        if not all(-(2**63) <= x < 2**63 for x in span):
            raise JouError(setup.where("reference.clock_offset"), f"{ref.clock_offset:+g} s moves {where}'s stamps "
                                                                  f"({int(t[0])} … {int(t[-1])} ns) outside int64 nanoseconds")  # fmt: skip
        return apply_clock(t, off, ref.clock_rate, int(t[0]))

    body_in_base = ref.body_in_base
    undetermined: tuple[str, ...] = ()
    body_fit = None
    first_pass = [clock_of(k, t, pose if body_in_base is None else _base(pose, body_in_base)) for k, (t, pose) in enumerate(parts)]
    if body_in_base is None:
        raw = setup.topics.odom_raw or setup.topics.odom_filtered
        d_t, d_pose, _ = streams[raw]
        body_in_base, undetermined, body_fit = _body_auto([(mapped(k, t, m), None) for k, ((t, _), m) in enumerate(zip(parts, first_pass))],
                                                [pose for _, pose in parts], d_t, _signed_distance(d_pose), where, notes)  # fmt: skip
        # the clock again on base_link's motion: the body's speed differs from the base's on turns
        clocks = [clock_of(k, t, _base(pose, body_in_base)) for k, (t, pose) in enumerate(parts)]
    else:
        clocks = first_pass
    ts, Ts, first_offset = [], [], None
    for k, ((t, pose), model) in enumerate(zip(parts, clocks)):
        tm = mapped(k, t, model)
        if model is not None:
            notes.append(model.summary())
        elif k == 0 and (ref.clock_offset or ref.clock_rate != 1.0):
            rate = f", rate {ref.clock_rate:g}" if ref.clock_rate != 1.0 else ""
            notes.append(f"{where}: clock offset {ref.clock_offset:+.6f} s{rate} (from the setup)")
        if first_offset is None:
            first_offset = int(tm[0] - t[0])
        base = _base(pose, body_in_base)
        if k:  # no leg across the join of two parts
            breaks.append((int(ts[-1][-1]), int(tm[0]), f"the reference's clock step between parts {k} and {k + 1}"))
        ts.append(tm)
        Ts.append(base)
    t_all = np.concatenate(ts)
    base_all = np.concatenate(Ts)
    order = np.argsort(t_all, kind="stable")
    t_all, base_all = t_all[order], base_all[order]
    keep = np.concatenate([[True], np.diff(t_all) > 0])  # parts that overlap once on the odometry's clock
    t_all, base_all = t_all[keep], base_all[keep]
    # the chord spacing from the reference's own position noise (module docstring of path_length)
    sigma = float(np.nanmedian([math.sqrt(0.5 * (noise_sd(b[:, 0]) ** 2 + noise_sd(b[:, 1]) ** 2)) for b in Ts if len(b) > 8] or [0.0]))
    sigma = sigma if math.isfinite(sigma) else 0.0
    smooth_n, sigma_s = _path_smoothing(t_all, base_all[:, :2], sigma)
    step = max(setup.legs.min_step, CHORD_NOISE_FACTOR * sigma_s)
    if step > setup.legs.min_step:
        smooth = (f"smoothed over {smooth_n} samples to {sigma_s * 1e3:.2f} mm, then " if smooth_n > 1 else "")
        notes.append(f"{where}: position noise {sigma * 1e3:.2f} mm (third differences): the path is {smooth}accumulated "
                     f"over chords of at least {step * 1e3:.1f} mm ({CHORD_NOISE_FACTOR:g} × the noise; legs.min_step "
                     f"{setup.legs.min_step * 1e3:g} mm)")  # fmt: skip
    for t0, t1, why in _gaps(t_all, base_all, max(step, GAP_MOVE_M), f"the reference ({ref.topic or 'file'})"):
        breaks.append((t0, t1, why))
    T = se2(base_all[:, 0], base_all[:, 1], base_all[:, 2])
    return ReferenceTrack(t_all, T, [None] * len(t_all), False, "", notes, tuple(sorted(breaks)), cover, float(step),
                          first_offset, tuple(c for c in clocks if c is not None), tuple(float(v) for v in body_in_base),
                          undetermined, body_fit, sigma, smooth_n, sigma_s)  # fmt: skip


def reference_track(bag: str | os.PathLike, setup: Setup | str | os.PathLike | None = None, *, side: str | None = None,
                    tables: dict[str, pd.DataFrame] | None = None) -> ReferenceTrack:  # fmt: skip
    """The reference samples of a bag (see :class:`ReferenceTrack`), for the setup's reference kind."""
    setup = as_setup(setup)
    bag = Path(bag)
    if tables is None:
        tables = _read_bag(bag, setup=setup)
    ref = setup.reference
    if isinstance(ref, TripletReference):
        return _triplet_reference(tables[ref.topic], ref, side, bag.name)
    return _pose_reference(bag, setup, tables)


# --- odometry tracks ------------------------------------------------------------------------------


def _planar(df: pd.DataFrame) -> NDArray[np.float64]:
    """SE(2) stack of a pose table (x, y and the yaw of qx qy qz qw)."""
    yaw = yaw_from_quaternion(df["qx"].to_numpy(), df["qy"].to_numpy(), df["qz"].to_numpy(), df["qw"].to_numpy())
    return se2(df["x"].to_numpy(float), df["y"].to_numpy(float), yaw)


class _Track:
    """An odometry-like pose track: receive times, header stamps and SE(2) poses."""

    def __init__(self, df: pd.DataFrame) -> None:
        self.time_ns = df["time_ns"].to_numpy(np.int64)
        self.stamp_ns = df["stamp_ns"].to_numpy(np.int64)
        self.T = _planar(df) if len(df) else np.zeros((0, 3, 3))
        self.xy = self.T[:, :2, 2]
        self._by_stamp = None

    def at(self, t_ns: int) -> int:
        """Index of the last message received at or before ``t_ns`` (−1 if none)."""
        return int(np.searchsorted(self.time_ns, t_ns, side="right")) - 1

    def relative(self, i0: int, i1: int) -> NDArray[np.float64]:
        """``T_start⁻¹ T_end``: the final pose with the odometry reset at the leg start."""
        return compose(se2_inv(self.T[i0]), self.T[i1])

    def reset_xy(self, i0: int, i1: int) -> NDArray[np.float64]:
        """Positions of samples i0 … i1 in the frame of sample i0."""
        return compose(se2_inv(self.T[i0]), self.T[i0 : i1 + 1])[:, :2, 2]

    def by_stamp(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Header stamps (sorted, stable; repeats dropped) and [x, y, continuous θ] at them."""
        if self._by_stamp is None:
            order = np.argsort(self.stamp_ns, kind="stable")
            t = self.stamp_ns[order]
            keep = np.concatenate([[True], np.diff(t) > 0]) if len(t) else np.zeros(0, bool)
            pose = p(self.T[order][keep]) if keep.any() else np.zeros((0, 3))
            if len(pose):
                pose[:, 2] = np.unwrap(pose[:, 2])
            self._by_stamp = (t[keep], pose)
        return self._by_stamp

    def interp(self, t_ns: NDArray[np.int64] | int) -> NDArray[np.float64]:
        """SE(2) poses at header-stamp times ``t_ns`` (linear in x, y and the continuous θ); NaN
        outside the stamps' span."""
        t, pose = self.by_stamp()
        q = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
        out = np.full((len(q), 3), np.nan)
        if len(t) >= 2:
            inside = (q >= t[0]) & (q <= t[-1])
            x = (q[inside] - t[0]).astype(float)  # relative ns keep the interpolation exact enough
            tt = (t - t[0]).astype(float)
            for c in range(3):
                out[inside, c] = np.interp(x, tt, pose[:, c])
        return se2(out[:, 0], out[:, 1], out[:, 2])


class _ViveTrack:
    """The Vive poses T_V_T (SE(3)) of a bag, projected to the robot's planar motion.

    The Vive frame V need not have z up (SteamVR's is y-up), so its poses are not projected
    directly: the relative motion of the tracker, ``T_V_T(t0)⁻¹ T_V_T(t1)``, is expressed in
    the robot frame through the tracker's mount (``T_R_T · … · T_R_T⁻¹``, the setup's
    ``vive.tracker_in_base``), whose z axis is vertical, and projected to SE(2) there: x, y of
    the translation and the yaw ``arctan2(R21, R11)`` of the rotation.
    """

    def __init__(self, df: pd.DataFrame, T_R_tracker: NDArray[np.float64]) -> None:
        from scipy.spatial.transform import Rotation

        self.time_ns = df["time_ns"].to_numpy(np.int64)
        self.T_R_tracker = np.asarray(T_R_tracker, dtype=float)
        n = len(df)
        q = df[["qx", "qy", "qz", "qw"]].to_numpy(float)
        norm = np.linalg.norm(q, axis=1)
        ok = np.isfinite(norm) & (norm > 1e-9)
        self.T = np.full((n, 4, 4), np.nan)
        if ok.any():
            self.T[ok, :3, :3] = Rotation.from_quat(q[ok] / norm[ok, None]).as_matrix()
        self.T[:, :3, 3] = df[["x", "y", "z"]].to_numpy(float)
        self.T[:, 3, :] = (0.0, 0.0, 0.0, 1.0)

    def at(self, t_ns: int) -> int:
        return int(np.searchsorted(self.time_ns, t_ns, side="right")) - 1

    def relative(self, i0: int, i1: int) -> NDArray[np.float64]:
        """Planar pose [x, y, θ] of the robot's motion between samples i0 and i1."""
        M = compose(self.T_R_tracker, se3_inv(self.T[i0]), self.T[i1], se3_inv(self.T_R_tracker))
        return np.array([M[0, 3], M[1, 3], np.arctan2(M[1, 0], M[0, 0])])


# --- reading a bag ---------------------------------------------------------------------------------


_POSE_COLUMNS = ("x", "y", "qx", "qy", "qz", "qw")


def _required_topics(setup: Setup) -> list[str]:
    """The topics extraction needs, in the order a missing one is reported."""
    t, ref = setup.topics, setup.reference
    need = [t.odom_raw, t.odom_filtered] if t.odom_raw else [t.odom_filtered]
    if setup.groups.by == "command":
        need.append(t.cmd_vel)
    if ref.topic is not None:
        need.append(ref.topic)
    return list(dict.fromkeys(need))


def _read_bag(bag: Path, salvage: bool = False, notes: list[str] | None = None, *, setup: Setup | None = None) -> dict[str, pd.DataFrame]:
    """The tables of one bag: the setup's required topics (JouError naming the missing one) and
    the Vive where recorded.

    ``salvage``: a bag that cannot be opened (cut short, its index lost) is read up to its last
    complete chunk (:func:`jou_lib.io.bags.salvage_bag`), and what was lost is added to ``notes``.
    """
    from ..io.bags import list_topics, read_topics, salvage_bag  # only the bag package imports rosbags

    setup = as_setup(setup)
    bag = Path(bag)
    try:
        present = list_topics(bag)  # the bag's index only
    except JouError:
        if not salvage or bag.suffix != ".bag":
            raise
        try:  # cleaned up at exit even if a signal comes between here and the with
            tmpdir = tempfile.TemporaryDirectory(prefix="jou-salvage-")
        except OSError as err:
            raise JouError(str(bag), f"salvage: cannot create a temporary folder in {tempfile.gettempdir()}: {os_reason(err)}") from err
        with tmpdir as tmp:
            try:
                report = salvage_bag(bag, Path(tmp) / bag.name)
            except JouError as err:
                if not err.where.startswith(tmp):
                    raise
                raise JouError(str(bag), f"salvage: cannot write the salvaged bag in {tempfile.gettempdir()}: {err.what}") from err
            if notes is not None:
                notes.append(f"salvage: {report}")
            return _read_bag(Path(tmp) / bag.name, setup=setup)
    required = _required_topics(setup)
    for topic in required:
        if topic not in present:
            have = ", ".join(sorted(present)) or "none"
            raise JouError(f"{bag.name}: {topic}", f"topic missing from the bag (topics present: {have})")
    vive = setup.topics.vive if setup.tracker_in_base is not None else None
    wanted = list(required) + ([vive] if vive and vive in present and vive not in required else [])
    tables = read_topics(bag, wanted)
    t, ref = setup.topics, setup.reference
    checks = [(t.odom_raw, _POSE_COLUMNS), (t.odom_filtered, _POSE_COLUMNS)]
    if setup.groups.by == "command":
        checks.append((t.cmd_vel, ("vx", "wz")))
    checks.append((vive, _POSE_COLUMNS))
    if isinstance(ref, PoseReference) and ref.topic is not None:
        checks.append((ref.topic, _POSE_COLUMNS))
    for topic, cols in checks:
        if topic is None or topic not in tables:
            continue
        missing = [c for c in cols if c not in tables[topic].columns]
        if missing:
            msgtype = tables[topic].attrs.get("msgtype", "?")
            raise JouError(f"{bag.name}: {topic}", f"type {msgtype} lacks the field(s) {', '.join(missing)}")
    if isinstance(ref, TripletReference) and "x1" not in tables[ref.topic].columns and len(tables[ref.topic]):
        msgtype = tables[ref.topic].attrs.get("msgtype", "?")
        raise JouError(f"{bag.name}: {ref.topic}", f"type {msgtype} is not a PoseArray of reflectors")
    return tables


# --- one leg ---------------------------------------------------------------------------------------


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


def _bin(value: float, edges: Sequence[float]) -> tuple[float, float] | None:
    """The bin [lo, hi) of ``value`` (the last bin closed), or None outside the edges."""
    i = int(np.searchsorted(edges, value, side="right")) - 1
    if value == edges[-1]:
        i = len(edges) - 2
    if not 0 <= i < len(edges) - 1:
        return None
    return float(edges[i]), float(edges[i + 1])


def _chord_path(xy: NDArray[np.float64], step: float, heading: NDArray[np.float64] | None = None, noise: float = 0.0
                ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:  # fmt: skip
    """Cumulative path (and, with ``heading``, signed path) over chords of at least ``step`` (see
    :func:`path_length`); with ``noise`` σ (white, per axis) each chord c counts ``c − σ²/c`` (the
    noise across it lengthens it by that on average).

    Written by hand: a running anchor (the last chord's end) is a sequential scan that numpy has no
    primitive for. The scan finds the chord ends alone, on Python floats; then every sample's
    distance from its anchor, sign and path are computed with numpy at once — the numbers of a
    sample-by-sample scan with numpy scalars, to the bit (``tests/test_chord_path.py``), ~20× faster.
    """
    xy = np.asarray(xy, dtype=float)
    n = len(xy)
    out = np.zeros(n)
    signed = np.zeros(n) if heading is not None else None
    if n < 2:
        return out, signed
    x, y = xy[:, 0].tolist(), xy[:, 1].tolist()
    hypot = math.hypot  # within an ulp of numpy's hypot; numpy decides at the threshold itself
    near_lo, near_hi = step * (1 - 1e-12), step * (1 + 1e-12)
    ends = []
    ax, ay = x[0], y[0]
    for k in range(1, n):
        d = hypot(x[k] - ax, y[k] - ay)
        if d >= near_lo:
            if d < near_hi and float(np.hypot(np.float64(x[k] - ax), np.float64(y[k] - ay))) < step:
                continue
            ends.append(k)
            ax, ay = x[k], y[k]
    idx = np.arange(n)
    is_end = np.zeros(n, dtype=bool)
    is_end[ends] = True
    last = np.maximum.accumulate(np.where(is_end, idx, 0))  # the last chord end at or before each sample
    ref = last[:-1]  # samples 1 .. n-1 measure from the last chord end before them
    k = idx[1:]
    dv = xy[k] - xy[ref]
    d = np.hypot(dv[:, 0], dv[:, 1])
    if heading is not None:  # forward or backward: the chord along the mean heading of its ends
        ch, sh = np.cos(heading), np.sin(heading)
        sgn = np.where(dv[:, 0] * (ch[ref] + ch[k]) + dv[:, 1] * (sh[ref] + sh[k]) < 0, -1.0, 1.0)
    else:
        sgn = np.ones(n - 1)
    end = is_end[1:]
    chord = d[end] - noise * noise / d[end] if noise > 0 else d[end]
    total_at = np.zeros(n)  # the path up to each chord end (0 at the first sample)
    total_at[np.asarray(ends, dtype=np.int64)] = np.cumsum(chord)
    out[1:] = np.where(end, total_at[1:], total_at[ref] + d)
    if signed is not None:
        signed_at = np.zeros(n)
        signed_at[np.asarray(ends, dtype=np.int64)] = np.cumsum(sgn[end] * chord)
        signed[1:] = np.where(end, signed_at[1:], signed_at[ref] + sgn * d)
    return np.maximum.accumulate(out), signed


def path_length(xy: NDArray[np.float64], min_step: float = 0.0) -> NDArray[np.float64]:
    """Cumulative path length (m) along positions (n, 2).

    ``min_step`` > 0: the path is accumulated over **chords** of at least ``min_step``: from the
    last counted point to the first sample at least ``min_step`` from it (which becomes the next
    counted point); a sample in between carries the length at the last counted point plus its
    distance from it (the result is made non-decreasing). Why chords: a reference with position
    noise σ (per axis) that is summed sample by sample adds about ``σ²/Δ`` per step of length Δ
    (its noise across the path), a relative bias ``(σ/Δ)²`` that grows without bound as the robot
    slows or the rate rises (0.5 mm at 100 Hz at 0.05 m/s: Δ = 0.5 mm, +20–35 % measured); over
    chords of length c it is ``(σ/c)²`` whatever the rate and speed (the noise along the path
    telescopes: each chord starts where the last ended), and a robot standing still adds nothing
    as long as c is well above σ. A chord cuts an arc of radius r short by ``c²/(24 r²)``
    (relative): 0.04 % for 4 cm chords on a 0.4 m circle. A pose reference chooses c from its own
    noise level (:data:`CHORD_NOISE_FACTOR`, :func:`jou_lib.pipeline.clock.noise_sd`).

    >>> path_length(np.array([[0, 0], [0.3, 0], [0.6, 0], [0.9, 0.0]]), 0.5).round(3).tolist()
    [0.0, 0.3, 0.6, 0.9]
    """
    xy = np.asarray(xy, dtype=float)
    if len(xy) == 0:
        return np.zeros(0)
    if min_step <= 0:
        step = np.hypot(*np.diff(xy, axis=0).T)
        return np.concatenate([[0.0], np.cumsum(step)])
    return _chord_path(xy, min_step)[0]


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
    bx, bt = _bin(vx, g.vx_edges), _bin(vth, g.vtheta_edges)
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


def _columns(vx, vth, imu_ok, distance, T_filt, T_raw, vive_pose, T_L, d0) -> dict:
    """The per-leg columns of :data:`LEG_COLUMNS` from the leg's motions."""
    ref = p(T_L)  # p(T_L), (4.51)–(4.52)
    e = p(compose(se2_inv(T_L), T_filt))  # (4.54)
    e_raw = p(compose(se2_inv(T_L), T_raw)) if T_raw is not None else np.full(3, np.nan)
    f = p(T_filt)
    rw = p(T_raw) if T_raw is not None else np.full(3, np.nan)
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


def _vive_pose(vive: _ViveTrack | None, t0: int, t1: int) -> NDArray[np.float64]:
    if vive is not None and len(vive.time_ns):
        v0, v1 = vive.at(t0), vive.at(t1)
        if 0 <= v0 < v1:
            return vive.relative(v0, v1)
    return np.full(3, np.nan)


def _triplet_leg(raw: _Track | None, filt: _Track, vive, vel, T_ref0, T_ref1, t0: int, t1: int, d0: float) -> dict | str:
    """One leg between two triplet measurements: the pose-at-a-measurement rule (module docstring)."""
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
    T_L = compose(se2_inv(T_ref0), T_ref1)  # (4.51)
    distance = float(np.sum(np.hypot(*np.diff(track.xy[i0 : i1 + 1], axis=0).T)))
    return _columns(vel[0], vel[1], imu_ok, distance, T_filt, T_raw, _vive_pose(vive, t0, t1), T_L, d0)


def _pose_leg(raw: _Track | None, filt: _Track, vive, vel, T_ref0, T_ref1, t0: int, t1: int, d0: float) -> dict | str:
    """One leg of a pose reference: the odometries interpolated by header stamp to the leg ends."""
    F = filt.interp(np.array([t0, t1]))
    if not np.all(np.isfinite(F)):
        return "the filtered odometry does not cover the leg (its stamps end before or start after it)"
    T_filt = compose(se2_inv(F[0]), F[1])
    T_raw = None
    track = filt
    imu_ok = True
    if raw is not None:
        R = raw.interp(np.array([t0, t1]))
        if not np.all(np.isfinite(R)):
            return "the raw odometry does not cover the leg (its stamps end before or start after it)"
        T_raw = compose(se2_inv(R[0]), R[1])
        track = raw
        ts = raw.stamp_ns
        sel = (ts > t0) & (ts < t1)
        raw_xy = np.vstack([[0.0, 0.0], compose(se2_inv(R[0]), raw.T[sel])[:, :2, 2], T_raw[:2, 2]])
        raw_ts = np.concatenate([[t0], ts[sel], [t1]])
        fs = filt.stamp_ns
        fsel = (fs > t0) & (fs < t1)
        f_xy = np.vstack([[0.0, 0.0], compose(se2_inv(F[0]), filt.T[fsel])[:, :2, 2], T_filt[:2, 2]])
        f_ts = np.concatenate([[t0], fs[fsel], [t1]])
        imu_ok = _imu_state(raw_xy, raw_ts, f_xy, f_ts)
        if imu_ok is None:
            return "IMU state undecided: the raw odometry drove less than 5 cm during the leg"
    ts = track.stamp_ns
    sel = (ts > t0) & (ts < t1)
    ends = track.interp(np.array([t0, t1]))[:, :2, 2]
    xy = np.vstack([ends[:1], track.xy[sel], ends[1:]])
    distance = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
    T_L = compose(se2_inv(T_ref0), T_ref1)  # (4.51)
    return _columns(vel[0], vel[1], imu_ok, distance, T_filt, T_raw, _vive_pose(vive, t0, t1), T_L, d0)


#: Leg values that must be finite for a leg to be used.
_MUST_BE_FINITE = ("filt_x", "filt_y", "filt_theta", "e_x", "e_y", "e_theta", "distance")
_MUST_BE_FINITE_RAW = ("raw_x", "raw_y", "raw_theta")


#: A noisy pose reference's positions are smoothed for its path (not for the legs' poses) by a
#: quadratic Savitzky–Golay filter long enough to bring a sample's noise down to about
#: :data:`PATH_NOISE_M`, but no longer than :data:`PATH_SMOOTH_MAX_S` nor than the time the robot
#: takes to drive :data:`PATH_SMOOTH_MAX_M` at its 95th-percentile speed (a quadratic fit over an
#: arc of angle φ moves it by ≈ r φ⁴/100: nothing at 5 cm of a 0.4 m circle).
PATH_NOISE_M = 2.5e-4
PATH_SMOOTH_MAX_S = 1.0
PATH_SMOOTH_MAX_M = 0.05


def _path_smoothing(t: NDArray[np.int64], xy: NDArray[np.float64], sigma: float) -> tuple[int, float]:
    """(window in samples, the noise left per sample) of the path smoothing of :data:`PATH_NOISE_M`."""
    from scipy.signal import savgol_coeffs

    period = _median_period_ns(t) * 1e-9
    if not (sigma > 0 and period > 0) or len(t) < 5:
        return 1, sigma
    lag = max(1, int(round(0.2 / period)))  # speeds over 0.2 s: the noise hardly counts
    v = np.hypot(*(xy[lag:] - xy[:-lag]).T) / (lag * period) if len(xy) > lag else np.zeros(1)
    v95 = float(np.percentile(v, 95)) if len(v) else 0.0
    w = int(math.ceil((1.5 * sigma / PATH_NOISE_M) ** 2))
    w = min(w, int(PATH_SMOOTH_MAX_S / period), int(PATH_SMOOTH_MAX_M / (v95 * period)) if v95 > 0 else w, len(t))
    w = w if w % 2 else w - 1
    if w < 5:
        return 1, sigma
    return w, sigma * float(np.linalg.norm(savgol_coeffs(w, 2)))


#: The last reference_path computed (its ReferenceTrack, min_step, result): a bag's legs, its leg
#: split and a calibration ask for the same path of the same track, a sequential scan worth keeping.
_LAST_PATH: list = [None]


def reference_path(ref: ReferenceTrack, setup: Setup) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """The samples a distance split may use and the path along them: ``(idx, s, signed)``.

    ``idx``: the usable samples within the odometries' span (:attr:`ReferenceTrack.cover`); ``s``
    (m, non-decreasing) the path from the first of them over chords (:func:`path_length`) of at
    least ``legs.min_step`` and the reference's own chord spacing ``step_m``; ``signed`` the same
    with each chord signed by the sense of driving (forward along the heading, or backward). A
    noisy reference's positions are first smoothed (``smooth_n`` samples, :data:`PATH_NOISE_M`) on
    each stretch without a gap or a clock step, and each chord c is shortened by its expected noise
    ``σ²/c`` (σ the noise left, ``path_noise_m``; exact for white noise, too much by at most
    ``(σ/c)²`` ≤ 0.25 % where the smoothed noise of a chord's ends is correlated).
    """
    last = _LAST_PATH[0]
    if last is not None and last[0] is ref and last[1] == setup.legs.min_step:
        return last[2]
    out = _reference_path(ref, setup)
    _LAST_PATH[0] = (ref, setup.legs.min_step, out)
    return out


def _reference_path(ref: ReferenceTrack, setup: Setup) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    ok = np.array([pr is None for pr in ref.problems], dtype=bool)
    if ref.cover is not None:  # legs start (and end) where the odometries cover too
        ok &= (ref.t_ns >= ref.cover[0]) & (ref.t_ns <= ref.cover[1])
    idx = np.flatnonzero(ok)
    if len(idx) < 2:
        return idx, np.zeros(len(idx)), np.zeros(len(idx))
    xy = ref.T[idx, :2, 2]
    th = np.unwrap(np.arctan2(ref.T[idx, 1, 0], ref.T[idx, 0, 0]))
    step = max(setup.legs.min_step, ref.step_m)
    if step <= 0:
        s = path_length(xy)
        d = np.diff(xy, axis=0)
        sign = np.sign(d[:, 0] * np.cos(th[:-1]) + d[:, 1] * np.sin(th[:-1]))
        return idx, s, np.concatenate([[0.0], np.cumsum(sign * np.diff(s))])
    t = ref.t_ns[idx]
    w = ref.smooth_n
    if w >= 5:
        from scipy.signal import savgol_filter

        period = _median_period_ns(t)
        cut = np.diff(t) > max(GAP_S * 1e9, 5 * period)
        for b0, b1, _ in ref.breaks:  # and the joins of parts on other clocks
            cut |= (t[:-1] <= b0) & (t[1:] >= b1) & (b1 > b0)
        edges = np.concatenate([[0], np.flatnonzero(cut) + 1, [len(t)]])
        xy = xy.copy()
        for a, b in zip(edges[:-1], edges[1:]):
            if b - a >= w:
                xy[a:b] = savgol_filter(xy[a:b], w, 2, axis=0)
    s, signed = _chord_path(xy, step, th, noise=ref.path_noise_m)
    return idx, s, signed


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
    """All legs of one bag, before the loop selection of :func:`extract_legs`.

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
        The reference samples when already computed (:func:`reference_track`).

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
    if tables is None:
        tables = _read_bag(bag, setup=setup)
    topics = setup.topics
    raw = _Track(tables[topics.odom_raw]) if topics.odom_raw else None
    filt = _Track(tables[topics.odom_filtered])
    vive = None
    if setup.tracker_in_base is not None and topics.vive in tables:
        vive = _ViveTrack(tables[topics.vive], setup.tracker_in_base)
    command = setup.groups.by == "command"
    if command:
        cmd = tables[topics.cmd_vel]
        cmd_t = cmd["time_ns"].to_numpy(np.int64)
        cmd_vx = cmd["vx"].to_numpy(float)
        cmd_wz = cmd["wz"].to_numpy(float)
    if reference is None:
        reference = reference_track(bag, setup, side=side, tables=tables)
    triplets = reference.by_receive_time
    what = "Leica triplet" if isinstance(setup.reference, TripletReference) else "reference pose"
    leg_fn = _triplet_leg if triplets else _pose_leg
    d0 = setup.d0

    legs: list[dict] = []
    skipped: list[dict] = []
    seq = 0  # index among the intervals with motion (a re-measurement at a standstill is none)
    path = reference_path(reference, setup) if reference.step_m > 0 and setup.legs.split == "distance" else None
    for k, (a, b) in enumerate(_intervals(reference, setup), start=1):
        t0, t1 = int(reference.t_ns[a]), int(reference.t_ns[b])
        base = {"bag": bag.name, "leg": k, "t_start_ns": t0, "t_end_ns": t1}
        if command:
            sel = (cmd_t > t0) & (cmd_t <= t1)
            if np.any(sel & ((cmd_vx != 0) | (cmd_wz != 0))):
                seq += 1
            else:
                skipped.append({**base, "reason": _NO_MOTION})
                continue
        pa, pb = reference.problems[a], reference.problems[b]
        if pa or pb:
            which = "start" if pa else "end"
            kind, text = pa or pb
            if kind == "degenerate":
                reason = f"degenerate {what} at the leg {which}: {text}"
            else:
                reason = f"the {what} at the leg {which} is not the setup's: {text}"
            skipped.append({**base, "reason": reason})
            continue
        if reference.breaks:  # a clock step, a gap or a non-finite odometry sample: no leg across it
            cross = [why for b0, b1, why in reference.breaks if b0 <= t1 and b1 >= t0]
            if cross:
                skipped.append({**base, "reason": f"{cross[0]}: no leg across it"})
                continue
        if reference.undetermined:
            th = np.unwrap(np.arctan2(reference.T[a : b + 1, 1, 0], reference.T[a : b + 1, 0, 0]))
            if abs(th[-1] - th[0]) > BODY_MAX_TURN:
                skipped.append({**base, "reason": f"the leg turns {abs(th[-1] - th[0]):.2f} rad and body_in_base's "
                                                  f"{' and '.join(reference.undetermined)} {'are' if len(reference.undetermined) > 1 else 'is'} undetermined by this bag's motion: "
                                                  "its error would depend on it (give body_in_base in the setup)"})  # fmt: skip
                continue
        if command:
            vel = _command(cmd_vx[sel], cmd_wz[sel], cmd_decimals)
        else:
            if path is not None:  # a pose reference: the signed path of reference_path per second
                ia, ib = int(np.searchsorted(path[0], a)), int(np.searchsorted(path[0], b))
                vel = _measured(reference.T[[a, b]], reference.t_ns[[a, b]], setup, signed=float(path[2][ib] - path[2][ia]),
                                heading=float(np.unwrap(np.arctan2(reference.T[a : b + 1, 1, 0], reference.T[a : b + 1, 0, 0]))[-1]
                                              - np.arctan2(reference.T[a, 1, 0], reference.T[a, 0, 0])))  # fmt: skip
            else:
                vel = _measured(reference.T[a : b + 1], reference.t_ns[a : b + 1], setup)
            if not isinstance(vel, str):
                seq += 1
        if isinstance(vel, str):
            skipped.append({**base, "reason": vel})
            continue
        res = leg_fn(raw, filt, vive, vel, reference.T[a], reference.T[b], t0, t1, d0)
        if isinstance(res, str):
            skipped.append({**base, "reason": res})
        elif bad := [c for c in _MUST_BE_FINITE + (_MUST_BE_FINITE_RAW if raw is not None else ()) if not np.isfinite(res[c])]:
            # a NaN/inf pose in the bag must not turn into a number (or a NaN) in the statistics
            skipped.append({**base, "reason": f"non-finite odometry during the leg ({', '.join(bad)})"})
        else:
            legs.append({**base, **res, "seq": seq})
    return legs, skipped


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


def _reset_series(track: _Track, i0: int, i1: int) -> NDArray[np.float64]:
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
    filt = _Track(tables[t.odom_filtered])
    raw = _Track(tables[t.odom_raw]) if t.odom_raw else filt
    return _leg_track(raw, filt, t_start_ns, t_end_ns, bag, leg, (t.odom_raw or t.odom_filtered, t.odom_filtered))


def _leg_track(raw: _Track, filt: _Track, t_start_ns: int, t_end_ns: int, bag: str, leg: int,
               names: tuple[str, str]) -> LegTrack:  # fmt: skip
    out = {}
    for name, track, topic in (("raw", raw, names[0]), ("filt", filt, names[1])):
        i0, i1 = track.at(t_start_ns), track.at(t_end_ns)
        if i0 < 0 or i1 < i0:
            raise JouError(f"{bag or 'bag'}: {topic}", f"no odometry message at the start of leg {leg}")
        out[name] = (track.time_ns[i0 : i1 + 1].copy(), _reset_series(track, i0, i1))
    return LegTrack(bag, int(leg), int(t_start_ns), out["raw"][0], out["raw"][1], out["filt"][0], out["filt"][1])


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


def _stamp_notes(bag: str, tables: dict[str, pd.DataFrame], setup: Setup) -> list[str]:
    """Report header stamps that go backwards or repeat in the odometry topics.

    The stated rule: with triplets, poses are matched to the Leica measurements by *receive* time
    (bag order, always sorted); the header stamps are used only to interpolate the filtered
    odometry to the raw odometry's stamps for the IMU-state test, after a stable sort (repeats
    keep bag order). With a pose reference the odometries are interpolated by header stamp, after
    the same sort (repeats: the first).
    """
    out = []
    rule = ("matched by receive time, stamps sorted for interpolation" if isinstance(setup.reference, TripletReference)
            else "stamps sorted for interpolation, repeats dropped")  # fmt: skip
    for topic in (setup.topics.odom_raw, setup.topics.odom_filtered):
        if topic is None:
            continue
        d = np.diff(tables[topic]["stamp_ns"].to_numpy(np.int64))
        back, same = int(np.sum(d < 0)), int(np.sum(d == 0))
        if back or same:
            out.append(f"{bag}: {topic}: header stamps go backwards {back} times and repeat {same} times; {rule}")
    return out


# --- many bags -----------------------------------------------------------------------------------


class _BagResult(NamedTuple):
    legs: list[dict]
    skipped: list[dict]
    notes: list[str]
    side: str
    tracks: list[LegTrack] | None  # per leg of ``legs`` when asked for


def _bag_legs(bag: Path, side: str | None, setup: Setup, cmd_decimals: int, salvage: bool, want_tracks: bool) -> _BagResult:
    """Everything of one bag (the unit of work of :func:`extract_legs`, run in a worker process
    with ``jobs`` > 1)."""
    notes: list[str] = []
    tables = _read_bag(bag, salvage, notes, setup=setup)
    notes.extend(_stamp_notes(bag.name, tables, setup))
    ref = reference_track(bag, setup, side=side, tables=tables)
    notes.extend(ref.notes)
    legs, skip = extract_bag_legs(bag, cmd_decimals=cmd_decimals, tables=tables, setup=setup, reference=ref)
    tracks = None
    if want_tracks:
        t = setup.topics
        filt = _Track(tables[t.odom_filtered])
        raw = _Track(tables[t.odom_raw]) if t.odom_raw else filt
        names = (t.odom_raw or t.odom_filtered, t.odom_filtered)
        tracks = [_leg_track(raw, filt, leg["t_start_ns"], leg["t_end_ns"], bag.name, leg["leg"], names) for leg in legs]
    return _BagResult(legs, skip, notes, ref.side, tracks)


#: The worker's record of the bags it starts: ``_STARTED[i]`` is the pid of the worker that took bag i.
_STARTED = None
#: The signals a worker leaves to its parent (module :mod:`jou_lib.cli`: they end ``jou`` cleanly).
_PARENT_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


def _worker_init(started=None, tmp_root: str | None = None) -> None:
    """A worker process reads with one thread (the processes already share the CPUs) and leaves the
    signals to its parent: it starts with them blocked (:func:`extract_legs` forks it so), ignores
    SIGINT (a Ctrl-C reaches the whole process group; the parent ends its workers), and dies at once
    of SIGTERM and SIGHUP (the parent reports which bag it was reading, :func:`_broken_pool_error`).
    ``started``: the shared array in which it writes its pid at the index of each bag it takes;
    ``tmp_root``: the parent's temporary folder, where a salvaged bag is written (the parent removes
    it whatever becomes of the worker)."""
    import signal

    from ..io.bags import fast

    global _STARTED
    fast.FAST_THREADS = 1
    _STARTED = started
    if tmp_root is not None:
        tempfile.tempdir = tmp_root
    sigs = [getattr(signal, n) for n in _PARENT_SIGNALS if hasattr(signal, n)]
    for sig in sigs:
        signal.signal(sig, signal.SIG_IGN if sig == signal.SIGINT else signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, sigs)


def _run_bag(args: tuple) -> _BagResult | JouError:
    index, *work = args
    if _STARTED is not None:
        _STARTED[index] = os.getpid()
    try:
        return _bag_legs(*work)
    except JouError as err:  # returned, not raised: the first error in input order is the one reported
        return err


def _broken_pool_error(work: list, done: int, procs: dict, started) -> JouError:
    """The one-line error of a worker process that died (killed: SIGKILL, SIGTERM, the OOM killer),
    naming the bag it was reading (from ``started``) and how it ended; ``done``: the bags already
    taken. Once one worker dies the pool ends the others with SIGTERM, so a death by another signal
    or an exit status is the cause; when every worker died of SIGTERM, the bags then being read are
    all named (which worker was killed first the exit statuses cannot tell)."""
    import signal

    how = {}
    for pid, proc in procs.items():
        proc.join(timeout=5)
        code = proc.exitcode
        if code is not None and code != 0:
            how[pid] = f"killed by {signal.Signals(-code).name}" if code < 0 and -code in signal.valid_signals() else f"exit status {code}"
    reading: dict[int, int] = {}  # pid -> the last bag it took (bags are taken in order)
    for i in range(len(work)):
        if started[i] in how:
            reading[started[i]] = i
    reading = {pid: i for pid, i in reading.items() if i >= done}
    cause = [pid for pid in reading if how[pid] != "killed by SIGTERM"] or list(reading)
    if not cause:  # died before it took a bag
        what = next(iter(how.values()), "it ended without a result")
        return JouError(str(work[done][1].bag), f"a worker process died before it took this bag ({what}); nothing written")
    bags = sorted(reading[pid] for pid in cause)
    first = work[bags[0]][1].bag
    others = "".join(f" or {work[i][1].bag.name}" for i in bags[1:])
    return JouError(str(first), f"the worker process reading it{others} died ({how[cause[0]]}); nothing written")


def _results(work: list, results, procs: dict, started):
    """``zip(work, results)``, a worker process that died becoming the one-line error naming its bag."""
    from concurrent.futures.process import BrokenProcessPool

    it = iter(results)
    for k, item in enumerate(work):
        try:
            res = next(it)
        except BrokenProcessPool:
            raise _broken_pool_error(work, k, procs, started) from None
        yield item, res


def default_jobs() -> int:
    """The CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _is_bag(path: Path) -> bool:
    return path.is_dir() or path.suffix in BAG_SUFFIXES


def _folder_bags(folder: Path) -> list[Path]:
    """The bags in a folder, sorted by name: ``*.bag``, ``*.db3`` and ``*.mcap`` files and ROS2 bag
    folders (a sub-folder with a ``metadata.yaml``); not recursive."""
    found = [p for p in folder.iterdir()
             if (p.is_file() and p.suffix in BAG_SUFFIXES) or (p.is_dir() and (p / "metadata.yaml").is_file())]  # fmt: skip
    return sorted(found, key=lambda p: p.name)


def _inputs(items: Iterable[Baglist | str | os.PathLike]) -> list[Baglist]:
    """Baglists, bags given directly (each a trajectory of its own: its file stem) and folders of
    bags (every bag in it, :func:`_folder_bags`; a folder with a ``metadata.yaml`` is one ROS2 bag)."""
    out = []
    for item in items:
        if isinstance(item, Baglist):
            out.append(item)
            continue
        path = Path(item)
        if path.is_dir() and not (path / "metadata.yaml").is_file():
            bags = _folder_bags(path)
            if not bags:
                raise JouError(str(path), f"a folder with no bag in it (looked for {', '.join('*' + s for s in BAG_SUFFIXES)} "
                                          "and ROS2 bag folders)")  # fmt: skip
            out.extend(Baglist(path=b, side=None, title=b.stem, entries=(BaglistEntry(b, 0, 0),)) for b in bags)
        elif _is_bag(path):
            if not path.exists():
                raise JouError(str(path), "no such bag")
            out.append(Baglist(path=path, side=None, title=path.stem, entries=(BaglistEntry(path, 0, 0),)))
        else:
            out.append(parse_baglist(path))
    return out


def _file_key(path: Path) -> tuple[int, int] | Path:
    """One file, however it is named (a symbolic or hard link): its device and inode."""
    try:
        st = os.stat(path)
        return (st.st_dev, st.st_ino)
    except OSError:
        return path.resolve()


def _unique_baglists(lists: list[Baglist], notes: list[str]) -> list[Baglist]:
    """The baglists, each file once (one given twice is reported and read once)."""
    seen: dict = {}
    out = []
    for bl in lists:
        key = _file_key(bl.path)
        if key in seen:
            notes.append(f"{bl.path} is given twice (also as {seen[key].path}): read once")
            continue
        seen[key] = bl
        out.append(bl)
    return out


def _unique_bags(lists: list[Baglist], notes: list[str]) -> list[tuple[Baglist, BaglistEntry]]:
    """(baglist, entry) per bag, each bag file once: one bag in two baglists, or under two names
    (a hard or symbolic link), is reported and counted once (where it is first listed)."""
    seen: dict = {}
    jobs = []
    for bl in lists:
        for entry in bl.entries:
            key = _file_key(entry.bag)
            if key in seen:
                first_bl, first = seen[key]
                here = f"{bl.path.name}:{entry.line}: {entry.bag.name}" if entry.line else str(entry.bag)
                there = f"{first_bl.path.name}:{first.line}" if first.line else "given directly"
                notes.append(f"{here} is the same bag as {first.bag.name} ({there}): counted once")
                continue
            seen[key] = (bl, entry)
            jobs.append((bl, entry))
    return jobs


def extract_legs(
    baglists: Iterable[Baglist | str | os.PathLike] | Baglist | str | os.PathLike,
    progress: bool = False,
    cmd_decimals: int = 3,
    *,
    setup: Setup | str | os.PathLike | None = None,
    return_tracks: bool = False,
    salvage: bool = False,
    jobs: int | None = 1,
) -> pd.DataFrame | tuple[pd.DataFrame, list[LegTrack]]:
    """One row per leg of the baglists' bags (§5.4.3, §6.4.2), columns :data:`LEG_COLUMNS`.

    Each bag is read once. A bag given directly (not through a baglist) is a trajectory of its
    own, named by its file stem; a folder gives every bag in it, sorted by name. With
    ``groups.by: measured`` the groups are bins over all the bags given, whatever their titles
    (SPEC §5): every leg's ``trajectory`` is then the setup's name, and ``bag`` names its bag. With triplets and events, from each bag at most the baglist's
    wanted count of complete loops is taken, in order (a loop = a forward leg followed by the next,
    backward leg; a bag given directly: all of them), and ``loop`` counts them from 1 across the
    bags of a trajectory (a baglist title); with other setups every usable leg is taken and
    ``loop`` is 0. Legs that cannot be used (an unusable reference sample at either end, no motion,
    no odometry, an undecided IMU state) are skipped; with loops, a leg whose partner was skipped
    belongs to no complete loop and is left out too. Nothing of this is an error: it is reported
    in ``df.attrs['skipped']`` (dicts: baglist, bag, leg, t_start_ns, t_end_ns, reason) and as
    lines of text in ``df.attrs['notes']`` (a bag with fewer loops than wanted, legs left out,
    the clock offsets found, the IMU rule not applicable).
    A baglist given twice is read once, and a bag listed twice (in two baglists, or under two
    names: a symbolic or hard link) is counted once, where it is first listed; both are noted.

    Parameters
    ----------
    baglists : Baglist, baglist path, bag path or folder of bags, or several
    progress : bool
        Show a progress bar over the bags (stderr).
    cmd_decimals : int
        Decimals the median commanded velocities are rounded to.
    setup : Setup or path, optional
        Default: the thesis's Jackal (``data/setups/jackal_thesis.yaml``).
    return_tracks : bool
        Also return the odometry time series of every leg (:func:`leg_track`), read from the
        same pass over the bags: ``(df, tracks)`` with ``tracks[i]`` the leg of row ``i``.
    salvage : bool
        Read a ROS1 bag cut short up to its last complete chunk (reported in the notes).
    jobs : int or None
        Worker processes, one bag each (None: :func:`default_jobs`). The result does not depend
        on it.

    Raises
    ------
    JouError
        A missing bag topic (``BAG: TOPIC``, naming the topics present), an unreadable bag, a
        malformed baglist, or no leg at all.
    """
    setup = as_setup(setup)
    if isinstance(baglists, (str, os.PathLike, Baglist)):
        baglists = [baglists]
    lists = _inputs(baglists)
    if not lists:
        raise JouError("extract", "no baglist given")
    loops_rule = isinstance(setup.reference, TripletReference) and setup.legs.split == "events"
    notes: list[str] = []
    lists = _unique_baglists(lists, notes)
    work = _unique_bags(lists, notes)
    args = [(i, entry.bag, bl.side, setup, cmd_decimals, salvage, return_tracks) for i, (bl, entry) in enumerate(work)]
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    jobs = min(jobs, len(args))
    procs: dict = {}
    started = pool = tmp_root = None
    if jobs <= 1:
        results = map(_run_bag, args)
    else:
        import multiprocessing
        import signal

        started = multiprocessing.Array("q", len(args), lock=False)  # the pid of the worker that took each bag
        if salvage:
            tmp_root = tempfile.mkdtemp(prefix="jou-salvage-")
        sigs = [getattr(signal, n) for n in _PARENT_SIGNALS if hasattr(signal, n)]
        # the workers are forked with the signals blocked (they unblock them once their own handlers are
        # set), so none runs the parent's handler; a signal to the parent meanwhile waits, and comes below
        signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
        try:
            pool = ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init, initargs=(started, tmp_root))
            # futures, not pool.map: its iterator cancels them when a signal interrupts it, and a cancelled
            # future that the pool then marks broken is an InvalidStateError traceback in its thread (CPython 3.11)
            futures = [pool.submit(_run_bag, a) for a in args]
            procs = dict(pool._processes or {})  # the workers, to end them with the parent and to tell how one died
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, sigs)
        results = (f.result() for f in futures)
    if progress:
        from tqdm import tqdm

        results = tqdm(results, total=len(args), desc="bags", unit="bag")
    rows: list[dict] = []
    skipped: list[dict] = []
    loop_no: dict[str, int] = {}
    # measured groups are bins over all the bags given (SPEC §5): one trajectory, the setup's name
    # (the bag column keeps each leg's bag); command groups keep the baglist title or the bag stem
    pooled = setup.groups.by == "measured"

    def title_of(bl: Baglist) -> str:
        return setup.name if pooled else bl.title

    tracks: list[LegTrack] = []
    no_raw = setup.topics.odom_raw is None
    done = 0  # bags whose result was taken
    finished = False
    try:
        for (bl, entry), res in _results(work, results, procs, started):
            done += 1
            if isinstance(res, JouError):
                raise res
            blname = bl.path.name if bl.entries[0].line else ""
            notes.extend(res.notes)
            for s in res.skipped:
                skipped.append({"baglist": blname, **s})
                notes.append(f"{entry.bag.name}: leg {s['leg']} skipped: {s['reason']}")
            track_of = {leg["leg"]: tr for leg, tr in zip(res.legs, res.tracks)} if return_tracks else {}
            side = bl.side or res.side
            if loops_rule:
                loops, orphans = pair_loops(res.legs)
                for o in orphans:
                    skipped.append(
                        {"baglist": blname, **{k: o[k] for k in ("bag", "leg", "t_start_ns", "t_end_ns")},
                         "reason": f"{o['direction']} leg in no complete loop"}
                    )  # fmt: skip
                    notes.append(f"{entry.bag.name}: leg {o['leg']} ({o['direction']}) left out: in no complete loop")
                wanted = entry.loops or len(loops)
                if len(loops) < wanted:
                    notes.append(
                        f"{bl.path.name}:{entry.line}: {entry.bag.name} has {len(loops)} complete loops, "
                        f"{entry.loops} wanted; all {len(loops)} taken"
                    )
                elif len(loops) > wanted:
                    notes.append(
                        f"{bl.path.name}:{entry.line}: {entry.bag.name} has {len(loops)} complete loops, "
                        f"the first {entry.loops} taken"
                    )
                chosen = []
                for fwd, bwd in loops[:wanted]:
                    loop_no[bl.title] = loop_no.get(bl.title, 0) + 1
                    chosen += [(fwd, loop_no[bl.title]), (bwd, loop_no[bl.title])]
            else:
                chosen = [(leg, 0) for leg in res.legs]
            for leg, loop in chosen:
                rows.append({"trajectory": title_of(bl), "side": side, "baglist": blname, "loop": loop, **leg})
                if return_tracks:
                    tracks.append(track_of[leg["leg"]])
        finished = True
    finally:
        if pool is not None:
            if not finished:  # an error or a signal: the workers end with the parent, now (they hold no output)
                for proc in procs.values():
                    proc.kill()
            pool.shutdown(wait=True)  # not cancel_futures (see above): once the workers are gone, the pool marks them broken
        if tmp_root is not None:
            shutil.rmtree(tmp_root, ignore_errors=True)
    if no_raw:
        notes.append(f"{setup.where('topics')}: no odom_raw: the IMU-state rule (§7) cannot be applied, every leg counts as imu_ok")
    if not rows:
        why = "; ".join(sorted({s["reason"] for s in skipped})) or ("no Leica measurements" if loops_rule else "no reference samples")
        what = "complete loop of legs" if loops_rule else "usable leg"
        raise JouError(", ".join(str(b.path) for b in lists), f"no {what} found ({why})")
    df = pd.DataFrame(rows, columns=list(LEG_COLUMNS))
    df = df.astype({c: "int64" for c in _INT_COLUMNS} | {"imu_ok": bool})
    df.attrs["skipped"] = skipped
    df.attrs["notes"] = notes
    df.attrs["source_files"] = [b.path.name for b in lists]
    df.attrs["setup"] = setup.name
    return (df, tracks) if return_tracks else df
