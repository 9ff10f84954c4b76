"""Pure geometry of the thesis's method: SE(2) transforms, poses from retroreflector triplets,
the relative error of a leg, and the rigid alignment of two point sets.

Conventions: lengths in m, angles in rad, ``T_A_B`` is the pose of frame B in frame A
(a 3 × 3 homogeneous matrix in SE(2), or 4 × 4 in SE(3)). Functions accept a single
transform or a stack ``(..., 3, 3)`` where that is natural. No I/O and no plotting here.

Products, inverses and the alignment's SVD use :mod:`jou_lib.core.detlinalg` rather than BLAS/LAPACK:
the simulators build their bags from these functions, and so write the same bytes on every machine.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .detlinalg import det, matmul, svd

__all__ = [
    "MAX_POSITION_M",
    "QUATERNION_TOLERANCE",
    "unit_quaternions",
    "se2",
    "compose",
    "p",
    "se2_inv",
    "wrap_angle",
    "pose_from_triplet",
    "relative_error",
    "align_points",
    "se3",
    "se3_inv",
    "transform_points",
    "guidance_calibration",
    "estimate_reflectors",
    "yaw_from_quaternion",
    "quaternion_from_yaw",
    "triplet_problem",
    "layout_mismatch",
    "pair_distances",
    "HeadingChanges",
]


def se2(x: ArrayLike, y: ArrayLike, theta: ArrayLike) -> NDArray[np.float64]:
    """Homogeneous 2-D transform of a planar pose, eqs. (4.45)–(4.48).

    Parameters
    ----------
    x, y : float or array, m
    theta : float or array, rad

    Returns
    -------
    T : ndarray, shape (..., 3, 3)
        ``[[cos θ, −sin θ, x], [sin θ, cos θ, y], [0, 0, 1]]``.

    Examples
    --------
    >>> se2(1.0, 2.0, 0.0)[:2, 2]
    array([1., 2.])
    """
    x, y, theta = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, y, theta)))
    c, s = np.cos(theta), np.sin(theta)
    T = np.zeros(x.shape + (3, 3))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 2] = c, -s, x
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2] = s, c, y
    T[..., 2, 2] = 1.0
    return T


def compose(*T: ArrayLike) -> NDArray[np.float64]:
    """The product ``T1 T2 … Tn`` of transforms (or stacks, broadcast), left to right, as ``@`` but by
    :func:`jou_lib.core.detlinalg.matmul`: the same bits on every machine."""
    if not T:
        raise ValueError("compose: at least one transform")
    out = np.asarray(T[0], dtype=float)
    for t in T[1:]:
        out = matmul(out, t)
    return out


def p(T: ArrayLike) -> NDArray[np.float64]:
    """Planar pose ``[x, y, θ]`` of a homogeneous 2-D transform, eq. (4.52).

    ``θ = arctan2(T21, T11)`` lies in (−π, π].

    Parameters
    ----------
    T : array, shape (..., 3, 3)

    Returns
    -------
    pose : ndarray, shape (..., 3)
    """
    T = np.asarray(T, dtype=float)
    return np.stack([T[..., 0, 2], T[..., 1, 2], np.arctan2(T[..., 1, 0], T[..., 0, 0])], axis=-1)


def se2_inv(T: ArrayLike) -> NDArray[np.float64]:
    """Inverse of an SE(2) transform in closed form, ``[[Rᵀ, −Rᵀt], [0, 1]]``."""
    T = np.asarray(T, dtype=float)
    out = np.zeros_like(T)
    R = T[..., :2, :2]
    Rt = np.swapaxes(R, -1, -2)
    out[..., :2, :2] = Rt
    out[..., :2, 2] = -matmul(Rt, T[..., :2, 2, None])[..., 0]
    out[..., 2, 2] = 1.0
    return out


def wrap_angle(theta: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to (−π, π] (rad), via ``arctan2(sin, cos)`` as eq. (4.52) does."""
    theta = np.asarray(theta, dtype=float)
    return np.arctan2(np.sin(theta), np.cos(theta))


def pose_from_triplet(reflectors_xyz: ArrayLike) -> NDArray[np.float64]:
    """Reference pose of the robot from a measured triplet of retroreflectors, eqs. (4.47)–(4.50).

    Reflector 3's xy is the position; the xy vector from reflector 2 to reflector 1 gives the
    heading, ``θ = arctan2(y1 − y2, x1 − x2)``. z is ignored (the method is planar).

    Parameters
    ----------
    reflectors_xyz : array, shape (..., 3, 3)
        Rows are reflectors 1, 2, 3 of the triplet; columns x, y, z in the Leica frame L (m).

    Returns
    -------
    T_L_R : ndarray, shape (..., 3, 3)
        The pose of the triplet frame in L (``T_LO`` at a leg start, ``T_LF`` at its end).
    """
    r = np.asarray(reflectors_xyz, dtype=float)
    if r.shape[-2:] != (3, 3) and r.shape[-2:] != (3, 2):
        raise ValueError(f"a triplet must have shape (..., 3, 3), got {r.shape}")
    theta = np.arctan2(r[..., 0, 1] - r[..., 1, 1], r[..., 0, 0] - r[..., 1, 0])  # (4.49)/(4.50)
    return se2(r[..., 2, 0], r[..., 2, 1], theta)  # (4.47)/(4.48)


def relative_error(T_L_O: ArrayLike, T_L_F: ArrayLike, T_O_F_odom: ArrayLike) -> NDArray[np.float64]:
    """Relative error of the odometry over one leg, eqs. (4.51)–(4.54).

    The reference motion is ``T_L = T_LO⁻¹ T_LF`` (4.51); the odometry, reset to the null pose
    at the leg start, ends at ``T_O`` (its final pose); the error is ``e = p(T_L⁻¹ T_O)`` (4.54),
    i.e. the odometry's end pose seen from the reference end pose.

    Parameters
    ----------
    T_L_O, T_L_F : array, shape (..., 3, 3)
        Reference poses at the start and the end of the leg (from :func:`pose_from_triplet`).
    T_O_F_odom : array, shape (..., 3, 3)
        Final pose of the odometry relative to its pose at the leg start.

    Returns
    -------
    e : ndarray, shape (..., 3)
        ``[e_x (m), e_y (m), e_θ (rad)]``.
    """
    T_L = compose(se2_inv(T_L_O), T_L_F)  # (4.51)
    return p(compose(se2_inv(T_L), T_O_F_odom))  # (4.54)


def align_points(A: ArrayLike, B: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares rigid transform ``B ≈ R A + t`` between two point sets, eqs. (4.23)–(4.36).

    Centroids (4.30)–(4.31), cross-covariance ``H = (A − c_A)(B − c_B)ᵀ`` (4.32), its SVD
    (4.33), ``R = V Uᵀ`` (4.34) with the reflection fix of (4.35), ``t = c_B − R c_A`` (4.36).
    Written out (not scipy's ``Rotation.align_vectors``) so that each step maps to the thesis's
    equations; the tests use scipy as the oracle. The SVD is :func:`jou_lib.core.detlinalg.svd` (the same
    bits on every machine; three points give a rank-2 H, whose third singular vector it completes).

    Parameters
    ----------
    A, B : array, shape (n, d)
        Corresponding points as rows (d = 2 or 3), n ≥ d (n ≥ 3 for d = 3), not collinear.

    Returns
    -------
    R : ndarray, shape (d, d)
        A proper rotation (det R = +1).
    t : ndarray, shape (d,)
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.shape != B.shape or A.ndim != 2:
        raise ValueError(f"point sets must have equal shapes (n, d), got {A.shape} and {B.shape}")
    c_A = A.mean(axis=0)  # (4.30)
    c_B = B.mean(axis=0)  # (4.31)
    H = matmul((A - c_A).T, B - c_B)  # (4.32), points as rows here
    U, _, Vt = svd(H)  # (4.33)
    V = Vt.T
    D = np.eye(A.shape[1])
    D[-1, -1] = np.sign(det(matmul(V, U.T))) or 1.0  # (4.35): flip V's last column if reflection
    R = matmul(matmul(V, D), U.T)  # (4.34)/(4.35)
    t = c_B - matmul(R, c_A)  # (4.36)
    return R, t


def se3(R: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
    """4 × 4 homogeneous transform from a rotation matrix and a translation, eq. (4.25)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(t, dtype=float)
    return T


def se3_inv(T: ArrayLike) -> NDArray[np.float64]:
    """Inverse of a 4 × 4 rigid transform, ``[[Rᵀ, −Rᵀt], [0, 1]]``."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -matmul(Rt, T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def transform_points(T: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Apply a homogeneous transform (3 × 3 or 4 × 4, or a stack) to points as rows (..., n, d)."""
    T = np.asarray(T, dtype=float)
    P = np.asarray(points, dtype=float)
    d = T.shape[-1] - 1
    return matmul(P, np.swapaxes(T[..., :d, :d], -1, -2)) + T[..., None, :d, d]


def guidance_calibration(
    reflectors_T: ArrayLike, reflectors_L: ArrayLike, T_V_T0: ArrayLike
) -> NDArray[np.float64]:
    """Calibrate the Vive-to-Leica transform from one measured triplet, eqs. (4.37)–(4.42).

    ``T̂_LT`` aligns the reflectors' known positions in the tracker frame T with their measured
    positions in L (4.40)–(4.41) through :func:`align_points`; then ``T̂_LV = T̂_LT (T0_VT)⁻¹`` (4.42).

    Parameters
    ----------
    reflectors_T : array, shape (3, 3)
        The triplet's positions in the tracker frame T (m).
    reflectors_L : array, shape (3, 3)
        The same reflectors measured by the Leica, in L (m).
    T_V_T0 : array, shape (4, 4)
        The Vive pose of the tracker at the measurement.

    Returns
    -------
    T_L_V : ndarray, shape (4, 4)
    """
    R, t = align_points(reflectors_T, reflectors_L)
    return compose(se3(R, t), se3_inv(T_V_T0))  # (4.42)


def estimate_reflectors(T_L_V: ArrayLike, T_V_T: ArrayLike, reflectors_T: ArrayLike) -> NDArray[np.float64]:
    """Estimated reflector positions in L from a Vive pose, eqs. (4.43)–(4.44).

    ``r̂_iL = T̂_LV T_VT r_iT``. ``T_V_T`` may be a stack (..., 4, 4); returns (..., n, 3).
    """
    T_L_T = compose(T_L_V, T_V_T)  # (4.43)
    return transform_points(T_L_T, reflectors_T)  # (4.44)


def yaw_from_quaternion(qx: ArrayLike, qy: ArrayLike, qz: ArrayLike, qw: ArrayLike) -> NDArray[np.float64]:
    """Yaw (rad, about z, in (−π, π]) of unit quaternions, the ZYX convention of ROS's tf."""
    qx, qy, qz, qw = (np.asarray(q, dtype=float) for q in (qx, qy, qz, qw))
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


#: A quaternion whose norm differs from 1 by up to this is a rotation written with rounding (and is
#: normalised); beyond it, it is not a rotation (a scaled or zeroed one turns the heading).
QUATERNION_TOLERANCE = 0.01

#: A position (m) beyond this from the origin of its frame is no measurement: no place on Earth is that
#: far from any origin (UTM northings stay below 1e7 m, the Earth's centre is 6.4e6 m away). The
#: pipeline drops such a sample of a reference or an odometry (reported); an importer refuses it.
MAX_POSITION_M = 1e8


def unit_quaternions(q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Quaternions (n, 4) normalised, and the rows whose norm is off 1 by more than
    :data:`QUATERNION_TOLERANCE` (non-finite rows are neither: they stay NaN for the caller).

    >>> q, bad = unit_quaternions([[0, 0, 0, 1.001], [0, 0, 0, 2.0], [0, 0, 0, 0]])
    >>> q[0].tolist(), bad.tolist()
    ([0.0, 0.0, 0.0, 1.0], [1, 2])
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = np.linalg.norm(q, axis=1)
    finite = np.isfinite(n)
    bad = np.flatnonzero(finite & ~(np.abs(n - 1.0) <= QUATERNION_TOLERANCE))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = q / n[:, None]
    out[~finite] = np.nan
    return out, bad


def quaternion_from_yaw(yaw: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternions ``[qx, qy, qz, qw]`` (shape (..., 4)) of a rotation by yaw about z."""
    yaw = np.asarray(yaw, dtype=float)
    z = np.zeros_like(yaw)
    return np.stack([z, z, np.sin(yaw / 2), np.cos(yaw / 2)], axis=-1)


# --- reflector triplets (4.47–4.50): when a measured triplet gives a pose ---------------------

# Triplet sanity limits (m). The thesis's reflectors are 0.1–0.4 m apart and the third one lies
# ≈ 6 cm off the line through the first two (data/setups/jackal_thesis.yaml).
_MIN_SEPARATION_M = 1e-3
_MIN_OFF_LINE_M = 1e-3


def triplet_problem(r: NDArray[np.float64]) -> str | None:
    """Why a measured triplet (3 × 3, rows reflectors 1–3, m) cannot give a pose, or None if it can.

    Degenerate: a non-finite coordinate; two reflectors closer than 1 mm (in 3-D), or reflectors
    1 and 2 closer than 1 mm in xy (no heading, 4.49); the three on one line (the third within
    1 mm of the line through the other two, in 3-D: all three share one y in the robot frame,
    so they are collinear in xy by design and only the 3-D test is meaningful).
    """
    r = np.asarray(r, dtype=float)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        return "a reflector coordinate is missing or not finite"
    for i, j in ((0, 1), (0, 2), (1, 2)):
        if np.linalg.norm(r[i] - r[j], axis=-1) < _MIN_SEPARATION_M:
            return f"reflectors {i + 1} and {j + 1} coincide"
    if np.hypot(*(r[0, :2] - r[1, :2])) < _MIN_SEPARATION_M:
        return "reflectors 1 and 2 coincide in xy (no heading)"
    sides = [np.linalg.norm(r[1] - r[0], axis=-1), np.linalg.norm(r[2] - r[0], axis=-1), np.linalg.norm(r[2] - r[1], axis=-1)]
    area2 = np.linalg.norm(np.cross(r[1] - r[0], r[2] - r[0]), axis=-1)  # twice the triangle's area
    if area2 / max(sides) < _MIN_OFF_LINE_M:  # the height over the longest side
        return "the three reflectors are collinear"
    return None


def pair_distances(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """|r1 − r2|, |r1 − r3|, |r2 − r3| of triplets (..., 3, 3)."""
    return np.stack([np.linalg.norm(r[..., i, :] - r[..., j, :], axis=-1) for i, j in ((0, 1), (0, 2), (1, 2))], axis=-1)


def layout_mismatch(measured: NDArray[np.float64], layout: NDArray[np.float64]) -> float:
    """The largest difference (m) between the pairwise distances of a measured triplet and of the
    setup's layout (both 3 × 3). A rigid body keeps its distances, so a measured triplet that is
    the facing one differs only by the tracker's noise (±(14 µm + 6 µm/m), §3.2.2)."""
    return float(np.max(np.abs(pair_distances(np.asarray(measured, float)) - pair_distances(np.asarray(layout, float)))))


class HeadingChanges:
    """The heading changes along a stack of SE(2) poses (n, 3, 3) over index ranges:
    ``change(a, b)`` is ``np.unwrap(θ[a : b + 1])[-1] − θ[a]`` (θ = ``arctan2(T21, T11)``), the same bits.

    ``np.unwrap``'s per-step corrections are elementwise (each step's alone), so they are made once for
    the whole stack (on first use); a range adds those within it in order, sequentially as unwrap's
    ``cumsum`` does (its zero corrections, +0.0, change no sum and are skipped; a NaN step is kept).
    """

    def __init__(self, T: ArrayLike) -> None:
        self._T = T
        self._made = False

    def _make(self) -> None:
        T = np.asarray(self._T, dtype=float)
        self.theta = np.arctan2(T[:, 1, 0], T[:, 0, 0])
        dd = np.diff(self.theta)
        period = 2 * np.pi  # np.unwrap's defaults: period 2π, discont π (float64)
        high = period / 2
        ddmod = np.mod(dd + high, period) - high  # unwrap's mod(dd − interval_low, period) + interval_low
        np.copyto(ddmod, high, where=(ddmod == -high) & (dd > 0))
        correct = ddmod - dd
        np.copyto(correct, 0, where=abs(dd) < high)
        self._at = np.flatnonzero(correct != 0)  # NaN included
        self._value = correct[self._at].tolist()
        self._made = True

    def change(self, a: int, b: int) -> float:
        """The heading change (rad) from pose a to pose b > a along the poses between."""
        if not self._made:
            self._make()
        lo, hi = np.searchsorted(self._at, (a, b))
        total = 0.0
        for v in self._value[lo:hi]:
            total += v
        return float((self.theta[b] + total) - self.theta[a])
