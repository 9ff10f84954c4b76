"""``jou calibrate`` writes only what its held-out units support (issue 29), on simulated robots with known
wheels (:func:`synth_robot.record`, the same oracle as tests/test_calibrate.py):

* the wheel model: with equal wheels (κ = 0) the held-out test must choose (σ, ψ) and write equal radius
  multipliers; with unequal ones (κ = 44 mrad/m) it must choose (σ, κ, ψ) and its interval must hold κ;
* the small-sample uncertainty: the fit's linearisation reproduces its own CR1 covariance (so CR2 is of
  the same fit), the linearised jackknife is the refits' leave-one-unit-out jackknife to first order, and
  with two units no SE or interval is printed or written;
* no degenerate noise model: a physical model whose variances sit on 0 is not written, said in one line.
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).parent))

import synth_robot as sr  # noqa: E402
from test_calibrate import BODY, B, _drive, _setup  # noqa: E402

C_B = 1.05


def _robot(tmp: Path, wheels: tuple[float, float], n: int, seed0: int = 0) -> tuple[Path, Path]:
    bags = tmp / "bags"
    bags.mkdir()
    for k in range(n):
        rec = sr.record(_drive(k), wheels=(wheels[0], wheels[1], C_B, B), slip_sd=0.03, jitter_m=3e-4, jitter_rad=1e-3, body=BODY,
                        ref_epoch_ns=sr.T0 + 250_000_000, seed=seed0 + k)  # fmt: skip
        rec.write(bags / f"run_{k}.bag")
    return bags, _setup(tmp)


@pytest.fixture(scope="module")
def equal_wheels(tmp_path_factory):
    from jou_lib.workflows.calibrate import calibrate

    tmp = tmp_path_factory.mktemp("kappa0")
    bags, setup = _robot(tmp, (0.999, 0.999), 6, seed0=20)
    return calibrate(setup, [bags], tmp / "out", jobs=2, n_boot=200), tmp / "out"


@pytest.fixture(scope="module")
def unequal_wheels(tmp_path_factory):
    from jou_lib.workflows.calibrate import calibrate

    tmp = tmp_path_factory.mktemp("kappa")
    bags, setup = _robot(tmp, (0.992, 1.006), 6, seed0=40)
    return calibrate(setup, [bags], tmp / "out", jobs=2, n_boot=200), tmp / "out"


def test_equal_wheels_choose_the_model_without_heading_drift(equal_wheels):
    from jou_lib.studies.wheel_choice import WITHOUT_DRIFT

    c, out = equal_wheels
    res = c.result
    assert res.wheel_choice.chosen == WITHOUT_DRIFT, res.wheel_choice.reason
    assert not res.calibration.free[1] and res.calibration.correction.heading_per_m == 0.0
    m = res.multipliers
    assert m["left_wheel_radius_multiplier"] == m["right_wheel_radius_multiplier"] == pytest.approx(0.999, abs=2e-3)
    doc = yaml.safe_load((out / "calibration.yaml").read_text())
    assert doc["wheel_model"]["written"] == ["scale", "heading_scale"] and "not supported" in doc["wheel_model"]["why"]
    assert doc["heading_per_m"] == {"value": 0.0, "fitted": False}
    assert "no heading drift (not supported held out)" in c.summary and "heading drift +" not in c.summary
    assert any(x.startswith("wheel model: the heading drift κ is not supported held out") for x in res.limitations)


def test_unequal_wheels_choose_the_heading_drift_and_its_interval_holds_it(unequal_wheels):
    from jou_lib.models.kinematics import PARAMETERS

    c, out = unequal_wheels
    res = c.result
    truth = (1.006 - 0.992) / (C_B * B)
    assert res.wheel_choice.chosen == PARAMETERS, res.wheel_choice.reason
    assert res.wheel_choice.test["lo"] > 0
    row = res.inference.set_index("parameter").loc["heading_per_m"]
    assert row["lo"] < truth < row["hi"] and row["method"].startswith("CR2")
    m = res.multipliers
    assert m["right_wheel_radius_multiplier"] - m["left_wheel_radius_multiplier"] == pytest.approx(0.014, abs=3e-3)
    # the held-out losses: with κ lower on every unit here
    pu = res.wheel_choice.per_unit
    assert (pu["loss_sigma_kappa_psi"] < pu["loss_sigma_psi"]).all()


def test_the_linearisation_is_the_fits_own_and_the_jackknife_is_the_refits(unequal_wheels):
    """wheel_inference re-forms the fit's whitened Jacobian and residuals: its CR1 (the plain sandwich)
    must be the covariance fit_wheel_correction computed; the linearised cluster jackknife must agree
    with the jackknife of the six leave-one-bag-out refits to first order."""
    from jou_lib.models.kinematics import WheelLegs
    from jou_lib.studies.clustered import cr2_regression
    from jou_lib.studies.calibration import unit_labels
    from jou_lib.studies.wheel_choice import _whitened

    res = unequal_wheels[0].result
    cal = res.calibration
    wl = WheelLegs(res.cl.T_odo, res.cl.T_ref)
    r, Jw = _whitened(wl, cal)
    units = unit_labels(res.cl.legs, "bag")
    out = cr2_regression(Jw.reshape(-1, 3), r.ravel(), np.repeat(units, 3))
    np.testing.assert_allclose(out["cr1"], cal.cov, rtol=1e-6)
    inf = res.inference
    np.testing.assert_allclose(inf["se_jackknife"], inf["se_jackknife_refit"], rtol=0.25)
    assert (inf["dof"] <= 5 + 1e-9).all() and (inf["dof"] > 1).all()


def test_two_units_print_and_write_no_standard_error(tmp_path):
    from jou_lib.workflows.calibrate import calibrate

    bags, setup = _robot(tmp_path, (0.992, 1.006), 2)
    c = calibrate(setup, [bags], tmp_path / "out", jobs=1, n_boot=100, figures=False)
    assert "±" not in c.summary and "(no SE with 2 bags)" in c.summary and "no heading drift (not testable on 2 bags)" in c.summary
    inf = c.result.inference
    assert inf["se"].isna().all() and inf["lo"].isna().all()
    doc = yaml.safe_load((tmp_path / "out" / "calibration.yaml").read_text())
    assert doc["scale"]["se"] is None and doc["scale"]["interval_95"] == [None, None]
    assert c.result.wheel_choice.chosen == ("scale", "heading_scale")  # κ cannot be tested on 2 units: not written
    assert any("cannot be tested" in x for x in c.result.limitations)


def test_a_physical_model_with_variances_on_zero_is_not_written(equal_wheels, tmp_path):
    """The same study with its physical model's lateral and heading variances set on their bound: the
    check names them, and the files hold no MODEL.yaml, in one line of the summary."""
    from jou_lib.studies.calibration import degenerate_variances
    from jou_lib.workflows.calibrate import _write_all, summary_line

    res = equal_wheels[0].result
    phys = res.models["physical"]
    assert degenerate_variances(phys) == ""
    flat = replace(phys, params=replace(phys.params, q_lat=0.0, q_theta=0.0))
    why = degenerate_variances(flat)
    assert "q_lat, q_theta sit on 0" in why
    # the study's choice with that model: refused, said once, nothing written silently
    from jou_lib.studies import calibration_models as CM

    models = {"quadratic": None, "physical": flat}
    bad = {m: degenerate_variances(v, res.groups) for m, v in models.items() if v is not None}
    assert CM._choose({m: v for m, v in models.items() if m not in bad or not bad[m]}, res.nees, res.comparison, []) is None
    res2 = replace(res, models=models, chosen=None, refused=f"the physical model: {why}")
    line = summary_line(res2)
    assert "MODEL.yaml not written: the physical model: its noise variances q_lat, q_theta sit on 0" in line and "\n" not in line
    files = _write_all(tmp_path, res2, {}, line, False)
    assert "MODEL.yaml" not in files and not (tmp_path / "MODEL.yaml").exists()
    doc = yaml.safe_load((tmp_path / "calibration.yaml").read_text())
    assert doc["model"]["written"] is None and "q_lat, q_theta" in doc["model"]["not_written"]


def test_the_study_refuses_a_degenerate_fit_end_to_end(equal_wheels, monkeypatch):
    """calibration_study itself: with the physical fit forced onto q_lat = 0 the study writes the other
    model or none, never the degenerate one, and says so among its limitations."""
    from jou_lib.studies import calibration as C
    from jou_lib.studies import calibration_models as CM

    res0 = equal_wheels[0].result
    real = CM.fit_physical_model_common

    def flat(groups, turn_bias):
        fit = real(groups, turn_bias)
        return replace(fit, params=replace(fit.params, q_lat=0.0))

    monkeypatch.setattr(CM, "fit_physical_model_common", flat)
    res = C.calibration_study(res0.cl, n_boot=50, jobs=1)
    assert res.chosen != "physical"
    assert any(x.startswith("the physical model is degenerate and is not written: its noise variance q_lat sits on 0") for x in res.limitations)
    assert res.chosen == "quadratic" or res.refused


def test_the_noise_floor_is_clustered_by_unit():
    """Zero-mean classes whose legs share a per-unit offset (τ) besides their own noise (σ): what the
    RMS of class means shows on average is Σ_k n_k Var(ē_k)/N with Var(ē_k) = (Σ_u n_ku² τ² + n_k σ²)/n_k²
    (closed form); the clustered floor estimates it, the independent one (√(K s²/N)) is far below."""
    from jou_lib.studies.calibration import systematic_error

    rng = np.random.default_rng(8)
    K, G, tau, sigma = 3, 6, 0.004, 0.002
    sizes = rng.integers(4, 12, (G, K))
    cls = np.concatenate([np.full(sizes[g, k], k) for g in range(G) for k in range(K)])
    units = np.concatenate([np.full(sizes[g, k], g) for g in range(G) for k in range(K)])
    n_k = sizes.sum(axis=0)
    N = n_k.sum()
    truth = math.sqrt(np.sum(n_k * ((sizes**2).sum(axis=0) * tau**2 + n_k * sigma**2) / n_k**2) / N)
    after2, floor2, ind2, cover = [], [], [], []
    for _ in range(300):
        off = rng.normal(0, tau, (G, K, 3))
        after = off[units, cls] + rng.normal(0, sigma, (N, 3))
        t = systematic_error(after + 0.01, after, cls, units, n_boot=0).set_index("component")
        after2.append(t.loc["x", "after"] ** 2)
        floor2.append(t.loc["x", "floor"] ** 2)
        ind2.append(t.loc["x", "floor_independent"] ** 2)
        cover.append(t.loc["x", "loo_lo"] <= t.loc["x", "loo_hi"])
    assert math.sqrt(np.mean(after2)) == pytest.approx(truth, rel=0.1)  # the simulation itself
    assert math.sqrt(np.mean(floor2)) == pytest.approx(truth, rel=0.15)
    assert math.sqrt(np.mean(ind2)) < 0.7 * truth
    assert all(cover)
    # the leave-one-unit-out range, against a direct recomputation without each unit
    lo_hi = [systematic_error(after[units != g] + 0.01, after[units != g], cls[units != g], units[units != g], n_boot=0)
             .set_index("component").loc["theta", "factor"] for g in range(G)]  # fmt: skip
    assert (t.loc["theta", "loo_lo"], t.loc["theta", "loo_hi"]) == pytest.approx((min(lo_hi), max(lo_hi)), rel=1e-12)


def test_the_pasted_parameter_files_hold_six_significant_digits(equal_wheels):
    c, out = equal_wheels

    def floats(x):
        if isinstance(x, dict):
            return [f for v in x.values() for f in floats(v)]
        if isinstance(x, list):
            return [f for v in x for f in floats(v)]
        return [x] if isinstance(x, float) else []

    for name in ("diff_drive_controller.ros1.yaml", "diff_drive_controller.ros2.yaml", "robot_localization.ros2.yaml", "calibration.yaml"):
        values = floats(yaml.safe_load((out / name).read_text()))
        assert (values or name.startswith("robot_localization")) and all(v == float(f"{v:.6g}") for v in values), name
    head = (out / "diff_drive_controller.ros1.yaml").read_text()
    assert "no heading drift: equal radius multipliers" in head and "heading drift +0.0000" not in head


def test_units_and_classes_the_correction_makes_worse_are_named():
    """Held-out legs built by hand: unit c's heading class mean grows from 1 to 4 mrad, the others shrink;
    the class 'straight' grows as a whole. worse_after computes each unit's RMS of its class means (closed
    form here) and the limitation lines name exactly those."""
    from jou_lib.studies.calibration import _worse_lines
    from jou_lib.studies.wheel_choice import worse_after

    rows = []
    for unit, (b_turn, a_turn, b_str, a_str) in {"a": (10, 2, 1, 2), "b": (12, 3, 1, 2), "c": (1, 4, 1, 2)}.items():
        for cls, b, a in (("wheels|0.3|0.6", b_turn, a_turn), ("wheels|0.3|0", b_str, a_str)):
            for _ in range(4):
                rows.append({"unit": unit, "class": cls, "before_x": 0.0, "before_y": 0.0, "before_theta": b * 1e-3,
                             "after_x": 0.0, "after_y": 0.0, "after_theta": a * 1e-3})  # fmt: skip
    h = pd.DataFrame(rows)
    pu, pc = worse_after(h, "unit"), worse_after(h, "class")
    assert pu.set_index("unit").loc["a", "before_theta"] == pytest.approx(math.sqrt((10**2 + 1) / 2) * 1e-3)
    assert pu[pu.worse_theta].unit.tolist() == ["c"]
    assert pc[pc.worse_theta]["class"].tolist() == ["wheels|0.3|0"]
    lines = _worse_lines(pu, pc, "bag")
    assert any(x.startswith("the correction makes the held-out heading error worse on 1 of 3 held-out bags: c (") for x in lines)
    assert any("1 of 2 classes of held-out legs: vx +0.30, vθ +0.00 (1.00 -> 2.00 mrad)" in x for x in lines)


def test_a_model_the_held_out_units_do_not_support_is_left_out():
    """MODEL.yaml is only what held-out data support: a model whose held-out verdict is 'fails' (no valid Σ
    on some held-out legs) or 'rejected' is named with its numbers and left out of the choice; 'not
    rejected' and 'untestable here' are not (the latter is written with its verdict said)."""
    from jou_lib.studies.calibration_models import _unsupported

    nees = pd.DataFrame({"model": ["quadratic", "physical"], "verdict": ["not rejected", "fails"], "anees": [3.1, 8.46],
                         "n": [59, 59], "trials": [6, 6], "failed": [0, 9]})  # fmt: skip
    both = {"quadratic": object(), "physical": object()}
    got = _unsupported(both, nees)
    assert set(got) == {"physical"} and got["physical"] == "held out it fails (ANEES 8.46 over 59 legs of 6 units, no valid Σ on 9 of 59)"
    assert set(_unsupported(both, nees.assign(verdict=["rejected", "untestable here"]))) == {"quadratic"}
    assert _unsupported({"quadratic": None, "physical": object()}, nees.assign(verdict=["fails", "not rejected"])) == {}
    assert _unsupported(both, None) == {}  # no held-out comparison: nothing to judge by (said elsewhere)


@pytest.mark.skipif(not (Path(__file__).resolve().parents[1] / "data" / "imported").is_dir(), reason="make data has not been run")
def test_the_turtlebots_noise_models_fail_held_out_and_no_model_is_written(tmp_path):
    """The real TurtleBot 2: both models fail on its held-out trials (a backward bin only one other trial
    drives, an ANEES of 8.5 where the physical model has a Σ), so jou calibrate writes no MODEL.yaml, no
    robot_localization file and no covariances, and says why in its summary and limitations."""
    from _cli import run

    root = Path(__file__).resolve().parents[1]
    code, out, err = run(["calibrate", root / "data" / "setups" / "turtlebot2_vicon.yaml", root / "data" / "imported" / "turtlebot2_vicon",
                          "--out", tmp_path / "calib", "--jobs", "1"])  # fmt: skip
    assert code == 0, err
    assert "MODEL.yaml not written: " in out and "the physical model: held out it fails (ANEES 8.46 over 59 legs of 6 units" in out, out
    names = {p.name for p in (tmp_path / "calib").iterdir()}
    assert "MODEL.yaml" not in names and not any(n.startswith("robot_localization") for n in names), names
    doc = yaml.safe_load((tmp_path / "calib" / "calibration.yaml").read_text())
    assert doc["model"]["written"] is None
    assert any(x.startswith("the physical model is not written: held out it fails") for x in doc["limitations"])
    ros2 = yaml.safe_load((tmp_path / "calib" / "diff_drive_controller.ros2.yaml").read_text())
    params = next(iter(ros2.values()))["ros__parameters"]
    assert not any("covariance" in k for k in params), params
