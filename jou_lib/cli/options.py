"""What every command does with its options: the setup of ``--setup``, the leg length of LEGS.csv
files, ``--out`` checked before any work, numbers inside their range, a note on stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from pathlib import Path

from ..errors import JouError


def _setup(args: argparse.Namespace):
    """The setup of ``--setup`` (default: the thesis's Jackal, data/setups/jackal_thesis.yaml)."""
    from ..io.setup import load_setup

    return load_setup(args.setup)


def _legs_or_setup_d0(args: argparse.Namespace) -> float | str:
    """``'legs'`` when every LEGS.csv has a d0 column, else the setup's leg length."""
    from ..io.common import read_text

    for path in args.legs:
        header = next((ln for ln in read_text(path).splitlines() if ln.strip() and not ln.startswith("#")), "")
        if "d0" not in [c.strip() for c in header.split(",")]:
            return _setup(args).d0
    return "legs"


def _outputs(*paths, folder: bool = False, inputs=()) -> Path:
    """Check ``--out`` (and the other files a command writes) before any work: a usable path
    (:func:`~jou_lib.io.common.check_output`) that is none of the inputs. Returns the first."""
    from ..io.common import check_output, refuse_inputs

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
