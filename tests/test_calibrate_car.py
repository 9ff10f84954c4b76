"""``jou calibrate`` for a car-like robot (issue 33): the bicycle model's speed scale, steering scale and
steering offset, on a simulated car with known errors.

The oracle is :mod:`synth_car`: a car whose true steering factor, steering offset and speed scale
differ from the nominal ones its odometry integrates with, driven on laps with turns both ways,
against a 10 Hz pose reference, written as real ROS1 bags and read through the whole pipeline
(``jou extract``, ``jou calibrate``). The truth is the simulator's: ``σ``, ``k = F_nom/F_true``,
``δ₀ = o_true/k − o_nom`` (:mod:`jou_lib.models.bicycle` (B2)), computed here, not by jou.
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).parent))

import synth_car as C  # noqa: E402
from _cli import one_error, run  # noqa: E402

from jou_lib.core.geometry import p, se2, se2_inv, yaw_from_quaternion  # noqa: E402
from jou_lib.models.bicycle import PARAMETERS, BicycleLegs, corrected_setup, fit_bicycle  # noqa: E402

L = 2.7  # m, the wheelbase
F_NOM, F_TRUE = 16.0, 17.0  # steering-wheel angle per road-wheel angle
O_NOM, O_TRUE = 0.0, 0.01  # rad of road-wheel angle
SIGMA = 1.03  # the speed reads 3 % low
TRUTH = {"speed_scale": SIGMA, "steering_scale": F_NOM / F_TRUE, "steering_offset": O_TRUE / (F_NOM / F_TRUE) - O_NOM, "slip": 0.0}


def _rec(k: int, **kw) -> C.CarRecording:
    return C.record_car(C.lap(k=k), wheelbase=L, factor_true=F_TRUE, offset_true=O_TRUE, speed_scale_true=SIGMA,
                        factor_nom=F_NOM, offset_nom=O_NOM, **kw)  # fmt: skip


@pytest.fixture(scope="module")
def car(tmp_path_factory):
    """Five laps (the order of the turns and the speed vary), RTK-like jitter (2 cm, 2 mrad)."""
    tmp = tmp_path_factory.mktemp("car")
    for k in range(5):
        _rec(k, jitter_m=0.02, jitter_rad=0.002, seed=k).write(tmp / "bags" / f"lap_{k}.bag")
    setup = tmp / "car.yaml"
    setup.write_text(yaml.safe_dump(C.car_setup(L, F_NOM, O_NOM, wheel_radius=0.3), sort_keys=False))
    return tmp, setup


@pytest.fixture(scope="module")
def calibrated(car):
    tmp, setup = car
    code, out, err = run(["calibrate", setup, tmp / "bags", "--out", tmp / "out", "--jobs", "1"])
    assert code == 0, err
    return tmp / "out", out, err


def test_the_true_speed_scale_steering_factor_and_offset_lie_in_the_intervals(calibrated):
    out, summary, _ = calibrated
    doc = yaml.safe_load((out / "car_calibration.yaml").read_text())
    for name, truth in TRUTH.items():
        lo, hi = doc[name]["interval_95"]
        assert doc[name]["fitted"] and lo <= truth <= hi, (name, truth, lo, hi)
        # an interval that says something (the slip: 0.5 mrad per m/s², a sixth of a car's typical 3)
        assert hi - lo < (1e-3 if name == "slip" else 0.02 * max(abs(truth), 0.01)), (name, lo, hi)
    assert doc["wheelbase"]["fitted"] is False and "not identifiable" in doc["wheelbase"]["why"]
    # the corrected setup: the true factor and offset (F' = F/k, o' = k(o + δ₀)), inside the intervals carried through
    kin = doc["kinematics"]
    k_lo, k_hi = doc["steering_scale"]["interval_95"]
    assert F_NOM / k_hi <= F_TRUE <= F_NOM / k_lo and kin["steering_factor"] == pytest.approx(F_TRUE, rel=2e-3)
    assert kin["steering_offset"] == pytest.approx(O_TRUE, abs=3e-4)
    assert kin["speed_scale"] == pytest.approx(SIGMA, rel=1e-3) and kin["wheelbase"] == L
    assert "steering scale" in summary and "no diff-drive multipliers" in summary


def test_car_parameters_are_written_and_no_diff_drive_multipliers(calibrated):
    out, _, _ = calibrated
    names = {f.name for f in out.iterdir()}
    assert names == {"index.html", "car_calibration.yaml", "bicycle_steering_controller.ros2.yaml", "legs.csv", "MODEL.yaml"}
    ctrl = yaml.safe_load((out / "bicycle_steering_controller.ros2.yaml").read_text())
    params = ctrl["bicycle_steering_controller"]["ros__parameters"]
    assert params["wheelbase"] == L and params["traction_wheel_radius"] == pytest.approx(0.3 * SIGMA, rel=1e-3)

    def keys(d):
        return [k for k, v in d.items() for k in [k] + (keys(v) if isinstance(v, dict) else [])] if isinstance(d, dict) else []

    for name in ("car_calibration.yaml", "bicycle_steering_controller.ros2.yaml"):
        assert not any("multiplier" in k for k in keys(yaml.safe_load((out / name).read_text()))), name
    html = (out / "index.html").read_text()
    assert "steering_offset" in html and "<img" in html and "wheel_separation_multiplier" not in html


def test_the_noise_model_of_the_corrected_car_is_the_references_jitter(calibrated):
    """The odometry of the simulated car is exact once corrected, so what is left of a leg's error is the
    reference's jitter at its two ends (2 cm per axis, 2 mrad, independent): a heading variance of
    2 · (2 mrad)², along the leg 2 · (2 cm)², across it that plus the start heading's jitter swinging the
    10 m leg, (10 m · 2 mrad)². The noise model written (MODEL.yaml, chosen on the held-out laps) predicts
    them at a straight 10 m leg within a third; the summary names it."""
    import numpy as np

    from jou_lib.io.formats import read_any_model
    from jou_lib.studies.calibration_models import _predict

    out, summary, _ = calibrated
    assert "MODEL.yaml: " in summary
    model = read_any_model(out / "MODEL.yaml")
    _, S = _predict(model, np.array([8.0]), np.array([0.0]), np.array([10.0]))
    want = np.array([2 * 0.02**2, 2 * 0.02**2 + (10 * 0.002) ** 2, 2 * 0.002**2])
    got = np.diag(S[0])
    assert np.all(np.abs(got / want - 1) < 1 / 3), (got, want)


def test_the_correction_shrinks_the_held_out_heading_error(calibrated):
    out, _, _ = calibrated
    s = yaml.safe_load((out / "car_calibration.yaml").read_text())["heldout"]["systematic_error"]
    assert s["theta"]["interval_95"][0] > 5 and s["position"]["interval_95"][0] > 5
    # corrected down to the order of the noise floor (the class means of zero-mean legs; 5 units make the clustered one rough)
    assert s["theta"]["after"] < 3 * s["theta"]["noise_floor_independent_legs"]
    legs = pd.read_csv(out / "legs.csv")
    assert np.sqrt(np.mean(legs["corrected_e_theta"] ** 2)) < 0.2 * np.sqrt(np.mean(legs["nominal_e_theta"] ** 2))


def test_jou_extract_reads_the_same_legs_with_the_kinematics_key(car, calibrated, tmp_path):
    """The setup with its kinematics goes through ``jou extract``: its legs are calibrate's, their
    nominal errors the same numbers."""
    tmp, setup = car
    code, _, err = run(["extract", tmp / "bags", "--setup", setup, "--out", tmp_path / "LEGS.csv", "--jobs", "1"])
    assert code == 0, err
    ext = pd.read_csv(tmp_path / "LEGS.csv")
    cal = pd.read_csv(calibrated[0] / "legs.csv")
    m = cal.merge(ext, on=["bag", "t_start_ns", "t_end_ns"])
    assert len(m) >= 0.9 * len(cal) and len(m) > 100
    np.testing.assert_allclose(m["nominal_e_theta"], m["e_theta"], atol=1e-9)


def _legs(rec: C.CarRecording, n: int = 100):
    """Noise-free legs of ``n`` odometry samples against the true motion of base_link."""
    o = rec.odom
    T = se2(o["x"].to_numpy(), o["y"].to_numpy(), yaw_from_quaternion(*(o[c].to_numpy() for c in ("qx", "qy", "qz", "qw"))))
    tb = rec.truth_at(o["stamp_ns"].to_numpy())
    TB = se2(tb[:, 0], tb[:, 1], tb[:, 2])
    starts = range(0, len(T) - n, n)
    return [se2_inv(T[a]) @ T[a:a + n + 1] for a in starts], np.stack([se2_inv(TB[a]) @ TB[a + n] for a in starts])


def _durations(rec: C.CarRecording, T_odo) -> np.ndarray:
    return np.array([(len(T) - 1) / rec.odom_hz for T in T_odo])


def test_the_bicycle_fit_recovers_a_noise_free_car_and_its_jacobian_is_the_derivative():
    rec = _rec(0)
    T_odo, T_ref = _legs(rec)
    bl = BicycleLegs(T_odo, T_ref, L, duration_s=_durations(rec, T_odo))
    nominal = np.array([p(se2_inv(R) @ O[-1]) for O, R in zip(T_odo, T_ref)])
    np.testing.assert_allclose(bl.errors((1.0, 1.0, 0.0)), nominal, atol=5e-4)  # the odometry's own, re-integrated
    th = np.array([1.02, 0.95, 0.005, 0.004])
    _, J = bl.errors_jacobian(th)
    for j in range(4):
        h = np.zeros(4)
        h[j] = 1e-6
        np.testing.assert_allclose(J[:, :, j], (bl.errors(th + h) - bl.errors(th - h)) / 2e-6, atol=1e-6 * np.abs(J[:, :, j]).max())
    cal = fit_bicycle(bl, np.arange(len(bl)) % 4)
    assert cal.free == (True, True, True, True)
    assert np.all(np.abs(cal.correction.theta - [TRUTH[k] for k in TRUTH]) < [2e-5, 2e-5, 2e-6, 2e-6]), cal.correction
    c = corrected_setup(cal.correction, F_NOM, O_NOM)
    assert c["steering_factor"] == pytest.approx(F_TRUE, rel=1e-4) and c["steering_offset"] == pytest.approx(O_TRUE, abs=1e-5)


def test_straight_driving_alone_leaves_the_steering_scale_unfitted_and_says_so():
    rec = C.record_car(C.CarDrive(((0.0, 0.0, 1.0), (8.0, 0.0, 30.0), (0.0, 0.0, 1.0))), wheelbase=L, factor_true=F_TRUE,
                       offset_true=O_TRUE, speed_scale_true=SIGMA, factor_nom=F_NOM)  # fmt: skip
    T_odo, T_ref = _legs(rec, 50)
    cal = fit_bicycle(BicycleLegs(T_odo, T_ref, L), np.arange(len(T_odo)) % 3)
    assert cal.free == (True, False, True, False) and cal.correction.steering_scale == 1.0
    assert any("steering scale not determined" in n for n in cal.notes)
    assert any("slip not determined (the legs' durations are not known)" in n for n in cal.notes)


@pytest.mark.parametrize("kin, key, what", [
    ({"type": "car-like"}, "kinematics.wheelbase", "missing"),
    ({"type": "car-like", "wheelbase": -1.0}, "kinematics.wheelbase", "> 0"),
    ({"type": "car", "wheelbase": 2.7}, "kinematics.type", "car-like"),
    ({"type": "car-like", "wheelbase": 2.7, "steering_ratio": 16}, "kinematics.steering_ratio", "unknown key"),
    ({"type": "differential", "wheelbase": 2.7}, "kinematics.wheelbase", "car-like"),
    ({"type": "car-like", "wheelbase": 2.7, "steering_offset": 3.0}, "kinematics.steering_offset", "±π/4"),
])  # fmt: skip
def test_a_bad_kinematics_key_is_one_line_naming_it(car, tmp_path, kin, key, what):
    tmp, setup = car
    doc = yaml.safe_load(setup.read_text())
    doc["kinematics"] = kin
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    code, _, err = run(["calibrate", bad, tmp / "bags" / "lap_0.bag", "--out", tmp_path / "out"])
    one_error(code, err, f"bad.yaml: {key}", what)
    assert not (tmp_path / "out").exists()


def test_a_track_width_for_a_car_is_refused(car, tmp_path):
    tmp, setup = car
    code, _, err = run(["calibrate", setup, tmp / "bags" / "lap_0.bag", "--out", tmp_path / "out", "--track-width", "1.5"])
    one_error(code, err, "--track-width", "car-like")
    assert not (tmp_path / "out").exists()


def test_with_the_body_and_the_clock_auto_the_truth_is_recovered_without_a_refusal(car, tmp_path):
    """The issue's 'done when': one setup with ``auto`` for the clock offset and the body in base_link
    (the antenna 1.2 m ahead of the rear axle) goes through calibrate with no refusal and finds the truth."""
    tmp, setup = car
    doc = yaml.safe_load(setup.read_text())
    doc["reference"].update(body_in_base="auto", clock_offset="auto")
    auto = tmp_path / "auto.yaml"
    auto.write_text(yaml.safe_dump(doc))
    code, _, err = run(["calibrate", auto, tmp / "bags", "--out", tmp_path / "out", "--jobs", "1"])
    assert code == 0, err
    cal = yaml.safe_load((tmp_path / "out" / "car_calibration.yaml").read_text())
    for name, truth in TRUTH.items():
        lo, hi = cal[name]["interval_95"]
        if name == "slip":  # no slip here: consistent with 0 within the legs' SE and the body's error the report states
            body = next(t for t in cal["limitations"] if "moves the slip by about" in t)
            sd_body = float(re.search(r"moves the slip by about ±([0-9.]+) mrad", body).group(1)) * 1e-3
            assert abs(cal[name]["value"]) < 3 * math.hypot(cal[name]["se"], sd_body), (cal[name], body)
            continue
        assert lo <= truth <= hi, (name, truth, lo, hi)
    # the laps through extract and stats with the same setup
    code, _, err = run(["extract", tmp / "bags", "--setup", auto, "--out", tmp_path / "LEGS.csv", "--jobs", "1"])
    assert code == 0, err
    code, _, err = run(["stats", tmp_path / "LEGS.csv", "--out", tmp_path / "STATS.csv"])
    assert code == 0, err


def test_reversing_with_the_wheels_turned_is_the_same_bicycle():
    """Backward legs (Δs < 0) turn the other way for the same angle: the angle recovered from each
    interval, and the fit, hold for them too (noise-free, the truth to the solver's precision)."""
    f = F_NOM
    drive = C.CarDrive(((0.0, 0.0, 2.0), (-3.0, 0.10 * f, 10.0), (-3.0, -0.12 * f, 10.0), (-3.0, 0.0, 5.0), (0.0, 0.0, 2.0),
                        (5.0, 0.08 * f, 10.0), (5.0, -0.10 * f, 10.0)))  # fmt: skip
    rec = C.record_car(drive, wheelbase=L, factor_true=F_TRUE, offset_true=O_TRUE, speed_scale_true=SIGMA, factor_nom=F_NOM)
    T_odo, T_ref = _legs(rec, 50)
    bl = BicycleLegs(T_odo, T_ref, L)
    assert bl.clipped == 0 and (bl.ds < 0).sum() > 0.3 * len(bl.ds)
    cal = fit_bicycle(bl, np.arange(len(bl)) % 3)
    assert np.all(np.abs(cal.correction.theta[:3] - [TRUTH[k] for k in PARAMETERS[:3]]) < [2e-5, 2e-5, 2e-6]), cal.correction
