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
   legs, every leg's reference motion expressed with the body in base_link estimated from the fold's
   training bags alone where ``body_in_base: auto`` pooled it over bags that include held-out ones
   (:func:`jou_lib.pipeline.calibration_legs.heldout_body_frames`; ``bodies`` says, per fold, which body
   offsets were the setup's, the training units', or fitted on the held-out unit itself). The
   **systematic error** of a set of legs is the RMS over its legs of the mean error of its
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
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..errors import JouError
from ..models.kinematics import (
    PARAMETERS, WheelCalibration, WheelCorrection, WheelLegs, leg_errors,
)  # fmt: skip
from ..models.quadratic import SIDES, side_of
from ..pipeline.calibration_legs import CalibrationLegs
from .calibration_models import (
    ZERO_VARIANCE, _Models, _variable, _velocity, choose_noise_model, degenerate_variances, fit_all_models, fit_physical_model_common,
    fold_noise_rows, loo_outlier_statistics, model_notes,
)  # fmt: skip
from .fold_bodies import body_line, clock_line, fold_frame
from .wheel_choice import WITHOUT_DRIFT, choose_wheel_model, fold_fits, wheel_inference, worse_after
from .wheel_choice import starts as wheel_starts

__all__ = ["UNITS", "MAX_LOO_UNITS", "FOLDS", "CalibrationResult", "calibration_study", "systematic_error", "unit_labels",
           "fold_of_units", "corrected_legs", "reimport_parameters", "class_label", "degenerate_variances", "ZERO_VARIANCE",
           "loo_outlier_statistics", "fit_physical_model_common"]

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
    raw = [s for s, c in cl.odometry.items() if c.role == "raw"]
    df["imu_ok"] = df["session"].isin(raw).to_numpy(bool) | df["imu_ok"].to_numpy(bool)  # a wheel odometry does not depend on the IMU
    return df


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
    #: per fold, the body in base_link of its held-out legs and where it comes from
    #: (:func:`jou_lib.pipeline.calibration_legs.heldout_body_frames`; column ``fold``)
    bodies: pd.DataFrame | None = None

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



def heldout_lines(cl: CalibrationLegs, heldout: pd.DataFrame, bodies, unit: str, limitations: list[str], notes: list[str]):
    """What a calibration's held-out test says beyond its numbers, into ``limitations`` and ``notes``:
    the units and classes the correction makes worse, where the held-out bodies and clock offsets came
    from. Returns the per-unit and per-class tables (None without held-out legs)."""
    per_unit = per_class = None
    if len(heldout):
        per_unit, per_class = worse_after(heldout, "unit"), worse_after(heldout, "class")
        limitations += _worse_lines(per_unit, per_class, unit)
    if bodies is not None and len(bodies):
        (limitations if (bodies["from_heldout"] != "").any() else notes).append(body_line(bodies, unit))
    if (clock := clock_line(cl.bags, unit)) is not None:
        notes.append(clock)
    return per_unit, per_class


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

    # each fold's legs: the reference motions with the body its training bags give (module docstring)
    frames = [fold_frame(cl, wl, np.isin(units, [u for u in order if folds_of[u] == k])) for k in range(K)] if G >= 2 else []
    bodies = pd.concat([b.assign(fold=k) for k, (_, b) in enumerate(frames)], ignore_index=True) if frames else None

    def wheel_fold(k: int):
        is_test = np.isin(units, [u for u in order if folds_of[u] == k])
        test, train = np.flatnonzero(is_test), np.flatnonzero(~is_test)
        return (fold_fits(frames[k][0], units, train, test, candidates, start, track_width), units[test]) if len(train) >= 3 else None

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
    fm_all, outliers = fit_all_models(corr, velocity, variable, turn_bias, outlier_alpha)
    fold_rows, held, parts = [], [], []
    untested = 0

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
        wl_k = frames[k][0]  # every leg in this fold's frame (the training units' body)
        corr_f = corrected_legs(cl, cf, wheel_legs=wl_k)  # every leg with this fold's correction
        tr, te = corr_f.iloc[train].reset_index(drop=True), corr_f.iloc[test].reset_index(drop=True)
        e0, e1 = leg_errors(wl_k.subset(test)), te[list(_E)].to_numpy(float)
        held_k = pd.DataFrame({"unit": units[test], "fold": k, "class": classes[test], "session": legs["session"].to_numpy()[test],
                               "bag": legs["bag"].to_numpy()[test], "leg": legs["leg"].to_numpy()[test],
                               **{f"before_{c}": e0[:, m] for m, c in enumerate(_C)},
                               **{f"after_{c}": e1[:, m] for m, c in enumerate(_C)}})  # fmt: skip
        parts_k, untested_k = fold_noise_rows(tr, te, units[test], k, velocity, variable, turn_bias, outliers)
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
    models, nees, scores, comparison, chosen, refused = choose_noise_model(fm_all, parts, limitations)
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
    model_notes(fm_all, notes, limitations)
    inference = wheel_inference(wl, cal, units)
    if G >= 3 and K == G and len(folds) and all(n in folds for n in PARAMETERS):  # leave one unit out: the refits' jackknife
        th = folds[list(PARAMETERS)].to_numpy(float)
        inference["se_jackknife_refit"] = np.where(inference["fitted"], np.sqrt((G - 1) / G * ((th - th.mean(axis=0)) ** 2).sum(axis=0)), np.nan)
    per_unit, per_class = heldout_lines(cl, heldout, bodies, unit, limitations, notes)
    return CalibrationResult(cl, unit, order, track_width, source, cal, multipliers, reimport, folds, heldout, systematic,
                             variable, fm_all.groups, fm_all.members, fm_all.removals, models, fm_all.why, nees, scores, comparison, chosen,
                             corr, limitations, notes, inference=inference, wheel_choice=choice, per_unit=per_unit,
                             per_class=per_class, refused=refused, bodies=bodies)  # fmt: skip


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

    from ..pipeline.batch import default_jobs

    return ThreadPoolExecutor(max_workers=max(1, min(k, jobs or default_jobs())))


def _wheels(cl: CalibrationLegs) -> dict | None:
    """The nominal wheels of the setups (their ``wheels`` key), when all sessions state the same."""
    found = [getattr(s, "wheels", None) for s in cl.setups.values()]
    if not found or any(w is None for w in found):
        return None
    first = found[0]
    return dict(first) if all(w == first for w in found) else None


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
