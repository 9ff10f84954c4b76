"""The thesis's proposal for a SLAM front end (§7, eqs. 7.1–7.3): between two SLAM updates,
correct each new EKF pose by the model's mean-error contribution and grow the covariance by
its covariance contribution; gate it all on whether the IMU was initialised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .geometry import p, se2, se2_inv
from .model import QuadraticModel, contribution
from .statistics import vec_to_cov

__all__ = ["IMU_MIN_DISTANCE_M", "IMU_MIN_DIFFERENCE_M", "imu_initialised", "StepResult", "UncertaintyAccumulator"]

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


@dataclass(frozen=True)
class StepResult:
    """One accumulator step: the corrected pose [x, y, θ], its covariance, and whether applied."""

    pose: NDArray[np.float64]
    cov: NDArray[np.float64]
    applied: bool
    distance: float


class UncertaintyAccumulator:
    """Accumulate the model's mean-error correction and covariance between SLAM updates (§7).

    For each new EKF pose ``p_{k+1}``: the driven distance ``Δd = ‖(x, y)_{k+1} − (x, y)_k‖``
    (7.1); the contribution ``Δ = [Δe, Δm]`` of the model for the commanded (vx, vθ) over Δd
    (4.68); the corrected pose (7.2) and ``Σ_{k+1} = Σ_k + ΔM`` (7.3), ΔM the symmetric matrix
    of Δm1 … Δm6. At a SLAM update (:meth:`reset`) the pose is taken from SLAM and Σ := 0.
    When the IMU is not initialised the model does not apply: the EKF increments pass through
    uncorrected and Σ does not grow (``applied`` is False).

    (7.2) writes the correction as a subtraction of Δe from the new pose. The model's error is
    defined in the robot's frame (e = p(T_L⁻¹ T_O), 4.54), so the increment is corrected in the
    robot frame: ``T*_{k+1} = T*_k · δ_k · se2(Δe)⁻¹`` with ``δ_k = T_k⁻¹ T_{k+1}`` the EKF
    increment. From the null pose this is (7.2) to first order; along a path the corrections
    accumulate, as "the gradually corrected pose p*_n" of §7 requires.
    """

    def __init__(self, model: QuadraticModel, pose: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        self.model = model
        self._T_ekf: NDArray[np.float64] | None = None
        self.reset(pose)

    def reset(self, pose: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """A SLAM update: take its pose [x, y, θ] as the origin, Σ := 0 (§7)."""
        self._T_corr = se2(*np.asarray(pose, dtype=float))
        self.cov = np.zeros((3, 3))
        self._T_ekf = None  # the next EKF pose only re-anchors

    @property
    def pose(self) -> NDArray[np.float64]:
        """The corrected pose p* = [x, y, θ]."""
        return p(self._T_corr)

    def step(self, ekf_pose: ArrayLike, vx: float, vtheta: float, imu_ok: bool = True) -> StepResult:
        """Feed one EKF pose [x, y, θ] with the commanded velocities (from /cmd_vel)."""
        T_new = se2(*np.asarray(ekf_pose, dtype=float))
        if self._T_ekf is None:
            self._T_ekf = T_new
            return StepResult(self.pose, self.cov.copy(), False, 0.0)
        delta = se2_inv(self._T_ekf) @ T_new
        self._T_ekf = T_new
        dd = float(np.hypot(delta[0, 2], delta[1, 2]))  # (7.1): the rotation does not change the norm
        if not imu_ok:
            self._T_corr = self._T_corr @ delta
            return StepResult(self.pose, self.cov.copy(), False, dd)
        c = contribution(self.model, vx, vtheta, dd)  # (4.68)
        self._T_corr = self._T_corr @ delta @ se2_inv(se2(*c[:3]))  # (7.2), in the robot frame
        self.cov = self.cov + vec_to_cov(c[3:])  # (7.3)
        return StepResult(self.pose, self.cov.copy(), True, dd)
