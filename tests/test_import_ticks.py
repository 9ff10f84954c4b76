"""jou import ticks: wheel-encoder ticks CSV -> nav_msgs/Odometry (and a reference, and a setup).

Oracles: the closed form of a differential drive at constant wheel rates (a circle of radius
b/2 · (s_r + s_l)/(s_r − s_l), or a turn on the spot), counters written wrapped by the test, the
time columns' values as the test wrote them; malformed files are one-line errors naming the file
and the line.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from _import_files import arc_ticks, known_trajectory, write_motive, write_ticks, y_up

from jou_lib.cli import main
from jou_lib.core.geometry import wrap_angle, yaw_from_quaternion
from jou_lib.errors import JouError
from jou_lib.importers._time import TimeBasis
from jou_lib.importers.reference import ReferenceSource
from jou_lib.importers.ticks import WheelEncoders, import_ticks, parse_wrap, read_ticks_csv
from jou_lib.io.bags import list_topics, read_topics

N_REV, RADIUS, TRACK = 1000, 0.05, 0.30
K = 2 * math.pi * RADIUS / N_REV  # m per tick


def _cli(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _one_error(code, err) -> str:
    assert code == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jou: error: ") and "Traceback" not in err, err
    return lines[0]


def _circle(n_steps: int, dl: int, dr: int, track: float = TRACK, kl: float = K, kr: float = K):
    """The exact pose after n steps of constant wheel increments: a circle (or a straight line)."""
    sl, sr = n_steps * dl * kl, n_steps * dr * kr
    th = (sr - sl) / track
    s = 0.5 * (sr + sl)
    if th == 0:
        return s, 0.0, 0.0
    R = s / th
    return R * math.sin(th), R * (1 - math.cos(th)), th


@pytest.mark.parametrize("dl, dr", [(7, 11), (11, 7), (-5, 5), (9, 9), (-6, -14)])
def test_the_odometry_is_the_exact_arc_through_a_wrapping_counter(tmp_path, dl, dr):
    n = 400
    # left counts up through 65535 -> 0, right is mirrored (counts down through 0 -> 65535)
    L, R = arc_ticks(n, dl, -dr, left0=65536 - 7 * n // 3, right0=5 * n // 3, wrap=65536)
    ms = 1_700_000_000_000 + 20 * np.arange(n)  # Unix time in ms, 50 Hz
    f = write_ticks(tmp_path / "ticks.csv", ms, L, R)
    enc = WheelEncoders(N_REV, RADIUS, RADIUS, TRACK, wrap=65536, sign_left=1, sign_right=-1)
    res = import_ticks(f, tmp_path / "run.bag", enc, time_basis=TimeBasis(unit="ms"))
    odo = read_topics(res.bag, ["/odom"])["/odom"]
    x, y, th = _circle(n - 1, dl, dr)
    assert odo["x"].iloc[-1] == pytest.approx(x, abs=1e-9) and odo["y"].iloc[-1] == pytest.approx(y, abs=1e-9)
    yaw = yaw_from_quaternion(*(odo[c].to_numpy() for c in ("qx", "qy", "qz", "qw")))
    assert wrap_angle(yaw[-1] - th) == pytest.approx(0.0, abs=1e-9)
    # every intermediate pose is on the same circle, and the twist is the constant wheel rates'
    for k in (1, n // 2):
        xk, yk, _ = _circle(k, dl, dr)
        assert odo["x"].iloc[k] == pytest.approx(xk, abs=1e-9) and odo["y"].iloc[k] == pytest.approx(yk, abs=1e-9)
    np.testing.assert_allclose(odo["vx"].to_numpy()[1:], 0.5 * (dl + dr) * K / 0.02, atol=1e-9)
    np.testing.assert_allclose(odo["wz"].to_numpy()[1:], (dr - dl) * K / TRACK / 0.02, atol=1e-9)
    np.testing.assert_array_equal(odo["stamp_ns"].to_numpy(), ms * 1_000_000)
    assert odo.attrs["frame_id"] == "odom" and odo.attrs["child_frame_id"] == "base_link"


def test_unequal_wheel_radii(tmp_path):
    n = 200
    L, R = arc_ticks(n, 10, 10)
    f = write_ticks(tmp_path / "t.csv", [f"{0.01 * i:.2f}" for i in range(n)], L, R)
    enc = WheelEncoders(N_REV, 0.050, 0.049, TRACK)  # the right wheel smaller: the robot turns right
    res = import_ticks(f, tmp_path / "r.bag", enc)
    odo = read_topics(res.bag, ["/odom"])["/odom"]
    x, y, th = _circle(n - 1, 10, 10, kl=2 * math.pi * 0.050 / N_REV, kr=2 * math.pi * 0.049 / N_REV)
    assert th < 0 and odo["x"].iloc[-1] == pytest.approx(x, abs=1e-9) and odo["y"].iloc[-1] == pytest.approx(y, abs=1e-9)


@pytest.mark.parametrize(
    "times, basis, stamps_ns, said",
    [
        ([f"{0.02 * i:.2f}" for i in range(5)], TimeBasis(), [20_000_000 * i for i in range(5)], "read as a clock in s"),
        ([1_700_000_000_000 + 20 * i for i in range(5)], TimeBasis(), [(1_700_000_000_000 + 20 * i) * 1_000_000 for i in range(5)], "Unix time in ms"),
        ([str(1.7e9 + 0.25 * i) for i in range(5)], TimeBasis(), [1_700_000_000_000_000_000 + 250_000_000 * i for i in range(5)], "Unix time in s"),
        ([str(i) for i in range(5)], TimeBasis(period_s=0.02, option="--period 0.02"), [20_000_000 * i for i in range(5)], "counts cycles"),
        ([str(i) for i in range(5)], TimeBasis.from_options(rate=50.0), [20_000_000 * i for i in range(5)], "--rate 50"),
        ([str(20 * i) for i in range(5)], TimeBasis(unit="ms", option="--time-unit ms"), [20_000_000 * i for i in range(5)], "--time-unit ms"),
    ],
)
def test_the_time_column_is_read_as_stated_or_as_its_numbers_force(tmp_path, times, basis, stamps_ns, said):
    f = write_ticks(tmp_path / "t.csv", times, [0, 1, 2, 3, 4], [0, 1, 2, 3, 4])
    log = read_ticks_csv(f, basis=basis)
    np.testing.assert_array_equal(log.stamp_ns, stamps_ns)
    assert said in log.notes[0]


@pytest.mark.parametrize(
    "times, why",
    [
        ([str(i) for i in range(5)], "integers from 0 to 4"),  # a cycle counter: never seconds unless told
        ([str(20 * i) for i in range(5)], "integers from 0 to 80"),  # ms? or a counter of 20 per cycle?
        ([f"{0.5 * i}" for i in range(5)], "numbers from 0.0 to 2.0"),  # 2 Hz in s or 2 kHz in ms
    ],
)
def test_a_time_column_of_unknown_unit_is_refused_naming_the_options(tmp_path, times, why):
    f = write_ticks(tmp_path / "t.csv", times, [0, 1, 2, 3, 4], [0, 1, 2, 3, 4])
    with pytest.raises(JouError) as ei:
        read_ticks_csv(f)
    assert ei.value.where == str(f)
    assert why in ei.value.what and "--time-unit s|ms|us|ns" in ei.value.what and "--period S / --rate HZ" in ei.value.what


def test_exactly_repeated_rows_are_dropped_and_counted(tmp_path):
    f = write_ticks(tmp_path / "t.csv", ["0.00", "0.02", "0.02", "0.04"], [0, 5, 5, 10], [0, 5, 5, 10])
    log = read_ticks_csv(f)
    assert len(log.stamp_ns) == 3 and any("dropped 1 row(s)" in n for n in log.notes)


def _bad(tmp_path, text: str, **kw) -> JouError:
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(JouError) as ei:
        read_ticks_csv(f, **kw)
    return ei.value


def test_malformed_ticks_files_name_the_file_and_line(tmp_path):
    f = str(tmp_path / "bad.csv")
    e = _bad(tmp_path, "time,left\n0.00,1\n0.02,2\n")
    assert e.where == f"{f}:1" and "lacks column(s) right" in e.what and "--columns" in e.what
    e = _bad(tmp_path, "time,left,right\n0.00,1,1\n0.02,2,2\n0.04,x3,3\n0.06,4,4\n")
    assert e.where == f"{f}:4" and e.what == "left is not a number ('x3')"
    e = _bad(tmp_path, "time,left,right\n0.00,1,1\n0.02,2.5,2\n")
    assert e.where == f"{f}:3" and "not a whole number of ticks" in e.what
    e = _bad(tmp_path, "time,left,right\n0.00,1,1\n0.04,2,2\n0.02,3,3\n")
    assert e.where == f"{f}:4" and "is not after the previous row's 0.04" in e.what
    e = _bad(tmp_path, "time,left,right\n0.00,1,1\n0.02,2\n")
    assert e.where == f"{f}:3" and "2 fields, the header has 3" in e.what
    e = _bad(tmp_path, "time,left,right\n0.00,1,1\n0.02,nan,2\n")
    assert e.where == f"{f}:3" and "left is not a number" in e.what
    e = _bad(tmp_path, "time,left,right\n0.00,1,1\n")
    assert e.where == f and "at least 2" in e.what
    e = _bad(tmp_path, "")
    assert e.where == f and "empty file" in e.what


def test_a_wrap_without_the_option_is_refused_and_a_value_outside_the_modulus_too(tmp_path):
    f = str(tmp_path / "bad.csv")
    rows = "time,left,right\n0.00,65530,10\n0.02,65534,14\n0.04,2,18\n0.06,6,22\n"
    e = _bad(tmp_path, rows)
    assert e.where == f"{f}:4" and "jumps from 65534 to 2" in e.what and "give --wrap 65536" in e.what
    assert len(read_ticks_csv(tmp_path / "bad.csv", wrap=65536).stamp_ns) == 4  # with the option: fine
    e = _bad(tmp_path, "time,left,right\n0.00,1,1\n0.02,70000,2\n", wrap=65536)
    assert e.where == f"{f}:3" and "outside a counter that wraps at 65536" in e.what
    e = _bad(tmp_path, "time,left,right\n0.00,4294967290,1\n0.02,3,2\n")
    assert "give --wrap 4294967296" in e.what
    assert parse_wrap("2^32") == 2**32 and parse_wrap("2**16") == 65536 and parse_wrap("none") is None
    with pytest.raises(JouError, match="--wrap"):
        parse_wrap("big")


def test_bad_kinematics_are_refused_naming_the_option():
    with pytest.raises(JouError) as ei:
        WheelEncoders(N_REV, RADIUS, RADIUS, 0.0)
    assert ei.value.where == "--track"
    with pytest.raises(JouError) as ei:
        WheelEncoders(float("nan"), RADIUS, RADIUS, TRACK)
    assert ei.value.where == "--ticks-per-rev"
    with pytest.raises(JouError) as ei:
        WheelEncoders(N_REV, RADIUS, RADIUS, TRACK, sign_left=2)
    assert ei.value.where == "--signs"


def _motive_of_the_odometry(path: Path, t_s, odo, delay_s: float):
    """The robot's own trajectory as a Motive take (Y up, mm) that starts `delay_s` before the wheels' log."""
    from scipy.spatial.transform import Rotation

    pos = np.c_[odo["x"], odo["y"], np.full(len(odo), 0.2)]
    rot = Rotation.from_euler("z", yaw_from_quaternion(*(odo[c].to_numpy() for c in ("qx", "qy", "qz", "qw")))[:, None])
    P, Ry = y_up(pos, rot)
    return write_motive(path, t_s + delay_s, {"robot": (Ry.as_quat(), P * 1000.0)}, length_units="Millimeters")


def test_cli_ticks_with_a_motive_reference_writes_the_bag_and_the_setup(tmp_path, capsys):
    n = 300
    L, R = arc_ticks(n, 12, 16, left0=65000, wrap=65536)
    f = write_ticks(tmp_path / "wheels.csv", 1_700_000_000_000 + 20 * np.arange(n), L, R, header="t_ms,enc_l,enc_r")
    # the Motive take: the same motion, its own clock from 0
    enc = WheelEncoders(N_REV, RADIUS, RADIUS, TRACK, wrap=65536)
    first = import_ticks(f, tmp_path / "first.bag", enc, columns=("t_ms", "enc_l", "enc_r"), time_basis=TimeBasis(unit="ms"))
    odo = read_topics(first.bag, ["/odom"])["/odom"]
    take = _motive_of_the_odometry(tmp_path / "take.csv", 0.02 * np.arange(n), odo, 0.0)
    bag, setup = tmp_path / "run.bag", tmp_path / "lab.yaml"
    code, out, err = _cli(
        ["import", "ticks", f, "--columns", "t_ms", "enc_l", "enc_r", "--time-unit", "ms", "--wrap", "65536",
         "--ticks-per-rev", N_REV, "--radius", RADIUS, "--track", TRACK, "--reference", f"motive:{take}",
         "--out", bag, "--setup-out", setup],
        capsys,
    )  # fmt: skip
    assert code == 0, err
    assert out.strip() == f"jou import ticks: wheels.csv, take.csv -> {bag} and {setup}"
    assert "t_ms read as a clock in ms (--time-unit ms)" in err and "on another clock than the robot's" in err
    assert list_topics(bag) == {"/odom": "nav_msgs/msg/Odometry", "/reference/pose": "geometry_msgs/msg/PoseStamped"}
    tabs = read_topics(bag, ["/odom", "/reference/pose"])
    ref = tabs["/reference/pose"]
    # the reference, converted from Y up and mm, is the odometry's trajectory, stamped from the wheels' first stamp
    np.testing.assert_allclose(ref[["x", "y"]].to_numpy(), tabs["/odom"][["x", "y"]].to_numpy(), atol=1e-9)
    np.testing.assert_array_equal(ref["stamp_ns"].to_numpy(), tabs["/odom"]["stamp_ns"].to_numpy())
    s = yaml.safe_load(setup.read_text())
    assert s["topics"] == {"odom_filtered": "/odom"}
    assert s["reference"] == {"kind": "pose", "topic": "/reference/pose", "body_in_base": "auto", "clock_offset": "auto", "clock_search": 10.0}
    assert s["legs"] == {"split": "distance", "length": 0.5} and s["groups"]["by"] == "measured"
    v = 0.5 * (12 + 16) * K / 0.02  # the robot's speed: inside the forward bin
    assert s["groups"]["vx_edges"][-2] < v < s["groups"]["vx_edges"][-1]
    assert setup.read_text().startswith("# Setup of run.bag, written by jou import ticks from wheels.csv and take.csv.")


def test_cli_ticks_errors_are_one_line(tmp_path, capsys):
    f = write_ticks(tmp_path / "w.csv", [str(i) for i in range(4)], [0, 1, 2, 3], [0, 1, 2, 3])
    base = ["import", "ticks", f, "--ticks-per-rev", N_REV, "--radius", RADIUS, "--track", TRACK, "--out", tmp_path / "x.bag"]
    line = _one_error(*_cli(base, capsys)[::2])
    assert line.startswith(f"jou: error: {f}: the unit of time cannot be told") and "--period S / --rate HZ" in line
    line = _one_error(*_cli([*base, "--rate", "50", "--setup-out", tmp_path / "s.yaml"], capsys)[::2])
    assert line == "jou: error: --setup-out: a setup needs a reference in the bag: give --reference KIND:FILE (motive, vicon or tum)"
    line = _one_error(*_cli([*base, "--rate", "50", "--reference", "optitrack:x.csv"], capsys)[::2])
    assert "--reference: unknown kind 'optitrack'" in line
    line = _one_error(*_cli([*base, "--rate", "50", "--up", "y"], capsys)[::2])
    assert "give --reference KIND:FILE" in line
    line = _one_error(*_cli([*base, "--rate", "50", "--wrap", "lots"], capsys)[::2])
    assert line.startswith("jou: error: --wrap:")
    assert not (tmp_path / "x.bag").exists() and not (tmp_path / "s.yaml").exists()
    assert _cli([*base, "--rate", "50"], capsys)[0] == 0


def test_a_reference_on_a_shared_clock_keeps_its_stamps(tmp_path):
    """A TUM reference whose stamps overlap the odometry's: the same clock, no shift, no wide search."""
    from _import_files import write_tum

    n = 200
    L, R = arc_ticks(n, 10, 14)
    t = 1_700_000_000.0 + 0.02 * np.arange(n)
    f = write_ticks(tmp_path / "w.csv", [f"{v:.2f}" for v in t], L, R)
    tt, pos, rot, _ = known_trajectory(n, 0.02)
    ref = write_tum(tmp_path / "ref.tum", [f"{v + 0.5:.2f}" for v in t], pos, rot.as_quat())
    res = import_ticks(f, tmp_path / "r.bag", WheelEncoders(N_REV, RADIUS, RADIUS, TRACK), reference=ReferenceSource("tum", str(ref)),
                       setup_out=tmp_path / "r.yaml")  # fmt: skip
    r = read_topics(res.bag, ["/reference/pose"])["/reference/pose"]
    np.testing.assert_array_equal(r["stamp_ns"].to_numpy(), np.rint((t + 0.5) * 100).astype(np.int64) * 10_000_000)
    s = yaml.safe_load((tmp_path / "r.yaml").read_text())
    assert s["reference"]["clock_offset"] == "auto" and "clock_search" not in s["reference"]
