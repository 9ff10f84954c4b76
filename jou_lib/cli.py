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
from .formats.common import Interrupted, interrupt, os_reason, pending_interrupt, reset_interrupts

__all__ = ["main", "build_parser"]


def _outputs(*paths, folder: bool = False, inputs=()) -> Path:
    """Check ``--out`` (and the other files a command writes) before any work: a usable path
    (:func:`~jou_lib.formats.common.check_output`) that is none of the inputs. Returns the first."""
    from .formats.common import check_output, refuse_inputs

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
    from .formats import read_stats, write_model
    from .model import fit_model

    _outputs(args.out, inputs=[args.stats])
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

    _outputs(args.out, folder=True)
    if args.experiment == "uncertainty":
        physics = None
        if args.physics is not None:
            from .formats import read_physical_model

            if args.truth is not None:
                raise JouError("--physics", "give either --truth or --physics, not both")
            _outputs(Path(args.out) / "truth.yaml", inputs=[args.physics])  # the simulator writes the parameters there
            physics = read_physical_model(args.physics).params
        res = simulate.simulate_uncertainty(
            args.out, seed=args.seed, truth=args.truth, loops=args.loops, compression=args.compression, progress=None,
            physics=physics,
        )  # fmt: skip
        return f"jou simulate uncertainty: {res.n_legs} legs in {len(res.bags)} bags, {len(res.baglists)} baglists -> {args.out}"
    for flag in ("truth", "loops", "compression", "physics"):
        if getattr(args, flag) is not None:
            raise JouError(f"--{flag}", f"applies to 'jou simulate uncertainty' only, not to {args.experiment}")
    fn = simulate.simulate_sensors if args.experiment == "sensors" else simulate.simulate_vive_leica
    paths = fn(args.out, seed=args.seed)
    return f"jou simulate {args.experiment}: {len(paths)} files -> {args.out}"


def _cmd_extract(args: argparse.Namespace) -> str:
    from .baglist import parse_baglist
    from .formats import write_legs
    from .legs import extract_legs

    lists = [parse_baglist(b) for b in args.baglists]
    _outputs(args.out, inputs=[*args.baglists, *(e.bag for bl in lists for e in bl.entries)])
    legs = extract_legs(lists, progress=None, salvage=args.salvage)
    for note in legs.attrs.get("notes", []):
        _note(f"jou extract: {note}")
    write_legs(legs, args.out)
    return f"jou extract: {len(legs)} legs from {len(args.baglists)} baglist(s) -> {args.out}"


def _cmd_stats(args: argparse.Namespace) -> str:
    from .formats import write_stats
    from .formats.common import atomic_files, atomic_write
    from .groups import group_statistics

    _finite("--alpha", args.alpha, low=0.0, high=1.0, high_open=True)
    _finite("--d0", args.d0, low=0.0)

    _outputs(args.out, inputs=args.legs)
    removed = Path(args.out).with_suffix(".removed.csv")  # also written: never an input either
    _outputs(removed, inputs=args.legs)
    groups, removals = group_statistics(
        args.legs, outlier_alpha=args.alpha, ddof=args.ddof, d0=None if args.d0 == 0 else args.d0
    )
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
    from .formats.common import atomic_write
    from .vive import vive_errors

    out = _outputs(args.out, folder=True)
    table = out / "vive_errors.csv"
    _outputs(table)
    errors = vive_errors(args.data)
    with atomic_write(table, "w", newline="", encoding="utf-8") as fh:
        errors.to_csv(fh, index=False, float_format="%.9g", lineterminator="\n")
    return f"jou vive: {len(errors)} stops, largest centroid error {errors['error'].max() * 1e3:.1f} mm -> {table}"


def _cmd_apply(args: argparse.Namespace) -> str:
    from .apply import apply_model

    _outputs(args.out, inputs=[args.model, args.bag])
    df = apply_model(args.model, args.bag, args.out, scaling=args.scaling, update_distance=args.update_distance)
    a = df.attrs
    for note in a.get("notes", []):
        _note(f"jou apply: note: {note}")
    state = {True: "initialised", False: "NOT initialised (model not applied)", None: "undecided (model not applied)"}[a["imu_ok"]]
    return (f"jou apply: {len(df)} poses, {a['n_updates']} updates every {args.update_distance:g} m, IMU {state}, "
            f"{a['kind']} model, {a['scaling']} scaling -> {args.out}")  # fmt: skip


def _cmd_rosparam(args: argparse.Namespace) -> str:
    from .formats import read_any_model, write_rosparam

    _outputs(args.out, inputs=[args.model])
    doc = write_rosparam(read_any_model(args.model), args.out, scaling=args.scaling, update_distance=args.update_distance)
    ns = next(iter(doc))
    return f"jou rosparam: {len(doc[ns])} keys under /{ns} -> {args.out}"


def _cmd_tum(args: argparse.Namespace) -> str:
    from .trajectories import export_tum

    _outputs(args.out, folder=True)
    paths = export_tum(args.bag, args.out)
    return f"jou tum: {', '.join(p.name for p in paths)} -> {args.out}"


def _cmd_export(args: argparse.Namespace) -> str:
    from .bags import export_bag

    _outputs(args.out, folder=True)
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


#: The signals that end ``jou`` cleanly: temporary files removed, earlier outputs kept, one line.
_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


@contextlib.contextmanager
def _interrupts_raise():
    """SIGINT, SIGTERM and SIGHUP raise :class:`~jou_lib.formats.common.Interrupted` while ``jou``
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


def _error(where: str, what: str) -> int:
    _note(f"jou: error: {JouError(where, what)}")
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``jou``; returns the exit status (0 ok, 1 user error, 2 usage error, 128 + n after
    signal n: 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    with _interrupts_raise():
        try:
            if sys.stdout is None or sys.stdout.closed:  # started with stdout closed (>&-)
                raise JouError("stdout", "closed; nothing done (redirect it, e.g. > /dev/null)")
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
    _error(f"jou {args.command}", f"interrupted by {signal.Signals(signum).name}; no partial or temporary file left")
    return 128 + int(signum)


def _stdout_to_devnull() -> None:
    """After a failed write to stdout, point it at /dev/null, so that Python's flush at exit does
    not print a second error (the recipe of the Python documentation on SIGPIPE)."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
