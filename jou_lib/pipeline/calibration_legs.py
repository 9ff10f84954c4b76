"""Legs for a calibration of the wheel odometry (``jou calibrate``): every usable leg of every bag,
with the wheel odometry's samples along it and the reference's motion of base_link over it.

The legs are those of :func:`jou_lib.pipeline.legs.bag_legs` for each session's setup (bags,
baglists and folders, each bag once), with two differences, both because the systematic fit
(:func:`jou_lib.models.kinematics.fit_wheel_correction`) wants every motion the robot made:

* with ``groups: {by: measured}`` no leg is skipped for its velocity: a leg that turns on the spot
  (a vx bin around 0) or lies outside the bins is the best evidence of the heading scale. Each leg
  keeps its measured velocities (``vx_ref``: the reference's signed path per second; ``vtheta_ref``:
  its heading change per second) and the setup's bin, if it has one (``in_group``), for the noise
  model; ``vx``/``vtheta`` are the bin centres (NaN without a bin);
* with triplets and events every usable leg is taken, not only complete loops (a loop is the thesis's
  unit of a trajectory, not of a wheel's travel).

**The odometry** is the wheel odometry: ``topics.odom_raw`` when the setup has one, else
``topics.odom_filtered`` (:func:`odometry_role`). Its samples along a leg (``T_odo``, reset at the
leg start) follow the rule the leg's own errors use: for a pose reference interpolated by header
stamp to the leg's ends with every sample in between, for triplets its messages from the last one
received at or before the leg start to the last one at or before the leg end (the thesis's
pose-at-a-measurement rule); so the last pose is the leg's ``raw_*`` (or ``filt_*``) columns exactly.

**The reference** is expressed in base_link: a pose reference already is (through ``body_in_base``);
a triplet reference measures the triplet frame (4.47), whose pose in base_link ``X`` the setup's
reflector layout gives (the position reflector's xy, the heading from the rear to the front
reflector), so the base's motion over a leg is ``X T_L X⁻¹`` (4.51). The kinematics of the wheels
are about base_link; the lever arm of the triplet frame is not an error of the wheels.

**The body offset of a held-out unit.** With ``body_in_base: auto`` the body's pose in base_link is
estimated from the motion of every bag that shares it (a session's bags together), so a held-out
bag's reference motion would be expressed in a frame its own motion helped to fix. Each bag keeps its
rows of the no-lateral-velocity constraint (``body_motions``), and :func:`heldout_body_frames` gives a
fold's reference motions in the frame of the body estimated from its **training** bags alone (their
rows pooled, :func:`jou_lib.pipeline.body_offset.solve_body_in_base`): the base's motion over a leg
``T_L`` becomes ``D⁻¹ T_L D`` with ``D = se2(b_used) se2(b_training)⁻¹``
(:func:`jou_lib.pipeline.pose_tracks.body_frame_change`) — exact for the legs as cut: the odometry,
the legs' ends and their measured velocities (their classes) stay those of ``b_used``, the body every
bag together gives (where a leg ends follows the base's path, which a change of the body's position
moves to first order only; the clock offsets were fitted on that path too). A component the training
bags' motion does not fix stays ``b_used``'s (said). A body no training bag shares (a bag or session
aligned alone, or every bag of a session held out) stays the one fitted on the held-out unit itself,
and a body stated in the setup stays the setup's; :func:`heldout_body_frames` says which.

Per bag, :class:`CalibrationLegs` keeps what the report shows: the clock offset found (its precision,
the rate and its ppm), the body's pose with its jackknife precision and what the motion left
undetermined, the odometry's median period, and the reference's path (for a map).

Reads bags through :mod:`jou_lib.io.bags` (via :mod:`jou_lib.pipeline.recording`), in worker processes by
:mod:`jou_lib.pipeline.batch`; the rest is numpy.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..core.geometry import se2, se2_inv
from ..errors import JouError
from ..io.setup import PoseReference, PositionReference, Setup, TripletReference
from .alignment import BODY_MAX_SD_YAW, BODY_SMOOTH_S, Alignment, align, body_max_sd_m, odometry_times, slips
from .batch import bag_results
from .extract import session_alignments
from .inputs import file_key, inputs_by_item, is_folder, left_out, session_names, unique_baglists, unique_bags
from .legs import E_THETA_MAX_SD_RAD, bag_legs, bin_of
from .recording import Track, read_recording
from .sessions import Session
from .track import aligned_track, reference_path

__all__ = ["ODOMETRY_ROLES", "OdometryChoice", "CalibrationLegs", "odometry_role", "calibration_legs", "calibration_inputs",
           "triplet_in_base", "heldout_body_frames", "BODY_SOURCES"]

#: Which odometry a calibration uses: ``auto`` (the raw one when the setup has it), ``raw``, ``filtered``.
ODOMETRY_ROLES = ("auto", "raw", "filtered")
#: Points of a bag's reference path kept for a map.
MAP_POINTS = 1500
#: Wide bins: with measured groups every leg is kept (module docstring); 0 is an edge, not inside a bin.
_WIDE = 1e9


@dataclass(frozen=True)
class OdometryChoice:
    """The odometry a session's calibration uses and what its heading is.

    ``role``: 'raw' or 'filtered'; ``topic``; ``heading_is_wheels``: False when it is fused with a
    gyro (``topics.imu`` in the setup and no raw odometry used): its heading is not the wheels', so
    the heading parameters are not the wheels' kinematics; ``why``: one sentence for the report.
    """

    role: str
    topic: str
    heading_is_wheels: bool
    why: str


def odometry_role(setup: Setup, odometry: str = "auto") -> OdometryChoice:
    """The wheel odometry of a setup (module docstring).

    Raises
    ------
    JouError
        ``odometry='raw'`` with a setup without ``topics.odom_raw``; an unknown choice.
    """
    if odometry not in ODOMETRY_ROLES:
        raise JouError("--odometry", f"must be one of {', '.join(ODOMETRY_ROLES)}, got {odometry!r}")
    t = setup.topics
    if odometry == "raw" and t.odom_raw is None:
        raise JouError(setup.where("topics.odom_raw"), "--odometry raw: the setup has no raw (wheel) odometry")
    if odometry in ("auto", "raw") and t.odom_raw is not None:
        return OdometryChoice("raw", t.odom_raw, True, f"{t.odom_raw} (topics.odom_raw, the wheel odometry)")
    if t.imu is not None:
        why = (f"{t.odom_filtered} (topics.odom_filtered{'' if odometry == 'filtered' else ', the setup has no odom_raw'}), "
               f"which the setup fuses with a gyro (topics.imu {t.imu}): its heading is not the wheels', so only the "
               "distance scale is the wheels'")  # fmt: skip
        return OdometryChoice("filtered", t.odom_filtered, False, why)
    why = (f"{t.odom_filtered} (topics.odom_filtered{'' if odometry == 'filtered' else ', the setup has no odom_raw'}); "
           "the setup names no IMU, so its heading is taken as the wheels' (if it is fused with a gyro, the heading "
           "parameters describe the fusion, not the wheels)")  # fmt: skip
    return OdometryChoice("filtered", t.odom_filtered, True, why)


def triplet_in_base(ref: TripletReference, side: str) -> NDArray[np.float64]:
    """``X`` (3, 3): the triplet frame of ``side`` (4.47) in base_link, from the setup's layout."""
    r = ref.triplet(side)
    return se2(float(r[2, 0]), float(r[2, 1]), math.atan2(r[0, 1] - r[1, 1], r[0, 0] - r[1, 0]))


@dataclass
class CalibrationLegs:
    """The legs of a calibration (module docstring).

    ``legs``: one row per leg — ``session``, ``bag``, ``trajectory``, ``side``, ``leg``,
    ``direction``, ``t_start_ns``, ``t_end_ns``, ``duration_s``, ``d0``, ``distance`` (the wheel
    odometry's path, m), ``vx_ref``, ``vtheta_ref`` (measured by the reference; for command groups
    the commanded values), ``vx``, ``vtheta`` (the group's: bin centres or the command; NaN without a
    group), ``in_group``, ``imu_ok``, ``x0``, ``y0``, ``heading0`` (the leg start in the reference's
    frame, for a map), and the leg's reference motion of base_link ``ref_x``, ``ref_y``,
    ``ref_theta``. ``T_odo[i]`` (n_i, 3, 3): the wheel odometry along leg ``i`` from its start;
    ``T_ref`` (N, 3, 3): the reference motion of base_link. ``bags``: one row per bag (the clock, the
    body, the legs). ``paths``: (session, bag) → the reference's path xy (k, 2) in its own frame.
    ``odometry``: session → :class:`OdometryChoice`; ``setups``: session → Setup.
    """

    legs: pd.DataFrame
    T_odo: list[NDArray[np.float64]]
    T_ref: NDArray[np.float64]
    bags: pd.DataFrame
    paths: dict
    odometry: dict
    setups: dict
    notes: list[str] = field(default_factory=list)
    skipped: list[dict] = field(default_factory=list)
    #: (session, bag) → the bag's rows of the body's no-lateral-velocity constraint (list of
    #: :class:`jou_lib.pipeline.body_offset.BodyMotion`), for a ``body_in_base: auto`` reference only
    body_motions: dict = field(default_factory=dict)


class _BagCal(NamedTuple):
    rows: list[dict]
    T_odo: list[NDArray[np.float64]]
    T_ref: list[NDArray[np.float64]]
    info: dict
    path: NDArray[np.float64]
    skipped: list[dict]
    notes: list[str]
    motions: list = []


def _legs_setup(setup: Setup) -> Setup:
    """The setup with bins that keep every leg (measured groups), for the systematic fit."""
    if setup.groups.by != "measured":
        return setup
    return replace(setup, groups=replace(setup.groups, vx_edges=(-_WIDE, 0.0, _WIDE), vtheta_edges=(-_WIDE, _WIDE)))


def _heading(T: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.unwrap(np.arctan2(T[..., 1, 0], T[..., 0, 0]))


def _clock_info(ref, setup: Setup) -> dict:
    r = setup.reference
    out = {"clock": "", "clock_offset_s": math.nan, "clock_precision_s": math.nan, "clock_rate": math.nan,
           "clock_ppm": math.nan, "clock_ppm_sd": math.nan, "clock_correlation": math.nan, "clock_parts": 0}  # fmt: skip
    if not isinstance(r, PoseReference):
        out["clock"] = "one clock (triplets matched by receive time)"
        return out
    if ref.clocks:
        m = ref.clocks[0]
        out.update(clock="session latency" if setup.session.one_clock else "auto", clock_offset_s=m.offset_ns * 1e-9, clock_precision_s=float(m.offset_precision_s),
                   clock_rate=float(m.rate), clock_ppm=float(m.ppm), clock_correlation=float(m.alignment.correlation),
                   clock_ppm_sd=float(m.rate_precision * 1e6) if m.rate_fitted else float(m.drift_sd_ppm),
                   clock_parts=len(ref.clocks))  # fmt: skip
    else:
        out.update(clock="setup", clock_offset_s=float(r.clock_offset or 0.0), clock_precision_s=0.0,
                   clock_rate=float(r.clock_rate or 1.0))  # fmt: skip
    return out


def _body_info(ref, setup: Setup) -> dict:
    r = setup.reference
    out = {"body": "", "body_x": math.nan, "body_y": math.nan, "body_yaw": math.nan, "body_sd_x": math.nan,
           "body_sd_y": math.nan, "body_sd_yaw": math.nan, "body_undetermined": ""}  # fmt: skip
    if not isinstance(r, PoseReference):
        out["body"] = "the setup's reflector layout"
        return out
    b = ref.body or (0.0, 0.0, 0.0)
    out.update(body_x=b[0], body_y=b[1], body_yaw=b[2], body_undetermined=", ".join(ref.undetermined))
    if ref.body_fit is not None:
        f = ref.body_fit
        if isinstance(r, PositionReference):  # a point: no yaw (jou_lib.pipeline.point_offset)
            out.update(body="auto (point)", body_sd_x=float(f.sd_x), body_sd_y=float(f.sd_y), body_sd_yaw=0.0)
            return out
        out.update(body="auto", body_sd_x=float(f.sd_x) if f.x_identified else math.nan,
                   body_sd_y=float(f.sd_y) if f.y_identified else math.nan, body_sd_yaw=float(f.sd_yaw))  # fmt: skip
    else:
        out.update(body="setup", body_sd_x=0.0, body_sd_y=0.0, body_sd_yaw=0.0)
    return out


def _body_motions(recording, alignment: Alignment, setup: Setup) -> list:
    """A ``body_in_base: auto`` bag's rows of the body's constraint (:func:`jou_lib.pipeline.body_offset.body_motion`),
    its reference's parts on the odometry's clock by the alignment's clocks; [] for any other reference."""
    from .body_offset import body_motion

    ref = setup.reference
    if (not isinstance(ref, PoseReference) or isinstance(ref, PositionReference) or ref.body_in_base is not None
            or alignment is None or recording.streams is None):  # a position reference's point: each bag its own
        return []
    s = recording.streams
    d_t, d_pose, _ = s.odometry.get("raw", s.odometry["filtered"])
    step = np.diff(d_pose[:, :2], axis=0)
    dist = np.concatenate([[0.0], np.cumsum(step[:, 0] * np.cos(d_pose[:-1, 2]) + step[:, 1] * np.sin(d_pose[:-1, 2]))])
    out = []
    for (t, pose), clock in zip(alignment.parts, alignment.clocks):
        if len(t) >= 5:
            out.append(body_motion(odometry_times(clock, t, setup, s.where), pose, odo_t_ns=d_t, odo_distance=dist,
                                   smooth_s=BODY_SMOOTH_S, where=s.where))  # fmt: skip
    return out


def _odometry_samples(track: Track, t0: int, t1: int, by_stamp: bool) -> NDArray[np.float64] | None:
    """The wheel odometry along a leg, reset at its start (module docstring); None if it has no sample."""
    if by_stamp:
        t, _ = track.by_stamp()
        inner = t[(t > t0) & (t < t1)]
        T = track.interp(np.concatenate([[t0], inner, [t1]]))
        if not np.all(np.isfinite(T)):
            return None
    else:
        i0, i1 = track.at(t0), track.at(t1)
        if i0 < 0 or i1 <= i0:
            return None
        T = track.T[i0 : i1 + 1]
    return se2_inv(T[0]) @ T


def _calibration_bag(bag: Path, side: str | None, title: str, setup: Setup, role: str, salvage: bool,
                     alignment: Alignment | None = None) -> _BagCal:  # fmt: skip
    """Everything of one bag (the unit of work, run in a worker process with ``jobs`` > 1); ``alignment``:
    its session's (:func:`jou_lib.pipeline.extract.session_alignments`), else its own."""
    recording = read_recording(bag, setup, salvage=salvage)
    if alignment is None and recording.streams is not None:
        alignment = align(recording.streams, setup)
    ref = aligned_track(recording, alignment, setup, side=side)
    notes = recording.notes + ref.notes
    legs_setup = _legs_setup(setup)
    legs, skipped = bag_legs(recording, ref, legs_setup)
    track = recording.raw if role == "raw" else recording.filtered
    topic = track.topic
    triplets = isinstance(setup.reference, TripletReference)
    measured = setup.groups.by == "measured"
    path = reference_path(ref, legs_setup) if (ref.step_m > 0 and setup.legs.split == "distance") else None
    heading_all = _heading(ref.T) if len(ref.T) else np.zeros(0)
    rows, T_odo, T_ref = [], [], []
    for leg in legs:
        t0, t1 = int(leg["t_start_ns"]), int(leg["t_end_ns"])
        if math.isnan(leg["e_theta"]):  # a position reference that does not observe this leg's heading error
            skipped.append({"bag": bag.name, "leg": leg["leg"], "t_start_ns": t0, "t_end_ns": t1,
                            "reason": "the heading is not observed (a position reference, its 1σ above "
                                      f"{E_THETA_MAX_SD_RAD * 1e3:g} mrad): a calibration and its noise model need it"})  # fmt: skip
            continue
        T = _odometry_samples(track, t0, t1, by_stamp=not ref.by_receive_time)
        if T is None:
            skipped.append({"bag": bag.name, "leg": leg["leg"], "t_start_ns": t0, "t_end_ns": t1,
                            "reason": f"no {topic} sample during the leg"})  # fmt: skip
            continue
        T_L = se2(leg["ref_x"], leg["ref_y"], leg["ref_theta"])
        leg_side = ref.side or side or ""
        if triplets:  # the triplet frame's motion as base_link's (module docstring)
            X = triplet_in_base(setup.reference, leg_side or "LEFT")
            T_L = X @ T_L @ se2_inv(X)
        a = int(np.searchsorted(ref.t_ns, t0))
        b = int(np.searchsorted(ref.t_ns, t1))
        duration = (t1 - t0) * 1e-9
        vx_g, vt_g, in_group = float(leg["vx"]), float(leg["vtheta"]), True
        if measured:
            if path is not None:
                ia, ib = int(np.searchsorted(path[0], a)), int(np.searchsorted(path[0], b))
                signed = float(path[2][ib] - path[2][ia])
            else:
                d = np.diff(ref.T[a : b + 1, :2, 2], axis=0)
                th = heading_all[a : b + 1]
                signed = float(np.sum(np.sign(d[:, 0] * np.cos(th[:-1]) + d[:, 1] * np.sin(th[:-1])) * np.hypot(*d.T)))
            vx_r, vt_r = signed / duration, float(heading_all[b] - heading_all[a]) / duration
            bx, bt = bin_of(vx_r, setup.groups.vx_edges), bin_of(vt_r, setup.groups.vtheta_edges)
            in_group = bx is not None and bt is not None and not (bx[0] < 0 < bx[1])
            vx_g = (bx[0] + bx[1]) / 2 + 0.0 if in_group else math.nan
            vt_g = (bt[0] + bt[1]) / 2 + 0.0 if in_group else math.nan
        else:
            vx_r, vt_r = vx_g, vt_g
        start = ref.T[a]
        rows.append({"bag": bag.name, "trajectory": setup.name if measured else title, "side": leg_side, "leg": int(leg["leg"]),
                     "direction": leg["direction"], "t_start_ns": t0, "t_end_ns": t1, "duration_s": duration,
                     "d0": setup.d0, "distance": float(leg["distance"]), "vx_ref": vx_r, "vtheta_ref": vt_r, "vx": vx_g,
                     "vtheta": vt_g, "in_group": bool(in_group), "imu_ok": bool(leg["imu_ok"]), "x0": float(start[0, 2]),
                     "y0": float(start[1, 2]), "heading0": float(math.atan2(start[1, 0], start[0, 0])),
                     "ref_x": float(T_L[0, 2]), "ref_y": float(T_L[1, 2]), "ref_theta": float(math.atan2(T_L[1, 0], T_L[0, 0]))})  # fmt: skip
        T_odo.append(T)
        T_ref.append(T_L)
    t_odo = track.by_stamp()[0]
    period = float(np.median(np.diff(t_odo))) * 1e-9 if len(t_odo) > 1 else math.nan
    info = {"bag": bag.name, "legs": len(rows), "odometry_period_s": period, **_clock_info(ref, setup), **_body_info(ref, setup)}
    xy = ref.T[:, :2, 2][np.all(np.isfinite(ref.T[:, :2, 2]), axis=1)]
    step = max(1, len(xy) // MAP_POINTS)
    return _BagCal(rows, T_odo, T_ref, info, xy[::step].copy(), skipped, notes, _body_motions(recording, alignment, setup))


def calibration_legs(
    sessions: Sequence[Session],
    *,
    odometry: str = "auto",
    jobs: int | None = 1,
    progress: bool | None = None,
    salvage: bool = False,
    scheduler: str | None = None,
) -> CalibrationLegs:
    """The legs of every session's bags for a calibration (module docstring).

    Parameters
    ----------
    sessions : sequence of Session
        :func:`jou_lib.pipeline.sessions.sessions`; each a setup and its bags, baglists or folders.
    odometry : {'auto', 'raw', 'filtered'}
        The odometry calibrated (:func:`odometry_role`).
    jobs : int or None
        Worker processes, one bag each (None: every CPU); the result does not depend on it.
    progress : bool or None
        A progress bar over the bags on stderr (None: when stderr is a terminal).
    scheduler : str, optional
        A Dask distributed scheduler's address (or ``local:N``) instead of ``jobs`` (:mod:`jou_lib.pipeline.batch`).
    salvage : bool
        Read a ROS1 bag cut short up to its last complete chunk.

    Raises
    ------
    JouError
        A bag that cannot be read or aligned (the first in input order), a missing topic, no leg.
    """
    if not sessions:
        raise JouError("calibrate", "no session given")
    work, choices, setups, notes, shares_of = [], {}, {}, [], {}
    for s in sessions:
        choice = odometry_role(s.setup, odometry)
        choices[s.name] = choice
        setups[s.name] = s.setup
        by_item = inputs_by_item(list(s.inputs))
        lists = unique_baglists([bl for _, ls in by_item for bl in ls], notes)
        pairs = left_out(unique_bags(lists, notes), s.setup.session, notes)
        session_of = session_names(by_item, s.setup.session, s.name or s.setup.name)  # what the session's bags share
        refused: dict = {}
        found, shared = session_alignments([e.bag for _, e in pairs], [session_of[file_key(e.bag)] for _, e in pairs], s.setup,
                                           jobs=jobs, salvage=salvage, scheduler=scheduler, refused=refused)  # fmt: skip
        notes += [f"{s.name}: {n}" if len(sessions) > 1 else n for n in shared]
        if refused and len(refused) == len(pairs):  # every bag of the session refused: the first one's error
            raise refused[min(refused)]
        for k, ((bl, entry), al) in enumerate(zip(pairs, found)):
            if k in refused:  # left out like a leave_out (its session's notes say so)
                continue
            work.append((s.name, (entry.bag, bl.side, bl.title, s.setup, choice.role, salvage, al)))
            shares_of[len(work) - 1] = session_of[file_key(entry.bag)]
    if progress is None:
        progress = bool(getattr(sys.stderr, "isatty", lambda: False)())
    rows, T_odo, T_ref, infos, paths, skipped, motions = [], [], [], [], {}, [], {}
    with bag_results(_calibration_bag, [a for _, a in work], [a[0] for _, a in work], jobs, progress=progress,
                     salvage=salvage, scheduler=scheduler) as results:  # fmt: skip
        for k, ((session, _), res) in enumerate(zip(work, results)):
            if isinstance(res, JouError):
                raise res
            notes.extend(f"{session}: {n}" if len(sessions) > 1 else n for n in res.notes)
            rows += [{"session": session, **r} for r in res.rows]
            T_odo += res.T_odo
            T_ref += res.T_ref
            # who shares the bag's body: its session's bags aligned together carry the one pooled pose
            group = f"{session}|{shares_of[k]}|{res.info['body_x']!r},{res.info['body_y']!r},{res.info['body_yaw']!r}"
            infos.append({"session": session, **res.info, "body_group": group})
            if res.motions:
                motions[(session, res.info["bag"])] = res.motions
            paths[(session, res.info["bag"])] = res.path
            skipped += [{"session": session, **s} for s in res.skipped]
    if not rows:
        why = "; ".join(sorted({s["reason"] for s in skipped})) or "no reference samples"
        raise JouError(", ".join(str(i) for s in sessions for i in s.inputs), f"no usable leg found ({why})")
    legs = pd.DataFrame(rows)
    legs = legs.astype({"leg": "int64", "t_start_ns": "int64", "t_end_ns": "int64", "imu_ok": bool, "in_group": bool})
    return CalibrationLegs(legs, T_odo, np.stack(T_ref), pd.DataFrame(infos), paths, choices, setups, notes, skipped, motions)


def calibration_inputs(setup: Setup, inputs: Sequence[str | os.PathLike]) -> list[Session]:
    """One session per input of one setup: a folder (a day's recordings: its baglists, or without any
    its bags, as :func:`jou_lib.pipeline.sessions.sessions` reads a folder), a baglist or a bag, named
    by its file name (the unit of ``--heldout session``)."""
    out, seen = [], set()
    for item in inputs:
        path = Path(item)
        if is_folder(path):
            lists = sorted(path.glob("*.baglist"))
            expanded = tuple(lists) if lists else (path,)
        else:
            expanded = (path,)
        name = Path(item).name or str(item)
        k = 2
        base = name
        while name in seen:
            name = f"{base}-{k}"
            k += 1
        seen.add(name)
        out.append(Session(name, setup, expanded))
    return out


#: Where a fold's body in base_link comes from (:func:`heldout_body_frames`): estimated from its training
#: bags alone; fitted on the held-out unit itself (no training bag shares the body, or their motion does
#: not fix it); the setup's ``body_in_base``; the setup's reflector layout (triplets).
BODY_SOURCES = ("training units", "held-out unit", "setup", "reflector layout")


def _training_body(motions: list, used: Sequence[float], undetermined: str, max_sd_m: float, slip: bool = False
                   ) -> tuple[NDArray[np.float64] | None, list[str], str]:  # fmt: skip
    """The body from the training bags' rows: [x, y, yaw] (None when their motion does not fix the yaw),
    the components kept from the pooled estimate (their motion does not fix them to ``max_sd_m``, the
    alignment's limit for the setup's leg length), and why not; ``slip``: base_link's sideslip fitted with it
    (:func:`jou_lib.pipeline.alignment.slips`)."""
    from .body_offset import solve_body_in_base

    try:
        b = solve_body_in_base(motions, "the training bags", slip=slip)
    except JouError as err:
        return None, [], err.what
    if not b.sd_yaw <= BODY_MAX_SD_YAW:
        return None, [], f"their motion fixes the yaw only to ±{math.degrees(b.sd_yaw):.2f}°"
    out, kept = np.array([b.x, b.y, b.yaw]), []
    for k, c in enumerate(("x", "y")):
        if c in undetermined.split(", "):  # undetermined by every bag together: 0, as the legs were cut
            out[k] = used[k]
        elif not (getattr(b, f"{c}_identified") and getattr(b, f"sd_{c}") <= max_sd_m):
            out[k] = used[k]
            kept.append(c)
    return out, kept, ""


def heldout_body_frames(cl: CalibrationLegs, held_out: NDArray[np.bool_]) -> tuple[NDArray[np.float64], pd.DataFrame]:
    """A fold's reference motions with the body in base_link estimated without its held-out legs' bags
    (module docstring).

    Parameters
    ----------
    cl : CalibrationLegs
    held_out : (N,) bool
        The fold's held-out legs.

    Returns
    -------
    T_ref : (N, 3, 3)
        Every leg's reference motion of base_link in the fold's frame: for the bags of a
        ``body_in_base: auto`` body that held-out and training bags share, ``D⁻¹ T_L D`` with the body the
        training bags alone give; every other leg's as it is (``cl.T_ref``).
    bodies : DataFrame
        One row per body (its bags) that holds held-out legs: ``session``, ``bags`` (the held-out
        bags), ``source`` (:data:`BODY_SOURCES`), ``training_bags`` (their count), ``x``, ``y``, ``yaw``
        (the body used for the held-out legs in this fold), ``pooled_x``, ``pooled_y``, ``pooled_yaw``
        (the one the legs were cut with), ``from_heldout`` (components taken from an estimate the
        held-out bags entered: all three for source 'held-out unit', else those the training bags' motion
        does not fix), ``why``.
    """
    from .pose_tracks import body_frame_change

    held_out = np.asarray(held_out, dtype=bool)
    T_ref = cl.T_ref.copy()
    bag_key = list(zip(cl.legs["session"].astype(str), cl.legs["bag"].astype(str)))
    held_bags = {k for k, h in zip(bag_key, held_out) if h}
    rows = []
    bags = cl.bags.assign(key=list(zip(cl.bags["session"].astype(str), cl.bags["bag"].astype(str))))
    if "body_group" not in bags:
        bags["body_group"] = [f"{s}|{b}" for s, b in bags["key"]]
    for group, g in bags.groupby("body_group", sort=False):
        test = [k for k in g["key"] if k in held_bags]
        if not test:
            continue
        r0 = g.iloc[0]
        used = (float(r0["body_x"]), float(r0["body_y"]), float(r0["body_yaw"]))
        row = {"session": r0["session"], "bags": ", ".join(b for _, b in test), "training_bags": 0, "x": used[0], "y": used[1],
               "yaw": used[2], "pooled_x": used[0], "pooled_y": used[1], "pooled_yaw": used[2], "from_heldout": "", "why": ""}  # fmt: skip
        if r0["body"] == "auto (point)":  # a position reference's point: estimated with every bag, not per fold
            rows.append({**row, "source": "held-out unit", "from_heldout": "x, y",
                         "why": "a position reference's point is estimated from every bag of its session, the held-out ones too"})  # fmt: skip
            continue
        if r0["body"] != "auto":
            rows.append({**row, "source": "setup" if r0["body"] == "setup" else "reflector layout"})
            continue
        train = [k for k in g["key"] if k not in held_bags]
        motions = [m for k in train for m in cl.body_motions.get(k, [])]
        row["training_bags"] = len(train)
        setup = cl.setups[r0["session"]]
        limit = body_max_sd_m(setup.d0)
        b, kept, why = _training_body(motions, used, str(r0["body_undetermined"] or ""), limit, slips(setup)) if motions else (None, [], "")
        if b is None:
            why = f"the training bags' {why}" if why else "no training bag shares this body"
            rows.append({**row, "source": "held-out unit", "from_heldout": "x, y, yaw", "why": why})
            continue
        D = body_frame_change(used, b)
        members = set(g["key"])
        legs_of = np.array([k in members for k in bag_key], dtype=bool)
        T_ref[legs_of] = se2_inv(D) @ T_ref[legs_of] @ D
        rows.append({**row, "source": "training units", "x": float(b[0]), "y": float(b[1]), "yaw": float(b[2]),
                     "from_heldout": ", ".join(kept), "why": f"the training bags' motion does not fix {' and '.join(kept)}" if kept else ""})  # fmt: skip
    cols = ["session", "bags", "source", "training_bags", "x", "y", "yaw", "pooled_x", "pooled_y", "pooled_yaw", "from_heldout", "why"]
    return T_ref, pd.DataFrame(rows, columns=cols)
