"""Import one trial of the PHIL TurtleBot 2 recordings (Kobuki + navX + Vicon) as a ROS1 bag.

A trial folder holds ``kobuki_data_*.csv`` (wheel ticks, Unix time), ``rio-data-*.csv`` (navX IMU,
FPGA clock) and ``mocap_export.csv`` (Vicon, frame numbers only). :func:`import_turtlebot` makes:

=========================  ===========================  =================================================
topic                      type                         content (role in the setup)
=========================  ===========================  =================================================
``/odom``                  nav_msgs/Odometry            wheel odometry from the ticks, Kobuki kinematics
                                                        (:mod:`.kobuki`), odom → base_footprint (odom_raw)
``/odometry/filtered``     nav_msgs/Odometry            :func:`jou_lib.core.ekf.fuse_odometry` of ``/odom`` and
                                                        the navX gyro, bias from standstill (odom_filtered)
``/imu/data``              sensor_msgs/Imu              the navX, its clock aligned to the Kobuki's (imu)
``/vicon/phil_turtlebot``  geometry_msgs/PoseStamped    the Vicon body, on the mocap's own clock (reference)
=========================  ===========================  =================================================

Clocks. The Kobuki log is on Unix time: it is the bag's clock. The navX's FPGA clock is aligned to
it by :func:`jou_lib.pipeline.clock.align_signals` (gyro yaw rate against the wheels' yaw rate, searched
±5 s around "both logs started together"), because the EKF needs the two on one clock; if the trial
has too little turning to align on, the log starts are taken as simultaneous and a warning says so.
The mocap has frame numbers only: it is stamped ``epoch + (frame − first frame) / rate`` with the
epoch the first Kobuki stamp, and left **unaligned** in the bag — the setup says
``clock_offset: auto`` so that jou's extraction estimates it; the offset the clock module finds at
import (mocap against the wheel odometry) is reported too.

The body. The Vicon object's origin and axes are not base_link's. ``body_in_base`` is estimated
from the motion (:mod:`jou_lib.pipeline.body_offset`: the base point has no lateral velocity; the wheel
speed gives the longitudinal offset) unless given. (``dot-offsets-from-centroid.csv`` of the PHIL
data concerns the AprilTags ``phil_tag_*``, not the robot's marker body, so it cannot state it.)
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..pipeline.body_offset import BodyOffset, estimate_body_in_base
from ..io.bags import write_bag
from ..pipeline.clock import ClockAlignment, align_signals, estimate_clock_offset, pose_signals, rate_signals
from ..core.ekf import fuse_odometry, unwrap_yaw
from ..errors import JouError
from .kobuki import KOBUKI, MAX_STALE_S, KobukiKinematics, fresh_readings, read_kobuki_csv, wheel_increments, wheel_odometry
from .navx import navx_imu_table, read_navx_csv
from ._outputs import check_import_outputs, check_tables, write_import_outputs
from .setup_yaml import pose_setup, write_setup
from .vicon import planar_pose, read_vicon_csv, vicon_pose_table

__all__ = [
    "TOPICS",
    "MOCAP_TOPIC",
    "MOCAP_OBJECT",
    "LEG_LENGTH_M",
    "VX_EDGES",
    "VTHETA_EDGES",
    "TrialFiles",
    "find_trial_files",
    "TurtlebotImport",
    "import_turtlebot",
]

#: Role → topic of the bags this importer writes.
TOPICS = {"odom_filtered": "/odometry/filtered", "odom_raw": "/odom", "imu": "/imu/data"}
MOCAP_TOPIC = "/vicon/phil_turtlebot"
MOCAP_OBJECT = "phil_turtlebot"

#: Setup defaults for the PHIL trials (justified in data/setups/turtlebot2_vicon.yaml).
LEG_LENGTH_M = 0.5
VX_EDGES = (-0.5, -0.1, 0.1, 0.5)
VTHETA_EDGES = (-1.0, -0.45, -0.1, 0.1, 0.45, 1.0)


@dataclass(frozen=True)
class TrialFiles:
    """The files of one trial folder."""

    kobuki: Path
    navx: Path
    mocap: Path


def _one(folder: Path, pattern: str, what: str) -> Path:
    hits = sorted(folder.glob(pattern))
    if not hits:
        raise JouError(str(folder), f"no {pattern} ({what}) in the trial folder")
    if len(hits) > 1:
        raise JouError(str(folder), f"several {pattern} ({', '.join(h.name for h in hits)}); expected one")
    return hits[0]


def find_trial_files(trial_dir: str | os.PathLike) -> TrialFiles:
    """The Kobuki log, the navX log and the mocap export of a trial folder (each exactly once)."""
    d = Path(trial_dir)
    if not d.is_dir():
        raise JouError(str(d), "no such folder" if not d.exists() else "not a folder")
    kobuki = _one(d, "kobuki_data_*.csv", "Kobuki encoder log")
    navx = _one(d, "rio-data-*.csv", "navX IMU log")
    mocap = d / "mocap_export.csv"
    if not mocap.is_file():
        raise JouError(str(d), "no mocap_export.csv: this trial has no ground truth")
    return TrialFiles(kobuki, navx, mocap)


@dataclass(frozen=True)
class TurtlebotImport:
    """What :func:`import_turtlebot` wrote and found.

    Attributes
    ----------
    bag : Path
    setup : Path or None
    navx_alignment : ClockAlignment or None
        navX (FPGA clock) → Kobuki clock; None when the fallback to the log starts was used.
    navx_offset_ns : int
        The offset applied to the navX stamps.
    mocap_alignment : ClockAlignment
        Mocap (nominal clock) → Kobuki clock, wheel odometry as the odometry. Not applied in the bag.
    mocap_alignment_filtered : ClockAlignment or None
        The same against ``/odometry/filtered`` (what the extraction compares); None if it fails.
    body : BodyOffset
        Estimated from this trial (also when ``body_in_base`` was given, for the report).
    body_in_base : list of float
        What the setup says: the given one, or the estimate.
    facts : dict
        Durations (s), path lengths (m; the mocap's summed at its full rate), turns (rad), speed
        and yaw-rate percentiles of the mocap (smoothed over 0.3 s), the mocap clock offset (s).
    notes : list of str
        One line each, for stderr.
    """

    bag: Path
    setup: Path | None
    navx_alignment: ClockAlignment | None
    navx_offset_ns: int
    mocap_alignment: ClockAlignment
    mocap_alignment_filtered: ClockAlignment | None
    body: BodyOffset
    body_in_base: list[float]
    facts: dict[str, float]
    notes: list[str] = field(default_factory=list)


def _planar_odom(df: pd.DataFrame) -> np.ndarray:
    """``[x, y, yaw]`` (n, 3) of an odometry table, yaw unwrapped."""
    return np.stack([df["x"].to_numpy(), df["y"].to_numpy(), unwrap_yaw(df)], axis=-1)


def _facts(
    odom: pd.DataFrame, ds: np.ndarray, dth: np.ndarray, mocap_xy: np.ndarray, mocap_t_ns: np.ndarray,
    mocap_yaw: np.ndarray, align: ClockAlignment,
) -> dict[str, float]:  # fmt: skip
    """Numbers of a trial for the report (SI units)."""
    t = odom["stamp_ns"].to_numpy()
    sig = pose_signals(mocap_t_ns, np.c_[mocap_xy, mocap_yaw], 0.05, smooth_s=0.3)
    v, w = sig.values["speed"][sig.valid], sig.values["yaw_rate"][sig.valid]
    return {
        "odometry_duration_s": float((t[-1] - t[0]) * 1e-9),
        "mocap_duration_s": float((mocap_t_ns[-1] - mocap_t_ns[0]) * 1e-9),
        "wheel_path_m": float(np.sum(np.abs(ds))),
        "wheel_net_distance_m": float(np.sum(ds)),
        "mocap_path_m": float(np.sum(np.hypot(*np.diff(mocap_xy, axis=0).T))),
        "wheel_turn_rad": float(np.sum(dth)),
        "mocap_turn_rad": float(np.unwrap(mocap_yaw)[-1] - np.unwrap(mocap_yaw)[0]),
        "mocap_speed_p98_m_s": float(np.percentile(v, 98)),
        "mocap_yaw_rate_p2_rad_s": float(np.percentile(w, 2)),
        "mocap_yaw_rate_p98_rad_s": float(np.percentile(w, 98)),
        "mocap_clock_offset_s": align.offset_s,
    }


def import_turtlebot(
    trial_dir: str | os.PathLike,
    out_bag: str | os.PathLike,
    *,
    setup_out: str | os.PathLike | None = None,
    body_in_base: list[float] | None = None,
    mocap_object: str = MOCAP_OBJECT,
    kinematics: KobukiKinematics = KOBUKI,
    compression: str | None = None,
) -> TurtlebotImport:
    """Convert a PHIL trial folder into a ROS1 bag (and optionally a setup file).

    Parameters
    ----------
    trial_dir : path
        Folder with ``kobuki_data_*.csv``, ``rio-data-*.csv``, ``mocap_export.csv``.
    out_bag : path
        The bag to write (``*.bag``), atomically.
    setup_out : path, optional
        Write a setup file (SPEC §5) for this bag: pose reference ``/vicon/phil_turtlebot``,
        ``clock_offset: auto``, ``body_in_base`` (given or estimated), legs and groups of
        :data:`LEG_LENGTH_M`, :data:`VX_EDGES`, :data:`VTHETA_EDGES`.
    body_in_base : [x, y, yaw], optional
        State the body's pose in base_link instead of using this trial's estimate (e.g. the pooled
        estimate over all trials, as ``data/setups/turtlebot2_vicon.yaml`` does).
    mocap_object : str
    kinematics : KobukiKinematics
    compression : None, 'bz2' or 'lz4'

    Returns
    -------
    TurtlebotImport

    Raises
    ------
    JouError
        A missing file, a malformed row, a missing object, motions that do not agree.
    """
    if body_in_base is not None:
        b = np.asarray(body_in_base, dtype=float)
        if b.shape != (3,) or not np.all(np.isfinite(b)):
            raise JouError("body_in_base", f"must be three finite numbers [x, y, yaw] (m, m, rad), got {list(body_in_base)}")
    files = find_trial_files(trial_dir)
    check_import_outputs(out_bag, setup_out, [files.kobuki, files.navx, files.mocap])  # before any work
    notes: list[str] = []
    kob = read_kobuki_csv(files.kobuki)
    fresh = fresh_readings(kob["stamp_ns"], kob["left_ticks"], kob["right_ticks"])
    if not fresh.all():
        notes.append(
            f"{files.kobuki.name}: dropped {int((~fresh).sum())} of {len(kob)} rows that repeat the previous "
            f"encoder reading while the robot moves (runs shorter than {MAX_STALE_S:g} s)"
        )
        kob = kob[fresh].reset_index(drop=True)
    t_kob = kob["stamp_ns"].to_numpy()
    odom = wheel_odometry(t_kob, kob["left_ticks"], kob["right_ticks"], kinematics)
    odom.attrs["topic"] = TOPICS["odom_raw"]
    ds, dth = wheel_increments(kob["left_ticks"], kob["right_ticks"], kinematics)
    odo_pose = _planar_odom(odom)

    # --- navX clock -> Kobuki clock ------------------------------------------------------------
    nav = read_navx_csv(files.navx)
    for k, what in (("repeated_samples", "repeated the previous navX sample"), ("stalled_rows", "had an FPGA time that did not increase")):
        if nav.attrs[k]:
            notes.append(f"{files.navx.name}: dropped {nav.attrs[k]} rows that {what}")
    fpga = nav["fpga_ns"].to_numpy()
    gaps = np.flatnonzero(np.diff(fpga) > 500_000_000)
    if len(gaps):
        g = int(gaps[np.argmax(np.diff(fpga)[gaps])])
        notes.append(
            f"{files.navx.name}: {len(gaps)} gap(s) of more than 0.5 s between navX rows (the longest "
            f"{(fpga[g + 1] - fpga[g]) * 1e-9:.2f} s after line {int(nav['line'].iloc[g])}): over them the EKF keeps the wheels' heading"
        )
    prior = int(t_kob[0] - fpga[0])  # the two logs started together, to within seconds
    h = max(float(np.median(np.diff(t_kob))), float(np.median(np.diff(fpga)))) * 1e-9
    nav_align: ClockAlignment | None
    try:
        nav_align = align_signals(
            rate_signals(fpga, {"yaw_rate": nav["wz"].to_numpy()}, h, where=files.navx.name),
            pose_signals(t_kob, odo_pose, h, where=files.kobuki.name),
            initial_offset_ns=prior, where=f"{files.navx.name} (navX clock)",
        )  # fmt: skip
        nav_offset = nav_align.offset_ns
        notes.append(nav_align.summary())
    except JouError as err:
        nav_align = None
        nav_offset = prior
        notes.append(
            f"WARNING: {files.navx.name}: the navX clock could not be aligned to the Kobuki's ({err.what}); "
            "the two logs' first rows are taken as simultaneous (on the other PHIL trials that is off by up to 0.19 s)"
        )
    imu = navx_imu_table(nav, nav_offset)
    imu.attrs["topic"] = TOPICS["imu"]
    filt = fuse_odometry(odom, imu, gyro_bias="standstill", initial_pose="odom")
    filt.attrs.update({"topic": TOPICS["odom_filtered"], "frame_id": "odom", "child_frame_id": "base_footprint"})
    notes.append(
        f"{files.navx.name}: gyro bias {filt.attrs['gyro_bias'] * 1e3:+.2f} mrad/s from {filt.attrs['gyro_bias_still_s']:.1f} s of standstill"
    )

    # --- mocap ---------------------------------------------------------------------------------
    mc = read_vicon_csv(files.mocap, mocap_object)
    if mc.attrs["occluded"]:
        notes.append(f"{files.mocap.name}: {mc.attrs['occluded']} frames without {mocap_object} dropped")
    helical = mc[["rx", "ry", "rz"]].to_numpy()
    pos = mc[["tx", "ty", "tz"]].to_numpy()
    ref = vicon_pose_table(mc["frame"], helical, pos, mc.attrs["rate_hz"], epoch_ns=int(t_kob[0]))
    ref.attrs["topic"] = MOCAP_TOPIC
    t_ref = ref["stamp_ns"].to_numpy()
    ref_pose = planar_pose(helical, pos)
    where = f"{files.mocap.name} ({mocap_object})"
    mocap_align = estimate_clock_offset(t_ref, ref_pose, t_kob, odo_pose, where=f"{where} vs wheel odometry")
    notes.append(mocap_align.summary() + " [not applied: the bag keeps the mocap's clock, the setup says auto]")
    try:
        mocap_align_f = estimate_clock_offset(t_ref, ref_pose, t_kob, _planar_odom(filt), where=f"{where} vs filtered odometry")
        notes.append(mocap_align_f.summary())
    except JouError as err:
        mocap_align_f = None
        notes.append(f"{where} vs filtered odometry: {err.what}")

    # --- the body in base_link ------------------------------------------------------------------
    body = estimate_body_in_base(
        t_ref, ref_pose, odo_t_ns=t_kob, odo_distance=np.concatenate([[0.0], np.cumsum(ds)]),
        clock_offset_ns=mocap_align.offset_ns, where=where,
    )  # fmt: skip
    notes.append(f"{where}: {body.summary()} (estimated from this trial)")
    if body_in_base is None:
        bib = body.body_in_base
    else:
        bib = [float(v) for v in body_in_base]
        notes.append(f"{where}: body_in_base stated as {bib}, not this trial's estimate")

    facts = _facts(odom, ds, dth, pos[:, :2], t_ref, ref_pose[:, 2], mocap_align)
    tables = {
        TOPICS["odom_raw"]: ("nav_msgs/msg/Odometry", odom),
        TOPICS["odom_filtered"]: ("nav_msgs/msg/Odometry", filt),
        TOPICS["imu"]: ("sensor_msgs/msg/Imu", imu),
        MOCAP_TOPIC: ("geometry_msgs/msg/PoseStamped", ref),
    }
    setup_path = write_setup_of = None
    if setup_out is not None:
        right = kinematics.wheel_radius_m if kinematics.right_wheel_radius_m is None else kinematics.right_wheel_radius_m
        setup = pose_setup(
            f"turtlebot2-vicon-{Path(trial_dir).name}", TOPICS, MOCAP_TOPIC, bib, "auto",
            LEG_LENGTH_M, VX_EDGES, VTHETA_EDGES,
            wheels={"track": kinematics.track_m, "radii": [kinematics.wheel_radius_m, right],
                    "ticks_per_rev": kinematics.ticks_per_rev, "imported_by": "jou import turtlebot"},
        )  # fmt: skip
        src = "stated" if body_in_base is not None else f"estimated from this trial ({body.summary()})"
        header = (
            f"Setup of {Path(out_bag).name}, written by jou import turtlebot from {Path(trial_dir).name}.\n"
            f"body_in_base: {src}.\n"
            f"clock_offset: auto (at import the clock module found {mocap_align.offset_s:+.4f} s, "
            f"correlation {mocap_align.correlation:.3f}).\n"
            "Leg length and bins: the defaults of jou_lib.importers.turtlebot (see data/setups/turtlebot2_vicon.yaml)."
        )
        setup_path = Path(setup_out)
        write_setup_of = lambda p: write_setup(p, setup, header=header)  # noqa: E731
    # the bag and its setup: both new, or (on any failure) both as they were
    check_tables(tables, trial_dir)
    write_import_outputs(out_bag, lambda p: write_bag(p, tables, compression=compression), setup_out, write_setup_of)
    return TurtlebotImport(
        bag=Path(out_bag), setup=setup_path, navx_alignment=nav_align, navx_offset_ns=int(nav_offset),
        mocap_alignment=mocap_align, mocap_alignment_filtered=mocap_align_f, body=body, body_in_base=bib,
        facts=facts, notes=notes,
    )  # fmt: skip
