"""Tests of jou_lib.simulate.sensors: the bags of experiment 1 (thesis §6.2).

The result the thesis reports must come out of the simulated data: the encoder odometry keeps
distance, not heading; the integrated IMU keeps heading, not position; the EKF-fused odometry
keeps both (small end-pose error in a loop back to the start pose); the IMU's acceleration means
(eq. 6.1) are ``ax = 0.0693``, ``ay = 0.0565 m/s²``. The oracle is the true path written beside
each bag, read back from the files.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import yaml

from jou_lib.core import ekf
from jou_lib.io.bags import read_topics
from jou_lib.simulate import sensors
from jou_lib.io.setup import default_setup

JACKAL = default_setup()  # the thesis's Jackal, data/setups/jackal_thesis.yaml


TOPICS = [JACKAL.topics.odom_raw, JACKAL.topics.odom_filtered, JACKAL.topics.imu, JACKAL.topics.cmd_vel]


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("sensors")
    paths = sensors.simulate_sensors(out, seed=0)
    runs = {}
    for label, n in sensors.RUNS.items():
        tables = read_topics(paths[f"bag_{label}"], TOPICS)
        truth = pd.read_csv(paths[f"truth_{label}"])
        runs[n] = (tables, truth)
    return out, paths, runs


def _end_errors(df: pd.DataFrame, truth: pd.DataFrame) -> tuple[float, float]:
    """End-position (m) and end-heading (deg) error against the true end pose."""
    yaw = ekf.unwrap_yaw(df)
    pos = math.hypot(df["x"].iloc[-1] - truth["x"].iloc[-1], df["y"].iloc[-1] - truth["y"].iloc[-1])
    return pos, math.degrees(yaw[-1] - yaw[0] - (truth["theta"].iloc[-1] - truth["theta"].iloc[0]))


def test_files_and_topics(written):
    out, paths, runs = written
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["sensors_1loop.bag", "sensors_5loops.bag", "truth_sensors_1loop.csv", "truth_sensors_5loops.csv",
         "sensors_params.yaml"]
    )  # nothing temporary left behind
    for n, (tables, truth) in runs.items():
        dur = (truth["stamp_ns"].iloc[-1] - truth["stamp_ns"].iloc[0]) * 1e-9
        for topic, hz in [(JACKAL.topics.odom_raw, 50), (JACKAL.topics.odom_filtered, 50), (JACKAL.topics.imu, 76),
                          (JACKAL.topics.cmd_vel, 20)]:
            assert len(tables[topic]) / dur == pytest.approx(hz, rel=0.02), topic
        assert list(truth.columns) == ["stamp_ns", "t", "x", "y", "theta", "s", "v", "w"]
        assert np.all(np.diff(tables[JACKAL.topics.imu]["stamp_ns"]) > 0)
    params = yaml.safe_load(paths["params"].read_text())
    assert set(params) == {"1loop", "5loops"}
    assert params["1loop"]["imu_roll_rad"] == params["5loops"]["imu_roll_rad"]  # one robot, one tilt


def test_truth_is_a_closed_loop_in_a_lecture_hall(written):
    _, _, runs = written
    for n, (_, truth) in runs.items():
        assert abs(truth["x"].iloc[-1]) < 1e-6 and abs(truth["y"].iloc[-1]) < 1e-6
        assert truth["theta"].iloc[-1] == pytest.approx(2 * math.pi * n, abs=1e-3)
        assert np.ptp(truth["x"]) < 10.0 and np.ptp(truth["y"]) < 7.0
        assert truth["s"].iloc[-1] == pytest.approx(24.0 * n, rel=0.05)
        assert truth["v"].iloc[0] == 0.0 and truth["v"].iloc[-1] == 0.0


def test_encoders_keep_distance_not_heading(written):
    _, _, runs = written
    for n, (tables, truth) in runs.items():
        odom = tables[JACKAL.topics.odom_raw]
        length = np.sum(np.hypot(np.diff(odom["x"]), np.diff(odom["y"])))
        assert length == pytest.approx(truth["s"].iloc[-1], rel=0.01)
        pos, head = _end_errors(odom, truth)
        assert abs(head) > 15.0 * n  # ≈ 7 % of 360° per loop
        assert pos > 0.5


def test_integrated_imu_keeps_heading_not_position(written):
    _, _, runs = written
    for n, (tables, truth) in runs.items():
        imu, odom = tables[JACKAL.topics.imu], tables[JACKAL.topics.odom_raw]
        bias, _ = ekf.estimate_gyro_bias(imu, odom)
        ii = ekf.integrate_imu(imu, gyro_bias=bias)
        head = math.degrees(ii["theta"].iloc[-1] - truth["theta"].iloc[-1])
        assert abs(head) < 1.5 * n
        assert math.hypot(ii["x"].iloc[-1], ii["y"].iloc[-1]) > 5.0  # biased accelerations run away
        nolat = ekf.integrate_imu(imu, remove_lateral_velocity=True, gyro_bias=bias)
        assert math.hypot(nolat["x"].iloc[-1], nolat["y"].iloc[-1]) > 1.0


def test_ekf_keeps_both(written):
    _, _, runs = written
    for n, (tables, truth) in runs.items():
        f = tables[JACKAL.topics.odom_filtered]
        pos, head = _end_errors(f, truth)
        assert pos < 0.06 + 0.04 * n  # m (seed 0: 0.016 m, 0.029 m)
        assert abs(head) < 0.6 + 0.6 * n  # deg (seed 0: 0.23°, 0.96°): the residual gyro bias
        pos_enc, head_enc = _end_errors(tables[JACKAL.topics.odom_raw], truth)
        assert pos < pos_enc / 10 and abs(head) < abs(head_enc) / 10
        # along the whole path, not only at its end
        xy = np.interp(f["stamp_ns"], truth["stamp_ns"], truth["x"]), np.interp(f["stamp_ns"], truth["stamp_ns"], truth["y"])
        assert np.max(np.hypot(f["x"] - xy[0], f["y"] - xy[1])) < 0.10 + 0.04 * n


def test_filtered_is_the_ekf_of_the_recorded_sensors(written):
    _, _, runs = written
    tables, _ = runs[1]
    f = ekf.fuse_odometry(tables[JACKAL.topics.odom_raw], tables[JACKAL.topics.imu], initial_pose="zero")
    rec = tables[JACKAL.topics.odom_filtered]
    assert np.abs(f["x"].to_numpy() - rec["x"].to_numpy()).max() < 1e-9
    assert np.abs(ekf.unwrap_yaw(f) - ekf.unwrap_yaw(rec)).max() < 1e-9
    # the IMU works: the thesis's rule (§7) tells filtered from raw by ≥ 0.1 mm after a few cm
    raw = tables[JACKAL.topics.odom_raw]
    assert np.max(np.hypot(rec["x"] - raw["x"], rec["y"] - raw["y"])) > 1e-4


def test_imu_acceleration_means_are_the_thesis(written):
    _, _, runs = written
    ax, ay = ekf.imu_acceleration_means(runs[1][0][JACKAL.topics.imu])
    assert ax == pytest.approx(0.0693, abs=0.002)
    assert ay == pytest.approx(0.0565, abs=0.002)
    ax5, ay5 = ekf.imu_acceleration_means(runs[5][0][JACKAL.topics.imu])
    # same tilt; the centripetal part of ay grows with the share of time spent turning
    assert ax5 == pytest.approx(0.0693, abs=0.005)
    assert ay5 == pytest.approx(0.0565, abs=0.012)


def test_cmd_vel_veers_left(written):
    _, _, runs = written
    tables, truth = runs[1]
    cmd = tables[JACKAL.topics.cmd_vel]
    moving = cmd["vx"] > 0.3
    w_true = np.interp(cmd["stamp_ns"], truth["stamp_ns"], truth["w"])
    assert np.mean(w_true[moving] - cmd["wz"][moving]) > 0  # the robot turns more left than commanded


def test_deterministic_per_seed():
    a = sensors.simulate_run(1, seed=4)
    b = sensors.simulate_run(1, seed=4)
    c = sensors.simulate_run(1, seed=5)
    for k in ("odom", "imu", "filtered", "cmd_vel", "truth"):
        pd.testing.assert_frame_equal(a[k], b[k])
    assert not np.allclose(a["truth"]["x"].to_numpy()[:1000], c["truth"]["x"].to_numpy()[:1000])
