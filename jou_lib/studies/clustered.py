"""Inference when the observations come in clusters, and a family of tests.

Legs of one trial share the trial's clock offset, its body yaw, its gyro bias and its floor: they are
not independent draws, and a χ²(3n)/n bound on the average NEES of n legs, or a standard error
``sd/√n``, treats them as if they were. Here the **cluster** (a trial, a bag, a session) is the
independent unit:

* :func:`cluster_robust_mean` — the mean of per-observation values with the cluster-robust
  (sandwich, CR1) standard error ``Var x̄ = G/(G − 1) · Σ_g (Σ_{i∈g} (x_i − x̄))² / N²`` for G
  clusters of N observations in all (Liang & Zeger 1986; Cameron & Miller 2015, with the small-sample
  factor G/(G − 1)), the naive ``s²/N`` beside it, the **design effect** (their ratio; 1 + (m − 1)ρ
  for clusters of m observations with intra-cluster correlation ρ), and a t interval with G − 1
  degrees of freedom. For clusters of equal size the CR1 variance is exactly ``s²(x̄_g)/G``, the
  variance of the mean of the G cluster means: the test is then the one-sample t test of the
  cluster means.
* :func:`clustered_mean_test` — that interval and a two-sided t(G − 1) test of a stated mean.
* :func:`clustered_anees` — the average NEES of held-out legs tested with the trial as the unit. A
  leg whose covariance is not valid (NEES = ∞) is a **failure** of that model, counted, never dropped
  silently; the average over the valid legs is reported beside it for reading only.
* :func:`holm` — Holm's step-down adjustment of the p-values of a family of tests (Holm 1979), so
  that "k of the tests reject" over several models, scalings and distances is a statement at a
  family-wise level, not a ranking by counting.

With few clusters (five trials) these tests are weak and the t approximation rough (NEES values are
skewed): a test that does not reject says that these data cannot tell, not that the covariance is
right. Pure numpy/scipy.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["cluster_robust_mean", "clustered_mean_test", "clustered_anees", "holm"]


def _clusters(values: ArrayLike, clusters: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.int64], int]:
    x = np.asarray(values, dtype=float).ravel()
    g = np.asarray(clusters).ravel()
    if len(x) != len(g):
        raise ValueError(f"{len(x)} values but {len(g)} cluster labels")
    if len(x) == 0:
        raise ValueError("no values")
    if not np.all(np.isfinite(x)):
        raise ValueError("values must be finite (count a failure apart, e.g. clustered_anees)")
    _, inv = np.unique(g.astype(str), return_inverse=True)
    return x, inv.astype(np.int64), int(inv.max()) + 1


def cluster_robust_mean(values: ArrayLike, clusters: ArrayLike, level: float = 0.95) -> dict:
    """The mean of ``values`` with a standard error that treats the ``clusters``, not the values, as
    independent (module docstring).

    Parameters
    ----------
    values : array (N,)
        Finite per-observation values (e.g. each leg's NEES).
    clusters : array (N,)
        Each value's cluster label (e.g. its trial).
    level : float
        Of the t interval (G − 1 degrees of freedom).

    Returns
    -------
    dict
        ``mean``, ``se`` (CR1), ``se_naive`` (s/√N), ``design_effect`` (se²/se_naive²), ``n``,
        ``clusters`` (G), ``dof`` (G − 1), ``lo``, ``hi``. With one cluster the standard error is
        not estimable: ``se``, ``lo``, ``hi`` and ``design_effect`` are NaN.
    """
    from scipy import stats

    x, inv, G = _clusters(values, clusters)
    N = len(x)
    m = float(x.mean())
    se_naive = float(x.std(ddof=1) / math.sqrt(N)) if N > 1 else math.nan
    out = {"mean": m, "se": math.nan, "se_naive": se_naive, "design_effect": math.nan, "n": N, "clusters": G,
           "dof": G - 1, "lo": math.nan, "hi": math.nan}  # fmt: skip
    if G < 2:
        return out
    score = np.bincount(inv, weights=x - m, minlength=G)  # each cluster's sum of deviations
    se = math.sqrt(G / (G - 1) * float(score @ score) / N**2)
    q = float(stats.t.ppf(0.5 + level / 2, G - 1))
    out.update(se=se, lo=m - q * se, hi=m + q * se,
               design_effect=(se / se_naive) ** 2 if se_naive > 0 else math.nan)  # fmt: skip
    return out


def clustered_mean_test(values: ArrayLike, clusters: ArrayLike, null: float, level: float = 0.95) -> dict:
    """:func:`cluster_robust_mean` and the two-sided test of ``mean = null``: ``t = (x̄ − null)/se``
    against t(G − 1); adds ``t`` and ``p`` (NaN with one cluster)."""
    from scipy import stats

    out = cluster_robust_mean(values, clusters, level)
    if not math.isfinite(out["se"]) or out["se"] == 0:
        return out | {"t": math.nan, "p": math.nan}
    t = (out["mean"] - null) / out["se"]
    return out | {"t": t, "p": float(2 * stats.t.sf(abs(t), out["dof"]))}


def clustered_anees(nees: ArrayLike, clusters: ArrayLike, dim: int = 3, level: float = 0.95) -> dict:
    """The average NEES of held-out legs, with the trial (``clusters``) as the independent unit.

    Parameters
    ----------
    nees : array (N,)
        Each leg's NEES rᵀΣ⁻¹r; ``inf`` (or NaN) where the model gave no valid Σ.
    clusters : array (N,)
        Each leg's trial.
    dim : int
        Degrees of freedom of one NEES (3 for x, y, θ): a consistent covariance has mean NEES ``dim``.
    level : float
        Of the intervals and of the naive χ² bounds.

    Returns
    -------
    dict
        ``n`` (legs), ``trials`` (clusters), ``failed`` (legs without a valid Σ), ``failed_trials``;
        ``anees`` (the mean over the valid legs, NaN when none), ``anees_lo``/``anees_hi`` (the naive
        χ²(dim·n)/n bounds of all n legs as if independent) and ``naive_inside`` (False when a leg
        failed); the cluster-robust ``se``, ``se_naive``, ``design_effect``, ``lo``, ``hi``, ``t``,
        ``p`` of ``mean = dim`` over the valid legs (:func:`clustered_mean_test`) and
        ``trials_tested`` (their clusters); ``verdict``: 'fails' (a leg failed), 'rejected' (p below
        1 − level) or 'not rejected' — before any correction for multiple tests (:func:`holm`).
    """
    from .validation import anees_bounds

    e = np.asarray(nees, dtype=float).ravel()
    g = np.asarray(clusters).ravel()
    if len(e) != len(g) or len(e) == 0:
        raise ValueError(f"{len(e)} NEES values and {len(g)} cluster labels: need as many, at least one")
    ok = np.isfinite(e)
    lo, hi = anees_bounds(len(e), dim, level)
    out = {"n": len(e), "trials": len(set(g.astype(str))), "failed": int((~ok).sum()),
           "failed_trials": len(set(g[~ok].astype(str))), "anees_lo": lo, "anees_hi": hi}  # fmt: skip
    if ok.any():
        test = clustered_mean_test(e[ok], g[ok], float(dim), level)
        out.update(anees=test["mean"], trials_tested=test["clusters"],
                   **{k: test[k] for k in ("se", "se_naive", "design_effect", "lo", "hi", "t", "p")})  # fmt: skip
    else:
        out.update(anees=math.nan, trials_tested=0, se=math.nan, se_naive=math.nan, design_effect=math.nan,
                   lo=math.nan, hi=math.nan, t=math.nan, p=math.nan)  # fmt: skip
    out["naive_inside"] = bool(out["failed"] == 0 and lo <= out["anees"] <= hi)
    if out["failed"]:
        out["verdict"] = "fails"
    elif math.isfinite(out["p"]) and out["p"] < 1 - level:
        out["verdict"] = "rejected"
    else:
        out["verdict"] = "not rejected"
    return out


def holm(pvalues: ArrayLike) -> NDArray[np.float64]:
    """Holm's step-down adjusted p-values of a family of tests, in the order given.

    Sorted ascending, ``p̃_(i) = max_{j ≤ i} min(1, (m − j + 1) p_(j))`` for m tests; rejecting where
    ``p̃ < α`` controls the family-wise error rate at α. NaN (a test not made) stays NaN and is not
    counted in m.

    >>> holm([0.01, 0.04, 0.03, 0.005]).round(3).tolist()
    [0.03, 0.06, 0.06, 0.02]
    """
    p = np.asarray(pvalues, dtype=float).ravel()
    out = np.full(len(p), np.nan)
    idx = np.flatnonzero(~np.isnan(p))
    if len(idx) == 0:
        return out
    if np.any((p[idx] < 0) | (p[idx] > 1)):
        raise ValueError("p-values must lie in [0, 1]")
    m = len(idx)
    order = idx[np.argsort(p[idx], kind="stable")]
    adj = np.minimum(1.0, (m - np.arange(m)) * p[order])
    out[order] = np.maximum.accumulate(adj)
    return out
