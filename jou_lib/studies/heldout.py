"""Models of the odometry error fitted on some recordings and tested on others: leave one trial out.

The thesis fits and reports its model on the same legs (§6.4.3). On real recordings with a pose
reference (:mod:`jou_lib.pipeline.pose_tracks`) a model can instead be judged on a truth it was not built
from: for each trial in turn, the quadratic model (:func:`jou_lib.models.quadratic.fit_model`, 4.57–4.67) and
the physical model (:func:`jou_lib.models.physical.fit_physical_model`) are fitted to the pooled group
statistics of the **other** trials' legs, and both are run in the §7 accumulator
(:func:`jou_lib.studies.validation.accumulate_tracks`) over the held-out trial's legs, with linear (4.68,
7.3) and compounded (SE(2)) distance scaling, and compared with the reference at every checkpoint.

* **Pooling.** Groups of a setup with ``groups.by: measured`` are velocity bins; legs of every
  trial in a bin form one group (:func:`pooled_groups`), and the group is fitted at the mean
  velocity of its legs (``velocity='odometry'``: each leg's vx = signed path / duration and
  vθ = heading change / duration of the odometry the robot itself has, so the model is fed what a
  robot would feed it online; ``'bin'``: the bin centres of ``LEGS.csv``).
* **Sides.** ``sides`` restricts both the fit and the held-out legs (a robot driven backward at one
  vθ only cannot give a quadratic for vx < 0); both models are fitted to the same groups and
  tested on the same legs.
* **The physical model** of a pose reference has one reference point (base_link through the
  setup's ``body_in_base``), so every group and track uses the lever arm of one side (``side``):
  what it fits is the reference point's offset from the centre the odometry turns about. Without
  commands the turn bias is not identified (the velocities are measured), so it is off by default.
* **Verdicts** (:func:`heldout_verdicts`): every held-out leg counts; a model without a valid Σ on a
  leg fails there (it is not a leg removed from every model); the average NEES is tested with the
  held-out **trial** as the independent unit (legs of a trial share its clock offset, body yaw and
  gyro bias: :mod:`jou_lib.studies.clustered`), and the tests of a table are adjusted together
  (Holm), so that no ranking is read off counts of passed checkpoints.
* **Frames** (``frames`` of :func:`leave_one_trial_out`): every leg of a fold can be re-expressed in
  another base frame, e.g. that of the body offset estimated without the held-out trial.

Pure computation on legs tables and tracks.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from ..models.accumulator import SCALINGS
from ..errors import JouError
from ..pipeline.groups import group_statistics, outlier_mask
from ..models.quadratic import SIDES, fit_model, side_of
from ..models.physical import fit_physical_model
from ..core.statistics import COV_KEYS, GroupStats, vec_to_cov
from ..pipeline.pose_tracks import CheckpointTrack, reframe_tracks
from .clustered import clustered_anees, holm
from .validation import accumulate_tracks, consistency, nees

__all__ = [
    "POOLED",
    "VELOCITIES",
    "odometry_velocities",
    "pooled_groups",
    "groups_frame",
    "fit_models",
    "mean_chi2",
    "HeldOut",
    "leave_one_trial_out",
    "heldout_consistency",
    "leg_nees",
    "heldout_verdicts",
    "rank_consistency",
    "heldout_prediction",
]

#: The trajectory name of the pooled groups.
POOLED = "pooled"
#: Where the models' velocities come from.
VELOCITIES = ("odometry", "bin")
_E = ("e_x", "e_y", "e_theta")


def odometry_velocities(legs: pd.DataFrame, tracks: Sequence[CheckpointTrack]) -> pd.DataFrame:
    """Each leg's mean velocities from the odometry of its track: ``vx_odometry`` = ± path length /
    duration (the sign of the leg's direction), ``vtheta_odometry`` = continuous heading change /
    duration (rad/s). ``legs`` and ``tracks`` row for row (:func:`jou_lib.pipeline.pose_tracks.leg_tracks`);
    returns a copy of ``legs`` with the two columns."""
    if len(legs) != len(tracks):
        raise ValueError(f"{len(legs)} legs but {len(tracks)} tracks")
    out = legs.copy()
    dur = (legs["t_end_ns"].to_numpy(np.int64) - legs["t_start_ns"].to_numpy(np.int64)) * 1e-9
    sign = np.where(legs["direction"].to_numpy() == "backward", -1.0, 1.0)
    dist = np.array([t.distance[-1] for t in tracks])
    dth = np.array([_heading_change(t) for t in tracks])
    out["vx_odometry"] = sign * dist / dur
    out["vtheta_odometry"] = dth / dur
    return out


def _heading_change(t: CheckpointTrack) -> float:
    """The odometry's continuous heading change over a track (rad), summed over its samples."""
    th = np.arctan2(t.T_odo[:, 1, 0], t.T_odo[:, 0, 0])
    return float(np.sum(np.angle(np.exp(1j * np.diff(th)))))


def pooled_groups(
    legs: pd.DataFrame,
    *,
    velocity: str = "odometry",
    errors: str = "filtered",
    outlier_alpha: float | None = 0.01,
    name: str = POOLED,
) -> tuple[list[GroupStats], pd.DataFrame]:
    """Group statistics (4.55–4.56) of legs pooled over trials: one group per velocity bin.

    Parameters
    ----------
    legs : DataFrame
        A legs table; with ``velocity='odometry'`` it needs ``vx_odometry`` and ``vtheta_odometry``
        (:func:`odometry_velocities`).
    velocity : {'odometry', 'bin'}
        The groups' (vx, vθ): the mean over the group's kept legs of the odometry's velocities, or
        the bin centres.
    errors : {'filtered', 'raw'}
        Whose errors: ``e_*`` (the odometry under test) or ``raw_e_*`` (the raw odometry).
    outlier_alpha : float or None
        The outlier rule of :func:`jou_lib.pipeline.groups.group_statistics`.

    Returns
    -------
    groups, removals
        As :func:`jou_lib.pipeline.groups.group_statistics`; ``trajectory`` is ``name``.
    """
    if velocity not in VELOCITIES:
        raise ValueError(f"velocity must be one of {VELOCITIES}, got {velocity!r}")
    if errors not in ("filtered", "raw"):
        raise ValueError(f"errors must be 'filtered' or 'raw', got {errors!r}")
    df = legs.copy()
    df["trajectory"] = name
    if errors == "raw":
        for c in _E:
            df[c] = df[f"raw_{c}"]
    groups, removals = group_statistics(df, outlier_alpha=outlier_alpha, source=f"pooled legs ({errors} odometry)")
    if velocity == "bin":
        return groups, removals
    kept = df[~outlier_mask(df, removals)]
    out = []
    for g in groups:
        sel = kept[(kept["vx"] == g.vx) & (kept["vtheta"] == g.vtheta) & (kept["imu_ok"] == g.imu_ok)]
        out.append(replace(g, vx=float(sel["vx_odometry"].mean()), vtheta=float(sel["vtheta_odometry"].mean())))
    return out, removals


def groups_frame(groups: Sequence[GroupStats]) -> pd.DataFrame:
    """Group statistics as a table for reading: direction, vx (m/s), vθ (rad/s), n, outliers, and
    the means and standard deviations of e_x, e_y (mm) and e_θ (mrad)."""
    rows = []
    for g in groups:
        sd = np.sqrt(np.diag(g.cov))
        rows.append({"direction": side_of(g.vx), "vx": g.vx, "vtheta": g.vtheta, "n": g.n, "outliers": g.n_outliers,
                     "mean e_x (mm)": g.e_x * 1e3, "mean e_y (mm)": g.e_y * 1e3, "mean e_theta (mrad)": g.e_theta * 1e3,
                     "sd e_x (mm)": sd[0] * 1e3, "sd e_y (mm)": sd[1] * 1e3, "sd e_theta (mrad)": sd[2] * 1e3})  # fmt: skip
    return pd.DataFrame(rows)


def fit_models(
    groups: Sequence[GroupStats],
    sides: Sequence[str] = SIDES,
    *,
    side: str = "LEFT",
    turn_bias: bool = False,
    readout: bool = False,
) -> dict:
    """The quadratic and the physical model fitted to the same groups (those of ``sides``).

    Returns ``{'quadratic': QuadraticModel, 'physical': PhysicalFit}``; the quadratic has only the
    sides asked for, and pools the groups' speeds (each group sits at its legs' mean odometry speed,
    so the speeds differ slightly: ``fit_model(..., pool_speeds=True)``, a vθ model as the thesis's). The physical model: one lever arm (``side`` for every group), scale, drift,
    (``turn_bias``), and the per-metre noise (and with ``readout`` a per-leg readout variance).
    """
    used = [g for g in groups if side_of(g.vx) in sides]
    quad = fit_model(used, sides=sides, pool_speeds=True)
    phys = fit_physical_model(used, lever="mirrored", turn_bias=turn_bias, readout=readout,
                              sides={g.trajectory: side for g in used})  # fmt: skip
    return {"quadratic": quad, "physical": phys}


def mean_chi2(groups: Sequence[GroupStats], model, side: str = "LEFT") -> tuple[float, int]:
    """How well a model's mean error fits the group means: ``χ² = Σ_g Σ_i (µ_gi − m_i(g))² n_g / Σ_g,ii``
    over the groups and the three components (each weighted by its sampling variance, correlations
    between components ignored, so that models are compared on one footing), and the number of terms.

    ``model``: a quadratic model (its side of each group's vx) or a physical model (at each group's
    vx, vθ and d0, with the lever arm of ``side``).
    """
    chi2, terms = 0.0, 0
    for g in groups:
        if hasattr(model, "params"):
            mu = model.mean_cov(g.vx, g.vtheta, g.d0, side)[0]
        else:
            mu = model.side(g.vx).mean_cov(g.vtheta)[0] * g.d0 / model.d0
        chi2 += float(np.sum((g.mean - mu) ** 2 * g.n / np.diag(g.cov)))
        terms += 3
    return chi2, terms


@dataclass(frozen=True)
class HeldOut:
    """The result of :func:`leave_one_trial_out`.

    ``folds``: one row per held-out trial — legs fitted, groups, the fitted vθ range, held-out legs
    and how many lie outside that range, or why no model was fitted. ``residuals``: one row per
    (fold, model, scaling, held-out leg, checkpoint), the columns of
    :func:`jou_lib.studies.validation.accumulate_tracks` plus ``fold``, ``model``, ``scaling``, ``bag``,
    ``leg``, ``extrapolated`` and the odometry's own (uncorrected) error ``e_x``, ``e_y``, ``e_theta``.
    ``models``: fold → the fitted models.
    """

    folds: pd.DataFrame
    residuals: pd.DataFrame
    models: dict


def leave_one_trial_out(
    legs: pd.DataFrame,
    tracks: Sequence[CheckpointTrack],
    *,
    track_legs: pd.DataFrame | None = None,
    sides: Sequence[str] = ("forward",),
    velocity: str = "odometry",
    scalings: Sequence[str] = SCALINGS,
    outlier_alpha: float | None = 0.01,
    side: str = "LEFT",
    turn_bias: bool = False,
    readout: bool = False,
    frames: Mapping[str, np.ndarray] | None = None,
    fit_tracks: Sequence[CheckpointTrack] | None = None,
) -> HeldOut:
    """Fit on all trials but one, test on that one's legs; every trial in turn.

    Parameters
    ----------
    legs : DataFrame
        The legs the models are fitted to (one leg length, d0), with ``trajectory`` naming the
        trial; with ``velocity='odometry'`` the columns of :func:`odometry_velocities`.
    tracks : sequence of CheckpointTrack
        The legs to test (any length, checkpoints along them), ``trajectory`` naming the trial.
    track_legs : DataFrame, optional
        The tracks' legs table, row for row, with ``vx_odometry``/``vtheta_odometry``: the tracks'
        velocities (``velocity='odometry'``); without it the tracks keep their own vx, vθ.
    sides : sequence of {'forward', 'backward'}
        Sides fitted and tested.
    velocity, outlier_alpha
        As :func:`pooled_groups` (the held-out legs are not screened for outliers).
    scalings : sequence of {'linear', 'compounded'}
    side, turn_bias, readout
        As :func:`fit_models`.
    frames : mapping, optional
        Fold (the held-out trial) → a base-frame change ``D`` (3, 3) applied to every leg of that fold,
        fitted and held out (:func:`jou_lib.pipeline.pose_tracks.reframe_tracks`), e.g. the body offset
        estimated without the held-out trial (:func:`jou_lib.pipeline.pose_tracks.loto_body_offsets`,
        :func:`jou_lib.pipeline.pose_tracks.body_frame_change`); a fold not in it is unchanged. Needs
        ``fit_tracks``.
    fit_tracks : sequence of CheckpointTrack, optional
        The tracks of ``legs``, row for row: with ``frames`` the fitted legs' errors are their last
        checkpoint's in the fold's frame.

    Returns
    -------
    HeldOut
    """
    if track_legs is not None and velocity == "odometry":
        if len(track_legs) != len(tracks):
            raise ValueError(f"{len(track_legs)} track legs but {len(tracks)} tracks")
        tracks = [replace(t, vx=float(vx), vtheta=float(vt))
                  for t, vx, vt in zip(tracks, track_legs["vx_odometry"], track_legs["vtheta_odometry"])]  # fmt: skip
    if frames is not None and (fit_tracks is None or len(fit_tracks) != len(legs)):
        raise ValueError("frames need fit_tracks, the tracks of legs row for row")
    trials = list(dict.fromkeys(list(legs["trajectory"]) + [t.trajectory for t in tracks]))
    fold_rows, parts, models = [], [], {}
    for trial in trials:
        fold_legs, fold_tracks = legs, tracks
        if frames is not None and trial in frames:
            fold_legs = legs.copy()
            fold_legs[list(_E)] = np.array([t.errors[-1] for t in reframe_tracks(fit_tracks, frames[trial])])
            fold_tracks = reframe_tracks(tracks, frames[trial])
        train = fold_legs[fold_legs["trajectory"] != trial]
        test = [t for t in fold_tracks if t.trajectory == trial and side_of(t.vx) in sides]
        row = {"fold": trial, "legs_fitted": 0, "groups": 0, "vtheta_min": np.nan, "vtheta_max": np.nan,
               "legs_tested": len(test), "extrapolated": 0, "quadratic_not_psd": 0, "reason": ""}  # fmt: skip
        if not test:
            row["reason"] = "no held-out leg on the fitted sides"
            fold_rows.append(row)
            continue
        try:
            groups, removals = pooled_groups(train, velocity=velocity, outlier_alpha=outlier_alpha)
            fitted = fit_models(groups, sides, side=side, turn_bias=turn_bias, readout=readout)
        except JouError as err:
            row["reason"] = str(err)
            fold_rows.append(row)
            continue
        used = [g for g in groups if side_of(g.vx) in sides and g.imu_ok]
        vt = [g.vtheta for g in used]
        out_of_range = {id(t): not (min(vt) <= t.vtheta <= max(vt)) for t in test}
        row.update(legs_fitted=int(sum(g.n for g in used)), groups=len(used), vtheta_min=min(vt), vtheta_max=max(vt),
                   extrapolated=int(sum(out_of_range.values())))  # fmt: skip
        fold_rows.append(row)
        models[trial] = fitted
        own = _own_errors(test)
        quad = fitted["quadratic"]
        not_psd = {id(t): bool(np.linalg.eigvalsh(quad.side(t.vx).mean_cov(t.vtheta)[1])[0] < 0) for t in test}
        row["quadratic_not_psd"] = int(sum(not_psd.values()))
        for name, model in fitted.items():
            for sc in scalings:
                res = accumulate_tracks(model, test, sc)
                res.insert(0, "scaling", sc)
                res.insert(0, "model", name)
                res.insert(0, "fold", trial)
                res["bag"] = [t.bag for t in test for _ in t.index]
                res["leg"] = [t.leg for t in test for _ in t.index]
                res["extrapolated"] = [out_of_range[id(t)] for t in test for _ in t.index]
                res["quadratic_not_psd"] = [not_psd[id(t)] for t in test for _ in t.index]
                res[["e_x", "e_y", "e_theta"]] = own
                parts.append(res)
    folds = pd.DataFrame(fold_rows)
    if not parts:
        raise JouError("leave one trial out", "no fold could be fitted and tested: " + "; ".join(folds["reason"]))
    return HeldOut(folds, pd.concat(parts, ignore_index=True), models)


def _own_errors(tracks: Sequence[CheckpointTrack]) -> np.ndarray:
    return np.vstack([t.errors for t in tracks])


def _positive_definite(residuals: pd.DataFrame, rtol: float = 1e-9) -> np.ndarray:
    """Per row: whether the accumulated Σ is positive definite (smallest eigenvalue above ``rtol``
    times the largest; a Σ projected to PSD has exact zeros and an infinite NEES)."""
    S = vec_to_cov(residuals[[f"s_{k[2:]}" for k in COV_KEYS]].to_numpy())
    lam = np.linalg.eigvalsh(S)
    return lam[:, 0] > rtol * np.abs(lam[:, -1])


def heldout_consistency(residuals: pd.DataFrame, level: float = 0.95, by: Sequence[str] = ("model", "scaling", "checkpoint"),
                        same_legs: bool = True) -> pd.DataFrame:  # fmt: skip
    """NEES of the held-out legs per (model, scaling, checkpoint), pooled over the folds.

    A leg whose accumulated Σ is not positive definite has no finite NEES. With ``same_legs`` every
    row uses the same legs: those (fold, bag, leg, checkpoint) at which every model and scaling
    gives a positive definite Σ; otherwise each row uses its own. One row per group of ``by`` (add
    ``'fold'`` for one row per held-out trial) with the median distance, ``not_pd`` (legs left out
    for their own Σ), ``left_out`` (legs left out in all) and the fields of
    :func:`jou_lib.studies.validation.consistency` (``n``, the average NEES and its χ² bounds, the fraction
    inside the ``level`` region, the per-component means of rᵢ²/Σᵢᵢ).
    """
    res = residuals.assign(_pd=_positive_definite(residuals))
    keys = ["fold", "bag", "leg", "checkpoint"]
    if same_legs:
        ok_all = res.groupby(keys)["_pd"].transform("all")
    else:
        ok_all = res["_pd"]
    res = res.assign(_use=ok_all.to_numpy())
    rows = []
    by = list(by)
    for key, sub in res.groupby(by, sort=False):
        row = dict(zip(by, key if isinstance(key, tuple) else (key,)))
        row["distance"] = float(sub["distance"].median())
        use = sub[sub["_use"]]
        if len(use):
            r = use[["r_x", "r_y", "r_theta"]].to_numpy()
            S = vec_to_cov(use[[f"s_{k[2:]}" for k in COV_KEYS]].to_numpy())
            row.update(consistency(r, S, level))
        else:
            row["n"] = 0
        # after consistency(): these count the legs of the whole group, not only those used
        row.update(not_pd=int((~sub["_pd"]).sum()), left_out=int((~sub["_use"]).sum()))
        rows.append(row)
    return pd.DataFrame(rows)


def leg_nees(residuals: pd.DataFrame) -> np.ndarray:
    """Each row's NEES rᵀΣ⁻¹r, ``inf`` where the accumulated Σ is not positive definite (no valid
    covariance: a failure of that model on that leg)."""
    ok = _positive_definite(residuals)
    e = np.full(len(residuals), np.inf)
    if ok.any():
        use = residuals[ok]
        e[ok] = nees(use[["r_x", "r_y", "r_theta"]].to_numpy(), vec_to_cov(use[[f"s_{k[2:]}" for k in COV_KEYS]].to_numpy()))
    return e


def heldout_verdicts(residuals: pd.DataFrame, level: float = 0.95, by: Sequence[str] = ("model", "scaling", "checkpoint"),
                     cluster: str = "fold") -> pd.DataFrame:  # fmt: skip
    """NEES of **every** held-out leg per (model, scaling, checkpoint), tested with the held-out trial
    as the independent unit, a family of tests adjusted by Holm.

    Unlike :func:`heldout_consistency` with ``same_legs``, no leg is removed from every model because
    one of them has no valid Σ there: a leg where a model's accumulated Σ is not positive definite
    is a failure of that model (:func:`leg_nees` = ∞), counted in ``failed``, and the model fails the
    test. Per row (:func:`jou_lib.studies.clustered.clustered_anees` over the rows' ``cluster``): the
    median ``distance``, ``n`` legs, ``trials``, ``failed``, ``failed_trials``, ``anees`` (over the
    valid legs, for reading), the naive χ² bounds of all n legs (``anees_lo``, ``anees_hi``,
    ``naive_inside``: as if the legs were independent), the cluster-robust ``se``, ``se_naive``,
    ``design_effect``, the t(trials − 1) interval ``lo``–``hi`` of the mean NEES and the ``p`` of
    mean NEES = 3; the per-component means of rᵢ²/Σᵢᵢ over the valid legs (``nees_x``, ``nees_y``,
    ``nees_theta``); ``p_holm``, Holm's adjustment over all rows of the table (a failure counts as
    p = 0), and ``verdict``: 'fails', 'rejected' (``p_holm`` below 1 − level), 'untestable here' (too few
    trials, or so much spread between them that no ANEES could be rejected: ``detectable`` ∞) or
    'not rejected' (the data cannot tell it from consistent — not a confirmation; ``detectable``:
    the smallest ANEES these trials could have rejected, :func:`jou_lib.studies.clustered.detectable_anees`).
    """
    res = residuals.assign(_nees=leg_nees(residuals))
    rows = []
    by = list(by)
    for key, sub in res.groupby(by, sort=False):
        row = dict(zip(by, key if isinstance(key, tuple) else (key,)))
        row["distance"] = float(sub["distance"].median())
        row.update(clustered_anees(sub["_nees"].to_numpy(), sub[cluster].to_numpy(), 3, level))
        ok = np.isfinite(sub["_nees"].to_numpy())
        S = vec_to_cov(sub[[f"s_{k[2:]}" for k in COV_KEYS]].to_numpy()[ok])
        r = sub[["r_x", "r_y", "r_theta"]].to_numpy()[ok]
        per = (r**2 / np.diagonal(S, axis1=1, axis2=2)).mean(axis=0) if ok.any() else np.full(3, np.nan)
        row.update(nees_x=float(per[0]), nees_y=float(per[1]), nees_theta=float(per[2]))
        rows.append(row)
    out = pd.DataFrame(rows)
    p = np.where(out["failed"] > 0, 0.0, out["p"].to_numpy(float))
    out["p_holm"] = holm(p)
    untestable = ~np.isfinite(out["p"].to_numpy(float)) | ~(out["detectable"].to_numpy(float) < np.inf)
    out["verdict"] = np.where(out["failed"] > 0, "fails",
                              np.where(out["p_holm"] < 1 - level, "rejected",
                                       np.where(untestable, "untestable here", "not rejected")))  # fmt: skip
    return out


def rank_consistency(table: pd.DataFrame) -> pd.DataFrame:
    """Rank each (model, scaling) of a :func:`heldout_consistency` table over its checkpoints.

    Per (model, scaling): ``checkpoints``; ``inside`` — at how many the average NEES lies within its
    χ² bounds; ``inside_all`` — at how many the per-component NEES (x, y, θ) lie within their 1-DoF
    bounds too; ``mean_abs_log`` — the mean of |ln(ANEES/3)|, how far from consistent on a ratio
    scale (0: exactly 3). Sorted best first: most ``inside``, then the smallest ``mean_abs_log``.
    """
    rows = []
    for (model, sc), sub in table.groupby(["model", "scaling"], sort=False):
        ok = (sub["anees"] >= sub["anees_lo"]) & (sub["anees"] <= sub["anees_hi"])
        comp = np.all([(sub[c] >= sub["nees1_lo"]) & (sub[c] <= sub["nees1_hi"]) for c in ("nees_x", "nees_y", "nees_theta")], axis=0)
        rows.append({"model": model, "scaling": sc, "checkpoints": len(sub), "inside": int(ok.sum()),
                     "inside_all": int((ok & comp).sum()), "mean_abs_log": float(np.mean(np.abs(np.log(sub["anees"] / 3.0))))})  # fmt: skip
    out = pd.DataFrame(rows)
    return out.sort_values(["inside", "mean_abs_log"], ascending=[False, True], kind="stable").reset_index(drop=True)


def heldout_prediction(residuals: pd.DataFrame) -> pd.DataFrame:
    """How well each model's mean correction predicts the held-out errors, per checkpoint.

    RMS over the held-out legs of the accumulator's residual ``r`` (the model-corrected pose against
    the reference) per component, next to the RMS of the odometry's own error ``e`` (no model):
    ``rms_r_*`` < ``rms_e_*`` means the model's mean error is a useful correction. The mean
    correction does not depend on the scaling, so one row per (model, checkpoint) (the first
    scaling's rows), plus one row ``model='none'`` for the uncorrected odometry.
    """
    rows = []
    first = residuals["scaling"].iloc[0]
    sub0 = residuals[residuals["scaling"] == first]
    for (model, c), sub in sub0.groupby(["model", "checkpoint"], sort=False):
        rows.append({"model": model, "checkpoint": int(c), "distance": float(sub["distance"].median()), "n": len(sub),
                     **{f"rms_{k}": float(np.sqrt(np.mean(sub[f"r_{k[2:]}"] ** 2))) for k in _E}})  # fmt: skip
    one = sub0[sub0["model"] == sub0["model"].iloc[0]]
    for c, sub in one.groupby("checkpoint", sort=False):
        rows.append({"model": "none", "checkpoint": int(c), "distance": float(sub["distance"].median()), "n": len(sub),
                     **{f"rms_{k}": float(np.sqrt(np.mean(sub[k] ** 2))) for k in _E}})  # fmt: skip
    return pd.DataFrame(rows)
