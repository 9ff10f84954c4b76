"""Intervals for the quadratic coefficients and fitted values: the statistics' sampling variances
propagated through X = A⁺B (``'sampling'``), the least-squares residuals (``'ols'``), legs resampled
within each group (``'bootstrap'``) or drawn from the statistics (``'parametric'``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy import stats as _sps

from ...models.accumulator import nearest_psd
from ...errors import JouError
from ...models.quadratic import COMPONENTS, SIDES, design_matrix, fit_quadratic, side_of
from ...core.statistics import GroupStats, cov_to_vec
from ._common import _E, _side_groups

__all__ = [
    "TERMS",
    "METHODS",
    "sampling_variances",
    "coefficient_intervals",
    "bootstrap_intervals",
    "parametric_bootstrap_intervals",
    "fitted_value_intervals",
]


# --- 1. intervals for the quadratic coefficients ---------------------------------------------


TERMS = ("a", "b", "c")
METHODS = ("sampling", "ols", "bootstrap", "parametric")


def sampling_variances(g: GroupStats) -> NDArray[np.float64]:
    """Sampling variances of a group's nine statistics [µ̂ (3), S (m1 … m6)] for Gaussian legs."""
    S = g.cov
    i, j = np.triu_indices(3)
    return np.concatenate([np.diag(S) / g.n, (S[i, j] ** 2 + S[i, i] * S[j, j]) / max(g.n - 1, 1)])


def _frame(rows) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["side", "component", "term", "estimate", "se", "lower", "upper", "method"])


def _side_fit(groups: Sequence[GroupStats], side: str) -> tuple:
    """One side's IMU-initialised groups, their vθ, the quadratic fit X (4.58) with its residuals, and
    the design matrix A: what the intervals of the coefficients and of the values start from."""
    used = _side_groups(groups, side)
    v = np.array([g.vtheta for g in used])
    X, res = fit_quadratic(v, np.array([g.b_row for g in used]))
    return used, v, X, res, design_matrix(v)


def coefficient_intervals(groups: Sequence[GroupStats], method: str = "sampling", level: float = 0.95) -> pd.DataFrame:
    """Confidence intervals for every coefficient a, b, c of the quadratic fit, per side.

    ``method``: ``'sampling'`` (the statistics' sampling error propagated exactly through X = A⁺B,
    normal quantiles) or ``'ols'`` (residual variance s² = r/(N − 3), ``s² (AᵀA)⁻¹``, t(N − 3);
    NaN when N = 3). Only IMU-initialised groups enter, as in :func:`jou_lib.models.quadratic.fit_model`.

    Returns
    -------
    DataFrame
        side, component, term, estimate, se, lower, upper, method (SI units per d0).
    """
    if method not in ("sampling", "ols"):
        raise ValueError(f"method must be 'sampling' or 'ols', got {method!r}")
    rows = []
    for side in SIDES:
        used, v, X, res, A = _side_fit(groups, side)
        P = np.linalg.pinv(A)
        N = len(used)
        if method == "sampling":
            V = np.array([sampling_variances(g) for g in used])  # (N, 9)
            se = np.sqrt(np.einsum("kn,ni,kn->ki", P, V, P))
            q = _sps.norm.ppf(0.5 + level / 2)
        else:
            dof = N - 3
            s2 = res / dof if dof > 0 else np.full(9, np.nan)
            se = np.sqrt(np.outer(np.diag(np.linalg.inv(A.T @ A)), s2))
            q = _sps.t.ppf(0.5 + level / 2, dof) if dof > 0 else np.nan
        for i, comp in enumerate(COMPONENTS):
            for t, term in enumerate(TERMS):
                est, s = X[t, i], se[t, i]
                rows.append((side, comp, term, est, s, est - q * s, est + q * s, method))
    return _frame(rows)


def _stats_of(E: NDArray[np.float64]) -> NDArray[np.float64]:
    """The nine statistics [µ̂, S (m1 … m6)] of leg errors (..., n, 3), ddof = 1; shape (..., 9)."""
    mu = E.mean(axis=-2)
    D = E - mu[..., None, :]
    S = np.einsum("...ni,...nj->...ij", D, D) / (E.shape[-2] - 1)
    return np.concatenate([mu, cov_to_vec(S)], axis=-1)


def _intervals_from_draws(X_hat: dict, draws: dict, level: float, method: str) -> pd.DataFrame:
    lo, hi = 50 * (1 - level), 50 * (1 + level)
    rows = []
    for side in SIDES:
        D = draws[side]  # (B, 3, 9)
        ql, qh = np.percentile(D, [lo, hi], axis=0)
        sd = D.std(axis=0, ddof=1)
        for i, comp in enumerate(COMPONENTS):
            for t, term in enumerate(TERMS):
                rows.append((side, comp, term, X_hat[side][t, i], sd[t, i], ql[t, i], qh[t, i], method))
    return _frame(rows)


def _groups_of_legs(legs) -> list[tuple[tuple, NDArray[np.float64]]]:
    """((trajectory, vx, vθ, imu_ok), the group's errors (n, 3)) per group, in order of appearance:
    of a legs table, or of such pairs already split (a draw's, :func:`.coverage._draw`), whose equal keys
    are joined as the table's groupby would join them."""
    if isinstance(legs, pd.DataFrame):
        return [(key, grp[list(_E)].to_numpy(float)) for key, grp in legs.groupby(["trajectory", "vx", "vtheta", "imu_ok"], sort=False)]
    joined: dict[tuple, list] = {}
    for key, E in legs:
        joined.setdefault(key, []).append(E)
    return [(key, E[0] if len(E) == 1 else np.concatenate(E)) for key, E in joined.items()]


def bootstrap_intervals(legs, n_boot: int = 1000, seed: int = 0, level: float = 0.95, return_draws: bool = False):
    """Percentile bootstrap intervals of the quadratic coefficients: legs resampled within each group.

    ``legs``: one row per leg with trajectory, vx, vtheta, imu_ok, e_x, e_y, e_theta (a LEGS.csv
    table, outliers already removed), or its groups as ((trajectory, vx, vtheta, imu_ok), errors
    (n, 3)) pairs. Each replicate resamples every IMU-initialised group's legs with replacement,
    recomputes its mean and covariance (ddof = 1) and refits (4.58).
    With ``return_draws``: ``(df, {side: draws (n_boot, 3, 9)})``.
    """
    rng = np.random.default_rng(seed)
    stats = {s: [] for s in SIDES}
    vt = {s: [] for s in SIDES}
    for (traj, vx, vth, ok), E in _groups_of_legs(legs):
        if not ok:
            continue
        n = len(E)
        if n < 4:
            raise JouError(f"legs: {traj} (vx {vx:g}, vtheta {vth:g})", f"{n} legs; the bootstrap needs at least 4")
        idx = rng.integers(0, n, size=(n_boot, n))
        side = side_of(vx)
        stats[side].append((_stats_of(E), _stats_of(E[idx])))
        vt[side].append(vth)
    df, draws = _fit_draws(stats, vt, level, "bootstrap")
    return (df, draws) if return_draws else df


def _fit_draws(stats, vt, level, method):
    X_hat, draws = {}, {}
    for side in SIDES:
        if len(set(vt[side])) < 3:
            raise JouError("legs", f"{side}: fewer than 3 distinct vtheta with imu_ok = true")
        P = np.linalg.pinv(design_matrix(vt[side]))  # (3, N)
        full = np.array([s[0] for s in stats[side]])  # (N, 9)
        boot = np.stack([s[1] for s in stats[side]], axis=1)  # (B, N, 9)
        X_hat[side] = P @ full
        draws[side] = np.einsum("kn,bni->bki", P, boot)
    return _intervals_from_draws(X_hat, draws, level, method), draws


def parametric_bootstrap_intervals(groups: Sequence[GroupStats], n_boot: int = 1000, seed: int = 0, level: float = 0.95) -> pd.DataFrame:
    """Percentile intervals from Gaussian legs drawn from the group statistics themselves.

    For published statistics without legs: each replicate draws n_g legs from N(µ̂_g, Σ̂_g) for every
    group, recomputes the statistics and refits. It shares the assumptions of ``'sampling'``
    (Gaussian, independent legs) and shows whether the normal approximation holds.
    """
    rng = np.random.default_rng(seed)
    stats = {s: [] for s in SIDES}
    vt = {s: [] for s in SIDES}
    for g in groups:
        if not g.imu_ok:
            continue
        L = np.linalg.cholesky(nearest_psd(g.cov) + 1e-18 * np.eye(3))
        E = g.mean + rng.standard_normal((n_boot, g.n, 3)) @ L.T
        side = side_of(g.vx)
        stats[side].append((g.b_row, _stats_of(E)))
        vt[side].append(g.vtheta)
    return _fit_draws(stats, vt, level, "parametric")[0]


def fitted_value_intervals(
    groups: Sequence[GroupStats], method: str = "sampling", level: float = 0.95, vtheta: ArrayLike | None = None
) -> pd.DataFrame:
    """Confidence intervals of the quadratic model's fitted values ŷ(vθ) = [vθ², vθ, 1] X, per side.

    The counterpart of :func:`coefficient_intervals` for the model's prediction of the mean and
    covariance components at given vθ (default: the vθ of the groups the side was fitted to). For a
    truth that is not a parabola the fitted values, unlike the coefficients, have a target outside the
    model: the truth itself at those vθ. ``'sampling'``: Var ŷ_i(v) = Σ_g h_g(v)² V_g,i with
    h(v) = a(v)ᵀ A⁺ (the statistics' sampling variances :func:`sampling_variances`), normal
    quantiles; ``'ols'``: s_i² a(v)ᵀ (AᵀA)⁻¹ a(v) with t(N − 3).

    Returns
    -------
    DataFrame
        side, component, vtheta, estimate, se, lower, upper, method (SI units per d0).
    """
    if method not in ("sampling", "ols"):
        raise ValueError(f"method must be 'sampling' or 'ols', got {method!r}")
    rows = []
    for side in SIDES:
        used, v, X, res, A = _side_fit(groups, side)
        ve = v if vtheta is None else np.atleast_1d(np.asarray(vtheta, dtype=float))
        a = design_matrix(ve)
        y = a @ X  # (k, 9)
        N = len(used)
        if method == "sampling":
            H = a @ np.linalg.pinv(A)  # (k, N)
            V = np.array([sampling_variances(g) for g in used])  # (N, 9)
            se = np.sqrt(H**2 @ V)
            q = _sps.norm.ppf(0.5 + level / 2)
        else:
            dof = N - 3
            s2 = res / dof if dof > 0 else np.full(9, np.nan)
            se = np.sqrt(np.outer(np.einsum("ki,ij,kj->k", a, np.linalg.inv(A.T @ A), a), s2))
            q = _sps.t.ppf(0.5 + level / 2, dof) if dof > 0 else np.nan
        for i, comp in enumerate(COMPONENTS):
            for k, vv in enumerate(ve):
                rows.append((side, comp, float(vv), y[k, i], se[k, i], y[k, i] - q * se[k, i], y[k, i] + q * se[k, i], method))
    return pd.DataFrame(rows, columns=["side", "component", "vtheta", "estimate", "se", "lower", "upper", "method"])
