"""Drawing the errors: each leg's error of the filtered odometry and the encoder's own error, per
segment of the plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ...core.detlinalg import eigh as _det_eigh
from ...core.detlinalg import matmul
from ...core.geometry import compose, p, se2
from .parameters import (
    ACCEL_M_S2, OUTLIER_SIGMAS, STANDSTILL_S, STEERING_BIAS_RAD_S, _ENC_SCALE, _ENC_SCALE_SD, _ENC_THETA_SD,
    _ENC_TURN, _ENC_Y_SD_PER_M,
)  # fmt: skip
from .plan import _Direction, _Segment


# --- drawing the errors ----------------------------------------------------------------------


def _cov_sqrt(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """A square root L (L Lᵀ = Σ) of the nearest positive semi-definite matrix (eigenvalues ≥ 0).

    ``L = V √Λ`` from :func:`jou_lib.core.detlinalg.eigh` (the same bits on every machine); each
    eigenvector's sign, a discrete choice, is LAPACK's (``numpy.linalg.eigh``, the same on every
    machine), so a seed draws the errors it drew before the decomposition was made machine-independent.
    """
    S = (np.asarray(cov, dtype=float) + np.asarray(cov, dtype=float).T) / 2
    lam, V = _det_eigh(S)
    V = V * np.where(np.sum(V * np.linalg.eigh(S)[1], axis=0) < 0, -1.0, 1.0)
    return V * np.sqrt(np.clip(lam, 0.0, None))


@dataclass
class _Legs:
    """Per-leg arrays of one segment or bag (K legs, alternating forward and backward)."""

    vx: NDArray[np.float64]
    vtheta: NDArray[np.float64]
    d: NDArray[np.float64]
    e: NDArray[np.float64]  # (K, 3) the drawn error of the filtered odometry
    delta: NDArray[np.float64]  # (K, 3) the encoder's own error (raw = filtered ∘ se2(delta))
    is_outlier: NDArray[np.bool_]
    loop: NDArray[np.int64]  # 1-based loop number within the trajectory
    imu_ok: bool

    def take(self, sl: slice) -> _Legs:
        return _Legs(
            self.vx[sl], self.vtheta[sl], self.d[sl], self.e[sl], self.delta[sl],
            self.is_outlier[sl], self.loop[sl], self.imu_ok,
        )  # fmt: skip


def _draw_direction(rng: np.random.Generator, dist: _Direction, n: int):
    e = dist.mean + matmul(rng.standard_normal((n, 3)), _cov_sqrt(dist.cov).T)
    out = np.zeros(n, dtype=bool)
    k = min(dist.n_outliers, n)
    if k:
        idx = rng.choice(n, size=k, replace=False)
        sign = rng.choice(np.array([-1.0, 1.0]), size=k)
        sd = math.sqrt(max(dist.cov[1, 1], 0.0)) or 1e-3
        e[idx, 1] += sign * OUTLIER_SIGMAS * sd
        out[idx] = True
    turn = (dist.vtheta + STEERING_BIAS_RAD_S) * dist.d / abs(dist.vx)  # true heading change
    z = rng.standard_normal((n, 3))
    delta = np.column_stack(
        [
            math.copysign(1.0, dist.vx) * dist.d * (_ENC_SCALE + _ENC_SCALE_SD * z[:, 0]),
            _ENC_Y_SD_PER_M * dist.d * z[:, 1],
            _ENC_TURN * turn + _ENC_THETA_SD * z[:, 2],
        ]
    )
    return e, delta, out


def _draw_segment(rng: np.random.Generator, seg: _Segment, first_loop: int) -> _Legs:
    n = seg.loops
    ef, df, of = _draw_direction(rng, seg.forward, n)
    eb, db, ob = _draw_direction(rng, seg.backward, n)
    K = 2 * n

    def inter(a, b):
        out = np.empty((K,) + a.shape[1:], dtype=a.dtype)
        out[0::2], out[1::2] = a, b
        return out

    e, delta = inter(ef, eb), inter(df, db)
    if seg.encoder_in_error:  # IMU not initialised: the filtered odometry is the raw one
        e = p(compose(se2(e[:, 0], e[:, 1], e[:, 2]), se2(delta[:, 0], delta[:, 1], delta[:, 2])))
    return _Legs(
        vx=inter(np.full(n, seg.forward.vx), np.full(n, seg.backward.vx)),
        vtheta=inter(np.full(n, seg.forward.vtheta), np.full(n, seg.backward.vtheta)),
        d=inter(np.full(n, seg.forward.d), np.full(n, seg.backward.d)),
        e=e,
        delta=delta,
        is_outlier=inter(of, ob),
        loop=np.repeat(np.arange(first_loop, first_loop + n, dtype=np.int64), 2),
        imu_ok=seg.imu_ok,
    )


def _duration_s(legs: _Legs) -> float:
    vmax = np.abs(legs.vx)
    t_acc = vmax / ACCEL_M_S2
    short = legs.d < vmax * t_acc
    t_move = np.where(short, 2 * np.sqrt(legs.d / ACCEL_M_S2), 2 * t_acc + (legs.d - vmax * t_acc) / vmax)
    return float(STANDSTILL_S + np.sum(t_move + STANDSTILL_S))
