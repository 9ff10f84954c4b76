"""The model's uncertainty in the covariance fields of ROS messages: the 6 × 6 layout, the frame, the
per-metre → per-second conversion, and the model's covariance at a velocity (pure math).

**Layout.** ``geometry_msgs/PoseWithCovariance.covariance`` and ``TwistWithCovariance.covariance``
are 36 doubles, a row-major 6 × 6 matrix in the order (x, y, z, rotation about X, rotation about Y,
rotation about Z) — (x, y, z, roll, pitch, yaw) for the pose, (vx, vy, vz, wx, wy, wz) for the twist.
The model is planar: its 3 × 3 covariance in (x, y, θ) goes into rows and columns 0, 1 and 5
(:func:`planar_to_ros`). The unused axes (z, roll, pitch and their rates) get a **small variance**,
:data:`UNUSED_VARIANCE` = 1e-6 (m², rad², (m/s)², (rad/s)²) on the diagonal and zero correlation,
following robot_localization's documentation for planar robots:

* *Configuring robot_localization*, "Operating in 2D?": for a robot in a planar environment set
  ``two_d_mode``, which "effectively zeros out the 3D pose variables in every measurement and forces
  them to be fused in the state estimate" — the unused variables are fused as exact zeros, not
  ignored;
* *Migrating from robot_pose_ekf*: "platform constraints create implicit 0 measurements of
  variables. For example, a differential drive robot that cannot move instantaneously in the Y
  direction can safely fuse a 0 measurement for Ẏ with a small covariance value";
* *Preparing your data*, Covariance: inflating the variance of an unmeasured variable to a very large
  value (on the order of 1e3), robot_pose_ekf's habit, "is both unnecessary and even detrimental to
  the performance of robot_localization"; and, under Common errors, a zero variance of a fused
  variable is replaced by "a small epsilon value (1e-6)".

So: a small value, not a large one, and that value is the epsilon robot_localization itself puts in
place of a zero variance. The matrices written are symmetric positive semi-definite (PSD; positive
definite on the unused axes).

**Frames.** The pose covariance of ``nav_msgs/Odometry`` refers to ``header.frame_id`` (fixed axes,
the message definition), the twist covariance to ``child_frame_id`` (the robot). The model's
covariance is of the error in the robot frame (e = p(T_L⁻¹ T_O), eq. 4.54), so the pose block is
rotated by the message's yaw θ (:func:`robot_to_parent`): ``Σ_parent = J Σ Jᵀ``,
``J = [[cos θ, −sin θ, 0], [sin θ, cos θ, 0], [0, 0, 1]]``. The twist block is not rotated.

**Per metre → per second** (:func:`twist_covariance`). The model gives a covariance per metre
driven, ``Q(vx, vθ)`` (m²/m, m·rad/m, rad²/m): over a step of length ``Δd`` the pose increment's
error has covariance ``Q Δd``. Driving at speed ``|v|`` for the message period ``Δt`` the robot
covers ``Δd = |v| Δt``, so the increment's covariance is ``Q |v| Δt``, and the velocity averaged over
the period, ``increment / Δt``, has covariance

    Σ_twist = Q |v| Δt / Δt² = Q |v| / Δt        ((m/s)², (m/s)(rad/s), (rad/s)²).

That is the covariance written into ``twist.covariance``: a filter that fuses every message's twist
as an independent measurement and integrates it over the period adds ``Δt² Σ_twist = Q Δd`` per
message, which is exactly the model's per-metre growth (compounded along the path by the filter's
own kinematics). The alternative reading — ``Q |v|`` as the spectral density of a white velocity
noise (m²/s) — has the wrong units for the message field, which holds a covariance of the velocity
itself; it is the same statement per unit time instead of per sample. ``Δt`` is the period of the
odometry messages (the median interval of their header stamps), so the numbers depend on the rate:
at 50 Hz and 0.5 m/s, ``Σ_twist = 25 Q``.

**Floors.** The model gives exactly zero where nothing was driven: the twist of a robot standing still
(|v| = 0), the pose right after an update (Σ := 0, and while the robot stands after it). A consumer
takes a zero variance for an exact measurement: robot_localization's EKF raises any measurement
variance below 1e-9 to 1e-9 ("no measurement can be completely without error", ``Ekf::correct`` in
cra-ros-pkg/robot_localization ``src/ekf.cpp``) and then trusts it as nearly exact. The written
covariances therefore have floors that say what the model cannot tell:

* the twist is taken at ``max(|v|, STOP_SPEED_M_S)`` (:func:`twist_floor_speed`): a message that says
  0 m/s cannot be told from a creep below :data:`STOP_SPEED_M_S` = 1 mm/s, the speed below which jou
  counts a stop, so its covariance is the model's at that speed, ``Q · v_stop / Δt`` (at 50 Hz
  0.05 Q); only messages slower than 1 mm/s change;
* each planar pose variance is at least the model's growth over one message period at its
  calibration speed, ``Q · v_ref · Δt`` (:func:`pose_floor`, applied by :func:`floor_variances`): a
  pose reported every Δt is no better known than what the robot drives between two messages at the
  speed the model describes (at 50 Hz and 0.5 m/s, 0.01 Q: 1 cm of travel); the pose covariance grows
  with the distance since the update, so only the messages within 1 cm of an update change.

Both are linear in Q: an axis the model itself gives zero per-metre noise stays zero.

The per-metre ``Q`` of the twist is the **compounded** one — :func:`jou_lib.models.accumulator.per_metre_noise`
for a quadratic model (the Q that, compounded over d0 on the commanded arc, gives the model's Σ(d0)
exactly), ``diag(q_long, q_lat, q_θ)`` for a physical model — whatever scaling the pose covariance
uses: a filter integrating the twist compounds heading noise into lateral error itself, so the
linear per-metre covariance Σ(d0)/d0 (which already contains that growth, averaged) would count it
twice. The per-metre noise is taken as speed-independent (the model is calibrated at one speed; a
command is mapped to it keeping the curvature, :mod:`jou_lib.pipeline.apply`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .accumulator import SCALINGS, nearest_psd, per_metre_noise
from .quadratic import SIDES, THESIS_SPEED_M_S, QuadraticModel, contribution
from ..core.statistics import cov_to_vec, vec_to_cov

__all__ = [
    "ROS_AXES",
    "PLANAR_INDEX",
    "UNUSED_VARIANCE",
    "STOP_SPEED_M_S",
    "twist_floor_speed",
    "pose_floor",
    "floor_variances",
    "planar_to_ros",
    "ros_to_planar",
    "robot_to_parent",
    "per_metre_twist_noise",
    "model_covariance",
    "twist_covariance",
    "fitted_range",
    "is_physical",
    "model_sides",
    "has_side",
    "model_argument",
    "model_variable",
    "reference_speeds",
]

#: The axes of a ROS 6 × 6 pose covariance, in order (the twist: their rates).
ROS_AXES = ("x", "y", "z", "roll", "pitch", "yaw")
#: Rows/columns of the planar (x, y, θ) block in the ROS 6 × 6 matrix.
PLANAR_INDEX = (0, 1, 5)
#: The variance of the unused axes z, roll, pitch (and their rates): robot_localization's epsilon for
#: a zero variance (module docstring).
UNUSED_VARIANCE = 1e-6
#: Below this speed (m/s) jou counts a motion as a stop (a command or an odometry's own velocity):
#: the slowest motion it tells from standing still, and the speed of the twist covariance's floor.
STOP_SPEED_M_S = 1e-3


def twist_floor_speed(speed: ArrayLike) -> NDArray[np.float64]:
    """The speed a message's twist covariance is taken at: its own, but at least :data:`STOP_SPEED_M_S`
    (module docstring, *Floors*)."""
    return np.maximum(np.abs(np.asarray(speed, dtype=float)), STOP_SPEED_M_S)


def pose_floor(Q: ArrayLike, reference_speed: ArrayLike, period: float) -> NDArray[np.float64]:
    """The pose covariance's floor: the model's growth over one message period at its calibration
    speed, ``Q · v_ref · Δt`` (module docstring, *Floors*); shape of Q."""
    v = np.asarray(reference_speed, dtype=float)
    return np.asarray(Q, dtype=float) * (v * float(period))[..., None, None]


def floor_variances(S: ArrayLike, F: ArrayLike) -> NDArray[np.float64]:
    """``S`` with each variance raised to at least the floor's, ``S + diag(max(0, diag F − diag S))``:
    adding a non-negative diagonal keeps a covariance symmetric PSD and its correlations' signs; a
    variance already above its floor is untouched."""
    S = np.asarray(S, dtype=float)
    d = np.maximum(0.0, np.diagonal(np.asarray(F, dtype=float), axis1=-2, axis2=-1) - np.diagonal(S, axis1=-2, axis2=-1))
    return S + d[..., :, None] * np.eye(S.shape[-1])


def is_physical(model) -> bool:
    """Whether ``model`` is a physical model (has ``params``, :mod:`jou_lib.models.physical`)."""
    return getattr(model, "params", None) is not None


def planar_to_ros(S: ArrayLike, unused_variance: float = UNUSED_VARIANCE) -> NDArray[np.float64]:
    """The ROS 6 × 6 covariance of planar (x, y, θ) covariances, shape (..., 3, 3) → (..., 6, 6).

    Rows/columns 0, 1, 5 hold S (symmetrised, ``(S + Sᵀ)/2``, so the 36 doubles are exactly
    symmetric); the diagonal entries 2, 3, 4 (z, roll, pitch) hold ``unused_variance``; every other
    entry is 0. Flatten with ``.reshape(..., 36)`` for the message field (row-major).
    """
    S = np.asarray(S, dtype=float)
    S = (S + np.swapaxes(S, -1, -2)) / 2
    out = np.zeros(S.shape[:-2] + (6, 6))
    idx = np.array(PLANAR_INDEX)
    out[..., idx[:, None], idx[None, :]] = S
    for k in (2, 3, 4):
        out[..., k, k] = unused_variance
    return out


def ros_to_planar(C: ArrayLike) -> NDArray[np.float64]:
    """The planar (x, y, θ) block of ROS covariances, shape (..., 36) or (..., 6, 6) → (..., 3, 3)."""
    C = np.asarray(C, dtype=float)
    if C.shape[-1] == 36:
        C = C.reshape(C.shape[:-1] + (6, 6))
    idx = np.array(PLANAR_INDEX)
    return C[..., idx[:, None], idx[None, :]]


def robot_to_parent(S: ArrayLike, yaw: ArrayLike) -> NDArray[np.float64]:
    """Planar covariances (..., 3, 3) in the robot frame rotated into the parent (header) frame.

    ``J S Jᵀ`` with ``J = [[cos θ, −sin θ, 0], [sin θ, cos θ, 0], [0, 0, 1]]``, θ the robot's yaw
    (rad) in the parent frame (broadcasts over the leading axes).
    """
    S = np.asarray(S, dtype=float)
    th = np.asarray(yaw, dtype=float)
    c, s = np.cos(th), np.sin(th)
    J = np.zeros(th.shape + (3, 3))
    J[..., 0, 0], J[..., 0, 1], J[..., 1, 0], J[..., 1, 1], J[..., 2, 2] = c, -s, s, c, 1.0
    out = J @ S @ np.swapaxes(J, -1, -2)
    return (out + np.swapaxes(out, -1, -2)) / 2


def per_metre_twist_noise(model, vx: float, vtheta: float) -> NDArray[np.float64]:
    """The compounded per-metre noise Q (3 × 3, PSD; m²/m, m·rad/m, rad²/m) of a model at (vx, vθ).

    Quadratic model: :func:`jou_lib.models.accumulator.per_metre_noise`; physical model:
    ``diag(q_long, q_lat, q_θ)``.
    """
    if is_physical(model):
        return np.array(model.params.Q, dtype=float)
    return per_metre_noise(model, vx, vtheta)


def model_covariance(model, vx: float, vtheta: float, distance: float, scaling: str = "linear") -> NDArray[np.float64]:
    """The model's covariance (3 × 3, PSD) of the error over ``distance`` m driven at (vx, vθ).

    ``'linear'``: (4.68), ``Σ(d0) · d/d0`` (a quadratic model's Σ(d0) made PSD first,
    :func:`~jou_lib.models.accumulator.nearest_psd`; a physical model's Σ(d0) is its compounded covariance
    over d0 with the readout). ``'compounded'``: the per-metre noise compounded over ``distance`` on
    the arc of (vx, vθ) (:func:`jou_lib.models.physical.noise_design`), plus a physical model's readout.
    These are what :class:`~jou_lib.models.accumulator.UncertaintyAccumulator` reaches after driving
    ``distance`` on that arc from an update.
    """
    from .physical import PhysicsParams, noise_design, predict_cov

    if scaling not in SCALINGS:
        raise ValueError(f"scaling must be one of {SCALINGS}, got {scaling!r}")
    d = float(distance)
    if not (math.isfinite(d) and d >= 0):
        raise ValueError(f"distance must be a finite number >= 0 m, got {distance!r}")
    v = vx if vx != 0 else 1.0
    if is_physical(model):
        pm = model.params
        if scaling == "linear":
            return nearest_psd(predict_cov(pm, v, vtheta, model.d0) * (d / model.d0))
        return nearest_psd(predict_cov(pm, v, vtheta, d)) if d > 0 else np.zeros((3, 3))
    if scaling == "linear":
        y = contribution(model, v, vtheta, d) if isinstance(model, QuadraticModel) else (
            np.asarray(model.side(v).evaluate(model_argument(model, v, vtheta)), dtype=float) * (d / model.d0))  # fmt: skip
        return nearest_psd(vec_to_cov(np.asarray(y)[3:]))
    zero = PhysicsParams(scale=0.0, drift=0.0, turn_bias=0.0)
    Q = per_metre_noise(model, v, vtheta)
    return nearest_psd(vec_to_cov(noise_design(zero, v, vtheta, d) @ cov_to_vec(Q))) if d > 0 else np.zeros((3, 3))


def twist_covariance(Q: ArrayLike, speed: ArrayLike, period: float) -> NDArray[np.float64]:
    """The covariance of the velocity averaged over one message period: ``Q |v| / Δt``.

    Parameters
    ----------
    Q : array, shape (..., 3, 3)
        Per-metre covariance in the robot frame (m²/m, m·rad/m, rad²/m).
    speed : array, shape (...)
        |v| (m/s) during the period.
    period : float
        Δt (s), the message period.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ((m/s)², (m/s)(rad/s), (rad/s)²) for (vx, vy, wz) — see the module docstring.

    Examples
    --------
    >>> float(twist_covariance(np.eye(3) * 1e-6, 0.5, 0.02)[0, 0])
    2.5e-05
    """
    if not (math.isfinite(period) and period > 0):
        raise ValueError(f"period must be > 0 s, got {period!r}")
    v = np.abs(np.asarray(speed, dtype=float))
    return np.asarray(Q, dtype=float) * (v / period)[..., None, None]


def model_sides(model) -> tuple[str, ...]:
    """The sides of vx (:data:`~jou_lib.models.quadratic.SIDES`) a quadratic or physical model has:
    both, or one for a robot that never reverses."""
    return tuple(getattr(model, "sides", SIDES))


def has_side(model, vx: ArrayLike) -> NDArray[np.bool_]:
    """Whether the model has the side of each vx (vx ≥ 0 forward, vx < 0 backward); broadcasts."""
    vx = np.asarray(vx, dtype=float)
    sides = model_sides(model)
    return np.where(vx >= 0, "forward" in sides, "backward" in sides)


def model_variable(model) -> str:
    """``'vtheta'`` or ``'curvature'``: what a quadratic model is a quadratic in; a physical model: ``'physical'``."""
    return "physical" if is_physical(model) else getattr(model, "variable", "vtheta")


def model_argument(model, vx: ArrayLike, vtheta: ArrayLike) -> NDArray[np.float64]:
    """The value of the model's variable at (vx, vθ): vθ (rad/s) or κ = vθ/vx (1/m); a physical
    model: vθ."""
    if hasattr(model, "argument") and not is_physical(model):
        return model.argument(vx, vtheta)
    return np.broadcast_arrays(np.asarray(vx, dtype=float), np.asarray(vtheta, dtype=float))[1] + 0.0


def fitted_range(model, vx: float, bins: tuple | None = None) -> tuple[float, float] | None:
    """The range of the model's variable the side of ``vx`` was fitted on: vθ (rad/s) for a vθ model,
    κ (1/m) for a curvature model (:func:`model_argument` gives a message's value).

    A quadratic model's side lists its groups (MODEL.yaml ``vtheta``, and ``vx`` for κ); a physical
    model (or a quadratic one written without them) stores none: ``None`` (not checked). The side
    must exist (:func:`has_side`). ``bins``: the ``(vx_edges, vtheta_edges)`` of a setup that groups
    by measured velocity; each group then stands for its bin, and the range runs over the bins'
    edges (:meth:`jou_lib.models.quadratic.SideFit.binned_range`).
    """
    if is_physical(model):
        return None
    if isinstance(model, QuadraticModel):
        return model.fitted_range(vx, bins)
    side = model.side(vx) if hasattr(model, "side") else (model.forward if vx >= 0 else model.backward)
    vts = tuple(getattr(side, "vtheta", ()) or ())
    if not vts:
        return None
    return float(min(vts)), float(max(vts))


def reference_speeds(model) -> tuple[float, float]:
    """The speeds (m/s; forward, backward) commands are mapped to, keeping their curvature, before a
    model is evaluated (:func:`jou_lib.pipeline.apply.set_points`): for a vθ model the speed its side
    was fitted at (:meth:`~jou_lib.models.quadratic.QuadraticModel.speed`: the thesis's 0.5 m/s when
    the file records none); for a curvature or physical model, which depend on κ only, 0.5 m/s."""
    if model_variable(model) != "vtheta" or not isinstance(model, QuadraticModel):
        return THESIS_SPEED_M_S, THESIS_SPEED_M_S
    fwd = model.speed(1.0) if model.forward is not None else THESIS_SPEED_M_S
    bwd = model.speed(-1.0) if model.backward is not None else THESIS_SPEED_M_S
    return fwd, bwd
