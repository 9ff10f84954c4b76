"""Group statistics of legs (eqs. 4.55–4.56) with a stated outlier rule: the legs of one
(trajectory, vx, vθ, IMU state) give the mean error µe and the covariance Σe of one ``STATS.csv`` row.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy import stats as _sps

from ..core.detlinalg import eigh, matmul
from ..errors import JouError
from ..io.formats.legs import read_legs
from ..core.statistics import GroupStats, mean_and_covariance

__all__ = [
    "GROUP_KEYS",
    "REMOVAL_COLUMNS",
    "MIN_LEGS_FOR_COVARIANCE",
    "D0_TOLERANCE",
    "leave_one_out_outlier_test",
    "group_d0",
    "group_statistics",
    "outlier_mask",
]

#: One group of legs: the keys of a ``STATS.csv`` row.
GROUP_KEYS = ("trajectory", "vx", "vtheta", "imu_ok")
#: Columns of the record of removed legs and skipped groups returned by :func:`group_statistics`.
REMOVAL_COLUMNS = (
    "trajectory", "vx", "vtheta", "imu_ok", "reason", "bag", "leg", "loop", "direction",
    "n_group", "d2", "T2", "F", "p_value", "threshold",
)  # fmt: skip
#: A group needs more legs than this for a (non-singular 3 × 3) covariance.
MIN_LEGS_FOR_COVARIANCE = 4
#: The three error components tested and summarised.
_E = ("e_x", "e_y", "e_theta")


def leave_one_out_outlier_test(errors: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Leave-one-out Hotelling statistics of each row of ``errors`` (n, p) against the others.

    For a leg x and the other m = n − 1 legs with mean x̄ and unbiased covariance S, the squared
    Mahalanobis distance is ``d² = (x − x̄)ᵀ S⁻¹ (x − x̄)``. If all legs are i.i.d. N_p(µ, Σ),
    x − x̄ ~ N(0, (1 + 1/m) Σ) independently of (m − 1) S ~ W_p(Σ, m − 1), so
    ``T² = m/(m + 1) · d²`` is Hotelling's T²(p, m − 1) and
    ``F = T² (m − p) / (p (m − 1)) ~ F(p, m − p)`` exactly, by ``T²(p, ν) = νp/(ν − p + 1) ·
    F(p, ν − p + 1)`` with ν = m − 1 (Hotelling's T² of a new observation: Mardia, Kent & Bibby
    1979, *Multivariate Analysis*, §3.5; its use as the critical value of a test for one
    multivariate outlier: K. I. Penny 1996, *Appl. Statist.* 45(1), 73–81). Needs m > p
    (n ≥ p + 2). The in-sample distance (x in its own mean and S) would instead follow a scaled
    Beta, (n − 1)²/n · Beta(p/2, (n − p − 1)/2), and masks the outlier it contains.

    Returns
    -------
    d2, T2, F, p_value : ndarray, shape (n,)
        ``p_value`` is the upper tail of F(p, m − p) (NaN if S is singular).
    """
    X = np.asarray(errors, dtype=float)
    n, dim = X.shape
    m = n - 1
    if m <= dim:
        raise ValueError(f"the leave-one-out test needs n ≥ {dim + 2} rows, got {n}")
    d2 = np.full(n, np.nan)
    for i in range(n):
        others = np.delete(X, i, axis=0)
        mu = others.mean(axis=0)
        S = matmul((others - mu).T, others - mu) / (m - 1)  # unbiased, as np.cov, summed in order (detlinalg)
        w, V = eigh(S)  # detlinalg: the same bits on every machine (the p-values are written to STATS.removed.csv)
        if not (w[0] > 1e-12 * max(w[-1], np.finfo(float).tiny)):
            continue  # singular covariance: no distance
        z = np.sum(V * (X[i] - mu)[:, None], axis=0)  # Vᵀ diff
        d2[i] = float(np.sum(z * z / w))  # diffᵀ S⁻¹ diff
    T2 = m / (m + 1) * d2
    F = T2 * (m - dim) / (dim * (m - 1))
    pv = _sps.f.sf(F, dim, m - dim)
    return d2, T2, F, pv


#: How far the median driven distance of a group may be from the given d0 (fraction).
D0_TOLERANCE = 0.15


def group_d0(distances: Sequence[float], d0: float | None, where: str = "legs") -> float:
    """Leg length d0 of a group (m), the distance the model's statistics refer to (4.68).

    The thesis's d0 is a constant of the experiment (3 m legs, driven until the EKF odometry
    reports 3 m, §6.4.1), so a given ``d0`` is used as it is, after a sanity check: the median
    driven distance must lie within :data:`D0_TOLERANCE` of it (the reference frame of (4.47)
    is off the centre of rotation, so its path on an arc is shorter or longer than the robot's).
    ``d0=None`` takes the median driven distance, rounded to 1 mm.
    """
    med = float(np.median(np.asarray(distances, dtype=float)))
    if d0 is None:
        return round(med, 3)
    if abs(med - d0) > D0_TOLERANCE * d0:
        raise JouError(where, f"the legs' median driven distance {med:.3f} m is not near d0 = {d0:g} m; give the leg length (--d0)")
    return float(d0)


def _legs_d0(legs: pd.DataFrame, where: str) -> float:
    """The one d0 of a group's legs (their ``d0`` column)."""
    values = legs["d0"].to_numpy(float) if "d0" in legs.columns else np.full(len(legs), np.nan)
    if np.any(np.isnan(values)):
        raise JouError(where, "the legs have no d0 (a LEGS.csv of an older jou): give the leg length (--d0)")
    if np.any(values != values[0]):
        raise JouError(where, f"the legs of one group have different d0 ({', '.join(f'{v:g}' for v in np.unique(values))} m)")
    return float(values[0])


def _as_legs(legs) -> tuple[pd.DataFrame, list[str]]:
    if isinstance(legs, pd.DataFrame):
        return legs, list(legs.attrs.get("source_files", []))
    if isinstance(legs, (str, os.PathLike)):
        df = read_legs(legs)
        return df, [Path(legs).name]
    frames, names = [], []
    for item in legs:
        df, nm = _as_legs(item)
        frames.append(df)
        names += nm
    if not frames:
        raise JouError("stats", "no legs given")
    return pd.concat(frames, ignore_index=True), names


def group_statistics(
    legs,
    outlier_alpha: float | None = 0.01,
    ddof: int = 1,
    *,
    d0: float | str | None = "legs",
    source: str | None = None,
) -> tuple[list[GroupStats], pd.DataFrame]:
    """Statistics per group (trajectory, vx, vθ, imu_ok), eqs. (4.55)–(4.56), with outliers removed.

    **Outlier rule** (replacing the thesis's manual removal of a few legs, §6.4.3): within a
    group of n legs, compute every leg's leave-one-out statistic F_i (see
    :func:`leave_one_out_outlier_test`: exactly F(3, n − 4) for Gaussian legs) on the error
    vector ``[e_x, e_y, e_θ]``; if the smallest p-value is below ``outlier_alpha / n``
    (Bonferroni over the n legs of the group, so a Gaussian group loses a leg with probability
    ≤ outlier_alpha), remove that leg and repeat with n − 1 legs, while n ≥ 5. The test
    always uses the unbiased covariance; ``ddof`` is the normalisation of the reported Σe.
    ``outlier_alpha`` None or 0 turns the removal off.

    A group with n ≤ 3 legs gets no covariance: it is reported (``reason`` 'too few legs'),
    not returned; a group of 4 is fitted without the test (``reason`` 'no outlier test').

    Parameters
    ----------
    legs : DataFrame, LEGS.csv path, or a sequence of them
    outlier_alpha : float or None
        In [0, 1); None or 0: no outlier test.
    ddof : int
        1: Σe = 1/(n − 1) Σ (e − µ)(e − µ)ᵀ (as numpy.cov); 0: the 1/n of (4.56).
    d0 : float, 'legs' or None
        The leg length the statistics refer to (m), see :func:`group_d0`. ``'legs'`` (default): the
        legs' own ``d0`` column (the setup's leg length, written by ``jou extract``); None: the
        median driven distance of each group.
    source : str, optional
        The ``source`` field; default ``"jou stats from <legs file names>"``.

    Returns
    -------
    groups : list of GroupStats
        In the order the groups first appear in the legs.
    removals : DataFrame
        Columns :data:`REMOVAL_COLUMNS`: one row per removed leg (``reason`` 'outlier', with
        the leave-one-out d², T², F, p-value and the threshold alpha/n), per reported group, and
        per leg given twice (``reason`` 'duplicate leg': the same bag, leg, t_start_ns, group and
        errors, as when one LEGS.csv is given twice; counted once).

    Raises
    ------
    JouError
        Missing columns, no group with more than 3 legs, an ``outlier_alpha`` outside [0, 1), a
        non-finite or non-positive ``d0``, statistics that are not finite (absurd values).
    """
    if outlier_alpha is not None and (
        isinstance(outlier_alpha, bool) or not isinstance(outlier_alpha, (int, float, np.integer, np.floating))
        or not 0 <= outlier_alpha < 1
    ):  # fmt: skip
        raise JouError("alpha", f"the outlier test level must lie in [0, 1) (0: keep every leg), got {outlier_alpha!r}")
    if d0 is not None and not (isinstance(d0, str) and d0 == "legs") and (
        isinstance(d0, bool) or not isinstance(d0, (int, float, np.integer, np.floating)) or not 0 < d0 < np.inf
    ):
        raise JouError("d0", f"the leg length must be a finite number > 0 m ('legs': the legs' own; None: the median distance), got {d0!r}")
    if ddof not in (0, 1):
        raise JouError("ddof", f"must be 0 or 1, got {ddof!r}")
    df, names = _as_legs(legs)
    where = ", ".join(names) or "legs"
    need = list(GROUP_KEYS) + list(_E) + ["distance"]
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise JouError(where, f"legs lack the column(s) {', '.join(missing)}")
    if df.empty:
        raise JouError(where, "no legs")
    if source is None:
        source = "jou stats from " + (" ".join(names) if names else "legs")
    alpha = float(outlier_alpha or 0.0)
    out: list[GroupStats] = []
    records: list[dict] = []
    df = _drop_duplicate_legs(df, records)
    sizes: list[str] = []
    for key, grp in df.groupby(list(GROUP_KEYS), sort=False):
        traj, vx, vth, imu = key
        head = {"trajectory": traj, "vx": float(vx), "vtheta": float(vth), "imu_ok": bool(imu)}
        grp, E = _observed(grp, head, records)
        n0 = len(grp)
        sizes.append(f"{traj} ({vx:g}, {vth:g}, imu_ok={bool(imu)}): {n0}")
        if n0 < MIN_LEGS_FOR_COVARIANCE:
            records.append({**head, "reason": "too few legs", "n_group": n0})
            continue
        with np.errstate(over="ignore", invalid="ignore"):  # absurd values: an error, not an outlier to remove
            mu0, s0 = mean_and_covariance(grp[list(E)].to_numpy(float), ddof=ddof)
        if not (np.all(np.isfinite(mu0)) and np.all(np.isfinite(s0))):
            big = float(np.max(np.abs(grp[list(E)].to_numpy(float))))
            raise JouError(f"{where}: {traj} (vx {vx:g}, vtheta {vth:g})",
                           f"the mean or covariance is not finite (errors up to {big:.3g}): the legs hold absurd values")  # fmt: skip
        kept = grp
        while alpha > 0 and len(kept) >= len(E) + 2:
            n = len(kept)
            with np.errstate(over="ignore", invalid="ignore"):
                d2, T2, F, pv = leave_one_out_outlier_test(kept[list(E)].to_numpy(float))
            if np.all(np.isnan(pv)):
                records.append({**head, "reason": "no outlier test: singular covariance", "n_group": n})
                break
            i = int(np.nanargmin(pv))
            if not pv[i] < alpha / n:
                break
            leg = kept.iloc[i]
            records.append(
                {
                    **head, "reason": "outlier", "n_group": n, "d2": d2[i], "T2": T2[i], "F": F[i],
                    "p_value": pv[i], "threshold": alpha / n,
                    **{c: leg[c] for c in ("bag", "leg", "loop", "direction") if c in kept.columns},
                }  # fmt: skip
            )
            kept = kept.drop(index=kept.index[i])
        if alpha > 0 and n0 < len(E) + 2:
            records.append({**head, "reason": "no outlier test", "n_group": n0})
        with np.errstate(over="ignore", invalid="ignore"):  # absurd values: reported below, not warned
            mu, sigma = mean_and_covariance(kept[list(E)].to_numpy(float), ddof=ddof)  # (4.55), (4.56)
        if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(sigma))):
            big = float(np.max(np.abs(kept[list(E)].to_numpy(float))))
            raise JouError(f"{where}: {traj} (vx {vx:g}, vtheta {vth:g})",
                           f"the mean or covariance is not finite (errors up to {big:.3g}): the legs hold absurd values")  # fmt: skip
        if len(E) == 2:  # the heading not observed: its parts empty
            mu, sigma = np.append(mu, np.nan), np.pad(sigma, ((0, 1), (0, 1)), constant_values=np.nan)
        out.append(
            GroupStats(
                trajectory=str(traj), vx=float(vx), vtheta=float(vth), imu_ok=bool(imu),
                n=len(kept), n_outliers=n0 - len(kept), d0=group_d0(kept["distance"], _legs_d0(kept, where) if d0 == "legs" else d0, f"{where}: {traj} (vx {vx:g}, vtheta {vth:g})"),
                e_x=float(mu[0]), e_y=float(mu[1]), e_theta=float(mu[2]),
                c_xx=float(sigma[0, 0]), c_xy=float(sigma[0, 1]), c_xtheta=float(sigma[0, 2]),
                c_yy=float(sigma[1, 1]), c_ytheta=float(sigma[1, 2]), c_thetatheta=float(sigma[2, 2]),
                source=source,
            )  # fmt: skip
        )
    if not out:
        raise JouError(where, f"no group has {MIN_LEGS_FOR_COVARIANCE} or more legs ({'; '.join(sizes)})")
    removals = pd.DataFrame(records, columns=list(REMOVAL_COLUMNS))
    return out, removals


def _observed(grp: pd.DataFrame, head: dict, records: list[dict]) -> tuple[pd.DataFrame, tuple[str, ...]]:
    """A group's legs and the error components its statistics use. Legs of a position reference may
    leave ``e_theta`` empty (the heading not observed, :mod:`jou_lib.pipeline.legs`): when at least
    :data:`MIN_LEGS_FOR_COVARIANCE` legs and half of the group observe it, the group is those legs
    (the others recorded, ``reason`` 'heading not observed'; whether a leg observes the heading
    depends on the reference's noise and path, not on the odometry's error, so the subset is not
    selected by the error); else all legs on e_x, e_y alone, the heading's parts empty (recorded)."""
    theta = np.isfinite(grp["e_theta"].to_numpy(float))
    if theta.all():
        return grp, _E
    k, n = int(theta.sum()), len(grp)
    if k >= MIN_LEGS_FOR_COVARIANCE and 2 * k >= n:
        for _, leg in grp[~theta].iterrows():
            records.append({**head, "reason": "heading not observed", "n_group": n,
                            **{c: leg[c] for c in ("bag", "leg", "loop", "direction") if c in grp.columns}})  # fmt: skip
        return grp[theta], _E
    records.append({**head, "reason": f"heading not observed by {n - k} of {n} legs: e_x, e_y only", "n_group": n})
    return grp, _E[:2]


#: The columns that identify one leg of one recording (bag, leg, start) and its content (group and
#: errors): a leg read twice has the same values in all of them.
LEG_IDENTITY = ("bag", "leg", "t_start_ns") + GROUP_KEYS + _E


def _drop_duplicate_legs(df: pd.DataFrame, records: list[dict]) -> pd.DataFrame:
    """Legs given twice (a LEGS.csv passed twice, the legs of one bag in two files: the same
    bag, leg, t_start_ns, group and errors) counted once; each repeat is recorded with
    ``reason`` 'duplicate leg'."""
    key = [c for c in LEG_IDENTITY if c in df.columns]
    if not {"bag", "leg", "t_start_ns"} <= set(key):
        return df
    dup = df.duplicated(subset=key, keep="first")
    for _, leg in df[dup].iterrows():
        records.append(
            {**{c: leg[c] for c in ("trajectory", "vx", "vtheta", "bag", "leg", "loop", "direction") if c in df.columns},
             "imu_ok": bool(leg["imu_ok"]), "reason": "duplicate leg"}
        )  # fmt: skip
    return df[~dup]


def outlier_mask(legs: pd.DataFrame, removals: pd.DataFrame | None) -> NDArray[np.bool_]:
    """Which rows of ``legs`` :func:`group_statistics` removed as outliers (its ``removals``
    rows with ``reason`` 'outlier', matched by bag and leg). Shape (len(legs),)."""
    if removals is None or removals.empty:
        return np.zeros(len(legs), dtype=bool)
    out = removals[removals["reason"] == "outlier"]
    keys = set(zip(out["bag"], out["leg"].astype(int)))
    return np.array([(b, int(k)) in keys for b, k in zip(legs["bag"], legs["leg"])], dtype=bool)
