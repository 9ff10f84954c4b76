"""Statistics of leg errors per group (eqs. 4.55–4.56) and the ``STATS.csv`` file (SPEC §4).

A *group* is one (trajectory, vx, vθ, IMU state): the legs driven with the same commanded
velocities and the same IMU initialisation. Its statistics are the mean error vector µe and
the centred covariance Σe of the leg errors ``e = [e_x, e_y, e_θ]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .detlinalg import matmul


__all__ = [
    "COV_KEYS",
    "GroupStats",
    "mean_and_covariance",
    "cov_to_vec",
    "vec_to_cov",
]

#: The six distinct entries of Σ in the order m1 … m6 of eq. (4.59).
COV_KEYS = ("c_xx", "c_xy", "c_xtheta", "c_yy", "c_ytheta", "c_thetatheta")


@dataclass(frozen=True)
class GroupStats:
    """One row of ``STATS.csv``: the statistics of one group of legs. SI units throughout."""

    trajectory: str
    vx: float  # m/s, commanded
    vtheta: float  # rad/s, commanded
    imu_ok: bool
    n: int  # legs used
    n_outliers: int  # legs removed as outliers
    d0: float  # m, leg length
    e_x: float  # m
    e_y: float  # m
    e_theta: float  # rad
    c_xx: float  # m²
    c_xy: float  # m²
    c_xtheta: float  # m·rad
    c_yy: float  # m²
    c_ytheta: float  # m·rad
    c_thetatheta: float  # rad²
    source: str = ""

    @property
    def mean(self) -> NDArray[np.float64]:
        """µe = [e_x, e_y, e_θ]."""
        return np.array([self.e_x, self.e_y, self.e_theta])

    @property
    def cov(self) -> NDArray[np.float64]:
        """Σe as a symmetric 3 × 3 matrix, eq. (4.59)."""
        return vec_to_cov([getattr(self, k) for k in COV_KEYS])

    @property
    def b_row(self) -> NDArray[np.float64]:
        """The row ``r_B(µe, Σe) = [e_x e_y e_θ m1 … m6]`` of eq. (4.61)."""
        return np.concatenate([self.mean, [getattr(self, k) for k in COV_KEYS]])


def mean_and_covariance(errors: ArrayLike, ddof: int = 1) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean error vector and centred covariance of a group of legs, eqs. (4.55)–(4.56).

    (4.56) is printed as the uncentred product ``(1/n) Σ eᵀe``; the thesis's published values
    (Σ ≈ 1e-5 with means ≈ 5e-2) can only be centred covariances, so the centred one is
    computed: ``Σe = 1/(n − ddof) Σ (e − µe)(e − µe)ᵀ``. The default ``ddof=1`` is the unbiased
    sample covariance (as ``numpy.cov``); ``ddof=0`` gives the 1/n normalisation of (4.56).

    Parameters
    ----------
    errors : array, shape (n, 3) or (n, 2)
        Leg errors ``[e_x, e_y, e_θ]`` (m, m, rad), or ``[e_x, e_y]`` where the heading is not observed.

    Returns
    -------
    mu : ndarray, shape (3,) (or (2,))
    sigma : ndarray, shape (3, 3) (or (2, 2))
    """
    e = np.asarray(errors, dtype=float)
    if e.ndim != 2 or e.shape[1] not in (2, 3):
        raise ValueError(f"errors must have shape (n, 3) or (n, 2), got {e.shape}")
    n = e.shape[0]
    if n - ddof < 1:
        raise ValueError(f"{n} legs are too few for a covariance (need at least {ddof + 1})")
    mu = e.mean(axis=0)  # (4.55)
    d = e - mu
    return mu, matmul(d.T, d) / (n - ddof)  # (4.56), centred; summed leg by leg (detlinalg), not by BLAS


def cov_to_vec(sigma: ArrayLike) -> NDArray[np.float64]:
    """Upper triangle ``[m1 … m6]`` of a symmetric 3 × 3 matrix, eq. (4.59); works on stacks."""
    S = np.asarray(sigma, dtype=float)
    i, j = np.triu_indices(3)
    return S[..., i, j]


def vec_to_cov(m: ArrayLike) -> NDArray[np.float64]:
    """Symmetric 3 × 3 matrix from ``[m1 … m6]``, eq. (4.59); works on stacks (..., 6)."""
    m = np.asarray(m, dtype=float)
    S = np.empty(m.shape[:-1] + (3, 3))
    i, j = np.triu_indices(3)
    S[..., i, j] = m
    S[..., j, i] = m
    return S
