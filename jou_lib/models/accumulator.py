"""The thesis's proposal for a SLAM front end (§7, eqs. 7.1–7.3): between two SLAM updates,
correct each new EKF pose by the model's mean-error contribution and grow the covariance by
its covariance contribution; gate it all on whether the IMU was initialised.

Two ways to grow the covariance with distance (``scaling``):

* ``'linear'`` — the thesis's (7.3): ``Σ_{k+1} = Σ_k + ΔM``, ΔM the model's covariance per d0 times
  Δd/d0 (4.68); Σ grows linearly in the distance driven, whatever the path;
* ``'compounded'`` — Smith–Self–Cheeseman compounding on SE(2): the error of the pose so far is
  carried through the step, ``Σ_{k+1} = Ad(δ⁻¹) Σ_k Ad(δ⁻¹)ᵀ + Q Δd`` (δ the corrected increment,
  Q a per-metre noise in the robot frame), so heading uncertainty turns into lateral uncertainty
  and the lateral variance grows as d³ (Chong & Kleeman 1997). For a quadratic model, Q(vx, vθ)
  is the per-metre noise that, compounded over d0 on the commanded arc, gives the model's Σ(vθ)
  exactly (:func:`per_metre_noise`); for a physical model (:mod:`jou_lib.models.physical`) it is the
  fitted diag(q_long, q_lat, q_theta).

The model is a :class:`~jou_lib.models.quadratic.QuadraticModel` (or anything with ``d0`` and per-side fits
with ``evaluate``) or a physical model (an object with ``params``, a
:class:`~jou_lib.models.physical.PhysicsParams`, and ``d0``). A physical model corrects the increments
for its scale error and heading drift; its lever arm is a property of the reference frame, not of
the robot's pose, and is not applied here (see :mod:`jou_lib.models.physical`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .quadratic import QuadraticModel, contribution, curvature
from ..core.statistics import vec_to_cov

__all__ = [
    "IMU_MIN_DISTANCE_M", "IMU_MIN_DIFFERENCE_M", "SCALINGS", "imu_initialised", "nearest_psd",
    "per_metre_noise", "StepResult", "UncertaintyAccumulator",
]  # fmt: skip

#: The two ways of growing the covariance with distance.
SCALINGS = ("linear", "compounded")

#: The §7 rule: after driving a few cm …
IMU_MIN_DISTANCE_M = 0.05
#: … raw and filtered odometry differ by at least 0.1 mm when the IMU works.
IMU_MIN_DIFFERENCE_M = 1e-4


def imu_initialised(
    raw_xy: ArrayLike,
    filtered_xy: ArrayLike,
    min_distance: float = IMU_MIN_DISTANCE_M,
    min_difference: float = IMU_MIN_DIFFERENCE_M,
) -> bool | None:
    """Whether the IMU was initialised, by the thesis's rule (§7).

    If the IMU is not initialised, robot_pose_ekf passes the encoder odometry through and
    ``/odometry/filtered`` equals the raw encoder odometry up to float noise. The positions of
    both, taken relative to their first sample, are compared once the raw odometry has driven
    ``min_distance``: a largest difference of at least ``min_difference`` means initialised.

    Parameters
    ----------
    raw_xy, filtered_xy : array, shape (n, 2)
        Positions (m) of the raw and filtered odometry at common instants.

    Returns
    -------
    bool or None
        None when the robot has not yet driven ``min_distance`` (undecided).
    """
    raw = np.asarray(raw_xy, dtype=float)
    filt = np.asarray(filtered_xy, dtype=float)
    if raw.shape != filt.shape or raw.ndim != 2 or raw.shape[1] != 2:
        raise ValueError(f"raw_xy and filtered_xy must both have shape (n, 2), got {raw.shape}, {filt.shape}")
    if len(raw) == 0:
        return None
    raw = raw - raw[0]
    filt = filt - filt[0]
    driven = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(raw, axis=0).T))])
    after = driven >= min_distance
    if not after.any():
        return None
    return bool(np.max(np.hypot(*(raw[after] - filt[after]).T)) >= min_difference)


def nearest_psd(S: ArrayLike) -> NDArray[np.float64]:
    """The nearest (Frobenius) positive semi-definite matrix: negative eigenvalues set to 0."""
    S = np.asarray(S, dtype=float)
    S = (S + S.T) / 2
    lam, V = np.linalg.eigh(S)
    if lam[0] >= 0:
        return S
    return (V * np.clip(lam, 0.0, None)) @ V.T


def _evaluate(model, vx: float, vtheta: float) -> NDArray[np.float64]:
    """The model's nine components per d0 at (vx, vθ): its side of vx at its variable (vθ or κ)."""
    x = model.argument(vx, vtheta) if hasattr(model, "argument") else vtheta
    fit = model.side(vx) if hasattr(model, "side") else (model.forward if vx >= 0 else model.backward)
    return np.asarray(fit.evaluate(x), dtype=float)


def per_metre_noise(model, vx: float, vtheta: float) -> NDArray[np.float64]:
    """The per-metre noise Q (3 × 3, PSD) that, compounded over d0 on the arc of (vx, vθ), gives the
    quadratic model's covariance Σ per d0 at (vx, vθ) (its variable vθ or κ = vθ/vx): the 6 × 6
    linear map of :func:`jou_lib.models.physical.noise_design` inverted, then :func:`nearest_psd`."""
    from .physical import PhysicsParams, noise_design

    zero = PhysicsParams(scale=0.0, drift=0.0, turn_bias=0.0)
    y = _evaluate(model, vx, vtheta)
    M = noise_design(zero, vx if vx != 0 else 1.0, vtheta, model.d0)
    return nearest_psd(vec_to_cov(np.linalg.solve(M, np.asarray(y)[3:])))


@dataclass(frozen=True)
class StepResult:
    """One accumulator step: the corrected pose [x, y, θ], its covariance, and whether applied."""

    pose: NDArray[np.float64]
    cov: NDArray[np.float64]
    applied: bool
    distance: float


def _compose(a, b):
    """a ⊕ b of planar poses (x, y, θ) as tuples: the pose b expressed in frame a."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


def _inverse(a):
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2])


def _wrap(t: float) -> float:
    return math.atan2(math.sin(t), math.cos(t))


def _curvature_of(vx: float, vtheta: float) -> float:
    """:func:`jou_lib.models.quadratic.curvature` of one motion as a Python float: the same IEEE
    division, without numpy's per-call cost (a step makes its cache key per message: numpy's was a
    quarter of a step)."""
    if vx == 0:
        return float(curvature(vx, vtheta))
    return float(vtheta) / float(vx) + 0.0


class UncertaintyAccumulator:
    """Accumulate the model's mean-error correction and covariance between SLAM updates (§7).

    For each new EKF pose ``p_{k+1}``: the driven distance ``Δd = ‖(x, y)_{k+1} − (x, y)_k‖``
    (7.1); the contribution ``Δ = [Δe, Δm]`` of the model for the commanded (vx, vθ) over Δd
    (4.68); the corrected pose (7.2) and ``Σ_{k+1} = Σ_k + ΔM`` (7.3), ΔM the symmetric matrix
    of Δm1 … Δm6 (``scaling='linear'``; ``'compounded'``: see the module docstring). At a SLAM
    update (:meth:`reset`) the pose is taken from SLAM and Σ := 0. When the IMU is not
    initialised the model does not apply: the EKF increments pass through uncorrected and Σ does
    not grow (``applied`` is False).

    (7.2) writes the correction as a subtraction of Δe from the new pose. The model's error is
    the error of the motion since the last update seen from the current pose (e = p(T_L⁻¹ T_O),
    4.54, after d0 driven), so the accumulated mean error ``ē = Σ Δe`` since the update is removed
    in the robot's current frame: ``T* = T*_update · (T_update⁻¹ T_{k+1}) · se2(ē)⁻¹``, T the EKF
    poses. After a leg of d0 from an update this removes exactly the model's mean error µe,
    whatever the shape of the path; from the null pose it is (7.2) to first order. (Correcting each
    increment in its own frame instead would rotate the corrections along an arc: on the thesis's
    arcs, which turn by up to 1.2 rad, it would miss µe by centimetres.)

    A physical model (:mod:`jou_lib.models.physical`) corrects each increment for the odometry's scale
    error and heading drift instead, ``δ* = se2(δx/(1 + ε), δy/(1 + ε), δθ − η Δd/(1 + ε))``,
    which is its physics; it returns the robot's (base) pose, not the reference frame's. Its
    distance-independent (readout) variance R enters once after each update, with the first motion
    (compounded: Σ = R + compounded Q; linear: the whole Σ(d0) scaled by Δd/d0, as (4.68)).
    """

    def __init__(
        self, model: QuadraticModel, pose: ArrayLike = (0.0, 0.0, 0.0), scaling: str = "linear", project_psd: bool = False
    ) -> None:
        if scaling not in SCALINGS:
            raise ValueError(f"scaling must be one of {SCALINGS}, got {scaling!r}")
        self.model = model
        self.scaling = scaling
        self.project_psd = project_psd  # clip a non-PSD covariance increment (linear scaling) to PSD
        self.n_projected = 0
        self.physics = getattr(model, "params", None)
        self._Q, self._R = (self.physics.Q, self.physics.R) if self.physics is not None else (None, None)  # made once
        self._cache: dict = {}
        self.reset(pose)

    def reset(self, pose: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """A SLAM update: take its pose [x, y, θ] as the origin, Σ := 0 (§7)."""
        self._anchor = tuple(float(v) for v in np.asarray(pose, dtype=float))
        self._corr = self._anchor  # physical model: the corrected pose, composed step by step
        self._sum_e = [0.0, 0.0, 0.0]  # quadratic model: ē since the update
        self.cov = np.zeros((3, 3))
        self._ekf_anchor = None  # the next EKF pose only re-anchors
        self._ekf = None
        self._passed = (0.0, 0.0, 0.0)  # quadratic model: the motion since the update
        self._fresh = True  # physical model: no motion since the update yet

    @property
    def pose(self) -> NDArray[np.float64]:
        """The corrected pose p* = [x, y, θ] (θ in (−π, π])."""
        if self.physics is not None:
            q = self._corr
        else:
            q = _compose(_compose(self._anchor, self._passed), _inverse(tuple(self._sum_e)))
        return np.array([q[0], q[1], _wrap(q[2])])

    def _key(self, kind: str, vx: float, vtheta: float) -> tuple:
        """A cache key: the side, the model's variable and the path's curvature (all a step depends on)."""
        if getattr(self.model, "variable", "vtheta") == "curvature":  # QuadraticModel.argument, per message
            x = _curvature_of(vx, vtheta)
        else:
            x = float(vtheta)
        return (kind, vx >= 0, x, _curvature_of(vx if vx != 0 else 1.0, vtheta))

    def _per_metre(self, vx: float, vtheta: float):
        """The model's nine components per metre at (vx, vθ), cached: (mean (3,), Σ per m (3, 3), projected)."""
        key = self._key("m", vx, vtheta)
        hit = self._cache.get(key)
        if hit is None:
            y = contribution(self.model, vx, vtheta, 1.0) if isinstance(self.model, QuadraticModel) else (
                _evaluate(self.model, vx, vtheta) / self.model.d0)  # fmt: skip
            S = vec_to_cov(y[3:])
            fixed = nearest_psd(S)
            projected = not np.allclose(fixed, S, rtol=0, atol=0)
            hit = (y[:3].copy(), fixed if self.project_psd else S, projected)
            self._cache[key] = hit
        return hit

    def step(self, ekf_pose: ArrayLike, vx: float, vtheta: float, imu_ok: bool = True) -> StepResult:
        """Feed one EKF pose [x, y, θ] with the commanded velocities (from /cmd_vel)."""
        applied, dd = self.advance(ekf_pose, vx, vtheta, imu_ok)
        return StepResult(self.pose, self.cov.copy(), applied, dd)

    def advance(self, ekf_pose: ArrayLike, vx: float, vtheta: float, imu_ok: bool = True) -> tuple[bool, float]:
        """:meth:`step` without its result: whether the model applied and the distance (m); the state
        (:attr:`pose`, :attr:`cov`) is read when wanted, e.g. at a leg's checkpoints only."""
        new = tuple(np.asarray(ekf_pose, dtype=float).tolist())
        if self._ekf is None:
            self._ekf = self._ekf_anchor = new
            return False, 0.0
        delta = _compose(_inverse(self._ekf), new)
        delta = (delta[0], delta[1], _wrap(delta[2]))
        self._ekf = new
        self._passed = _compose(self._passed, delta)
        dd = math.hypot(delta[0], delta[1])  # (7.1): the rotation does not change the norm
        if not imu_ok:
            self._corr = _compose(self._corr, delta)  # pass through: the uncorrected increment
            return False, dd
        if self.physics is not None:
            self._step_physical(delta, dd, vx, vtheta)
            return True, dd
        mean, S, projected = self._per_metre(vx, vtheta)  # (4.68) per metre
        for j in range(3):
            self._sum_e[j] += mean[j] * dd  # (7.2), the accumulated mean error
        if self.scaling == "linear":
            self.cov = self.cov + S * dd  # (7.3)
            self.n_projected += int(projected and self.project_psd and dd > 0)
        else:
            key = self._key("q", vx, vtheta)
            if key not in self._cache:
                self._cache[key] = per_metre_noise(self.model, vx, vtheta)
            self._compound(delta, self._cache[key] * dd)
        return True, dd

    def _compound(self, step, Q: NDArray[np.float64]) -> None:
        """Σ := Ad(δ⁻¹) Σ Ad(δ⁻¹)ᵀ + Q (δ = (x, y, θ) the increment)."""
        tx, ty, th = _inverse(step)
        c, s = math.cos(th), math.sin(th)
        J = np.array([[c, -s, ty], [s, c, -tx], [0.0, 0.0, 1.0]])
        C = J @ self.cov @ J.T + Q
        self.cov = (C + C.T) / 2

    def _step_physical(self, delta, dd, vx, vtheta) -> None:
        """A physical model: undo the scale error and the heading drift of the increment."""
        from .physical import predict_cov

        pm, Q, R = self.physics, self._Q, self._R
        k = 1.0 + pm.scale
        d_true = dd / k
        step = (delta[0] / k, delta[1] / k, delta[2] - pm.drift * d_true)
        self._corr = _compose(self._corr, step)
        if self.scaling == "compounded":
            if self._fresh and d_true > 0:  # the distance-independent (readout) part, once per update
                self.cov = self.cov + R
                self._fresh = False
            self._compound(step, Q * d_true)
        else:  # linear in the distance: the model's whole covariance over d0 times Δd/d0 (4.68)
            key = ("lin", vx >= 0, _curvature_of(vx if vx != 0 else 1.0, vtheta))  # Σ(d0) depends on the arc only
            if key not in self._cache:
                self._cache[key] = predict_cov(pm, vx if vx != 0 else 1.0, vtheta, self.model.d0) / self.model.d0
            self.cov = self.cov + self._cache[key] * d_true
