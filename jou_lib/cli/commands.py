"""The subcommands, one library call each (``jou import`` apart: :mod:`.jou_import`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import JouError
from .options import _finite, _legs_or_setup_d0, _note, _outputs, _setup


def _cmd_fit(args: argparse.Namespace) -> str:
    from ..io.formats import read_stats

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
    from ..io.formats import write_model
    from ..models.quadratic import SIDES, fit_model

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
    from ..io.formats import write_physical_model
    from ..models.physical import fit_physical_model
    from ..models.quadratic import refuse_standstill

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
    from .. import simulate

    _outputs(args.out, folder=True)
    if args.experiment == "uncertainty":
        physics = None
        if args.physics is not None:
            from ..io.formats import read_physical_model

            if args.truth is not None:
                raise JouError("--physics", "give either --truth or --physics, not both")
            _outputs(Path(args.out) / "truth.yaml", inputs=[args.physics])  # the simulator writes the parameters there
            physics = read_physical_model(args.physics).params
        outage = None
        if args.imu_outage is not None:
            from ..simulate.uncertainty import ImuOutage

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
    from ..io.formats import write_legs
    from ..pipeline.extract import extract_legs
    from ..pipeline.inputs import read_inputs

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
    from ..io.formats import write_stats
    from ..io.common import atomic_files, atomic_write
    from ..pipeline.groups import group_statistics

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
    from ..io.common import atomic_write
    from ..pipeline.vive import vive_errors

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
    from ..pipeline.apply import apply_model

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
    from ..io.formats import read_any_model, write_rosparam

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
    from ..io.formats.rosparam_nodes import node_parameter_file, write_node_params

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
    from ..pipeline.annotate import AnnotationOptions, annotate_bag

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
    from ..pipeline.trajectories import export_tum

    _outputs(args.out, folder=True)
    paths = export_tum(args.bag, args.out, setup=_setup(args))
    return f"jou tum: {', '.join(p.name for p in paths)} -> {args.out}"


def _cmd_export(args: argparse.Namespace) -> str:
    from ..io.bags import export_bag

    _outputs(args.out, folder=True)
    topics = args.topics
    if topics is not None and args.setup is not None:  # role names of the setup stand for its topics
        roles = _setup(args).topics.as_dict()
        topics = [roles.get(t, t) for t in topics]
    files = export_bag(args.bag, args.out, topics=topics, fmt=args.format, progress=None)
    return f"jou export: {len(files)} topic file(s) ({args.format}) -> {args.out}"


def _cmd_calibrate(args: argparse.Namespace) -> str:
    from ..workflows.calibrate import calibrate

    if args.track_width is not None:
        _finite("--track-width", args.track_width, low=0.0, low_open=True)
    res = calibrate(args.setup_file, args.inputs, args.out, heldout=args.heldout, jobs=args.jobs, track_width=args.track_width,
                    odometry=args.odometry, progress=None, salvage=args.salvage, scheduler=args.scheduler)  # fmt: skip
    for line in res.result.limitations:
        _note(f"jou calibrate: note: {line}")
    return res.summary


def _cmd_inspect(args: argparse.Namespace) -> str:
    from ..workflows.inspect import inspect

    res = inspect(args.inputs, write_setup=args.write_setup)
    return res.text()
