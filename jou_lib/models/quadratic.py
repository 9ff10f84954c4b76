"""The quadratic velocity model of the mean error and covariance (eqs. 4.57–4.68, 6.31–6.36).
Pure math: its file, ``MODEL.yaml`` (SPEC §4), is :mod:`jou_lib.io.formats.model`.

For each sign of the commanded forward velocity vx, every component
``Y ∈ {e_x, e_y, e_θ, m1 … m6}`` of the group statistics is fitted as
``Y = a_Y vθ² + b_Y vθ + c_Y`` by least squares ``A X = B`` (4.58), with rows
``r_A = [vθ², vθ, 1]`` (4.64) and ``r_B = [e_x e_y e_θ m1 … m6]`` (4.61, 4.65). ``X`` is
3 × 9: rows a, b, c; columns in the order m1 … m6 of (4.59) (eq. 4.66 prints am5 before am4).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from ..core.detlinalg import matmul, svd
from ..errors import JouError
from ..core.statistics import COV_KEYS, GroupStats, vec_to_cov

__all__ = [
    "COMPONENTS",
    "SIDES",
    "THESIS_D0_M",
    "design_matrix",
    "fit_quadratic",
    "SideFit",
    "QuadraticModel",
    "fit_model",
    "side_of",
    "contribution",
    "coefficient_rounding_bound",
    "inputs_reproducing_fit",
    "coefficients_frame",
]

#: The nine fitted components, columns of B (4.65) and X (4.66).
COMPONENTS = ("e_x", "e_y", "e_theta") + COV_KEYS
#: The two model sides: vx ≥ 0 is ``forward``, vx < 0 is ``backward``.
SIDES = ("forward", "backward")
#: The thesis's leg length (m, §6.4.1): d0 of its published model, the default of the analyses of it.
THESIS_D0_M = 3.0


def side_of(vx: float) -> str:
    """``'forward'`` for vx ≥ 0, ``'backward'`` for vx < 0 (eq. 6.36's split)."""
    return "forward" if vx >= 0 else "backward"


def design_matrix(vtheta: ArrayLike) -> NDArray[np.float64]:
    """Matrix A of eq. (4.64): one row ``r_A(vθ) = [vθ², vθ, 1]`` per group."""
    v = np.asarray(vtheta, dtype=float).reshape(-1)
    return np.column_stack([v**2, v, np.ones_like(v)])


def fit_quadratic(vtheta: ArrayLike, B: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares quadratic fit of every column of B in vθ, eqs. (4.58), (4.66), (4.67).

    Parameters
    ----------
    vtheta : array, shape (N,)
        Commanded angular velocities of the N groups (rad/s); at least 3 distinct values.
    B : array, shape (N, k)
        One row per group, e.g. ``r_B`` of (4.61).

    Returns
    -------
    X : ndarray, shape (3, k)
        Rows a, b, c of ``Y = a vθ² + b vθ + c`` (4.62), per column of B.
    residuals : ndarray, shape (k,)
        Sum of squared approximation errors per column (4.67); 0 when N = 3.
    """
    A = design_matrix(vtheta)
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B[:, None]
    if len(np.unique(A[:, 1])) < 3:
        raise ValueError(f"a quadratic fit needs at least 3 distinct vθ, got {sorted(set(A[:, 1]))}")
    U, s, Vt = svd(A)  # (4.58) X = A⁺B, through detlinalg's SVD: MODEL.yaml has the same bits on every machine
    X = matmul(Vt.T / s, matmul(U.T, B))
    residuals = np.sum((matmul(A, X) - B) ** 2, axis=0)  # (4.67)
    return X, residuals


@dataclass(frozen=True)
class SideFit:
    """The fit for one sign of vx: ``coefficients`` X (3 × 9) and ``residuals`` (9,)."""

    coefficients: NDArray[np.float64]
    residuals: NDArray[np.float64]
    vtheta: tuple[float, ...] = ()  # the vθ of the groups that entered the fit

    def evaluate(self, vtheta: ArrayLike) -> NDArray[np.float64]:
        """The nine components at vθ per d0: ``X(vx)ᵀ [vθ², vθ, 1]ᵀ``; shape (..., 9)."""
        v = np.asarray(vtheta, dtype=float)
        return matmul(np.stack([v**2, v, np.ones_like(v)], axis=-1), self.coefficients)

    def mean_cov(self, vtheta: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Model mean error µe (3,) and covariance Σe (3, 3) per d0 at vθ."""
        y = self.evaluate(vtheta)
        return y[..., :3], vec_to_cov(y[..., 3:])


@dataclass(frozen=True)
class QuadraticModel:
    """The thesis's model: ``d0`` (m) and one :class:`SideFit` per sign of vx (None: a side not
    fitted, ``fit_model(..., sides=...)``)."""

    d0: float
    forward: SideFit | None
    backward: SideFit | None
    meta: dict = field(default_factory=dict)

    def side(self, vx: float) -> SideFit:
        fit = self.forward if vx >= 0 else self.backward
        if fit is None:
            raise JouError("model", f"{side_of(vx)} (vx {'>=' if vx >= 0 else '<'} 0) was not fitted")
        return fit


def fit_model(groups: Iterable[GroupStats], source: str = "", sides: Iterable[str] = SIDES) -> QuadraticModel:
    """Fit the quadratic model to the IMU-initialised groups, per sign of vx (§4.6.2, 6.31–6.34).

    Groups with ``imu_ok`` false are left out, as in the thesis. All groups must share one d0.
    ``sides``: the sides to fit (default both); a side left out is None in the model (e.g. a robot
    driven backward at one vθ only), and using it raises.

    Raises
    ------
    JouError
        When a fitted sign of vx has fewer than three distinct vθ, the d0 differ, or the fit is not
        finite (absurd statistics, e.g. e_x = 1e308).
    """
    sides = tuple(sides)
    if not sides or any(s not in SIDES for s in sides):
        raise ValueError(f"sides must be a non-empty subset of {SIDES}, got {sides!r}")
    where = source or "statistics"
    used = [g for g in groups if g.imu_ok]
    if not used:
        raise JouError(where, "no group with imu_ok = true to fit")
    d0s = sorted({g.d0 for g in used})
    if len(d0s) != 1:
        raise JouError(where, f"groups have different leg lengths d0 {d0s}; fit them separately")
    fits: dict[str, SideFit | None] = {side: None for side in SIDES}
    for side in sides:
        rows = [g for g in used if side_of(g.vx) == side]
        vts = sorted({g.vtheta for g in rows})
        if len(vts) < 3:
            raise JouError(
                where,
                f"{side} (vx {'>=' if side == 'forward' else '<'} 0): {len(vts)} distinct vtheta "
                f"with imu_ok = true ({', '.join(f'{v:g}' for v in vts) or 'none'}); a quadratic fit needs 3",
            )
        v = np.array([g.vtheta for g in rows])
        B = np.array([g.b_row for g in rows])
        with np.errstate(over="ignore", invalid="ignore"):
            X, res = fit_quadratic(v, B)
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(res))):
            raise JouError(where, f"{side}: the fit is not finite (statistics up to {np.max(np.abs(B)):.3g}): the statistics hold absurd values")
        fits[side] = SideFit(X, res, tuple(float(x) for x in v))
    return QuadraticModel(d0=d0s[0], **fits)


def contribution(model: QuadraticModel, vx: ArrayLike, vtheta: ArrayLike, d: ArrayLike) -> NDArray[np.float64]:
    """Contribution to ``[e_x e_y e_θ m1 … m6]`` of a driven distance d, eqs. (4.68), (6.35)–(6.36).

    ``Δ(d, vx, vθ) = X(vx)ᵀ [vθ², vθ, 1]ᵀ · d / d0``, with X(vx) the forward fit for vx ≥ 0 and
    the backward fit for vx < 0. Inputs broadcast; returns shape (..., 9) in m, rad, m², m·rad, rad².
    """
    vx, vtheta, d = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (vx, vtheta, d)))
    for side, used in (("forward", vx >= 0), ("backward", vx < 0)):
        if getattr(model, side) is None and np.any(used):  # a side not fitted cannot be evaluated
            raise JouError("model", f"{side} (vx {'>=' if side == 'forward' else '<'} 0) was not fitted")
    fwd = model.forward.evaluate(vtheta) if model.forward is not None else np.full(vtheta.shape + (9,), np.nan)
    bwd = model.backward.evaluate(vtheta) if model.backward is not None else np.full(vtheta.shape + (9,), np.nan)
    out = np.where((vx >= 0)[..., None], fwd, bwd)
    return out * (d / model.d0)[..., None]


# --- checks of a published fit against its published inputs --------------------------------


def coefficient_rounding_bound(vtheta: ArrayLike, half_ulp: ArrayLike) -> NDArray[np.float64]:
    """Worst-case change of each fitted coefficient when the inputs move within their rounding.

    The coefficients are linear in the inputs, ``X = A⁺ B``, so for input errors
    ``|δB_j| ≤ h_j`` the exact bound is ``|δX_k| ≤ Σ_j |A⁺_kj| h_j``.

    Parameters
    ----------
    vtheta : array, shape (N,)
    half_ulp : array, shape (N,) or (N, k)
        Half of the last printed digit of each input (the rounding error bound).

    Returns
    -------
    bound : ndarray, shape (3,) or (3, k)
    """
    P = np.linalg.pinv(design_matrix(vtheta))
    return np.abs(P) @ np.asarray(half_ulp, dtype=float)


def inputs_reproducing_fit(vtheta: ArrayLike, coefficients: ArrayLike, residual: float) -> NDArray[np.float64]:
    """The input vectors that give exactly these coefficients and this residual (N = 4 groups).

    Every input vector with fit ``X`` and residual ``r`` is ``A X + t n`` with ``n`` the unit
    normal of the column space of A (one-dimensional for N = 4) and ``t² = r``: two candidates.
    Compared with the printed inputs they show which input a published fit must have used.

    Returns
    -------
    candidates : ndarray, shape (2, N)
        For ``t = +√r`` and ``t = −√r``.
    """
    A = design_matrix(vtheta)
    if A.shape[0] != 4:
        raise ValueError("the reconstruction is unique up to sign only for N = 4 groups")
    n = np.linalg.svd(A.T)[2][-1]  # null space of Aᵀ
    base = A @ np.asarray(coefficients, dtype=float)
    t = math.sqrt(max(float(residual), 0.0))
    return np.stack([base + t * n, base - t * n])


def coefficients_frame(model: QuadraticModel) -> pd.DataFrame:
    """The model as a table: one row per (side, component) with a, b, c and the residual (SI units).

    This is X of (4.66) transposed, as the thesis prints it in (6.31) and (6.33).
    """
    rows = []
    for side in SIDES:
        f = getattr(model, side)
        if f is None:  # not fitted
            continue
        for i, comp in enumerate(COMPONENTS):
            a, b, c = f.coefficients[:, i]
            rows.append((side, comp, a, b, c, f.residuals[i]))
    return pd.DataFrame(rows, columns=["side", "component", "a", "b", "c", "residual"]).set_index(["side", "component"])
