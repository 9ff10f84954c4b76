"""The mean errors a model leaves, and the evidence that their vθ-dependence is a lever-arm effect.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy import stats as _sps

from ...models.physical import (
    PhysicalFit,
    fit_physical_model,
    frame_offset_error,
    heading_change,
    predict_mean,
    side_of_group,
)
from ...core.statistics import GroupStats
from ._common import _E

__all__ = ["mean_residuals", "lever_arm_table", "lever_arm_evidence", "lever_arm_robustness"]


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
