"""How good is the model? Intervals for its coefficients, prediction of held-out velocities, a valid
covariance everywhere, and the consistency (NEES) of the accumulated covariance on held-out legs.

* **Coefficient intervals** (:func:`coefficient_intervals`, :func:`bootstrap_intervals`): the
  quadratic fit ``X = A⁺B`` (4.58) is linear in the group statistics, so its covariance follows
  from theirs. ``'sampling'``: the sampling variances of the statistics of Gaussian legs — a mean
  component Σ_ii/n, a covariance entry (Σ_ij² + Σ_ii Σ_jj)/(n − 1) (Wishart) — propagated exactly,
  ``Cov X = A⁺ V A⁺ᵀ``, normal quantiles; it needs only the published statistics. ``'ols'``: the
  textbook least-squares interval from the residuals, ``s² (AᵀA)⁻¹`` with t(N − 3): it also
  covers a misfit of the quadratic, but with N = 4 groups it rests on one degree of freedom.
  ``'bootstrap'``: legs resampled with replacement within each group (percentile intervals); needs
  the legs. ``'parametric'``: Gaussian legs drawn from the published statistics (no legs needed;
  the same assumptions as 'sampling').
* **Coverage** (:func:`coverage_study`, :func:`physical_coverage`): how often the intervals contain a
  known truth over simulated experiments, for the coefficients or for the fitted values at the
  design's vθ (:func:`fitted_value_intervals` — the target a truth that is not a parabola gives), on
  the simulator's five trajectories or a given design (e.g. the thesis's published groups); the rate's
  interval clusters by replicate (:func:`clustered_rate`), whose intervals share its legs.
* **Leave-one-velocity-out** (:func:`lovo_cv`): each trajectory (a forward vθ and its backward leg)
  is held out, both models are fitted to the others and predict its mean and covariance;
  :func:`lovo_breakdown` separates interpolation (inner vθ) from extrapolation (the ends) and can
  leave single groups out of the evaluation.
* **Positive semi-definiteness** (:func:`psd_check`, :func:`fit_cholesky_model`): the six
  covariance entries of the quadratic model are fitted independently; a fit of a Cholesky factor
  ``Σ(vθ) = L(vθ) L(vθ)ᵀ`` with L quadratic in vθ is PSD everywhere.
* **Consistency** (:func:`nees`, :func:`anees_bounds`, :func:`accumulate_tracks`): the normalised
  estimation error squared ``rᵀ Σ⁻¹ r`` of held-out legs, averaged, against its χ² bounds; and the
  fraction of legs inside the 95 % region. :func:`fair_consistency` fits both models to simulated
  legs of a physical truth (:func:`simulate_tracks`) or a quadratic one along the leg
  (:func:`quadratic_tracks`) and judges them on held-out legs, so that each model can be judged on a
  truth it was not built from. :func:`psd_at_points` checks Σ at the measured vθ themselves.

Pure math except :func:`extract_tracks`, which reads bags through :mod:`jou_lib.io.bags`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy import stats as _sps
from scipy.optimize import least_squares

from ..models.accumulator import UncertaintyAccumulator, nearest_psd
from ..errors import JouError
from ..core.geometry import p, pose_from_triplet, se2, se2_inv, yaw_from_quaternion
from ..models.quadratic import COMPONENTS, SIDES, THESIS_D0_M, design_matrix, fit_quadratic, side_of
from ..models.physical import (
    PhysicalFit,
    PhysicsParams,
    adjoint,
    arc,
    fit_physical_model,
    frame_offset_error,
    heading_change,
    odometry_paths,
    predict,
    predict_mean,
    side_of_group,
    simulate_leg_errors,
)
from ..pipeline.pose_tracks import CheckpointTrack
from ..core.statistics import COV_KEYS, GroupStats, cov_to_vec, mean_and_covariance, vec_to_cov

__all__ = [
    "TERMS",
    "METHODS",
    "sampling_variances",
    "coefficient_intervals",
    "bootstrap_intervals",
    "parametric_bootstrap_intervals",
    "model_groups",
    "draw_groups",
    "true_coefficients",
    "clustered_rate",
    "fitted_value_intervals",
    "coverage_study",
    "physical_coverage",
    "kl_divergence",
    "lovo_cv",
    "lovo_summary",
    "lovo_regions",
    "lovo_breakdown",
    "mean_residuals",
    "lever_arm_table",
    "lever_arm_evidence",
    "lever_arm_robustness",
    "psd_check",
    "psd_at_points",
    "CholeskySideFit",
    "CholeskyModel",
    "fit_cholesky_model",
    "nees",
    "anees_bounds",
    "consistency",
    "extract_tracks",
    "physics_dataset",
    "simulate_tracks",
    "quadratic_tracks",
    "fair_consistency",
    "tracks_legs",
    "checkpoint_groups",
    "accumulate_tracks",
    "consistency_table",
]

TERMS = ("a", "b", "c")
METHODS = ("sampling", "ols", "bootstrap", "parametric")
_E = ("e_x", "e_y", "e_theta")


# --- 1. intervals for the quadratic coefficients ---------------------------------------------


def sampling_variances(g: GroupStats) -> NDArray[np.float64]:
    """Sampling variances of a group's nine statistics [µ̂ (3), S (m1 … m6)] for Gaussian legs."""
    S = g.cov
    i, j = np.triu_indices(3)
    return np.concatenate([np.diag(S) / g.n, (S[i, j] ** 2 + S[i, i] * S[j, j]) / max(g.n - 1, 1)])


def _side_groups(groups: Iterable[GroupStats], side: str) -> list[GroupStats]:
    return [g for g in groups if g.imu_ok and side_of(g.vx) == side]


def _frame(rows) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["side", "component", "term", "estimate", "se", "lower", "upper", "method"])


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
        used = _side_groups(groups, side)
        v = np.array([g.vtheta for g in used])
        X, res = fit_quadratic(v, np.array([g.b_row for g in used]))
        A = design_matrix(v)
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


def _groups_of_legs(legs: pd.DataFrame) -> list[tuple[tuple, NDArray[np.float64]]]:
    out = []
    for key, grp in legs.groupby(["trajectory", "vx", "vtheta", "imu_ok"], sort=False):
        out.append((key, grp[list(_E)].to_numpy(float)))
    return out


def bootstrap_intervals(legs: pd.DataFrame, n_boot: int = 1000, seed: int = 0, level: float = 0.95, return_draws: bool = False):
    """Percentile bootstrap intervals of the quadratic coefficients: legs resampled within each group.

    ``legs``: one row per leg with trajectory, vx, vtheta, imu_ok, e_x, e_y, e_theta (a LEGS.csv
    table, outliers already removed). Each replicate resamples every IMU-initialised group's legs
    with replacement, recomputes its mean and covariance (ddof = 1) and refits (4.58).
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


def _design_rows(design, n: int):
    """(trajectory, vx, vθ, n) of the groups to draw: the five simulated trajectories (forward vθ,
    backward −vθ) with n legs each, or the IMU-initialised groups of ``design`` with their own n."""
    from ..simulate.uncertainty import MODEL_TRAJECTORIES

    if design is None:
        return [(name, vx, v, n) for name, vt in MODEL_TRAJECTORIES for vx, v in ((0.5, vt), (-0.5, -vt))]
    return [(g.trajectory, g.vx, g.vtheta, g.n) for g in design if g.imu_ok]


def model_groups(truth, n: int, d0: float = THESIS_D0_M, design: Sequence[GroupStats] | None = None) -> list[GroupStats]:
    """The true group statistics of the five simulated trajectories (forward vθ, backward −vθ).

    ``truth``: a :class:`QuadraticModel` (mean and covariance at vθ per d0, the covariance made PSD
    as the simulator draws it) or :class:`PhysicsParams` (:func:`jou_lib.models.physical.predict`).
    ``design``: instead of the five trajectories with ``n`` legs each, the IMU-initialised groups
    of these statistics (their trajectory, vx, vθ and n), e.g. the thesis's published design.
    """
    out = []
    for name, vx, v, k in _design_rows(design, n):
        if isinstance(truth, PhysicsParams):
            mu, S = predict(truth, vx, v, d0, side_of_group(vx, v))
        else:
            mu, S = truth.side(vx).mean_cov(v)
            mu, S = np.asarray(mu) * d0 / truth.d0, nearest_psd(np.asarray(S)) * d0 / truth.d0
        out.append(GroupStats(name, vx, v, True, k, 0, d0, *mu, *cov_to_vec(S), source="truth"))
    return out


def draw_groups(truth, n: int, rng: np.random.Generator, d0: float = THESIS_D0_M,
                design: Sequence[GroupStats] | None = None) -> tuple[list[GroupStats], pd.DataFrame]:  # fmt: skip
    """Legs of the five trajectories drawn from a truth, without bags, and their group statistics.

    A :class:`QuadraticModel` truth: Gaussian legs, as the simulator draws them; a
    :class:`PhysicsParams` truth: :func:`jou_lib.models.physical.simulate_leg_errors` (the simulator's
    physics, without the Leica's noise). ``design``: as :func:`model_groups`.
    """
    rows, groups = [], []
    for g in model_groups(truth, n, d0, design):
        n = g.n
        if isinstance(truth, PhysicsParams):
            E, _ = simulate_leg_errors(truth, np.full(n, g.vx), np.full(n, g.vtheta), d0, side_of_group(g.vx, g.vtheta), rng)
        else:
            L = np.linalg.cholesky(g.cov + 1e-18 * np.eye(3))
            E = g.mean + rng.standard_normal((n, 3)) @ L.T
        mu, S = mean_and_covariance(E)
        groups.append(replace(g, **dict(zip(_E, mu)), **dict(zip(COV_KEYS, cov_to_vec(S))), source="drawn"))
        rows.append(pd.DataFrame({"trajectory": g.trajectory, "vx": g.vx, "vtheta": g.vtheta, "imu_ok": True,
                                  "e_x": E[:, 0], "e_y": E[:, 1], "e_theta": E[:, 2], "distance": d0}))  # fmt: skip
    return groups, pd.concat(rows, ignore_index=True)


def true_coefficients(truth, d0: float = THESIS_D0_M, design: Sequence[GroupStats] | None = None) -> dict:
    """The coefficients X (3 × 9) per side that a fit to infinitely many legs of the five simulated
    trajectories (or of ``design``'s groups) would give: the least-squares fit of the true group
    statistics (the truth itself for a quadratic truth; its projection on the parabolas at the
    design's vθ for a physical one)."""
    tg = model_groups(truth, 10, d0, design)
    out = {}
    for side in SIDES:
        used = _side_groups(tg, side)
        out[side], _ = fit_quadratic([g.vtheta for g in used], np.array([g.b_row for g in used]))
    return out


def _wilson(k: float, n: float, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion k/n (k, n may be effective, non-integer counts); exactly 0
    (1) at k = 0 (k = n), where the formula's c − h (c + h) is 0 (1) but computes to round-off (3.5e-18)."""
    z = _sps.norm.ppf(0.5 + level / 2)
    ph = k / n
    c = (ph + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(max(ph * (1 - ph), 0.0) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (0.0 if k == 0 else c - h), (1.0 if k == n else c + h)


def clustered_rate(hits: ArrayLike, level: float = 0.95) -> dict:
    """A rate over replicates of correlated trials, with an interval that treats the replicates
    (rows), not the trials, as the independent units.

    ``hits``: (R, m) booleans — R independent replicates (e.g. simulated experiments) of m trials
    each (e.g. the 54 intervals of one fit), which may be correlated within a replicate. The rate is
    p̂ = mean; its variance is estimated from the R per-replicate rates c_r,
    ``Var p̂ = Var(c_r)/R`` (ddof = 1; the cluster-robust variance for clusters of equal size), and
    the **design effect** ``deff = Var p̂ / (p̂(1 − p̂)/(R m))`` (1 + (m − 1)ρ for an intra-replicate
    correlation ρ). The interval is Wilson's with the effective number of trials
    ``n_eff = R m / deff`` (Kish's effective sample size; Korn & Graubard 1998), deff floored at 1
    (never more precise than independent trials) and set to m (n_eff = R) when p̂ is 0 or 1.

    Returns
    -------
    dict
        rate, lo, hi (the clustered interval), se, design_effect, n_eff, replicates, trials,
        lo_independent, hi_independent (Wilson over all R m trials as if independent).
    """
    H = np.asarray(hits, dtype=float)
    if H.ndim != 2 or H.shape[0] < 2 or H.shape[1] < 1:
        raise ValueError(f"hits must have shape (replicates >= 2, trials >= 1), got {H.shape}")
    R, m = H.shape
    ph = float(H.mean())
    c = H.mean(axis=1)
    var = float(c.var(ddof=1)) / R
    var_ind = ph * (1 - ph) / (R * m)
    deff = float(m) if var_ind == 0 else max(var / var_ind, 1.0)
    n_eff = R * m / deff
    lo, hi = _wilson(ph * n_eff, n_eff, level)
    lo_i, hi_i = _wilson(ph * R * m, R * m, level)
    return {"rate": ph, "lo": lo, "hi": hi, "se": math.sqrt(var), "design_effect": deff, "n_eff": n_eff,
            "replicates": R, "trials": m, "lo_independent": lo_i, "hi_independent": hi_i}  # fmt: skip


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
        used = _side_groups(groups, side)
        v = np.array([g.vtheta for g in used])
        X, res = fit_quadratic(v, np.array([g.b_row for g in used]))
        A = design_matrix(v)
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


def _true_values(truth, design, d0) -> dict:
    """(side, component, vθ) → the truth's value per d0 at the design's groups."""
    out = {}
    for g in model_groups(truth, 10, d0, design):
        for comp, val in zip(COMPONENTS, g.b_row):
            out[(side_of(g.vx), comp, round(float(g.vtheta), 9))] = float(val)
    return out


def coverage_study(
    truth,
    n_legs: int = 40,
    reps: int = 200,
    seed: int = 0,
    n_boot: int = 300,
    level: float = 0.95,
    methods: Sequence[str] = ("sampling", "ols", "bootstrap"),
    design: Sequence[GroupStats] | None = None,
    target: str = "coefficients",
    return_hits: bool = False,
):
    """How often the intervals contain the truth, over ``reps`` simulated experiments.

    Each replicate draws legs per group from ``truth`` (:func:`draw_groups`: ``n_legs`` per group of
    the five simulated trajectories, or ``design``'s groups with their own n), fits, and checks every
    interval of every method:

    * ``target='coefficients'``: the 54 intervals (2 sides × 9 components × a, b, c) against the
      true coefficients — the least-squares fit of the true group statistics at the design's vθ
      (:func:`true_coefficients`): the truth itself for a quadratic truth, its projection on the
      parabolas otherwise, which is the estimator's own expectation (so this target cannot show a
      misfit of the parabola);
    * ``target='values'``: the intervals of the fitted values at the design's vθ
      (:func:`fitted_value_intervals`; bootstrap: percentiles of the refitted values) against the
      truth's own values there — for a truth that is not a parabola, what a user of the model needs.

    The intervals of one replicate share its draws, so the rate's interval clusters by replicate
    (:func:`clustered_rate`); the Wilson interval that treats all intervals as independent is given
    for comparison.

    Returns
    -------
    DataFrame (and, with ``return_hits``, {method: hits (reps, intervals)})
        Per method: replicates (the independent simulated experiments), intervals, covered, rate,
        rate_lo, rate_hi (clustered), design_effect, rate_lo_independent, rate_hi_independent, the
        rate per term (coefficients) and over the mean and the covariance components.
    """
    if target not in ("coefficients", "values"):
        raise ValueError(f"target must be 'coefficients' or 'values', got {target!r}")
    rng = np.random.default_rng(seed)
    d0 = THESIS_D0_M
    if target == "coefficients":
        X_true = true_coefficients(truth, d0, design)
        truth_vec = np.concatenate([X_true[s].T.reshape(-1) for s in SIDES])  # side, component, term order
    else:
        tv = _true_values(truth, design, d0)
    hits = {m: [] for m in methods}
    comp_of = None
    for r in range(reps):
        groups, legs = draw_groups(truth, n_legs, rng, d0, design)
        for m in methods:
            if target == "coefficients":
                if m == "bootstrap":
                    df = bootstrap_intervals(legs, n_boot=n_boot, seed=int(rng.integers(2**31)), level=level)
                elif m == "parametric":
                    df = parametric_bootstrap_intervals(groups, n_boot=n_boot, seed=int(rng.integers(2**31)), level=level)
                else:
                    df = coefficient_intervals(groups, m, level)
                t = truth_vec
            else:
                df = _value_intervals(groups, legs, m, level, n_boot, rng)
                t = np.array([tv[(row.side, row.component, round(row.vtheta, 9))] for row in df.itertuples()])
            comp_of = df["component"].to_numpy()
            term_of = df["term"].to_numpy() if "term" in df else None
            hits[m].append((df["lower"].to_numpy() <= t) & (t <= df["upper"].to_numpy()))
    rows = []
    is_mean = np.isin(comp_of, _E)
    for m in methods:
        H = np.array(hits[m])
        cl = clustered_rate(H, level)
        row = {"method": m, "replicates": cl["replicates"], "intervals": H.size, "covered": int(H.sum()), "rate": cl["rate"], "rate_lo": cl["lo"],
               "rate_hi": cl["hi"], "design_effect": cl["design_effect"], "rate_lo_independent": cl["lo_independent"],
               "rate_hi_independent": cl["hi_independent"]}  # fmt: skip
        if term_of is not None:
            row.update({f"rate_{t}": float(H[:, term_of == t].mean()) for t in TERMS})
        row.update({"rate_mean_components": float(H[:, is_mean].mean()), "rate_cov_components": float(H[:, ~is_mean].mean())})
        rows.append(row)
    out = pd.DataFrame(rows)
    return (out, {m: np.array(h) for m, h in hits.items()}) if return_hits else out


def _value_intervals(groups, legs, method, level, n_boot, rng) -> pd.DataFrame:
    """Intervals of the fitted values at the groups' vθ by one method (bootstrap: percentiles)."""
    if method in ("sampling", "ols"):
        return fitted_value_intervals(groups, method, level)
    if method != "bootstrap":
        raise ValueError(f"target 'values': method must be 'sampling', 'ols' or 'bootstrap', got {method!r}")
    est = fitted_value_intervals(groups, "sampling", level)
    _, draws = bootstrap_intervals(legs, n_boot=n_boot, seed=int(rng.integers(2**31)), level=level, return_draws=True)
    lo, hi = 50 * (1 - level), 50 * (1 + level)
    out = est.copy()
    for side in SIDES:
        sel = (out["side"] == side).to_numpy()
        v = out.loc[sel, "vtheta"].to_numpy()
        comp = out.loc[sel, "component"].to_numpy()
        D = np.einsum("kt,bti->bki", design_matrix(v), draws[side])  # (B, k, 9)
        idx = np.array([COMPONENTS.index(c) for c in comp])
        vals = D[:, np.arange(len(v)), idx]
        ql, qh = np.percentile(vals, [lo, hi], axis=0)
        out.loc[sel, "lower"], out.loc[sel, "upper"], out.loc[sel, "se"] = ql, qh, vals.std(axis=0, ddof=1)
    out["method"] = "bootstrap"
    return out


def physical_coverage(
    params: PhysicsParams, n_legs: int = 40, reps: int = 100, seed: int = 0, level: float = 0.95, lever: str = "mirrored",
    design: Sequence[GroupStats] | None = None, return_hits: bool = False,
):  # fmt: skip
    """Coverage of the physical model's parameter intervals (estimate ± z·se) over simulated experiments.

    Legs from :func:`jou_lib.models.physical.simulate_leg_errors` (the simulator's physics) for the five
    trajectories (or ``design``'s groups, :func:`draw_groups`); per parameter: the truth, the mean
    estimate, its spread, the mean stated standard error and the fraction of intervals containing the
    truth, with its Wilson interval (one interval per parameter and replicate: independent). With
    ``return_hits``: also the hits (reps, parameters), whose pooled rate is correlated within a
    replicate (:func:`clustered_rate`).
    """
    rng = np.random.default_rng(seed)
    truth = {"lever_x": params.lever_left[0], "lever_y": params.lever_left[1],
             "lever_left_x": params.lever_left[0], "lever_left_y": params.lever_left[1],
             "lever_right_x": params.lever_right[0], "lever_right_y": params.lever_right[1],
             "scale": params.scale, "drift": params.drift, "turn_bias": params.turn_bias,
             "q_long": params.q_long, "q_lat": params.q_lat, "q_theta": params.q_theta}  # fmt: skip
    z = _sps.norm.ppf(0.5 + level / 2)
    est, se = [], []
    for _ in range(reps):
        groups, _ = draw_groups(params, n_legs, rng, design=design)
        f = fit_physical_model(groups, lever=lever)
        est.append(f.estimate)
        se.append(f.stderr)
    E, S = pd.DataFrame(est), pd.DataFrame(se)
    rows, H = [], []
    for k in E.columns:
        t = truth[k]
        cov = ((E[k] - z * S[k] <= t) & (t <= E[k] + z * S[k])).to_numpy()
        H.append(cov)
        lo, hi = _wilson(int(cov.sum()), len(cov), level)
        rows.append({"parameter": k, "truth": t, "mean": E[k].mean(), "sd": E[k].std(ddof=1), "mean_se": S[k].mean(),
                     "rate": cov.mean(), "rate_lo": lo, "rate_hi": hi})  # fmt: skip
    out = pd.DataFrame(rows)
    return (out, np.array(H).T) if return_hits else out


# --- 2. prediction: leave-one-velocity-out ---------------------------------------------------


def kl_divergence(mu0, S0, mu1, S1) -> float:
    """KL(N(µ0, Σ0) ‖ N(µ1, Σ1)) in nats; ∞ when Σ1 is not positive definite."""
    S1 = np.asarray(S1, dtype=float)
    w = np.linalg.eigvalsh(S1)
    if w[0] <= 0:
        return math.inf
    d = np.asarray(mu1, dtype=float) - np.asarray(mu0, dtype=float)
    Si = np.linalg.inv(S1)
    _, ld1 = np.linalg.slogdet(S1)
    _, ld0 = np.linalg.slogdet(np.asarray(S0, dtype=float))
    return float(0.5 * (np.trace(Si @ S0) + d @ Si @ d - 3 + ld1 - ld0))


def lovo_cv(groups: Sequence[GroupStats], lever: str = "mirrored", readout: bool = False, turn_bias: bool = True) -> pd.DataFrame:
    """Leave-one-velocity-out cross-validation of the quadratic and the physical model.

    Each trajectory (IMU-initialised groups; its forward group at vθ and backward group at −vθ) is
    held out in turn. The quadratic is refitted per side to the other vθ (3 points for 4 groups:
    an exact parabola, extrapolated at the ends); the physical model
    (:func:`jou_lib.models.physical.fit_physical_model`) to the other groups. Both predict the held-out
    groups' mean and covariance.

    Returns
    -------
    DataFrame
        One row per (held-out group, model): trajectory, vx, vtheta, model, the prediction errors
        (predicted − observed) ``err_e_x`` … ``err_c_thetatheta``, the KL divergence of the observed
        distribution from the predicted one (∞ if the predicted Σ is not positive definite), and
        ``pd`` (the predicted Σ is positive definite).
    """
    used = [g for g in groups if g.imu_ok]
    trajs = list(dict.fromkeys(g.trajectory for g in used))
    rows = []
    for t in trajs:
        train = [g for g in used if g.trajectory != t]
        test = [g for g in used if g.trajectory == t]
        phys = fit_physical_model(train, lever=lever, readout=readout, turn_bias=turn_bias)
        for g in test:
            side_train = [h for h in train if side_of(h.vx) == side_of(g.vx)]
            preds = {}
            if len({h.vtheta for h in side_train}) >= 3:
                X, _ = fit_quadratic([h.vtheta for h in side_train], np.array([h.b_row for h in side_train]))
                y = design_matrix([g.vtheta])[0] @ X
                preds["quadratic"] = (y[:3], vec_to_cov(y[3:]))
            preds["physical"] = phys.mean_cov(g.vx, g.vtheta, g.d0, phys.meta["sides"].get(g.trajectory))
            for name, (mu, S) in preds.items():
                err = np.concatenate([mu - g.mean, cov_to_vec(S) - cov_to_vec(g.cov)])
                pdef = bool(np.linalg.eigvalsh(S)[0] > 0)
                rows.append({"trajectory": t, "vx": g.vx, "vtheta": g.vtheta, "model": name,
                             **{f"err_{c}": float(v) for c, v in zip(COMPONENTS, err)},
                             "kl": kl_divergence(g.mean, g.cov, mu, S), "pd": pdef})  # fmt: skip
    return pd.DataFrame(rows)


def lovo_summary(cv: pd.DataFrame) -> pd.DataFrame:
    """Per model: RMS prediction errors of the means (mm, mm, mrad) and covariances (·10⁻⁶ SI), the
    median KL divergence (nats) and the count of predicted covariances that are not positive definite."""
    out = []
    for m, sub in cv.groupby("model", sort=False):
        r = {"model": m, "groups": len(sub)}
        for c in _E:
            r[f"rms_{c}"] = float(np.sqrt(np.mean(sub[f"err_{c}"] ** 2)) * 1e3)
        r["rms_mean_xy_mm"] = float(np.sqrt(np.mean(sub["err_e_x"] ** 2 + sub["err_e_y"] ** 2)) * 1e3)
        for c in COV_KEYS:
            r[f"rms_{c}"] = float(np.sqrt(np.mean(sub[f"err_{c}"] ** 2)) * 1e6)
        r["median_kl"] = float(np.median(sub["kl"]))
        r["not_pd"] = int((~sub["pd"]).sum())
        out.append(r)
    return pd.DataFrame(out).set_index("model")


def lovo_regions(cv: pd.DataFrame, groups: Sequence[GroupStats]) -> pd.Series:
    """Whether each held-out prediction of :func:`lovo_cv` interpolates or extrapolates in vθ.

    ``'extrapolation'`` when the held-out vθ is the smallest or the largest of its side's
    IMU-initialised groups (the parabola through the other three is evaluated outside them),
    ``'interpolation'`` otherwise.
    """
    span = {}
    for side in SIDES:
        v = [g.vtheta for g in _side_groups(groups, side)]
        span[side] = (min(v), max(v))
    out = [("extrapolation" if np.isclose(vt, span[side_of(vx)][0]) or np.isclose(vt, span[side_of(vx)][1]) else "interpolation")
           for vx, vt in zip(cv["vx"], cv["vtheta"])]  # fmt: skip
    return pd.Series(out, index=cv.index, name="region")


def lovo_breakdown(cv: pd.DataFrame, groups: Sequence[GroupStats], exclude: Sequence[tuple[float, float]] = ()) -> pd.DataFrame:
    """RMS leave-one-velocity-out errors of the means per model, split into interpolation and
    extrapolation (:func:`lovo_regions`), for all held-out groups and without the ``exclude``-d
    (vx, vθ) groups (left out of the evaluation only; they still enter the other folds' fits).

    Returns
    -------
    DataFrame
        One row per (subset, model, region ∈ interpolation, extrapolation, all): ``groups`` (the held-out
        group means the cell's RMS is taken over, one prediction each), ``legs`` (the legs behind those
        means, their ``n`` summed), rms_e_x, rms_e_y (mm), rms_e_theta (mrad), and for each of e_x, e_y,
        e_θ the share of the sum of squares contributed by the largest single prediction (``top_share_*``)
        and that group (``top_*``).
    """
    cv = cv.assign(region=lovo_regions(cv, groups))
    n_legs = {(round(g.vx, 6), round(g.vtheta, 6)): g.n for g in groups if g.imu_ok}
    excl = np.zeros(len(cv), bool)
    for vx, vt in exclude:
        excl |= np.isclose(cv["vx"], vx) & np.isclose(cv["vtheta"], vt)
    label = "without " + ", ".join(f"({vx:+.1f}, {vt:+.1f})" for vx, vt in exclude) if exclude else None
    subsets = [("all groups", np.ones(len(cv), bool))] + ([(label, ~excl)] if exclude else [])
    rows = []
    for sname, keep in subsets:
        for m in dict.fromkeys(cv["model"]):
            for region in ("interpolation", "extrapolation", "all"):
                sel = keep & (cv["model"] == m).to_numpy() & ((cv["region"] == region).to_numpy() if region != "all" else True)
                sub = cv[sel]
                r = {"subset": sname, "model": m, "region": region, "groups": len(sub),
                     "legs": int(sum(n_legs[(round(vx, 6), round(vt, 6))] for vx, vt in zip(sub["vx"], sub["vtheta"])))}
                for c in _E:
                    e2 = sub[f"err_{c}"].to_numpy() ** 2
                    r[f"rms_{c}"] = float(np.sqrt(e2.mean()) * 1e3) if len(e2) else math.nan
                for c in _E:
                    e2 = sub[f"err_{c}"].to_numpy() ** 2
                    if len(e2) and e2.sum() > 0:
                        k = int(np.argmax(e2))
                        r[f"top_share_{c}"] = float(e2[k] / e2.sum())
                        r[f"top_{c}"] = f"({sub['vx'].iloc[k]:+.1f}, {sub['vtheta'].iloc[k]:+.1f})"
                    else:
                        r[f"top_share_{c}"], r[f"top_{c}"] = math.nan, ""
                rows.append(r)
    return pd.DataFrame(rows)


def mean_residuals(groups: Sequence[GroupStats], model) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Observed − predicted mean errors (G, 3; m, m, rad) of a model on the IMU-initialised groups, and
    the groups' sampling standard errors √(Σ_ii/n) (G, 3). ``model``: a quadratic model
    (:func:`jou_lib.models.quadratic.fit_model`) or a physical one (:func:`jou_lib.models.physical.fit_physical_model`)."""
    used = [g for g in groups if g.imu_ok]
    res = []
    for g in used:
        if hasattr(model, "params"):
            side = (getattr(model, "meta", {}) or {}).get("sides", {}).get(g.trajectory) or side_of_group(g.vx, g.vtheta)
            mu = model.mean_cov(g.vx, g.vtheta, g.d0, side)[0]
        else:
            mu = np.asarray(model.side(g.vx).mean_cov(g.vtheta)[0]) * g.d0 / model.d0
        res.append(g.mean - np.asarray(mu))
    se = np.array([np.sqrt(np.diag(g.cov) / g.n) for g in used])
    return np.array(res), se


def lever_arm_table(groups: Sequence[GroupStats], fit: PhysicalFit) -> pd.DataFrame:
    """Per IMU-initialised group: the observed mean, the lever-arm term (L) of the fit, the whole
    physical prediction and the residual (m, rad), with the heading change φ and the side."""
    rows = []
    pm = fit.params
    for g in groups:
        if not g.imu_ok:
            continue
        side = fit.meta["sides"].get(g.trajectory) or side_of_group(g.vx, g.vtheta)
        phi = float(heading_change(g.vx, g.vtheta, g.d0, pm.turn_bias))
        lev = frame_offset_error(phi, pm.lever(side))
        full = predict_mean(pm, g.vx, g.vtheta, g.d0, side)
        rows.append({"trajectory": g.trajectory, "vx": g.vx, "vtheta": g.vtheta, "side": side, "phi": phi,
                     **{f"obs_{c}": v for c, v in zip(_E, g.mean)},
                     **{f"lever_{c}": v for c, v in zip(_E, lev)},
                     **{f"pred_{c}": v for c, v in zip(_E, full)},
                     **{f"res_{c}": v for c, v in zip(_E, g.mean - full)},
                     **{f"se_{c}": v for c, v in zip(_E, np.sqrt(np.diag(g.cov) / g.n))}})  # fmt: skip
    return pd.DataFrame(rows)


def lever_arm_evidence(groups: Sequence[GroupStats], readout: bool = True) -> dict:
    """The evidence on the hypothesis that the vθ-dependence of the mean errors is a lever-arm effect.

    Fits the physical model with the lever arm mirrored, free per side, and fixed at 0 (the null);
    compares them by an F test of the nested fits (robust to a misfit common to both: the larger
    model's χ²/dof is the error scale); and measures how much of the **vθ-dependence** of e_x, e_y
    — each group's mean minus the straight group of its direction — the lever-arm term (L) alone
    explains (1 − SS(residual)/SS(vθ-dependence), over the turning groups).

    Returns
    -------
    dict
        ``fits`` {mirrored, per_side, none: PhysicalFit}, ``table`` (:func:`lever_arm_table` of the
        mirrored fit), ``f_stat``, ``f_p`` (null vs mirrored), ``explained_by_lever``,
        ``explained_by_physics``, ``ss_dependence`` (m²), ``chi2_ratio_none_mirrored``, and the RMS
        (m) over the turning groups' e_x and e_y of the vθ-dependence (``rms_dependence``) and of what
        the lever-arm term and the whole physical fit leave of it (``rms_left_by_lever``,
        ``rms_left_by_physics``).

        The F test takes the mirrored fit's χ²/dof as a common error scale, i.e. it treats the misfit
        as noise spread evenly over the groups; when χ²/dof ≫ 1 that is an assumption, not a fact —
        :func:`jou_lib.models.lever_arm.nested_test` calibrates such comparisons by a parametric bootstrap.
    """
    fits = {lv: fit_physical_model(groups, lever=lv, readout=readout) for lv in ("mirrored", "per_side", "none")}
    fm, f0 = fits["mirrored"], fits["none"]
    dp = f0.dof_mean - fm.dof_mean
    F = ((f0.chi2_mean - fm.chi2_mean) / dp) / (fm.chi2_mean / fm.dof_mean)
    pval = float(_sps.f.sf(F, dp, fm.dof_mean))
    tab = lever_arm_table(groups, fm)
    dep, res_l, res_p = [], [], []
    for sign in (1, -1):
        sub = tab[np.sign(tab["vx"]) == sign]
        st = sub[np.isclose(sub["vtheta"], 0.0)]
        if st.empty:
            continue
        st = st.iloc[0]
        for _, r in sub[~np.isclose(sub["vtheta"], 0.0)].iterrows():
            d = np.array([r.obs_e_x - st.obs_e_x, r.obs_e_y - st.obs_e_y])
            dl = np.array([r.lever_e_x - st.lever_e_x, r.lever_e_y - st.lever_e_y])
            dph = np.array([r.pred_e_x - st.pred_e_x, r.pred_e_y - st.pred_e_y])
            dep.append(d)
            res_l.append(d - dl)
            res_p.append(d - dph)
    ss = float(np.sum(np.square(dep)))
    return {
        "fits": fits,
        "table": tab,
        "f_stat": float(F),
        "f_p": pval,
        "f_dof": (int(dp), int(fm.dof_mean)),
        "explained_by_lever": 1.0 - float(np.sum(np.square(res_l))) / ss,
        "explained_by_physics": 1.0 - float(np.sum(np.square(res_p))) / ss,
        "ss_dependence": ss,
        "chi2_ratio_none_mirrored": f0.chi2_mean / fm.chi2_mean,
        "rms_dependence": float(np.sqrt(np.mean(np.square(dep)))),
        "rms_left_by_lever": float(np.sqrt(np.mean(np.square(res_l)))),
        "rms_left_by_physics": float(np.sqrt(np.mean(np.square(res_p)))),
    }


def lever_arm_robustness(groups: Sequence[GroupStats]) -> pd.DataFrame:
    """The lever arm fitted under every combination of the model's options: mirrored or per side,
    with or without the turn bias and the readout variance, weighted by the groups' own or the
    model's covariances (16 fits). One row per fit: the options, the lever-arm estimates and
    standard errors (m), and χ²/dof of the means."""
    rows = []
    for lever in ("mirrored", "per_side"):
        for tb in (True, False):
            for rd in (True, False):
                for w in ("model", "sample"):
                    f = fit_physical_model(groups, lever=lever, turn_bias=tb, readout=rd, weights=w)
                    lev = {k: v for k, v in f.estimate.items() if k.startswith("lever")}
                    rows.append({"lever": lever, "turn_bias": tb, "readout": rd, "weights": w, **lev,
                                 **{f"se_{k}": f.stderr[k] for k in lev}, "chi2_dof": f.chi2_mean / f.dof_mean})  # fmt: skip
    return pd.DataFrame(rows)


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


# --- 4./5. consistency: NEES ---------------------------------------------------------------------


def nees(r: ArrayLike, S: ArrayLike) -> NDArray[np.float64]:
    """Normalised estimation error squared ``rᵀ Σ⁻¹ r`` of errors (n, 3) with covariances (n, 3, 3)."""
    r = np.asarray(r, dtype=float)
    S = np.asarray(S, dtype=float)
    return np.einsum("ni,ni->n", r, np.linalg.solve(S, r[..., None])[..., 0])


def anees_bounds(n: int, dim: int = 3, level: float = 0.95) -> tuple[float, float]:
    """Two-sided bounds of the average NEES of n consistent errors: χ²(n·dim) quantiles / n."""
    a = (1 - level) / 2
    return float(_sps.chi2.ppf(a, n * dim) / n), float(_sps.chi2.ppf(1 - a, n * dim) / n)


def consistency(r: ArrayLike, S: ArrayLike, level: float = 0.95) -> dict:
    """Average NEES with its χ² bounds, and the fraction of errors inside their ``level`` region.

    Also per component (``nees_x``, ``nees_y``, ``nees_theta``: the mean of r_i²/Σ_ii, 1 when
    consistent, bounds ``nees1_lo``/``nees1_hi`` from χ²(n)/n): an average NEES near 3 can hide a
    covariance of the wrong shape, too large in one direction and too small in another. A covariance
    that is not positive definite gives the error an infinite NEES (outside every region); ``not_pd``
    counts them.
    """
    r = np.asarray(r, dtype=float)
    S = np.asarray(S, dtype=float)
    ok = np.linalg.eigvalsh(S)[:, 0] > 0  # a covariance that is not positive definite has no NEES: ∞
    e = np.full(len(r), math.inf)
    e[ok] = nees(r[ok], S[ok])
    n = len(e)
    lo, hi = anees_bounds(n, 3, level)
    lo1, hi1 = anees_bounds(n, 1, level)
    inside = e <= _sps.chi2.ppf(level, 3)
    clo, chi = _wilson(int(inside.sum()), n, 0.95)
    per = (r**2 / np.diagonal(S, axis1=1, axis2=2)).mean(axis=0)
    return {"n": n, "anees": float(e.mean()), "anees_lo": lo, "anees_hi": hi,
            "anees_ok": bool(lo <= e.mean() <= hi), "coverage": float(inside.mean()), "coverage_lo": clo,
            "coverage_hi": chi, "nees_x": float(per[0]), "nees_y": float(per[1]), "nees_theta": float(per[2]),
            "nees1_lo": lo1, "nees1_hi": hi1, "not_pd": int((~ok).sum())}  # fmt: skip


def extract_tracks(baglists: Iterable, intermediate_topic: str | None = None, cmd_decimals: int = 3, *,
                   setup=None) -> list[CheckpointTrack]:  # fmt: skip
    """Leg tracks of the baglists' bags: the filtered odometry during each leg and the reference at
    the Leica measurements made during it (``intermediate_topic``, default
    :data:`jou_lib.simulate.uncertainty.TOPIC_LEICA_INTERMEDIATE`, when the bag has it) and at its end.

    Legs, loops and their commanded velocities and IMU states are those of
    :func:`jou_lib.pipeline.legs.extract_bag_legs` and :func:`jou_lib.pipeline.legs.pair_loops` (the wanted loops of
    each baglist line). The odometry pose at a Leica message is its last message received at or
    before it, as for the leg ends; the intermediate reference is ``T_LO⁻¹ T_L(s)`` of the leg's
    start triplet and the intermediate triplet. Each bag is read once. ``setup``: a triplet setup
    (default: the thesis's Jackal).
    """
    from ..io.bags import list_topics, read_topics
    from ..io.baglist import Baglist, parse_baglist
    from ..pipeline.legs import extract_bag_legs, pair_loops
    from ..pipeline.track import _triplets
    from ..io.setup import as_setup
    from ..simulate.uncertainty import TOPIC_LEICA_INTERMEDIATE

    setup = as_setup(setup)
    tp = setup.topics

    topic_i = intermediate_topic or TOPIC_LEICA_INTERMEDIATE
    if isinstance(baglists, (str, os.PathLike, Baglist)):
        baglists = [baglists]
    lists = [b if isinstance(b, Baglist) else parse_baglist(b) for b in baglists]
    tracks: list[CheckpointTrack] = []
    for bl in lists:
        loop_no = 0
        for entry in bl.entries:
            present = list_topics(entry.bag)
            required = (tp.odom_raw, tp.odom_filtered, tp.cmd_vel, setup.reference.topic)
            for topic in required:
                if topic not in present:
                    raise JouError(f"{entry.bag.name}: {topic}", f"topic missing from the bag (topics present: {', '.join(sorted(present)) or 'none'})")
            tables = read_topics(entry.bag, list(required) + ([topic_i] if topic_i in present else []))  # one pass
            legs, _ = extract_bag_legs(entry.bag, cmd_decimals=cmd_decimals, tables=tables, setup=setup, side=bl.side)
            loops, _ = pair_loops(legs)
            filt = tables[tp.odom_filtered]
            t_f = filt["time_ns"].to_numpy(np.int64)
            yaw = yaw_from_quaternion(*(filt[c].to_numpy(float) for c in ("qx", "qy", "qz", "qw")))
            T = se2(filt["x"].to_numpy(float), filt["y"].to_numpy(float), yaw)
            leica = tables[setup.reference.topic]
            r_main, _ = _triplets(leica)
            if topic_i in tables and len(tables[topic_i]):
                r_int, _ = _triplets(tables[topic_i])
                t_int = tables[topic_i]["time_ns"].to_numpy(np.int64)
            else:
                r_int, t_int = np.zeros((0, 3, 3)), np.zeros(0, np.int64)
            for pair in loops[: entry.loops]:
                loop_no += 1
                for leg in pair:
                    k = leg["leg"]
                    t0, t1 = leg["t_start_ns"], leg["t_end_ns"]
                    i0 = int(np.searchsorted(t_f, t0, side="right")) - 1
                    i1 = int(np.searchsorted(t_f, t1, side="right")) - 1
                    T_odo = se2_inv(T[i0]) @ T[i0 : i1 + 1]
                    path = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(T_odo[:, :2, 2], axis=0).T))])
                    P0 = pose_from_triplet(r_main[k - 1])
                    sel = np.flatnonzero((t_int > t0) & (t_int < t1))
                    idx = [int(np.searchsorted(t_f, t_int[j], side="right")) - 1 - i0 for j in sel] + [i1 - i0]
                    ends = [pose_from_triplet(r_int[j]) for j in sel] + [pose_from_triplet(r_main[k])]
                    T_ref = se2_inv(P0) @ np.array(ends)
                    idx = np.array(idx, dtype=np.int64)
                    tracks.append(CheckpointTrack(bl.title, bl.side, leg["vx"], leg["vtheta"], leg["imu_ok"], T_odo, idx,
                                           T_ref, path[idx], entry.bag.name, k, loop_no))  # fmt: skip
    if not tracks:
        raise JouError(", ".join(str(b.path) for b in lists), "no complete loop of legs found")
    return tracks


def physics_dataset(out_dir: str | os.PathLike, params: PhysicsParams, seed: int, loops: int,
                    checkpoints: Sequence[float] = (1.0, 2.0)) -> list[Path]:  # fmt: skip
    """A physics-mode simulation of experiment 3 in ``out_dir``, made once: the baglists.

    Reused when ``out_dir/.complete`` records the same parameters, seed, loops and checkpoints and
    the same simulator code (:func:`jou_lib.simulate.source_fingerprint`; the simulator is
    byte-deterministic); otherwise simulated anew (:func:`jou_lib.simulate.simulate_uncertainty`
    with ``physics=params``).
    """
    from ..simulate import simulate_uncertainty, source_fingerprint

    out = Path(out_dir)
    key = repr((params, int(seed), int(loops), tuple(float(c) for c in checkpoints), source_fingerprint()))
    marker = out / ".complete"
    if not (marker.is_file() and marker.read_text(encoding="utf-8") == key):
        if marker.exists():
            marker.unlink()
        res = simulate_uncertainty(out, seed=seed, physics=params, loops=loops, checkpoints=tuple(checkpoints))
        marker.write_text(key, encoding="utf-8")
        return sorted(res.baglists)
    return sorted(out.glob("*.baglist"))


def simulate_tracks(
    params: PhysicsParams,
    loops: int,
    rng: np.random.Generator,
    checkpoints: Sequence[float] = (1.0, 2.0),
    d: float = THESIS_D0_M,
    n_steps: int = 300,
) -> list[CheckpointTrack]:
    """Leg tracks of the five trajectories from the simulator's physics, without bags (a noise-free
    reference; the odometry on ``n_steps`` equal steps instead of 50 Hz samples)."""
    from ..simulate.uncertainty import MODEL_TRAJECTORIES

    out = []
    for name, vt in MODEL_TRAJECTORIES:
        side = "LEFT" if vt >= 0 else "RIGHT"
        for vx, v in ((0.5, vt), (-0.5, -vt)):
            A, T = odometry_paths(params, np.full(loops, vx), np.full(loops, v), d, rng, n_steps)
            lv = params.lever(side)
            G = se2(lv[0], lv[1], 0.0)
            idx = np.array([int(round(c / d * n_steps)) for c in checkpoints if 0 < c < d] + [n_steps])
            for k in range(loops):
                T_ref = se2_inv(G) @ A[k, idx] @ G
                path = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(T[k, :, :2, 2], axis=0).T))])
                out.append(CheckpointTrack(name, side, vx, v, True, T[k], idx, T_ref, path[idx], "", 0, k + 1))
    return out


def quadratic_tracks(
    model,
    loops: int,
    rng: np.random.Generator,
    checkpoints: Sequence[float] = (1.0, 2.0),
    d: float = THESIS_D0_M,
    n_steps: int = 300,
) -> list[CheckpointTrack]:
    """Leg tracks of the five trajectories with a quadratic model as the truth, without bags.

    A quadratic model (4.58) states the error only at d0, and (4.68) scales it linearly with the
    distance the odometry reports (7.1). Taken as a truth along the leg, the error e(s) =
    p(T_L(s)⁻¹ T_O(s)) after s metres of odometry is a Gaussian random walk with drift: independent
    increments of mean µ Δ/d0 and covariance Σ Δ/d0 per step Δ = d/``n_steps`` (µ, Σ the model's at
    the leg's (vx, vθ), Σ made PSD as the simulator draws it), so that e(s) ~ N(µ s/d0, Σ s/d0) —
    exactly N(µ, Σ) at the leg end, and at every distance what (4.68) says. The odometry drives the
    commanded arc (κ = vθ/vx) for exactly d metres, ``T_O(s)``; the reference is
    ``T_L(s) = T_O(s) se2(e(s))⁻¹`` (noise-free), so that the accumulator's distance is the one the
    truth is scaled with.

    This truth is the quadratic model's own account of the distance: it favours the linear scaling
    of (4.68)/(7.3) and carries no physics (a heading error does not turn into a lateral one).
    """
    from ..simulate.uncertainty import MODEL_TRAJECTORIES

    out = []
    idx = np.array([int(round(c / d * n_steps)) for c in checkpoints if 0 < c < d] + [n_steps])
    s = np.linspace(0.0, d, n_steps + 1)
    step = d / n_steps
    for name, vt in MODEL_TRAJECTORIES:
        side = "LEFT" if vt >= 0 else "RIGHT"
        for vx, v in ((0.5, vt), (-0.5, -vt)):
            mu, S = model.side(vx).mean_cov(v)
            mu = np.asarray(mu, dtype=float) / model.d0
            L = np.linalg.cholesky(nearest_psd(np.asarray(S, dtype=float) / model.d0) + 1e-18 * np.eye(3))
            incr = mu * step + rng.standard_normal((loops, n_steps, 3)) @ L.T * math.sqrt(step)
            E = np.concatenate([np.zeros((loops, 1, 3)), np.cumsum(incr, axis=1)], axis=1)[:, idx]  # (K, m, 3)
            T_O = arc(v / vx, s * np.sign(vx))  # (n + 1, 3, 3) the commanded arc, κ σ = (vθ/|vx|) s
            for k in range(loops):
                T_L = T_O[idx] @ se2_inv(se2(E[k, :, 0], E[k, :, 1], E[k, :, 2]))
                out.append(CheckpointTrack(name, side, vx, v, True, T_O, idx, T_L, s[idx], "", 0, k + 1))
    return out


def fair_consistency(truth, seed: int, loops: int = 30, train_loops: int = 20, n_steps: int = 300,
                     checkpoints: Sequence[float] = (1.0, 2.0), tracks: Sequence[CheckpointTrack] | None = None) -> dict:  # fmt: skip
    """Both models fitted to the first ``train_loops`` loops of a simulated truth and judged on the rest.

    ``truth``: :class:`PhysicsParams` (tracks from :func:`simulate_tracks`) or a quadratic model
    (:func:`quadratic_tracks`); or pass ``tracks`` (e.g. from bags, :func:`extract_tracks`). The
    quadratic model is fitted to the training legs' group statistics (4.58), the physical model to
    them and to the covariances at the intermediate checkpoints (readout free), as in notebook 05; both
    are run in the §7 accumulator over every held-out leg with both scalings
    (:func:`consistency_table`).

    Returns
    -------
    dict
        ``table`` (:func:`consistency_table` with a ``seed`` column), ``quadratic``, ``physical``
        (the fits), ``groups`` (training statistics), ``train``, ``test`` (tracks).
    """
    from ..pipeline.groups import group_statistics
    from ..models.quadratic import fit_model

    rng = np.random.default_rng(seed)
    if tracks is None:
        make = simulate_tracks if isinstance(truth, PhysicsParams) else quadratic_tracks
        tracks = make(truth, loops, rng, checkpoints=checkpoints, n_steps=n_steps)
    train = [t for t in tracks if t.loop <= train_loops]
    test = [t for t in tracks if t.loop > train_loops]
    if not train or not test:
        raise JouError("fair_consistency", f"loops 1 … {train_loops} fit and the rest are held out: one of the two is empty")
    groups, _ = group_statistics(tracks_legs(train), outlier_alpha=None)
    quad = fit_model(groups)
    phys = fit_physical_model(groups, readout=True, cov_groups=checkpoint_groups(train))
    table = consistency_table({"quadratic": quad, "physical": phys}, test)
    table.insert(0, "seed", int(seed))
    return {"table": table, "quadratic": quad, "physical": phys, "groups": groups, "train": train, "test": test}


def tracks_legs(tracks: Sequence[CheckpointTrack], d0: float = THESIS_D0_M) -> pd.DataFrame:
    """The leg-end errors of tracks as a legs table (trajectory, vx, vtheta, imu_ok, e_*, distance,
    d0, side, loop), e.g. for :func:`jou_lib.pipeline.groups.group_statistics`; ``d0`` (m) is the leg length
    the legs were driven for."""
    rows = []
    for t in tracks:
        e = t.errors[-1]
        rows.append({"trajectory": t.trajectory, "side": t.side, "bag": t.bag, "leg": t.leg, "loop": t.loop,
                     "direction": t.direction, "vx": t.vx, "vtheta": t.vtheta, "imu_ok": t.imu_ok,
                     "e_x": e[0], "e_y": e[1], "e_theta": e[2], "distance": float(t.distance[-1]), "d0": float(d0)})  # fmt: skip
    return pd.DataFrame(rows)


def checkpoint_groups(tracks: Sequence[CheckpointTrack], decimals: int = 1) -> list[GroupStats]:
    """Group statistics of the errors at the intermediate checkpoints of tracks (not the leg end), one
    per (trajectory, vx, vθ, checkpoint); ``d0`` is the checkpoint's median odometry distance rounded
    to ``decimals`` (m). For :func:`jou_lib.models.physical.fit_physical_model`'s ``cov_groups``."""
    buckets: dict = {}
    for t in tracks:
        for c in range(len(t.index) - 1):
            buckets.setdefault((t.trajectory, t.vx, t.vtheta, t.imu_ok, c), []).append((t.errors[c], t.distance[c]))
    out = []
    for (traj, vx, vt, ok, c), items in buckets.items():
        if len(items) < 4:
            continue
        E = np.array([e for e, _ in items])
        mu, S = mean_and_covariance(E)
        d = round(float(np.median([dd for _, dd in items])), decimals)
        out.append(GroupStats(traj, vx, vt, ok, len(E), 0, d, *mu, *cov_to_vec(S), source=f"checkpoint {c + 1}"))
    return out


def accumulate_tracks(model, tracks: Sequence[CheckpointTrack], scaling: str = "linear") -> pd.DataFrame:
    """Run the §7 accumulator over each track from its start and compare it with the reference.

    The leg start plays the SLAM update (Σ = 0 there). At each checkpoint the residual is
    ``r = p(T_L⁻¹ T̂)`` with T̂ the accumulator's corrected pose and Σ its covariance; for a physical
    model, whose corrected pose is the robot's, the reference frame's motion is predicted as
    ``G⁻¹ T̂ G`` (G its lever arm on the track's side) and ``Σ_r = Ad(G⁻¹) Σ Ad(G⁻¹)ᵀ``.

    Returns
    -------
    DataFrame
        One row per (track, checkpoint): trajectory, side, vx, vtheta, loop, checkpoint (its index
        from 1; the last is the leg end), distance, r_x, r_y, r_theta, the six Σ entries ``s_*``,
        nees.
    """
    physics = getattr(model, "params", None)
    rows = []
    for tr in tracks:
        acc = UncertaintyAccumulator(model, scaling=scaling)
        poses = p(tr.T_odo)
        want = {int(i): c for c, i in enumerate(tr.index)}
        res = {}
        for i, pose in enumerate(poses):
            st = acc.step(pose, tr.vx, tr.vtheta, tr.imu_ok)
            if i in want:
                res[want[i]] = (st.pose, st.cov)
        for c in range(len(tr.index)):
            pose, S = res[c]
            T_hat = se2(*pose)
            if physics is not None:
                lv = physics.lever(tr.side)
                G = se2(lv[0], lv[1], 0.0)
                T_hat = se2_inv(G) @ T_hat @ G
                J = adjoint(se2_inv(G))
                S = J @ S @ J.T
            r = p(se2_inv(tr.T_ref[c]) @ T_hat)
            rows.append({"trajectory": tr.trajectory, "side": tr.side, "vx": tr.vx, "vtheta": tr.vtheta,
                         "loop": tr.loop, "checkpoint": c + 1, "distance": float(tr.distance[c]),
                         "r_x": r[0], "r_y": r[1], "r_theta": r[2],
                         **{f"s_{k[2:]}": v for k, v in zip(COV_KEYS, cov_to_vec(S))},
                         "nees": float(nees(r[None], S[None])[0]) if np.linalg.eigvalsh(S)[0] > 0 else math.inf})  # fmt: skip
    return pd.DataFrame(rows)


def consistency_table(models: dict, tracks: Sequence[CheckpointTrack], scalings: Sequence[str] = ("linear", "compounded"),
                      level: float = 0.95, return_residuals: bool = False):  # fmt: skip
    """Consistency of each (model, scaling) on held-out tracks, per checkpoint distance.

    Returns one row per (model, scaling, checkpoint): the median distance, n, the average NEES with
    its χ² bounds and whether it lies inside them, and the fraction of legs inside the ``level``
    region with its Wilson interval. With ``return_residuals``: ``(table, residuals)``, the
    per-checkpoint rows of :func:`accumulate_tracks` with the model and scaling.
    """
    rows, parts = [], []
    for name, model in models.items():
        for sc in scalings:
            res = accumulate_tracks(model, tracks, sc)
            res.insert(0, "scaling", sc)
            res.insert(0, "model", name)
            parts.append(res)
            for c, sub in res.groupby("checkpoint"):
                r = sub[["r_x", "r_y", "r_theta"]].to_numpy()
                S = vec_to_cov(sub[[f"s_{k[2:]}" for k in COV_KEYS]].to_numpy())
                rows.append({"model": name, "scaling": sc, "checkpoint": int(c), "distance": float(sub["distance"].median()),
                             **consistency(r, S, level)})  # fmt: skip
    df = pd.DataFrame(rows)
    return (df, pd.concat(parts, ignore_index=True)) if return_residuals else df
