"""Parameters that existing ROS nodes read (``jou rosparam --for NODE``), as YAML a ROS1 or ROS2 launch
file loads unchanged.

**diff_drive_controller** (:func:`diff_drive_params`; ros_controllers in ROS1, ros2_controllers in
ROS2). Both read two 6-vectors, ``pose_covariance_diagonal`` and ``twist_covariance_diagonal``
(double[6] — ROS1 asserts XmlRpc doubles, ROS2 declares ``double_array``), the diagonals of the 6 × 6
covariances it writes into every odometry message, in the order (x, y, z, roll, pitch, yaw):

* ``twist_covariance_diagonal`` — the model's per-metre noise Q at the nominal velocity, per second
  as in ``jou annotate``: ``diag(Q(vx, vθ)) · |vx| / Δt``, Δt = 1 / ``publish_rate`` (the controller's
  rate; its default 50 Hz), :func:`jou_lib.models.ros_covariance.twist_covariance`;
* ``pose_covariance_diagonal`` — the diagonal of the model's covariance over ``distance`` m driven at
  the nominal velocity (default the update distance 0.15 m: what a SLAM front end updating that often
  would take; the controller's pose has no reset, so no constant is right for it in general);
* z, roll, pitch: :data:`jou_lib.models.ros_covariance.UNUSED_VARIANCE` (robot_localization's advice for
  planar robots, see :mod:`jou_lib.models.ros_covariance`).

The top-level key is the controller's name (default: the namespace of the setup's ``odom_raw`` topic,
``jackal_velocity_controller`` for the thesis's Jackal, whose diff_drive_controller publishes
``/jackal_velocity_controller/odom``).

**robot_localization** (:func:`robot_localization_params`): an ``odom0`` input of
``ekf_localization_node`` / ``ukf_localization_node`` reading the odometry under test (the setup's
``odom_filtered``, e.g. a copy written by ``jou annotate``; where that is robot_localization's own
output, ``odometry/filtered`` in any namespace, a node would subscribe to itself and the topic must
be given, :func:`is_filter_output`): ``odom0_config`` (the 15 booleans in
robot_localization's order x, y, z, roll, pitch, yaw, vx, vy, vz, vroll, vpitch, vyaw, ax, ay, az)
fuses vx, vy and vyaw — wheel odometry's velocities, as *Configuring robot_localization* recommends
for an odometry whose pose is integrated from the same data, vy being the nonholonomic robot's valid
zero measurement — with ``odom0_differential: false``, ``odom0_relative: false`` and ``two_d_mode:
true`` (planar). The node then uses the message's own ``twist.covariance``; the comments give the
covariance to expect from ``jou annotate`` at the nominal velocity and over the model's fitted range.

**Forms.** ROS1 (``ros: 1``): ``{node: {param: value}}``, loaded at the root (``rosparam load FILE``,
or ``<rosparam command="load" file="FILE"/>`` outside the ``<node>`` element), so the parameters land
in the node's private namespace ``/node/param``. ROS2 (``ros: 2``): ``{node: {ros__parameters:
{param: value}}}``, a parameters file (``--ros-args --params-file FILE``, or ``parameters=[FILE]`` in a
launch file). Doubles are written as floats (``1.0e-06``, never an int) so ROS1's XmlRpc reads them
as doubles and ROS2 as ``double_array``.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray

from ...errors import JouError
from ...models.ros_covariance import (UNUSED_VARIANCE, fitted_range, has_side, model_argument, model_covariance, model_sides,
                                      model_variable, per_metre_twist_noise, reference_speeds, twist_covariance)  # fmt: skip
from ..common import atomic_write

__all__ = [
    "NODES",
    "ROS_VERSIONS",
    "RL_FUSED",
    "RL_OUTPUT",
    "is_filter_output",
    "nominal_set_point",
    "diff_drive_diagonals",
    "diff_drive_params",
    "robot_localization_params",
    "expected_twist_lines",
    "node_parameter_file",
    "node_params_text",
    "write_node_params",
]

#: The nodes ``jou rosparam --for`` writes parameters for.
NODES = ("diff_drive_controller", "robot_localization")
#: The ROS versions of the YAML forms.
ROS_VERSIONS = (1, 2)
#: robot_localization's 15 state variables, in the order of ``odomN_config``.
RL_STATE = ("x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "vroll", "vpitch", "vyaw", "ax", "ay", "az")
#: The variables the odometry input fuses.
RL_FUSED = ("vx", "vy", "vyaw")


def _check(ros: int, vx: float, rate: float, distance: float, reference_speed: float | None) -> None:
    if ros not in ROS_VERSIONS:
        raise JouError("--ros", f"must be 1 or 2, got {ros!r}")
    if not (math.isfinite(vx) and abs(vx) > 0):
        raise JouError("--vx", f"the nominal velocity must be a finite, non-zero m/s, got {vx}")
    if not (math.isfinite(rate) and rate > 0):
        raise JouError("--rate", f"must be > 0 Hz, got {rate}")
    if not (math.isfinite(distance) and distance > 0):
        raise JouError("--update-distance", f"the pose diagonal's distance must be a finite > 0 m, got {distance}")
    if reference_speed is not None and not (math.isfinite(reference_speed) and reference_speed > 0):
        raise JouError("reference speed", f"must be > 0 m/s, got {reference_speed}")


def _side_name(vx: float) -> str:
    return "forward (vx >= 0)" if vx >= 0 else "backward (vx < 0)"


def _reference(model, vx: float, reference_speed: float | None) -> float:
    return reference_speeds(model)[0 if vx >= 0 else 1] if reference_speed is None else float(reference_speed)


def nominal_set_point(model, vx: float, vtheta: float, reference_speed: float | None = None,
                      bins: tuple | None = None) -> tuple[float, float]:  # fmt: skip
    """The model's (vx, vθ) of a nominal robot velocity: the calibration speed (default the model's,
    :func:`jou_lib.models.ros_covariance.reference_speeds`), the same curvature,
    ``(sign(vx) v_ref, vθ v_ref/|vx|)``; :class:`JouError` if the model has no side for vx (a robot
    that never reverses) or its variable (vθ', or κ) is outside the fitted range (``bins``: a
    measured setup's bins, :func:`jou_lib.models.ros_covariance.fitted_range`)."""
    if not math.isfinite(vtheta):
        raise JouError("--vtheta", f"must be a finite number of rad/s, got {vtheta}")
    if not has_side(model, vx):
        raise JouError("--vx", f"{vx:g} m/s is {_side_name(vx)}, a side the model does not have "
                               f"(fitted on {' and '.join(model_sides(model))} only)")  # fmt: skip
    ref = _reference(model, vx, reference_speed)
    vx_m = math.copysign(ref, vx)
    try:
        vt_m = float(vtheta) * ref / abs(vx)
    except OverflowError:
        vt_m = math.inf
    if not math.isfinite(vt_m):
        raise JouError("--vtheta", f"{vtheta:g} rad/s at {vx:g} m/s is a curvature beyond the doubles' range: not a motion")
    rng = fitted_range(model, vx_m, bins)
    arg = float(model_argument(model, vx_m, vt_m))
    if rng is not None and not (rng[0] - 1e-9 <= arg <= rng[1] + 1e-9):
        if model_variable(model) == "curvature":
            raise JouError("--vtheta", f"{vtheta:g} rad/s at {vx:g} m/s is the curvature {arg:g} 1/m, "
                                       f"outside the range the model was fitted on [{rng[0]:g}, {rng[1]:g}]")  # fmt: skip
        raise JouError("--vtheta", f"{vtheta:g} rad/s at {vx:g} m/s is {vt_m:g} rad/s at the model's {ref:g} m/s, "
                                   f"outside the range it was fitted on [{rng[0]:g}, {rng[1]:g}]")  # fmt: skip
    return vx_m, vt_m


def diff_drive_diagonals(
    model,
    vx: float = 0.5,
    vtheta: float = 0.0,
    distance: float = 0.15,
    rate: float = 50.0,
    scaling: str = "linear",
    reference_speed: float | None = None,
    unused_variance: float = UNUSED_VARIANCE,
    bins: tuple | None = None,
) -> tuple[list[float], list[float]]:
    """``pose_covariance_diagonal`` and ``twist_covariance_diagonal`` (6 each) at a nominal velocity.

    Pose: ``diag Σ(d)`` (m², m², ·, ·, ·, rad²) of :func:`jou_lib.models.ros_covariance.model_covariance` over
    ``distance``; twist: ``diag Q · |vx| · rate`` ((m/s)², (m/s)², ·, ·, ·, (rad/s)²), Q the compounded
    per-metre noise. z, roll, pitch: ``unused_variance``. A value beyond the doubles' range (absurd
    coefficients, or options such as ``--vx 1e308``) is a :class:`JouError`, never a NaN or inf.
    """
    _check(1, vx, rate, distance, reference_speed)
    vx_m, vt_m = nominal_set_point(model, vx, vtheta, reference_speed, bins)
    with np.errstate(all="ignore"):  # checked below: no raw warning
        # the model itself over its own d0 and per metre: absurd coefficients are the model's fault
        P0 = _guarded(lambda: model_covariance(model, vx_m, vt_m, model.d0, scaling))
        Q = _guarded(lambda: per_metre_twist_noise(model, vx_m, vt_m))
        if not (np.all(np.isfinite(P0)) and np.all(np.isfinite(Q))):
            raise JouError(_model_name(model), f"the model's covariance at vx {vx_m:g} m/s, vtheta {vt_m:g} rad/s is not "
                                               f"finite (coefficients up to {_largest(model):.3g}): the model holds absurd values")  # fmt: skip
        P = _guarded(lambda: model_covariance(model, vx_m, vt_m, distance, scaling))
        T = _guarded(lambda: twist_covariance(Q, abs(vx), 1.0 / rate))
    u = float(unused_variance)
    pose = [float(P[0, 0]), float(P[1, 1]), u, u, u, float(P[2, 2])]
    twist = [float(T[0, 0]), float(T[1, 1]), u, u, u, float(T[2, 2])]
    if not all(math.isfinite(v) for v in pose):
        raise JouError("--update-distance", f"{distance:g} m gives a pose covariance beyond the doubles' range")
    if not all(math.isfinite(v) for v in twist):
        raise JouError("--vx/--rate", f"{vx:g} m/s at {rate:g} Hz gives a twist covariance beyond the doubles' range")
    return pose, twist


def _guarded(compute) -> NDArray[np.float64]:
    """A 3 × 3 covariance, NaN where the computation fails on values beyond the doubles' range."""
    try:
        return np.asarray(compute(), dtype=float)
    except (np.linalg.LinAlgError, ValueError, OverflowError):
        return np.full((3, 3), np.nan)


def _model_name(model) -> str:
    """The model's file name where known (a physical model records it), else ``model``
    (:func:`node_parameter_file` puts the file name there)."""
    return str((getattr(model, "meta", None) or {}).get("source", _MODEL))


_MODEL = "model"


def _largest(model) -> float:
    """The largest magnitude among a model's numbers (for a message about absurd values)."""
    if getattr(model, "params", None) is not None:
        vals = [abs(float(x)) for v in vars(model.params).values() for x in np.ravel(v)]
    else:
        vals = [float(np.max(np.abs(getattr(model, s).coefficients))) for s in model_sides(model)]
    return max(vals) if vals else 0.0


def _wrap(node: str, params: dict, ros: int) -> dict:
    return {node: {"ros__parameters": params} if ros == 2 else params}


_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _node_name(node: str | None, default: str, ros: int = 1) -> str:
    """The top-level key of the parameter file: a node name, with its namespace (``/robot1/ekf_se``),
    and in ROS 2 the wildcards of a parameters file (``/**`` every node, ``/**/ekf_filter_node`` that
    node in any namespace). ROS 1 (``rosparam load`` at the root): ``robot1/ekf_se``, relative to the
    root; ROS 2: a name with a namespace or a wildcard fully qualified, ``/robot1/ekf_filter_node``,
    as rcl matches it; a plain name stays plain. ROS 1 has no wildcards."""
    name = (default if node is None else str(node)).strip().strip("/")
    tokens = name.split("/")
    wild = ("*", "**") if ros == 2 else ()
    if not name or not all(_TOKEN.fullmatch(t) or t in wild for t in tokens):
        allowed = "letters, digits and _ in each part, parts separated by /" + (", or the wildcards * and **" if ros == 2 else
                                                                                 "; ROS 1 has no wildcards")  # fmt: skip
        raise JouError("--node", f"expected a node name ({allowed}), got {node!r}")
    if ros == 2 and (len(tokens) > 1 or any(t in wild for t in tokens)):
        name = "/" + name
    return name


def _controller_name(setup) -> str:
    """The namespace of the setup's raw odometry topic (``/ctrl/odom`` → ``ctrl``)."""
    raw = getattr(getattr(setup, "topics", None), "odom_raw", None)
    parts = [p for p in str(raw or "").split("/") if p]
    return parts[0] if len(parts) >= 2 else "diff_drive_controller"


def diff_drive_params(
    model,
    ros: int = 1,
    node: str | None = None,
    setup=None,
    vx: float = 0.5,
    vtheta: float = 0.0,
    distance: float = 0.15,
    rate: float = 50.0,
    scaling: str = "linear",
    reference_speed: float | None = None,
) -> dict:
    """diff_drive_controller's covariance parameters (module docstring) as a mapping for YAML."""
    from ..setup import as_setup

    _check(ros, vx, rate, distance, reference_speed)
    setup = as_setup(setup)
    pose, twist = diff_drive_diagonals(model, vx, vtheta, distance, rate, scaling, reference_speed, bins=setup.bins)
    params = {"pose_covariance_diagonal": pose, "twist_covariance_diagonal": twist}
    return _wrap(_node_name(node, _controller_name(setup), ros), params, ros)


def robot_localization_params(
    model,
    ros: int = 1,
    node: str | None = None,
    setup=None,
    topic: str | None = None,
) -> dict:
    """robot_localization's odometry input ``odom0`` (module docstring) as a mapping for YAML."""
    from ..setup import as_setup

    if ros not in ROS_VERSIONS:
        raise JouError("--ros", f"must be 1 or 2, got {ros!r}")
    setup = as_setup(setup)
    name = _node_name(node, "ekf_se" if ros == 1 else "ekf_filter_node", ros)
    if topic is None and is_filter_output(setup.topics.odom_filtered):
        raw = setup.topics.odom_raw
        hint = f" (the setup's odom_raw, {raw}, or " if raw else " ("
        raise JouError("--topic", f"the setup's odometry under test, {setup.topics.odom_filtered}, is robot_localization's "
                                  f"own output (it publishes {RL_OUTPUT}): a node loaded with it as odom0 would subscribe to "
                                  f"itself; give the odometry it should fuse with --topic{hint}the copy jou annotate writes "
                                  f"under another name)")  # fmt: skip
    odom = str(topic or setup.topics.odom_filtered)
    params = {
        "two_d_mode": True,
        "odom0": odom,
        "odom0_config": [s in RL_FUSED for s in RL_STATE],
        "odom0_differential": False,
        "odom0_relative": False,
    }
    return _wrap(name, params, ros)


#: The topic robot_localization's ekf/ukf nodes publish their estimate on (relative to their namespace).
RL_OUTPUT = "odometry/filtered"


def is_filter_output(topic: str) -> bool:
    """Whether ``topic`` is robot_localization's own output, ``odometry/filtered`` in any namespace."""
    t = str(topic).strip().strip("/")
    return t == RL_OUTPUT or t.endswith("/" + RL_OUTPUT)


def _fmt6(v) -> str:
    return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"


def expected_twist_lines(model, vx: float = 0.5, rate: float = 50.0, reference_speed: float | None = None,
                         bins: tuple | None = None) -> list[str]:  # fmt: skip
    """Comment lines: the twist covariance ``jou annotate`` writes at |vx| over the fitted range (vθ,
    or κ for a curvature model; ``bins``: a measured setup's, :func:`jou_lib.models.ros_covariance.fitted_range`);
    a side the model does not have says so. A value beyond the doubles' range is a :class:`JouError`."""
    lines = []
    curv = model_variable(model) == "curvature"
    for sgn in (1.0, -1.0):
        v = sgn * abs(vx)
        if not has_side(model, v):
            lines.append(f"  vx {v:+.2f} m/s: {_side_name(v)} is a side the model does not have (not fitted); "
                         f"jou annotate keeps these messages' own covariance")  # fmt: skip
            continue
        ref = _reference(model, v, reference_speed)
        vx_m = math.copysign(ref, v)
        rng = fitted_range(model, vx_m, bins) or ((-0.4, 0.4) if curv else (-0.2, 0.2))
        for x in np.linspace(rng[0], rng[1], 5):
            vt = float(x) * vx_m if curv else float(x)  # the model's vθ' at its speed
            with np.errstate(all="ignore"):  # checked below: no raw warning
                try:
                    T = twist_covariance(per_metre_twist_noise(model, vx_m, vt), abs(v), 1.0 / rate)
                except (np.linalg.LinAlgError, ValueError, OverflowError):
                    T = np.full((3, 3), np.nan)
            if not np.all(np.isfinite(T)):
                raise JouError(_model_name(model), f"the model's twist covariance at vx {v:g} m/s, vtheta {vt:g} rad/s is "
                                                   f"not finite (coefficients up to {_largest(model):.3g}, --rate "
                                                   f"{rate:g} Hz): the model holds absurd values")  # fmt: skip
            lines.append(f"  vx {v:+.2f} m/s, vtheta {vt * abs(v) / ref:+.3f} rad/s: var(vx, vy, vyaw) = "
                         f"{T[0, 0]:.3g}, {T[1, 1]:.3g}, {T[2, 2]:.3g}; cov(vx, vy) {T[0, 1]:+.2g}, "
                         f"cov(vy, vyaw) {T[1, 2]:+.2g}")  # fmt: skip
    return lines


def _load_lines(ros: int) -> list[str]:
    if ros == 1:
        return ["ROS1: load at the root so the parameters land in the node's namespace: `rosparam load FILE`, or",
                '<rosparam command="load" file="FILE"/> outside the <node> element of a launch file.']
    return ["ROS2: a parameters file: `--ros-args --params-file FILE`, or parameters=[FILE] in a launch file."]


def node_parameter_file(
    node_kind: str,
    model,
    ros: int = 1,
    setup=None,
    node: str | None = None,
    vx: float = 0.5,
    vtheta: float = 0.0,
    distance: float = 0.15,
    rate: float = 50.0,
    scaling: str = "linear",
    topic: str | None = None,
    reference_speed: float | None = None,
    source: str = "",
) -> tuple[dict, list[str]]:
    """The mapping and the header comment lines of ``jou rosparam --for node_kind`` (module docstring)."""
    from ..setup import as_setup

    if node_kind not in NODES:
        raise JouError("--for", f"must be one of jou, {', '.join(NODES)}, got {node_kind!r}")
    _check(ros, vx, rate, distance, reference_speed)
    setup = as_setup(setup)
    try:
        return _node_parameter_file(node_kind, model, ros, setup, node, vx, vtheta, distance, rate, scaling, topic,
                                    reference_speed, source)  # fmt: skip
    except JouError as err:
        if err.where == _MODEL and source:
            raise JouError(source, err.what) from None
        raise


def _node_parameter_file(node_kind, model, ros, setup, node, vx, vtheta, distance, rate, scaling, topic, reference_speed,
                         source) -> tuple[dict, list[str]]:  # fmt: skip
    kind = "physical" if getattr(model, "params", None) is not None else "quadratic"
    if model_variable(model) == "curvature":
        kind = "quadratic (in the curvature vtheta/vx)"
    name = Path(source).name if source else ""  # the file's name, not its path: the same bytes anywhere
    head = [f"jou rosparam --for {node_kind} --ros {ros}: {kind} model{f' {name}' if name else ''}; SI units."]
    sides = model_sides(model)
    if len(sides) == 1:
        head.append(f"The model has the {sides[0]} side only (a robot that never reverses): it says nothing about "
                    f"{'backward' if sides[0] == 'forward' else 'forward'} motion.")  # fmt: skip
    head += _load_lines(ros)
    if node_kind == "diff_drive_controller":
        doc = diff_drive_params(model, ros, node, setup, vx, vtheta, distance, rate, scaling, reference_speed)
        vx_m, vt_m = nominal_set_point(model, vx, vtheta, reference_speed, setup.bins)
        head += [
            f"Nominal velocity vx {vx:g} m/s, vtheta {vtheta:g} rad/s (the model's set point {vx_m:g} m/s, {vt_m:g} rad/s).",
            f"pose_covariance_diagonal: diag of the model's covariance over {distance:g} m driven ({scaling} scaling);",
            f"twist_covariance_diagonal: diag(Q) |vx| / dt with Q the per-metre noise and dt = 1/{rate:g} Hz, the",
            "controller's publish_rate (set --rate to yours). Order x, y, z, roll, pitch, yaw; z, roll, pitch at",
            f"{UNUSED_VARIANCE:g} (robot_localization's advice for planar robots: a small value, not an inflated one).",
            "A constant diagonal loses what `jou annotate` writes per message: the growth with distance (the pose),",
            "the dependence on the velocity and the x-y-yaw correlations (docs/commands.md).",
        ]
        return doc, head
    doc = robot_localization_params(model, ros, node, setup, topic)
    head += [
        "An odometry input of ekf_localization_node / ukf_localization_node: fuse vx, vy (the nonholonomic zero)",
        "and vyaw, the velocities of a wheel odometry (robot_localization's advice); the filter then uses the",
        "messages' own twist.covariance. The covariance to expect from `jou annotate` (Q |vx| / dt, Q the model's",
        f"per-metre noise, dt the message period, here 1/{rate:g} s):",
        *expected_twist_lines(model, vx, rate, reference_speed, setup.bins),
    ]
    return doc, head


def node_params_text(doc: dict, header: list[str]) -> str:
    """YAML text of a parameter mapping, ``# `` header lines first (flow lists, floats as floats)."""
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120)
    return "".join(f"# {ln}\n" if ln else "#\n" for ln in header) + text


def write_node_params(path: str | os.PathLike, doc: dict, header: list[str]) -> str:
    """Write :func:`node_params_text` atomically; returns the text."""
    text = node_params_text(doc, header)
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return text
