"""``jou import``: another robot's logs as a ROS1 bag and its setup file — the command and the
parsers of its sources.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import JouError
from .options import _finite, _note


def _cmd_import(args: argparse.Namespace) -> str:
    import numpy as np

    # huge values in a log overflow on the way: computed quietly, refused where the bag's tables are
    # checked (jou_lib.importers._outputs.check_tables): a one-line error, never a raw warning
    with np.errstate(all="ignore"):
        return _import(args)


def _import_reference(args):
    """``jou import ticks|steering``'s ``--reference KIND:FILE`` with its mocap options, or None; the
    mocap options without a reference are refused."""
    from ..importers.reference import parse_reference

    mocap = {"object": args.object, "up": args.up, "angles": args.angles, "euler": args.euler, "length_unit": args.length_unit}
    ref = parse_reference(args.reference, **mocap) if args.reference is not None else None
    if ref is None and any(v is not None for k, v in mocap.items() if k != "euler"):
        raise JouError("--object/--up/--angles/--length-unit", "describe the reference: give --reference KIND:FILE")
    return ref


def _import(args: argparse.Namespace) -> str:
    from ..importers._outputs import check_import_outputs

    kind = args.source
    setup_out = getattr(args, "setup_out", None)
    if kind == "turtlebot":
        from ..importers import turtlebot

        files = turtlebot.find_trial_files(args.input)
        check_import_outputs(args.out, setup_out, [files.kobuki, files.navx, files.mocap])  # before any work
        from ..importers.kobuki import KOBUKI, KobukiKinematics

        kin = KOBUKI
        if args.radii is not None or args.track is not None:  # corrected wheels (jou calibrate's calibration.yaml)
            radii = args.radii or (KOBUKI.wheel_radius_m, KOBUKI.wheel_radius_m)
            track = KOBUKI.track_m if args.track is None else args.track
            for flag, v in (("--radii", radii[0]), ("--radii", radii[1]), ("--track", track)):
                _finite(flag, v, low=0.0, low_open=True)
            kin = KobukiKinematics(KOBUKI.ticks_per_rev, float(radii[0]), float(track), float(radii[1]))
        res = turtlebot.import_turtlebot(
            args.input, args.out, setup_out=setup_out, body_in_base=args.body_in_base, mocap_object=args.object, kinematics=kin,
        )  # fmt: skip
        inputs = [args.input]
    elif kind == "plaza":
        from ..importers import plaza

        check_import_outputs(args.out, setup_out, [args.input])
        res = plaza.import_plaza(args.input, args.out, setup_out=setup_out)
        inputs = [args.input]
    elif kind == "ticks":
        from ..importers._time import TimeBasis
        from ..importers.ticks import WheelEncoders, import_ticks, parse_wrap

        ref = _import_reference(args)
        inputs = [args.input] + ([ref.path] if ref is not None else [])
        check_import_outputs(args.out, setup_out, inputs)
        rl, rr = args.radii if args.radii is not None else (args.radius, args.radius)
        enc = WheelEncoders(args.ticks_per_rev, rl, rr, args.track, parse_wrap(args.wrap), *args.signs)
        basis = TimeBasis.from_options(args.time_unit, args.period, args.rate)
        res = import_ticks(
            args.input, args.out, enc, columns=args.columns, time_basis=basis, reference=ref, setup_out=setup_out,
            body_in_base=args.body_in_base, leg_length_m=args.leg_length,
        )  # fmt: skip
    elif kind == "steering":
        from ..importers._time import TimeBasis
        from ..importers.steering import import_steering
        from ..io.setup import load_setup

        ref = _import_reference(args)
        inputs = [args.input] + ([ref.path] if ref is not None else [])
        check_import_outputs(args.out, None, inputs)
        res = import_steering(args.input, args.out, load_setup(args.setup), columns=args.columns,
                              time_basis=TimeBasis.from_options(args.time_unit, args.period, args.rate),
                              steering_unit=args.steering_unit, reference=ref, topic=args.topic, fields=args.fields)  # fmt: skip
    elif kind == "tum":
        from ..importers.tum_pair import import_tum

        inputs = [args.input, args.reference_tum]
        check_import_outputs(args.out, setup_out, inputs)
        res = import_tum(
            args.input, args.reference_tum, args.out, setup_out=setup_out, time_unit=args.time_unit or "s",
            body_in_base=args.body_in_base, leg_length_m=args.leg_length,
        )  # fmt: skip
    else:  # motive, vicon
        from ..importers.reference import import_mocap

        inputs = [args.input]
        res = import_mocap(
            kind, args.input, args.out, object_name=args.object, up=args.up, angles=getattr(args, "angles", None),
            euler=args.euler, length_unit=getattr(args, "length_unit", None), setup_out=setup_out,
        )  # fmt: skip
    for note in res.notes:
        _note(f"jou import: {note}")
    setup = f" and {setup_out}" if setup_out else ""
    return f"jou import {kind}: {', '.join(Path(i).name for i in inputs)} -> {args.out}{setup}"


def _add_import_parsers(p: argparse.ArgumentParser) -> None:
    """``jou import KIND …``: one sub-command per kind of log."""
    kinds = p.add_subparsers(dest="source", required=True, metavar="KIND")

    def common(k: argparse.ArgumentParser, setup: bool = True) -> None:
        k.add_argument("--out", required=True, metavar="BAG", help="the ROS1 bag to write (*.bag)")
        k.add_argument("--setup-out", metavar="SETUP.yaml", help="also write a setup file (SPEC §5) for the bag" if setup else argparse.SUPPRESS)
        k.set_defaults(func=_cmd_import)

    def mocap(k: argparse.ArgumentParser, vicon: bool, motive: bool) -> None:
        k.add_argument("--object", help="the rigid body / object of the robot (default: the export's only one)")
        k.add_argument("--up", choices=("y", "z"), help="the export's up axis (default: Motive y, Vicon z); the yaw is taken about it")
        if vicon:
            k.add_argument("--angles", choices=("helical", "euler-xyz"), help="Vicon: how RX RY RZ are read (default helical, axis-angle)")
        k.add_argument("--euler", choices=("intrinsic", "extrinsic"), default="intrinsic",
                       help="Euler angles about the rotating (default) or the fixed axes")  # fmt: skip
        if motive:
            k.add_argument("--length-unit", choices=("m", "cm", "mm"), help="Motive: only for an export whose header has no Length Units")

    def readings(k: argparse.ArgumentParser) -> None:
        """A CSV of readings' time column (a clock, or a cycle counter) and the reference in the same bag."""
        t = k.add_mutually_exclusive_group()
        t.add_argument("--time-unit", choices=("s", "ms", "us", "ns"), help="the time column is a clock in this unit")
        t.add_argument("--period", type=float, metavar="S", help="the time column counts cycles of S seconds")
        t.add_argument("--rate", type=float, metavar="HZ", help="the time column counts cycles at HZ")
        k.add_argument("--reference", metavar="KIND:FILE", help="the reference in the same bag: motive:TAKE.csv, vicon:EXPORT.csv or tum:REF.tum")
        mocap(k, vicon=True, motive=True)

    def setup_opts(k: argparse.ArgumentParser) -> None:
        k.add_argument("--body-in-base", type=float, nargs=3, metavar=("X", "Y", "YAW"),
                       help="the setup's body_in_base (m, m, rad; default auto: estimated per bag by jou extract)")  # fmt: skip
        k.add_argument("--leg-length", type=float, metavar="M", help="the setup's legs.length in m (default 0.5)")

    k = kinds.add_parser("turtlebot", help="a PHIL TurtleBot 2 trial folder (Kobuki ticks + navX + Vicon)")
    k.add_argument("input", metavar="TRIAL_DIR")
    common(k)
    k.add_argument("--body-in-base", type=float, nargs=3, metavar=("X", "Y", "YAW"),
                   help="the tracked body's pose in base_link (m, m, rad) instead of this trial's estimate")  # fmt: skip
    k.add_argument("--object", default="phil_turtlebot", help="the Vicon object of the robot")
    k.add_argument("--radii", type=float, nargs=2, metavar=("LEFT", "RIGHT"),
                   help="the wheel radii in m (default the Kobuki's 0.035; corrected ones: jou calibrate's calibration.yaml)")  # fmt: skip
    k.add_argument("--track", type=float, metavar="M", help="the track width in m (default the Kobuki's 0.230)")

    k = kinds.add_parser("plaza", help="a CMU Plaza lawn-mower .mat file (dead reckoning + RTK)")
    k.add_argument("input", metavar="FILE.mat")
    common(k)

    k = kinds.add_parser("ticks", help="wheel-encoder ticks (CSV: time, left, right) -> nav_msgs/Odometry, and a reference")
    k.add_argument("input", metavar="TICKS.csv")
    common(k)
    k.add_argument("--ticks-per-rev", type=float, required=True, metavar="N", help="encoder ticks per wheel revolution")
    r = k.add_mutually_exclusive_group(required=True)
    r.add_argument("--radius", type=float, metavar="R", help="the wheel radius (m)")
    r.add_argument("--radii", type=float, nargs=2, metavar=("LEFT", "RIGHT"), help="the wheel radii (m)")
    k.add_argument("--track", type=float, required=True, metavar="M", help="the distance between the wheels' contact points (m)")
    k.add_argument("--wrap", default="none", metavar="MODULUS|none",
                   help="the counter's modulus, e.g. 65536, 2^16, 2^32 (default none: a jump like a wrap is refused)")  # fmt: skip
    k.add_argument("--signs", type=int, nargs=2, default=(1, 1), metavar=("SL", "SR"),
                   help="tick direction per wheel: +1 if the count grows driving forward, -1 if mirrored (default 1 1)")  # fmt: skip
    k.add_argument("--columns", nargs=3, default=("time", "left", "right"), metavar=("TIME", "LEFT", "RIGHT"),
                   help="the column names (default time left right)")  # fmt: skip
    readings(k)
    setup_opts(k)

    k = kinds.add_parser("steering", help="a car's speed and steering (CSV: time, speed, steering; or a bag's AckermannDriveStamped) "
                                          "-> nav_msgs/Odometry through the bicycle model of the setup's kinematics, and a reference")  # fmt: skip
    k.add_argument("input", metavar="READINGS.csv|BAG")
    common(k, setup=False)
    k.add_argument("--setup", required=True, metavar="SETUP.yaml",
                   help="the car's setup: its kinematics (car-like: wheelbase, steering_factor, steering_offset, speed_scale) "
                        "and its odometry topic")  # fmt: skip
    k.add_argument("--columns", nargs=3, default=("time", "speed", "steering"), metavar=("TIME", "SPEED", "STEERING"),
                   help="the column names (default time speed steering)")  # fmt: skip
    k.add_argument("--steering-unit", choices=("rad", "deg"), default="rad", help="the steering column's unit (default rad)")
    k.add_argument("--topic", help="a bag's ackermann_msgs/AckermannDriveStamped topic (default: its only one); the setup's "
                                   "reference topic is copied from the bag")  # fmt: skip
    k.add_argument("--fields", nargs=2, metavar=("SPEED", "STEERING"),
                   help="a bag topic of another stamped type: its speed and steering columns (e.g. vx wz of a TwistStamped)")
    readings(k)

    k = kinds.add_parser("motive", help="an OptiTrack Motive CSV export -> geometry_msgs/PoseStamped")
    k.add_argument("input", metavar="TAKE.csv")
    common(k, setup=False)
    mocap(k, vicon=False, motive=True)

    k = kinds.add_parser("vicon", help="a Vicon Nexus/Tracker CSV export (Objects/Segments) -> geometry_msgs/PoseStamped")
    k.add_argument("input", metavar="EXPORT.csv")
    common(k, setup=False)
    mocap(k, vicon=True, motive=False)

    k = kinds.add_parser("tum", help="two TUM files (odometry, reference) -> nav_msgs/Odometry and PoseStamped")
    k.add_argument("input", metavar="ODOM.tum")
    k.add_argument("reference_tum", metavar="REF.tum")
    common(k)
    k.add_argument("--time-unit", choices=("s", "ms", "us", "ns"), help="the files' time unit (default s, the TUM format's)")
    setup_opts(k)
