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
