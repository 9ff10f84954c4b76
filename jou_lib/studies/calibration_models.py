"""The noise models of ``jou calibrate`` after the wheel correction (part of
:mod:`jou_lib.studies.calibration`): both models fitted to the corrected legs' groups, their
predictions of held-out legs (rows for :func:`jou_lib.studies.heldout.heldout_verdicts`), the
leave-one-out outlier rule in closed form, the paired log-score comparison, the choice of the model
written, and the check that refuses a degenerate fit (a noise variance on its bound 0). Pure
computation."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..core.statistics import GroupStats
from ..errors import JouError
from ..models.quadratic import SIDES, fit_model, side_of
from ..pipeline.calibration_legs import CalibrationLegs
from .clustered import clustered_mean_test
from .heldout import POOLED, heldout_verdicts, pooled_groups

__all__ = ["loo_outlier_statistics", "fit_physical_model_common", "degenerate_variances", "ZERO_VARIANCE", "fit_all_models",
           "fold_noise_rows", "choose_noise_model", "model_notes"]

#: The distance scaling of the held-out accumulation (one checkpoint at the leg end: the two agree at d0).
SCALING = "compounded"
_E = ("e_x", "e_y", "e_theta")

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
    if not len(df) or not len(outliers):
        return np.zeros(len(df), dtype=bool)
    gone = pd.MultiIndex.from_arrays([outliers["bag"].astype(str).to_numpy(object), outliers["leg"].astype(int).to_numpy()])
    keys = pd.MultiIndex.from_arrays([df["bag"].astype(str).to_numpy(object), df["leg"].astype(int).to_numpy()])
    return np.asarray(keys.isin(gone), dtype=bool)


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
    if comparison.get("legs") and all(fail[m] == comparison["legs"] for m in fitted):
        limitations.append(f"no model is written: neither predicts a single one of the {comparison['legs']} held-out legs "
                           "(no valid Σ there: no model fitted without a held-out unit could be made, or none covers its "
                           "legs); the held-out data support neither")  # fmt: skip
        return None
    if fail["physical"] == 0 and fail["quadratic"] > 0:
        return "physical"
    if fail["quadratic"] == 0 and fail["physical"] > 0:
        return "quadratic"
    ms = comparison["mean_score"]
    if not all(math.isfinite(v) for v in ms.values()):
        return "physical"
    return "physical" if ms["physical"] >= ms["quadratic"] else "quadratic"


def fit_all_models(corr: pd.DataFrame, velocity: str, variable: str, turn_bias: bool, alpha: float | None
                   ) -> tuple[_Models, pd.DataFrame | None]:  # fmt: skip
    """Both models fitted to every unit's corrected legs, the legs of each group kept (``members``) and its
    outliers counted (removed before its statistics); also the outliers, which stay out of every fold's fit."""
    fm_all = _fit_models(corr, velocity, variable, turn_bias, alpha)
    fm_all.members = _members(corr, fm_all.groups, fm_all.removals, velocity)
    if fm_all.removals is not None and len(fm_all.removals):  # each group's outliers, removed before its statistics
        out = fm_all.removals[fm_all.removals["reason"] == "outlier"]
        counts = []
        for g, mask in zip(fm_all.groups, fm_all.members):
            b = corr[mask].iloc[0] if mask.any() else None
            counts.append(0 if b is None else int(((out["vx"] == b["vx"]) & (out["vtheta"] == b["vtheta"])).sum()))
        fm_all.groups = [replace(g, n_outliers=c) for g, c in zip(fm_all.groups, counts)]
    outliers = fm_all.removals[fm_all.removals["reason"] == "outlier"] if fm_all.removals is not None else None
    return fm_all, outliers


def fold_noise_rows(tr: pd.DataFrame, te: pd.DataFrame, test_units: NDArray, k: int, velocity: str, variable: str,
                    turn_bias: bool, outliers: pd.DataFrame | None) -> tuple[list[pd.DataFrame], int]:  # fmt: skip
    """Fold ``k``'s noise models: both fitted to its training legs ``tr`` corrected by its correction, each
    predicting its held-out legs ``te`` (of ``test_units``; :func:`_heldout_rows`). Also the held-out legs
    in the groups on a side none of the training units drove (no model can predict them: they stay in the
    comparison as failures, counted for the note)."""
    vcol, tcol = ("vx_odometry", "vtheta_odometry") if velocity == "odometry" else ("vx", "vtheta")
    if outliers is not None:  # the legs the outlier rule removed from every unit's groups stay out of the folds' fits
        tr = tr[~_removed(tr, outliers)]
    fm = _fit_models(tr, velocity, variable, turn_bias, None)
    trained = {side_of(g.vx) for g in fm.groups}
    keep = te["in_group"].to_numpy()
    untested = int((keep & ~np.array([side_of(x) in trained for x in te[vcol]], dtype=bool)).sum())
    parts: list[pd.DataFrame] = []
    if not keep.any():
        return parts, untested
    te = te[keep]
    v, w, d = te[vcol].to_numpy(float), te[tcol].to_numpy(float), te["distance"].to_numpy(float)
    e = te[list(_E)].to_numpy(float)
    for name, model in (("quadratic", fm.quadratic), ("physical", fm.physical)):
        fitted = np.array([side_of(x) in _valid_sides(model) for x in v], dtype=bool)
        rows_m = _heldout_rows(model, name, e, v, w, d, fitted)
        rows_m["unit"] = test_units[keep]
        rows_m["fold"] = k
        rows_m["bag"] = te["bag"].to_numpy()
        rows_m["leg"] = te["leg"].to_numpy()
        rows_m["vx"], rows_m["vtheta"] = v, w
        parts.append(rows_m)
    return parts, untested


def choose_noise_model(fm_all: _Models, parts: list[pd.DataFrame], limitations: list[str]
                       ) -> tuple[dict, pd.DataFrame | None, pd.DataFrame | None, dict, str | None, str]:  # fmt: skip
    """The models fitted to every unit, compared on the held-out legs of the folds (``parts``:
    :func:`fold_noise_rows`): (models, the held-out verdicts by model, the per-leg scores, the paired
    comparison, the model written (:func:`_choose`; None: none), why none where a degenerate fit was refused)."""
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
    candidates = {m: v for m, v in models.items() if m not in bad}
    unsupported = _unsupported(candidates, nees)
    chosen = _choose({m: v for m, v in candidates.items() if m not in unsupported}, nees, comparison, limitations)
    if chosen is None and (bad or unsupported):
        refused = "; ".join([f"the {m} model: {why}" for m, why in bad.items()] + [f"the {m} model: {why}" for m, why in unsupported.items()])
    for m, why in unsupported.items():
        limitations.append(f"the {m} model is not written: {why}: the held-out units do not support it")
    return models, nees, scores, comparison, chosen, refused


def _unsupported(models: dict, nees: pd.DataFrame | None) -> dict[str, str]:
    """The fitted models that the held-out units do not support — their held-out verdict is 'fails' (no
    valid Σ on some held-out legs) or 'rejected' (:func:`jou_lib.studies.heldout.heldout_verdicts`) — and
    why: MODEL.yaml is only what held-out data support (without a held-out comparison, or where the units
    cannot test it, a model is written with that said)."""
    if nees is None:
        return {}
    out = {}
    for r in nees.itertuples():
        if models.get(r.model) is None or r.verdict not in ("fails", "rejected"):
            continue
        failed = f", no valid Σ on {int(r.failed)} of {int(r.n)}" if r.failed else ""
        out[r.model] = f"held out it {r.verdict} (ANEES {r.anees:.3g} over {int(r.n)} legs of {int(r.trials)} units{failed})"
    return out


def model_notes(fm: _Models, notes: list[str], limitations: list[str]) -> None:
    """What could not be fitted to the corrected legs: a side the quadratic model lacks (a note), a model
    not fitted at all (a limitation)."""
    for m, why in fm.why.items():
        if m == "quadratic_side":
            notes.append(f"the quadratic model lacks a side: {why}")
        else:
            limitations.append(f"the {m} model could not be fitted to the corrected legs: {why}")
