"""The ``jou`` command line: a thin layer over the library (SPEC §4).

Every subcommand calls one library function. User errors (:class:`jou_lib.errors.JouError`,
operating-system errors included: a read-only folder, a full disk, a closed stdout) end with exit
status 1 and one line ``jou: error: <where>: <what>``; usage errors exit 2. SIGINT, SIGTERM and
SIGHUP end with one line and exit status 128 + the signal (130, 143, 129), temporary files removed
and earlier outputs intact. ``--out`` is checked before any work: never one of the inputs.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from . import __version__
from .errors import JouError
from .io.common import Interrupted, interrupt, os_reason, pending_interrupt, reset_interrupts

__all__ = ["main", "build_parser"]


def _setup(args: argparse.Namespace):
    """The setup of ``--setup`` (default: the thesis's Jackal, data/setups/jackal_thesis.yaml)."""
    from .io.setup import load_setup

    return load_setup(args.setup)


def _legs_or_setup_d0(args: argparse.Namespace) -> float | str:
    """``'legs'`` when every LEGS.csv has a d0 column, else the setup's leg length."""
    from .io.common import read_text

    for path in args.legs:
        header = next((ln for ln in read_text(path).splitlines() if ln.strip() and not ln.startswith("#")), "")
        if "d0" not in [c.strip() for c in header.split(",")]:
            return _setup(args).d0
    return "legs"


def _outputs(*paths, folder: bool = False, inputs=()) -> Path:
    """Check ``--out`` (and the other files a command writes) before any work: a usable path
    (:func:`~jou_lib.io.common.check_output`) that is none of the inputs. Returns the first."""
    from .io.common import check_output, refuse_inputs

    if paths and paths[0] == "":
        raise JouError("--out", "an empty path; give a file or folder name")
    checked = [check_output(p, folder=folder) for p in paths]
    refuse_inputs(paths, inputs)
    return checked[0]


def _finite(flag: str, value: float, low: float, high: float = math.inf, low_open: bool = False, high_open: bool = False) -> None:
    """A number option must be finite and inside its range (``nan`` fails every comparison)."""
    ok = math.isfinite(value) and (value > low if low_open else value >= low) and (value < high if high_open else value <= high)
    if not ok:
        if math.isinf(high):
            rng = f"{'>' if low_open else '>='} {low:g}"
        else:
            rng = "in " + ("(" if low_open else "[") + f"{low:g}, {high:g}" + (")" if high_open else "]")
        raise JouError(flag, f"must be a finite number {rng}, got {value!r}")


def _note(line: str) -> None:
    """A decision reported on stderr (a stderr that cannot be written does not stop the command)."""
    with contextlib.suppress(OSError, ValueError):
        print(line, file=sys.stderr)


def _cmd_fit(args: argparse.Namespace) -> str:
    from .io.formats import read_stats

    _outputs(args.out, inputs=[args.stats])
    groups = read_stats(args.stats)
    setup = _setup(args) if args.setup is not None or (args.model == "physical" and args.lever is None) else None
    if args.setup is not None:
        other = sorted({g.d0 for g in groups if g.d0 != setup.d0})
        if other:
            raise JouError(str(args.stats), f"the statistics refer to d0 = {', '.join(f'{v:g}' for v in other)} m, "
                                            f"the setup's legs are {setup.d0:g} m ({setup.where('legs.length')})")  # fmt: skip
    n_used = sum(g.imu_ok for g in groups)
    if args.model == "physical":
        return _fit_physical(args, groups, setup, n_used)
    if args.lever is not None:
        raise JouError("--lever", "applies to --model physical only")
    from .io.formats import write_model
    from .models.quadratic import SIDES, fit_model

    model = fit_model(groups, source=str(args.stats), variable=args.variable or "vtheta")
    for side in SIDES:
        if getattr(model, side) is None:
            _note(f"jou fit: note: no IMU-initialised group with vx {'>=' if side == 'forward' else '<'} 0: the model has "
                  f"the {' and '.join(model.sides)} side only; jou apply, annotate and rosparam do not apply it {side}")  # fmt: skip
    write_model(
        model,
        args.out,
        comment=f"jou fit {Path(args.stats).name}: {n_used} of {len(groups)} groups (those with imu_ok = true)",
    )
    if model.variable == "curvature" or model.sides != SIDES:
        what = "curvature" if model.variable == "curvature" else "vtheta"
        return f"jou fit: {n_used} IMU-initialised groups of {len(groups)}, quadratic in {what}, {' and '.join(model.sides)} -> {args.out}"
    return f"jou fit: {n_used} IMU-initialised groups of {len(groups)} -> {args.out}"


def _fit_physical(args: argparse.Namespace, groups, setup, n_used: int) -> str:
    """``jou fit --model physical``: :func:`jou_lib.models.physical.fit_physical_model`, its YAML."""
    from .io.formats import write_physical_model
    from .models.physical import fit_physical_model
    from .models.quadratic import refuse_standstill

    refuse_standstill([g for g in groups if g.imu_ok], str(args.stats))  # the file named, as the quadratic fit's
    if args.variable is not None:
        raise JouError("--variable", "applies to the quadratic model only (the physical model depends on the curvature itself)")
    # a triplet reference's frame changes with the facing triplet (the thesis: mirrored lever arms);
    # a pose reference's body is one frame for every group
    lever = args.lever or ("mirrored" if setup.reference.kind == "triplets" else "common")
    fit = fit_physical_model(groups, lever=lever)
    if len(fit.sides) == 1:
        other = "backward" if fit.sides[0] == "forward" else "forward"
        _note(f"jou fit: note: no IMU-initialised group {other}: the physical model is fitted {fit.sides[0]} only; "
              f"jou apply, annotate and rosparam do not apply it {other}")  # fmt: skip
    for part, chi2, dof, inflated in (("mean", fit.chi2_mean, fit.dof_mean, fit.inflated_mean),
                                      ("covariance", fit.chi2_cov, fit.dof_cov, fit.inflated_cov)):  # fmt: skip
        if inflated:
            _note(f"jou fit: note: the physical {part} model does not explain the groups within their sampling error "
                  f"(chi2 {chi2:.3g} for {dof} degrees of freedom): its standard errors are inflated by sqrt(chi2/dof)")  # fmt: skip
    write_physical_model(fit, args.out, comment=f"jou fit --model physical {Path(args.stats).name}: {fit.meta['groups']} of "
                                                f"{len(groups)} groups (those with imu_ok = true), lever {lever}")  # fmt: skip
    est, se = fit.estimate, fit.stderr
    return (f"jou fit: physical model from {n_used} IMU-initialised groups of {len(groups)} ({' and '.join(fit.sides)}, lever "
            f"{lever}): scale {est['scale']:+.4f} ± {se['scale']:.4f}, drift {est['drift'] * 1e3:+.3f} ± "
            f"{se['drift'] * 1e3:.3f} mrad/m -> {args.out}")  # fmt: skip


def _cmd_simulate(args: argparse.Namespace) -> str:
    from . import simulate

    _outputs(args.out, folder=True)
    if args.experiment == "uncertainty":
        physics = None
        if args.physics is not None:
            from .io.formats import read_physical_model

            if args.truth is not None:
                raise JouError("--physics", "give either --truth or --physics, not both")
            _outputs(Path(args.out) / "truth.yaml", inputs=[args.physics])  # the simulator writes the parameters there
            physics = read_physical_model(args.physics).params
        outage = None
        if args.imu_outage is not None:
            from .simulate.uncertainty import ImuOutage

            kind, _, at = args.imu_outage.partition(":")
            try:
                at_leg = float(at)
            except ValueError:
                raise JouError("--imu-outage", f"expected KIND:AT_LEG (e.g. failure:2.5), got {args.imu_outage!r}") from None
            try:
                outage = ImuOutage(kind, at_leg)
            except JouError as err:
                raise JouError("--imu-outage", err.what) from None
        res = simulate.simulate_uncertainty(
            args.out, seed=args.seed, truth=args.truth, loops=args.loops, compression=args.compression, progress=None,
            physics=physics, imu_outage=outage, setup=_setup(args),
        )  # fmt: skip
        return f"jou simulate uncertainty: {res.n_legs} legs in {len(res.bags)} bags, {len(res.baglists)} baglists -> {args.out}"
    for flag in ("truth", "loops", "compression", "physics", "imu_outage"):
        if getattr(args, flag) is not None:
            raise JouError(f"--{flag.replace('_', '-')}", f"applies to 'jou simulate uncertainty' only, not to {args.experiment}")
    fn = simulate.simulate_sensors if args.experiment == "sensors" else simulate.simulate_vive_leica
    paths = fn(args.out, seed=args.seed, setup=_setup(args))
    return f"jou simulate {args.experiment}: {len(paths)} files -> {args.out}"


def _cmd_extract(args: argparse.Namespace) -> str:
    from .io.formats import write_legs
    from .pipeline.extract import extract_legs
    from .pipeline.inputs import read_inputs

    if args.jobs is not None and args.jobs < 1:
        raise JouError("--jobs", f"must be >= 1, got {args.jobs}")
    lists = read_inputs(args.baglists)
    setup = _setup(args)
    bags = [e.bag for bl in lists for e in bl.entries]
    ref_files = [setup.reference.file_for(b) for b in bags] if getattr(setup.reference, "file", None) is not None else []
    _outputs(args.out, inputs=[*args.baglists, *bags, *ref_files])  # a TUM reference beside a bag is an input too
    legs = extract_legs(args.baglists, progress=None, salvage=args.salvage, setup=setup, jobs=args.jobs, scheduler=args.scheduler)
    for note in legs.attrs.get("notes", []):
        _note(f"jou extract: {note}")
    write_legs(legs, args.out)
    return f"jou extract: {len(legs)} legs from {len(lists)} baglist(s) or bag(s) -> {args.out}"


def _cmd_stats(args: argparse.Namespace) -> str:
    from .io.formats import write_stats
    from .io.common import atomic_files, atomic_write
    from .pipeline.groups import group_statistics

    _finite("--alpha", args.alpha, low=0.0, high=1.0, high_open=True)
    if args.d0 is not None:
        _finite("--d0", args.d0, low=0.0)

    _outputs(args.out, inputs=args.legs)
    removed = Path(args.out).with_suffix(".removed.csv")  # also written: never an input either
    _outputs(removed, inputs=args.legs)
    if args.d0 is None:  # the legs' own d0; the setup's leg length for a LEGS.csv without one
        d0 = "legs" if args.setup is None else _legs_or_setup_d0(args)
    else:
        d0 = None if args.d0 == 0 else args.d0
    groups, removals = group_statistics(args.legs, outlier_alpha=args.alpha, ddof=args.ddof, d0=d0)
    dups = removals[removals["reason"] == "duplicate leg"]
    if len(dups):
        first = dups.iloc[0]
        _note(f"jou stats: {len(dups)} leg(s) given twice (the same bag, leg and t_start_ns; the first: {first['bag']} "
              f"leg {first['leg']}): counted once, listed in {removed.name}")  # fmt: skip
    for r in removals.itertuples():
        if r.reason == "duplicate leg":
            continue
        if r.reason == "outlier":
            _note(
                f"jou stats: removed outlier {r.bag} leg {r.leg} ({r.trajectory}, vx {r.vx:g}, vtheta {r.vtheta:g}, "
                f"imu_ok {r.imu_ok}): p = {r.p_value:.2g} < {r.threshold:.2g}"
            )
        else:
            _note(f"jou stats: {r.trajectory} (vx {r.vx:g}, vtheta {r.vtheta:g}, imu_ok {r.imu_ok}): {r.reason}")
    out = Path(args.out)
    with atomic_files(out.parent, out.name, args.out) as tmp:  # STATS.csv and its removals: both old or both new
        write_stats(groups, tmp / out.name)
        with atomic_write(tmp / removed.name, "w", newline="", encoding="utf-8") as fh:
            removals.to_csv(fh, index=False, lineterminator="\n")
    n_out = int((removals["reason"] == "outlier").sum())
    return f"jou stats: {len(groups)} groups, {n_out} outliers removed (listed in {removed.name}) -> {args.out}"


def _cmd_vive(args: argparse.Namespace) -> str:
    from .io.common import atomic_write
    from .pipeline.vive import vive_errors

    data = Path(args.data)
    if not data.is_dir():
        what = "no such folder" if not data.exists() else "not a folder"
        raise JouError(args.data, f"{what}: jou vive reads an experiment-2 folder (its bag and reflectors_T.csv, as "
                                  "jou simulate vive-leica writes them)")  # fmt: skip
    out = _outputs(args.out, folder=True)
    table = out / "vive_errors.csv"
    _outputs(table)
    errors = vive_errors(args.data, setup=_setup(args))
    with atomic_write(table, "w", newline="", encoding="utf-8") as fh:
        errors.to_csv(fh, index=False, float_format="%.9g", lineterminator="\n")
    return f"jou vive: {len(errors)} stops, largest centroid error {errors['error'].max() * 1e3:.1f} mm -> {table}"


def _cmd_apply(args: argparse.Namespace) -> str:
    from .pipeline.apply import apply_model

    _outputs(args.out, inputs=[args.model, args.bag])
    df = apply_model(args.model, args.bag, args.out, scaling=args.scaling, update_distance=args.update_distance,
                     setup=_setup(args))  # fmt: skip
    a = df.attrs
    for note in a.get("notes", []):
        _note(f"jou apply: note: {note}")
    state = {True: "initialised", False: "NOT initialised (model not applied)", None: "undecided (model not applied)"}[a["imu_ok"]]
    return (f"jou apply: {len(df)} poses, {a['n_updates']} updates every {args.update_distance:g} m, IMU {state}, "
            f"{a['kind']} model, {a['scaling']} scaling -> {args.out}")  # fmt: skip


def _cmd_rosparam(args: argparse.Namespace) -> str:
    from .io.formats import read_any_model, write_rosparam

    _outputs(args.out, inputs=[args.model])
    node_options = ("ros", "vx", "vtheta", "rate", "node", "topic")
    model = read_any_model(args.model)
    sides = tuple(getattr(model, "sides", ("forward", "backward")))
    one_side = (f"jou rosparam: note: {Path(args.model).name} has the {sides[0]} side only: the parameters do not hold for "
                f"{'backward (vx < 0)' if sides[0] == 'forward' else 'forward (vx >= 0)'} motion") if len(sides) == 1 else None  # fmt: skip
    if args.for_node == "jou":
        for flag in node_options:
            if getattr(args, flag) is not None:
                raise JouError(f"--{flag}", "applies to --for diff_drive_controller or robot_localization, not to jou's own namespace")
        doc = write_rosparam(model, args.out, scaling=args.scaling, update_distance=args.update_distance,
                             setup=_setup(args), source=str(args.model))  # fmt: skip
        ns = next(iter(doc))
        if one_side:  # a robot that never reverses: said once the parameters are written
            _note(one_side)
        return f"jou rosparam: {len(doc[ns])} keys under /{ns} -> {args.out}"
    from .io.formats.rosparam_nodes import node_parameter_file, write_node_params

    if args.for_node == "robot_localization":
        for flag in ("vtheta",):
            if getattr(args, flag) is not None:
                raise JouError(f"--{flag}", "applies to --for diff_drive_controller only")
    elif args.topic is not None:
        raise JouError("--topic", "applies to --for robot_localization only")
    if args.topic is not None and not args.topic.strip():
        raise JouError("--topic", "an empty topic name; give the odometry topic robot_localization subscribes to (e.g. /odom)")
    kw = {k: getattr(args, k) for k in ("vx", "vtheta", "rate") if getattr(args, k) is not None}
    doc, header = node_parameter_file(
        args.for_node, model, ros=args.ros or 1, setup=args.setup, node=args.node,
        distance=args.update_distance, scaling=args.scaling, topic=args.topic, source=str(args.model), **kw,
    )  # fmt: skip
    write_node_params(args.out, doc, header)
    if one_side:
        _note(one_side)
    node = next(iter(doc))
    return f"jou rosparam: {args.for_node} parameters for node {node} (ROS{args.ros or 1}) -> {args.out}"


def _cmd_annotate(args: argparse.Namespace) -> str:
    from .pipeline.annotate import AnnotationOptions, annotate_bag

    _outputs(args.out, inputs=[args.model, args.bag])
    options = AnnotationOptions(scaling=args.scaling, update_distance=args.update_distance, include_mean=args.include_mean)
    res = annotate_bag(args.model, args.bag, args.out, args.setup, options=options)
    for note in res.notes:
        print(f"jou annotate: {note}", file=sys.stderr)
    a = res.annotation
    c = a.counts
    n = sum(c.values())
    kept = ", ".join(f"{c[k]} {k.replace('_', ' ')}" for k in ("imu_not_initialised", "imu_undecided", "missing_side", "outside_range") if c[k])
    reset = "growing from the start" if a.update_distance == float("inf") else f"reset every {a.update_distance:g} m"
    return (f"jou annotate: {res.n_edited} of {n} {res.topic} messages annotated ({reset}, {a.scaling} scaling, "
            f"dt {a.period_s * 1e3:.3g} ms), {n - res.n_edited} kept their covariance{f' ({kept})' if kept else ''}; "
            f"{res.n_messages} messages, {res.storage}, compression {res.compression} -> {args.out}")  # fmt: skip


def _cmd_tum(args: argparse.Namespace) -> str:
    from .pipeline.trajectories import export_tum

    _outputs(args.out, folder=True)
    paths = export_tum(args.bag, args.out, setup=_setup(args))
    return f"jou tum: {', '.join(p.name for p in paths)} -> {args.out}"


def _cmd_export(args: argparse.Namespace) -> str:
    from .io.bags import export_bag

    _outputs(args.out, folder=True)
    topics = args.topics
    if topics is not None and args.setup is not None:  # role names of the setup stand for its topics
        roles = _setup(args).topics.as_dict()
        topics = [roles.get(t, t) for t in topics]
    files = export_bag(args.bag, args.out, topics=topics, fmt=args.format, progress=None)
    return f"jou export: {len(files)} topic file(s) ({args.format}) -> {args.out}"


def _cmd_calibrate(args: argparse.Namespace) -> str:
    from .workflows.calibrate import calibrate

    if args.track_width is not None:
        _finite("--track-width", args.track_width, low=0.0, low_open=True)
    res = calibrate(args.setup_file, args.inputs, args.out, heldout=args.heldout, jobs=args.jobs, track_width=args.track_width,
                    odometry=args.odometry, progress=None, salvage=args.salvage, scheduler=args.scheduler)  # fmt: skip
    for line in res.result.limitations:
        _note(f"jou calibrate: note: {line}")
    return res.summary


def _cmd_inspect(args: argparse.Namespace) -> str:
    from .workflows.inspect import inspect

    res = inspect(args.inputs, write_setup=args.write_setup)
    return res.text()


def _add_setup(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--setup", metavar="SETUP.yaml", help=f"the recording setup (default: data/setups/jackal_thesis.yaml): {what}")


def _cmd_import(args: argparse.Namespace) -> str:
    import numpy as np

    # huge values in a log overflow on the way: computed quietly, refused where the bag's tables are
    # checked (jou_lib.importers._outputs.check_tables): a one-line error, never a raw warning
    with np.errstate(all="ignore"):
        return _import(args)


def _import_reference(args):
    """``jou import ticks|steering``'s ``--reference KIND:FILE`` with its mocap options, or None; the
    mocap options without a reference are refused."""
    from .importers.reference import parse_reference

    mocap = {"object": args.object, "up": args.up, "angles": args.angles, "euler": args.euler, "length_unit": args.length_unit}
    ref = parse_reference(args.reference, **mocap) if args.reference is not None else None
    if ref is None and any(v is not None for k, v in mocap.items() if k != "euler"):
        raise JouError("--object/--up/--angles/--length-unit", "describe the reference: give --reference KIND:FILE")
    return ref


def _import(args: argparse.Namespace) -> str:
    from .importers._outputs import check_import_outputs

    kind = args.source
    setup_out = getattr(args, "setup_out", None)
    if kind == "turtlebot":
        from .importers import turtlebot

        files = turtlebot.find_trial_files(args.input)
        check_import_outputs(args.out, setup_out, [files.kobuki, files.navx, files.mocap])  # before any work
        from .importers.kobuki import KOBUKI, KobukiKinematics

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
        from .importers import plaza

        check_import_outputs(args.out, setup_out, [args.input])
        res = plaza.import_plaza(args.input, args.out, setup_out=setup_out)
        inputs = [args.input]
    elif kind == "ticks":
        from .importers._time import TimeBasis
        from .importers.ticks import WheelEncoders, import_ticks, parse_wrap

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
        from .importers._time import TimeBasis
        from .importers.steering import import_steering
        from .io.setup import load_setup

        ref = _import_reference(args)
        inputs = [args.input] + ([ref.path] if ref is not None else [])
        check_import_outputs(args.out, None, inputs)
        res = import_steering(args.input, args.out, load_setup(args.setup), columns=args.columns,
                              time_basis=TimeBasis.from_options(args.time_unit, args.period, args.rate),
                              steering_unit=args.steering_unit, reference=ref, topic=args.topic, fields=args.fields)  # fmt: skip
    elif kind == "tum":
        from .importers.tum_pair import import_tum

        inputs = [args.input, args.reference_tum]
        check_import_outputs(args.out, setup_out, inputs)
        res = import_tum(
            args.input, args.reference_tum, args.out, setup_out=setup_out, time_unit=args.time_unit or "s",
            body_in_base=args.body_in_base, leg_length_m=args.leg_length,
        )  # fmt: skip
    else:  # motive, vicon
        from .importers.reference import import_mocap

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
    t = k.add_mutually_exclusive_group()
    t.add_argument("--time-unit", choices=("s", "ms", "us", "ns"), help="the time column is a clock in this unit")
    t.add_argument("--period", type=float, metavar="S", help="the time column counts cycles of S seconds")
    t.add_argument("--rate", type=float, metavar="HZ", help="the time column counts cycles at HZ")
    k.add_argument("--reference", metavar="KIND:FILE", help="the reference in the same bag: motive:TAKE.csv, vicon:EXPORT.csv or tum:REF.tum")
    mocap(k, vicon=True, motive=True)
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
    t = k.add_mutually_exclusive_group()
    t.add_argument("--time-unit", choices=("s", "ms", "us", "ns"), help="the time column is a clock in this unit")
    t.add_argument("--period", type=float, metavar="S", help="the time column counts cycles of S seconds")
    t.add_argument("--rate", type=float, metavar="HZ", help="the time column counts cycles at HZ")
    k.add_argument("--reference", metavar="KIND:FILE", help="the reference in the same bag: motive:TAKE.csv, vicon:EXPORT.csv or tum:REF.tum")
    mocap(k, vicon=True, motive=True)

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


#: The signals that end ``jou`` cleanly: temporary files removed, earlier outputs kept, one line.
_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


@contextlib.contextmanager
def _interrupts_raise():
    """SIGINT, SIGTERM and SIGHUP raise :class:`~jou_lib.io.common.Interrupted` while ``jou``
    runs (so every ``finally`` removes its temporary files); a signal the caller ignores (``nohup``)
    stays ignored. The previous handlers come back afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    reset_interrupts()
    old = {}
    for sig in _SIGNALS:
        prev = signal.getsignal(sig)
        if prev is not signal.SIG_IGN:
            old[sig] = prev
            signal.signal(sig, interrupt)
    try:
        yield
    finally:
        for sig, prev in old.items():
            signal.signal(sig, prev if prev is not None else signal.SIG_DFL)
        reset_interrupts()  # a signal this run took stays with this run (the library's next writes are not interrupted)


def _error(where: str, what: str) -> int:
    _note(f"jou: error: {JouError(where, what)}")
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``jou``; returns the exit status (0 ok, 1 user error, 2 usage error, 128 + n after
    signal n: 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP)."""
    args = argparse.Namespace(command=None)
    with _interrupts_raise():
        try:
            args = build_parser().parse_args(argv)  # inside: a Ctrl-C while parsing ends like any other
            if sys.stdout is None or sys.stdout.closed:  # started with stdout closed (>&-)
                raise JouError("stdout", "closed; nothing done (redirect it, e.g. > /dev/null)")
            if getattr(args, "setup", None) is not None:  # every command refuses a broken --setup, used or not
                _setup(args)
            summary = args.func(args)
            if pending_interrupt() is not None:
                raise Interrupted(pending_interrupt())
            if summary:
                try:
                    print(summary)
                    sys.stdout.flush()
                except (OSError, ValueError) as err:  # /dev/full, a closed pipe
                    _stdout_to_devnull()
                    why = os_reason(err) if isinstance(err, OSError) else "closed"
                    return _error("stdout", f"cannot write the summary ({why}); the output itself was written")
        except JouError as err:
            if pending_interrupt() is not None:
                return _interrupted(args, pending_interrupt())
            _note(f"jou: error: {err}")
            return 1
        except Interrupted as sig:
            return _interrupted(args, sig.signum)
        except KeyboardInterrupt:
            return _interrupted(args, signal.SIGINT)
        except OSError as err:  # a last resort: every known case is a JouError naming its file
            return _error(err.filename or f"jou {args.command}", os_reason(err))
    return 0


def _interrupted(args: argparse.Namespace, signum: int) -> int:
    command = f"jou {args.command}" if getattr(args, "command", None) else "jou"
    _error(command, f"interrupted by {signal.Signals(signum).name}; no partial or temporary file left")
    return 128 + int(signum)


def _stdout_to_devnull() -> None:
    """After a failed write to stdout, point it at /dev/null, so that Python's flush at exit does
    not print a second error (the recipe of the Python documentation on SIGPIPE)."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
