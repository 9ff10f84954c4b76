"""A robot's wheel odometry calibrated from its recordings, and the evidence for it (``jou calibrate``).

From the legs of :func:`jou_lib.pipeline.calibration_legs.calibration_legs` (the wheel odometry along
each leg, the reference's motion of base_link over it), :func:`calibration_study` does three things,
each judged on recordings the step did not see:

1. **The systematic part.** The effective kinematics of a differential drive — the scale σ, the
   heading drift per metre κ and the heading scale ψ of :mod:`jou_lib.models.kinematics` (K1)–(K2)
   — fitted to every leg by re-integrating its odometry, with standard errors clustered by the
   independent **unit** (a bag, or a session: ``unit``), and written as diff_drive_controller's
   multipliers (with the nominal track width) and, for an odometry integrated from ticks by ``jou
   import``, as corrected wheel radii and track width. A parameter the motion does not determine is
   fixed and said; for an odometry whose heading is fused with a gyro only the scale is the wheels'.
2. **Evidence that the correction works** (:func:`systematic_error`): each unit is held out in turn
   (leave one unit out; with more than :data:`MAX_LOO_UNITS` units, :data:`FOLDS` folds of units, each
   unit held out once), the correction fitted on the other units and applied to the held-out unit's
   legs. The **systematic error** of a set of legs is the RMS over its legs of the mean error of its
   leg's class (its velocity group, or for a leg outside the groups its direction and sense of turn):
   what a correction can remove, unlike the legs' scatter about their class mean. It is computed with
   the nominal and with the corrected odometry on the same held-out legs, with its **noise floor**
   (what the class means of zero-mean legs would show, the legs of a unit correlated: each class
   mean's variance from its units' sums of deviations; √(classes · s²/N) if they were
   independent), its range with each unit left out, and the factor by which it shrank with a percentile interval of a
   **cluster bootstrap** over the held-out units (each unit's legs resampled together).
3. **The noise model after the correction.** The legs' errors with the corrected odometry, grouped
   (:func:`jou_lib.studies.heldout.pooled_groups`), give the remaining mean error and covariance per
   group; the quadratic model (in vθ for one speed per side, in the curvature vθ/vx for several:
   :func:`jou_lib.models.quadratic.fit_model`) and the physical model
   (:func:`jou_lib.models.physical.fit_physical_model`, one lever arm for base_link) are fitted to them
   and compared on the held-out units (each fold's models fitted to the other units' legs corrected by
   the fold's own correction): the §7 accumulator over every held-out leg in the models' fitted
   groups, its NEES tested with the unit as the independent unit
   (:func:`jou_lib.studies.heldout.heldout_verdicts`; a model with no valid Σ on a held-out leg fails
   there), and the two compared leg by leg by their Gaussian **log score**
   ``−½(rᵀΣ⁻¹r + ln det 2πΣ)`` (a proper scoring rule), the paired difference tested with the unit
   as the cluster (:func:`jou_lib.studies.clustered.clustered_mean_test`). The better one is fitted to
   every unit and is the model written (``MODEL.yaml``).

Everything it could not establish is listed in :attr:`CalibrationResult.limitations` (too few units,
velocities never driven, what the motion did not determine). Pure computation on the legs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..core.geometry import p, se2_inv
from ..core.statistics import GroupStats
from ..errors import JouError
from ..models.kinematics import (
    PARAMETERS, WheelCalibration, WheelCorrection, WheelLegs, fit_wheel_correction, leg_errors,
)  # fmt: skip
from ..models.quadratic import SIDES, fit_model, side_of
from ..pipeline.calibration_legs import CalibrationLegs
from .clustered import clustered_mean_test
from .heldout import POOLED, heldout_verdicts, pooled_groups
from .wheel_choice import WITHOUT_DRIFT, choose_wheel_model, fold_fits, wheel_inference, worse_after
from .wheel_choice import starts as wheel_starts

__all__ = ["UNITS", "MAX_LOO_UNITS", "FOLDS", "CalibrationResult", "calibration_study", "systematic_error", "unit_labels",
           "fold_of_units", "corrected_legs", "reimport_parameters"]

#: The independent unit of the inference: a bag or a session.
UNITS = ("bag", "session")
#: Up to this many units each is held out on its own; above, :data:`FOLDS` folds of units.
MAX_LOO_UNITS = 20
FOLDS = 10
#: The distance scaling of the held-out accumulation (one checkpoint at the leg end: the two agree at d0).
SCALING = "compounded"
_E = ("e_x", "e_y", "e_theta")
_C = ("x", "y", "theta")


def unit_labels(legs: pd.DataFrame, unit: str) -> NDArray:
    """Each leg's independent unit: its session, or its bag (``session/bag`` when a bag's name recurs in
    several sessions)."""
    if unit not in UNITS:
        raise JouError("--heldout", f"must be one of {', '.join(UNITS)}, got {unit!r}")
    if unit == "session":
        return legs["session"].astype(str).to_numpy()
    several = bool(len(legs)) and int(legs.groupby("bag")["session"].nunique().max()) > 1
    return np.array([f"{s}/{b}" if several else str(b) for s, b in zip(legs["session"], legs["bag"])])


def fold_of_units(units: Sequence[str]) -> dict[str, int]:
    """Unit → fold: each unit its own (leave one unit out) up to :data:`MAX_LOO_UNITS` units, else
    :data:`FOLDS` folds, unit k (in order of appearance) in fold k mod FOLDS."""
    order = list(dict.fromkeys(units))
    k = len(order) if len(order) <= MAX_LOO_UNITS else FOLDS
    return {u: i % k for i, u in enumerate(order)}


def _classes(legs: pd.DataFrame) -> NDArray:
    """Each leg's class for the systematic error: its group, or direction and sense of turn."""
    out = []
    for r in legs.itertuples():
        if r.in_group:
            out.append(f"{r.trajectory}|{r.vx:g}|{r.vtheta:g}")
        else:
            turn = "left" if r.vtheta_ref > 0 else "right"
            out.append(f"other|{r.direction}|{turn}")
    return np.array(out)


def _rms_of_class_means(n: NDArray[np.float64], s: NDArray[np.float64]):
    """From each class's (weighted) leg count ``n`` (..., K) and error sums ``s`` (..., K, 3): the RMS
    over the legs of their class mean, per component (..., 3), and position √(x² + y²) (...)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n[..., None] > 0, s / np.maximum(n, 1e-300)[..., None], 0.0)
    ms = (n[..., None] * mean**2).sum(axis=-2) / np.maximum(n.sum(axis=-1), 1e-300)[..., None]
    return np.sqrt(ms), np.sqrt(ms[..., 0] + ms[..., 1])


def _class_means_stat(e: NDArray[np.float64], cls_idx: NDArray[np.int64], n_cls: int, w: NDArray[np.float64] | None = None):
    """RMS over the legs of their class mean, per component (3,), and position √(x² + y²); ``w``:
    leg weights (a bootstrap's multiplicities)."""
    w = np.ones(len(e)) if w is None else w
    n = np.bincount(cls_idx, weights=w, minlength=n_cls)
    s = np.stack([np.bincount(cls_idx, weights=w * e[:, c], minlength=n_cls) for c in range(3)], axis=1)
    rms, pos = _rms_of_class_means(n, s)
    return rms, float(pos)


def systematic_error(before: NDArray[np.float64], after: NDArray[np.float64], classes: Sequence[str], units: Sequence[str],
                     n_boot: int = 2000, seed: int = 0, level: float = 0.95) -> pd.DataFrame:  # fmt: skip
    """The held-out legs' systematic error with the nominal and the corrected odometry (module docstring).

    Parameters
    ----------
    before, after : (N, 3)
        Each held-out leg's error e (4.54) with the nominal and with the corrected odometry.
    classes : (N,)
        Each leg's class (its group; legs of a class share the mean a correction can remove).
    units : (N,)
        Each leg's independent unit: the cluster bootstrap resamples units.

    Returns
    -------
    DataFrame
        One row per component (``x``, ``y``, ``theta``, ``position``): ``before``, ``after`` (m or rad
        per leg), ``floor`` (the noise floor of the statistic), ``factor`` (before/after), ``lo``,
        ``hi`` (the bootstrap's percentile interval of the factor, NaN with fewer than 3 units),
        ``loo_lo``, ``loo_hi`` (the smallest and largest factor with one unit's legs left out in
        turn), ``floor_independent`` (the floor as if the legs were independent), ``units``,
        ``legs``, ``classes``.
    """
    before, after = np.asarray(before, float), np.asarray(after, float)
    cls_names, cls_idx = np.unique(np.asarray(classes).astype(str), return_inverse=True)
    unit_names, unit_idx = np.unique(np.asarray(units).astype(str), return_inverse=True)
    K, G, N = len(cls_names), len(unit_names), len(before)
    b_c, b_p = _class_means_stat(before, cls_idx, K)
    a_c, a_p = _class_means_stat(after, cls_idx, K)
    # the noise floor: E[Σ_g n_g ē_g²]/N = Σ n_g µ_g²/N + K s²/N for K classes of within-class variance s²
    n_k = np.bincount(cls_idx, minlength=K)
    dev = after - np.stack([np.bincount(cls_idx, weights=after[:, c], minlength=K) / np.maximum(n_k, 1) for c in range(3)], axis=1)[cls_idx]
    dof = max(N - K, 1)
    s2 = (dev**2).sum(axis=0) / dof
    used_k = int(np.sum(n_k > 0))
    floor_ind = np.sqrt(used_k * s2 / max(N, 1))
    floor = _clustered_floor(dev, cls_idx, unit_idx, K, G, s2)
    floor_p = float(np.hypot(floor[0], floor[1]))
    floor_ind_p = float(np.sqrt(used_k * (s2[0] + s2[1]) / max(N, 1)))
    loo = _leave_unit_out_factors(before, after, cls_idx, unit_idx, K, G)
    lo = np.full(4, np.nan)
    hi = np.full(4, np.nan)
    if G >= 3 and n_boot > 0:
        rng = np.random.default_rng(seed)
        picks = np.stack([np.bincount(rng.integers(0, G, G), minlength=G) for _ in range(n_boot)]).astype(float)
        # a draw weighs each unit by its multiplicity: the statistic needs per class only the weighted
        # count and sums, so the legs are summed per (unit, class) once and each draw is a product
        # over the units (G × K numbers, not N legs)
        cell = unit_idx * K + cls_idx
        count = picks @ np.bincount(cell, minlength=G * K).reshape(G, K).astype(float)  # (n_boot, K)

        def stat(e):
            sums = np.stack([picks @ np.bincount(cell, weights=e[:, c], minlength=G * K).reshape(G, K) for c in range(3)], axis=2)
            return _rms_of_class_means(count, sums)

        (bc, bp), (ac, ap) = stat(before), stat(after)
        with np.errstate(divide="ignore", invalid="ignore"):
            draws = np.column_stack([bc / ac, bp / ap])
        q = (1 - level) / 2
        finite = np.where(np.isfinite(draws), draws, np.nan)
        lo = np.nanquantile(finite, q, axis=0)
        hi = np.nanquantile(finite, 1 - q, axis=0)
    rows = []
    for k, name in enumerate(_C + ("position",)):
        bv = b_c[k] if k < 3 else b_p
        av = a_c[k] if k < 3 else a_p
        fl = floor[k] if k < 3 else floor_p
        fi = floor_ind[k] if k < 3 else floor_ind_p
        rows.append({"component": name, "before": float(bv), "after": float(av), "floor": float(fl), "floor_independent": float(fi),
                     "factor": float(bv / av) if av > 0 else math.inf, "lo": float(lo[k]), "hi": float(hi[k]),
                     "loo_lo": float(np.min(loo[:, k])) if len(loo) else math.nan,
                     "loo_hi": float(np.max(loo[:, k])) if len(loo) else math.nan,
                     "units": G, "legs": N, "classes": used_k})  # fmt: skip
    return pd.DataFrame(rows)


def _clustered_floor(dev: NDArray[np.float64], cls_idx: NDArray[np.int64], unit_idx: NDArray[np.int64], K: int, G: int,
                     s2: NDArray[np.float64]) -> NDArray[np.float64]:  # fmt: skip
    """The noise floor with the legs of a unit correlated: for zero-mean classes ``E[Σ_k n_k ē_k²]/N =
    Σ_k n_k Var(ē_k)/N``, each class mean's variance from its units' sums of deviations ``S_ku``
    (the CR2 estimate of a mean, ``Σ_u S_ku²/(1 − n_ku/n_k)/n_k²``); a class driven in one unit alone
    cannot tell its mean from that unit's effect and takes the independent ``s²/n_k``. (3,)."""
    cell = unit_idx * K + cls_idx
    n_uk = np.bincount(cell, minlength=G * K).reshape(G, K).astype(float)
    n_k = n_uk.sum(axis=0)
    units_k = (n_uk > 0).sum(axis=0)
    N = max(float(n_k.sum()), 1.0)
    out = np.zeros(3)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(n_k > 0, n_uk / np.maximum(n_k, 1.0), 0.0)
        for c in range(3):
            S = np.bincount(cell, weights=dev[:, c], minlength=G * K).reshape(G, K)
            v = np.where(frac < 1, S**2 / np.maximum(1 - frac, 1e-300), 0.0).sum(axis=0) / np.maximum(n_k, 1.0) ** 2
            v = np.where(units_k >= 2, v, s2[c] / np.maximum(n_k, 1.0))
            out[c] = math.sqrt(float(np.sum(n_k * v)) / N)
    return out


def _leave_unit_out_factors(before, after, cls_idx, unit_idx, K: int, G: int) -> NDArray[np.float64]:
    """The factor before/after (x, y, θ, position) with each unit's held-out legs left out in turn (G, 4);
    empty with fewer than 3 units."""
    if G < 3:
        return np.zeros((0, 4))
    rows = []
    for g in range(G):
        keep = unit_idx != g
        b_c, b_p = _class_means_stat(before[keep], cls_idx[keep], K)
        a_c, a_p = _class_means_stat(after[keep], cls_idx[keep], K)
        with np.errstate(divide="ignore", invalid="ignore"):
            rows.append(np.append(b_c / a_c, b_p / a_p))
    return np.array(rows)


def corrected_legs(cl: CalibrationLegs, correction: WheelCorrection, rows: NDArray[np.int64] | None = None,
                   wheel_legs: WheelLegs | None = None) -> pd.DataFrame:  # fmt: skip
    """The legs (of ``rows``) with the odometry corrected: ``e_*`` the errors (4.54) of the corrected
    odometry, ``distance`` its path, ``vx_odometry``/``vtheta_odometry`` its mean velocities (the
    velocities a robot would feed a model online), every leg ``imu_ok`` for a wheel odometry (it does
    not depend on the IMU). ``wheel_legs``: the legs' :class:`WheelLegs`, when already built."""
    rows = np.arange(len(cl.legs)) if rows is None else np.asarray(rows)
    wl = wheel_legs if wheel_legs is not None else WheelLegs(cl.T_odo, cl.T_ref)
    e, path, turn = wl.subset(rows).corrected(correction)
    df = cl.legs.iloc[rows].reset_index(drop=True).copy()
    df[list(_E)] = e
    df["distance"] = path
    sign = np.where(df["direction"].to_numpy() == "backward", -1.0, 1.0)
    df["vx_odometry"] = sign * path / df["duration_s"].to_numpy()
    df["vtheta_odometry"] = turn / df["duration_s"].to_numpy()
    df["imu_ok"] = [True if cl.odometry[s].role == "raw" else bool(v) for s, v in zip(df["session"], df["imu_ok"])]
    return df


def _predict(model, vx: NDArray[np.float64], vtheta: NDArray[np.float64], d: NDArray[np.float64]):
    """The model's mean error (n, 3) and covariance (n, 3, 3) for legs of ``d`` m at (vx, vθ): the
    quadratic's per-d0 values scaled by d/d0 (4.68), not made PSD (a Σ that is not one is a failure);
    the physical model's compounded on the leg's arc (with its lever arm)."""
    from ..core.statistics import vec_to_cov
    from ..models.physical import predict_cov_many, predict_mean

    n = len(vx)
    if getattr(model, "params", None) is not None:
        return predict_mean(model.params, vx, vtheta, d, "LEFT"), predict_cov_many(model.params, vx, vtheta, d)
    mu, S = np.zeros((n, 3)), np.zeros((n, 3, 3))
    for side in SIDES:
        sel = np.array([side_of(v) == side for v in vx], dtype=bool)
        if sel.any():
            y = np.asarray(model.side(1.0 if side == "forward" else -1.0).evaluate(model.argument(vx[sel], vtheta[sel])), float)
            y = y * (d[sel] / model.d0)[:, None]
            mu[sel], S[sel] = y[:, :3], vec_to_cov(y[:, 3:])
    return mu, S


def _heldout_rows(model, name: str, e: NDArray[np.float64], vx, vtheta, d, fitted: NDArray[np.bool_]) -> pd.DataFrame:
    """One row per held-out leg: the residual r = e − µ and Σ of the model (zero where ``fitted`` is
    False: the fold has no model there, a failure), in the columns of
    :func:`jou_lib.studies.heldout.heldout_verdicts`."""
    from ..core.statistics import COV_KEYS

    n = len(e)
    mu, S = np.zeros((n, 3)), np.zeros((n, 3, 3))
    if model is not None and fitted.any():
        mu[fitted], S[fitted] = _predict(model, vx[fitted], vtheta[fitted], d[fitted])
    r = e - mu
    out = pd.DataFrame({"model": name, "scaling": SCALING, "checkpoint": 1, "distance": d, "r_x": r[:, 0], "r_y": r[:, 1],
                        "r_theta": r[:, 2]})  # fmt: skip
    iu, ju = np.triu_indices(3)  # the order of COV_KEYS: xx, xy, xθ, yy, yθ, θθ
    for j, k in enumerate(COV_KEYS):
        out[f"s_{k[2:]}"] = S[:, iu[j], ju[j]]
    out["fitted"] = fitted
    return out


def loo_outlier_statistics(errors: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """:func:`jou_lib.pipeline.groups.leave_one_out_outlier_test` in closed form, O(n) for n legs.

    With the full sample's mean x̄ and scatter W, leg i's residual rᵢ = xᵢ − x̄ and qᵢ = rᵢᵀW⁻¹rᵢ: the
    other m = n − 1 legs have the mean x̄ − rᵢ/m and the scatter W − (n/m) rᵢrᵢᵀ, so xᵢ lies (n/m) rᵢ
    from their mean and, by Sherman–Morrison, ``d²ᵢ = (m − 1)(n/m)² qᵢ / (1 − (n/m) qᵢ)``; T², F and
    the p-value follow as there (NaN where the others' covariance is singular). The same statistics
    to rounding, for the groups of thousands of legs a calibration has.
    """
    from scipy import stats as _sps

    X = np.asarray(errors, dtype=float)
    n, dim = X.shape
    m = n - 1
    if m <= dim:
        raise ValueError(f"the leave-one-out test needs n >= {dim + 2} rows, got {n}")
    r = X - X.mean(axis=0)
    Wm = r.T @ r
    w, V = np.linalg.eigh(Wm)
    if not w[0] > 1e-12 * max(w[-1], np.finfo(float).tiny):
        nan = np.full(n, np.nan)
        return nan, nan, nan, nan
    z = r @ V
    q = np.sum(z * z / w, axis=1)
    c = n / m
    denom = 1 - c * q
    with np.errstate(divide="ignore", invalid="ignore"):
        d2 = np.where(denom > 1e-12, (m - 1) * c * c * q / denom, np.nan)
    T2 = m / (m + 1) * d2
    F = T2 * (m - dim) / (dim * (m - 1))
    return d2, T2, F, _sps.f.sf(F, dim, m - dim)


def _outlier_removals(df: pd.DataFrame, alpha: float | None) -> pd.DataFrame:
    """The outlier rule of :func:`jou_lib.pipeline.groups.group_statistics` (leave-one-out Hotelling
    T², Bonferroni over the group's legs, one leg at a time while n ≥ 5) on each group of ``df``, with
    :func:`loo_outlier_statistics`; the removals in the columns of
    :data:`jou_lib.pipeline.groups.REMOVAL_COLUMNS`."""
    from ..pipeline.groups import GROUP_KEYS, REMOVAL_COLUMNS

    rows = []
    if alpha:
        for key, grp in df.groupby(list(GROUP_KEYS), sort=False):
            kept = grp
            while len(kept) >= len(_E) + 2:
                d2, T2, F, pv = loo_outlier_statistics(kept[list(_E)].to_numpy(float))
                if np.all(np.isnan(pv)):
                    break
                i = int(np.nanargmin(pv))
                n = len(kept)
                if not pv[i] < alpha / n:
                    break
                leg = kept.iloc[i]
                rows.append({"trajectory": key[0], "vx": key[1], "vtheta": key[2], "imu_ok": key[3], "reason": "outlier",
                             "bag": leg["bag"], "leg": int(leg["leg"]), "loop": 0, "direction": leg["direction"], "n_group": n,
                             "d2": d2[i], "T2": T2[i], "F": F[i], "p_value": pv[i], "threshold": alpha / n})  # fmt: skip
                kept = kept.drop(index=kept.index[i])
    return pd.DataFrame(rows, columns=list(REMOVAL_COLUMNS))


def _removed(df: pd.DataFrame, outliers: pd.DataFrame) -> NDArray[np.bool_]:
    """Which legs of ``df`` are among the removed outliers (by bag and leg)."""
    gone = set(zip(outliers["bag"].astype(str), outliers["leg"].astype(int)))
    return np.array([(str(b), int(k)) in gone for b, k in zip(df["bag"], df["leg"])], dtype=bool)


def _velocity(cl: CalibrationLegs) -> str:
    """How the groups' velocities are taken: the odometry's mean (measured groups) or the command."""
    return "odometry" if all(s.groups.by == "measured" for s in cl.setups.values()) else "bin"


def _variable(legs: pd.DataFrame) -> str:
    """The quadratic's variable: the curvature when a side holds groups at several speeds (bins)."""
    g = legs[legs["in_group"]]
    for side in SIDES:
        v = g["vx"][[side_of(x) == side for x in g["vx"]]]
        if v.nunique() > 1:
            return "curvature"
    return "vtheta"


@dataclass
class _Models:
    quadratic: object = None
    physical: object = None
    why: dict = field(default_factory=dict)  # model → why it was not fitted
    groups: list = field(default_factory=list)
    removals: pd.DataFrame | None = None
    members: list = field(default_factory=list)  # per group, which legs of the table it holds (outliers out)


def _members(df: pd.DataFrame, groups: Sequence[GroupStats], removals: pd.DataFrame | None, velocity: str) -> list:
    """Per group, the mask of the legs of ``df`` it was computed from (its bin, its outliers removed)."""
    out_mask = _removed(df, removals[removals["reason"] == "outlier"]) if removals is not None and len(removals) else np.zeros(len(df), bool)
    kept = df["in_group"].to_numpy() & ~out_mask
    masks = []
    for g in groups:
        best, err = None, math.inf
        for (vx, vt), sub in df[kept].groupby(["vx", "vtheta"], sort=False):
            if velocity == "bin":
                d = abs(vx - g.vx) + abs(vt - g.vtheta)
            else:
                d = abs(sub["vx_odometry"].mean() - g.vx) + abs(sub["vtheta_odometry"].mean() - g.vtheta)
            if d < err:
                best, err = (vx, vt), d
        masks.append(kept & (df["vx"].to_numpy() == best[0]) & (df["vtheta"].to_numpy() == best[1]) if best else np.zeros(len(df), bool))
    return masks


def _fit_models(df: pd.DataFrame, velocity: str, variable: str, turn_bias: bool, alpha: float | None) -> _Models:
    """Both models fitted to the grouped corrected legs (sides with enough groups each)."""
    out = _Models()
    g = df[df["in_group"]]
    if g.empty:
        out.why = {m: "no leg falls in the setup's groups" for m in ("quadratic", "physical")}
        return out
    outliers = _outlier_removals(g.assign(trajectory=POOLED), alpha)  # the groups pooled_groups makes
    try:
        groups, removals = pooled_groups(g[~_removed(g, outliers)], velocity=velocity, outlier_alpha=None)
    except JouError as err:
        out.why = {m: str(err) for m in ("quadratic", "physical")}
        return out
    out.groups, out.removals = groups, pd.concat([outliers, removals], ignore_index=True) if len(outliers) else removals
    sides, why = [], []
    for side in SIDES:
        try:
            fit_model(groups, sides=(side,), variable=variable, pool_speeds=True)
            sides.append(side)
        except (JouError, ValueError) as err:
            if any(side_of(gr.vx) == side for gr in groups):
                why.append(str(err.what if isinstance(err, JouError) else err))
    if sides:
        out.quadratic = fit_model(groups, sides=sides, variable=variable, pool_speeds=True, source="the corrected legs")
        if why:
            out.why["quadratic_side"] = "; ".join(why)
    else:
        out.why["quadratic"] = "; ".join(why) or "no side with groups"
    try:
        out.physical = fit_physical_model_common(groups, turn_bias)
    except JouError as err:
        out.why["physical"] = str(err)
    return out


def fit_physical_model_common(groups: Sequence[GroupStats], turn_bias: bool):
    """The physical model of base_link errors: one lever arm for every group (the reference point's
    offset from the centre the odometry turns about), scale, drift, per-metre noise."""
    from ..models.physical import fit_physical_model

    return fit_physical_model(list(groups), lever="common", turn_bias=turn_bias)


def _valid_sides(model) -> tuple[str, ...]:
    return tuple(getattr(model, "sides", SIDES)) if model is not None else ()


def _log_score(res: pd.DataFrame) -> NDArray[np.float64]:
    """Each held-out row's Gaussian log score −½(rᵀΣ⁻¹r + ln det 2πΣ); −inf without a valid Σ."""
    from ..core.statistics import COV_KEYS, vec_to_cov
    from .heldout import leg_nees

    S = vec_to_cov(res[[f"s_{k[2:]}" for k in COV_KEYS]].to_numpy())
    nees = leg_nees(res)
    out = np.full(len(res), -np.inf)
    ok = np.isfinite(nees)
    if ok.any():
        sign, logdet = np.linalg.slogdet(2 * np.pi * S[ok])
        out[ok] = np.where(sign > 0, -0.5 * (nees[ok] + logdet), -np.inf)
    return out


@dataclass
class CalibrationResult:
    """What :func:`calibration_study` found (module docstring).

    ``calibration``: the fit on every unit (:class:`jou_lib.models.kinematics.WheelCalibration`);
    ``multipliers``: diff_drive_controller's, or None without a track width; ``wheels``: the
    corrected wheel parameters for a re-import (None when the odometry was not integrated by ``jou
    import`` or its nominal wheels are unknown); ``folds``: one row per fold (the held-out units, the
    fold's (σ, κ, ψ)); ``heldout``: one row per held-out leg (unit, fold, class, errors before and
    after); ``systematic``: :func:`systematic_error` (None with one unit); ``groups``/``removals``:
    the corrected legs' group statistics; ``models``: the two models fitted to every unit (None where
    not fitted, ``why``); ``nees``: the held-out verdicts per model; ``scores``: each held-out leg's
    log score per model; ``comparison``: the paired test; ``chosen``: the model written; ``legs``:
    the corrected legs (every unit's correction); ``limitations``, ``notes``.
    """

    cl: CalibrationLegs
    unit: str
    units: list[str]
    track_width: float | None
    track_source: str
    calibration: WheelCalibration
    multipliers: dict | None
    wheels: dict | None
    folds: pd.DataFrame
    heldout: pd.DataFrame
    systematic: pd.DataFrame | None
    variable: str
    groups: list
    group_members: list
    removals: pd.DataFrame | None
    models: dict
    why: dict
    nees: pd.DataFrame | None
    scores: pd.DataFrame | None
    comparison: dict
    chosen: str | None
    legs: pd.DataFrame
    limitations: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: (σ, κ, ψ) with CR2/Bell–McCaffrey intervals and the jackknife (:func:`jou_lib.studies.wheel_choice.wheel_inference`)
    inference: pd.DataFrame | None = None
    #: the held-out choice of the wheel model (:class:`jou_lib.studies.wheel_choice.WheelChoice`)
    wheel_choice: object = None
    #: per held-out unit / class: systematic error before and after, and whether it got worse
    per_unit: pd.DataFrame | None = None
    per_class: pd.DataFrame | None = None
    #: why no model is written although one was fitted (its variances on their boundary), or ""
    refused: str = ""

    @property
    def model(self):
        """The model written (fitted to every unit), or None."""
        return self.models.get(self.chosen) if self.chosen else None


def reimport_parameters(correction: WheelCorrection, wheels: dict) -> dict:
    """Corrected wheel radii and track width from the nominal ones (a setup's ``wheels``):
    ``r_L' = c_L r_L``, ``r_R' = c_R r_R``, ``b' = c_b b`` with diff_drive_controller's multipliers."""
    m = correction.multipliers(wheels["track"])
    rl, rr = wheels["radii"]
    return {"radii": [rl * m["left_wheel_radius_multiplier"], rr * m["right_wheel_radius_multiplier"]],
            "track": wheels["track"] * m["wheel_separation_multiplier"], "ticks_per_rev": wheels.get("ticks_per_rev"),
            "imported_by": wheels.get("imported_by")}  # fmt: skip


def _fit_params(cl: CalibrationLegs) -> tuple[tuple[str, ...], list[str]]:
    fused = [s for s, c in cl.odometry.items() if not c.heading_is_wheels]
    if fused:
        return ("scale",), [f"the odometry's heading is fused with a gyro ({', '.join(cl.odometry[s].topic for s in fused)}): "
                            "only the scale is fitted as the wheels'; the heading drift and heading scale are kept at 0 and 1 "
                            "and no wheel_separation_multiplier is written"]  # fmt: skip
    return PARAMETERS, []


def calibration_study(
    cl: CalibrationLegs,
    *,
    unit: str = "bag",
    track_width: float | None = None,
    outlier_alpha: float | None = 0.01,
    n_boot: int = 2000,
    seed: int = 0,
    jobs: int | None = None,
) -> CalibrationResult:
    """The calibration of the legs' wheel odometry, its held-out evidence and the noise model after it.

    Parameters
    ----------
    cl : CalibrationLegs
    unit : {'bag', 'session'}
        The independent unit: standard errors are clustered by it and it is what is held out.
    track_width : float, optional
        The nominal track width (m) of the odometry; default: the setups' ``wheels.track``. Without
        one the radius multipliers cannot be told apart (only σ, κ, ψ and the separation multiplier).
    outlier_alpha : float or None
        The groups' outlier rule (:func:`jou_lib.pipeline.groups.group_statistics`).
    n_boot, seed
        Of the cluster bootstrap of the held-out factor.
    jobs : int or None
        Folds computed side by side (threads; None: every CPU); the result does not depend on it.

    Raises
    ------
    JouError
        Too few legs to fit anything (fewer than 3), a track width that is not a positive length.
    """
    legs = cl.legs
    N = len(legs)
    if N < 3:
        raise JouError("calibrate", f"{N} usable leg(s); the systematic fit needs at least 3 (drive more, or longer)")
    units = unit_labels(legs, unit)
    order = list(dict.fromkeys(units))
    G = len(order)
    notes, limitations = [], []
    wheels = _wheels(cl)
    source = "--track-width"
    if track_width is None and wheels is not None:
        track_width, source = float(wheels["track"]), "the setup's wheels.track"
    if track_width is not None and not (math.isfinite(track_width) and track_width > 0):
        raise JouError("--track-width", f"must be a positive number of metres, got {track_width!r}")
    if track_width is None:
        source = ""
    fit_names, fnotes = _fit_params(cl)
    limitations += fnotes
    wl = WheelLegs(cl.T_odo, cl.T_ref)
    folds_of = fold_of_units(units)
    K = len(set(folds_of.values()))
    pool = _pool(K if G >= 2 else 1, jobs)
    # --- the wheel model: (σ, ψ) or (σ, κ, ψ), chosen on the held-out units; each fold's fits kept
    candidates = {"sigma_psi": WITHOUT_DRIFT, "sigma_kappa_psi": PARAMETERS} if "heading_per_m" in fit_names else {"fitted": tuple(fit_names)}
    pooled = wheel_starts(wl, units, candidates, track_width)
    start = {n: c.correction for n, c in pooled.items()}

    def wheel_fold(k: int):
        is_test = np.isin(units, [u for u in order if folds_of[u] == k])
        test, train = np.flatnonzero(is_test), np.flatnonzero(~is_test)
        return (fold_fits(wl, units, train, test, candidates, start, track_width), units[test]) if len(train) >= 3 else None

    wheel = list(pool.map(wheel_fold, range(K))) if G >= 2 else []
    done = [w for w in wheel if w is not None]
    choice = choose_wheel_model([w[0] for w in done], [w[1] for w in done], candidates)
    chosen_wheel = next(n for n, f in candidates.items() if f == choice.chosen)
    cal = pooled[chosen_wheel]
    limitations += cal.notes
    if len(candidates) > 1:
        (notes if chosen_wheel == "sigma_kappa_psi" else limitations).append("wheel model: " + choice.reason)
    heading_ok = cal.free[2]
    multipliers = None
    if track_width is not None:
        multipliers = cal.correction.multipliers(track_width)
        if not cal.free[2]:
            multipliers.pop("wheel_separation_multiplier")
        if not cal.free[1] and not cal.free[0]:
            multipliers = None
    else:
        limitations.append("no nominal track width (give --track-width or a setup's wheels.track): the left and right "
                           "radius multipliers cannot be told apart; the scale, heading drift, heading scale and "
                           "wheel_separation_multiplier are given")  # fmt: skip
    reimport = None
    if wheels is not None and wheels.get("imported_by") and heading_ok:
        reimport = reimport_parameters(cal.correction, {**wheels, "track": track_width})
    # --- held out: the correction of each fold, the systematic error before and after
    classes = _classes(legs)
    velocity = _velocity(cl)
    variable = _variable(legs)
    turn_bias = velocity == "bin"
    vcol, tcol = ("vx_odometry", "vtheta_odometry") if velocity == "odometry" else ("vx", "vtheta")
    # the noise model after the correction, fitted to every unit (its outliers are left out of every fold's fit too)
    corr = corrected_legs(cl, cal.correction, wheel_legs=wl)
    fm_all = _fit_models(corr, velocity, variable, turn_bias, outlier_alpha)
    fm_all.members = _members(corr, fm_all.groups, fm_all.removals, velocity)
    if fm_all.removals is not None and len(fm_all.removals):  # each group's outliers, removed before its statistics
        out = fm_all.removals[fm_all.removals["reason"] == "outlier"]
        counts = []
        for g, mask in zip(fm_all.groups, fm_all.members):
            b = corr[mask].iloc[0] if mask.any() else None
            counts.append(0 if b is None else int(((out["vx"] == b["vx"]) & (out["vtheta"] == b["vtheta"])).sum()))
        fm_all.groups = [replace(g, n_outliers=c) for g, c in zip(fm_all.groups, counts)]
    outliers = fm_all.removals[fm_all.removals["reason"] == "outlier"] if fm_all.removals is not None else None
    fold_rows, held, parts = [], [], []
    untested = 0
    e_nominal = leg_errors(wl)
    def one_fold(k: int):
        """Fold k: its correction, its held-out legs before and after, the noise models' held-out rows."""
        test_units = [u for u in order if folds_of[u] == k]
        is_test = np.isin(units, test_units)
        test, train = np.flatnonzero(is_test), np.flatnonzero(~is_test)
        row = {"fold": k, "held_out": ", ".join(test_units), "legs_fitted": len(train), "legs_held_out": len(test), "reason": ""}
        if len(train) < 3:
            row["reason"] = f"{len(train)} leg(s) to fit on"
            return row, None, [], 0
        cf = wheel[k][0][chosen_wheel]["correction"]  # fitted to the training units alone, their own weights
        row.update({n: getattr(cf, n) for n in PARAMETERS})
        corr_f = corrected_legs(cl, cf, wheel_legs=wl)  # every leg with this fold's correction
        tr, te = corr_f.iloc[train].reset_index(drop=True), corr_f.iloc[test].reset_index(drop=True)
        e0, e1 = e_nominal[test], te[list(_E)].to_numpy(float)
        held_k = pd.DataFrame({"unit": units[test], "fold": k, "class": classes[test], "session": legs["session"].to_numpy()[test],
                               "bag": legs["bag"].to_numpy()[test], "leg": legs["leg"].to_numpy()[test],
                               **{f"before_{c}": e0[:, m] for m, c in enumerate(_C)},
                               **{f"after_{c}": e1[:, m] for m, c in enumerate(_C)}})  # fmt: skip
        # the noise models of this fold: its training legs corrected by its correction; tested on its held-out legs
        if outliers is not None:  # the legs the outlier rule removed from every unit's groups stay out of the folds' fits
            tr = tr[~_removed(tr, outliers)]
        fm = _fit_models(tr, velocity, variable, turn_bias, None)
        # a held-out leg on a side none of the other units drove cannot be predicted by any model: it stays in
        # the comparison, and every model fails there (no valid Σ), counted for the note
        trained = {side_of(g.vx) for g in fm.groups}
        keep = te["in_group"].to_numpy()
        untested_k = int((keep & ~np.array([side_of(x) in trained for x in te[vcol]], dtype=bool)).sum())
        parts_k: list[pd.DataFrame] = []
        if not keep.any():
            return row, held_k, parts_k, untested_k
        te = te[keep]
        v, w, d = te[vcol].to_numpy(float), te[tcol].to_numpy(float), te["distance"].to_numpy(float)
        e = te[list(_E)].to_numpy(float)
        for name, model in (("quadratic", fm.quadratic), ("physical", fm.physical)):
            fitted = np.array([side_of(x) in _valid_sides(model) for x in v], dtype=bool)
            rows_m = _heldout_rows(model, name, e, v, w, d, fitted)
            rows_m["unit"] = units[test][keep]
            rows_m["fold"] = k
            rows_m["bag"] = te["bag"].to_numpy()
            rows_m["leg"] = te["leg"].to_numpy()
            rows_m["vx"], rows_m["vtheta"] = v, w
            parts_k.append(rows_m)
        return row, held_k, parts_k, untested_k

    if G >= 2:
        for row, held_k, parts_k, untested_k in pool.map(one_fold, range(K)):
            fold_rows.append(row)
            if held_k is not None:
                held.append(held_k)
            parts += parts_k
            untested += untested_k
    pool.shutdown()
    folds = pd.DataFrame(fold_rows)
    heldout = pd.concat(held, ignore_index=True) if held else pd.DataFrame()
    systematic = None
    if G >= 2 and len(heldout):
        systematic = systematic_error(heldout[[f"before_{c}" for c in _C]].to_numpy(), heldout[[f"after_{c}" for c in _C]].to_numpy(),
                                      heldout["class"], heldout["unit"], n_boot=n_boot, seed=seed)  # fmt: skip
    else:
        limitations.append(f"one {unit} only: no held-out comparison is possible (the calibration and the model are fitted "
                           f"on it and not tested; record several {unit}s)")  # fmt: skip
    # --- the models compared on the held-out units
    models = {"quadratic": fm_all.quadratic, "physical": fm_all.physical}
    nees = scores = None
    comparison: dict = {"units": 0}
    if parts:
        res = pd.concat(parts, ignore_index=True)
        nees = heldout_verdicts(res, by=("model",), cluster="unit")
        res["log_score"] = _log_score(res)
        scores = res
        comparison = _compare(res)
    bad = {m: degenerate_variances(mod, fm_all.groups) for m, mod in models.items() if mod is not None}
    bad = {m: why for m, why in bad.items() if why}
    refused = ""
    for m, why in bad.items():
        limitations.append(f"the {m} model is degenerate and is not written: {why}")
    chosen = _choose({m: v for m, v in models.items() if m not in bad}, nees, comparison, limitations)
    if chosen is None and bad:
        refused = "; ".join(f"the {m} model: {why}" for m, why in bad.items())
    if untested:
        limitations.append(f"{untested} held-out leg(s) in the groups lie on a side of vx where the other {unit}s give no group "
                           "(they did not drive it, or too few legs to make one): no model fitted without them can predict them, "
                           "and every model fails there (counted in the held-out verdicts)")  # fmt: skip
    # --- what the data cannot tell
    limitations += _coverage(cl, corr, fm_all, G, unit, velocity)
    if 2 <= G < 3:
        limitations.append(f"only {G} {unit}s: no standard error, interval or test is given (fewer than 3 independent units); "
                           "the estimates are printed without an uncertainty")  # fmt: skip
    elif 3 <= G < 30:
        limitations.append(f"only {G} {unit}s: the standard errors are CR2 with Bell-McCaffrey degrees of freedom (small-sample "
                           "cluster-robust), the cluster jackknife beside them; the held-out tests and the bootstrap interval rest "
                           f"on {G} independent units and are rough")  # fmt: skip
    for m, why in fm_all.why.items():
        if m == "quadratic_side":
            notes.append(f"the quadratic model lacks a side: {why}")
        else:
            limitations.append(f"the {m} model could not be fitted to the corrected legs: {why}")
    inference = wheel_inference(wl, cal, units)
    if G >= 3 and K == G and len(folds) and all(n in folds for n in PARAMETERS):  # leave one unit out: the refits' jackknife
        th = folds[list(PARAMETERS)].to_numpy(float)
        inference["se_jackknife_refit"] = np.where(inference["fitted"], np.sqrt((G - 1) / G * ((th - th.mean(axis=0)) ** 2).sum(axis=0)), np.nan)
    per_unit = per_class = None
    if len(heldout):
        per_unit, per_class = worse_after(heldout, "unit"), worse_after(heldout, "class")
        limitations += _worse_lines(per_unit, per_class, unit)
    return CalibrationResult(cl, unit, order, track_width, source, cal, multipliers, reimport, folds, heldout, systematic,
                             variable, fm_all.groups, fm_all.members, fm_all.removals, models, fm_all.why, nees, scores, comparison, chosen,
                             corr, limitations, notes, inference=inference, wheel_choice=choice, per_unit=per_unit,
                             per_class=per_class, refused=refused)  # fmt: skip


#: At most this many units or classes are named in one line (the report's tables hold them all).
MAX_NAMED = 8


def class_label(cls: str) -> str:
    """A class of :func:`_classes` for people: its group's velocities, or its direction and turn."""
    parts = cls.split("|")
    if parts[0] == "other":
        return f"{parts[1]} {parts[2]}, no group"
    return f"vx {float(parts[1]):+.2f}, vθ {float(parts[2]):+.2f}"


def _worse_lines(per_unit: pd.DataFrame, per_class: pd.DataFrame, unit: str) -> list[str]:
    """One line per kind (held-out unit, class) and component naming those the written correction
    made worse (the first :data:`MAX_NAMED`, the worst first)."""
    out = []
    for tab, key, what in ((per_unit, "unit", f"held-out {unit}s"), (per_class, "class", "classes of held-out legs")):
        for comp, u in (("theta", "mrad"), ("position", "mm")):
            bad = tab[tab[f"worse_{comp}"]]
            if not len(bad):
                continue
            bad = bad.assign(_d=bad[f"after_{comp}"] - bad[f"before_{comp}"]).sort_values("_d", ascending=False)
            label = (lambda k: class_label(k)) if key == "class" else str
            items = [f"{label(r[key])} ({r[f'before_{comp}'] * 1e3:.2f} -> {r[f'after_{comp}'] * 1e3:.2f} {u})" for _, r in bad.head(MAX_NAMED).iterrows()]
            more = f" and {len(bad) - MAX_NAMED} more (the report's tables)" if len(bad) > MAX_NAMED else ""
            name = "heading" if comp == "theta" else "position"
            out.append(f"the correction makes the held-out {name} error worse on {len(bad)} of {len(tab)} {what}: "
                       + "; ".join(items) + more)  # fmt: skip
    return out


def _pool(k: int, jobs: int | None):
    """Threads for the folds (independent: the re-integration's numpy work on the long increment
    arrays releases the GIL; the results are collected in fold order)."""
    from concurrent.futures import ThreadPoolExecutor

    from ..pipeline.legs import default_jobs

    return ThreadPoolExecutor(max_workers=max(1, min(k, jobs or default_jobs())))


def _wheels(cl: CalibrationLegs) -> dict | None:
    """The nominal wheels of the setups (their ``wheels`` key), when all sessions state the same."""
    found = [getattr(s, "wheels", None) for s in cl.setups.values()]
    if not found or any(w is None for w in found):
        return None
    first = found[0]
    return dict(first) if all(w == first for w in found) else None


#: A per-metre noise variance at or below this (m²/m, rad²/m) sits on its lower bound 0.
ZERO_VARIANCE = 1e-15


def degenerate_variances(model, groups: Sequence[GroupStats] = ()) -> str:
    """Why a fitted noise model is degenerate, or "": the physical model with a per-metre noise
    variance (q_long, q_lat, q_theta) on its lower bound 0 (its covariance is singular: a leg's error
    in that direction would be certain); the quadratic with a covariance that is not positive
    definite at a velocity it was fitted to (``groups``)."""
    params = getattr(model, "params", None)
    if params is not None:
        zero = [n for n in ("q_long", "q_lat", "q_theta") if not getattr(params, n) > ZERO_VARIANCE]
        if zero:
            return (f"its noise variance{'s' if len(zero) > 1 else ''} {', '.join(zero)} sit{'' if len(zero) > 1 else 's'} on 0, "
                    "the lower bound of the fit (a singular covariance)")  # fmt: skip
        return ""
    sides = _valid_sides(model)
    gs = [g for g in groups if side_of(g.vx) in sides]
    if not gs:
        return ""
    vx = np.array([g.vx for g in gs])
    vt = np.array([g.vtheta for g in gs])
    _, S = _predict(model, vx, vt, np.full(len(gs), gs[0].d0))
    w = np.linalg.eigvalsh(0.5 * (S + np.swapaxes(S, 1, 2)))
    bad = int(np.sum(~(w[:, 0] > 1e-12 * np.maximum(w[:, -1], 1e-300))))
    return f"its covariance is singular or not positive definite at {bad} of the {len(gs)} velocities it was fitted to" if bad else ""


def _compare(res: pd.DataFrame) -> dict:
    """The paired held-out comparison of the two models' log scores, the unit as the cluster."""
    piv = res.pivot_table(index=["unit", "bag", "leg"], columns="model", values="log_score", aggfunc="first")
    out = {"units": int(res["unit"].nunique()), "legs": int(len(piv))}
    if not {"quadratic", "physical"} <= set(piv.columns):
        return out
    q, ph = piv["quadratic"].to_numpy(), piv["physical"].to_numpy()
    out["failed"] = {"quadratic": int(np.sum(~np.isfinite(q))), "physical": int(np.sum(~np.isfinite(ph)))}
    ok = np.isfinite(q) & np.isfinite(ph)
    out["mean_score"] = {"quadratic": float(np.mean(q[ok])) if ok.any() else math.nan,
                         "physical": float(np.mean(ph[ok])) if ok.any() else math.nan}  # fmt: skip
    units = piv.index.get_level_values("unit").to_numpy()
    if ok.sum() >= 2 and len(set(units[ok])) >= 2:
        t = clustered_mean_test(ph[ok] - q[ok], units[ok], 0.0)
        out.update(difference=t["mean"], lo=t["lo"], hi=t["hi"], p=t["p"], clusters=t["clusters"])
    return out


def _choose(models: dict, nees: pd.DataFrame | None, comparison: dict, limitations: list[str]) -> str | None:
    """The model written: one with a valid Σ on every held-out leg over one without; of two, the
    higher held-out log score; without a held-out comparison the physical model (a valid Σ at every
    velocity by construction)."""
    fitted = [m for m in ("physical", "quadratic") if models.get(m) is not None]
    if not fitted:
        return None
    if len(fitted) == 1:
        return fitted[0]
    if nees is None or "failed" not in comparison:
        limitations.append("the model written is the physical one without a held-out comparison to choose by "
                           "(its covariance is valid at every velocity by construction)")  # fmt: skip
        return "physical"
    fail = comparison["failed"]
    if fail["physical"] == 0 and fail["quadratic"] > 0:
        return "physical"
    if fail["quadratic"] == 0 and fail["physical"] > 0:
        return "quadratic"
    ms = comparison["mean_score"]
    if not all(math.isfinite(v) for v in ms.values()):
        return "physical"
    return "physical" if ms["physical"] >= ms["quadratic"] else "quadratic"


def _coverage(cl: CalibrationLegs, corr: pd.DataFrame, fm: _Models, G: int, unit: str, velocity: str) -> list[str]:
    """What the recordings do not cover: sides never driven, the velocities the model was fitted on,
    groups resting on one unit, legs outside every group."""
    out = []
    g = corr[corr["in_group"]]
    vcol, tcol = ("vx_odometry", "vtheta_odometry") if velocity == "odometry" else ("vx", "vtheta")
    for side in SIDES:
        if not any(side_of(v) == side for v in g[vcol]) if len(g) else True:
            out.append(f"no {side} legs in the groups: the noise model says nothing about driving {side}")
    if len(g):
        vx = g[vcol].to_numpy()
        vt = g[tcol].to_numpy()
        what = "the legs' odometry velocities" if velocity == "odometry" else "the commanded velocities"
        out.append(f"the noise model was fitted at |vx| {np.min(np.abs(vx)):.2f}-{np.max(np.abs(vx)):.2f} m/s and vtheta "
                   f"{np.min(vt):+.2f} ... {np.max(vt):+.2f} rad/s ({what}); outside that it is extrapolated")  # fmt: skip
    n_out = int((~corr["in_group"]).sum())
    if n_out:
        out.append(f"{n_out} of {len(corr)} legs lie outside the setup's velocity groups (turning on the spot, or outside "
                   "the bins): they enter the systematic fit, not the noise model")  # fmt: skip
    if fm.groups and G >= 2:
        units = corr["session"] if unit == "session" else corr["bag"]
        gl = g.assign(_u=units[corr["in_group"]].to_numpy())
        by = gl.groupby(["trajectory", "vx", "vtheta"])["_u"].nunique()
        single = int((by == 1).sum())
        if single:
            out.append(f"{single} of {len(by)} velocity groups rest on one {unit} alone: their mean and covariance are "
                       f"that {unit}'s, not the robot's in general")  # fmt: skip
    return out
