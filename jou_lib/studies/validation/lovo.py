"""Prediction of held-out velocities: leave-one-velocity-out cross-validation of the quadratic and the
physical model, its summary and its split into interpolation and extrapolation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from ...models.quadratic import COMPONENTS, SIDES, design_matrix, fit_quadratic, side_of
from ...models.physical import fit_physical_model
from ...core.statistics import COV_KEYS, GroupStats, cov_to_vec, vec_to_cov
from ._common import _E, _side_groups

__all__ = ["kl_divergence", "lovo_cv", "lovo_summary", "lovo_regions", "lovo_breakdown"]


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
