"""``jou calibrate`` (issue 22) end to end on simulated robots with known wheel errors.

The oracle is a differential drive simulated from the wheels' side (:func:`synth_robot.record` with
``wheels``): each wheel travels ``c`` times what its encoder counts with the nominal radius, the
wheels are ``c_b`` times the nominal track width apart, and the odometry in the bag integrates the
counts with the nominal values — so the true (σ, κ, ψ) and diff_drive_controller's multipliers are
known in closed form, independently of jou's (K1)–(K2). The bags are real ROS1 bags against a mocap
on its own clock, read through the whole pipeline.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).parent))

import synth_robot as sr  # noqa: E402

from jou_lib.errors import JouError  # noqa: E402

B = 0.30  # m, the nominal track width
C_L, C_R, C_B = 0.992, 1.006, 1.05  # the true multipliers
BODY = (0.04, -0.02, 0.3)
TRUTH = {"scale": (C_L + C_R) / 2, "heading_per_m": (C_R - C_L) / (C_B * B), "heading_scale": (C_L + C_R) / 2 / C_B}


def _drive(k: int) -> sr.Drive:
    """Straight runs both ways, circles both ways at two radii, a turn on the spot; the order and
    the speeds vary per bag."""
    v = 0.25 + 0.05 * (k % 3)
    segs = [(0.0, 0.0, 2.0), (v, 0.0, 2.0 / v), (0.0, 0.0, 1.0), (-v, 0.0, 2.0 / v), (0.0, 0.0, 1.0),
            (v, v / 0.5, 2 * math.pi * 0.5 / v), (0.0, 0.0, 1.0), (v, -v / 0.8, 2 * math.pi * 0.8 / v), (0.0, 0.0, 1.0),
            (0.0, 0.8, 4.0), (v, v / 0.8, 1.5 * math.pi * 0.8 / v), (0.0, 0.0, 2.0)]  # fmt: skip
    return sr.Drive(tuple(segs))


def _setup(tmp: Path, wheels: bool = True) -> Path:
    s = sr.pose_setup(body_in_base=list(BODY), clock_offset=-0.25, clock_rate=1.0)
    s["name"] = "wheels"
    s["groups"] = {"by": "measured", "vx_edges": [-0.5, -0.1, 0.1, 0.5], "vtheta_edges": [-1.0, -0.2, 0.2, 1.0]}
    if wheels:
        s["wheels"] = {"track": B, "radii": [0.05, 0.05], "ticks_per_rev": 1024.0, "imported_by": "jou import ticks"}
    path = tmp / ("wheels.yaml" if wheels else "nowheels.yaml")
    path.write_text(yaml.safe_dump(s, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    """Six bags of one robot with known wheel errors (noise on the counts, mocap jitter), the mocap's
    clock 0.25 s ahead (stated in the setup: the clock's estimate is tested elsewhere)."""
    tmp = tmp_path_factory.mktemp("calibrate")
    bags = tmp / "bags"
    bags.mkdir()
    for k in range(6):
        rec = sr.record(_drive(k), wheels=(C_L, C_R, C_B, B), slip_sd=0.03, jitter_m=3e-4, jitter_rad=1e-3, body=BODY,
                        ref_epoch_ns=sr.T0 + 250_000_000, seed=k)  # fmt: skip
        rec.write(bags / f"run_{k}.bag")
    return tmp, bags, _setup(tmp)


@pytest.fixture(scope="module")
def calibrated(robot):
    from jou_lib.workflows.calibrate import calibrate

    tmp, bags, setup = robot
    return calibrate(setup, [bags], tmp / "out", jobs=2, n_boot=300)


def _truth_vector():
    return np.array([TRUTH[k] for k in ("scale", "heading_per_m", "heading_scale")])


def test_known_wheel_errors_are_recovered_within_their_standard_errors(calibrated):
    cal = calibrated.result.calibration
    assert cal.n_clusters == 6 and all(cal.free)
    est = np.array([cal.correction.scale, cal.correction.heading_per_m, cal.correction.heading_scale])
    z = (est - _truth_vector()) / cal.se
    assert np.all(np.abs(z) < 3), (est, _truth_vector(), cal.se)
    assert np.all(cal.se < np.array([2e-3, 5e-3, 5e-3]))  # the test has power: each error is many SEs
    for name, true in (("scale", TRUTH["scale"]), ("heading_scale", TRUTH["heading_scale"])):
        lo, hi = cal.interval(name)
        assert lo < true < hi
    m = calibrated.result.multipliers
    assert m["left_wheel_radius_multiplier"] == pytest.approx(C_L, abs=4e-3)
    assert m["right_wheel_radius_multiplier"] == pytest.approx(C_R, abs=4e-3)
    assert m["wheel_separation_multiplier"] == pytest.approx(C_B, abs=1e-2)


def test_the_correction_shrinks_the_held_out_systematic_error(calibrated):
    """The nominal odometry's class means are the known wheel errors; after the held-out correction
    they are within a few noise floors, and the factor's bootstrap interval lies above 1."""
    s = calibrated.result.systematic.set_index("component")
    assert int(s["units"].iloc[0]) == 6 and len(calibrated.result.folds) == 6
    for c in ("theta", "position"):
        assert s.loc[c, "factor"] > 3 and s.loc[c, "lo"] > 1.5, s
        assert s.loc[c, "after"] < 3 * s.loc[c, "floor"], s


def test_the_files_are_written_and_say_what_they_hold(calibrated, robot):
    tmp, _, _ = robot
    out = tmp / "out"
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["index.html", "calibration.yaml", "diff_drive_controller.ros1.yaml", "diff_drive_controller.ros2.yaml",
                            "robot_localization.ros1.yaml", "robot_localization.ros2.yaml", "MODEL.yaml", "legs.csv"])  # fmt: skip
    doc = yaml.safe_load((out / "calibration.yaml").read_text())
    assert doc["units"] == {"kind": "bag", "count": 6}
    # the numbers people paste: 6 significant digits
    assert doc["multipliers"]["wheel_separation_multiplier"] == float(f"{calibrated.result.multipliers['wheel_separation_multiplier']:.6g}")
    # the corrected wheels for a re-import: r' = c r, b' = c_b b
    assert doc["wheels"]["radii"] == pytest.approx([0.05 * C_L, 0.05 * C_R], abs=3e-4)
    assert doc["wheels"]["track"] == pytest.approx(B * C_B, abs=3e-3)
    assert doc["wheels"]["reimport"].startswith("jou import ticks TICKS.csv --ticks-per-rev 1024 --radii ")
    for ros in (1, 2):
        dd = yaml.safe_load((out / f"diff_drive_controller.ros{ros}.yaml").read_text())
        params = dd["diff_drive_controller"]["ros__parameters"] if ros == 2 else dd["diff_drive_controller"]
        assert set(params) == {"left_wheel_radius_multiplier", "right_wheel_radius_multiplier", "wheel_separation_multiplier",
                               "pose_covariance_diagonal", "twist_covariance_diagonal"}  # fmt: skip
        assert all(isinstance(v, float) for v in params["pose_covariance_diagonal"] + params["twist_covariance_diagonal"])
        rl = yaml.safe_load((out / f"robot_localization.ros{ros}.yaml").read_text())
        node = next(iter(rl))
        assert (rl[node]["ros__parameters"] if ros == 2 else rl[node])["odom0"] == sr.ODOM_TOPIC
    from jou_lib.io.formats import read_any_model

    model = read_any_model(out / "MODEL.yaml")
    assert type(model).__name__ in ("QuadraticModel", "PhysicalModel")
    legs = (out / "legs.csv").read_text().splitlines()
    assert len(legs) == 1 + calibrated.result.calibration.n_legs
    html = (out / "index.html").read_text()
    # self-contained: every image inline, nothing fetched, no machine path
    assert html.count("<img") == html.count('src="data:image/png;base64,') >= 6
    assert "http://" not in html and "https://" not in html and str(tmp) not in html
    assert calibrated.summary.startswith("jou calibrate: ") and "\n" not in calibrated.summary


def test_the_reintegrated_nominal_odometry_is_the_bags_own():
    """A consistency check of the re-integration (midpoint rule) against an odometry integrated from
    wheel counts by exact arcs (``jou import ticks``): the nominal correction leaves each leg's end
    pose as the odometry reported it, to far below the legs' errors."""
    from jou_lib.importers.kobuki import integrate_arcs
    from jou_lib.core.geometry import se2
    from jou_lib.models.kinematics import WheelCorrection, corrected_track

    rng = np.random.default_rng(3)
    ds, dth = rng.uniform(0.0, 0.02, 200), rng.normal(0.0, 0.03, 200)
    pose = integrate_arcs(ds, dth)
    T = se2(pose[:, 0], pose[:, 1], pose[:, 2])
    again = corrected_track(T, WheelCorrection())
    assert np.allclose(again[-1], T[-1], atol=1e-12)


def test_one_bag_is_calibrated_with_its_limitation_said(robot, tmp_path):
    from jou_lib.workflows.calibrate import calibrate

    _, bags, setup = robot
    res = calibrate(setup, [bags / "run_0.bag"], tmp_path / "one", jobs=1, n_boot=0)
    r = res.result
    assert r.systematic is None and r.nees is None and len(r.units) == 1
    assert any("one bag only: no held-out comparison" in x for x in r.limitations)
    assert "no held-out test (one unit)" in res.summary
    assert (tmp_path / "one" / "calibration.yaml").is_file() and (tmp_path / "one" / "index.html").is_file()


def test_the_command_line(robot, tmp_path, capsys):
    from jou_lib.cli import main

    _, bags, setup = robot
    out = tmp_path / "cli"
    assert main(["calibrate", str(setup), str(bags / "run_1.bag"), str(bags / "run_2.bag"), str(bags / "run_3.bag"), "--out", str(out),
                 "--jobs", "1", "--heldout", "session"]) == 0  # fmt: skip
    cap = capsys.readouterr()
    lines = cap.out.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jou calibrate: ") and "3 sessions as the units" in lines[0]
    assert "it/s" not in cap.err and "bags:" not in cap.err  # no progress bar: stderr is not a terminal
    assert (out / "index.html").is_file()
    # errors: one line, exit 1, nothing written
    bad = tmp_path / "bad"
    assert main(["calibrate", str(setup), str(bags / "run_1.bag"), "--out", str(bad), "--odometry", "raw"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("jou: error: ") and "no raw (wheel) odometry" in err[0]
    assert not bad.exists()
    assert main(["calibrate", str(setup), "--out", str(bad)]) == 1
    assert "no bag, baglist or folder given" in capsys.readouterr().err
    assert main(["calibrate", str(setup), str(bags), "--out", str(bags)]) == 1
    assert "is also an input" in capsys.readouterr().err
    assert main(["calibrate", str(setup), str(bags / "run_1.bag"), "--out", str(bad), "--track-width", "-1"]) == 1
    assert "--track-width" in capsys.readouterr().err


def test_too_few_legs_is_an_error(tmp_path):
    from jou_lib.workflows.calibrate import calibrate

    rec = sr.record(sr.Drive(((0.0, 0.0, 12.0), (0.2, 0.0, 5.0), (0.0, 0.0, 12.0))), wheels=(1, 1, 1, B), jitter_m=2e-4, seed=1)
    rec.write(tmp_path / "short.bag")
    with pytest.raises(JouError, match="the systematic fit needs at least 3"):
        calibrate(_setup(tmp_path), [tmp_path / "short.bag"], tmp_path / "out", jobs=1)
    assert not (tmp_path / "out").exists()


def test_without_a_track_width_the_radii_are_not_split(robot, tmp_path):
    from jou_lib.pipeline.calibration_legs import calibration_inputs, calibration_legs
    from jou_lib.io.setup import load_setup
    from jou_lib.studies.calibration import calibration_study

    tmp, bags, _ = robot
    setup = load_setup(_setup(tmp_path, wheels=False))
    cl = calibration_legs(calibration_inputs(setup, [bags / "run_4.bag", bags / "run_5.bag"]), jobs=1)
    r = calibration_study(cl, n_boot=0)
    assert r.multipliers is None and r.wheels is None
    assert any("no nominal track width" in x for x in r.limitations)
    assert r.calibration.correction.heading_scale == pytest.approx(TRUTH["heading_scale"], abs=0.02)
    r2 = calibration_study(cl, n_boot=0, track_width=B)
    assert r2.multipliers["wheel_separation_multiplier"] == pytest.approx(C_B, abs=0.03)


def test_a_gyro_fused_heading_is_not_taken_for_the_wheels():
    from jou_lib.io.setup import setup_from_dict
    from jou_lib.pipeline.calibration_legs import odometry_role

    base = sr.pose_setup()
    fused = setup_from_dict({**base, "topics": {"odom_filtered": "/odometry/filtered", "imu": "/imu/data"}})
    c = odometry_role(fused)
    assert c.role == "filtered" and not c.heading_is_wheels and "fuses with a gyro" in c.why
    both = setup_from_dict({**base, "topics": {"odom_filtered": "/odometry/filtered", "odom_raw": "/odom", "imu": "/imu/data"}})
    assert odometry_role(both).topic == "/odom" and odometry_role(both).heading_is_wheels
    fused_forced = odometry_role(both, "filtered")
    assert not fused_forced.heading_is_wheels
    with pytest.raises(JouError, match="no raw"):
        odometry_role(setup_from_dict(base), "raw")


def test_systematic_error_against_closed_forms():
    """Class means of known size and zero-mean noise of known variance: the statistic is the RMS of
    the class means, its noise floor √(K s²/N) and the factor their ratio."""
    from jou_lib.studies.calibration import systematic_error

    rng = np.random.default_rng(0)
    K, n, G = 4, 200, 8
    cls = np.repeat(np.arange(K), n)
    units = np.tile(np.arange(G), K * n // G)
    means = np.array([[0.02, -0.01, 0.05], [-0.02, 0.01, -0.05], [0.01, 0.0, 0.02], [0.0, 0.03, -0.01]])
    before = means[cls] + rng.normal(0, 0.002, (K * n, 3))
    after = rng.normal(0, 0.002, (K * n, 3))
    t = systematic_error(before, after, cls, units, n_boot=200).set_index("component")
    rms = np.sqrt((means**2).mean(axis=0))
    assert t.loc["x", "before"] == pytest.approx(rms[0], rel=0.02)
    assert t.loc["theta", "before"] == pytest.approx(rms[2], rel=0.02)
    assert t.loc["position", "before"] == pytest.approx(math.hypot(rms[0], rms[1]), rel=0.02)
    floor = 0.002 * math.sqrt(K / (K * n))
    assert t.loc["x", "floor_independent"] == pytest.approx(floor, rel=0.1)
    assert t.loc["x", "floor"] == pytest.approx(floor, rel=0.35)  # clustered by 8 units: a noisier estimate of the same
    assert t.loc["x", "after"] == pytest.approx(floor, rel=0.6)  # zero-mean classes: the statistic is its floor
    assert t.loc["theta", "lo"] <= t.loc["theta", "factor"] <= t.loc["theta", "hi"]
    two = systematic_error(before, after, cls, units % 2, n_boot=200)
    assert np.isnan(two["lo"]).all()  # a bootstrap over two units is not made


def test_the_bootstrap_on_unit_sums_is_the_bootstrap_of_weighted_legs():
    """Each draw weighs every leg by its unit's multiplicity: summed per (unit, class) first (as the
    study does) or leg by leg (the statistic's definition), the intervals are the same."""
    from jou_lib.studies.calibration import _class_means_stat, systematic_error

    rng = np.random.default_rng(3)
    N, K, G, B = 600, 5, 9, 150
    cls, units = rng.integers(0, K, N), rng.integers(0, G, N)
    before = rng.normal(0, 0.01, (N, 3)) + rng.normal(0, 0.02, (K, 3))[cls]
    after = rng.normal(0, 0.01, (N, 3))
    t = systematic_error(before, after, cls, units, n_boot=B, seed=5)
    draw = np.random.default_rng(5)
    ratios = []
    for _ in range(B):
        w = np.bincount(draw.integers(0, G, G), minlength=G).astype(float)[units]
        (bc, bp), (ac, ap) = _class_means_stat(before, cls, K, w), _class_means_stat(after, cls, K, w)
        ratios.append(np.concatenate([bc / ac, [bp / ap]]))
    want_lo, want_hi = np.nanquantile(ratios, 0.025, axis=0), np.nanquantile(ratios, 0.975, axis=0)
    assert np.allclose(t["lo"], want_lo, rtol=1e-12) and np.allclose(t["hi"], want_hi, rtol=1e-12)


def test_the_folds_side_by_side_give_the_result_of_one_at_a_time(calibrated):
    """The held-out folds run on threads (``jobs``): the same corrections, held-out errors and scores."""
    from jou_lib.studies.calibration import calibration_study

    cl = calibrated.result.cl
    one, two = (calibration_study(cl, n_boot=50, jobs=j) for j in (1, 2))
    assert one.folds.equals(two.folds) and one.heldout.equals(two.heldout)
    assert one.scores.equals(two.scores) and one.systematic.equals(two.systematic)


def test_folds_hold_every_unit_out_once():
    from jou_lib.studies.calibration import FOLDS, MAX_LOO_UNITS, fold_of_units

    few = fold_of_units([f"b{k}" for k in range(5)])
    assert sorted(few.values()) == [0, 1, 2, 3, 4]
    many = fold_of_units([f"b{k}" for k in range(MAX_LOO_UNITS + 7)])
    assert len(many) == MAX_LOO_UNITS + 7 and set(many.values()) == set(range(FOLDS))


def test_a_setups_wheels_are_checked(tmp_path):
    from jou_lib.io.setup import setup_from_dict

    base = sr.pose_setup()
    s = setup_from_dict({**base, "wheels": {"track": 0.3, "radii": [0.05, 0.051]}})
    assert s.wheels == {"track": 0.3, "radii": (0.05, 0.051)}
    for wheels, msg in (({"radii": [0.05, 0.05]}, "wheels.track: missing"), ({"track": 0.0}, "must be > 0"),
                        ({"track": 0.3, "imported_by": "jou import ticks"}, "wheels.radii: missing"),
                        ({"track": 0.3, "radii": [0.05, -1.0]}, "two positive radii"), ({"track": 0.3, "trak": 1}, "unknown key"),
                        ({"track": 0.3, "radii": [0.05, 0.05], "imported_by": "by hand"}, "one of")):  # fmt: skip
        with pytest.raises(JouError, match=msg):
            setup_from_dict({**base, "wheels": wheels}, source="lab.yaml")


TRIAL = Path(__file__).resolve().parents[1] / "data" / "real" / "phil_turtlebot2_vicon" / "trial_2"


@pytest.mark.skipif(not TRIAL.is_dir(), reason="the PHIL TurtleBot data is not in this checkout")
def test_a_reimport_with_the_corrected_wheels_is_the_reintegrated_correction(tmp_path):
    """The TurtleBot's ticks imported again with corrected radii and track width (what the report's
    re-import command does) give the legs the correction's re-integration of the nominal odometry
    gives: the two implementations of the wheels' kinematics (the importer's exact arcs from ticks,
    (K1)–(K2) on the odometry's increments) agree to micrometres where the correction moves the legs
    by millimetres."""
    from jou_lib.importers.kobuki import KOBUKI, KobukiKinematics
    from jou_lib.importers.turtlebot import import_turtlebot
    from jou_lib.io.setup import load_setup
    from jou_lib.models.kinematics import WheelCorrection, leg_errors
    from jou_lib.pipeline.calibration_legs import calibration_inputs, calibration_legs
    from jou_lib.workflows.calibrate import reimport_command  # noqa: F401  (the command the report prints)

    c = WheelCorrection(0.994, -0.023, 0.98, KOBUKI.track_m)
    m = c.multipliers(KOBUKI.track_m)
    kin = KobukiKinematics(KOBUKI.ticks_per_rev, KOBUKI.wheel_radius_m * m["left_wheel_radius_multiplier"],
                           KOBUKI.track_m * m["wheel_separation_multiplier"], KOBUKI.wheel_radius_m * m["right_wheel_radius_multiplier"])  # fmt: skip
    body = [-0.0066, 0.0037, -1.8090]
    import_turtlebot(TRIAL, tmp_path / "nominal.bag", body_in_base=body)
    import_turtlebot(TRIAL, tmp_path / "corrected.bag", body_in_base=body, kinematics=kin)
    setup = load_setup(Path(__file__).resolve().parents[1] / "data" / "setups" / "turtlebot2_vicon.yaml")
    a = calibration_legs(calibration_inputs(setup, [tmp_path / "nominal.bag"]), jobs=1)
    b = calibration_legs(calibration_inputs(setup, [tmp_path / "corrected.bag"]), jobs=1)
    assert len(a.legs) == len(b.legs) >= 8
    moved = np.abs(leg_errors(a.T_odo, a.T_ref) - leg_errors(b.T_odo, b.T_ref)).max(axis=0)
    agree = np.abs(leg_errors(a.T_odo, a.T_ref, c) - leg_errors(b.T_odo, b.T_ref)).max(axis=0)
    assert np.all(moved > [1e-3, 5e-3, 1e-2]), moved
    assert np.all(agree < [2e-5, 2e-5, 1e-5]), agree


def test_the_report_opens_in_chromium_with_every_figure(calibrated, robot):
    """The report in a real browser (headless Debian Chromium, as tests/test_report_html.py): every
    figure decodes and shows, every section is there; offline (no request leaves the page)."""
    import shutil

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (apt-get install chromium); .ci/run installs it")
    from playwright.sync_api import sync_playwright

    from test_report_html import FLAGS, IMAGES_SHOWN

    tmp, _, _ = robot
    requests = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=FLAGS)
        page = browser.new_page()
        page.on("request", lambda r: requests.append(r.url))
        page.goto((tmp / "out" / "index.html").as_uri())
        images = page.evaluate(IMAGES_SHOWN)
        heads = page.eval_on_selector_all("h2", "els => els.map(e => e.textContent)")
        browser.close()
    alts = [a for a, _ in images]
    assert {"calibration_folds", "calibration_before_after", "calibration_map", "calibration_ellipses", "calibration_fits",
            "calibration_nees"} <= set(alts)  # fmt: skip
    assert all(ok for _, ok in images), images
    for h in ("The parameters to paste", "The systematic calibration", "Does the correction work? Held out, before and after",
              "The runs and legs", "The noise model after the correction", "The models held out", "Clock and body offsets found",
              "What the data cannot tell"):  # fmt: skip
        assert h in heads, heads
    assert [u for u in requests if not u.startswith(("file:", "data:"))] == []


def test_the_physical_prediction_of_many_legs_is_the_one_leg_prediction():
    """A consistency check: the vectorised compounding (held-out legs by the thousand) against
    :func:`jou_lib.models.physical.predict_cov`, leg by leg, both directions and curvatures."""
    from jou_lib.models.physical import PhysicsParams, predict_cov, predict_cov_many

    pp = PhysicsParams(scale=0.01, drift=-0.003, turn_bias=0.002, q_long=2e-6, q_lat=1e-6, q_theta=5e-6, r_x=1e-8)
    vx = np.array([0.5, -0.3, 0.2, 1.5])
    vt = np.array([0.0, 0.2, -0.4, 0.05])
    d = np.array([0.5, 3.0, 1.0, 10.0])
    many = predict_cov_many(pp, vx, vt, d)
    for k in range(4):
        assert np.allclose(many[k], predict_cov(pp, vx[k], vt[k], d[k]), rtol=1e-12, atol=1e-18)


def test_the_closed_form_outlier_statistics_are_the_leave_one_out_loop():
    """The O(n) leave-one-out Hotelling statistics (Sherman–Morrison) against the loop of
    :func:`jou_lib.pipeline.groups.leave_one_out_outlier_test` (an independent computation: each
    leg's mean and covariance of the others recomputed), a leg 8 σ out included."""
    from jou_lib.pipeline.groups import leave_one_out_outlier_test
    from jou_lib.studies.calibration import loo_outlier_statistics

    rng = np.random.default_rng(11)
    X = rng.multivariate_normal([0.01, -0.02, 0.003], [[4e-6, 1e-6, 0], [1e-6, 9e-6, 2e-7], [0, 2e-7, 1e-6]], 40)
    X[7] += [0.0, 0.024, 0.0]
    for a, b in zip(loo_outlier_statistics(X), leave_one_out_outlier_test(X)):
        assert np.allclose(a, b, rtol=1e-8, atol=1e-300)


def test_the_report_says_what_shrank_and_what_is_not_shown_to():
    """The held-out table in words: an interval above 1 shrank; one holding 1 is not shown to, with
    the reason its numbers give (already at the noise floor, or a remainder the wheel model lacks)."""
    import pandas as pd

    from jou_lib.plotting.calibration import _verdicts

    s = pd.DataFrame([
        {"component": "theta", "before": 0.03, "after": 0.01, "floor": 0.005, "factor": 3.0, "lo": 1.6, "hi": 3.7, "units": 6},
        {"component": "x", "before": 0.004, "after": 0.0038, "floor": 0.003, "factor": 1.05, "lo": 0.8, "hi": 1.3, "units": 6},
        {"component": "position", "before": 0.009, "after": 0.0074, "floor": 0.0033, "factor": 1.2, "lo": 0.78, "hi": 1.8, "units": 6},
        {"component": "y", "before": 0.009, "after": 0.008, "floor": 0.002, "factor": 1.1, "lo": math.nan, "hi": math.nan, "units": 2},
    ])  # fmt: skip
    items = _verdicts(s, "bag").split("<li>")[1:]
    assert "heading error shrinks (×3.00" in items[0]
    assert "not shown to shrink" in items[1] and "already within 1.5× its noise floor" in items[1]
    assert "not shown to shrink" in items[2] and "2.2× its noise floor" in items[2] and "do not tell which" in items[2]
    assert "no interval with fewer than 3 bags" in items[3]
