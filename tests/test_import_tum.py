"""jou import tum: a pair of TUM files -> /odom (nav_msgs/Odometry) and /reference/pose (PoseStamped).

Oracles: the poses written by the test, the closed-form twist of a circle sampled at Δt (chord
R sin Δθ forward, R (1 − cos Δθ) to the left, per Δt), stamps as written (exponent notation
included); bad files are one-line errors naming the file and line.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from _import_files import known_trajectory, write_tum
from scipy.spatial.transform import Rotation

from jou_lib.cli import main
from jou_lib.errors import JouError
from jou_lib.importers._tumfile import read_tum_track
from jou_lib.importers.tum_pair import import_tum
from jou_lib.io.bags import list_topics, read_topics


def _circle(n: int, R: float, w: float, dt: float, t0: float):
    t = t0 + dt * np.arange(n)
    th = w * dt * np.arange(n)
    pos = np.c_[R * np.sin(th), R * (1 - np.cos(th)), np.zeros(n)]
    return t, pos, Rotation.from_euler("z", th[:, None]).as_quat(), th


def test_the_pair_becomes_odometry_and_reference_with_the_closed_form_twist(tmp_path):
    R, w, dt = 2.0, 0.25, 0.05
    t, pos, q, th = _circle(200, R, w, dt, 1_700_000_000.0)
    odo = write_tum(tmp_path / "odo.tum", [f"{v:.2f}" for v in t], pos, q)
    tr, rpos, rrot, _ = known_trajectory(150, 0.05)
    ref = write_tum(tmp_path / "ref.tum", [f"{v:.2f}" for v in t[20:170]], rpos, rrot.as_quat())
    res = import_tum(odo, ref, tmp_path / "p.bag", setup_out=tmp_path / "p.yaml")
    assert list_topics(res.bag) == {"/odom": "nav_msgs/msg/Odometry", "/reference/pose": "geometry_msgs/msg/PoseStamped"}
    tabs = read_topics(res.bag, ["/odom", "/reference/pose"])
    o, r = tabs["/odom"], tabs["/reference/pose"]
    np.testing.assert_allclose(o[["x", "y", "z"]].to_numpy(), pos, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(o[["qx", "qy", "qz", "qw"]].to_numpy() * q, axis=1)), 1.0, atol=1e-12)
    dth = w * dt
    np.testing.assert_allclose(o["vx"].to_numpy()[1:], R * math.sin(dth) / dt, rtol=1e-9)
    np.testing.assert_allclose(o["vy"].to_numpy()[1:], R * (1 - math.cos(dth)) / dt, rtol=1e-6)
    np.testing.assert_allclose(o["wz"].to_numpy()[1:], w, rtol=1e-9)
    np.testing.assert_array_equal(o["stamp_ns"].to_numpy(), np.rint(t * 100).astype(np.int64) * 10_000_000)
    # the reference overlaps the odometry: the same clock, stamps as written
    np.testing.assert_array_equal(r["stamp_ns"].to_numpy(), np.rint(t[20:170] * 100).astype(np.int64) * 10_000_000)
    np.testing.assert_allclose(r[["x", "y", "z"]].to_numpy(), rpos, atol=1e-12)
    s = yaml.safe_load((tmp_path / "p.yaml").read_text())
    assert s["topics"] == {"odom_filtered": "/odom"} and s["reference"]["topic"] == "/reference/pose"
    assert s["reference"]["clock_offset"] == "auto" and "clock_search" not in s["reference"]


def test_a_reference_from_its_own_zero_is_placed_at_the_odometry_start_with_a_wide_search(tmp_path, capsys):
    t, pos, q, _ = _circle(300, 1.0, 0.3, 0.1, 1_700_000_000.0)  # 30 s
    odo = write_tum(tmp_path / "odo.tum", [f"{v:.1f}" for v in t], pos, q)
    ref = write_tum(tmp_path / "ref.tum", [f"{v:.1f}" for v in t - t[0] + 3.0], pos, q)  # its own clock, 3 s in
    code = main(["import", "tum", str(odo), str(ref), "--out", str(tmp_path / "b.bag"), "--setup-out", str(tmp_path / "b.yaml")])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "does not overlap the odometry's time: it is on another clock than the robot's" in err
    r = read_topics(tmp_path / "b.bag", ["/reference/pose"])["/reference/pose"]
    assert int(r["stamp_ns"].iloc[0]) == 1_700_000_000 * 10**9
    s = yaml.safe_load((tmp_path / "b.yaml").read_text())
    assert s["reference"]["clock_offset"] == "auto" and s["reference"]["clock_search"] == 30.0


def test_stamps_are_read_exactly_in_any_notation_and_unit(tmp_path):
    q = [[0, 0, 0, 1]] * 3
    p = [[0, 0, 0]] * 3
    f = write_tum(tmp_path / "e.tum", ["1.7e9", "1700000000.25", "17000000005E-1"], p, q)
    np.testing.assert_array_equal(read_tum_track(f).t_ns, [1_700_000_000_000_000_000, 1_700_000_000_250_000_000, 1_700_000_000_500_000_000])
    f = write_tum(tmp_path / "ns.tum", ["1700000000000000000", "1700000000020000000", "1700000000040000000"], p, q)
    with pytest.raises(JouError, match="beyond 2\\*\\*32 s as seconds: written in ms, us or ns\\? give --time-unit") as ei:
        read_tum_track(f)
    assert ei.value.where == str(f)
    np.testing.assert_array_equal(read_tum_track(f, "ns").t_ns, [1_700_000_000_000_000_000 + k * 20_000_000 for k in range(3)])


def test_bad_tum_files_name_the_file_and_line(tmp_path):
    p = [[0, 0, 0]] * 3
    f = write_tum(tmp_path / "q.tum", ["1.0", "2.0", "3.0"], p, [[0, 0, 0, 1], [0, 0, 0, 2], [0, 0, 0, 1]])
    with pytest.raises(JouError, match="has norm 2, not 1") as ei:
        read_tum_track(f)
    assert ei.value.where == f"{f}:3"
    f = write_tum(tmp_path / "z.tum", ["1.0", "2.0", "3.0"], p, [[0, 0, 0, 1], [0, 0, 0, 1], [0, 0, 0, 0]])
    with pytest.raises(JouError, match="has norm 0") as ei:
        read_tum_track(f)
    assert ei.value.where == f"{f}:4"
    # within 1 % of unit norm: normalised (printed digits), not refused
    f = write_tum(tmp_path / "n.tum", ["1.0", "2.0"], p[:2], [[0, 0, 0.6, 0.801], [0, 0, 0, 1]])
    assert read_tum_track(f).rotation[0].as_quat() == pytest.approx(np.array([0, 0, 0.6, 0.801]) / math.hypot(0.6, 0.801))
    f = write_tum(tmp_path / "b.tum", ["1.0", "0.5", "3.0"], p, [[0, 0, 0, 1]] * 3)
    with pytest.raises(JouError, match="timestamp 0.5 is not after the previous line's 1.0") as ei:
        read_tum_track(f)
    assert ei.value.where == f"{f}:3"
    (tmp_path / "s.tum").write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n")
    with pytest.raises(JouError, match="expected 8 fields") as ei:
        read_tum_track(tmp_path / "s.tum")
    assert ei.value.where == f"{tmp_path / 's.tum'}:2"
    (tmp_path / "x.tum").write_text("1.0 0 0 0 0 0 0 1\n2.0 0 y 0 0 0 0 1\n")
    with pytest.raises(JouError, match="ty is not a number \\('y'\\)"):
        read_tum_track(tmp_path / "x.tum")
