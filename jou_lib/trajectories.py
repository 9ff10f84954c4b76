"""A bag's trajectories at its reference measurements — the reference and each odometry — and their
export as TUM files (``jou tum``), so that tools such as evo see exactly the thesis's legs.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from . import robot
from .errors import JouError
from .formats.tum import write_tum
from .geometry import p, pose_from_triplet, yaw_from_quaternion

__all__ = ["leica_trajectories", "export_tum"]


def leica_trajectories(bag: str | os.PathLike) -> dict[str, tuple[NDArray[np.int64], NDArray[np.float64]]]:
    """A bag's trajectories at its Leica messages: ``reference`` (the triplet frame in L, eqs.
    4.47–4.50), ``filtered`` and ``raw`` (each odometry's last message at or before the Leica
    message, the pose-at-a-measurement rule of :mod:`jou_lib.legs`). Values: (stamps_ns, poses (n, 3)),
    stamps the Leica messages' receive times."""
    from .bags import read_topics

    topics = [robot.TOPIC_LEICA, robot.TOPIC_ODOM_FILTERED, robot.TOPIC_ODOM_RAW]
    tabs = read_topics(bag, topics)
    leica = tabs[robot.TOPIC_LEICA]
    t = leica["time_ns"].to_numpy(np.int64)
    tri = np.stack([leica[[f"x{i}", f"y{i}", f"z{i}"]].to_numpy(float) for i in (1, 2, 3)], axis=1)
    out = {"reference": (t, p(pose_from_triplet(tri)))}
    for name, topic in (("filtered", robot.TOPIC_ODOM_FILTERED), ("raw", robot.TOPIC_ODOM_RAW)):
        df = tabs[topic]
        j = np.searchsorted(df["time_ns"].to_numpy(np.int64), t, side="right") - 1
        if np.any(j < 0):
            raise JouError(f"{Path(bag).name}: {topic}", "no odometry message before the first Leica message")
        sel = df.iloc[j]
        yaw = yaw_from_quaternion(*(sel[c].to_numpy(float) for c in ("qx", "qy", "qz", "qw")))
        out[name] = (t, np.column_stack([sel["x"].to_numpy(float), sel["y"].to_numpy(float), yaw]))
    return out


def export_tum(bag: str | os.PathLike, out_dir: str | os.PathLike, poses: pd.DataFrame | None = None) -> list[Path]:
    """Write ``<bag>_reference.tum``, ``<bag>_filtered.tum``, ``<bag>_raw.tum`` (at the Leica
    messages) and, given a POSES table of :func:`jou_lib.apply.apply_model`, ``<bag>_corrected.tum``."""
    from .formats.common import atomic_files, check_output, refuse_inputs

    bag = Path(bag)
    out = check_output(out_dir, folder=True)
    stem = Path(os.path.abspath(bag)).stem  # 'jou tum .' (a ROS2 bag folder): the folder's name
    if not stem:
        raise JouError(str(bag), "the bag has no name to name the TUM files after")
    names = [f"{stem}_{n}.tum" for n in ("reference", "filtered", "raw")] + ([f"{stem}_corrected.tum"] if poses is not None else [])
    refuse_inputs([out / n for n in names], [bag])
    trajectories = leica_trajectories(bag)
    with atomic_files(out, f"{stem}.tum") as tmp:  # the files of one bag: all old or all new
        for name, (t, P) in trajectories.items():
            write_tum(tmp / f"{stem}_{name}.tum", t, P, comment=f"{bag.name}: {name} at the Leica messages (jou tum)")
        if poses is not None:
            write_tum(tmp / f"{stem}_corrected.tum", poses["stamp_ns"], poses[["x", "y", "theta"]].to_numpy(), comment=f"{bag.name}: jou apply")
    paths = [out / n for n in names]
    return paths
