"""Real tests of the project's two stated rules against a synthetic truth.

The checks in notebook 03 that the pipeline finds the simulator's IMU state on every leg and
removes exactly the injected outliers hold by construction: the simulator passes the encoder
odometry through bit for bit when the IMU is not initialised, and injects its outliers 10 σ off.
This module measures the rules where they can fail:

* **the outlier rule** of :func:`jou_lib.pipeline.legs.group_statistics` (leave-one-out Hotelling T²,
  exact F, Bonferroni over the n legs of a group at ``alpha``, repeated): its *power* to remove
  one leg displaced by k Mahalanobis units and its *false-alarm rate* (a group loses a leg that is
  not the outlier), by Monte Carlo over Gaussian groups of given sizes and covariances
  (:func:`outlier_power_study`), beside the closed form of one test (:func:`single_test_power`,
  noncentral F); :func:`outlier_rule` is the same rule vectorised over replicate groups;
* **the §7 IMU-state rule** of :func:`jou_lib.pipeline.extract.extract_legs` under an IMU that starts late
  or fails within a bag (:func:`imu_outage_study`, simulated bags with
  :class:`jou_lib.simulate.uncertainty.ImuOutage`), including the leg that straddles the change.

Everything but :func:`imu_outage_study` is pure (numpy, scipy). Errors are (…, n, 3) arrays of
``[e_x, e_y, e_θ]`` in m, m, rad, one row per leg.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy import stats as _sps

from ..core.statistics import GroupStats

__all__ = [
    "OUTLIER_DIRECTIONS",
    "proportion_interval",
    "outlier_rule",
    "inject_outlier",
    "single_test_power",
    "outlier_power_study",
    "imu_outage_study",
    "outage_summary",
]

#: How :func:`inject_outlier` displaces a leg: ``'random'`` — k Mahalanobis units in a direction
#: drawn uniformly in the whitened space (the rule is affine invariant, so only k matters);
#: ``'e_y'`` — k marginal standard deviations √Σ_yy along e_y, the simulator's convention
#: (:data:`jou_lib.simulate.uncertainty.OUTLIER_SIGMAS`), which is k·√(Σ_yy (Σ⁻¹)_yy) ≥ k
#: Mahalanobis units.
OUTLIER_DIRECTIONS = ("random", "e_y")


def proportion_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Clopper–Pearson (exact) confidence interval of a binomial proportion k/n.

    The beta quantiles ``[B(a; k, n − k + 1), B(1 − a; k + 1, n − k)]``, a = (1 − level)/2 (the
    interval of ``scipy.stats.binomtest(k, n).proportion_ci(method='exact')``): it covers the true
    proportion with probability ≥ ``level`` whatever the proportion.
    """
    k, n, a = int(k), int(n), (1.0 - level) / 2
    lo = float(_sps.beta.ppf(a, k, n - k + 1)) if k > 0 else 0.0
    hi = float(_sps.beta.isf(a, k + 1, n - k)) if k < n else 1.0
    return lo, hi


def outlier_rule(errors: ArrayLike, alpha: float = 0.01) -> NDArray[np.bool_]:
    """The outlier rule of :func:`jou_lib.pipeline.legs.group_statistics`, vectorised over groups.

    For each group of N legs: every leg's leave-one-out Hotelling statistic, ``F ~ F(p, N − 1 −
    p)`` exactly for Gaussian legs (:func:`jou_lib.pipeline.legs.leave_one_out_outlier_test`); the leg with
    the smallest p-value is removed if p < alpha/N, and the test is repeated on the N − 1 left,
    while N ≥ p + 2 (all N legs share one F law, so the smallest p-value is the largest F; where
    several p-values underflow to 0, group_statistics takes the first of them, this the largest F:
    the legs removed are the same unless the group falls below p + 2 legs on the way). The
    leave-one-out distance comes in closed form from the full group: with
    the mean x̄ and scatter A = Σ (x_j − x̄)(x_j − x̄)ᵀ of the N legs, u_i = (x_i − x̄)ᵀ A⁻¹ (x_i − x̄)
    and c = N/(N − 1), Sherman–Morrison gives ``d²_i = (N − 2) c² u_i / (1 − c u_i)`` (x_i − x̄₍ᵢ₎
    = c (x_i − x̄), A₍ᵢ₎ = A − c (x_i − x̄)(x_i − x̄)ᵀ, S₍ᵢ₎ = A₍ᵢ₎/(N − 2)).

    Parameters
    ----------
    errors : array, shape (R, N, p) or (N, p)
        R groups of N legs each (m, m, rad).
    alpha : float
        Family-wise level per group; 0 or None: nothing is removed.

    Returns
    -------
    ndarray of bool, shape (R, N) or (N,)
        The legs the rule removes.
    """
    X = np.asarray(errors, dtype=float)
    single = X.ndim == 2
    if single:
        X = X[None]
    if X.ndim != 3:
        raise ValueError(f"errors must have shape (R, N, p) or (N, p), got {np.shape(errors)}")
    R, n, dim = X.shape
    removed = np.zeros((R, n), dtype=bool)
    active = np.ones(R, dtype=bool) if alpha else np.zeros(R, dtype=bool)
    for step in range(n):
        N = n - step
        if N < dim + 2 or not active.any():
            break
        idx = np.flatnonzero(active)
        if step == 0:
            pos = np.broadcast_to(np.arange(n), (R, n))
            Xa = X
        else:
            pos = np.nonzero(~removed[idx])[1].reshape(len(idx), N)  # original index of each kept leg, in order
            Xa = np.take_along_axis(X[idx], pos[..., None], axis=1)
        D = Xa - Xa.mean(axis=1, keepdims=True)
        A = np.swapaxes(D, 1, 2) @ D  # scatter matrices, (r, p, p)
        w = np.linalg.eigvalsh(A)
        ok = w[:, 0] > 1e-12 * np.maximum(w[:, -1], np.finfo(float).tiny)  # else singular: no test
        u = np.full((len(idx), N), np.nan)
        if ok.any():
            u[ok] = np.sum((D[ok] @ np.linalg.inv(A[ok])) * D[ok], axis=2)
        c = N / (N - 1)
        den = 1.0 - c * u
        with np.errstate(divide="ignore", invalid="ignore"):
            d2 = np.where(den > 1e-12, (N - 2) * c * c * u / den, np.nan)
        m = N - 1
        F = m / (m + 1) * d2 * (m - dim) / (dim * (m - 1))
        # within a group all legs have the same F(p, m − p) law, so the smallest p-value is the
        # largest F, and p < alpha/N is F > the F quantile at 1 − alpha/N
        testable = ~np.all(np.isnan(F), axis=1)
        i = np.zeros(len(idx), dtype=int)
        i[testable] = np.nanargmax(F[testable], axis=1)
        F_max = np.where(testable, F[np.arange(len(idx)), i], np.nan)
        hit = testable & (F_max > _sps.f.isf(alpha / N, dim, m - dim))
        removed[idx[hit], pos[hit, i[hit]]] = True
        active[idx[~hit]] = False
    return removed[0] if single else removed


def inject_outlier(
    errors: NDArray[np.float64], cov: ArrayLike, k: float, rng: np.random.Generator, direction: str = "random"
) -> NDArray[np.float64]:
    """A copy of ``errors`` (R, N, p) with leg 0 of every group displaced by k units.

    ``direction`` (:data:`OUTLIER_DIRECTIONS`): ``'random'`` — ``k L u`` with L the Cholesky
    factor of ``cov`` and u uniform on the unit sphere (k Mahalanobis units exactly); ``'e_y'`` —
    ``k √Σ_yy`` along e_y (component 1). The legs are exchangeable, so leg 0 stands for any.
    """
    if direction not in OUTLIER_DIRECTIONS:
        raise ValueError(f"direction must be one of {OUTLIER_DIRECTIONS}, got {direction!r}")
    X = np.array(errors, dtype=float, copy=True)
    S = np.asarray(cov, dtype=float)
    if direction == "random":
        u = rng.standard_normal((X.shape[0], X.shape[2]))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        X[:, 0] += k * u @ np.linalg.cholesky(S).T
    else:
        X[:, 0, 1] += k * np.sqrt(S[1, 1])
    return X


def single_test_power(n: int, k: float, alpha: float = 0.01, dim: int = 3) -> float:
    """Closed-form power of the rule's first test on one leg displaced by k Mahalanobis units.

    The displaced leg x against the other m = n − 1: x − x̄ ~ N(δ, (1 + 1/m) Σ) with δᵀΣ⁻¹δ = k²,
    so its leave-one-out F is noncentral F(p, m − p) with noncentrality λ = k² m/(m + 1), and
    the probability that it falls below the Bonferroni threshold alpha/n is
    ``ncf.sf(f.isf(alpha/n, p, m − p), p, m − p, λ)``. The rule's power differs from it only by
    what the repetition adds (a clean leg removed first, then the outlier at alpha/(n − 1)) and by
    a clean leg with an even smaller p-value: both of order alpha.
    """
    m = n - 1
    crit = _sps.f.isf(alpha / n, dim, m - dim)
    lam = k * k * m / (m + 1)
    if lam == 0:  # scipy's ncf is not defined at noncentrality 0: the central F
        return float(_sps.f.sf(crit, dim, m - dim))
    return float(_sps.ncf.sf(crit, dim, m - dim, lam))


def outlier_power_study(
    groups: Sequence[GroupStats] | Sequence[tuple[int, ArrayLike]],
    ks: Sequence[float] = (0.0, 3.0, 4.0, 5.0),
    n_rep: int = 2000,
    alpha: float = 0.01,
    seed: int = 0,
    direction: str = "random",
    level: float = 0.95,
) -> pd.DataFrame:
    """Power and false-alarm rate of the outlier rule (:func:`outlier_rule`) by Monte Carlo.

    For each group design (n legs, covariance Σ) and each k: ``n_rep`` groups of n i.i.d.
    N₃(0, Σ) legs, leg 0 displaced by k units (:func:`inject_outlier`; k = 0: no outlier), the
    rule applied at ``alpha``. The mean does not matter (the rule is translation invariant).

    Parameters
    ----------
    groups : GroupStats or (n, cov) pairs
        The designs; for a GroupStats, n = ``n + n_outliers`` (the legs the rule saw) and
        Σ = its covariance.
    ks : floats
        Displacements, in Mahalanobis units (``direction='random'``) or in √Σ_yy (``'e_y'``).
    n_rep, alpha, seed, direction, level
        Replicates per (group, k); the rule's level; the seed of the numpy Generator (each
        design and k draws from its own stream, ``SeedSequence([seed, group index, k index])``);
        :data:`OUTLIER_DIRECTIONS`; the confidence level of the Clopper–Pearson intervals.

    Returns
    -------
    DataFrame
        One row per (group, k): ``group`` (index), ``n``, ``k``, ``k_mahalanobis`` (the
        displacement in Mahalanobis units), ``n_rep``; ``power`` (the displaced leg removed),
        ``power_lo``, ``power_hi``; ``false_alarm`` (a group lost a leg other than leg 0),
        ``false_alarm_lo``, ``false_alarm_hi``; ``closed_form`` (:func:`single_test_power`;
        for k = 0: alpha, the Bonferroni bound of the false-alarm rate). For k = 0 ``power`` is NaN.
    """
    designs = [(g.n + g.n_outliers, g.cov) if isinstance(g, GroupStats) else (int(g[0]), np.asarray(g[1], float))
               for g in groups]  # fmt: skip
    rows = []
    for gi, (n, cov) in enumerate(designs):
        S = np.asarray(cov, dtype=float)
        L = np.linalg.cholesky(S)
        scale_ey = float(np.sqrt(S[1, 1] * np.linalg.inv(S)[1, 1]))
        for ki, k in enumerate(ks):
            rng = np.random.default_rng(np.random.SeedSequence([int(seed), gi, ki]))
            X = rng.standard_normal((n_rep, n, S.shape[0])) @ L.T
            if k:
                X = inject_outlier(X, S, float(k), rng, direction)
            removed = outlier_rule(X, alpha)
            fa = int(removed[:, 1:].any(axis=1).sum())
            k_m = float(k) * (scale_ey if direction == "e_y" else 1.0)
            row = {"group": gi, "n": n, "k": float(k), "k_mahalanobis": k_m, "n_rep": n_rep}
            if k:
                hit = int(removed[:, 0].sum())
                row |= {"power": hit / n_rep, **dict(zip(("power_lo", "power_hi"), proportion_interval(hit, n_rep, level)))}
                row["closed_form"] = single_test_power(n, k_m, alpha, S.shape[0])
            else:
                fa = int(removed.any(axis=1).sum())
                row |= {"power": np.nan, "power_lo": np.nan, "power_hi": np.nan, "closed_form": alpha}
            row |= {"false_alarm": fa / n_rep,
                    **dict(zip(("false_alarm_lo", "false_alarm_hi"), proportion_interval(fa, n_rep, level)))}  # fmt: skip
            rows.append(row)
    cols = ["group", "n", "k", "k_mahalanobis", "n_rep", "power", "power_lo", "power_hi", "closed_form",
            "false_alarm", "false_alarm_lo", "false_alarm_hi"]  # fmt: skip
    return pd.DataFrame(rows, columns=cols)


# --- the §7 IMU-state rule under an IMU outage (simulated bags) ----------------------------------


def imu_outage_study(
    out_dir: str | os.PathLike,
    truth: str | os.PathLike | Sequence[GroupStats],
    outages: Sequence,
    loops: int = 16,
    seed: int = 0,
    outlier_alpha: float = 0.01,
) -> pd.DataFrame:
    """The §7 IMU-state rule and the outlier rule on simulated bags with an IMU outage.

    For each :class:`~jou_lib.simulate.uncertainty.ImuOutage`: experiment 3 simulated from
    ``truth`` (``loops`` per segment, no injected outliers, the same ``seed`` for every outage, so
    the drawn errors are the same and only the outage differs) into ``out_dir/outage_<i>``; the
    legs extracted (:func:`jou_lib.pipeline.extract.extract_legs`), grouped with the outlier rule
    (:func:`jou_lib.pipeline.legs.group_statistics`) and matched with ``truth_legs.csv``.

    Parameters
    ----------
    out_dir : path
        A folder for the simulated bags (e.g. a temporary one).
    truth : path or sequence of GroupStats
        A STATS.csv truth; GroupStats are written to ``out_dir/truth.csv`` first.

    Returns
    -------
    DataFrame
        One row per leg: ``outage`` (index), ``kind``, ``at_leg``, ``trajectory``, ``bag``,
        ``leg``, ``loop``, ``direction``, ``imu_fraction`` (the truth: share of the leg's distance
        with the IMU working), ``imu_ok_truth`` (working all the way), ``imu_ok`` (the rule's),
        ``n_group`` (legs of the group the rule put it in), ``loo_p`` (its leave-one-out p-value in
        that group, :func:`jou_lib.pipeline.legs.leave_one_out_outlier_test`, NaN for groups under 5 legs),
        ``removed`` (by the outlier rule), ``e_x, e_y, e_theta`` (extracted, m, m, rad).
    """
    from ..pipeline.extract import extract_legs
    from ..pipeline.groups import GROUP_KEYS, group_statistics, leave_one_out_outlier_test, outlier_mask
    from ..io.baglist import parse_baglist
    from ..simulate.uncertainty import simulate_uncertainty
    from ..io.formats import write_stats

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not isinstance(truth, (str, os.PathLike)):
        write_stats(list(truth), out / "truth.csv")
        truth = out / "truth.csv"
    frames = []
    for j, outage in enumerate(outages):
        sim = simulate_uncertainty(out / f"outage_{j}", seed=seed, truth=truth, loops=loops, outliers=False, imu_outage=outage)
        legs = extract_legs([parse_baglist(b) for b in sim.baglists], progress=False)
        _, removals = group_statistics(legs, outlier_alpha=outlier_alpha)
        legs = legs.assign(removed=outlier_mask(legs, removals), loo_p=np.nan)
        sizes = legs.groupby(list(GROUP_KEYS), sort=False)["leg"].transform("size")
        legs["n_group"] = sizes.to_numpy()
        for _, grp in legs.groupby(list(GROUP_KEYS), sort=False):
            if len(grp) >= 5:
                legs.loc[grp.index, "loo_p"] = leave_one_out_outlier_test(grp[["e_x", "e_y", "e_theta"]].to_numpy(float))[3]
        truth_legs = pd.read_csv(sim.truth_legs)[["trajectory", "bag", "loop", "direction", "imu_ok", "imu_fraction"]]
        both = legs.merge(truth_legs, on=["trajectory", "bag", "loop", "direction"], suffixes=("", "_truth"), validate="one_to_one")
        both.insert(0, "at_leg", float(outage.at_leg))
        both.insert(0, "kind", outage.kind)
        both.insert(0, "outage", j)
        frames.append(both)
    cols = ["outage", "kind", "at_leg", "trajectory", "bag", "leg", "loop", "direction", "imu_fraction", "imu_ok_truth",
            "imu_ok", "n_group", "loo_p", "removed", "e_x", "e_y", "e_theta"]  # fmt: skip
    return pd.concat(frames, ignore_index=True)[cols]


def outage_summary(study: pd.DataFrame) -> pd.DataFrame:
    """Per outage of :func:`imu_outage_study`: how the rules treat whole and straddling legs.

    Columns: ``outage, kind, at_leg``; ``whole_legs`` (legs with the IMU working all the way or
    not at all), ``whole_agree`` (of them, the rule's state = the truth's); ``straddling`` (legs
    with 0 < imu_fraction < 1), ``straddling_ok`` (of them, called initialised by the rule),
    ``straddling_removed`` (of them, removed by the outlier rule), ``fraction`` (the straddling
    legs' imu_fraction, comma-separated).
    """
    rows = []
    for (j, kind, at), g in study.groupby(["outage", "kind", "at_leg"], sort=False):
        whole = g[(g["imu_fraction"] == 0) | (g["imu_fraction"] == 1)]
        mid = g[(g["imu_fraction"] > 0) & (g["imu_fraction"] < 1)]
        rows.append({
            "outage": j, "kind": kind, "at_leg": at, "whole_legs": len(whole),
            "whole_agree": int((whole["imu_ok"] == whole["imu_ok_truth"]).sum()), "straddling": len(mid),
            "straddling_ok": int(mid["imu_ok"].sum()), "straddling_removed": int(mid["removed"].sum()),
            "fraction": ", ".join(f"{f:.2f}" for f in mid["imu_fraction"]),
        })  # fmt: skip
    return pd.DataFrame(rows)
