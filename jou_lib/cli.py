"""The ``jou`` command line: a thin layer over the library (SPEC §4).

Every subcommand calls one library function. User errors (:class:`jou_lib.errors.JouError`)
end with exit status 1 and one line ``jou: error: <where>: <what>``; usage errors exit 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from . import __version__
from .errors import JouError

__all__ = ["main", "build_parser"]


def _cmd_fit(args: argparse.Namespace) -> str:
    from .model import fit_model, write_model
    from .statistics import read_stats

    groups = read_stats(args.stats)
    model = fit_model(groups, source=str(args.stats))
    n_used = sum(g.imu_ok for g in groups)
    write_model(
        model,
        args.out,
        comment=f"jou fit {Path(args.stats).name}: {n_used} of {len(groups)} groups (those with imu_ok = true)",
    )
    return f"jou fit: {n_used} IMU-initialised groups of {len(groups)} -> {args.out}"


def _cmd_simulate(args: argparse.Namespace) -> str:
    from . import simulate

    if args.experiment == "uncertainty":
        physics = None
        if args.physics is not None:
            from .physics import read_physical_model

            if args.truth is not None:
                raise JouError("--physics", "give either --truth or --physics, not both")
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
            physics=physics, imu_outage=outage,
        )  # fmt: skip
        return f"jou simulate uncertainty: {res.n_legs} legs in {len(res.bags)} bags, {len(res.baglists)} baglists -> {args.out}"
    for flag in ("truth", "loops", "compression", "physics", "imu_outage"):
        if getattr(args, flag) is not None:
            raise JouError(f"--{flag.replace('_', '-')}", f"applies to 'jou simulate uncertainty' only, not to {args.experiment}")
    fn = simulate.simulate_sensors if args.experiment == "sensors" else simulate.simulate_vive_leica
    paths = fn(args.out, seed=args.seed)
    return f"jou simulate {args.experiment}: {len(paths)} files -> {args.out}"


def _cmd_extract(args: argparse.Namespace) -> str:
    from .legs import extract_legs, write_legs

    legs = extract_legs(args.baglists, progress=None, salvage=args.salvage)
    for note in legs.attrs.get("notes", []):
        print(f"jou extract: {note}", file=sys.stderr)
    write_legs(legs, args.out)
    return f"jou extract: {len(legs)} legs from {len(args.baglists)} baglist(s) -> {args.out}"


def _cmd_stats(args: argparse.Namespace) -> str:
    from ._io import atomic_write
    from .legs import group_statistics
    from .statistics import write_stats

    groups, removals = group_statistics(
        args.legs, outlier_alpha=args.alpha, ddof=args.ddof, d0=None if args.d0 == 0 else args.d0
    )
    for r in removals.itertuples():
        if r.reason == "outlier":
            print(
                f"jou stats: removed outlier {r.bag} leg {r.leg} ({r.trajectory}, vx {r.vx:g}, vtheta {r.vtheta:g}, "
                f"imu_ok {r.imu_ok}): p = {r.p_value:.2g} < {r.threshold:.2g}",
                file=sys.stderr,
            )
        else:
            print(f"jou stats: {r.trajectory} (vx {r.vx:g}, vtheta {r.vtheta:g}, imu_ok {r.imu_ok}): {r.reason}", file=sys.stderr)
    write_stats(groups, args.out)
    removed = Path(args.out).with_suffix(".removed.csv")
    with atomic_write(removed, "w", newline="", encoding="utf-8") as fh:
        removals.to_csv(fh, index=False, lineterminator="\n")
    n_out = int((removals["reason"] == "outlier").sum())
    return f"jou stats: {len(groups)} groups, {n_out} outliers removed (listed in {removed.name}) -> {args.out}"


def _cmd_vive(args: argparse.Namespace) -> str:
    from ._io import atomic_write
    from .vive import vive_errors

    errors = vive_errors(args.data)
    out = Path(args.out)
    table = out / "vive_errors.csv"
    with atomic_write(table, "w", newline="", encoding="utf-8") as fh:
        errors.to_csv(fh, index=False, float_format="%.9g", lineterminator="\n")
    return f"jou vive: {len(errors)} stops, largest centroid error {errors['error'].max() * 1e3:.1f} mm -> {table}"


def _cmd_apply(args: argparse.Namespace) -> str:
    from .apply import apply_model

    df = apply_model(args.model, args.bag, args.out, scaling=args.scaling, update_distance=args.update_distance)
    a = df.attrs
    state = {True: "initialised", False: "NOT initialised (model not applied)", None: "undecided (model not applied)"}[a["imu_ok"]]
    return (f"jou apply: {len(df)} poses, {a['n_updates']} updates every {args.update_distance:g} m, IMU {state}, "
            f"{a['kind']} model, {a['scaling']} scaling -> {args.out}")  # fmt: skip


def _cmd_rosparam(args: argparse.Namespace) -> str:
    from .apply import read_any_model
    from .export import write_rosparam

    doc = write_rosparam(read_any_model(args.model), args.out, scaling=args.scaling, update_distance=args.update_distance)
    ns = next(iter(doc))
    return f"jou rosparam: {len(doc[ns])} keys under /{ns} -> {args.out}"


def _cmd_tum(args: argparse.Namespace) -> str:
    from .export import export_tum

    paths = export_tum(args.bag, args.out)
    return f"jou tum: {', '.join(p.name for p in paths)} -> {args.out}"


def _cmd_export(args: argparse.Namespace) -> str:
    from .bags import export_bag

    files = export_bag(args.bag, args.out, topics=args.topics, fmt=args.format, progress=None)
    return f"jou export: {len(files)} topic file(s) ({args.format}) -> {args.out}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jou", description="Odometry uncertainty from ROS bags and a reference tracker (see README)."
    )
    parser.add_argument("--version", action="version", version=f"jou {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("fit", help="fit the quadratic velocity model to group statistics (eqs. 4.57-4.67)")
    p.add_argument("stats", metavar="STATS.csv", help="group statistics (SPEC §4 schema)")
    p.add_argument("--out", required=True, metavar="MODEL.yaml", help="where to write the model")
    p.set_defaults(func=_cmd_fit)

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

    p = sub.add_parser("extract", help="one row per leg from baglists and their bags (thesis §5.4.3)")
    p.add_argument("baglists", nargs="+", metavar="BAGLIST")
    p.add_argument("--out", required=True, metavar="LEGS.csv")
    p.add_argument("--salvage", action="store_true", help="read a bag cut short up to its last complete chunk, listing what was lost")
    p.set_defaults(func=_cmd_extract)

    p = sub.add_parser("stats", help="mean error and covariance per group (eqs. 4.55-4.56), outliers removed")
    p.add_argument("legs", nargs="+", metavar="LEGS.csv")
    p.add_argument("--out", required=True, metavar="STATS.csv")
    p.add_argument("--alpha", type=float, default=0.01, help="outlier test level per group (0: keep every leg)")
    p.add_argument("--ddof", type=int, choices=(0, 1), default=1, help="covariance normalisation n - ddof")
    p.add_argument("--d0", type=float, default=3.0, help="leg length in m the statistics refer to (0: median distance)")
    p.set_defaults(func=_cmd_stats)

    p = sub.add_parser("vive", help="Vive tracker errors against the Leica (experiment 2, eqs. 4.42, 6.2)")
    p.add_argument("data", metavar="DATA", help="experiment-2 folder (a bag and reflectors_T.csv)")
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=_cmd_vive)

    p = sub.add_parser("export", help="every supported topic of a bag to one columnar file per topic")
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics (default: every supported one)")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("apply", help="corrected poses and covariances between SLAM-like updates (thesis §7)")
    p.add_argument("model", metavar="MODEL.yaml", help="a quadratic MODEL.yaml or a physical model (kind: physical)")
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--out", required=True, metavar="POSES.csv")
    p.add_argument("--scaling", choices=("linear", "compounded"), default="linear", help="covariance growth with distance")
    p.add_argument("--update-distance", type=float, default=0.15, help="m driven between SLAM updates (default 0.15)")
    p.set_defaults(func=_cmd_apply)

    p = sub.add_parser("rosparam", help="export a model as a ROS-parameter YAML (rosparam load)")
    p.add_argument("model", metavar="MODEL.yaml")
    p.add_argument("--out", required=True, metavar="PARAMS.yaml")
    p.add_argument("--scaling", choices=("linear", "compounded"), default="linear")
    p.add_argument("--update-distance", type=float, default=0.15)
    p.set_defaults(func=_cmd_rosparam)

    p = sub.add_parser("tum", help="a bag's Leica reference and odometries at the Leica messages, in TUM format")
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=_cmd_tum)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``jou``; returns the exit status (0 ok, 1 user error, 2 usage error)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        summary = args.func(args)
    except JouError as err:
        print(f"jou: error: {err}", file=sys.stderr)
        return 1
    if summary:
        print(summary)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
