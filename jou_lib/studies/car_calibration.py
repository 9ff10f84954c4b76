"""A car-like robot's odometry calibrated from its recordings (``jou calibrate`` with ``kinematics:
{type: car-like}``), and the evidence for it.

From the legs of :func:`jou_lib.pipeline.calibration_legs.calibration_legs` (the odometry along each
leg, the reference's motion of base_link — the rear axle's centre — over it), :func:`car_calibration_study`

1. fits the bicycle model's speed scale σ, steering scale k and steering offset δ₀
   (:mod:`jou_lib.models.bicycle` (B2)) and, where the legs turn at speed, the slip c (the rear
   axle's sideslip per unit lateral acceleration, (B3)), the wheelbase fixed at the setup's (not
   identifiable beside the steering scale: the module docstring there), to every leg by
   re-integrating its odometry, with CR1 standard errors clustered by the independent **unit** (a
   bag, or a session) and, with three or more units, the small-sample CR2 standard errors with
   Bell–McCaffrey degrees of freedom (the t intervals printed) and the cluster jackknife
   (:func:`jou_lib.studies.clustered.cr2_regression`, as :func:`jou_lib.studies.wheel_choice.wheel_inference`
   does for a differential drive); with every unit held out in turn also the jackknife of the refits;
2. gives the corrected setup values (``steering_factor F/k``, ``steering_offset k(o + δ₀)``,
   ``speed_scale σ``: :func:`jou_lib.models.bicycle.corrected_setup`);
3. tests the correction held out, as the differential drive's
   (:func:`jou_lib.studies.calibration.systematic_error`): each unit (or fold of units) held out, σ, k,
   δ₀ fitted to the other units (the reference motions in the frame of the body their bags give,
   :func:`jou_lib.pipeline.calibration_legs.heldout_body_frames`) and applied to the held-out legs; the
   systematic error (the RMS over the legs of their class mean) with the nominal and the corrected
   odometry, its noise floor and the factor with a cluster bootstrap interval;
4. models what remains as for a differential drive: the physical and the quadratic model fitted to the
   corrected legs' groups, each fold's fitted to its training units' legs corrected by the fold's own
   correction and tested on its held-out legs, the better one chosen where the held-out units support it
   (:mod:`jou_lib.studies.calibration_models`).

A differential drive's multipliers mean nothing for a car and are never computed here. Pure
computation on the legs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..errors import JouError
from ..models.bicycle import PARAMETERS, BicycleCalibration, BicycleCorrection, BicycleLegs, corrected_setup, fit_bicycle, whitened
from ..pipeline.calibration_legs import CalibrationLegs, heldout_body_frames
from .calibration import _classes, fold_of_units, heldout_lines, systematic_error, unit_labels
from .calibration_models import _variable, _velocity, choose_noise_model, fit_all_models, fold_noise_rows, model_notes
from .wheel_choice import parameter_inference

__all__ = ["CarCalibrationResult", "car_calibration_study", "car_inference", "car_kinematics"]

_C = ("x", "y", "theta")


@dataclass
class CarCalibrationResult:
    """What :func:`car_calibration_study` found (module docstring).

    ``kinematics``: the setup's nominal kinematics; ``calibration``: the fit on every unit;
    ``inference``: one row per parameter (:func:`car_inference`); ``corrected``: the corrected setup
    values; ``folds``: one row per fold (its held-out units, its σ, k, δ₀); ``heldout``: one row per
    held-out leg (unit, fold, class, errors before and after); ``systematic``:
    :func:`jou_lib.studies.calibration.systematic_error` (None with one unit); ``legs``: the legs
    with the corrected odometry's errors; ``per_unit``/``per_class``: the held-out systematic error
    before and after per unit and class; ``bodies``: per fold, where the held-out legs' body came from;
    ``groups``, ``models``, ``nees``, ``scores``, ``comparison``, ``chosen``, ``refused``, ``variable``, ``why``: the
    noise models of the corrected odometry (both fitted to every unit's corrected legs, compared on the
    folds' held-out legs, as for a differential drive: :func:`jou_lib.studies.calibration_models.choose_noise_model`).
    """

    cl: CalibrationLegs
    unit: str
    units: list[str]
    kinematics: dict
    calibration: BicycleCalibration
    inference: pd.DataFrame
    corrected: dict
    folds: pd.DataFrame
    heldout: pd.DataFrame
    systematic: pd.DataFrame | None
    legs: pd.DataFrame
    limitations: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    per_unit: pd.DataFrame | None = None
    per_class: pd.DataFrame | None = None
    bodies: pd.DataFrame | None = None
    groups: list = field(default_factory=list)
    models: dict = field(default_factory=dict)
    nees: pd.DataFrame | None = None
    scores: pd.DataFrame | None = None
    comparison: dict = field(default_factory=dict)
    chosen: str | None = None
    refused: str = ""
    variable: str = ""
    why: dict = field(default_factory=dict)

    @property
    def model(self):
        """The noise model written (fitted to every unit), or None."""
        return self.models.get(self.chosen) if self.chosen else None


def car_kinematics(setups) -> dict | None:
    """The car-like kinematics the sessions' setups state (None when they describe another robot).

    Raises
    ------
    JouError
        Setups of one calibration that state different kinematics.
    """
    found = [getattr(s, "kinematics", None) or {"type": "differential"} for s in setups]
    first = found[0]
    for s, k in zip(setups, found):
        if k != first:
            raise JouError(s.where("kinematics"), f"the sessions of one calibration must state one robot's kinematics; "
                                                  f"this one is {k['type']}, the first {first['type']}")  # fmt: skip
    return dict(first) if first["type"] == "car-like" else None


def car_inference(legs: BicycleLegs, cal: BicycleCalibration, units, level: float = 0.95) -> pd.DataFrame:
    """The small-sample uncertainty of (σ, k, δ₀, c): per parameter ``estimate``, ``fitted``, ``units``,
    ``se_cr1`` (the fit's), ``se_cr2``, ``dof`` (Bell–McCaffrey), ``se_jackknife`` (the linearised
    cluster jackknife), ``se``, ``lo``, ``hi`` (CR2 with a t(dof) interval; NaN with fewer than 3
    units or a parameter not fitted), ``method`` — the table of
    :func:`jou_lib.studies.wheel_choice.parameter_inference`, for the bicycle's four parameters."""
    return parameter_inference(PARAMETERS, cal.correction.theta, cal, lambda: whitened(legs, cal), units, level)


def _corrected_legs(cl: CalibrationLegs, bl: BicycleLegs, correction: BicycleCorrection) -> pd.DataFrame:
    """The legs with the corrected odometry's errors ``e_*``, its path ``distance`` and mean velocities."""
    e, path, turn = bl.corrected(correction)
    df = cl.legs.reset_index(drop=True).copy()
    df[[f"e_{c}" for c in _C]] = e
    df["distance"] = path
    sign = np.where(df["direction"].to_numpy() == "backward", -1.0, 1.0)
    df["vx_odometry"] = sign * path / df["duration_s"].to_numpy()
    df["vtheta_odometry"] = turn / df["duration_s"].to_numpy()
    return df


def _fit_names(cl: CalibrationLegs) -> tuple[tuple[str, ...], list[str]]:
    fused = [s for s, c in cl.odometry.items() if not c.heading_is_wheels]
    if fused:
        return ("speed_scale",), [f"the odometry's heading is fused with a gyro ({', '.join(cl.odometry[s].topic for s in fused)}): "
                                  "its turns are not the steering's, so only the speed scale is fitted; the steering scale and "
                                  "offset are kept at 1 and 0"]  # fmt: skip
    return PARAMETERS, []


def _folds(cl, bl, units, order, folds_of, fit, start, noise):
    """Each fold's fit on its training units, its held-out legs' errors before and after, and its noise
    models' rows on them (``noise``: (velocity, variable, turn_bias, outliers) of
    :func:`jou_lib.studies.calibration_models.fold_noise_rows`)."""
    K = len(set(folds_of.values()))
    classes = _classes(cl.legs)
    rows, held, bodies, parts, untested = [], [], [], [], 0
    for k in range(K):
        test_units = [u for u in order if folds_of[u] == k]
        is_test = np.isin(units, test_units)
        test, train = np.flatnonzero(is_test), np.flatnonzero(~is_test)
        row = {"fold": k, "held_out": ", ".join(test_units), "legs_fitted": len(train), "legs_held_out": len(test), "reason": ""}
        if len(train) < 3:
            rows.append({**row, "reason": f"{len(train)} leg(s) to fit on"})
            continue
        T_ref, b = heldout_body_frames(cl, is_test)
        bodies.append(b.assign(fold=k))
        blk = bl.with_reference(T_ref)
        cf = fit_bicycle(blk.subset(train), units[train], fit, start=start, standard_errors=False).correction
        row.update({n: float(v) for n, v in zip(PARAMETERS, cf.theta)})
        rows.append(row)
        corr_f = _corrected_legs(cl, blk, cf)  # every leg with this fold's correction, in its body's frame
        tr_f, te_f = corr_f.iloc[train].reset_index(drop=True), corr_f.iloc[test].reset_index(drop=True)
        e0, e1 = blk.subset(test).errors((1.0, 1.0, 0.0, 0.0)), te_f[[f"e_{c}" for c in _C]].to_numpy(float)
        held.append(pd.DataFrame({"unit": units[test], "fold": k, "class": classes[test], "session": cl.legs["session"].to_numpy()[test],
                                  "bag": cl.legs["bag"].to_numpy()[test], "leg": cl.legs["leg"].to_numpy()[test],
                                  **{f"before_{c}": e0[:, m] for m, c in enumerate(_C)},
                                  **{f"after_{c}": e1[:, m] for m, c in enumerate(_C)}}))  # fmt: skip
        parts_k, untested_k = fold_noise_rows(tr_f, te_f, units[test], k, *noise)
        parts += parts_k
        untested += untested_k
    heldout = pd.concat(held, ignore_index=True) if held else pd.DataFrame()
    return pd.DataFrame(rows), heldout, (pd.concat(bodies, ignore_index=True) if bodies else None), parts, untested


def _slip_body_note(cl: CalibrationLegs, unit: str) -> list[str]:
    """What the body's error does to the slip: a body (auto) estimated once from these bags is common to
    every unit, so its error is not in the slip's interval; an x error δ reads as a slip δ / v² (the
    body's lateral constraint sees ``x − c v²``)."""
    bags = cl.bags
    auto = bags[bags["body"] == "auto"] if "body" in bags else bags.iloc[:0]
    sd_x = float(np.nanmax(auto["body_sd_x"])) if len(auto) and np.isfinite(auto["body_sd_x"]).any() else math.nan
    if not math.isfinite(sd_x):
        return []
    legs = cl.legs
    v2 = float(np.median((legs["distance"] / legs["duration_s"]) ** 2))
    return [f"the slip's interval is the legs' given the body in base_link; the body (auto) is estimated once from these same "
            f"bags, so its error is common to every {unit} and not in the interval: its x (±{sd_x * 1e3:.1f} mm) moves the slip "
            f"by about ±{sd_x / v2 * 1e3:.2f} mrad per m/s² at the legs' median speed ({math.sqrt(v2):.1f} m/s)"]  # fmt: skip


def car_calibration_study(cl: CalibrationLegs, kinematics: dict, *, unit: str = "bag", n_boot: int = 2000, seed: int = 0,
                          outlier_alpha: float | None = 0.01) -> CarCalibrationResult:  # fmt: skip
    """The bicycle calibration of the legs' odometry and its held-out evidence (module docstring).

    Parameters
    ----------
    cl : CalibrationLegs
    kinematics : the setup's ``kinematics`` (type car-like: its wheelbase, steering factor and offset).
    unit : {'bag', 'session'}
        The independent unit: standard errors are clustered by it and it is what is held out.
    n_boot, seed
        Of the cluster bootstrap of the held-out factor.
    outlier_alpha : float or None
        The groups' outlier rule of the noise models (:func:`jou_lib.pipeline.groups.group_statistics`).

    Raises
    ------
    JouError
        Fewer than 3 usable legs.
    """
    legs = cl.legs
    if len(legs) < 3:
        raise JouError("calibrate", f"{len(legs)} usable leg(s); the systematic fit needs at least 3 (drive more, or longer)")
    units = unit_labels(legs, unit)
    order = list(dict.fromkeys(units))
    G = len(order)
    fit, limitations = _fit_names(cl)
    notes: list[str] = []
    bl = BicycleLegs(cl.T_odo, cl.T_ref, kinematics["wheelbase"], duration_s=legs["duration_s"].to_numpy(float))
    if bl.clipped:
        limitations.append(f"{bl.clipped} odometry interval(s) turn more than a bicycle model can with the distance they "
                           "move (a road-wheel angle beyond ±80°): clipped there — is the odometry a car's?")  # fmt: skip
    cal = fit_bicycle(bl, units, fit)
    limitations += cal.notes
    inference = car_inference(bl, cal, units)
    corrected = corrected_setup(cal.correction, kinematics.get("steering_factor"), kinematics.get("steering_offset", 0.0),
                                kinematics.get("speed_scale", 1.0))  # fmt: skip
    folds_of = fold_of_units(units)
    # the noise models of the corrected odometry, as for a differential drive (jou_lib.studies.calibration)
    corr = _corrected_legs(cl, bl, cal.correction)
    velocity, variable = _velocity(cl), _variable(legs)
    fm_all, outliers = fit_all_models(corr, velocity, variable, velocity == "bin", outlier_alpha)
    folds, heldout, bodies, parts, untested = (pd.DataFrame(), pd.DataFrame(), None, [], 0)
    systematic = None
    if G >= 2:
        folds, heldout, bodies, parts, untested = _folds(cl, bl, units, order, folds_of, fit, cal.correction,
                                                         (velocity, variable, velocity == "bin", outliers))  # fmt: skip
    if len(heldout):
        systematic = systematic_error(heldout[[f"before_{c}" for c in _C]].to_numpy(), heldout[[f"after_{c}" for c in _C]].to_numpy(),
                                      heldout["class"], heldout["unit"], n_boot=n_boot, seed=seed)  # fmt: skip
    else:
        limitations.append(f"one {unit} only: no held-out comparison is possible (the calibration is fitted on it and not "
                           f"tested; record several {unit}s)")  # fmt: skip
    K = len(set(folds_of.values()))
    if G >= 3 and K == G and len(folds) and all(n in folds for n in PARAMETERS):
        th = folds[list(PARAMETERS)].to_numpy(float)
        inference["se_jackknife_refit"] = np.where(inference["fitted"], np.sqrt((G - 1) / G * ((th - th.mean(axis=0)) ** 2).sum(axis=0)), np.nan)
    if 2 <= G < 3:
        limitations.append(f"only {G} {unit}s: no standard error, interval or test is given (fewer than 3 independent units)")
    elif 3 <= G < 30:
        limitations.append(f"only {G} {unit}s: the standard errors are CR2 with Bell-McCaffrey degrees of freedom (small-sample "
                           "cluster-robust), the cluster jackknife beside them; the held-out bootstrap interval rests on "
                           f"{G} independent units and is rough")  # fmt: skip
    limitations.append(f"the wheelbase is not fitted (the nominal {kinematics['wheelbase']:g} m): beside the steering scale it "
                       "is not identifiable from the odometry and a reference of base_link (a wheelbase L/λ is a steering "
                       "scale λ to within (λ² − 1)·δ³/3 of road-wheel angle); a wrong one is corrected as the steering factor")  # fmt: skip
    if cal.free[3]:
        limitations.append("the slip (the rear axle's sideslip per unit lateral acceleration) is reported, not written to the "
                           "kinematics: the odometry integrated from speed and steering has no lateral velocity to apply it to")  # fmt: skip
        limitations += _slip_body_note(cl, unit)
    models, nees, scores, comparison, chosen, refused = choose_noise_model(fm_all, parts, limitations)
    if untested:
        limitations.append(f"{untested} held-out leg(s) in the groups lie on a side of vx where the other {unit}s give no group: "
                           "no noise model fitted without them can predict them (counted as failures in the held-out verdicts)")  # fmt: skip
    model_notes(fm_all, notes, limitations)
    per_unit, per_class = heldout_lines(cl, heldout, bodies, unit, limitations, notes)
    return CarCalibrationResult(cl, unit, order, dict(kinematics), cal, inference, corrected, folds, heldout, systematic,
                                corr, limitations, notes, per_unit, per_class, bodies, fm_all.groups, models, nees, scores,
                                comparison, chosen, refused, variable, fm_all.why)  # fmt: skip
