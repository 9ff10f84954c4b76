"""Inference when the observations come in clusters, and a family of tests.

Legs of one trial share the trial's clock offset, its body yaw, its gyro bias and its floor: they are
not independent draws, and a χ²(3n)/n bound on the average NEES of n legs, or a standard error
``sd/√n``, treats them as if they were. Here the **cluster** (a trial, a bag, a session) is the
independent unit:

* :func:`cluster_robust_mean` — the mean of per-observation values with a cluster-robust standard
  error: by default **CR2** (Bell & McCaffrey 2002), ``Var x̄ = Σ_g S_g² / (1 − n_g/N) / N²`` for the
  cluster sums of deviations ``S_g`` of G clusters of ``n_g`` observations (N in all), with the
  **Bell–McCaffrey degrees of freedom** of the t interval (Imbens & Kolesár 2016; for equal cluster
  sizes exactly G − 1, and CR2 is then CR1); ``method='CR1'`` gives the sandwich with the factor
  G/(G − 1) (Liang & Zeger 1986; Cameron & Miller 2015) and G − 1 degrees of freedom. Beside it the
  naive ``s²/N`` and the **design effect** (their ratio; 1 + (m − 1)ρ for clusters of m observations
  with intra-cluster correlation ρ). For clusters of equal size the variance is exactly
  ``s²(x̄_g)/G``, the variance of the mean of the G cluster means: the test is then the one-sample t
  test of the cluster means. No standard error or interval with fewer than :data:`MIN_CLUSTERS`
  clusters (two clusters give one degree of freedom: an interval with no information in it).
* :func:`cr2_regression` — the same for a (linearised) least-squares fit ``r = y − Xβ``: the CR1
  and CR2 covariances of β, the Bell–McCaffrey degrees of freedom of each coefficient and the
  **cluster jackknife** (each cluster left out in turn, in closed form for the linear fit).
* :func:`clustered_mean_test` — that interval and a two-sided t(G − 1) test of a stated mean.
* :func:`clustered_anees` — the average NEES of held-out legs tested with the trial as the unit. A
  leg whose covariance is not valid (NEES = ∞) is a **failure** of that model, counted, never dropped
  silently; the average over the valid legs is reported beside it for reading only. What the design
  can detect is said: at the spread between the units, the smallest ANEES the test could reject
  (:func:`detectable_anees`); when no ANEES could be (or with fewer than :data:`MIN_CLUSTERS` units)
  the verdict is 'untestable here', not 'not rejected'.
* :func:`holm` — Holm's step-down adjustment of the p-values of a family of tests (Holm 1979), so
  that "k of the tests reject" over several models, scalings and distances is a statement at a
  family-wise level, not a ranking by counting.

With few clusters (five trials) these tests are weak and the t approximation rough (NEES values are
skewed): a test that does not reject says that these data cannot tell, not that the covariance is
right; and where the units disagree by as much as their mean, no ANEES at all could be rejected
('untestable here'). Pure numpy/scipy.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["MIN_CLUSTERS", "METHODS", "cluster_robust_mean", "clustered_mean_test", "cr2_regression", "detectable_anees",
           "clustered_anees", "holm"]

#: Fewer clusters than this: no standard error, no interval, no test.
MIN_CLUSTERS = 3
#: The cluster-robust variances: CR2 with Bell–McCaffrey degrees of freedom (default), or CR1 with G − 1.
METHODS = ("CR2", "CR1")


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


def _inv_sqrt_one_minus(s2: NDArray[np.float64]) -> NDArray[np.float64]:
    """The factors f of ``(I − H_gg)^(-1/2) = I + U diag(f − 1) Uᵀ`` for ``H_gg = U diag(s2) Uᵀ`` (rank
    ≤ k): ``f = (1 − s2)^(-1/2)``, 0 where a cluster alone determines a direction (leverage 1: the
    Moore–Penrose inverse square root, as Pustejovsky & Tipton 2018)."""
    rest = 1.0 - s2
    return np.where(rest > 1e-10, 1.0 / np.sqrt(np.maximum(rest, 1e-300)), 0.0)


def cr2_regression(X: ArrayLike, r: ArrayLike, clusters: ArrayLike) -> dict:
    """Cluster-robust covariances of a least-squares fit ``β̂ = (XᵀX)⁻¹Xᵀy`` with residuals ``r``.

    Parameters
    ----------
    X : array (n, k)
        The (whitened) design, or the Jacobian of a nonlinear fit at its optimum (the linearised fit).
    r : array (n,)
        The (whitened) residuals at the fit.
    clusters : array (n,)
        Each row's cluster.

    Returns
    -------
    dict
        ``clusters`` (G); ``cr1`` (k, k): ``B Σ_g X_gᵀ r_g r_gᵀ X_g B · G/(G − 1)`` with ``B = (XᵀX)⁻¹``;
        ``cr2`` (k, k): the same with ``r_g`` replaced by ``A_g r_g``, ``A_g = (I − H_gg)^(-1/2)`` and
        ``H_gg = X_g B X_gᵀ`` (Bell & McCaffrey 2002); ``dof`` (k,): the Bell–McCaffrey degrees of
        freedom of each coefficient, ``(Σλ)²/Σλ²`` for the eigenvalues λ of ``GᵀG``, G's column g being
        ``(I − H)_{·g} A_g X_g B e_j`` (Imbens & Kolesár 2016, with a working model of independent
        rows of equal variance); ``jackknife`` (k, k): ``(G − 1)/G Σ_g (β̂₋g − β̄)(β̂₋g − β̄)ᵀ`` of the
        fits without cluster g, ``β̂₋g = β̂ − B X_gᵀ (I − H_gg)⁻¹ r_g`` (exact for the linear fit);
        ``leave_out`` (G, k): the changes β̂₋g − β̂. NaN with one cluster.

    The per-cluster matrices are never formed: ``H_gg`` has rank ≤ k, so each cluster needs one thin
    SVD of ``X_g B^(1/2)`` (n_g × k) and the Gram matrix GᵀG (G × G) follows from k-vectors.
    """
    X = np.asarray(X, dtype=float)
    X = X[:, None] if X.ndim == 1 else X
    r = np.asarray(r, dtype=float).ravel()
    g = np.asarray(clusters).ravel()
    if not (len(X) == len(r) == len(g)) or len(r) == 0:
        raise ValueError(f"{len(X)} rows of X, {len(r)} residuals, {len(g)} cluster labels: need as many, at least one")
    _, inv = np.unique(g.astype(str), return_inverse=True)
    G, k = int(inv.max()) + 1, X.shape[1]
    XtX = X.T @ X
    B = np.linalg.inv(XtX)
    nan = np.full((k, k), np.nan)
    if G < 2:
        return {"clusters": G, "cr1": nan, "cr2": nan.copy(), "dof": np.full(k, np.nan), "jackknife": nan.copy(),
                "leave_out": np.full((G, k), np.nan)}  # fmt: skip
    w, V = np.linalg.eigh(B)
    Bh = (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T  # B^(1/2)
    order = np.argsort(inv, kind="stable")
    bounds = np.searchsorted(inv[order], np.arange(G + 1))
    u1, u2 = np.zeros((G, k)), np.zeros((G, k))
    loo = np.zeros((G, k))
    P = []  # per cluster: A_g X_g B (n_g, k), the columns of G before (I − H)
    for c in range(G):
        rows = order[bounds[c]:bounds[c + 1]]
        Xg, rg = X[rows], r[rows]
        U, sv, _ = np.linalg.svd(Xg @ Bh, full_matrices=False)
        s2 = sv**2
        f = _inv_sqrt_one_minus(s2)
        Ar = rg + U @ ((f - 1.0) * (U.T @ rg))
        u1[c] = Xg.T @ rg
        u2[c] = Xg.T @ Ar
        # (I − H_gg)⁻¹ r_g = r_g + U diag(f² − 1) Uᵀ r_g (f = 0 where the leverage is 1: pseudo-inverse)
        loo[c] = -B @ (Xg.T @ (rg + U @ ((f**2 - 1.0) * (U.T @ rg))))
        XB = Xg @ B
        P.append((rows, XB + U @ ((f - 1.0)[:, None] * (U.T @ XB))))
    cr1 = B @ (u1.T @ u1) @ B * G / (G - 1)
    cr2 = B @ (u2.T @ u2) @ B
    dof = np.zeros(k)
    for j in range(k):
        p = [(rows, A[:, j]) for rows, A in P]
        W = np.array([B @ (X[rows].T @ pj) for rows, pj in p])  # (G, k): w_g = B X_gᵀ p_g
        # (GᵀG)_gh = δ_gh p_g·p_g − p_g·(X_g w_h) − p_h·(X_h w_g) + w_gᵀ XᵀX w_h
        C = np.array([X[rows].T @ pj for rows, pj in p])  # (G, k): X_gᵀ p_g
        gram = -C @ W.T
        gram = gram + gram.T + W @ XtX @ W.T
        gram[np.diag_indices(G)] += np.array([pj @ pj for _, pj in p])
        lam = np.linalg.eigvalsh(gram)
        dof[j] = float(lam.sum() ** 2 / np.sum(lam**2)) if np.sum(lam**2) > 0 else math.nan
    centred = loo - loo.mean(axis=0)
    jack = (G - 1) / G * centred.T @ centred
    return {"clusters": G, "cr1": cr1, "cr2": cr2, "dof": dof, "jackknife": jack, "leave_out": loo}


def cluster_robust_mean(values: ArrayLike, clusters: ArrayLike, level: float = 0.95, method: str = "CR2") -> dict:
    """The mean of ``values`` with a standard error that treats the ``clusters``, not the values, as
    independent (module docstring).

    Parameters
    ----------
    values : array (N,)
        Finite per-observation values (e.g. each leg's NEES).
    clusters : array (N,)
        Each value's cluster label (e.g. its trial).
    level : float
        Of the t interval.
    method : {'CR2', 'CR1'}
        CR2 with Bell–McCaffrey degrees of freedom, or CR1 with G − 1.

    Returns
    -------
    dict
        ``mean``, ``se`` (of ``method``), ``se_naive`` (s/√N), ``design_effect`` (se²/se_naive²),
        ``n``, ``clusters`` (G), ``dof``, ``lo``, ``hi``, ``method``, ``se_jackknife`` (the cluster
        jackknife's, for reading). With fewer than :data:`MIN_CLUSTERS` clusters the standard error is
        not given: ``se``, ``lo``, ``hi``, ``design_effect`` and ``dof`` are NaN.
    """
    from scipy import stats

    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    x, inv, G = _clusters(values, clusters)
    N = len(x)
    m = float(x.mean())
    se_naive = float(x.std(ddof=1) / math.sqrt(N)) if N > 1 else math.nan
    out = {"mean": m, "se": math.nan, "se_naive": se_naive, "design_effect": math.nan, "n": N, "clusters": G,
           "dof": math.nan, "lo": math.nan, "hi": math.nan, "method": method, "se_jackknife": math.nan}  # fmt: skip
    if G < MIN_CLUSTERS:
        return out
    score = np.bincount(inv, weights=x - m, minlength=G)  # each cluster's sum of deviations
    n_g = np.bincount(inv, minlength=G).astype(float)
    # the jackknife of the mean: the mean without cluster g is (N x̄ − T_g)/(N − n_g)
    t_g = np.bincount(inv, weights=x, minlength=G)
    loo = (N * m - t_g) / (N - n_g)
    out["se_jackknife"] = float(math.sqrt((G - 1) / G * np.sum((loo - loo.mean()) ** 2)))
    if method == "CR1":
        se, dof = math.sqrt(G / (G - 1) * float(score @ score) / N**2), float(G - 1)
    else:
        # X = 1: H_gg = 11ᵀ/N, A_g 1 = 1/√(1 − n_g/N); the Bell–McCaffrey Gram matrix in closed form
        a = 1.0 / (N * np.sqrt(1.0 - n_g / N))
        se = math.sqrt(float(np.sum((a * score) ** 2)))
        gram = np.diag(n_g * a**2) - np.outer(a * n_g, a * n_g) / N
        lam = np.linalg.eigvalsh(gram)
        dof = float(lam.sum() ** 2 / np.sum(lam**2))
    q = float(stats.t.ppf(0.5 + level / 2, dof))
    out.update(se=se, lo=m - q * se, hi=m + q * se, dof=dof,
               design_effect=(se / se_naive) ** 2 if se_naive > 0 else math.nan)  # fmt: skip
    return out


def clustered_mean_test(values: ArrayLike, clusters: ArrayLike, null: float, level: float = 0.95, method: str = "CR2") -> dict:
    """:func:`cluster_robust_mean` and the two-sided test of ``mean = null``: ``t = (x̄ − null)/se``
    against t(dof); adds ``t`` and ``p`` (NaN with fewer than :data:`MIN_CLUSTERS` clusters)."""
    from scipy import stats

    out = cluster_robust_mean(values, clusters, level, method)
    if not math.isfinite(out["se"]) or out["se"] == 0:
        return out | {"t": math.nan, "p": math.nan}
    t = (out["mean"] - null) / out["se"]
    return out | {"t": t, "p": float(2 * stats.t.sf(abs(t), out["dof"]))}


def detectable_anees(se: float, mean: float, dof: float, dim: int = 3, level: float = 0.95) -> float:
    """The smallest average NEES the two-sided t test could reject at the units' observed spread.

    A covariance too small by a factor c scales every NEES, their mean and the units' spread by c: the
    relative standard error ``ρ = se/mean`` does not depend on c. The test rejects ``mean = dim`` when
    ``(A − dim)/(ρA) > t``, i.e. for an ANEES ``A > dim/(1 − tρ)``; with ``tρ ≥ 1`` no ANEES can be
    rejected (∞: the design cannot tell a consistent model from any other). NaN without a standard
    error.
    """
    from scipy import stats

    if not (math.isfinite(se) and math.isfinite(mean) and math.isfinite(dof)) or mean <= 0 or dof <= 0:
        return math.nan
    tq = float(stats.t.ppf(0.5 + level / 2, dof))
    rho = se / mean
    return math.inf if tq * rho >= 1 else dim / (1 - tq * rho)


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
        1 − level), 'untestable here' (fewer than :data:`MIN_CLUSTERS` units, or no ANEES could be
        rejected at the units' spread: ``detectable`` is ∞) or 'not rejected' — before any correction
        for multiple tests (:func:`holm`); ``detectable``: :func:`detectable_anees`.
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
                   **{k: test[k] for k in ("se", "se_naive", "design_effect", "lo", "hi", "t", "p", "dof")})  # fmt: skip
    else:
        out.update(anees=math.nan, trials_tested=0, se=math.nan, se_naive=math.nan, design_effect=math.nan,
                   lo=math.nan, hi=math.nan, t=math.nan, p=math.nan, dof=math.nan)  # fmt: skip
    out["detectable"] = detectable_anees(out["se"], out["anees"], out["dof"], dim, level)
    out["naive_inside"] = bool(out["failed"] == 0 and lo <= out["anees"] <= hi)
    if out["failed"]:
        out["verdict"] = "fails"
    elif math.isfinite(out["p"]) and out["p"] < 1 - level:
        out["verdict"] = "rejected"
    elif not math.isfinite(out["p"]) or not out["detectable"] < math.inf:
        out["verdict"] = "untestable here"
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
