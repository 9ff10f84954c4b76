"""``jou import steering`` (issue 33): a car's speed and steering readings into odometry through the
bicycle model of the setup's kinematics.

The oracle is :mod:`synth_car`: the readings a simulated car logs, its own odometry (integrated from
the same readings on a 1 ms grid, independently of jou's arcs) and its true trajectory. An import with
the nominal kinematics gives the car's odometry; one with the true kinematics the true trajectory; and
one with the kinematics ``jou calibrate`` corrected from an import with the nominal ones gives the
true trajectory too — the loop a user runs.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).parent))

import synth_car as C  # noqa: E402
from _cli import one_error, run  # noqa: E402

from jou_lib.core.geometry import yaw_from_quaternion  # noqa: E402
from jou_lib.io.bags import read_topic  # noqa: E402
from jou_lib.io.formats.tum import write_tum  # noqa: E402

L, F_NOM, F_TRUE, O_TRUE, SIGMA = 2.7, 16.0, 17.0, 0.01, 1.03
REF_TOPIC = "/reference/pose"


def _rec(k: int = 0, **kw) -> C.CarRecording:
    return C.record_car(C.lap(k=k), wheelbase=L, factor_true=F_TRUE, offset_true=O_TRUE, speed_scale_true=SIGMA, factor_nom=F_NOM, **kw)


def _setup(path: Path, **kin) -> Path:
    doc = C.car_setup(L, F_NOM, 0.0)
    doc["reference"]["topic"] = REF_TOPIC
    doc["kinematics"].update(kin)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _odometry(bag: Path) -> tuple[np.ndarray, np.ndarray]:
    df = read_topic(bag, C.ODOM_TOPIC)
    yaw = np.unwrap(yaw_from_quaternion(*(df[c].to_numpy() for c in ("qx", "qy", "qz", "qw"))))
    return df["stamp_ns"].to_numpy(np.int64), np.column_stack([df["x"], df["y"], yaw])


def _path_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """The largest position (m) and heading (rad) difference of two tracks from one start."""
    return float(np.max(np.hypot(*(a[:, :2] - b[:, :2]).T))), float(np.max(np.abs(a[:, 2] - b[:, 2])))


def test_the_nominal_and_the_true_kinematics_give_the_cars_odometry_and_its_true_path(tmp_path):
    rec = _rec()
    csv = rec.write_csv(tmp_path / "readings.csv")
    for kin, want, name in (({}, rec.odo, "nominal"), ({"steering_factor": F_TRUE, "steering_offset": O_TRUE, "speed_scale": SIGMA},
                                                       rec.base, "true")):  # fmt: skip
        setup = _setup(tmp_path / f"{name}.yaml", **kin)
        code, out, err = run(["import", "steering", csv, "--setup", setup, "--out", tmp_path / f"{name}.bag"])
        assert code == 0, err
        t, pose = _odometry(tmp_path / f"{name}.bag")
        truth = np.column_stack([np.interp((t - C.T0) / 1e9, rec.t, want[:, k]) for k in range(3)])
        dpos, dyaw = _path_error(pose, truth)
        # a 580 m lap: the 20 ms trapezoid's arcs against the 1 ms grid differ by millimetres
        assert dpos < 0.01 and dyaw < 1e-4, (name, dpos, dyaw)
    # the nominal path is far from the true one: the test could fail
    assert _path_error(rec.odo, rec.base)[0] > 50


def test_a_reimport_with_the_calibrated_kinematics_gives_the_true_path(tmp_path):
    """Import with the nominal kinematics and a TUM reference, calibrate, paste the corrected
    kinematics into the setup, import again: the odometry is the true trajectory."""
    setup = _setup(tmp_path / "car.yaml")
    recs = [_rec(k, jitter_m=0.02, jitter_rad=0.002, seed=k) for k in range(4)]
    for k, rec in enumerate(recs):
        csv = rec.write_csv(tmp_path / f"lap_{k}.csv")
        pose = rec.pose
        yaw = yaw_from_quaternion(*(pose[c].to_numpy() for c in ("qx", "qy", "qz", "qw")))
        write_tum(tmp_path / f"lap_{k}.tum", pose["stamp_ns"].to_numpy(), np.column_stack([pose["x"], pose["y"], yaw]))
        code, _, err = run(["import", "steering", csv, "--setup", setup, "--reference", f"tum:{tmp_path / f'lap_{k}.tum'}",
                            "--out", tmp_path / "bags" / f"lap_{k}.bag"])  # fmt: skip
        assert code == 0, err
    code, _, err = run(["calibrate", setup, tmp_path / "bags", "--out", tmp_path / "cal", "--jobs", "1"])
    assert code == 0, err
    doc = yaml.safe_load(setup.read_text())
    doc["kinematics"] = yaml.safe_load((tmp_path / "cal" / "car_calibration.yaml").read_text())["kinematics"]
    (tmp_path / "corrected.yaml").write_text(yaml.safe_dump(doc))
    code, _, err = run(["import", "steering", tmp_path / "lap_0.csv", "--setup", tmp_path / "corrected.yaml",
                        "--out", tmp_path / "again.bag"])  # fmt: skip
    assert code == 0, err
    t, pose = _odometry(tmp_path / "again.bag")
    truth = recs[0].truth_at(t)
    dpos, dyaw = _path_error(pose, truth)
    # within the calibration's own uncertainty (a standard error of ~1e-4 of the speed scale is ~6 cm on the 580 m lap);
    # the nominal kinematics are ~320 m and 2 rad off
    assert dpos < 0.2 and dyaw < 1.5e-3, (dpos, dyaw)
    nominal = _odometry(tmp_path / "bags" / "lap_0.bag")[1]
    assert _path_error(nominal, truth)[0] > 50 * dpos


@pytest.mark.parametrize("text, key, what", [
    ("time,speed\n0,1\n1,1\n", "readings.csv:1", "steering"),
    ("time,speed,steering\n0,1,0\n1,x,0\n", "readings.csv:3", "speed is not a number"),
    ("time,speed,steering\n0,1,0\n", "readings.csv", "at least 2"),
])  # fmt: skip
def test_a_bad_readings_file_is_one_line_naming_it(tmp_path, text, key, what):
    (tmp_path / "readings.csv").write_text(text)
    code, _, err = run(["import", "steering", tmp_path / "readings.csv", "--setup", _setup(tmp_path / "car.yaml"), "--time-unit", "s",
                        "--out", tmp_path / "out.bag"])  # fmt: skip
    one_error(code, err, key, what)
    assert not (tmp_path / "out.bag").exists()


def test_a_setup_without_a_cars_kinematics_is_refused(tmp_path):
    doc = C.car_setup(L, F_NOM)
    del doc["kinematics"]
    (tmp_path / "diff.yaml").write_text(yaml.safe_dump(doc))
    _rec().write_csv(tmp_path / "readings.csv")
    code, _, err = run(["import", "steering", tmp_path / "readings.csv", "--setup", tmp_path / "diff.yaml", "--out", tmp_path / "o.bag"])
    one_error(code, err, "diff.yaml: kinematics", "car-like")
    assert not (tmp_path / "o.bag").exists()


def test_a_steering_in_degrees_read_as_radians_is_refused(tmp_path):
    rec = _rec()
    r = rec.readings()
    r["steering"] = np.degrees(r["steering"])
    r.to_csv(tmp_path / "readings.csv", index=False)
    code, _, err = run(["import", "steering", tmp_path / "readings.csv", "--setup", _setup(tmp_path / "car.yaml"), "--out", tmp_path / "o.bag"])
    one_error(code, err, "readings.csv", "road-wheel angle of 60°")
    code, _, err = run(["import", "steering", tmp_path / "readings.csv", "--setup", tmp_path / "car.yaml", "--steering-unit", "deg",
                        "--out", tmp_path / "o.bag"])  # fmt: skip
    assert code == 0, err


def test_a_bags_ackermann_topic_gives_the_odometry_of_the_same_readings_and_keeps_the_reference(tmp_path):
    """The readings as ackermann_msgs/AckermannDriveStamped (float32) in a bag with the reference: the odometry
    is the CSV's (to float32's rounding) and the setup's reference topic is copied."""
    rec = _rec(jitter_m=0.02, jitter_rad=0.002)
    kin = {"steering_factor": F_TRUE, "steering_offset": O_TRUE, "speed_scale": SIGMA}
    doc = C.car_setup(L, F_TRUE, O_TRUE, speed_scale=SIGMA)
    (tmp_path / "true.yaml").write_text(yaml.safe_dump(doc))
    code, _, err = run(["import", "steering", rec.write_ackermann_bag(tmp_path / "drive.bag"), "--setup", tmp_path / "true.yaml",
                        "--out", tmp_path / "out.bag"])  # fmt: skip
    assert code == 0, err
    code, _, err = run(["import", "steering", rec.write_csv(tmp_path / "r.csv"), "--setup", _setup(tmp_path / "csv.yaml", **kin),
                        "--out", tmp_path / "csv.bag"])  # fmt: skip
    assert code == 0, err
    t, pose = _odometry(tmp_path / "out.bag")
    t2, pose2 = _odometry(tmp_path / "csv.bag")
    assert np.array_equal(t, t2)
    assert _path_error(pose, pose2)[0] < 1e-3  # float32 speeds: ~6e-8 of the 580 m
    assert _path_error(pose, rec.truth_at(t))[0] < 0.01
    ref = read_topic(tmp_path / "out.bag", C.POSE_TOPIC)
    np.testing.assert_array_equal(ref["x"].to_numpy(), rec.pose["x"].to_numpy())
    code, _, err = run(["import", "steering", tmp_path / "drive.bag", "--setup", tmp_path / "true.yaml", "--topic", "/nope",
                        "--out", tmp_path / "o.bag"])  # fmt: skip
    one_error(code, err, "drive.bag: /nope", "no such topic", "/vehicle/drive")


def test_a_two_number_stamped_topic_is_read_through_its_fields(tmp_path):
    """A CAN bridge's speed and steering in a geometry_msgs/TwistStamped (linear.x, angular.z): with
    ``--fields vx wz`` the odometry of the same readings; without, one line asking for them."""
    import pandas as pd

    from jou_lib.io.bags import write_bag

    rec = _rec()
    r = rec.readings()
    ns = C.T0 + np.round((r["time"].to_numpy() - C.T0 / 1e9) * 1e9).astype(np.int64)
    z = np.zeros(len(r))
    tw = pd.DataFrame({"stamp_ns": ns, "vx": r["speed"], "vy": z, "vz": z, "wx": z, "wy": z, "wz": r["steering"]})
    write_bag(tmp_path / "can.bag", {"/can/speed_steer": ("geometry_msgs/msg/TwistStamped", tw)})
    setup = _setup(tmp_path / "car.yaml")
    code, _, err = run(["import", "steering", tmp_path / "can.bag", "--setup", setup, "--topic", "/can/speed_steer",
                        "--out", tmp_path / "o.bag"])  # fmt: skip
    one_error(code, err, "can.bag: /can/speed_steer", "--fields SPEED STEERING")
    code, _, err = run(["import", "steering", tmp_path / "can.bag", "--setup", setup, "--topic", "/can/speed_steer", "--fields", "vx", "w",
                        "--out", tmp_path / "o.bag"])  # fmt: skip
    one_error(code, err, "can.bag: /can/speed_steer", "no column(s) w")
    code, _, err = run(["import", "steering", tmp_path / "can.bag", "--setup", setup, "--topic", "/can/speed_steer", "--fields", "vx", "wz",
                        "--out", tmp_path / "o.bag"])  # fmt: skip
    assert code == 0, err
    t, pose = _odometry(tmp_path / "o.bag")
    assert _path_error(pose, np.column_stack([np.interp((t - C.T0) / 1e9, rec.t, rec.odo[:, k]) for k in range(3)]))[0] < 0.01
