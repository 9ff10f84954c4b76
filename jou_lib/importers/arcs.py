"""Dead reckoning from per-step distance and heading increments, exact for arcs of constant curvature.

Shared by the importers whose logs give increments (wheel ticks, a lawn mower's ``DR`` table).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["integrate_arcs"]


def integrate_arcs(
    ds: ArrayLike, dtheta: ArrayLike, initial_pose: ArrayLike = (0.0, 0.0, 0.0)
) -> NDArray[np.float64]:
    """Poses from per-interval arcs of constant curvature (the SE(2) exponential of each step).

    Within an interval the wheels turn at constant rates, so the base drives an arc: in the frame
    of the interval's start the step is ``(Δs · sin Δθ / Δθ, Δs · (1 − cos Δθ) / Δθ, Δθ)``, computed
    with :func:`numpy.sinc` so that a straight step (Δθ = 0) needs no special case. Exact for a
    motion whose curvature is constant within each interval.

    Parameters
    ----------
    ds, dtheta : arrays, shape (m,)
        Distance (m) and heading change (rad) per interval.
    initial_pose : (3,)
        ``[x, y, θ]`` of the first sample.

    Returns
    -------
    pose : ndarray, shape (m + 1, 3)
        ``[x, y, θ]``, θ continuous (not wrapped).
    """
    ds = np.asarray(ds, dtype=float)
    dth = np.asarray(dtheta, dtype=float)
    x0, y0, th0 = (float(v) for v in np.asarray(initial_pose, dtype=float))
    th = th0 + np.concatenate([[0.0], np.cumsum(dth)])
    fx = ds * np.sinc(dth / math.pi)  # Δs sin(Δθ)/Δθ
    fy = ds * 0.5 * dth * np.sinc(dth / (2.0 * math.pi)) ** 2  # Δs (1 − cos Δθ)/Δθ
    c, s = np.cos(th[:-1]), np.sin(th[:-1])
    x = x0 + np.concatenate([[0.0], np.cumsum(c * fx - s * fy)])
    y = y0 + np.concatenate([[0.0], np.cumsum(s * fx + c * fy)])
    return np.stack([x, y, th], axis=-1)
