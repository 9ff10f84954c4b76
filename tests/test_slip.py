"""A car that slips (issue 33, item 4): the body in base_link and the bicycle model's slip term.

The oracle is :mod:`synth_car` with ``slip_true``: base_link (the rear axle's centre) slips outward of
the turn with a sideslip angle ``slip_true · a_y``, a lateral velocity ``−slip_true · v² ω``; the
laps' turns are driven at three speeds (``spread``), which is what tells a slip from a lever arm.
The truth — the body's pose, the slip, the steering's errors — is the simulator's; the expected bias of
the old no-slip body estimate is computed here from the simulator's own motion (the least-squares
projection of the true lateral velocity on the yaw rate), not by jou.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).parent))

import synth_car as C  # noqa: E402
from _cli import run  # noqa: E402

from jou_lib.core.geometry import yaw_from_quaternion  # noqa: E402
from jou_lib.models.bicycle import PARAMETERS, BicycleLegs, fit_bicycle  # noqa: E402
from jou_lib.pipeline.body_offset import body_motion, solve_body_in_base  # noqa: E402

L = 2.7
F_NOM, F_TRUE, O_TRUE, SIGMA = 16.0, 17.0, 0.01, 1.03
SLIP = 0.003  # rad of sideslip per m/s² (a lateral velocity of ~0.1 m/s in the laps' tightest turns)
BODY = (1.2, 0.3, 0.05)  # the antenna pair's centre 1.2 m ahead of the rear axle, 0.3 m to the left, turned 0.05 rad
TRUTH = {"speed_scale": SIGMA, "steering_scale": F_NOM / F_TRUE, "steering_offset": O_TRUE / (F_NOM / F_TRUE), "slip": SLIP}


def _rec(k: int, slip: float = SLIP, spread: float = 0.3, seed: int = 0, **kw) -> C.CarRecording:
    return C.record_car(C.lap(k=k, spread=spread), wheelbase=L, factor_true=F_TRUE, offset_true=O_TRUE, speed_scale_true=SIGMA,
                        factor_nom=F_NOM, jitter_m=0.02, jitter_rad=0.002, body=BODY, seed=seed + k, slip_true=slip, **kw)  # fmt: skip


def _motion(rec: C.CarRecording):
    """The body's constraint rows of a recording (the pipeline's 0.3 s derivative window), on the true clock."""
    P, o = rec.pose, rec.odom
    pose = np.column_stack([P.x, P.y, yaw_from_quaternion(P.qx, P.qy, P.qz, P.qw)])
    odo = np.column_stack([o.x, o.y, yaw_from_quaternion(o.qx, o.qy, o.qz, o.qw)])
    step = np.diff(odo[:, :2], axis=0)
    dist = np.concatenate([[0.0], np.cumsum(step[:, 0] * np.cos(odo[:-1, 2]) + step[:, 1] * np.sin(odo[:-1, 2]))])
    return body_motion(P.stamp_ns.to_numpy(), pose, odo_t_ns=o.stamp_ns.to_numpy(), odo_distance=dist, smooth_s=0.3)


def _expected_x_bias(rec: C.CarRecording, slip: float) -> float:
    """What a lever arm fitted without slip takes up: the true lateral velocity ``−slip v² ω`` projected
    on ω over the moving samples (from the simulator's true speed and yaw rate)."""
    v = rec.speed_read * SIGMA
    w = np.gradient(rec.base[:, 2], rec.t)
    moving = v > 0.02
    return float(np.sum(-slip * v[moving] ** 2 * w[moving] ** 2) / np.sum(w[moving] ** 2))


@pytest.fixture(scope="module")
def laps():
    """Per kind, three laps: slipping with turns at three speeds, gripping (no slip) alike, and
    slipping with every turn of a lap at one speed."""
    return {kind: [_rec(k, **kw) for k in range(3)] for kind, kw in
            {"slipping": {}, "gripping": {"slip": 0.0}, "one_speed": {"spread": 0.0}}.items()}  # fmt: skip


@pytest.fixture(scope="module")
def bodies(laps):
    return {kind: [(_motion(r), r) for r in recs] for kind, recs in laps.items()}


def test_the_no_slip_body_estimate_is_biased_on_a_slipping_car(bodies):
    """The failure the slip term addresses: fitted without it, x takes up the slip (the prediction
    from the simulator's motion) outside its stated precision — far outside where every turn of a lap
    is driven at one speed (then the jackknife's blocks all agree on the wrong x)."""
    for kind, z in (("slipping", 3), ("one_speed", 10)):
        for m, rec in bodies[kind]:
            b = solve_body_in_base([m])
            bias = _expected_x_bias(rec, SLIP)
            assert bias < -0.15, bias  # a slip of 3 mrad per m/s² at 6-12 m/s: more than 15 cm
            assert abs(b.x - BODY[0]) > z * b.sd_x, b.summary()
            assert b.x - BODY[0] == pytest.approx(bias, rel=0.25), (b.x - BODY[0], bias)


def test_with_the_slip_fitted_the_body_pose_and_the_slip_are_recovered(bodies):
    for m, _ in bodies["slipping"]:
        b = solve_body_in_base([m], slip=True)
        assert b.slip_identified and b.x_identified and b.y_identified, b.summary()
        for est, sd, truth in ((b.x, b.sd_x, BODY[0]), (b.y, b.sd_y, BODY[1]), (b.yaw, b.sd_yaw, BODY[2]), (b.slip, b.sd_slip, SLIP)):
            assert abs(est - truth) < 3 * sd, (b.summary(), truth)
        assert b.sd_x < 0.05 and b.sd_slip < 0.2 * SLIP, b.summary()  # a precision that says something
        assert "slip +" in b.summary()
    pooled = solve_body_in_base([m for m, _ in bodies["slipping"]], slip=True)
    assert abs(pooled.x - BODY[0]) < 3 * pooled.sd_x and abs(pooled.slip - SLIP) < 3 * pooled.sd_slip, pooled.summary()


def test_without_slip_the_slip_term_is_consistent_with_zero_and_the_body_unchanged(bodies):
    for m, _ in bodies["gripping"]:
        old, new = solve_body_in_base([m]), solve_body_in_base([m], slip=True)
        assert new.slip_identified and abs(new.slip) < 3 * new.sd_slip, new.summary()
        assert abs(new.x - old.x) < new.sd_x and abs(new.yaw - old.yaw) < new.sd_yaw, (old.summary(), new.summary())
        assert abs(new.y - old.y) < 1e-3 and new.scale == pytest.approx(old.scale, abs=1e-4)
        for b in (old, new):
            assert abs(b.x - BODY[0]) < 3 * b.sd_x and abs(b.yaw - BODY[2]) < 3 * b.sd_yaw, b.summary()


def test_turns_at_one_speed_leave_the_slip_undetermined_and_say_what_x_then_holds(bodies):
    """On turns all driven at one speed the slip's regressor is the yaw rate's: only x − c v² is fixed.
    The estimate is then the no-slip one, said so, and its x off by the slip's share (what it cannot tell)."""
    for m, rec in bodies["one_speed"]:
        old, new = solve_body_in_base([m]), solve_body_in_base([m], slip=True)
        assert not new.slip_identified and "slip not told from x" in new.summary()
        assert (new.x, new.y, new.yaw, new.sd_x) == (old.x, old.y, old.yaw, old.sd_x)
        assert new.x - BODY[0] == pytest.approx(_expected_x_bias(rec, SLIP), rel=0.25)


def _legs(rec: C.CarRecording, n: int = 60):
    """Noise-free legs of ``n`` odometry samples against the true motion of base_link, and their durations."""
    from jou_lib.core.geometry import se2, se2_inv

    o = rec.odom
    T = se2(o["x"].to_numpy(), o["y"].to_numpy(), yaw_from_quaternion(*(o[c].to_numpy() for c in ("qx", "qy", "qz", "qw"))))
    tb = rec.truth_at(o["stamp_ns"].to_numpy())
    TB = se2(tb[:, 0], tb[:, 1], tb[:, 2])
    starts = range(0, len(T) - n, n)
    return ([se2_inv(T[a]) @ T[a:a + n + 1] for a in starts], np.stack([se2_inv(TB[a]) @ TB[a + n] for a in starts]),
            np.full(len(starts), n / rec.odom_hz))  # fmt: skip


def test_the_bicycle_fit_recovers_the_slip_and_without_it_the_steering_is_biased(laps):
    """Noise-free legs of a slipping car: with the slip (B3) the fit finds every parameter (to the
    approximation of one speed per leg); without it the steering scale comes out wrong by percent."""
    parts = [_legs(r) for r in laps["slipping"]]
    T_odo = [T for part in parts for T in part[0]]
    bl = BicycleLegs(T_odo, np.concatenate([p[1] for p in parts]), L, duration_s=np.concatenate([p[2] for p in parts]))
    clusters = np.arange(len(bl)) % 5
    cal = fit_bicycle(bl, clusters)
    assert cal.free == (True, True, True, True)
    np.testing.assert_allclose(cal.correction.theta, [TRUTH[n] for n in PARAMETERS], atol=5e-5)
    assert abs(cal.correction.slip - SLIP) < 0.01 * SLIP
    without = fit_bicycle(bl, clusters, fit=PARAMETERS[:3])
    assert abs(without.correction.steering_scale - TRUTH["steering_scale"]) > 0.005, without.correction
    assert np.all(without.rms_after[:2] > 10 * cal.rms_after[:2])


def test_a_car_that_hardly_turns_at_speed_keeps_the_slip_at_zero_and_says_so():
    drive = C.CarDrive(((0.0, 0.0, 2.0), (1.5, 0.1 * F_NOM, 30.0), (1.5, -0.1 * F_NOM, 30.0), (0.0, 0.0, 2.0)))
    rec = C.record_car(drive, wheelbase=L, factor_true=F_TRUE, offset_true=O_TRUE, speed_scale_true=SIGMA, factor_nom=F_NOM, slip_true=SLIP)
    T_odo, T_ref, dur = _legs(rec, 50)
    cal = fit_bicycle(BicycleLegs(T_odo, T_ref, L, duration_s=dur), np.arange(len(T_odo)) % 3)
    assert cal.free[3] is False and cal.correction.slip == 0.0
    assert any("slip not determined" in n and "lateral acceleration" in n for n in cal.notes), cal.notes


@pytest.fixture(scope="module")
def slipping_bags(tmp_path_factory):
    """Five slipping laps as bags, the body stated (true) and the clock 0, and a setup with both auto."""
    tmp = tmp_path_factory.mktemp("slip")
    for k in range(5):
        _rec(k, seed=100).write(tmp / "bags" / f"lap_{k}.bag")
    doc = C.car_setup(L, F_NOM, 0.0, body=BODY)
    (tmp / "stated.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    doc["reference"].update(body_in_base="auto", clock_offset="auto")
    (tmp / "auto.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return tmp


def test_calibrate_finds_the_slip_and_the_steering_of_a_slipping_car(slipping_bags):
    tmp = slipping_bags
    code, summary, err = run(["calibrate", tmp / "stated.yaml", tmp / "bags", "--out", tmp / "out", "--jobs", "1"])
    assert code == 0, err
    doc = yaml.safe_load((tmp / "out" / "car_calibration.yaml").read_text())
    for name, truth in TRUTH.items():
        lo, hi = doc[name]["interval_95"]
        assert doc[name]["fitted"] and lo <= truth <= hi, (name, truth, lo, hi)
    lo, hi = doc["slip"]["interval_95"]
    assert hi - lo < 0.2 * SLIP and "slip" in summary and "mrad per m/s²" in summary
    assert "slip" not in doc["kinematics"] and any("slip" in t and "not written" in t for t in doc["limitations"])
    assert doc["wheelbase"] == {"value": L, "fitted": False, "why": doc["wheelbase"]["why"]}


def test_the_pipeline_rows_of_slipping_bags_give_the_body_with_its_slip(slipping_bags):
    """The body's rows as jou reads them from the bags (the clock estimated, :func:`jou_lib.pipeline.pose_tracks.body_motions`):
    with the slip the body is recovered; without, x is off by the slip's share."""
    from jou_lib.pipeline.pose_tracks import body_motions

    motions = list(body_motions(sorted((slipping_bags / "bags").glob("*.bag")), slipping_bags / "stated.yaml").values())
    b = solve_body_in_base(motions, slip=True)
    assert abs(b.x - BODY[0]) < 3 * b.sd_x and abs(b.yaw - BODY[2]) < 3 * b.sd_yaw and abs(b.slip - SLIP) < 3 * b.sd_slip, b.summary()
    old = solve_body_in_base(motions)
    assert old.x - BODY[0] < -0.1 and abs(old.x - BODY[0]) > 4 * old.sd_x, old.summary()


def test_with_the_clock_and_body_auto_a_slipping_car_passes_extract_stats_and_calibrate(slipping_bags, tmp_path):
    """No refusal with ``auto`` for the clock and the body on a slipping car; the steering's errors and
    the slip are found: the body's estimate fits the slip with the lever arm (a car-like setup), so its x
    does not take the slip up. (The speed scale, whose interval is a few 1e-5 wide, is checked to 0.02 %.)"""
    tmp = slipping_bags
    code, out, err = run(["calibrate", tmp / "auto.yaml", tmp / "bags", "--out", tmp_path / "out", "--jobs", "1"])
    assert code == 0, err
    doc = yaml.safe_load((tmp_path / "out" / "car_calibration.yaml").read_text())
    for name in PARAMETERS[1:]:
        lo, hi = doc[name]["interval_95"]
        assert lo <= TRUTH[name] <= hi, (name, TRUTH[name], lo, hi)
    assert doc["speed_scale"]["value"] == pytest.approx(SIGMA, rel=2e-4)
    code, _, err = run(["extract", tmp / "bags", "--setup", tmp / "auto.yaml", "--out", tmp_path / "LEGS.csv", "--jobs", "1"])
    assert code == 0, err
    assert "mrad per m/s² fitted with it" in err  # the alignment's note gives the body's slip
    code, _, err = run(["stats", tmp_path / "LEGS.csv", "--out", tmp_path / "STATS.csv"])
    assert code == 0, err


def _point_run(rec: C.CarRecording, span_m: float = 20.0):
    """A recording as :func:`jou_lib.pipeline.point_offset.solve_point_in_base` takes it: the odometry,
    the reference's point (its position only) and windows of ``span_m`` of path (as the alignment cuts them)."""
    o, P = rec.odom, rec.pose
    pose = np.column_stack([o.x, o.y, np.unwrap(yaw_from_quaternion(o.qx, o.qy, o.qz, o.qw))])
    xy, t = np.column_stack([P.x, P.y]), P.stamp_ns.to_numpy()
    path = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return o.stamp_ns.to_numpy(), pose, t, xy, np.floor(path / span_m).astype(np.int64)


@pytest.fixture(scope="module")
def point_laps():
    """Three laps per kind of a car whose steering is right (the point's fit takes the odometry's shape
    error as a distance scale, a turning gain and a drift), the reference a point 1.2 m ahead, 0.3 m left."""
    def rec(k, slip):
        return C.record_car(C.lap(k=k, spread=0.3), wheelbase=L, factor_true=F_NOM, offset_true=0.0, speed_scale_true=SIGMA,
                            factor_nom=F_NOM, jitter_m=0.02, body=(BODY[0], BODY[1], 0.0), seed=k, slip_true=slip)  # fmt: skip

    return {slip: [_point_run(rec(k, slip)) for k in range(3)] for slip in (0.0, SLIP)}


def test_a_position_reference_point_takes_up_the_slip_without_the_slip_term_and_not_with_it(point_laps):
    from jou_lib.pipeline.point_offset import solve_point_in_base

    old, new = solve_point_in_base(point_laps[SLIP]), solve_point_in_base(point_laps[SLIP], slip=True)
    assert old.x - BODY[0] < -0.15 and abs(old.x - BODY[0]) > 5 * old.sd_x, old
    assert abs(new.x - BODY[0]) < 3 * new.sd_x and abs(new.y - BODY[1]) < 3 * new.sd_y, new
    assert abs(new.slip - SLIP) < 3 * new.sd_slip and new.sd_slip < 0.3 * SLIP, new
    grip = solve_point_in_base(point_laps[0.0], slip=True)
    assert abs(grip.slip) < 3 * grip.sd_slip and abs(grip.x - BODY[0]) < 3 * grip.sd_x, grip
    assert solve_point_in_base(point_laps[0.0]).slip == 0.0
