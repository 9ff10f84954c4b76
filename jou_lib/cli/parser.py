"""The argument parser of ``jou``: every subcommand, its options and the function it runs.
"""

from __future__ import annotations

import argparse

from .. import __version__
from .commands import (
    _cmd_annotate, _cmd_apply, _cmd_calibrate, _cmd_export, _cmd_extract, _cmd_fit, _cmd_inspect, _cmd_rosparam,
    _cmd_simulate, _cmd_stats, _cmd_tum, _cmd_vive,
)  # fmt: skip
from .jou_import import _add_import_parsers

__all__ = ["build_parser"]


def _add_setup(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--setup", metavar="SETUP.yaml", help=f"the recording setup (default: data/setups/jackal_thesis.yaml): {what}")


def _add_scheduler(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scheduler", metavar="ADDRESS", help="read the bags on a Dask distributed cluster: its scheduler's address "
                                                           "(tcp://host:8786), or local:N for N local workers; the output is "
                                                           "that of --jobs (needs dask.distributed)")  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jou", description="Odometry uncertainty from ROS bags and a reference tracker (see README)."
    )
    parser.add_argument("--version", action="version", version=f"jou {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("calibrate", help="a robot's wheel odometry calibrated from its recordings: multipliers, noise model, ROS parameters, "
                                         "a report (a setup with kinematics: {type: car-like}: the bicycle model's speed scale, "
                                         "steering scale and offset)")  # fmt: skip
    p.add_argument("setup_file", metavar="SETUP.yaml", help="the recording setup, or a sessions file (a YAML list of {setup, bags, name})")
    p.add_argument("inputs", nargs="*", metavar="BAG|BAGLIST|FOLDER", help="the recordings; each input is a session (a folder: its baglists, else its bags)")
    p.add_argument("--out", required=True, metavar="DIR", help="the folder to write (index.html, calibration.yaml, the ROS parameters, MODEL.yaml, legs.csv)")
    p.add_argument("--jobs", type=int, metavar="N", help="worker processes reading bags and drawing the report's figures (default: all CPUs); the output does not depend on it")
    _add_scheduler(p)
    p.add_argument("--track-width", type=float, metavar="M", help="the odometry's nominal track width in m (default: the setup's wheels.track)")
    p.add_argument("--heldout", choices=("auto", "bag", "session"), default="auto",
                   help="the independent unit, clustered and held out in turn (default auto: the session where a session's bags "
                        "share estimated parameters and there are 3 sessions or more, else the bag)")
    p.add_argument("--odometry", choices=("auto", "raw", "filtered"), default="auto",
                   help="the odometry calibrated (default auto: topics.odom_raw when the setup has one, else odom_filtered)")
    p.add_argument("--salvage", action="store_true", help="read a bag cut short up to its last complete chunk")
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser("inspect", help="what bags hold (topics, rates, gaps, clocks), the roles their topics could play, "
                                       "and a draft setup")  # fmt: skip
    p.add_argument("inputs", nargs="+", metavar="BAG|BAGLIST|FOLDER", help="the recordings (a folder: its baglists, else its bags)")
    p.add_argument("--write-setup", metavar="SETUP.yaml",
                   help="write a draft setup (a comment on every key; auto where jou estimates) and check it on the first bag; "
                        "never over an existing file")  # fmt: skip
    p.set_defaults(func=_cmd_inspect)

    p = sub.add_parser("fit", help="fit the quadratic velocity model (eqs. 4.57-4.67) or the physical model to group statistics")
    p.add_argument("stats", metavar="STATS.csv", help="group statistics (SPEC §4 schema)")
    p.add_argument("--out", required=True, metavar="MODEL.yaml", help="where to write the model")
    p.add_argument("--model", choices=("quadratic", "physical"), default="quadratic",
                   help="quadratic: MODEL.yaml (default); physical: lever arm, scale, drift, per-metre noise (kind: physical)")
    p.add_argument("--variable", choices=("vtheta", "curvature"),
                   help="quadratic: in vtheta (the thesis's, one speed per side; default) or in the curvature vtheta/vx (several speeds)")
    p.add_argument("--lever", choices=("mirrored", "per_side", "common", "none"),
                   help="physical: the reference frame's lever arm (default: mirrored for a triplet setup, common for a pose setup)")
    p.set_defaults(func=_cmd_fit)
    _add_setup(p, "check that the statistics' d0 is the setup's leg length; the physical model's lever arm")

    p = sub.add_parser("simulate", help="write simulated experiments as ROS1 bags with a known ground truth")
    p.add_argument("experiment", choices=("uncertainty", "sensors", "vive-leica"))
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--truth", metavar="STATS.csv|MODEL.yaml", help="uncertainty: the ground truth (default: the thesis's statistics)")
    p.add_argument("--loops", type=int, help="uncertainty: loops per trajectory and IMU state")
    p.add_argument("--compression", choices=("bz2", "lz4"), help="uncertainty: chunk compression")
    p.add_argument("--physics", metavar="PHYSICAL.yaml", help="uncertainty: odometry errors from physical parameters (kind: physical)")
    p.add_argument("--imu-outage", metavar="KIND:AT_LEG",
                   help="uncertainty: in every IMU-initialised bag the IMU starts late (late_start) or fails (failure) "
                        "AT_LEG legs into the bag, e.g. failure:2.5")  # fmt: skip
    p.set_defaults(func=_cmd_simulate)
    _add_setup(p, "the bags' topics, reflector layout, Vive mount and leg length")

    p = sub.add_parser("extract", help="one row per leg from baglists and their bags (thesis §5.4.3), or from bags")
    p.add_argument("baglists", nargs="+", metavar="BAGLIST|BAG|FOLDER",
                   help="baglists, bags (each a trajectory of its own), or folders of bags (every bag in it)")
    p.add_argument("--out", required=True, metavar="LEGS.csv")
    p.add_argument("--salvage", action="store_true", help="read a bag cut short up to its last complete chunk, listing what was lost")
    p.add_argument("--jobs", type=int, metavar="N", help="worker processes, one bag each (default: all CPUs); the output does not depend on it")
    _add_scheduler(p)
    p.set_defaults(func=_cmd_extract)
    _add_setup(p, "topics, reference, leg and grouping rules")

    p = sub.add_parser("stats", help="mean error and covariance per group (eqs. 4.55-4.56), outliers removed")
    p.add_argument("legs", nargs="+", metavar="LEGS.csv")
    p.add_argument("--out", required=True, metavar="STATS.csv")
    p.add_argument("--alpha", type=float, default=0.01, help="outlier test level per group (0: keep every leg)")
    p.add_argument("--ddof", type=int, choices=(0, 1), default=1, help="covariance normalisation n - ddof")
    p.add_argument("--d0", type=float, help="leg length in m the statistics refer to (default: the legs' d0 column; 0: median distance)")
    p.set_defaults(func=_cmd_stats)
    _add_setup(p, "its leg length is d0 for a LEGS.csv without a d0 column")

    p = sub.add_parser("vive", help="Vive tracker errors against the Leica (experiment 2, eqs. 4.42, 6.2)")
    p.add_argument("data", metavar="DATA", help="experiment-2 folder (a bag and reflectors_T.csv)")
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=_cmd_vive)
    _add_setup(p, "the Vive and Leica topics")

    p = sub.add_parser("export", help="every supported topic of a bag to one columnar file per topic")
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics (default: every supported one); with --setup a role name (odom_filtered …) stands for its topic")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet")
    p.set_defaults(func=_cmd_export)
    _add_setup(p, "resolves role names given to --topics")

    p = sub.add_parser("apply", help="corrected poses and covariances between SLAM-like updates (thesis §7)")
    p.add_argument("model", metavar="MODEL.yaml", help="a quadratic MODEL.yaml or a physical model (kind: physical)")
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--out", required=True, metavar="POSES.csv")
    p.add_argument("--scaling", choices=("linear", "compounded"), default="linear", help="covariance growth with distance")
    p.add_argument("--update-distance", type=float, default=0.15, help="m driven between SLAM updates (default 0.15)")
    p.set_defaults(func=_cmd_apply)
    _add_setup(p, "the odometry, raw odometry and command topics, and the velocity source")

    p = sub.add_parser("rosparam", help="export a model as ROS parameters: jou's namespace, or those diff_drive_controller / robot_localization read")
    p.add_argument("model", metavar="MODEL.yaml")
    p.add_argument("--out", required=True, metavar="PARAMS.yaml")
    p.add_argument("--scaling", choices=("linear", "compounded"), default="linear")
    p.add_argument("--update-distance", type=float, default=0.15, help="m between updates; diff_drive_controller: the distance of the pose diagonal")
    p.add_argument("--for", dest="for_node", choices=("jou", "diff_drive_controller", "robot_localization"), default="jou",
                   help="whose parameters (default: jou's own namespace)")
    p.add_argument("--ros", type=int, choices=(1, 2), help="the YAML form: 1 (rosparam load) or 2 (ros__parameters); default 1")
    p.add_argument("--vx", type=float, help="nominal forward velocity in m/s (default 0.5)")
    p.add_argument("--vtheta", type=float, help="diff_drive_controller: nominal angular velocity in rad/s (default 0)")
    p.add_argument("--rate", type=float, help="the odometry's publish rate in Hz (default 50)")
    p.add_argument("--node", help="the node name: the top-level key (default from the setup / the node's usual name)")
    p.add_argument("--topic", help="robot_localization: the odometry topic (default: the setup's odom_filtered)")
    p.set_defaults(func=_cmd_rosparam)
    _add_setup(p, "the topics written into the parameters, the node names")

    p = sub.add_parser("import", help="another robot's logs as a ROS1 bag with standard messages, and its setup file")
    _add_import_parsers(p)


    p = sub.add_parser("annotate", help="a copy of a bag whose odometry carries the model's covariances (pose: §7, twist: per second)")
    p.add_argument("model", metavar="MODEL.yaml", help="a quadratic MODEL.yaml or a physical model (kind: physical)")
    p.add_argument("bag", metavar="BAG", help="a ROS1 *.bag or a ROS2 bag (folder, *.db3, *.mcap)")
    p.add_argument("--out", required=True, metavar="OUT", help="the copy: *.bag for ROS1, a folder for ROS2 (same storage)")
    p.add_argument("--scaling", choices=("linear", "compounded"), default="linear", help="pose covariance growth with distance")
    p.add_argument("--update-distance", type=float, default=0.15, help="m driven between resets of the pose covariance (default 0.15; inf: never)")
    p.add_argument("--include-mean", action="store_true", help="pose covariance about the uncorrected pose: Σ + ē ēᵀ")
    p.set_defaults(func=_cmd_annotate)
    _add_setup(p, "the odometry under test, its raw odometry and commands")

    p = sub.add_parser("tum", help="a bag's reference and odometries at the reference samples, in TUM format")
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=_cmd_tum)
    _add_setup(p, "the reference and the odometry topics")
    return parser
