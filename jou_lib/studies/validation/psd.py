"""A valid covariance everywhere: the quadratic model's Σ(vθ) checked over a range and at the measured
vθ, and a fit of a Cholesky factor, PSD by construction.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from ...models.accumulator import nearest_psd
from ...models.quadratic import SIDES, fit_quadratic
from ...core.statistics import GroupStats, cov_to_vec, vec_to_cov
from ._common import _side_groups
from .intervals import sampling_variances

__all__ = ["psd_check", "psd_at_points", "CholeskySideFit", "CholeskyModel", "fit_cholesky_model"]


# --- 3. a valid covariance everywhere ----------------------------------------------------------


def psd_check(model, vtheta_range: tuple[float, float] = (-0.3, 0.3), n: int = 601) -> pd.DataFrame:
    """Is the model's Σ(vθ) positive semi-definite over a vθ range? One row per side.

    Columns: side, min_eigenvalue (its smallest over the range, SI units per d0), at_vtheta,
    non_psd_fraction (of the grid), non_psd (the vθ intervals where it is not, as text).
    """
    v = np.linspace(*vtheta_range, n)
    rows = []
    for side in SIDES:
        fit = getattr(model, side)
        y = fit.evaluate(v)
        w = np.linalg.eigvalsh(vec_to_cov(y[:, 3:]))[:, 0]
        bad = w < 0
        spans, start = [], None
        for k, b in enumerate(np.r_[bad, False]):
            if b and start is None:
                start = k
            if not b and start is not None:
                spans.append(f"[{v[start]:+.3f}, {v[k - 1]:+.3f}]")
                start = None
        i = int(np.argmin(w))
        rows.append({"side": side, "min_eigenvalue": float(w[i]), "at_vtheta": float(v[i]),
                     "non_psd_fraction": float(bad.mean()), "non_psd": ", ".join(spans) or "none"})  # fmt: skip
    return pd.DataFrame(rows)


def psd_at_points(model, groups: Sequence[GroupStats]) -> pd.DataFrame:
    """The model's covariance at the measured vθ: one row per IMU-initialised group's (side, vθ)
    with the variances c_xx, c_yy, c_θθ (SI per d0), the smallest eigenvalue, and whether Σ is PSD
    there. A negative variance at a vθ that was measured is a misfit of the data, not an artefact of
    extrapolation."""
    rows = []
    for side in SIDES:
        fit = getattr(model, side)
        for g in sorted(_side_groups(groups, side), key=lambda g: g.vtheta):
            y = np.asarray(fit.evaluate(g.vtheta), dtype=float)
            S = vec_to_cov(y[3:])
            w = float(np.linalg.eigvalsh(S)[0])
            rows.append({"side": side, "vtheta": g.vtheta, "c_xx": S[0, 0], "c_yy": S[1, 1], "c_thetatheta": S[2, 2],
                         "min_eigenvalue": w, "psd": w >= 0})  # fmt: skip
    return pd.DataFrame(rows)


_TRIL = ((0, 0), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2))


def _L_of(coef: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Lower-triangular factors (…, 3, 3) from coefficients (3, 6) of the entries, quadratic in vθ."""
    vals = np.stack([v**2, v, np.ones_like(v)], axis=-1) @ coef  # (…, 6)
    L = np.zeros(np.shape(v) + (3, 3))
    for k, (i, j) in enumerate(_TRIL):
        L[..., i, j] = vals[..., k]
    return L


@dataclass(frozen=True)
class CholeskySideFit:
    """One side of a Cholesky-factor model: mean coefficients (3 × 3, as the thesis's) and the
    coefficients (3 × 6) of L's entries l11 l21 l22 l31 l32 l33, each quadratic in vθ; Σ = L Lᵀ."""

    mean_coefficients: NDArray[np.float64]
    chol_coefficients: NDArray[np.float64]
    vtheta: tuple[float, ...] = ()

    def evaluate(self, vtheta: ArrayLike) -> NDArray[np.float64]:
        """The nine components per d0 at vθ, as :meth:`jou_lib.models.quadratic.SideFit.evaluate`."""
        v = np.asarray(vtheta, dtype=float)
        mean = np.stack([v**2, v, np.ones_like(v)], axis=-1) @ self.mean_coefficients
        L = _L_of(self.chol_coefficients, v)
        return np.concatenate([mean, cov_to_vec(L @ np.swapaxes(L, -1, -2))], axis=-1)

    def mean_cov(self, vtheta: float):
        y = self.evaluate(vtheta)
        return y[..., :3], vec_to_cov(y[..., 3:])


@dataclass(frozen=True)
class CholeskyModel:
    """A quadratic-mean model whose covariance ``L(vθ) L(vθ)ᵀ`` is PSD for every vθ."""

    d0: float
    forward: CholeskySideFit
    backward: CholeskySideFit

    def side(self, vx: float) -> CholeskySideFit:
        return self.forward if vx >= 0 else self.backward


def fit_cholesky_model(groups: Sequence[GroupStats]) -> CholeskyModel:
    """Fit Σ(vθ) = L(vθ) L(vθ)ᵀ, L lower-triangular with entries quadratic in vθ, per side.

    The means are fitted as the thesis does (4.58). The 18 coefficients of L minimise the squared
    differences to the group covariances, each entry weighted by its Wishart standard deviation
    (``scipy.optimize.least_squares``, started from the quadratic fit of the groups' Cholesky
    factors). PSD for every vθ by construction.
    """
    sides = {}
    d0 = None
    for side in SIDES:
        used = _side_groups(groups, side)
        d0 = used[0].d0
        v = np.array([g.vtheta for g in used])
        Xm, _ = fit_quadratic(v, np.array([g.mean for g in used]))
        S = np.array([cov_to_vec(g.cov) for g in used])
        sd = np.array([np.sqrt(sampling_variances(g)[3:]) for g in used])
        L0 = np.array([np.linalg.cholesky(nearest_psd(g.cov) + 1e-15 * np.eye(3)) for g in used])
        start, _ = fit_quadratic(v, np.array([[L[i, j] for i, j in _TRIL] for L in L0]))

        def residual(x):
            L = _L_of(x.reshape(3, 6), v)
            return ((cov_to_vec(L @ np.swapaxes(L, -1, -2)) - S) / sd).reshape(-1)

        sol = least_squares(residual, start.reshape(-1), x_scale=np.abs(start.reshape(-1)) + 1e-4)
        sides[side] = CholeskySideFit(Xm, sol.x.reshape(3, 6), tuple(float(x) for x in v))
    return CholeskyModel(d0=d0, **sides)
