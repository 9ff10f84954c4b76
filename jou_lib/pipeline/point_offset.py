"""``point_in_base: auto``: where a position reference's point (a GNSS antenna, a prism) sits in
base_link, from its track against the odometry.

A point ahead of the axle moves sideways when the robot turns, one beside it moves along: over a
stretch of path in which the robot turns, the point's track differs from base_link's by the lever
``R(θ) p``. The model, over windows ``w`` of path (each with its own rotation ``φ_w`` and
translation ``t_w`` of the odometry's frame into the reference's, which the odometry's drift moves
slowly): ``r_i = R(φ_w) (q_i + R(θ_i) p) + t_w``, with ``q_i, θ_i`` base_link by the odometry and
``r_i`` the reference's point at the same instant. Given ``p`` each window's rotation is a rigid fit
(:func:`jou_lib.core.heading.windowed_rotation`'s); given the rotations ``p`` is linear least
squares; the two alternate to convergence. The precision of ``p`` is the least-squares one with the
residual scatter; a component whose 1σ exceeds the limit the legs allow (the caller's) is
undetermined. Straight runs fix nothing; turns both ways fix both components.

Pure numpy on arrays; no I/O.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["PointOffset", "solve_point_in_base"]

class PointOffset(NamedTuple):
    """The point's estimate in base_link: ``x``, ``y`` (m), their 1σ ``sd_x``, ``sd_y`` (inf where
    the motion gives no information), the residual scatter ``sigma_m`` (1σ per axis) and the
    number of windows ``windows`` that carried information."""

    x: float
    y: float
    sd_x: float
    sd_y: float
    sigma_m: float
    windows: int


def _residuals(p: NDArray[np.float64], odo: NDArray[np.float64], ref_c: NDArray[np.float64], win: NDArray[np.int64],
               n_win: int) -> NDArray[np.float64]:
    """The residuals ``r' − R(φ_w) a'`` (centred per window) with each window's best rotation for the point ``p``."""
    c, s = np.cos(odo[:, 2]), np.sin(odo[:, 2])
    a = np.column_stack([odo[:, 0] + c * p[0] - s * p[1], odo[:, 1] + s * p[0] + c * p[1]])
    count = np.bincount(win, minlength=n_win)
    a = a - np.column_stack([np.bincount(win, a[:, k], n_win) / count for k in range(2)])[win]
    dot = np.bincount(win, a[:, 0] * ref_c[:, 0] + a[:, 1] * ref_c[:, 1], n_win)
    cross = np.bincount(win, a[:, 0] * ref_c[:, 1] - a[:, 1] * ref_c[:, 0], n_win)
    phi = np.arctan2(cross, dot)[win]
    cp, sp = np.cos(phi), np.sin(phi)
    return np.concatenate([ref_c[:, 0] - (cp * a[:, 0] - sp * a[:, 1]), ref_c[:, 1] - (sp * a[:, 0] + cp * a[:, 1])])


def solve_point_in_base(
    windows: list[tuple[NDArray[np.float64], NDArray[np.float64]]],
) -> PointOffset:
    """The point ``p`` (module docstring) from windows ``(odo_pose (k, 3) [x, y, θ], ref_xy (k, 2))``.

    Each window is one stretch of path, its odometry poses and reference points at the same instants
    (a window of fewer than 3 samples is ignored). The rotations are projected out (each is the closed-form
    best for a given point: variable projection, Golub & Pereyra 1973), and the point is the
    least-squares solution of what is left (:func:`scipy.optimize.least_squares`); its covariance is
    the reduced problem's ``σ² (JᵀJ)⁻¹``."""
    from scipy.optimize import least_squares

    wins = [(np.asarray(o, float), np.asarray(r, float)) for o, r in windows if len(o) >= 3]
    informative = sum(1 for odo, _ in wins if np.ptp(odo[:, 2]) > 0.05)
    if not wins:
        return PointOffset(0.0, 0.0, np.inf, np.inf, np.nan, 0)
    odo = np.concatenate([o for o, _ in wins])
    ref_c = np.concatenate([r - r.mean(0) for _, r in wins])
    win = np.concatenate([np.full(len(o), k) for k, (o, _) in enumerate(wins)])
    fit = least_squares(_residuals, np.zeros(2), args=(odo, ref_c, win, len(wins)), method="lm", x_scale=0.1)
    dof = 2 * len(odo) - 3 * len(wins) - 2
    sigma = float(np.sqrt(np.sum(fit.fun**2) / max(dof, 1)))
    H = fit.jac.T @ fit.jac
    if not np.all(np.isfinite(H)) or np.linalg.cond(H) > 1e12:
        return PointOffset(0.0, 0.0, np.inf, np.inf, sigma, informative)
    sd = np.sqrt(np.clip(np.diag(np.linalg.inv(H)), 0.0, None)) * sigma
    return PointOffset(float(fit.x[0]), float(fit.x[1]), float(sd[0]), float(sd[1]), sigma, informative)
