"""A bag's trajectories at its reference measurements — the reference and each odometry — and their
export as TUM files (``jou tum``), so that tools such as evo see exactly the thesis's legs.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..errors import JouError
from ..io.formats.tum import write_tum
from ..core.geometry import p, pose_from_triplet, yaw_from_quaternion
from ..io.setup import Setup, TripletReference, as_setup

__all__ = ["reference_trajectories", "export_tum"]


def reference_trajectories(
    bag: str | os.PathLike, setup: Setup | str | os.PathLike | None = None
) -> dict[str, tuple[NDArray[np.int64], NDArray[np.float64]]]:
    """A bag's trajectories at its reference samples: ``reference``, ``filtered`` and ``raw`` (when
    the setup has a raw odometry). Values: (stamps_ns, poses (n, 3) [x, y, θ]).

    Triplets: the reference is the triplet frame in L (eqs. 4.47–4.50) at each Leica message, the
    odometries their last message at or before it (the pose-at-a-measurement rule of
    :mod:`jou_lib.pipeline.legs`), stamps the Leica messages' receive times. A pose reference: base_link in
    the reference's frame (``body_in_base`` applied) at each sample, stamps on the odometry's clock
    (``clock_offset`` applied), the odometries interpolated there by header stamp; samples the
    odometries do not cover are left out.
    """
    from .recording import Track, read_tables
    from .track import reference_track

    setup = as_setup(setup)
    bag = Path(bag)
    t = setup.topics
    odometries = [("filtered", t.odom_filtered)] + ([("raw", t.odom_raw)] if t.odom_raw else [])
    if isinstance(setup.reference, TripletReference):
        from ..io.bags import read_topics

        topics = [setup.reference.topic, t.odom_filtered] + ([t.odom_raw] if t.odom_raw else [])
        tabs = read_topics(bag, topics)
        leica = tabs[setup.reference.topic]
        if leica.empty:
            raise JouError(f"{bag.name}: {setup.reference.topic}", "no messages: the reference measured nothing to export")
        stamps = leica["time_ns"].to_numpy(np.int64)
        tri = np.stack([leica[[f"x{i}", f"y{i}", f"z{i}"]].to_numpy(float) for i in (1, 2, 3)], axis=1)
        out = {"reference": (stamps, p(pose_from_triplet(tri)))}
        for name, topic in odometries:
            df = tabs[topic]
            j = np.searchsorted(df["time_ns"].to_numpy(np.int64), stamps, side="right") - 1
            if np.any(j < 0):
                raise JouError(f"{bag.name}: {topic}", "no odometry message before the first Leica message")
            sel = df.iloc[j]
            yaw = yaw_from_quaternion(*(sel[c].to_numpy(float) for c in ("qx", "qy", "qz", "qw")))
            out[name] = (stamps, np.column_stack([sel["x"].to_numpy(float), sel["y"].to_numpy(float), yaw]))
        return out
    tables = read_tables(bag, setup=setup)
    ref = reference_track(bag, setup, tables=tables)
    poses = {name: p(Track(tables[topic]).interp(ref.t_ns)) for name, topic in odometries}
    ok = np.array([pr is None for pr in ref.problems]) & np.all([np.isfinite(v).all(axis=1) for v in poses.values()], axis=0)
    if not ok.any():
        raise JouError(f"{bag.name}: {t.odom_filtered}", "the odometry covers none of the reference samples")
    out = {"reference": (ref.t_ns[ok], p(ref.T[ok]))}
    out.update({name: (ref.t_ns[ok], v[ok]) for name, v in poses.items()})
    return out


def export_tum(
    bag: str | os.PathLike,
    out_dir: str | os.PathLike,
    poses: pd.DataFrame | None = None,
    setup: Setup | str | os.PathLike | None = None,
) -> list[Path]:
    """Write ``<bag>_reference.tum``, ``<bag>_filtered.tum``, ``<bag>_raw.tum`` (at the reference
    samples, :func:`reference_trajectories`) and, given a POSES table of
    :func:`jou_lib.pipeline.apply.apply_model`, ``<bag>_corrected.tum``."""
    from ..io.common import atomic_files, check_output, refuse_inputs

    bag = Path(bag)
    out = check_output(out_dir, folder=True)
    setup = as_setup(setup)
    stem = Path(os.path.abspath(bag)).stem  # 'jou tum .' (a ROS2 bag folder): the folder's name
    if not stem:
        raise JouError(str(bag), "the bag has no name to name the TUM files after")
    at = "the Leica messages" if isinstance(setup.reference, TripletReference) else "the reference samples"
    trajectories = reference_trajectories(bag, setup)
    names = [f"{stem}_{n}.tum" for n in trajectories] + ([f"{stem}_corrected.tum"] if poses is not None else [])
    ref = setup.reference
    reference_file = ref.file_for(bag) if getattr(ref, "file", None) is not None else None  # a TUM reference is an input too
    refuse_inputs([out / n for n in names], [bag, reference_file])
    with atomic_files(out, f"{stem}.tum") as tmp:  # the files of one bag: all old or all new
        for name, (t, P) in trajectories.items():
            write_tum(tmp / f"{stem}_{name}.tum", t, P, comment=f"{bag.name}: {name} at {at} (jou tum)")
        if poses is not None:
            write_tum(tmp / f"{stem}_corrected.tum", poses["stamp_ns"], poses[["x", "y", "theta"]].to_numpy(), comment=f"{bag.name}: jou apply")
    paths = [out / n for n in names]
    return paths
