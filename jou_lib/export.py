"""Interoperability: the model as ROS parameters a node can load, and trajectories in TUM format.

**ROS parameters** (:func:`write_rosparam`, ``rosparam load PARAMS.yaml``): one namespace,
default ``jou_odometry_uncertainty``, with only scalars, strings, lists of doubles and nested
mappings (XmlRpc types), keys:

===========================  ================================================================
``model``                    ``quadratic`` or ``physical``
``scaling``                  ``linear`` (7.3) or ``compounded`` (SE(2), :mod:`jou_lib.accumulator`)
``d0``                       m, the leg length the per-d0 numbers refer to
``reference_speed``          m/s, the speed the model was calibrated at (commands are mapped to it)
``update_distance``          m driven between SLAM updates (Σ := 0)
``imu_min_distance``         m, §7 IMU rule: decide after this distance …
``imu_min_difference``       m, … raw and filtered differ by at least this when the IMU works
``topics/odom_filtered``     ``/odometry/filtered``; also ``topics/odom_raw``, ``topics/cmd_vel``
``components``               ``[e_x, e_y, e_theta, c_xx, c_xy, c_xtheta, c_yy, c_ytheta, c_thetatheta]``
``forward/<component>``      quadratic: ``[a, b, c]`` of ``Y = a vθ² + b vθ + c`` per d0, vx ≥ 0
``backward/<component>``     the same for vx < 0
``per_metre_noise/vtheta``   quadratic + compounded: the vθ grid (rad/s) of …
``per_metre_noise/forward``  … the per-metre noise Q(vθ) as ``[q11, q12, q13, q22, q23, q33]`` per
                             grid point, flattened row after row (``backward`` likewise)
``lever_left``, ``lever_right``  physical: ``[x, y]`` (m) of the reference frame in the robot frame
``scale``, ``drift``, ``turn_bias``  physical: fraction, rad/m, rad/m
``q_per_metre``              physical: ``[q_long, q_lat, q_theta]`` (m²/m, m²/m, rad²/m)
===========================  ================================================================

**TUM** (``timestamp tx ty tz qx qy qz qw``, one pose a line, timestamps in s; the planar poses
with z = 0 and a yaw quaternion): :func:`write_tum`, :func:`read_tum`; :func:`leica_trajectories`
gives a bag's reference (the triplet frame of (4.47)–(4.50) in L at each Leica message) and its
odometries at the same instants, so that any relative-pose-error tool (evo's RPE with a delta of
one pose) sees exactly the thesis's legs.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
import yaml
from numpy.typing import ArrayLike, NDArray

from . import robot
from ._io import atomic_write
from .accumulator import IMU_MIN_DIFFERENCE_M, IMU_MIN_DISTANCE_M, SCALINGS, per_metre_noise
from .errors import JouError
from .geometry import p, pose_from_triplet, quaternion_from_yaw, yaw_from_quaternion
from .model import COMPONENTS, SIDES, QuadraticModel
from .physics import PhysicalModel
from .statistics import cov_to_vec

__all__ = [
    "ROSPARAM_NAMESPACE",
    "rosparam_dict",
    "write_rosparam",
    "write_tum",
    "read_tum",
    "leica_trajectories",
    "export_tum",
]

ROSPARAM_NAMESPACE = "jou_odometry_uncertainty"
_GRID = tuple(round(v, 3) for v in np.arange(-0.3, 0.3001, 0.05))


def rosparam_dict(
    model: QuadraticModel | PhysicalModel,
    scaling: str = "linear",
    update_distance: float = 0.15,
    reference_speed: float = 0.5,
    namespace: str = ROSPARAM_NAMESPACE,
) -> dict:
    """The model as a ROS-parameter mapping ``{namespace: {...}}`` (keys in the module docstring)."""
    if scaling not in SCALINGS:
        raise JouError("scaling", f"must be one of {', '.join(SCALINGS)}, got {scaling!r}")
    physical = isinstance(model, PhysicalModel) or hasattr(model, "params")
    doc: dict = {
        "model": "physical" if physical else "quadratic",
        "scaling": scaling,
        "d0": float(model.d0),
        "reference_speed": float(reference_speed),
        "update_distance": float(update_distance),
        "imu_min_distance": IMU_MIN_DISTANCE_M,
        "imu_min_difference": IMU_MIN_DIFFERENCE_M,
        "topics": {"odom_filtered": robot.TOPIC_ODOM_FILTERED, "odom_raw": robot.TOPIC_ODOM_RAW,
                   "cmd_vel": robot.TOPIC_CMD_VEL},  # fmt: skip
    }
    if physical:
        pm = model.params
        doc.update(
            lever_left=[float(v) for v in pm.lever_left], lever_right=[float(v) for v in pm.lever_right],
            scale=float(pm.scale), drift=float(pm.drift), turn_bias=float(pm.turn_bias),
            q_per_metre=[float(pm.q_long), float(pm.q_lat), float(pm.q_theta)],
        )  # fmt: skip
    else:
        doc["components"] = list(COMPONENTS)
        for side in SIDES:
            X = getattr(model, side).coefficients
            doc[side] = {c: [float(v) for v in X[:, i]] for i, c in enumerate(COMPONENTS)}
        if scaling == "compounded":
            noise = {"vtheta": [float(v) for v in _GRID]}
            for side, vx in (("forward", reference_speed), ("backward", -reference_speed)):
                noise[side] = [float(q) for v in _GRID for q in cov_to_vec(per_metre_noise(model, vx, v))]
            doc["per_metre_noise"] = noise
    return {namespace: doc}


def write_rosparam(model, path: str | os.PathLike, **kwargs) -> dict:
    """Write :func:`rosparam_dict` as YAML (``rosparam load``-able), atomically; returns the mapping."""
    doc = rosparam_dict(model, **kwargs)
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write("# jou model as ROS parameters (jou_lib.export): SI units; load with `rosparam load`\n" + text)
    return doc


def write_tum(path: str | os.PathLike, stamps_ns: ArrayLike, poses: ArrayLike, comment: str = "") -> None:
    """Write planar poses (n, 3) [x, y, θ] (or SE(2) matrices (n, 3, 3)) at int-ns stamps as TUM."""
    poses = np.asarray(poses, dtype=float)
    if poses.ndim == 3:
        poses = p(poses)
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    if poses.ndim != 2 or poses.shape[1] != 3 or len(stamps) != len(poses):
        raise ValueError(f"expected stamps (n,) and poses (n, 3), got {stamps.shape} and {poses.shape}")
    q = quaternion_from_yaw(poses[:, 2])
    lines = [f"# {ln}" for ln in comment.splitlines()] + ["# timestamp tx ty tz qx qy qz qw"]
    for t, (x, y, _), qq in zip(stamps.tolist(), poses, q):
        sec, ns = divmod(int(t), 1_000_000_000)
        vals = " ".join(repr(float(v)) for v in (x, y, 0.0, *qq))
        lines.append(f"{sec}.{ns:09d} {vals}")
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")


def read_tum(path: str | os.PathLike) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Read a TUM file: int-ns stamps (n,) and planar poses (n, 3) (yaw of the quaternion)."""
    path = Path(path)
    stamps, rows = [], []
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise JouError(str(path), "no such file") from None
    for k, ln in enumerate(text.splitlines(), start=1):
        if not ln.strip() or ln.lstrip().startswith("#"):
            continue
        f = ln.split()
        if len(f) != 8:
            raise JouError(f"{path}:{k}", f"expected 8 fields (timestamp tx ty tz qx qy qz qw), got {len(f)}")
        sec, _, frac = f[0].partition(".")
        try:
            stamps.append(int(sec) * 1_000_000_000 + int((frac + "000000000")[:9]))
            v = [float(x) for x in f[1:]]
        except ValueError as err:
            raise JouError(f"{path}:{k}", str(err)) from None
        rows.append([v[0], v[1], float(yaw_from_quaternion(v[3], v[4], v[5], v[6]))])
    return np.array(stamps, dtype=np.int64), np.array(rows, dtype=float).reshape(-1, 3)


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
    bag = Path(bag)
    out = Path(out_dir)
    paths = []
    for name, (t, P) in leica_trajectories(bag).items():
        path = out / f"{bag.stem}_{name}.tum"
        write_tum(path, t, P, comment=f"{bag.name}: {name} at the Leica messages (jou_lib.export)")
        paths.append(path)
    if poses is not None:
        path = out / f"{bag.stem}_corrected.tum"
        write_tum(path, poses["stamp_ns"], poses[["x", "y", "theta"]].to_numpy(), comment=f"{bag.name}: jou apply")
        paths.append(path)
    return paths
