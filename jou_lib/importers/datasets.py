"""The project's imported real datasets (``make data``): the PHIL TurtleBot trials and the Plaza files as bags.

The sources are committed under ``data/real/`` (with their provenance READMEs); the bags are made
from them by :func:`import_datasets` into a git-ignored folder (``data/imported/``). Use them with
the committed setups ``data/setups/turtlebot2_vicon.yaml`` and ``data/setups/plaza_mower.yaml``.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..io.common import atomic_write
from . import plaza
from . import turtlebot

__all__ = ["PHIL_TRIALS", "PLAZA_FILES", "import_datasets"]

#: The PHIL trials that have a mocap export (the others have no ground truth).
PHIL_TRIALS = (0, 1, 2, 3, 6, 8)
PLAZA_FILES = ("Plaza1", "Plaza2")


def import_datasets(out_dir: str | os.PathLike, source: str | os.PathLike) -> list[Path]:
    """Import every PHIL trial with a ground truth and both Plaza files.

    Parameters
    ----------
    out_dir : path
        Receives ``turtlebot2_vicon/trial_N.bag``, ``plaza_mower/PlazaN.bag`` and
        ``IMPORT_REPORT.txt`` (every importer note, one per line).
    source : path
        The folder holding ``phil_turtlebot2_vicon/`` and ``plaza_lawnmower_rtk/`` (``data/real``).

    Returns
    -------
    list of Path
        The files written.
    """
    out, src = Path(out_dir), Path(source)
    written: list[Path] = []
    lines: list[str] = []
    for k in PHIL_TRIALS:
        bag = out / "turtlebot2_vicon" / f"trial_{k}.bag"
        res = turtlebot.import_turtlebot(src / "phil_turtlebot2_vicon" / f"trial_{k}", bag)
        lines += [f"trial_{k}: {n}" for n in res.notes]
        written.append(bag)
    for name in PLAZA_FILES:
        bag = out / "plaza_mower" / f"{name}.bag"
        res = plaza.import_plaza(src / "plaza_lawnmower_rtk" / f"{name}.mat", bag)
        lines += [f"{name}: {n}" for n in res.notes]
        written.append(bag)
    report = out / "IMPORT_REPORT.txt"
    with atomic_write(report, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("\n".join(lines) + "\n")
    written.append(report)
    return written
