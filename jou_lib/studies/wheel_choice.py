"""Which wheel model the held-out units support, and what its parameters' uncertainty is with few units.

Two questions :func:`jou_lib.studies.calibration.calibration_study` asks of the wheel correction
(σ, κ, ψ) of :mod:`jou_lib.models.kinematics` before it writes one:

* **The uncertainty of (σ, κ, ψ) on few units** (:func:`wheel_inference`). The fit's cluster-robust
  CR1 standard errors are too small with five or six units. Here the fit is linearised at its optimum
  (the whitened Jacobian and residuals of its last generalised-least-squares pass) and given the CR2
  covariance with Bell–McCaffrey degrees of freedom per parameter (the t interval printed) and the
  cluster jackknife beside it (:func:`jou_lib.studies.clustered.cr2_regression`); with fewer than
  :data:`jou_lib.studies.clustered.MIN_CLUSTERS` units no standard error or interval at all.
* **(σ, ψ) or (σ, κ, ψ)** (:func:`choose_wheel_model`). κ (a heading drift per metre: unequal left
  and right wheels, the left/right split of the radius multipliers) is written only when the
  held-out units support it: each unit (fold) held out in turn, both models fitted to the other
  units (weights from the training units' residuals alone), and each held-out leg scored by its
  squared error whitened by the training units' per-metre covariance. κ is chosen when the paired per-leg loss difference (without
  κ − with κ), the unit as the cluster (CR2, Bell–McCaffrey), has a 95 % interval above 0; else the
  simpler model, with equal radius multipliers, is written. With fewer than three units there is no
  test and κ is not written.

Pure computation; the folds are computed by the caller's threads through :func:`fold_fits`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..models.kinematics import PARAMETERS, WheelCalibration, WheelLegs, fit_wheel_correction
from .clustered import MIN_CLUSTERS, clustered_mean_test, cr2_regression

__all__ = ["WITHOUT_DRIFT", "wheel_inference", "WheelChoice", "fold_fits", "choose_wheel_model"]

#: The simpler wheel model: scale and heading scale, no heading drift (equal left and right radii).
WITHOUT_DRIFT = ("scale", "heading_scale")


def _whitened(wl: WheelLegs, cal: WheelCalibration) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The fit's whitened residuals (legs, 3) and Jacobian (legs, 3, k free) at its optimum, as
    :func:`jou_lib.models.kinematics.fit_wheel_correction` forms them for its covariance."""
    c = cal.correction
    free = np.array(cal.free)
    W = np.linalg.inv(np.asarray(cal.q_per_m, float) + 1e-18 * np.eye(3))
    L = np.linalg.cholesky(W)
    sq = np.sqrt(wl.distance)[:, None]
    e, J = wl.errors_jacobian((c.scale, c.heading_per_m, c.heading_scale), c.track_width)
    r = (e / sq) @ L
    Jw = np.einsum("lci,cd->ldi", J[:, :, free] / sq[:, :, None], L)
    return r, Jw


def wheel_inference(wl: WheelLegs, cal: WheelCalibration, units: Sequence[str], level: float = 0.95) -> pd.DataFrame:
    """The small-sample uncertainty of the fitted (σ, κ, ψ) (module docstring).

    Parameters
    ----------
    wl : WheelLegs
        The legs the correction was fitted to.
    cal : WheelCalibration
        The fit (:func:`jou_lib.models.kinematics.fit_wheel_correction` on ``wl``).
    units : (legs,)
        Each leg's independent unit.

    Returns
    -------
    DataFrame
        One row per parameter of :data:`PARAMETERS`: ``parameter``, ``estimate``, ``fitted``,
        ``units`` (G), ``se_cr1`` (the fit's own), ``se_cr2``, ``dof`` (Bell–McCaffrey),
        ``se_jackknife`` (the linearised cluster jackknife), ``se`` and ``lo``/``hi`` (the ones to
        print: CR2 with a t(dof) interval; NaN with fewer than 3 units or a parameter not fitted),
        ``method``.
    """
    est = np.array([getattr(cal.correction, n) for n in PARAMETERS])
    return parameter_inference(PARAMETERS, est, cal, lambda: _whitened(wl, cal), units, level)


def parameter_inference(names: Sequence[str], est: NDArray[np.float64], cal, whitened_fit, units: Sequence[str],
                        level: float = 0.95) -> pd.DataFrame:  # fmt: skip
    """The table of :func:`wheel_inference` for any correction of ``names`` fitted by weighted least
    squares over legs (the wheels' (σ, κ, ψ), a bicycle's (σ, k, δ₀, c)): ``cal`` its fit (``free``, ``cov``),
    ``whitened_fit()`` the whitened residuals and Jacobian ``(r (legs, 3), Jw (legs, 3, free))``,
    asked for only where CR2 is given (3 units or more)."""
    from scipy import stats

    units = np.asarray(units).astype(str)
    G = len(set(units))
    free = np.array(cal.free)
    k = int(free.sum())
    se1 = np.sqrt(np.clip(np.diag(cal.cov), 0.0, None))
    m = len(names)
    se2, dof, sej = np.full(m, np.nan), np.full(m, np.nan), np.full(m, np.nan)
    if k and G >= MIN_CLUSTERS:
        r, Jw = whitened_fit()
        out = cr2_regression(Jw.reshape(-1, k), r.ravel(), np.repeat(units, 3))
        idx = np.flatnonzero(free)
        se2[idx] = np.sqrt(np.clip(np.diag(out["cr2"]), 0.0, None))
        dof[idx] = out["dof"]
        sej[idx] = np.sqrt(np.clip(np.diag(out["jackknife"]), 0.0, None))
    rows = []
    for j, name in enumerate(names):
        ok = bool(free[j]) and G >= MIN_CLUSTERS and math.isfinite(se2[j])
        h = float(stats.t.ppf(0.5 + level / 2, dof[j])) * se2[j] if ok else math.nan
        rows.append({"parameter": name, "estimate": float(est[j]), "fitted": bool(free[j]), "units": G,
                     "se_cr1": float(se1[j]) if free[j] and G >= 2 else math.nan, "se_cr2": float(se2[j]), "dof": float(dof[j]),
                     "se_jackknife": float(sej[j]), "se": float(se2[j]) if ok else math.nan,
                     "lo": est[j] - h if ok else math.nan, "hi": est[j] + h if ok else math.nan,
                     "method": "CR2, Bell-McCaffrey dof" if ok else ("not fitted" if not free[j] else f"none: {G} unit(s)")})  # fmt: skip
    return pd.DataFrame(rows)


@dataclass
class WheelChoice:
    """The held-out choice between (σ, ψ) and (σ, κ, ψ).

    ``chosen``: the parameters written; ``candidates``: each candidate's name → its parameters;
    ``per_unit``: one row per held-out unit (its legs, each candidate's mean held-out loss);
    ``test``: the paired test (:func:`jou_lib.studies.clustered.clustered_mean_test` of the per-leg
    loss without κ minus with κ, the unit as the cluster), empty without one; ``reason``: one line.
    """

    chosen: tuple[str, ...]
    candidates: dict = field(default_factory=dict)
    per_unit: pd.DataFrame | None = None
    test: dict = field(default_factory=dict)
    reason: str = ""


def fold_fits(wl: WheelLegs, units: NDArray, train: NDArray[np.int64], test: NDArray[np.int64], candidates: dict,
              start: dict, track_width: float | None) -> dict:  # fmt: skip
    """One fold: each candidate fitted to the training legs alone and its held-out legs' errors and loss.

    The weights are the training legs' own: their per-metre residual covariance Q at the fullest
    candidate fitted to them alone (its two feasible-GLS passes; the pooled estimate ``start`` is only
    where Gauss–Newton starts), so nothing of the held-out legs enters them. Each candidate is then
    refitted from its own pooled estimate by Gauss–Newton with those weights.

    Returns name → ``{"correction", "q_per_m", "errors" (test legs, 3), "loss" (test legs,)}``; the
    loss of every candidate is ``eᵀQ⁻¹e/d`` with that one Q, so the candidates are scored by one
    metric the held-out legs did not set.
    """
    tr = wl.subset(train)
    te = wl.subset(test)
    full = list(candidates)[-1]
    own = fit_wheel_correction(tr, None, units[train], track_width=track_width, fit=candidates[full], start=start[full],
                               standard_errors=False)  # the training legs alone: their weights  # fmt: skip
    Q = np.asarray(own.q_per_m, float)
    W = np.linalg.inv(Q + 1e-18 * np.eye(3))
    out = {}
    for name, fit in candidates.items():
        cal = fit_wheel_correction(tr, None, units[train], track_width=track_width, fit=fit, start=start[name], q_per_m=Q,
                                   standard_errors=False)  # fmt: skip
        e, _, _ = te.corrected(cal.correction)
        out[name] = {"correction": cal.correction, "q_per_m": Q, "errors": e,
                     "loss": np.einsum("li,ij,lj->l", e, W, e) / te.distance}  # fmt: skip
    return out


def choose_wheel_model(fits: Sequence[dict], test_units: Sequence[NDArray], candidates: dict, level: float = 0.95) -> WheelChoice:
    """The wheel model written (module docstring) from the folds' :func:`fold_fits` and each fold's
    held-out legs' units. ``candidates``: name → parameters, the simpler first ('without drift'),
    the fuller second ('with drift')."""
    names = list(candidates)
    if len(names) == 1:
        return WheelChoice(candidates[names[0]], candidates, reason="one wheel model only")
    simple, full = names
    units = np.concatenate([np.asarray(u).astype(str) for u in test_units]) if len(test_units) else np.zeros(0, str)
    if len(units) == 0:
        return WheelChoice(candidates[simple], candidates, reason="no held-out legs: the heading drift is not tested and not written")
    ls = np.concatenate([f[simple]["loss"] for f in fits])
    lf = np.concatenate([f[full]["loss"] for f in fits])
    order = list(dict.fromkeys(units))
    per_unit = pd.DataFrame({"unit": order, "legs": [int(np.sum(units == u)) for u in order],
                             f"loss_{simple}": [float(ls[units == u].mean()) for u in order],
                             f"loss_{full}": [float(lf[units == u].mean()) for u in order]})  # fmt: skip
    G = len(order)
    if G < MIN_CLUSTERS:
        return WheelChoice(candidates[simple], candidates, per_unit,
                           reason=f"{G} held-out unit(s): the heading drift κ cannot be tested, so it is not written (equal radius multipliers)")  # fmt: skip
    t = clustered_mean_test(ls - lf, units, 0.0, level)
    better = [u for u, a, b in zip(order, per_unit[f"loss_{simple}"], per_unit[f"loss_{full}"]) if b < a]
    if math.isfinite(t["lo"]) and t["lo"] > 0:
        why = (f"the heading drift κ lowers the held-out loss by {t['mean']:.3g} per leg (95 % interval {t['lo']:.3g} … "
               f"{t['hi']:.3g}, {G} units; lower with κ on {len(better)} of {G}): written")  # fmt: skip
        return WheelChoice(candidates[full], candidates, per_unit, t, why)
    why = (f"the heading drift κ is not supported held out: loss change {t['mean']:+.3g} per leg (95 % interval "
           f"{t['lo']:+.3g} … {t['hi']:+.3g}, {G} units; lower with κ on {len(better)} of {G}): not written (equal radius multipliers)")  # fmt: skip
    return WheelChoice(candidates[simple], candidates, per_unit, t, why)


def starts(wl: WheelLegs, units: NDArray, candidates: dict, track_width: float | None) -> dict:
    """Each candidate fitted to every leg (its two passes): name → :class:`WheelCalibration`."""
    return {n: fit_wheel_correction(wl, None, units, track_width=track_width, fit=fit) for n, fit in candidates.items()}


def worse_after(heldout: pd.DataFrame, by: str) -> pd.DataFrame:
    """Per ``by`` ('unit' or 'class') of the held-out legs (a :attr:`CalibrationResult.heldout`): the
    RMS over its legs of their class mean error with the nominal and the corrected odometry, heading
    (rad) and position (m) — for a class its mean itself — and whether the correction made it worse."""
    rows = []
    for key, sub in heldout.groupby(by, sort=False):
        row = {by: key, "legs": len(sub)}
        for when in ("before", "after"):
            m = sub.groupby("class")[[f"{when}_x", f"{when}_y", f"{when}_theta"]].transform("mean").to_numpy()
            row[f"{when}_theta"] = float(np.sqrt(np.mean(m[:, 2] ** 2)))
            row[f"{when}_position"] = float(np.sqrt(np.mean(m[:, 0] ** 2 + m[:, 1] ** 2)))
        row["worse_theta"] = row["after_theta"] > row["before_theta"]
        row["worse_position"] = row["after_position"] > row["before_position"]
        rows.append(row)
    return pd.DataFrame(rows)
