"""jou_lib.importers (Kobuki, navX, Vicon, PHIL TurtleBot trials, Plaza mower) and jou_lib.pipeline.body_offset.

Oracles: closed forms of differential-drive motion, scipy's rotations, synthetic logs written in
the native formats from a known motion with known clock offsets and a known body offset, and the
facts the data's README documents for the real trial 0 and the Plaza files.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from jou_lib.io.bags import list_topics, read_topics
from jou_lib.pipeline.body_offset import estimate_body_in_base
from jou_lib.cli import main
from jou_lib.errors import JouError
from jou_lib.core.geometry import wrap_angle, yaw_from_quaternion
from jou_lib.importers.arcs import integrate_arcs
from jou_lib.importers.kobuki import (
    fresh_readings,
    read_kobuki_csv,
    unwrap_ticks,
    wheel_increments,
    wheel_odometry,
)
from jou_lib.importers.navx import read_navx_csv
from jou_lib.importers.plaza import find_glitches, import_plaza, read_plaza_mat
from jou_lib.importers.turtlebot import import_turtlebot
from jou_lib.importers.vicon import planar_pose, read_vicon_csv, vicon_helical

ROOT = Path(__file__).resolve().parents[1]
PHIL = ROOT / "data" / "real" / "phil_turtlebot2_vicon"
PLAZA = ROOT / "data" / "real" / "plaza_lawnmower_rtk"
NS = 1_000_000_000
M_PER_TICK = 2 * math.pi * 0.035 / 2578.33  # the Kobuki driver's constants, written out here
TRACK = 0.23


# ---------------------------------------------------------------------------------------------
# Kobuki ticks
# ---------------------------------------------------------------------------------------------


def test_ticks_wrapping_forward_and_backward_give_the_unwrapped_odometry():
    n = 200
    t = np.arange(n) * 24_000_000 + 1_521_299_413 * NS
    left_true = 65_300 + 7 * np.arange(n)  # crosses 65535 -> 0 forward
    right_true = 250 - 5 * np.arange(n)  # crosses 0 -> 65535 backward
    left_raw, right_raw = left_true % 65536, right_true % 65536
    assert left_raw.min() < 100 and right_raw.max() > 65_000  # the log really wraps both ways
    np.testing.assert_array_equal(unwrap_ticks(left_raw) - left_raw[0], left_true - left_true[0])
    np.testing.assert_array_equal(unwrap_ticks(right_raw) - right_raw[0], right_true - right_true[0])
    a = wheel_odometry(t, left_raw, right_raw)
    b = wheel_odometry(t, left_true, right_true)  # never wraps (ints beyond uint16)
    for c in ("x", "y", "qz", "qw", "vx", "wz"):
        np.testing.assert_allclose(a[c], b[c], rtol=0, atol=1e-12)


def test_straight_line_closed_form():
    k, n = 40, 100  # ticks per step on both wheels
    ticks = 1000 + k * np.arange(n + 1)
    pose = integrate_arcs(*wheel_increments(ticks, ticks))
    np.testing.assert_allclose(pose[-1], [n * k * M_PER_TICK, 0.0, 0.0], atol=1e-12)


def test_pure_rotation_closed_form():
    k, n = 30, 100  # left backward, right forward: a turn on the spot, counter-clockwise
    left = 5000 - k * np.arange(n + 1)
    right = 5000 + k * np.arange(n + 1)
    pose = integrate_arcs(*wheel_increments(left, right))
    np.testing.assert_allclose(pose[:, :2], 0.0, atol=1e-12)
    assert pose[-1, 2] == pytest.approx(n * 2 * k * M_PER_TICK / TRACK, rel=1e-12)


def test_arc_closed_form():
    a, b, n = 20, 50, 300  # constant wheel speeds: a circle of radius R about (0, R)
    left = a * np.arange(n + 1)
    right = b * np.arange(n + 1)
    pose = integrate_arcs(*wheel_increments(left, right))
    R = TRACK / 2 * (b + a) / (b - a)
    theta = n * (b - a) * M_PER_TICK / TRACK
    assert theta > math.pi  # more than half a circle
    np.testing.assert_allclose(pose[-1], [R * math.sin(theta), R * (1 - math.cos(theta)), theta], atol=1e-9)
    # every intermediate pose lies on the circle
    np.testing.assert_allclose(np.hypot(pose[:, 0], pose[:, 1] - R), R, atol=1e-9)


def test_repeated_readings_are_dropped_but_stops_are_kept():
    t = np.arange(12) * 24_000_000
    #            moving (repeats)      | stop (≥ 0.25 s)              | moving
    left = np.array([0, 10, 10, 20, 20, 30, 30, 30, 30, 30, 30, 40]) + 100
    right = left + 5
    keep = fresh_readings(t, left, right)
    # rows 2 and 4 repeat a reading for 24 ms; rows 5-10 are one reading for 144 ms ... + the next new one at row 11
    # (row 5 first appears at 120 ms, the next new reading at 264 ms: 144 ms < 0.25 s is still a repeat)
    np.testing.assert_array_equal(keep, [1, 1, 0, 1, 0, 1, 0, 0, 0, 0, 0, 1])
    long_t = np.arange(12) * 60_000_000  # the same readings 60 ms apart: rows 5-10 last 360 ms, a stop
    np.testing.assert_array_equal(fresh_readings(long_t, left, right), [1, 1, 0, 1, 0, 1, 1, 1, 1, 1, 1, 1])


# ---------------------------------------------------------------------------------------------
# Vicon helical angles
# ---------------------------------------------------------------------------------------------


def _write_vicon(path: Path, frames, helical, pos_mm, objects=("phil_tag_0", "phil_turtlebot"), occluded=()):
    """A Vicon 'Objects' export: a static tag, then the robot (written as Vicon does)."""
    names = ",," + ",".join(f"Global Angle {o}:{o},,,,," for o in objects)
    cols = "Frame,Sub Frame," + ",".join(["RX,RY,RZ,TX,TY,TZ"] * len(objects))
    units = ",," + ",".join(["rad,rad,rad,mm,mm,mm"] * len(objects))
    rows = []
    for i, f in enumerate(frames):
        tag = "0.001,-0.002,0.003,921.278,-1222.24,244.612"
        if i in occluded:
            robot = ",,,,,"
        else:
            robot = ",".join(repr(float(v)) for v in (*helical[i], *pos_mm[i]))
        cells = [tag] * (len(objects) - 1) + [robot] if objects[-1] == "phil_turtlebot" else [tag] * len(objects)
        rows.append(f"{f},0," + ",".join(cells))
    path.write_text("\n".join(["Objects", "100", names, cols, units, *rows, "", "Trajectories"]) + "\n")


def test_helical_angles_round_trip_including_angles_beyond_pi(tmp_path):
    # a robot turning twice round with a small wobble: yaw 0 -> 4π, roll/pitch ≤ 2°
    n = 800
    yaw = np.linspace(0.0, 4 * math.pi, n)
    tilt = np.radians(2.0) * np.c_[np.sin(3 * yaw), np.cos(2 * yaw)]
    truth = Rotation.from_euler("ZYX", np.c_[yaw, tilt])
    helical = vicon_helical(truth)
    mags = np.linalg.norm(helical, axis=1)
    assert mags.max() > 6.0 and np.any((mags > math.pi) & (mags < 2 * math.pi))  # beyond π, as Vicon writes
    assert np.max(np.linalg.norm(np.diff(helical, axis=0), axis=1)[mags[1:] < 5.5]) < 0.1  # continuous away from 2π
    pos = np.c_[1000 * np.cos(yaw), 1000 * np.sin(yaw), np.full(n, 450.0)]
    f = tmp_path / "mocap_export.csv"
    _write_vicon(f, np.arange(1, n + 1), helical, pos, occluded={5})
    df = read_vicon_csv(f, "phil_turtlebot")
    assert df.attrs["occluded"] == 1 and len(df) == n - 1 and df.attrs["rate_hz"] == 100.0
    keep = np.delete(np.arange(n), 5)
    back = Rotation.from_rotvec(df[["rx", "ry", "rz"]].to_numpy(copy=True))
    assert np.max((back.inv() * truth[keep]).magnitude()) < 1e-9
    pp = planar_pose(df[["rx", "ry", "rz"]].to_numpy(), df[["tx", "ty", "tz"]].to_numpy())
    # the heading of the body's x axis on the floor: the ZYX yaw, wrapped
    np.testing.assert_allclose(wrap_angle(pp[:, 2] - yaw[keep]), 0.0, atol=1e-9)
    np.testing.assert_allclose(pp[:, :2], pos[keep, :2] / 1000, atol=1e-12)


def test_a_pure_yaw_helical_vector_is_its_angle():
    a = np.linspace(-6.2, 6.2, 101)
    pp = planar_pose(np.c_[np.zeros_like(a), np.zeros_like(a), a], np.zeros((len(a), 3)))
    np.testing.assert_allclose(pp[:, 2], wrap_angle(a), atol=1e-12)


def test_missing_object_names_the_objects_present(tmp_path):
    f = tmp_path / "mocap_export.csv"
    _write_vicon(f, [1, 2], np.zeros((2, 3)), np.zeros((2, 3)), objects=("phil_tag_0", "phil_tag_4"))
    with pytest.raises(JouError, match=r"object 'phil_turtlebot' not in the export \(objects: phil_tag_0, phil_tag_4\)") as ei:
        read_vicon_csv(f, "phil_turtlebot")
    assert ei.value.where == str(f)


def test_malformed_mocap_row_names_the_line(tmp_path):
    f = tmp_path / "mocap_export.csv"
    _write_vicon(f, [1, 2, 3], np.zeros((3, 3)), np.zeros((3, 3)))
    lines = f.read_text().splitlines()
    lines[6] = lines[6].replace("0.0,0.0,0.0,0.0", "0.0,abc,0.0,0.0", 1)
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(JouError, match="is not a number") as ei:
        read_vicon_csv(f, "phil_turtlebot")
    assert ei.value.where == f"{f}:7"


# ---------------------------------------------------------------------------------------------
# a synthetic PHIL trial: known motion, known clock offsets, known body offset
# ---------------------------------------------------------------------------------------------

KOBUKI_T0 = 1_521_299_413.993  # Unix time of the Kobuki log's first row (s)
FPGA_EPOCH = 1_521_299_150.7268  # Unix time at which the FPGA clock reads 0 (s): the navX offset
MOCAP_DELAY = -0.1737  # true time of mocap frame 1 minus the first Kobuki stamp (s)
BODY = (-0.012, 0.025, math.radians(-104.0))  # the Vicon body in base_link: x, y (m), yaw (rad)


def _truth_motion(T: float = 44.0, dt: float = 1e-3):
    """A differential-drive motion with straights, turns on the spot and arcs, smoothed (≈ 0.3 s)."""
    t = np.arange(0.0, T, dt)
    segments = [  # (duration s, v m/s, w rad/s)
        (3, 0, 0), (5, 0.2, 0), (4, 0, 0.7), (6, 0.2, 0.3), (1, 0, 0), (4, -0.15, 0),
        (4, 0, -0.6), (6, 0.25, -0.4), (3, 0.1, 0.5), (8, 0, 0),
    ]  # fmt: skip
    v = np.zeros_like(t)
    w = np.zeros_like(t)
    t0 = 0.0
    for d, vv, ww in segments:
        sel = (t >= t0) & (t < t0 + d)
        v[sel], w[sel] = vv, ww
        t0 += d
    k = np.hanning(301)
    k /= k.sum()
    v, w = np.convolve(v, k, mode="same"), np.convolve(w, k, mode="same")
    th = np.cumsum(w) * dt
    x = np.cumsum(v * np.cos(th)) * dt
    y = np.cumsum(v * np.sin(th)) * dt
    left = np.cumsum(v - w * TRACK / 2) * dt
    right = np.cumsum(v + w * TRACK / 2) * dt
    return t, x, y, th, w, left, right


def _write_trial(folder: Path, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True)
    t, x, y, th, w, left, right = _truth_motion()
    # Kobuki: new encoder readings every 48 ms (± 1 ms), each logged twice by a host polling every
    # 24 ms; the first row of a reading is stamped at the reading's time (no latency, so that the
    # clock offsets below are the oracle's exactly)
    reading_t = np.arange(0.0, 43.0, 0.048) + rng.normal(0, 0.001, 896)
    tk = np.sort(np.concatenate([reading_t, reading_t + 0.024]))
    reading_t = np.sort(np.concatenate([reading_t, reading_t]))  # the reading each row shows
    L = 65_400 + np.floor(np.interp(reading_t, t, left) / M_PER_TICK).astype(np.int64)
    R = 300 + np.floor(np.interp(reading_t, t, right) / M_PER_TICK).astype(np.int64)
    unix = KOBUKI_T0 + tk
    sec = np.floor(unix).astype(np.int64)
    nsec = np.rint((unix - sec) * 1e9).astype(np.int64)
    rows = [f"{a % 65536},{b % 65536},{s},{n}" for a, b, s, n in zip(L, R, sec, nsec, strict=True)]
    (folder / "kobuki_data_03_17_11-10-13.csv").write_text("left_ticks,right_ticks,time_s,time_ns\n" + "\n".join(rows) + "\n")
    # navX at 50 Hz on the FPGA clock: gyro deg/s with a bias and noise, accel in g, yaw compass
    tn = np.arange(0.0, 43.0, 0.02) + 0.003
    gz = np.degrees(np.interp(tn, t, w)) + 0.01 + rng.normal(0, 0.06, len(tn))
    fpga = KOBUKI_T0 + tn - FPGA_EPOCH
    yawc = -np.degrees(np.angle(np.exp(1j * np.interp(tn, t, th))))
    head = "raw_accel_x,raw_accel_y,raw_accel_z,raw_gyro_x,raw_gyro_y,raw_gyro_z,world_accel_x,world_accel_y,yaw,x,y,z,left_encoder_rate,right_encoder_rate,left_motor,right_motor,temp,fpga time,navx time"
    rows = [
        f"0.001,-0.002,1.01,0,0,{g:.6g},0,0,{yc:.4g},0,0,0,0,0,0,0,39.5,{f:.3f},{int(round(f * 1000)) + 1231586}"
        for g, yc, f in zip(gz, yawc, fpga, strict=True)
    ]
    (folder / "rio-data-263.255.csv").write_text(head + "\n" + "\n".join(rows) + "\n")
    # Vicon at 100 Hz: the body, in a world frame rotated and shifted against the odometry's
    n = 4300
    tm = KOBUKI_T0 + MOCAP_DELAY + np.arange(n) / 100.0 - KOBUKI_T0  # truth time of each frame
    bx, by, phi = BODY
    W = 2.74  # world frame: the robot starts at yaw 2.74 rad
    xb = np.interp(tm, t, x) + np.cos(np.interp(tm, t, th)) * bx - np.sin(np.interp(tm, t, th)) * by
    yb = np.interp(tm, t, y) + np.sin(np.interp(tm, t, th)) * bx + np.cos(np.interp(tm, t, th)) * by
    X = -0.75 + math.cos(W) * xb - math.sin(W) * yb
    Y = 0.62 + math.sin(W) * xb + math.cos(W) * yb
    yaw_b = W + np.interp(tm, t, th) + phi
    rot = Rotation.from_euler("ZYX", np.c_[yaw_b, np.full(n, 0.01), np.full(n, -0.02)])
    noise = rng.normal(0, 0.05, (n, 3))  # mm
    _write_vicon(folder / "mocap_export.csv", np.arange(1, n + 1), vicon_helical(rot), np.c_[X * 1000, Y * 1000, np.full(n, 450.0)] + noise)


@pytest.fixture(scope="module")
def synthetic_trial(tmp_path_factory):
    d = tmp_path_factory.mktemp("phil") / "trial_0"
    _write_trial(d)
    out = d.parent / "trial_0.bag"
    res = import_turtlebot(d, out, setup_out=d.parent / "trial_0.yaml")
    return d, res


def test_known_clock_offsets_are_recovered(synthetic_trial):
    _, res = synthetic_trial
    # navX: the FPGA clock's epoch on the Kobuki's clock (what is added to the FPGA stamps)
    assert res.navx_alignment is not None
    assert abs(res.navx_offset_ns * 1e-9 - FPGA_EPOCH) < 5e-3
    # mocap: stamped from the first Kobuki stamp, truly MOCAP_DELAY later
    assert abs(res.mocap_alignment.offset_s - MOCAP_DELAY) < 5e-3
    assert res.mocap_alignment.correlation > 0.95


def test_known_body_offset_is_recovered(synthetic_trial):
    _, res = synthetic_trial
    b = res.body
    assert b.x_identified and b.y_identified
    assert abs(b.x - BODY[0]) < 3e-3 and abs(b.y - BODY[1]) < 5e-3
    assert abs(wrap_angle(b.yaw - BODY[2])) < math.radians(0.3)
    assert b.scale == pytest.approx(1.0, abs=0.02)  # the synthetic wheels have no scale error
    assert res.body_in_base == b.body_in_base


def test_bag_topics_clocks_and_setup(synthetic_trial):
    d, res = synthetic_trial
    topics = list_topics(res.bag)
    assert topics == {
        "/odom": "nav_msgs/msg/Odometry", "/odometry/filtered": "nav_msgs/msg/Odometry",
        "/imu/data": "sensor_msgs/msg/Imu", "/vicon/phil_turtlebot": "geometry_msgs/msg/PoseStamped",
    }  # fmt: skip
    tabs = read_topics(res.bag, list(topics))
    k0 = round(KOBUKI_T0 * NS)
    # the mocap keeps its own clock: frame k at first Kobuki stamp + k/100 s
    ref = tabs["/vicon/phil_turtlebot"]
    first_kobuki = int(tabs["/odom"]["stamp_ns"].iloc[0])
    assert abs(first_kobuki - k0) < 2_000_000
    np.testing.assert_array_equal(ref["stamp_ns"].to_numpy() - first_kobuki, np.arange(len(ref)) * 10_000_000)
    # the IMU is on the Kobuki's clock: its first sample truly at KOBUKI_T0 + 3 ms
    assert abs(int(tabs["/imu/data"]["stamp_ns"].iloc[0]) - (k0 + 3_000_000)) < 5_000_000
    # the filtered odometry's heading follows the gyro, not the wheels (which are exact here)
    yaw_f = np.unwrap(yaw_from_quaternion(*(tabs["/odometry/filtered"][c] for c in ("qx", "qy", "qz", "qw"))))
    yaw_r = np.unwrap(yaw_from_quaternion(*(tabs["/odom"][c] for c in ("qx", "qy", "qz", "qw"))))
    assert abs(yaw_f[-1] - yaw_r[-1]) < 0.05
    setup = yaml.safe_load(res.setup.read_text())
    assert setup["reference"] == {
        "kind": "pose", "topic": "/vicon/phil_turtlebot",
        "body_in_base": pytest.approx(res.body_in_base, abs=1e-6), "clock_offset": "auto",
    }  # fmt: skip
    assert setup["topics"] == {"odom_filtered": "/odometry/filtered", "odom_raw": "/odom", "imu": "/imu/data"}
    assert setup["legs"]["split"] == "distance" and setup["groups"]["by"] == "measured"
    assert res.setup.read_text().startswith("# Setup of trial_0.bag")


def test_cli_import_turtlebot(synthetic_trial, tmp_path, capsys):
    d, _ = synthetic_trial
    out = tmp_path / "t.bag"
    assert main(["import", "turtlebot", str(d), "--out", str(out), "--body-in-base", "0", "0", "-1.8"]) == 0
    cap = capsys.readouterr()
    assert out.is_file() and "jou import turtlebot" in cap.out
    assert "jou import: " in cap.err and "body_in_base stated as [0.0, 0.0, -1.8]" in cap.err


# ---------------------------------------------------------------------------------------------
# bad input: one line naming the file (and row), exit 1, nothing written
# ---------------------------------------------------------------------------------------------


def _trial_copy(synthetic_trial, tmp_path) -> Path:
    d, _ = synthetic_trial
    c = tmp_path / "trial"
    c.mkdir()
    for f in d.iterdir():
        (c / f.name).write_bytes(f.read_bytes())
    return c


def _cli_error(args, capsys) -> str:
    assert main(args) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("jou: error: ")
    return err


def test_body_in_base_must_be_finite(synthetic_trial, tmp_path, capsys):
    d, _ = synthetic_trial
    err = _cli_error(["import", "turtlebot", str(d), "--out", str(tmp_path / "x.bag"), "--body-in-base", "0", "nan", "0"], capsys)
    assert err.startswith("jou: error: body_in_base: must be three finite numbers")


def test_missing_file(synthetic_trial, tmp_path, capsys):
    c = _trial_copy(synthetic_trial, tmp_path)
    (c / "rio-data-263.255.csv").unlink()
    out = tmp_path / "x.bag"
    err = _cli_error(["import", "turtlebot", str(c), "--out", str(out)], capsys)
    assert err == f"jou: error: {c}: no rio-data-*.csv (navX IMU log) in the trial folder"
    assert not out.exists()
    err = _cli_error(["import", "turtlebot", str(tmp_path / "nope"), "--out", str(out)], capsys)
    assert err.endswith("nope: no such folder")


def test_malformed_kobuki_row(synthetic_trial, tmp_path, capsys):
    c = _trial_copy(synthetic_trial, tmp_path)
    f = c / "kobuki_data_03_17_11-10-13.csv"
    lines = f.read_text().splitlines()
    lines[10] = ",".join(lines[10].split(",")[:3])  # a row cut short
    f.write_text("\n".join(lines) + "\n")
    out = tmp_path / "x.bag"
    err = _cli_error(["import", "turtlebot", str(c), "--out", str(out), "--setup-out", str(tmp_path / "s.yaml")], capsys)
    assert err == f"jou: error: {f}:11: Kobuki log: 3 fields, the header has 4"
    assert not out.exists() and not (tmp_path / "s.yaml").exists()
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob(".x.bag*"))


def test_nan_and_out_of_range_values(tmp_path):
    f = tmp_path / "kobuki_data_x.csv"
    f.write_text("left_ticks,right_ticks,time_s,time_ns\n1,2,1521299413,1000\nnan,2,1521299413,2000\n")
    with pytest.raises(JouError, match=r"left_ticks is not an integer \('nan'\)") as ei:
        read_kobuki_csv(f)
    assert ei.value.where == f"{f}:3"
    f.write_text("left_ticks,right_ticks,time_s,time_ns\n1,2,1521299413,1000\n70000,2,1521299413,2000\n")
    with pytest.raises(JouError, match=r"left_ticks = 70000 is outside \[0, 65535\]"):
        read_kobuki_csv(f)
    f.write_text("left_ticks,right_ticks,time_s,time_ns\n1,2,1521299413,1000\n1,2,1521299413,1000\n")
    with pytest.raises(JouError, match="not after the previous row") as ei:
        read_kobuki_csv(f)
    assert ei.value.where == f"{f}:3"
    g = tmp_path / "rio-data-1.csv"
    head = "raw_accel_x,raw_accel_y,raw_accel_z,raw_gyro_x,raw_gyro_y,raw_gyro_z,yaw,fpga time,navx time"
    g.write_text(f"{head}\n0,0,1,0,0,0.1,0,1.0,10\n0,0,1,0,0,NaN,0,1.02,30\n")
    with pytest.raises(JouError, match=r"raw_gyro_z is not finite \(NaN\)") as ei:
        read_navx_csv(g)
    assert ei.value.where == f"{g}:3"
    g.write_text("raw_accel_x,yaw\n0,0\n")
    with pytest.raises(JouError, match="header lacks column"):
        read_navx_csv(g)


def test_navx_repeated_samples_are_dropped_and_counted(tmp_path):
    g = tmp_path / "rio-data-1.csv"
    head = "raw_accel_x,raw_accel_y,raw_accel_z,raw_gyro_x,raw_gyro_y,raw_gyro_z,yaw,fpga time,navx time"
    g.write_text(f"{head}\n0,0,1,0,0,90,10,1.000,10\n0,0,1,0,0,90,10,1.007,10\n0,0,1,0,0,45,20,1.020,25\n0,0,1,0,0,45,20,1.020,40\n")
    df = read_navx_csv(g)
    assert len(df) == 2 and df.attrs["repeated_samples"] == 1 and df.attrs["stalled_rows"] == 1
    np.testing.assert_allclose(df["wz"], [math.pi / 2, math.pi / 4])  # deg/s -> rad/s
    np.testing.assert_allclose(df["yaw"], np.radians([-10, -20]))  # compass -> counter-clockwise
    np.testing.assert_allclose(df["az"], 9.80665)  # g -> m/s²


def test_mocap_without_the_robot_fails_through_the_cli(synthetic_trial, tmp_path, capsys):
    c = _trial_copy(synthetic_trial, tmp_path)
    out = tmp_path / "x.bag"
    err = _cli_error(["import", "turtlebot", str(c), "--out", str(out), "--object", "phil_robot"], capsys)
    assert err == f"jou: error: {c / 'mocap_export.csv'}: object 'phil_robot' not in the export (objects: phil_tag_0, phil_turtlebot)"
    assert not out.exists()


# ---------------------------------------------------------------------------------------------
# body offset on its own
# ---------------------------------------------------------------------------------------------


def test_body_offset_without_odometry_and_without_turning():
    t, x, y, th, w, left, right = _truth_motion()
    bx, by, phi = BODY
    tr = np.arange(0.0, 43.0, 0.01)
    xi, yi, ti = (np.interp(tr, t, c) for c in (x, y, th))
    body = np.c_[xi + np.cos(ti) * bx - np.sin(ti) * by, yi + np.sin(ti) * bx + np.cos(ti) * by, ti + phi]
    stamps = np.rint(tr * NS).astype(np.int64)
    b = estimate_body_in_base(stamps, body)
    assert abs(b.x - bx) < 2e-3 and abs(wrap_angle(b.yaw - phi)) < math.radians(0.2)
    assert b.x_identified and not b.y_identified and b.y == 0.0 and math.isnan(b.sd_y)
    # a straight run: the yaw is found, x and y are not identified (and say so)
    straight = np.c_[0.2 * tr * math.cos(phi), 0.2 * tr * math.sin(phi), np.full(len(tr), phi)]
    s = estimate_body_in_base(stamps, straight)
    assert not s.x_identified and s.x == 0.0 and abs(wrap_angle(s.yaw)) < 1e-6
    assert "not identified" in s.summary()


# ---------------------------------------------------------------------------------------------
# Plaza
# ---------------------------------------------------------------------------------------------


def _write_plaza(path: Path, n: int = 400, glitch: int | None = 200, offset: float = math.pi) -> dict:
    from scipy.io import savemat

    t = 3152.0 + 0.1 * np.arange(n)
    dd = np.full(n - 1, 0.3)  # 3 m/s
    dth = np.full(n - 1, 0.01)  # a circle of radius 30 m
    pose = integrate_arcs(dd, dth, (10.0, -5.0, 1.0))
    gt = np.c_[t, pose[:, 0], pose[:, 1], pose[:, 2] - offset]  # stored heading points backward
    if glitch is not None:
        gt[glitch, 1] += 0.6  # an RTK jump of one sample
    dr = np.c_[t[1:], dd, dth]
    savemat(path, {"GT": gt, "DR": dr, "init_heading_offset": np.array([[offset]])})
    return {"t": t, "pose": pose}


def test_plaza_dead_reckoning_heading_offset_and_glitches(tmp_path):
    truth = _write_plaza(tmp_path / "P.mat")
    res = import_plaza(tmp_path / "P.mat", tmp_path / "P.bag", setup_out=tmp_path / "P.yaml")
    tabs = read_topics(res.bag, ["/odometry/filtered", "/rtk/pose"])
    odo, ref = tabs["/odometry/filtered"], tabs["/rtk/pose"]
    # the odometry from the null pose is the circle: radius 30 m, final heading 399 * 0.01 rad
    th = 0.01 * 399
    R = 30.0
    assert odo["x"].iloc[-1] == pytest.approx(R * math.sin(th), abs=1e-9)
    assert odo["y"].iloc[-1] == pytest.approx(R * (1 - math.cos(th)), abs=1e-9)
    # the reference's yaw is the forward direction (stored heading + π)
    yaw = yaw_from_quaternion(ref["qx"], ref["qy"], ref["qz"], ref["qw"])
    np.testing.assert_allclose(wrap_angle(yaw - truth["pose"][:, 2]), 0.0, atol=1e-9)
    assert [g.index for g in res.glitches] == [200] and res.glitches[0].jump_m == pytest.approx(1.2, abs=0.01)
    assert any("GT row 201" in n and "kept, not removed" in n for n in res.notes)
    assert ref["x"].iloc[200] == pytest.approx(truth["pose"][200, 0] + 0.6)  # not removed
    assert any("no raw odometry" in n for n in res.notes)
    setup = yaml.safe_load(res.setup.read_text())
    assert setup["topics"] == {"odom_filtered": "/odometry/filtered"}
    assert setup["reference"]["kind"] == "pose" and setup["reference"]["clock_offset"] == "auto"


def test_find_glitches_closed_form():
    xy = np.c_[np.arange(10.0), np.zeros(10)]
    xy[4, 1] = 0.5  # one sample off the line, to the left
    g = find_glitches(np.arange(10.0), xy, np.zeros(10))
    assert len(g) == 1 and g[0].index == 4 and g[0].jump_m == pytest.approx(1.0) and g[0].lateral_m == pytest.approx(-1.0)


def test_plaza_bad_input(tmp_path, capsys):
    from scipy.io import savemat

    err = _cli_error(["import", "plaza", str(tmp_path / "none.mat"), "--out", str(tmp_path / "x.bag")], capsys)
    assert err.endswith("none.mat: no such file")
    (tmp_path / "junk.mat").write_bytes(b"not a mat file at all")
    err = _cli_error(["import", "plaza", str(tmp_path / "junk.mat"), "--out", str(tmp_path / "x.bag")], capsys)
    assert "cannot read as a MATLAB .mat file" in err
    savemat(tmp_path / "nogt.mat", {"DR": np.zeros((3, 3))})
    with pytest.raises(JouError, match="no variable GT"):
        read_plaza_mat(tmp_path / "nogt.mat")
    _write_plaza(tmp_path / "nan.mat", glitch=None)
    from scipy.io import loadmat

    m = loadmat(tmp_path / "nan.mat")
    m["GT"][7, 2] = np.nan
    savemat(tmp_path / "nan.mat", {k: v for k, v in m.items() if not k.startswith("__")})
    with pytest.raises(JouError, match="non-finite") as ei:
        read_plaza_mat(tmp_path / "nan.mat")
    assert ei.value.where == f"{tmp_path / 'nan.mat'}: GT row 8"
    assert not (tmp_path / "x.bag").exists()


# ---------------------------------------------------------------------------------------------
# the real data: the facts its README documents
# ---------------------------------------------------------------------------------------------


def test_real_trial_0_matches_the_documented_facts(tmp_path):
    res = import_turtlebot(PHIL / "trial_0", tmp_path / "trial_0.bag")
    f = res.facts
    # README: 4.80 m from the wheels (nominal kinematics), 4.75 m from the mocap; 30.0 s vs 30.1 s
    assert f["wheel_path_m"] == pytest.approx(4.80, abs=0.01)
    assert f["mocap_path_m"] == pytest.approx(4.75, abs=0.01)
    assert f["odometry_duration_s"] == pytest.approx(30.0, abs=0.05)
    assert f["mocap_duration_s"] == pytest.approx(30.1, abs=0.05)
    # the clocks: motion agrees well; the offsets are fractions of a second (the logs were started together)
    assert res.mocap_alignment.correlation > 0.95 and abs(res.mocap_alignment.offset_s) < 0.5
    assert res.navx_alignment is not None and res.navx_alignment.correlation > 0.95
    # the gyro and the mocap agree on the turn to 1 % (the wheels turn the robot ≈ 5 % too much)
    tabs = read_topics(res.bag, ["/imu/data"])
    imu = tabs["/imu/data"]
    gyro_turn = float(np.trapezoid(imu["wz"], imu["stamp_ns"] * 1e-9))
    assert gyro_turn == pytest.approx(f["mocap_turn_rad"], rel=0.01)
    assert f["wheel_turn_rad"] / f["mocap_turn_rad"] == pytest.approx(1.05, abs=0.01)


def test_real_plaza_files_match_the_documented_facts(tmp_path):
    p1 = import_plaza(PLAZA / "Plaza1.mat", tmp_path / "p1.bag")
    p2 = import_plaza(PLAZA / "Plaza2.mat", tmp_path / "p2.bag")
    # README: Plaza1 1933 s, 1859 m; Plaza2 409 s, 1354 m, median speed ≈ 3.6 m/s
    assert p1.facts["duration_s"] == pytest.approx(1933, abs=1) and p1.facts["gt_path_m"] == pytest.approx(1859, abs=1)
    assert p2.facts["duration_s"] == pytest.approx(409, abs=1) and p2.facts["gt_path_m"] == pytest.approx(1354, abs=1)
    assert p2.facts["median_speed_m_s"] == pytest.approx(3.6, abs=0.05)
    # Plaza1's GT heading is DR's; Plaza2's DR heading drifts ≈ 2.1 rad from GT's over the run
    assert any("GT heading equals the heading integrated from DR" in n for n in p1.notes)
    assert p2.facts["dr_turn_rad"] - p2.facts["gt_turn_rad"] == pytest.approx(-2.2, abs=0.15)
    assert any("derived from GT" in n for n in p2.notes)
    assert p2.glitches and max(g.jump_m for g in p2.glitches) < 1.0


# ---------------------------------------------------------------------------------------------
# the committed setups (SPEC §5) and the importers' defaults
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, module",
    [("turtlebot2_vicon.yaml", "jou_lib.importers.turtlebot"), ("plaza_mower.yaml", "jou_lib.importers.plaza")],
)
def test_committed_setups_follow_spec_section_5(name, module):
    import importlib

    mod = importlib.import_module(module)
    s = yaml.safe_load((ROOT / "data" / "setups" / name).read_text())
    wheels = {"wheels"} if name.startswith("turtlebot") else set()
    assert set(s) == {"name", "topics", "reference", "legs", "groups"} | wheels
    if wheels:  # the nominal kinematics the bags' /odom was integrated with (jou calibrate's multipliers refer to them)
        from jou_lib.importers.kobuki import KOBUKI

        assert s["wheels"] == {"track": KOBUKI.track_m, "radii": [KOBUKI.wheel_radius_m] * 2, "ticks_per_rev": KOBUKI.ticks_per_rev,
                               "imported_by": "jou import turtlebot"}  # fmt: skip
    assert s["topics"] == mod.TOPICS and "odom_filtered" in s["topics"]
    ref = s["reference"]
    assert set(ref) == {"kind", "topic", "body_in_base", "clock_offset"} and ref["kind"] == "pose"
    assert len(ref["body_in_base"]) == 3 and all(isinstance(v, float) for v in ref["body_in_base"])
    assert ref["clock_offset"] == "auto"
    assert s["legs"] == {"split": "distance", "length": mod.LEG_LENGTH_M}
    g = s["groups"]
    assert g["by"] == "measured" and tuple(g["vx_edges"]) == mod.VX_EDGES and tuple(g["vtheta_edges"]) == mod.VTHETA_EDGES
    for edges in (g["vx_edges"], g["vtheta_edges"]):
        assert np.all(np.diff(edges) > 0)
