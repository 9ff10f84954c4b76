"""The model as ROS parameters a node can load (``jou rosparam``).

**ROS parameters** (:func:`write_rosparam`, ``rosparam load PARAMS.yaml``): one namespace,
default ``jou_odometry_uncertainty``, with only scalars, strings, lists of doubles and nested
mappings (XmlRpc types), keys:

===========================  ================================================================
``model``                    ``quadratic`` or ``physical``
``variable``                 quadratic in curvature only: ``curvature`` (κ = vθ/vx, 1/m; absent: vθ)
``sides``                    a model with one side only: ``[forward]`` or ``[backward]`` (absent: both)
``scaling``                  ``linear`` (7.3) or ``compounded`` (SE(2), :mod:`jou_lib.models.accumulator`)
``d0``                       m, the leg length the per-d0 numbers refer to
``reference_speed``          m/s, the speed the model was calibrated at (commands are mapped to it);
                             ``[forward, backward]`` when the sides' speeds differ; 0.5 for a
                             curvature or physical model, which depend on the curvature only
``update_distance``          m driven between SLAM updates (Σ := 0)
``imu_min_distance``         m, §7 IMU rule: decide after this distance …
``imu_min_difference``       m, … raw and filtered differ by at least this when the IMU works
``topics/odom_filtered``     the setup's topics: ``odom_filtered``, ``odom_raw``, ``cmd_vel``
``components``               ``[e_x, e_y, e_theta, c_xx, c_xy, c_xtheta, c_yy, c_ytheta, c_thetatheta]``
``forward/<component>``      quadratic: ``[a, b, c]`` of ``Y = a vθ² + b vθ + c`` per d0, vx ≥ 0 (in κ for
                             a curvature model)
``backward/<component>``     the same for vx < 0 (each side only if the model has it)
``per_metre_noise/vtheta``   quadratic + compounded: the vθ grid (rad/s; ``curvature``, 1/m, for a
                             curvature model) of …
``per_metre_noise/forward``  … the per-metre noise Q(vθ) as ``[q11, q12, q13, q22, q23, q33]`` per
                             grid point, flattened row after row (``backward`` likewise)
``lever_left``, ``lever_right``  physical: ``[x, y]`` (m) of the reference frame in the robot frame
``scale``, ``drift``, ``turn_bias``  physical: fraction, rad/m, rad/m
``q_per_metre``              physical: ``[q_long, q_lat, q_theta]`` (m²/m, m²/m, rad²/m)
===========================  ================================================================
"""

from __future__ import annotations

import math
import os

import numpy as np
import yaml

from ...models.accumulator import IMU_MIN_DIFFERENCE_M, IMU_MIN_DISTANCE_M, SCALINGS, per_metre_noise
from ...errors import JouError
from ...models.quadratic import COMPONENTS, SIDES, THESIS_SPEED_M_S, QuadraticModel
from ...models.physical import PhysicalModel
from ...models.ros_covariance import model_sides, model_variable, reference_speeds
from ..setup import Setup, as_setup
from ...core.statistics import cov_to_vec
from ..common import atomic_write

__all__ = ["ROSPARAM_NAMESPACE", "rosparam_dict", "write_rosparam"]

ROSPARAM_NAMESPACE = "jou_odometry_uncertainty"
_GRID = tuple(round(v, 3) for v in np.arange(-0.3, 0.3001, 0.05))


def rosparam_dict(
    model: QuadraticModel | PhysicalModel,
    scaling: str = "linear",
    update_distance: float = 0.15,
    reference_speed: float | None = None,
    namespace: str = ROSPARAM_NAMESPACE,
    setup: Setup | str | os.PathLike | None = None,
    source: str = "",
) -> dict:
    """The model as a ROS-parameter mapping ``{namespace: {...}}`` (keys in the module docstring);
    ``topics`` are the setup's (default: the thesis's Jackal); ``reference_speed`` default: the
    model's (:func:`jou_lib.models.ros_covariance.reference_speeds`)."""
    tp = as_setup(setup).topics
    if scaling not in SCALINGS:
        raise JouError("scaling", f"must be one of {', '.join(SCALINGS)}, got {scaling!r}")
    speeds = reference_speeds(model) if reference_speed is None else (reference_speed, reference_speed)
    for name, value in (("update distance", update_distance), *(("reference speed", v) for v in speeds)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not (0 < value < math.inf):
            raise JouError(name, f"must be a finite number > 0, got {value!r}")
    physical = isinstance(model, PhysicalModel) or hasattr(model, "params")
    sides = model_sides(model)
    doc: dict = {"model": "physical" if physical else "quadratic"}
    if model_variable(model) == "curvature":
        doc["variable"] = "curvature"
    if sides != SIDES:
        doc["sides"] = list(sides)
    doc |= {
        "scaling": scaling,
        "d0": float(model.d0),
        "reference_speed": float(speeds[0]) if speeds[0] == speeds[1] else [float(v) for v in speeds],
        "update_distance": float(update_distance),
        "imu_min_distance": IMU_MIN_DISTANCE_M,
        "imu_min_difference": IMU_MIN_DIFFERENCE_M,
        "topics": {role: getattr(tp, role) for role in ("odom_filtered", "odom_raw", "cmd_vel") if getattr(tp, role)},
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
        for side in sides:
            X = getattr(model, side).coefficients
            doc[side] = {c: [float(v) for v in X[:, i]] for i, c in enumerate(COMPONENTS)}
        if scaling == "compounded":
            if model_variable(model) == "curvature":  # the same paths as the vθ grid at 0.5 m/s
                grid = [float(v) / THESIS_SPEED_M_S + 0.0 for v in _GRID]
                noise = {"curvature": grid}
                at = {side: [(sg, k * sg) for k in grid] for side, sg in (("forward", 1.0), ("backward", -1.0))}
            else:
                noise = {"vtheta": [float(v) for v in _GRID]}
                at = {side: [(sg * v_ref, v) for v in _GRID] for side, sg, v_ref in (("forward", 1.0, speeds[0]), ("backward", -1.0, speeds[1]))}
            with np.errstate(all="ignore"):  # checked below: no raw warning
                for side in sides:
                    try:
                        noise[side] = [float(q) for vx, vt in at[side] for q in cov_to_vec(per_metre_noise(model, vx, vt))]
                    except (np.linalg.LinAlgError, ValueError, OverflowError):
                        noise[side] = [math.nan]
            doc["per_metre_noise"] = noise
    bad = _first_non_finite(doc)
    if bad is not None:
        src = source or (getattr(model, "meta", None) or {}).get("source", "model")
        raise JouError(str(src), f"{bad}: not finite: the model holds absurd values (numbers beyond the doubles' range)")
    return {namespace: doc}


def _first_non_finite(doc, key: str = "") -> str | None:
    """The key (``a/b[2]``) of the first NaN or infinity in a nested mapping of parameters, or None."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            bad = _first_non_finite(v, f"{key}/{k}" if key else str(k))
            if bad is not None:
                return bad
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            bad = _first_non_finite(v, f"{key}[{i}]")
            if bad is not None:
                return bad
    elif isinstance(doc, float) and not math.isfinite(doc):
        return key
    return None


def write_rosparam(model, path: str | os.PathLike, **kwargs) -> dict:
    """Write :func:`rosparam_dict` as YAML (``rosparam load``-able), atomically; returns the mapping."""
    doc = rosparam_dict(model, **kwargs)
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write("# jou model as ROS parameters (jou rosparam): SI units; load with `rosparam load`\n" + text)
    return doc
